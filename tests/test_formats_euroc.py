"""ASL/EuRoC reader on small recordings written from the published format (headers as EuRoC and
TUM-VI ship them, nanosecond timestamps near 1.4e18, EuRoC-style sensor.yaml), never with the
reader's own code: the IMU readings are computed analytically from a known trajectory, so the
tests check the reader's conventions (w-first quaternions, world-from-sensor, units, clocks)
against physics rather than against itself."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xionet_sim import frames
from xionet_sim.cli import main
from xionet_sim.data import formats
from xionet_sim.data.formats import FAILED, NOT_A_RECORDING, detect_format, euroc
from xionet_sim.data.sequence import validate
from xionet_sim.data.store import DatasetStore
from xionet_sim.errors import ConfigError, DataFormatError

IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
STATE_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
                "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
                "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")
POSE_HEADER = "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"
LEICA_HEADER = "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m]"

T0_NS = 1403636579758555392
"""MH_01_easy's first imu0 timestamp: float64 holds it only to 256 ns."""
G_UP = np.array([0.0, 0.0, frames.GRAVITY])

# the trajectory: a level circle at constant yaw rate, the IMU heading along the velocity and
# rolled by a fixed angle (so every quaternion component is non-zero and the axes matter)
RADIUS, YAW_RATE, ROLL = 2.0, 0.5, np.radians(12.0)
CENTER = np.array([1.0, -0.5, 1.2])
GYRO_BIAS = np.array([-0.002, 0.021, 0.078])
ACCEL_BIAS = np.array([-0.025, 0.136, 0.075])

EUROC_IMU_YAML = """#Default imu sensor yaml file
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro "white noise" )
gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 2.0000e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel "white noise" )
accelerometer_random_walk: 3.0000e-3    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )
"""

VICON_T_BS = np.array([[0.33638, -0.01749, 0.94156, 0.06901],
                       [-0.02078, -0.99972, -0.01114, -0.02781],
                       [0.94150, -0.01582, -0.33665, -0.12395],
                       [0.0, 0.0, 0.0, 1.0]])
"""EuRoC V1_01_easy's vicon0/sensor.yaml T_BS (marker body in the IMU/body frame)."""
LEICA_T_BS = np.array([[1.0, 0.0, 0.0, 7.48903e-02], [0.0, 1.0, 0.0, -1.84772e-02],
                       [0.0, 0.0, 1.0, -1.20209e-01], [0.0, 0.0, 0.0, 1.0]])
"""EuRoC MH_01_easy's leica0/sensor.yaml T_BS (the prism in the body frame)."""


def truth(t):
    """Analytic IMU pose (world-from-IMU), velocity, acceleration, gyro and specific force."""
    t = np.asarray(t, dtype=float)
    ang = YAW_RATE * t
    c, s = np.cos(ang), np.sin(ang)
    p = CENTER + RADIUS * np.stack([c, s, np.zeros_like(t)], axis=1)
    v = RADIUS * YAW_RATE * np.stack([-s, c, np.zeros_like(t)], axis=1)
    a = -RADIUS * YAW_RATE ** 2 * np.stack([c, s, np.zeros_like(t)], axis=1)
    rot = Rotation.from_rotvec(np.outer(ang + np.pi / 2, [0.0, 0.0, 1.0])) * Rotation.from_rotvec([ROLL, 0.0, 0.0])
    q = rot.as_quat()[:, [3, 0, 1, 2]]  # scipy is x,y,z,w; files are w,x,y,z
    gyro = rot.inv().apply(np.tile([0.0, 0.0, YAW_RATE], (len(t), 1)))  # body rate = R^T omega_world
    accel = rot.inv().apply(a + G_UP)  # specific force = R^T (a - g), g = -9.81 z
    return {"p": p, "q": q, "v": v, "a": a, "gyro": gyro, "accel": accel, "rot": rot}


def imu_stamps(n=2000, seed=0):
    """200 Hz nanosecond stamps with a few microseconds of integer jitter, as real logs have."""
    jitter = np.random.default_rng(seed).integers(-2000, 2001, n)
    jitter[0] = 0
    return T0_NS + np.arange(n, dtype=np.int64) * 5_000_000 + jitter


def seconds(ns):
    return (np.asarray(ns, dtype=np.int64) - T0_NS) / 1e9  # exact: differences are small ints


def write_csv(path: Path, header: str, ns: np.ndarray, values: np.ndarray, fmt: str = "%.9f"):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as fh:
        fh.write(header + "\n")
        for k, row in zip(ns, values, strict=True):
            fh.write(f"{int(k)}," + ",".join(fmt % x for x in row) + "\n")


def write_yaml_T(path: Path, T: np.ndarray, comment: str):
    rows = ",\n         ".join(", ".join(f"{x:.5f}" for x in r) for r in T)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"sensor_type: visual-inertial\ncomment: {comment}\n\n# Sensor extrinsics wrt. the body-frame.\n"
                    f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{rows}]\n")


def write_sequence(root: Path, name="MH_01_easy", gt="state", n=2000, imu_yaml=True, accel_scale=1.0):
    """``root/<name>/mav0`` with imu0 and one ground-truth folder; returns the ``<name>`` folder."""
    mav0 = root / name / "mav0"
    ns = imu_stamps(n)
    tr = truth(seconds(ns))
    write_csv(mav0 / "imu0" / "data.csv", IMU_HEADER, ns, np.hstack([tr["gyro"], tr["accel"] * accel_scale]), "%.17g")
    if imu_yaml:
        (mav0 / "imu0" / "sensor.yaml").write_text(EUROC_IMU_YAML)
    span = ns[-1] - ns[0]
    if gt == "state":  # 200 Hz, offset half a sample, starting 0.5 s in and ending 0.5 s early
        g_ns = np.arange(ns[0] + 500_000_000 + 2_500_000, ns[-1] - 500_000_000, 5_000_000, dtype=np.int64)
        g = truth(seconds(g_ns))
        nb = len(g_ns)
        vals = np.hstack([g["p"], g["q"], g["v"], np.tile(GYRO_BIAS, (nb, 1)), np.tile(ACCEL_BIAS, (nb, 1))])
        write_csv(mav0 / "state_groundtruth_estimate0" / "data.csv", STATE_HEADER, g_ns, vals)
        write_yaml_T(mav0 / "state_groundtruth_estimate0" / "sensor.yaml", np.eye(4), "batch estimate")
    elif gt == "mocap":  # TUM-VI: 120 Hz, no sensor.yaml, and 0.3 s of lost tracking (rows absent)
        g_ns = ns[0] + np.round(np.arange(0, span / 1e9, 1 / 120.0) * 1e9).astype(np.int64)
        gs = seconds(g_ns)
        g_ns = g_ns[(gs < 4.0) | (gs > 4.3)]
        g = truth(seconds(g_ns))
        write_csv(mav0 / "mocap0" / "data.csv", POSE_HEADER, g_ns, np.hstack([g["p"], g["q"]]))
    elif gt == "vicon":  # marker-body pose T_RS = T_R,imu * T_BS (EuRoC Vicon rooms, 100 Hz)
        g_ns = np.arange(ns[0], ns[-1], 10_000_000, dtype=np.int64) + 1_234_567
        g = truth(seconds(g_ns))
        R_bs = Rotation.from_matrix(euroc.extrinsic_of({"T_BS": {"data": VICON_T_BS.ravel().tolist()}}, Path("x"))[:3, :3])
        rot_s = g["rot"] * R_bs
        p_s = g["p"] + g["rot"].apply(VICON_T_BS[:3, 3])
        write_csv(mav0 / "vicon0" / "data.csv", POSE_HEADER, g_ns, np.hstack([p_s, rot_s.as_quat()[:, [3, 0, 1, 2]]]))
        write_yaml_T(mav0 / "vicon0" / "sensor.yaml", VICON_T_BS, "Vicon Pose Data")
    elif gt == "leica":  # prism position at 20 Hz
        g_ns = np.arange(ns[0] + 100_000_000, ns[-1] - 100_000_000, 50_000_000, dtype=np.int64)
        g = truth(seconds(g_ns))
        prism = g["p"] + g["rot"].apply(LEICA_T_BS[:3, 3])
        write_csv(mav0 / "leica0" / "data.csv", LEICA_HEADER, g_ns, prism)
        write_yaml_T(mav0 / "leica0" / "sensor.yaml", LEICA_T_BS, "position measurement, Leica Nova MS503")
    return root / name


def same_rotation(q1, q2):
    return np.abs(np.abs(np.sum(q1 * q2, axis=1)) - 1.0).max()


# ---- conventions against physics --------------------------------------------------------

def test_state_groundtruth_conventions_match_the_physics_of_the_circle(tmp_path):
    seq_dir = write_sequence(tmp_path)
    [seq] = euroc.read(seq_dir)
    ns = imu_stamps()
    # nanoseconds parsed exactly: relative times to the nanosecond, not float64's 256 ns of 1.4e18
    np.testing.assert_array_equal(seq.t, seconds(ns))
    assert seq.meta["t0_ns"] == T0_NS and seq.t[0] == 0.0
    assert seq.name == "MH_01_easy" and seq.platform == "pedestrian" and seq.meta["dataset"] == "euroc"
    assert seq.rate_hz == pytest.approx(200.0, rel=1e-3)
    tr = truth(seq.t)
    np.testing.assert_allclose(seq.gyro, tr["gyro"], atol=1e-12)
    np.testing.assert_allclose(seq.accel, tr["accel"], atol=1e-12)

    ok = seq.valid
    gs = seq.t[ok]
    assert 0.85 < ok.mean() < 0.92 and gs[0] >= 0.5 and gs[-1] <= seq.t[-1] - 0.5
    assert np.isnan(seq.gt_p[~ok]).all() and np.isnan(seq.gt_q[~ok]).all()  # never zeros
    np.testing.assert_allclose(seq.gt_p[ok], tr["p"][ok], atol=1e-5)
    np.testing.assert_allclose(seq.gt_v[ok], tr["v"][ok], atol=1e-5)
    assert same_rotation(seq.gt_q[ok], tr["q"][ok]) < 1e-8

    # physics from the reader's own outputs: R^T (p'' + g_up) is the accelerometer, and the
    # body-frame rate R_k^T R_k+1 / dt is the gyro: only world-from-sensor, w-first gives both
    idx = np.flatnonzero(ok)[5:-5]
    acc_world = np.gradient(np.gradient(seq.gt_p, seq.t, axis=0), seq.t, axis=0)
    R = frames.quat_to_rotmat(seq.gt_q[idx])
    f = np.einsum("kji,kj->ki", R, acc_world[idx] + G_UP)
    np.testing.assert_allclose(f, seq.accel[idx], atol=2e-3)
    rot = frames.to_scipy(seq.gt_q[idx])
    w = (rot[:-1].inv() * rot[1:]).as_rotvec() / np.diff(seq.t[idx])[:, None]
    np.testing.assert_allclose(w, 0.5 * (seq.gyro[idx][:-1] + seq.gyro[idx][1:]), atol=1e-5)

    # the estimate's biases are kept as truth
    np.testing.assert_allclose(seq.extras["gt_gyro_bias"][ok], np.tile(GYRO_BIAS, (ok.sum(), 1)), atol=1e-9)
    np.testing.assert_allclose(seq.extras["gt_accel_bias"][ok], np.tile(ACCEL_BIAS, (ok.sum(), 1)), atol=1e-9)
    assert np.isnan(seq.extras["gt_gyro_bias"][~ok]).all()
    assert seq.meta["gt_biases"]["gyro_mean_rad_s"] == pytest.approx(GYRO_BIAS.tolist())
    m = seq.meta
    assert m["ground_truth_source"] == "state_groundtruth_estimate0" and m["gt_velocity"].startswith("v_RS_R")
    assert m["ground_truth_extrinsic"]["applied"] == "none needed (identity)"
    assert m["device"] == "VI-Sensor IMU (ADIS16448)" and m["rate_hz_declared"] == 200.0
    assert m["imu_noise"]["gyroscope_noise_density"] == pytest.approx(1.6968e-4)
    assert m["gaps"] == [] and m["native_rate_hz"] == pytest.approx(200.0, rel=1e-3)
    json.dumps(m)  # JSON-serialisable for the store


def test_vicon_marker_pose_is_carried_to_the_imu_by_T_BS(tmp_path):
    [seq] = euroc.read(write_sequence(tmp_path, "V1_01_easy", gt="vicon") / "mav0")
    assert seq.name == "V1_01_easy"
    ok = seq.valid
    tr = truth(seq.t)
    np.testing.assert_allclose(seq.gt_p[ok], tr["p"][ok], atol=2e-5)  # not the marker, 14 cm away
    assert same_rotation(seq.gt_q[ok], tr["q"][ok]) < 1e-7
    inner = ok & (seq.t > 0.1) & (seq.t < seq.t[-1] - 0.1)
    np.testing.assert_allclose(seq.gt_v[inner], tr["v"][inner], atol=2e-3)  # differentiated positions
    ext = seq.meta["ground_truth_extrinsic"]
    assert ext["applied"].startswith("pose carried to imu0")
    assert np.allclose(ext["T_BS_ground_truth"], VICON_T_BS, atol=1e-4)
    assert seq.meta["gt_velocity"].startswith("central difference")
    assert seq.extras == {}


def test_tum_vi_mocap_without_yaml_and_lost_tracking(tmp_path):
    seq_dir = write_sequence(tmp_path, "dataset-room1_512_16", gt="mocap", imu_yaml=False)
    [seq] = euroc.read(seq_dir)
    lost = (seq.t > 4.0 + 1 / 120) & (seq.t < 4.3 - 1 / 120)
    assert lost.any() and not seq.valid[lost].any() and np.isnan(seq.gt_p[lost]).all()
    ok = seq.valid
    tr = truth(seq.t)
    np.testing.assert_allclose(seq.gt_p[ok], tr["p"][ok], atol=1e-5)
    assert same_rotation(seq.gt_q[ok], tr["q"][ok]) < 1e-7
    np.testing.assert_allclose(seq.gt_v[ok], tr["v"][ok], atol=5e-3)  # one-sided next to the hole
    assert seq.meta["device"] is None and seq.meta["ground_truth_source"] == "mocap0"
    assert seq.meta["ground_truth_extrinsic"]["T_BS_ground_truth"] is None
    assert [g["sensor"] for g in seq.meta["gaps"]] == ["mocap0"]
    assert seq.meta["gaps"][0]["length_s"] == pytest.approx(0.3, abs=0.02)


def test_leica_gives_position_only_ground_truth(tmp_path):
    [seq] = euroc.read(write_sequence(tmp_path, gt="leica"))
    assert seq.has_ground_truth and seq.gt_q is None and seq.gt_p is not None
    ok = seq.valid
    tr = truth(seq.t)
    prism = tr["p"] + tr["rot"].apply(LEICA_T_BS[:3, 3])
    # linear interpolation of 20 Hz samples on the circle: sag r w^2 dt^2 / 8 ~ 0.2 mm
    np.testing.assert_allclose(seq.gt_p[ok], prism[ok], atol=5e-4)
    assert 0.95 < ok.mean() < 1.0
    assert "lever arm" in seq.meta["ground_truth_extrinsic"]["applied"]
    assert any("0.143 m lever arm" in n for n in seq.meta["notes"])
    assert seq.meta["gt_orientation"] is None


def test_ground_truth_option_and_sequences_without_ground_truth(tmp_path):
    seq_dir = write_sequence(tmp_path)
    [none] = euroc.read(seq_dir, ground_truth="none")
    assert not none.has_ground_truth and none.meta["ground_truth"] is None
    with pytest.raises(DataFormatError, match="leica0/data.csv: field 'ground_truth': file missing"):
        euroc.read(seq_dir, ground_truth="leica0")
    with pytest.raises(ConfigError, match="ground_truth='vicon'"):
        euroc.read(seq_dir, ground_truth="vicon")
    [drone] = euroc.read(seq_dir, platform="drone")
    assert drone.platform == "drone"


def test_headerless_file_is_read_in_the_published_order(tmp_path):
    seq_dir = write_sequence(tmp_path)
    path = seq_dir / "mav0" / "imu0" / "data.csv"
    path.write_text("".join(path.read_text().splitlines(keepends=True)[1:]))
    [seq] = euroc.read(seq_dir)
    np.testing.assert_allclose(seq.accel, truth(seq.t)["accel"], atol=1e-12)
    assert any("no header" in n for n in seq.meta["notes"])


# ---- dataset roots, the skip-and-report policy, the CLI -----------------------------------

def _root_with_a_stray_and_a_broken_sequence(tmp_path) -> Path:
    root = tmp_path / "euroc"
    write_sequence(root, "MH_01_easy")
    write_sequence(root, "V1_01_easy", gt="vicon")
    (root / "calibration").mkdir()
    (root / "calibration" / "README.txt").write_text("kalibr output")
    (root / "MH_01_easy.zip").write_text("not a folder")
    bad = write_sequence(root, "MH_02_easy") / "mav0" / "imu0" / "data.csv"
    lines = bad.read_text().splitlines()
    cells = lines[100].split(",")
    cells[5] = "nan"
    lines[100] = ",".join(cells)
    bad.write_text("\n".join(lines) + "\n")
    return root


def test_root_sets_a_stray_folder_aside_and_reports_the_broken_sequence(tmp_path):
    root = _root_with_a_stray_and_a_broken_sequence(tmp_path)
    assert detect_format(root) == "euroc"
    assert detect_format(root / "MH_01_easy") == "euroc" and detect_format(root / "MH_01_easy" / "mav0") == "euroc"
    found = euroc.survey(root)
    assert [p.name for p in found.units] == ["MH_01_easy", "MH_02_easy", "V1_01_easy"]
    assert [(Path(s.path).name, s.kind) for s in found.skipped] == [("calibration", NOT_A_RECORDING)]
    assert [euroc.sequence_name(u) for u in found.units] == ["MH_01_easy", "MH_02_easy", "V1_01_easy"]
    assert euroc.sequence_name(root / "MH_01_easy" / "mav0") == "MH_01_easy"
    result = formats.read_dataset(euroc, root)
    assert [s.name for s in result.sequences] == ["MH_01_easy", "V1_01_easy"]
    [failed] = result.failed
    assert failed.kind == FAILED and "MH_02_easy/mav0/imu0/data.csv" in failed.reason and "'a_RS_S'" in failed.reason
    assert "row 99" in failed.reason
    with pytest.raises(DataFormatError, match="a_RS_S"):
        euroc.read(root)  # strict read: the first bad unit raises
    with pytest.raises(DataFormatError, match="no <SEQ>/mav0/imu0/data.csv"):
        euroc.survey(root / "calibration")


def test_cli_info_and_convert_on_the_fixture(tmp_path, capsys):
    root = _root_with_a_stray_and_a_broken_sequence(tmp_path)
    assert main(["data", "info", str(root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "euroc dataset" and out["totals"]["sequences"] == 2
    assert sorted((Path(s["path"]).name, s["kind"]) for s in out["skipped"]) == [
        ("MH_02_easy", FAILED), ("calibration", NOT_A_RECORDING)]
    rows = {r["name"]: r for r in out["sequences"]}
    assert rows["MH_01_easy"]["device"] == "VI-Sensor IMU (ADIS16448)" and rows["MH_01_easy"]["ground_truth"]
    assert rows["V1_01_easy"]["rate_hz"] == pytest.approx(200.0, rel=1e-3)
    assert main(["data", "info", str(root)]) == 0
    table = capsys.readouterr().out
    assert "euroc dataset" in table and "skipped (failed)" in table and "1 recording(s) that failed" in table

    dst = tmp_path / "store"
    assert main(["data", "convert", "--from", "euroc", str(root), str(dst), "--option", "platform=quadruped"]) == 0
    assert "wrote 2 sequence(s)" in capsys.readouterr().out
    store = DatasetStore(dst)
    assert store.names() == ["MH_01_easy", "V1_01_easy"] and store.info["source_format"] == "euroc"
    seq = store.load("MH_01_easy")
    validate(seq)
    assert seq.platform == "quadruped" and seq.rate_hz == pytest.approx(200.0)
    assert seq.meta["dataset"] == "euroc" and seq.extras["gt_gyro_bias"].shape == (len(seq), 3)
    ok = seq.valid
    np.testing.assert_allclose(seq.gt_p[ok], truth(seq.t)["p"][ok], atol=1e-4)
    assert main(["data", "convert", "--from", "euroc", str(root), str(dst), "--option", "colour=red"]) == 2
    assert "colour" in capsys.readouterr().err


# ---- bad files: one line naming the file and the field ------------------------------------

def _drop_column(path: Path, k: int):
    rows = [line.split(",") for line in path.read_text().splitlines()]
    path.write_text("\n".join(",".join(r[:k] + r[k + 1:]) for r in rows) + "\n")


def _swap_rows(path: Path, i: int):
    lines = path.read_text().splitlines()
    lines[i], lines[i + 1] = lines[i + 1], lines[i]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("damage, file, field, words", [
    (lambda d: _drop_column(d / "imu0" / "data.csv", 5), "imu0/data.csv", "a_RS_S_y", "column missing"),
    (lambda d: _drop_column(d / "state_groundtruth_estimate0" / "data.csv", 4), "state_groundtruth_estimate0/data.csv",
     "q_RS_w", "column missing"),
    (lambda d: _swap_rows(d / "imu0" / "data.csv", 300), "imu0/data.csv", "timestamp", "not strictly increasing"),
    (lambda d: _swap_rows(d / "state_groundtruth_estimate0" / "data.csv", 30), "state_groundtruth_estimate0/data.csv",
     "timestamp", "not strictly increasing"),
    (None, "imu0/data.csv", "a_RS_S", "wrong units"),
    (lambda d: (d / "imu0" / "sensor.yaml").write_text(EUROC_IMU_YAML.replace("1.0, 0.0, 0.0, 0.0,\n", "2.0, 0.0, 0.0, 0.0,\n", 1)),
     "imu0/sensor.yaml", "T_BS.data", "not a rotation"),
])
def test_bad_files_give_one_line_naming_file_and_field(tmp_path, damage, file, field, words):
    seq_dir = write_sequence(tmp_path, accel_scale=1.0 if damage else 1.0 / 9.80665)
    if damage:
        damage(seq_dir / "mav0")
    with pytest.raises(DataFormatError) as info:
        euroc.read(seq_dir)
    msg = str(info.value)
    assert "\n" not in msg and f"mav0/{file}" in msg and f"field '{field}'" in msg and words in msg
    assert info.value.field == field


def test_ground_truth_on_another_clock_is_an_error(tmp_path):
    seq_dir = write_sequence(tmp_path, gt="mocap", imu_yaml=False)
    path = seq_dir / "mav0" / "mocap0" / "data.csv"
    lines = path.read_text().splitlines()
    shifted = [lines[0]] + [f"{int(x.split(',', 1)[0]) - 10**15},{x.split(',', 1)[1]}" for x in lines[1:]]
    path.write_text("\n".join(shifted) + "\n")
    with pytest.raises(DataFormatError, match="mocap0/data.csv: field 'timestamp': ground truth .* does not overlap imu0"):
        euroc.read(seq_dir)
