"""RoNIN reader/writer on small files written in RoNIN's published layout."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import make_sequence
from scipy.spatial.transform import Rotation

from xionet_sim import frames
from xionet_sim.data.formats import detect_format, ronin
from xionet_sim.errors import DataFormatError, SequenceError, StoreError

N = 1200
RATE = 200.0


def _wxyz(rot: Rotation) -> np.ndarray:
    return rot.as_quat()[:, [3, 0, 1, 2]] if rot.as_quat().ndim == 2 else rot.as_quat()[[3, 0, 1, 2]]


def write_raw(seq_dir: Path, seed=0, start_frame=100, **info_changes):
    """A RoNIN sequence with non-trivial calibration, the way RoNIN's release stores it."""
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(N) / RATE
    phone_true = Rotation.from_euler("zyx", np.column_stack([0.4 * (t - t[0]), 0.2 * np.sin(t), 0.1 * np.cos(t)]))
    world_offset = Rotation.from_euler("z", 1.1)  # game_rv has an arbitrary yaw
    game_rv = world_offset * phone_true
    gyro_true = 0.02 * rng.standard_normal((N, 3)) + [0.0, 0.0, 0.4]
    accel_true = 0.1 * rng.standard_normal((N, 3)) + [0.0, 0.0, 9.81]
    bias_g, bias_a, scale_a = np.array([0.01, -0.02, 0.005]), np.array([0.1, -0.05, 0.2]), np.array([1.01, 0.99, 1.002])
    acce_raw = accel_true / scale_a + bias_a
    gyro_raw = gyro_true + bias_g
    tango_body = Rotation.from_euler("z", (0.4 * (t - t[0]) + 0.3)[:, None])
    align = Rotation.from_euler("x", 0.5)  # tango device -> body
    tango_ori = tango_body * align
    start_cal = tango_ori[0].inv() * phone_true[0]
    pos = np.column_stack([np.cos(t), np.sin(t), 0.01 * t])
    seq_dir.mkdir(parents=True)
    with h5py.File(seq_dir / "data.hdf5", "w") as f:
        f["synced/time"] = t
        f["synced/gyro_uncalib"] = gyro_raw
        f["synced/gyro"] = gyro_true
        f["synced/acce"] = acce_raw
        f["synced/magnet"] = np.zeros((N, 3))
        f["synced/game_rv"] = _wxyz(game_rv)
        f["synced/rv"] = _wxyz(game_rv)
        f["synced/grav"] = np.tile([0, 0, 9.81], (N, 1))
        f["synced/linacce"] = np.zeros((N, 3))
        f["pose/tango_pos"] = pos
        f["pose/tango_ori"] = _wxyz(tango_ori)
    info = {"device": "asus4", "type": "annotated", "imu_init_gyro_bias": bias_g.tolist(),
            "imu_end_gyro_bias": bias_g.tolist(), "imu_acce_bias": bias_a.tolist(), "imu_acce_scale": scale_a.tolist(),
            "start_calibration": _wxyz(start_cal).tolist(), "align_tango_to_body": _wxyz(align).tolist(),
            "start_frame": start_frame, "grv_ori_error": 3.0, "ekf_ori_error": 4.0, "gyro_integration_error": 5.0}
    info.update(info_changes)
    (seq_dir / "info.json").write_text(json.dumps(info))
    return {"t": t, "gyro": gyro_true, "accel": accel_true, "phone": phone_true, "body": tango_body, "pos": pos,
            "game_rv": game_rv, "start": start_frame}


def test_reader_applies_calibration_like_ronin(tmp_path):
    truth = write_raw(tmp_path / "a001_1")
    assert detect_format(tmp_path) == "ronin"
    (s,) = ronin.read(tmp_path)
    k = truth["start"]
    assert len(s) == N - k and s.t[0] == truth["t"][k]
    np.testing.assert_allclose(s.gyro, truth["gyro"][k:], atol=1e-12)
    np.testing.assert_allclose(s.accel, truth["accel"][k:], atol=1e-12)
    np.testing.assert_allclose(s.body_p, truth["pos"][k:])
    # phone attitude re-anchored to the Tango frame equals the true phone attitude
    err = (frames.to_scipy(s.gt_q).inv() * truth["phone"][k:]).magnitude()
    assert err.max() < 1e-9
    err_b = (frames.to_scipy(s.body_q).inv() * truth["body"][k:]).magnitude()
    assert err_b.max() < 1e-9
    assert s.target_p is s.body_p and s.gt_p is None
    assert s.meta["device"] == "asus4" and s.platform == "pedestrian"


def test_start_frame_can_be_kept(tmp_path):
    write_raw(tmp_path / "a001_1")
    (s,) = ronin.read(tmp_path / "a001_1", use_start_frame=False)
    assert len(s) == N


def test_round_trip_writer_reader(tmp_path):
    seq = make_sequence(n=800, seed=3, name="sim_walk")
    rot_w = frames.from_scipy(Rotation.from_euler("z", 0.7))
    seq = seq.replace(device_q=frames.quat_multiply(np.broadcast_to(rot_w, seq.gt_q.shape), seq.gt_q),
                      body_p=seq.gt_p + [0.0, 0.0, 1.0], body_q=seq.gt_q)
    ronin.write([seq], tmp_path / "out", splits={"sim_walk": "val"})
    assert (tmp_path / "out" / "list_val.txt").read_text().split() == ["sim_walk"]
    (back,) = ronin.read(tmp_path / "out")
    assert back.meta["split"] == "val"
    for name in ("t", "gyro", "accel", "body_p"):
        np.testing.assert_allclose(getattr(back, name), getattr(seq, name), atol=1e-12, err_msg=name)
    for name in ("gt_q", "body_q", "device_q"):
        err = (frames.to_scipy(getattr(back, name)).inv() * frames.to_scipy(getattr(seq, name))).magnitude()
        assert err.max() < 1e-9, name
    info = json.loads((tmp_path / "out" / "sim_walk" / "info.json").read_text())
    assert info["imu_acce_scale"] == [1.0, 1.0, 1.0] and info["grv_ori_error"] == 0.0
    with h5py.File(tmp_path / "out" / "sim_walk" / "data.hdf5") as f:
        assert set(f["synced"]) == {"time", "gyro", "gyro_uncalib", "acce", "magnet", "game_rv", "rv", "grav", "linacce"}
        assert set(f["pose"]) == {"tango_pos", "tango_ori", "ekf_ori"}
        # RoNIN's gravity channel is the specific force of gravity in the device frame
        np.testing.assert_allclose(np.linalg.norm(f["synced/grav"][()], axis=1), 9.81)


def test_writer_refuses_invalid_ground_truth_and_leaves_nothing(tmp_path):
    good = make_sequence(n=400, name="good")
    bad = make_sequence(n=400, name="bad")
    valid = np.ones(400, bool)
    valid[100:120] = False
    gt_p = bad.gt_p.copy()
    gt_p[~valid] = np.nan
    bad = bad.replace(gt_p=gt_p, gt_valid=valid)
    with pytest.raises(SequenceError, match="gt_p"):
        ronin.write([good, bad], tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_existing_output(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x").write_text("keep me")
    with pytest.raises(StoreError, match="not empty"):
        ronin.write([make_sequence(n=300)], tmp_path / "out")
    assert (tmp_path / "out" / "x").read_text() == "keep me"


def _h5_edit(key, fn):
    def damage(d: Path):
        with h5py.File(d / "data.hdf5", "a") as f:
            value = f[key][()]
            del f[key]
            new = fn(value)
            if new is not None:
                f[key] = new
    return damage


def _info_edit(fn):
    def damage(d: Path):
        info = json.loads((d / "info.json").read_text())
        fn(info)
        (d / "info.json").write_text(json.dumps(info))
    return damage


def _poke(v, value, row=50, col=1):
    v = v.copy()
    v[row, col] = value
    return v


BAD = {
    "missing info.json": (lambda d: (d / "info.json").unlink(), "info.json", None),
    "missing dataset": (_h5_edit("synced/acce", lambda v: None), "data.hdf5", "synced/acce"),
    "missing calibration field": (_info_edit(lambda i: i.pop("imu_acce_bias")), "info.json", "imu_acce_bias"),
    "wrong shape": (_h5_edit("synced/gyro_uncalib", lambda v: v[:, :2]), "data.hdf5", "synced/gyro_uncalib"),
    "wrong length": (_h5_edit("pose/tango_pos", lambda v: v[:-5]), "data.hdf5", "pose/tango_pos"),
    "NaN": (_h5_edit("synced/acce", lambda v: _poke(v, np.nan)), "data.hdf5", "synced/acce"),
    "Inf": (_h5_edit("synced/gyro_uncalib", lambda v: _poke(v, np.inf)), "data.hdf5", "synced/gyro_uncalib"),
    "non-increasing time": (_h5_edit("synced/time", lambda v: np.concatenate([v[:300], v[299:-1]])), "data.hdf5", "synced/time"),
    "g units": (_info_edit(lambda i: i.update(imu_acce_scale=[0.102, 0.102, 0.102])), "data.hdf5", "accel"),
    "deg/s gyro": (_h5_edit("synced/gyro_uncalib", lambda v: v * 180.0 / np.pi * 2.0), "data.hdf5", "gyro"),
    "non-unit quaternion": (_h5_edit("synced/game_rv", lambda v: v * 1.2), "data.hdf5", "synced/game_rv"),
    "bad start_frame": (_info_edit(lambda i: i.update(start_frame=10**6)), "info.json", "start_frame"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_files_raise_one_clear_error(tmp_path, case):
    d = tmp_path / "a002_1"
    write_raw(d)
    damage, fname, field = BAD[case]
    damage(d)
    with pytest.raises(DataFormatError) as info:
        ronin.read(tmp_path)
    msg = str(info.value)
    assert "\n" not in msg and fname in msg and str(d) in msg
    if field:
        assert f"field '{field}'" in msg


def _ronin_gyro_integration(ts, gyro, init_q):
    """RoNIN's ``data_utils.gyro_integration``, transcribed: first-order steps of q_dot = 0.5 Omega(w) q."""
    out = np.zeros((gyro.shape[0], 4))
    out[0] = init_q
    for i in range(1, gyro.shape[0]):
        w = gyro[i - 1]
        omega = 0.5 * np.array([[0, -w[0], -w[1], -w[2]], [w[0], 0, w[2], -w[1]],
                                [w[1], -w[2], 0, w[0]], [w[2], w[1], -w[0], 0]])
        out[i] = out[i - 1] + omega @ out[i - 1] * (ts[i] - ts[i - 1])
        out[i] /= np.linalg.norm(out[i])
    return out


def _ronin_load(seq_dir: Path, max_ori_error=20.0, grv_only=False):
    """RoNIN's ``select_orientation_source`` + ``GlobSpeedSequence.load``, with scipy quaternions."""
    info = json.loads((seq_dir / "info.json").read_text())
    ori_errors = np.array([info["gyro_integration_error"], info["grv_ori_error"], info["ekf_ori_error"]])
    names = ["gyro_integration", "game_rv", "ekf"]
    with h5py.File(seq_dir / "data.hdf5", "r") as f:
        sources = {"game_rv": np.copy(f["synced/game_rv"]), "ekf": np.copy(f["pose/ekf_ori"])}
        sources["gyro_integration"] = _ronin_gyro_integration(
            np.copy(f["synced/time"]), f["synced/gyro_uncalib"][()] - np.array(info["imu_init_gyro_bias"]), sources["game_rv"][0])
        min_id = 1 if grv_only or ori_errors[1] < max_ori_error else int(np.argmin(ori_errors))
        gyro = f["synced/gyro_uncalib"][()] - np.array(info["imu_init_gyro_bias"])
        acce = np.array(info["imu_acce_scale"]) * (f["synced/acce"][()] - np.array(info["imu_acce_bias"]))
        init_tango_ori = f["pose/tango_ori"][0]

    def anchor(ori):
        rot = Rotation.from_quat(ori[:, [1, 2, 3, 0]])
        init = Rotation.from_quat(init_tango_ori[[1, 2, 3, 0]]) * Rotation.from_quat(np.array(info["start_calibration"])[[1, 2, 3, 0]])
        return init * rot[0].inv() * rot

    return info, names[min_id], {k: anchor(v) for k, v in sources.items()}, gyro, acce


def test_export_info_holds_the_true_biases_and_measured_orientation_errors(tmp_path):
    """A biased sensor with a drifting game rotation vector, exported and read back the way
    RoNIN's own loader reads it: the calibration keys remove the true biases, and each
    orientation error is what that source really is against the true attitude."""
    n = 1200
    base = make_sequence(n=n, seed=4, name="sim_biased")
    frac = np.linspace(0.0, 1.0, n)[:, None]
    gyro_bias = np.array([0.01, -0.008, 0.003]) + 2e-4 * frac
    accel_bias = np.array([0.05, -0.03, 0.08]) + 1e-3 * frac
    drift_deg = 3.0
    world = Rotation.from_euler("z", 0.9)  # game_rv's arbitrary yaw
    truth = Rotation.from_quat(base.gt_q[:, [1, 2, 3, 0]])
    device = world * truth * Rotation.from_euler("z", np.radians(drift_deg) * frac)
    seq = base.replace(gyro=base.gyro + gyro_bias, accel=base.accel + accel_bias,
                       device_q=_wxyz(device), body_p=base.gt_p, body_q=base.gt_q,
                       extras={"gt_gyro_bias": gyro_bias, "gt_accel_bias": accel_bias})
    ronin.write([seq], tmp_path / "out")
    info, source, oris, gyro, acce = _ronin_load(tmp_path / "out" / "sim_biased")
    np.testing.assert_allclose(info["imu_init_gyro_bias"], gyro_bias[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(info["imu_end_gyro_bias"], gyro_bias[-1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(info["imu_acce_bias"], accel_bias[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(gyro, base.gyro + (gyro_bias - gyro_bias[0]), atol=1e-12)
    np.testing.assert_allclose(acce, base.accel + (accel_bias - accel_bias[0]), atol=1e-12)
    measured = {k: float(np.degrees((truth.inv() * oris[k]).magnitude()).max()) for k in oris}
    assert measured["game_rv"] == pytest.approx(drift_deg, abs=1e-6)
    assert info["grv_ori_error"] == pytest.approx(measured["game_rv"], abs=1e-5)
    assert info["gyro_integration_error"] == pytest.approx(measured["gyro_integration"], abs=1e-5)
    assert info["gyro_integration_error"] > 0.01  # white gyro noise integrated: not free
    assert info["ekf_ori_error"] == pytest.approx(measured["ekf"], abs=1e-5) and measured["ekf"] < 1e-6
    assert source == "game_rv"  # under RoNIN's max_ori_error of 20 degrees
    # a drift beyond RoNIN's limit sends its loader to the source with the smallest stated error
    bad = seq.replace(name="sim_drifting", device_q=_wxyz(world * truth * Rotation.from_euler("z", np.radians(25.0) * frac)))
    ronin.write([bad], tmp_path / "out2")
    info2, source2, oris2, _, _ = _ronin_load(tmp_path / "out2" / "sim_drifting")
    assert info2["grv_ori_error"] == pytest.approx(25.0, abs=1e-5) and source2 == "ekf"
    assert np.degrees((truth.inv() * oris2[source2]).magnitude()).max() < 1e-6
