"""TLIO reader/writer on files in TLIO's published layout (imu0_resampled.npy + lists)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import make_sequence
from scipy.spatial.transform import Rotation

from xionet_sim import frames
from xionet_sim.data.formats import detect_format, tlio
from xionet_sim.errors import DataFormatError, SequenceError

N = 600


def write_raw(root: Path, name="1008221029329889", split="train"):
    """One sequence as TLIO stores it: IMU rotated into the world, quaternion x,y,z,w."""
    t = np.arange(N) / 200.0
    R = Rotation.from_euler("zyx", np.column_stack([0.5 * t, 0.3 * np.sin(t), 0.2 * np.cos(2 * t)]))
    gyro_s = np.column_stack([0.1 * np.ones(N), 0.2 * np.sin(t), 0.5 * np.ones(N)])
    accel_s = R.inv().apply([0.0, 0.0, 9.81]) + 0.1 * np.column_stack([np.sin(5 * t), np.cos(5 * t), np.zeros(N)])
    p = np.column_stack([np.cos(t), np.sin(t), 0.1 * t])
    v = np.column_stack([-np.sin(t), np.cos(t), 0.1 * np.ones(N)])
    arr = np.column_stack([1e12 + t * 1e6, R.apply(gyro_s), R.apply(accel_s), R.as_quat(), p, v])
    d = root / name
    d.mkdir(parents=True)
    np.save(d / "imu0_resampled.npy", arr)
    (d / "calibration.json").write_text(json.dumps(tlio.IDENTITY_CALIBRATION))
    with (root / f"{split}_list.txt").open("a") as fh:
        fh.write(name + "\n")
    for other in ("train", "val", "test"):
        (root / f"{other}_list.txt").touch()
    return {"t": 1e6 + t, "gyro": gyro_s, "accel": accel_s, "R": R, "p": p, "v": v, "dir": d}


def test_reader_rotates_world_columns_back_to_sensor_frame(tmp_path):
    truth = write_raw(tmp_path)
    write_raw(tmp_path, name="seq_b", split="test")
    assert detect_format(tmp_path) == "tlio"
    seqs = {s.name: s for s in tlio.read(tmp_path)}
    s = seqs["1008221029329889"]
    np.testing.assert_allclose(s.t, truth["t"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.gyro, truth["gyro"], atol=1e-9)
    np.testing.assert_allclose(s.accel, truth["accel"], atol=1e-9)
    np.testing.assert_allclose(s.gt_p, truth["p"])
    np.testing.assert_allclose(s.gt_v, truth["v"])
    assert (frames.to_scipy(s.gt_q).inv() * truth["R"]).magnitude().max() < 1e-9
    assert s.meta["split"] == "train" and seqs["seq_b"].meta["split"] == "test"
    assert s.meta["calibration"]["accelerometer"]["bias"] == [0.0, 0.0, 0.0]


def test_round_trip_writer_reader(tmp_path):
    a = make_sequence(n=500, seed=1, name="walk_a")
    b = make_sequence(n=500, seed=2, name="walk_b")
    tlio.write([a, b], tmp_path / "out", splits={"walk_a": "train", "walk_b": "val"})
    assert (tmp_path / "out" / "val_list.txt").read_text() == "walk_b\n"
    assert (tmp_path / "out" / "test_list.txt").read_text() == ""
    desc = json.loads((tmp_path / "out" / "walk_a" / "imu0_resampled_description.json").read_text())
    assert desc["columns_name(width)"][3] == "qxyzw_World_Device(4)" and desc["num_rows"] == 500
    back = {s.name: s for s in tlio.read(tmp_path / "out")}
    for orig in (a, b):
        s = back[orig.name]
        for name in ("t", "gyro", "accel", "gt_p", "gt_v"):
            np.testing.assert_allclose(getattr(s, name), getattr(orig, name), atol=1e-9, err_msg=name)
        assert (frames.to_scipy(s.gt_q).inv() * frames.to_scipy(orig.gt_q)).magnitude().max() < 1e-9
    assert back["walk_b"].meta["split"] == "val"


def test_writer_needs_attitude_and_leaves_nothing(tmp_path):
    seq = make_sequence(n=300).replace(gt_q=None)
    with pytest.raises(SequenceError, match="gt_q"):
        tlio.write([make_sequence(n=300, name="ok"), seq], tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def _npy_edit(fn):
    def damage(d: Path):
        arr = np.load(d / "imu0_resampled.npy")
        np.save(d / "imu0_resampled.npy", fn(arr))
    return damage


def _poke(a, col, value, row=40):
    a = a.copy()
    a[row, col] = value
    return a


BAD = {
    "missing file": (lambda d: (d / "imu0_resampled.npy").unlink(), None),
    "wrong column count": (_npy_edit(lambda a: a[:, :16]), "columns"),
    "NaN": (_npy_edit(lambda a: _poke(a, 5, np.nan)), "acc_compensated_rotated_in_World"),
    "Inf": (_npy_edit(lambda a: _poke(a, 2, np.inf)), "gyr_compensated_rotated_in_World"),
    "non-increasing time": (_npy_edit(lambda a: _poke(a, 0, a[10, 0], row=11)), "ts_us"),
    "g units": (_npy_edit(lambda a: np.column_stack([a[:, :4], a[:, 4:7] / 9.81, a[:, 7:]])), "accel"),
    "deg/s gyro": (_npy_edit(lambda a: np.column_stack([a[:, :1], a[:, 1:4] * 100.0, a[:, 4:]])), "gyro"),
    "non-unit quaternion": (_npy_edit(lambda a: np.column_stack([a[:, :7], a[:, 7:11] * 1.1, a[:, 11:]])), "qxyzw_World_Device"),
    "bad calibration": (lambda d: (d / "calibration.json").write_text('{"Accelerometer": {}}'), None),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_files_raise_one_clear_error(tmp_path, case):
    truth = write_raw(tmp_path)
    damage, field = BAD[case]
    damage(truth["dir"])
    with pytest.raises(DataFormatError) as info:
        tlio.read(tmp_path)
    msg = str(info.value)
    assert "\n" not in msg and str(truth["dir"]) in msg
    if field:
        assert f"field '{field}'" in msg


def test_export_writes_imu_samples_the_way_tlios_filter_reads_them(tmp_path):
    """imu_samples_0.csv parsed as TLIO's ``DataIO.load_all`` does (pandas, header line, ns
    timestamps * 1e-3 -> us, gyro columns 2:5, accel 5:8, first 50 samples skipped), then
    calibrated as its ``from_offline_calib`` / ``calibrate_raw`` do with calibration.json."""
    pd = pytest.importorskip("pandas", reason="TLIO's loader reads the csv with pandas")
    seq = make_sequence(n=500, seed=5, name="walk_csv")
    seq = seq.replace(t=1234.5 + seq.t)
    tlio.write([seq], tmp_path / "out")
    d = tmp_path / "out" / "walk_csv"
    imu_data = pd.read_csv(d / "imu_samples_0.csv")
    assert imu_data.shape == (500, 8)
    ts_all = np.copy(imu_data.iloc[:, 0]) * 1e-3  # microseconds, as TLIO
    gyr_all = np.copy(imu_data.iloc[:, 2:5])
    acc_all = np.copy(imu_data.iloc[:, 5:8])
    idx_start = 50
    np.testing.assert_allclose(ts_all[idx_start:] * 1e-6, seq.t[idx_start:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(gyr_all[idx_start:], seq.gyro[idx_start:])
    np.testing.assert_array_equal(acc_all[idx_start:], seq.accel[idx_start:])
    calib = json.loads((d / "calibration.json").read_text())
    accel_scale_inv = np.linalg.inv(np.array(calib["Accelerometer"]["Model"]["RectificationMatrix"]))
    gyro_scale_inv = np.linalg.inv(np.array(calib["Gyroscope"]["Model"]["RectificationMatrix"]))
    acc_cal = accel_scale_inv @ acc_all.T - np.array(calib["Accelerometer"]["Bias"]["Offset"])[:, None]
    gyr_cal = gyro_scale_inv @ gyr_all.T - np.array(calib["Gyroscope"]["Bias"]["Offset"])[:, None]
    # the filter's input and the npy the network and the evaluation read describe the same IMU
    data = np.load(d / "imu0_resampled.npy")
    np.testing.assert_allclose(data[:, 0] * 1e-6, ts_all * 1e-6, rtol=0, atol=1e-9)
    R_vio = Rotation.from_quat(data[:, -10:-6])
    np.testing.assert_allclose(R_vio.apply(gyr_cal.T), data[:, 1:4], atol=1e-12)
    np.testing.assert_allclose(R_vio.apply(acc_cal.T), data[:, 4:7], atol=1e-12)
