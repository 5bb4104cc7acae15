"""Tyrex reader: the README's checks on the real recordings, and every kind of bad file on
small synthetic recordings written in the upstream layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io
from scipy.signal import butter, filtfilt, savgol_filter
from scipy.spatial.transform import Rotation

from xionet_sim import frames
from xionet_sim.data.formats import NOT_A_RECORDING, detect_format, tyrex
from xionet_sim.data.sequence import estimate_gravity, interp_quaternions
from xionet_sim.errors import DataFormatError

MOCAP_RATE = 60.0


def _lowpass(x, fs, fc=3.0):
    b, a = butter(2, fc / (fs / 2))
    return filtfilt(b, a, x, axis=0)


def reader_checks(seq) -> dict:
    """The README's three checks, computed on the 60 Hz motion-capture grid.

    1. |accel| vs |d2p/dt2 - g|: positions double-differentiated with a Savitzky-Golay filter,
       both signals low-passed at 3 Hz (step-rate content), Pearson correlation.
    2. |gyro| vs the rigid body's angular rate from consecutive mocap rotations.
    3. The constant rotation between rigid-body axes and phone axes: the Kabsch/Wahba fit of
       mocap body-frame angular-rate vectors onto gyro vectors (a rotation between frames
       rotates every angular-rate vector the same way).
    """
    m = tyrex.load_mocap(Path(seq.source["path"]).parent.parent / "qualisys" / f"{seq.name}.mat")
    t = m["t"] - seq.meta["time_offset_s"]
    ok = m["valid"]
    p = m["p"].copy()
    for j in range(3):
        p[~ok, j] = np.interp(t[~ok], t[ok], p[ok, j])
    acc = savgol_filter(p, 15, 3, deriv=2, delta=1 / MOCAP_RATE, axis=0)
    f_mocap = _lowpass(np.linalg.norm(acc - frames.GRAVITY_WORLD, axis=1), MOCAP_RATE)
    fs = seq.rate_hz
    f_phone = np.interp(t, seq.t, _lowpass(np.linalg.norm(seq.accel, axis=1), fs))
    q = np.full((len(ok), 4), np.nan)
    q[ok] = frames.rotmat_to_quat(m["R"][ok])
    w_rb = frames.body_rates(np.nan_to_num(interp_quaternions(t, q, t, valid=ok), nan=1.0), t)
    w_rb = _lowpass(np.vstack([w_rb, w_rb[-1]]), MOCAP_RATE)
    w_phone = np.stack([np.interp(t, seq.t, _lowpass(seq.gyro[:, j], fs)) for j in range(3)], axis=1)
    # well-tracked, away from lost frames and the ends
    sel = (t > seq.t[0] + 1) & (t < seq.t[-1] - 1) & (np.convolve(~ok, np.ones(15), "same") == 0)
    C, _ = Rotation.align_vectors(w_rb[sel], w_phone[sel])
    return {
        "accel_corr": float(np.corrcoef(f_phone[sel], f_mocap[sel])[0, 1]),
        "gyro_corr": float(np.corrcoef(np.linalg.norm(w_phone[sel], axis=1), np.linalg.norm(w_rb[sel], axis=1))[0, 1]),
        "gyro_mean_phone": float(np.linalg.norm(w_phone[sel], axis=1).mean()),
        "gyro_mean_mocap": float(np.linalg.norm(w_rb[sel], axis=1).mean()),
        "axes_angle_deg": float(np.degrees(C.magnitude())),
    }


# ---- real recordings ---------------------------------------------------------------------

SHARED_MODES = {
    "Thibaud_Nexus5_NoDist_Texting": "texting", "Thibaud_Nexus5_NoDist_FrontPocket": "front_pocket",
    "Thibaud_iPhone5_NoDist_Swinging": "swinging", "Thibaud_iPhone5_NoDist_BackPocket": "back_pocket",
    "Thibaud_Nexus5_NoDist_AR": "ar", "Thibaud_Nexus5_NoDist_RunningHand": "running_hand",
    "Thibaud_iPhone5_NoDist_Phoning": "phoning", "Thibaud_iPhone5_NoDist_RunningPocket": "running_pocket",
}
"""The shared folder's README table: eight recordings, one per carrying mode."""


def test_real_recordings_layout(tyrex_root):
    found = tyrex.survey(tyrex_root)
    assert [Path(s.path).name for s in found.skipped] == ["calib_gyr_Nexus5_d1"]
    assert found.skipped[0].kind == NOT_A_RECORDING
    seqs = tyrex.read(tyrex_root)
    assert detect_format(tyrex_root) == "tyrex"
    by = {s.name: s for s in seqs}
    assert {n: s.meta["carrying_mode"] for n, s in by.items()} == SHARED_MODES
    for s in seqs:
        android = "Nexus5" in s.name
        assert s.rate_hz == pytest.approx(200.0 if android else 100.0, rel=0.03)
        assert 115.0 < s.duration < 135.0
        assert s.platform == "pedestrian"
        assert s.has_ground_truth and 0.9 < s.valid.mean() <= 1.0
        assert s.meta["gaps"] == []
        # gravity where the phone is still is ~g in m/s^2 (iOS converted from -g); running lifts
        # the mean |accel| well above it, never below
        g = estimate_gravity(s.t, s.accel, s.gyro)
        assert 9.3 < g.value < 10.2 if g.source == "quasi-static" else 9.5 < g.value < 30.0
        assert np.linalg.norm(s.accel, axis=1).mean() > 0.97 * 9.81
        assert np.allclose(np.linalg.norm(s.device_q, axis=1), 1.0, atol=1e-9)
    assert by["Thibaud_Nexus5_NoDist_FrontPocket"].meta["carrying_mode"] == "front_pocket"
    assert by["Thibaud_iPhone5_NoDist_Swinging"].meta["carrying_mode"] == "swinging"
    assert by["Thibaud_Nexus5_NoDist_Texting"].meta["device"] == "LGE Nexus 5"
    assert by["Thibaud_Nexus5_NoDist_Texting"].meta["subject"] == "Thibaud"


def test_real_recordings_pass_readme_checks(tyrex_root, capsys):
    for seq in tyrex.read(tyrex_root):
        r = reader_checks(seq)
        with capsys.disabled():
            print(f"\n{seq.name}: " + ", ".join(f"{k}={v:.3f}" for k, v in r.items()))
        assert 0.85 <= r["accel_corr"] <= 0.99
        # running: ~3 rad/s of fast swing differentiated from 60 Hz mocap rotations blurs the
        # reference rate (0.89 on both running recordings); means still agree to 1 %
        assert r["gyro_corr"] >= (0.85 if seq.meta["carrying_mode"].startswith("running") else 0.9)
        assert r["gyro_mean_phone"] == pytest.approx(r["gyro_mean_mocap"], rel=0.05)
        assert r["axes_angle_deg"] < 8.0


def test_real_device_orientation_agrees_with_gravity(tyrex_root):
    """device_q is world-from-phone: its world up seen in the phone frame matches slow accel."""
    for seq in tyrex.read(tyrex_root):
        up = frames.to_scipy(seq.device_q).inv().apply([0.0, 0.0, 1.0])
        a = _lowpass(seq.accel, seq.rate_hz, 0.5)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        assert np.mean(np.sum(up * a, axis=1)) > 0.9


def test_real_uncalibrated_gyro_option(tyrex_root):
    seq_dir = tyrex_root / "datasets/android/Thibaud_Nexus5_NoDist_Texting"
    cal = tyrex.read(seq_dir)[0]
    raw = tyrex.read(seq_dir, gyro="uncalibrated")[0]
    assert raw.meta["gyro_source"] == "gyroscope.txt"
    n = min(len(cal), len(raw))
    bias = np.median(raw.gyro[-n // 2:] - cal.gyro[-n // 2:], axis=0)
    assert 1e-4 < np.linalg.norm(bias) < 0.2  # a real turn-on bias, not identical streams


# ---- synthetic recordings in the upstream layout ----------------------------------------

def write_android(root: Path, name="Alice_Nexus5_NoDist_RunningHand", n=600, rate=200.0, mocap=True, offset=0.5):
    d = root / "datasets" / "android" / name
    d.mkdir(parents=True)
    t = 0.1 + np.arange(n) / rate
    acc = np.column_stack([np.zeros(n), np.zeros(n), 9.81 + 0.1 * np.sin(2 * np.pi * 2 * t)])
    gyr = np.column_stack([np.zeros(n), np.zeros(n), 0.3 * np.ones(n)])
    yaw = 0.3 * t
    rv = np.column_stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2), np.zeros(n)])
    np.savetxt(d / "accelerometer.txt", np.column_stack([t, acc]))
    np.savetxt(d / "gyroscope-calibrated.txt", np.column_stack([t, gyr]))
    np.savetxt(d / "gyroscope.txt", np.column_stack([t, gyr + 0.01, np.full((n, 3), 0.01)]))
    np.savetxt(d / "rotation-vector.txt", np.column_stack([t, rv]))
    (d / "record.properties").write_text("[Device]\nManufacturer = LGE\nModel = Nexus 5\n")
    (d / "timeAlignment.txt").write_text(f"{offset:.7e}\n")
    if mocap:
        write_mocap(root, name, t[-1], offset)
    return d


def write_mocap(root: Path, name: str, t_end: float, offset: float, file_stem: str | None = None):
    """Qualisys .mat: a circle of radius 1 m, yaw 0.3 (t - offset), ten lost frames."""
    k = int((t_end + offset + 1) * MOCAP_RATE)
    tm = np.arange(k) / MOCAP_RATE
    R = frames.yaw_rotation(0.3 * (tm - offset))
    P = np.vstack([1000 * np.cos(tm), 1000 * np.sin(tm), 1200 * np.ones(k)])
    P[:, 100:110] = np.nan
    Rf = R.transpose(0, 2, 1).reshape(k, 9).T  # column-major per frame
    Rf[:, 100:110] = np.nan
    (root / "datasets" / "qualisys").mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(root / "datasets" / "qualisys" / f"{file_stem or name}.mat",
                     {file_stem or name: {"FrameRate": MOCAP_RATE, "Frames": float(k),
                                          "RigidBodies": {"Name": "phone", "Positions": P, "Rotations": Rf}}})


def test_synthetic_android_reads_with_mocap(tmp_path):
    d = write_android(tmp_path)
    (s,) = tyrex.read(tmp_path)
    assert s.meta["carrying_mode"] == "running_hand" and s.meta["subject"] == "Alice"
    assert s.rate_hz == pytest.approx(200.0)
    # lost mocap frames become invalid, not zeros; the rest is exact
    assert (~s.valid).any() and s.valid.mean() > 0.9
    assert np.isnan(s.gt_p[~s.valid]).all()
    t_m = s.t[s.valid] + 0.5
    assert np.allclose(s.gt_p[s.valid, 0], np.cos(t_m), atol=1e-3)
    yaw = frames.yaw_of(frames.quat_to_rotmat(s.gt_q[s.valid]))
    assert np.allclose(np.unwrap(yaw), 0.3 * s.t[s.valid], atol=1e-6)
    # rotation vector x y z w order: device yaw follows 0.3 t
    assert np.allclose(np.unwrap(frames.yaw_of(frames.quat_to_rotmat(s.device_q))), 0.3 * s.t, atol=1e-6)
    assert tyrex.detect(d) and tyrex.read(d)[0].name == s.name


def test_synthetic_without_mocap_has_no_ground_truth(tmp_path):
    write_android(tmp_path, mocap=False)
    (s,) = tyrex.read(tmp_path)
    assert not s.has_ground_truth and s.meta["ground_truth"] is None


def test_synthetic_gap_is_reported_not_fatal(tmp_path):
    d = write_android(tmp_path)
    a = np.loadtxt(d / "accelerometer.txt")
    np.savetxt(d / "accelerometer.txt", np.vstack([a[:200], a[300:]]))
    (s,) = tyrex.read(tmp_path)
    assert [g["sensor"] for g in s.meta["gaps"]] == ["accelerometer"]
    assert s.meta["gaps"][0]["length_s"] == pytest.approx(101 / 200.0, abs=1e-6)


def write_ios(root: Path, name="Bob_iPhone5_NoDist_BackPocket", n=300):
    d = root / "datasets" / "ios" / name
    d.mkdir(parents=True)
    boot = 5000.0
    t = boot + 0.2 + np.arange(n) / 100.0
    np.savetxt(d / "accelerometer.txt", np.column_stack([t, np.zeros(n), np.zeros(n), -np.ones(n)]))
    np.savetxt(d / "gyroscope.txt", np.column_stack([t, np.zeros((n, 3))]))
    np.savetxt(d / "attitude.txt", np.column_stack([t, np.ones(n), np.zeros((n, 3))]))
    (d / "description.txt").write_text(f"[Time]\nBootTime = {boot}")
    (d / "timeAlignment.txt").write_text("0.0\n")
    return d


def test_ios_units_and_boot_time(tmp_path):
    write_ios(tmp_path)
    (s,) = tyrex.read(tmp_path)
    assert s.t[0] == pytest.approx(0.2)
    assert np.allclose(s.accel, [0.0, 0.0, 9.80665])
    assert s.meta["os"] == "ios" and s.meta["carrying_mode"] == "back_pocket"


def _edit(path: Path, fn):
    a = np.loadtxt(path)
    np.savetxt(path, fn(a))


def _poke(a, row, col, value):
    a = a.copy()
    a[row, col] = value
    return a


BAD_CASES = {
    "missing file": (lambda d: (d / "gyroscope-calibrated.txt").unlink(), "gyroscope-calibrated"),
    "wrong column count": (lambda d: _edit(d / "accelerometer.txt", lambda a: a[:, :3]), "accelerometer"),
    "NaN": (lambda d: _edit(d / "accelerometer.txt", lambda a: _poke(a, 50, 2, np.nan)), "accelerometer"),
    "Inf": (lambda d: _edit(d / "gyroscope-calibrated.txt", lambda a: _poke(a, 7, 1, np.inf)), "gyroscope-calibrated"),
    "non-increasing time": (lambda d: _edit(d / "accelerometer.txt", lambda a: np.vstack([a[:100], a[99:]])), "accelerometer.time"),
    "g units": (lambda d: _edit(d / "accelerometer.txt", lambda a: np.column_stack([a[:, 0], a[:, 1:] / 9.81])), "accelerometer"),
    "deg/s gyro": (lambda d: _edit(d / "gyroscope-calibrated.txt", lambda a: np.column_stack([a[:, 0], a[:, 1:] * 0 + 200.0])), "gyro"),
    "non-unit quaternion": (lambda d: _edit(d / "rotation-vector.txt", lambda a: np.column_stack([a[:, 0], a[:, 1:5] * 1.5, a[:, 5]])), "quaternion"),
    "bad offset": (lambda d: (d / "timeAlignment.txt").write_text("soon\n"), "timeAlignment"),
    "bad mocap shape": (lambda d: scipy.io.savemat(d.parent.parent / "qualisys" / f"{d.name}.mat",
                                                  {d.name: {"FrameRate": 60.0, "RigidBodies": {"Positions": np.zeros((3, 50)), "Rotations": np.zeros((3, 50))}}}),
                        "RigidBodies.Rotations"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_files_raise_one_clear_error(tmp_path, case):
    d = write_android(tmp_path)
    damage, field = BAD_CASES[case]
    damage(d)
    with pytest.raises(DataFormatError) as info:
        tyrex.read(tmp_path)
    msg = str(info.value)
    assert f"field '{field}'" in msg and "\n" not in msg
    assert d.name in msg and str(tmp_path) in msg  # names the file (or the recording folder)


def write_running(root: Path, name="Carol_Nexus5_NoDist_RunningHand", n=2400, rate=200.0, amplitude=22.0):
    """Running in hand: specific force swinging +-22 m/s^2 about gravity at 2.8 Hz, so |accel|
    has a median of ~24 m/s^2 (real running-in-hand recordings reach 23.5) with correct units."""
    d = write_android(root, name=name, n=n, rate=rate)
    t = np.loadtxt(d / "accelerometer.txt")[:, 0]
    w = 2 * np.pi * 2.8 * t
    acc = np.column_stack([amplitude * np.cos(w), np.zeros(n), 9.81 + amplitude * np.sin(w)])
    np.savetxt(d / "accelerometer.txt", np.column_stack([t, acc]))
    return d


def test_running_recording_with_correct_units_is_read(tmp_path):
    d = write_running(tmp_path)
    (s,) = tyrex.read(d)
    assert np.median(np.linalg.norm(s.accel, axis=1)) > 22.0  # the old median check rejected this
    g = estimate_gravity(s.t, s.accel, s.gyro)
    assert g.source == "mean magnitude" and g.value > 9.81
    # the same motion in units of g is still caught
    a = np.loadtxt(d / "accelerometer.txt")
    np.savetxt(d / "accelerometer.txt", np.column_stack([a[:, 0], a[:, 1:] / 9.81]))
    with pytest.raises(DataFormatError, match="gravity estimated"):
        tyrex.read(d)


def write_upstream_tree(root: Path) -> dict:
    """A small tree shaped like the whole upstream set: recordings of both phones, calibration
    folders, a stray folder, an ``_old`` variant, a folder whose mocap file differs in case,
    a running recording and one broken recording."""
    write_android(root, name="Alice_Nexus5_NoDist_Texting")
    write_android(root, name="Alice_Nexus5_NoDist_Texting_old")
    write_running(root)
    calib = write_android(root, name="calib_acc_Nexus5_d1", mocap=False)
    (calib / "timeAlignment.txt").unlink()
    (root / "datasets" / "ios" / "calib_gyr_iPhone5_d2").mkdir(parents=True)
    np.savetxt(root / "datasets" / "ios" / "calib_gyr_iPhone5_d2" / "accelerometer.txt", np.zeros((5, 4)))
    (root / "datasets" / "android" / "figures").mkdir()
    d = write_ios(root, name="Bob_iPhone5_NoDist_Backpocket")
    write_mocap(root, d.name, 3.2, 0.0, file_stem="Bob_iPhone5_NoDist_BackPocket")
    broken = write_android(root, name="Dave_Nexus5_NoDist_Phoning")
    _edit(broken / "accelerometer.txt", lambda a: _poke(a, 50, 2, np.nan))
    return {"read": {"Alice_Nexus5_NoDist_Texting", "Alice_Nexus5_NoDist_Texting_old", "Bob_iPhone5_NoDist_Backpocket",
                     "Carol_Nexus5_NoDist_RunningHand"},
            "not_recordings": {"calib_acc_Nexus5_d1", "calib_gyr_iPhone5_d2", "figures"},
            "failed": {"Dave_Nexus5_NoDist_Phoning"}}


def test_whole_upstream_tree_reads_every_recording_and_reports_the_rest(tmp_path):
    from xionet_sim.data.formats import FAILED, read_dataset

    want = write_upstream_tree(tmp_path)
    with pytest.raises(DataFormatError, match="Dave_Nexus5_NoDist_Phoning"):
        tyrex.read(tmp_path)  # the strict reader stops at the broken one
    got = read_dataset(tyrex, tmp_path)
    by = {s.name: s for s in got.sequences}
    assert set(by) == want["read"]
    assert {Path(s.path).name for s in got.skipped if s.kind == NOT_A_RECORDING} == want["not_recordings"]
    assert [(Path(s.path).name, s.kind) for s in got.failed] == [("Dave_Nexus5_NoDist_Phoning", FAILED)]
    assert "Dave_Nexus5_NoDist_Phoning" in got.failed[0].reason and "'accelerometer'" in got.failed[0].reason
    back = by["Bob_iPhone5_NoDist_Backpocket"]
    assert back.has_ground_truth and back.meta["carrying_mode"] == "back_pocket"
    assert any("case-insensitively" in n and "BackPocket.mat" in n for n in back.meta["notes"])
    old = by["Alice_Nexus5_NoDist_Texting_old"]
    assert old.meta["carrying_mode"] == "texting" and old.meta["variant"] == "old"
    assert by["Carol_Nexus5_NoDist_RunningHand"].meta["carrying_mode"] == "running_hand"
    assert got.summary() == "read 4 sequence(s); skipped 3 item(s) that are not recordings and 1 recording(s) that failed"


def test_data_info_and_convert_take_the_upstream_tree(tmp_path, capsys):
    import json

    from xionet_sim.cli import main
    from xionet_sim.data.store import DatasetStore

    want = write_upstream_tree(tmp_path / "up")
    assert main(["data", "info", str(tmp_path / "up")]) == 0
    out = capsys.readouterr().out
    assert "total: 4 sequence(s)" in out and "calib_acc_Nexus5_d1" in out and "Dave_Nexus5_NoDist_Phoning" in out
    assert "note: Bob_iPhone5_NoDist_Backpocket: motion capture matched case-insensitively" in out
    assert main(["data", "info", "--strict", "--json", str(tmp_path / "up")]) == 2
    assert json.loads(capsys.readouterr().out)["totals"]["sequences"] == 4
    assert main(["data", "convert", "--from", "tyrex", str(tmp_path / "up"), str(tmp_path / "store")]) == 0
    assert {s.name for s in DatasetStore(tmp_path / "store")} == want["read"]


def test_ios_gyro_bias_implied_by_the_attitude_is_removed(tmp_path):
    """iOS's gyroscope.txt is raw while its attitude is from a bias-compensated gyro: the
    default read removes the bias the attitude implies, ``gyro='uncalibrated'`` keeps it."""
    d = write_ios(tmp_path, n=600)
    t = np.loadtxt(d / "gyroscope.txt")[:, 0]
    rate, bias = np.array([0.1, -0.3, 0.5]), np.array([0.11, -0.025, 0.012])
    q = frames.from_scipy(Rotation.from_rotvec(np.outer(t - t[0], rate)))
    np.savetxt(d / "gyroscope.txt", np.column_stack([t, np.tile(rate + bias, (len(t), 1))]))
    np.savetxt(d / "attitude.txt", np.column_stack([t, q]))
    (cal,) = tyrex.read(tmp_path)
    np.testing.assert_allclose(cal.meta["gyro_bias_removed"], bias, atol=1e-6)
    np.testing.assert_allclose(cal.gyro, np.tile(rate, (len(cal), 1)), atol=1e-6)
    (raw,) = tyrex.read(tmp_path, gyro="uncalibrated")
    np.testing.assert_allclose(raw.gyro, np.tile(rate + bias, (len(raw), 1)), atol=1e-9)
    assert "gyro_bias_removed" not in raw.meta and raw.meta["gyro_source"] == "gyroscope.txt"


def test_real_ios_gyro_bias_agrees_with_the_motion_capture(tyrex_root):
    """On the shared iPhone 5 recordings the bias the phone's attitude implies (~0.11 rad/s about
    x) is that of the gyro against the motion capture within ~0.03 rad/s: after removing it
    the mean rate error is under 0.04 rad/s (0.02-0.03 measured; it was 0.1)."""
    for seq in tyrex.read(tyrex_root):
        if seq.meta["os"] != "ios":
            continue
        removed = np.array(seq.meta["gyro_bias_removed"])
        assert 0.05 < np.linalg.norm(removed) < 0.3, seq.name
        ok = seq.valid[:-1] & seq.valid[1:]
        w_gt = frames.body_rates(np.where(seq.valid[:, None], np.nan_to_num(seq.gt_q), [1.0, 0.0, 0.0, 0.0]), seq.t)
        # the mean: a per-sample median of rates differentiated from 60 Hz mocap is skewed by
        # the fast swing of running (RunningPocket: 0.11 on y, against a mean of 0.017)
        left = (0.5 * (seq.gyro[:-1] + seq.gyro[1:]) - w_gt)[ok].mean(axis=0)
        assert np.linalg.norm(left) < 0.04, (seq.name, left)
