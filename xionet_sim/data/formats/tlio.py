"""TLIO (Liu et al., RA-L 2020) processed data: ``imu0_resampled.npy`` per sequence, split lists.

Layout::

    ROOT/train_list.txt, val_list.txt, test_list.txt      one sequence folder name per line
    ROOT/<seq>/imu0_resampled.npy                          (N, 17) float64, ~200 Hz
    ROOT/<seq>/imu0_resampled_description.json             column names, rate, t_start/t_end
    ROOT/<seq>/calibration.json                            IMU intrinsics (Accelerometer/Gyroscope
                                                           Bias.Offset, Model.RectificationMatrix,
                                                           T_Device_Imu)
    ROOT/<seq>/imu_samples_0.csv                           the raw IMU stream TLIO's filter runs on
                                                           (written by the writer; not read)

Columns, as TLIO's ``imu0_resampled_description.json`` names them::

    0      ts_us                                 microseconds
    1:4    gyr_compensated_rotated_in_World      bias-compensated gyro, rotated into WORLD
    4:7    acc_compensated_rotated_in_World      bias-compensated accel, rotated into WORLD
    7:11   qxyzw_World_Device                    world-from-device, scalar LAST
    11:14  pos_World_Device                      m
    14:17  vel_World                             m/s

So the IMU columns are *not* in the sensor frame: the reader rotates them back with the
same attitude, ``gyro_s = R_wd^T gyro_w``, ``accel_s = R_wd^T accel_w``, and the writer does
the inverse. (TLIO's calibration is applied as ``accelScaleInv @ raw - accelBias`` in its
``imu_calib.py``; the npy columns are already compensated, so calibration.json is metadata
here and the writer emits identity/zero values.)

``imu_samples_0.csv`` is what TLIO's EKF reads (``src/dataloader/data_io.py``,
``DataIO.load_all``: ``pandas.read_csv``, so the first line is a header; column 0 is the
timestamp in nanoseconds, ``* 1e-3`` gives its microseconds; column 1 temperature, unused;
columns 2:5 the gyro, 5:8 the accelerometer, both raw in the IMU frame, which the filter
calibrates with calibration.json's ``RectificationMatrix`` and ``Bias.Offset``). The writer
emits the sequence's own IMU samples in the sensor frame (identity calibration, so the filter
sees them unchanged), the timestamp rounded to the nanosecond and the temperature NaN (not
simulated). Ground truth is the VIO pose of the device
itself, so it goes to ``gt_*``; the platform is "pedestrian" (a headset/phone carried by a
walker) unless ``platform=`` says otherwise.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ... import frames
from ...errors import DataFormatError, SequenceError
from ..sequence import ImuSequence, validate
from ..store import write_json_atomic
from ._common import atomic_dir, check_finite, check_increasing, check_unit_quaternions, read_with_splits
from .reading import FAILED, Skipped, Survey

NAME = "tlio"
NPY = "imu0_resampled.npy"
DESCRIPTION = "imu0_resampled_description.json"
CALIBRATION = "calibration.json"
IMU_SAMPLES = "imu_samples_0.csv"
IMU_SAMPLES_HEADER = ("#timestamp [ns],temperature [degC],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                      "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
"""Header of imu_samples_0.csv as the TLIO release writes it (TLIO's loader skips the line)."""
N_COLUMNS = 17
US = 1e-6
COLUMNS = [
    "ts_us(1)",
    "gyr_compensated_rotated_in_World(3)",
    "acc_compensated_rotated_in_World(3)",
    "qxyzw_World_Device(4)",
    "pos_World_Device(3)",
    "vel_World(3)",
]
SPLIT_FILES = {"train": "train_list.txt", "val": "val_list.txt", "test": "test_list.txt"}


def detect(path) -> bool:
    path = Path(path)
    if (path / NPY).is_file():
        return True
    return path.is_dir() and (any((path / f).is_file() for f in SPLIT_FILES.values()) or any(path.glob(f"*/{NPY}")))


def _read_lists(root: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for split, fname in SPLIT_FILES.items():
        f = root / fname
        if f.is_file():
            for line in f.read_text().splitlines():
                name = line.strip()
                if name and not name.startswith("#"):
                    out[Path(name).name] = split
    return out


def survey(path, **options) -> Survey:
    """Sequence folders; a folder a split list names but that is absent is reported, not fatal."""
    path = Path(path)
    if (path / NPY).is_file():
        return Survey([path])
    if not path.is_dir():
        raise DataFormatError(path, None, "not a TLIO dataset folder")
    listed = _read_lists(path)
    found = sorted(p.parent for p in path.glob(f"*/{NPY}"))
    missing = [Skipped(str(path / name / NPY), FAILED, f"file missing (sequence listed in {SPLIT_FILES[listed[name]]})")
               for name in listed if not (path / name / NPY).is_file()]
    if not found:
        raise DataFormatError(path, None, f"no sequence folders with {NPY} found")
    return Survey(found, missing)


def sequences(path, **options) -> list[Path]:
    """Strict: every listed sequence must be present."""
    path = Path(path)
    if (path / NPY).is_file():
        return [path]
    if not path.is_dir():
        raise DataFormatError(path, None, "not a TLIO dataset folder")
    listed = _read_lists(path)
    found = sorted(p.parent for p in path.glob(f"*/{NPY}"))
    for name in listed:
        if not (path / name / NPY).is_file():
            raise DataFormatError(path / name / NPY, None, f"file missing (sequence listed in {SPLIT_FILES[listed[name]]})")
    if not found:
        raise DataFormatError(path, None, f"no sequence folders with {NPY} found")
    return found


def sequence_name(unit, **options) -> str:
    """The name ``read(unit)`` gives its sequence (lets convert skip finished ones unread)."""
    return Path(unit).name


def read(path, platform: str = "pedestrian", **options) -> list[ImuSequence]:
    path = Path(path)
    units = sequences(path)
    root = path if not (path / NPY).is_file() else path.parent
    return read_with_splits(units, lambda unit: read_sequence(unit, platform=platform), _read_lists(root))


def _read_description(path: Path) -> dict:
    try:
        desc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # ValueError: bad JSON or not UTF-8
        raise DataFormatError(path, None, f"not readable JSON ({exc})") from None
    if not isinstance(desc, dict):
        raise DataFormatError(path, None, f"expected a JSON object, got {type(desc).__name__}")
    return desc


def _read_calibration(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        calib = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # ValueError: bad JSON or not UTF-8
        raise DataFormatError(path, None, f"not readable JSON ({exc})") from None
    out = {}
    for sensor in ("Accelerometer", "Gyroscope"):
        try:
            bias = np.asarray(calib[sensor]["Bias"]["Offset"], dtype=float)
            rect = np.asarray(calib[sensor]["Model"]["RectificationMatrix"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise DataFormatError(path, f"{sensor}.Bias.Offset / {sensor}.Model.RectificationMatrix", "missing or not numeric") from None
        if bias.shape != (3,) or rect.shape != (3, 3):
            raise DataFormatError(path, f"{sensor}", f"bias shape {bias.shape} / rectification shape {rect.shape}, expected (3,) / (3, 3)")
        out[sensor.lower()] = {"bias": bias.tolist(), "rectification": rect.tolist()}
    return out


def read_sequence(seq_dir, platform: str = "pedestrian") -> ImuSequence:
    seq_dir = Path(seq_dir)
    path = seq_dir / NPY
    if not path.is_file():
        raise DataFormatError(path, None, "file missing")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise DataFormatError(path, None, f"not a readable .npy array ({exc})") from None
    if data.ndim != 2 or data.shape[1] != N_COLUMNS:
        raise DataFormatError(path, "columns", f"array has shape {data.shape}, expected (N, {N_COLUMNS}): {', '.join(COLUMNS)}")
    data = data.astype(np.float64)
    t = data[:, 0] * US
    check_increasing(path, "ts_us", t)
    for name, cols in (("gyr_compensated_rotated_in_World", slice(1, 4)), ("acc_compensated_rotated_in_World", slice(4, 7)),
                       ("qxyzw_World_Device", slice(7, 11)), ("pos_World_Device", slice(11, 14)), ("vel_World", slice(14, 17))):
        check_finite(path, name, data[:, cols])
    q = data[:, [10, 7, 8, 9]]  # xyzw -> wxyz
    check_unit_quaternions(path, "qxyzw_World_Device", q)
    q = frames.normalize(q)
    R_inv = frames.to_scipy(q).inv()
    gyro = R_inv.apply(data[:, 1:4])
    accel = R_inv.apply(data[:, 4:7])
    calib = _read_calibration(seq_dir / CALIBRATION)
    desc_path = seq_dir / DESCRIPTION
    desc = _read_description(desc_path) if desc_path.is_file() else {}
    seq = ImuSequence(
        name=seq_dir.name, t=t, gyro=gyro, accel=accel, platform=platform,
        gt_p=data[:, 11:14], gt_q=q, gt_v=data[:, 14:17],
        meta={
            "dataset": "tlio",
            "native_rate_hz": round(float(1.0 / np.median(np.diff(t))), 3),
            "calibration": calib,
            "approximate_frequency_hz": desc.get("approximate_frequency_hz"),
            "ground_truth": "VIO pose of the device",
        },
        source={"dataset": "tlio", "format": NAME, "path": str(seq_dir)},
    )
    return validate(seq, where=str(path))


# ---- writer --------------------------------------------------------------------------------

IDENTITY_CALIBRATION = {
    "Accelerometer": {"Bias": {"Name": "Constant", "Offset": [0.0, 0.0, 0.0]},
                      "Model": {"Name": "Linear", "RectificationMatrix": np.eye(3).tolist()},
                      "TimeOffsetSec_Device_Accel": 0.0},
    "Gyroscope": {"Bias": {"Name": "Constant", "Offset": [0.0, 0.0, 0.0]},
                  "Model": {"Name": "Linear", "RectificationMatrix": np.eye(3).tolist()},
                  "TimeOffsetSec_Device_Gyro": 0.0},
    "Calibrated": True,
    "Label": "unlabeled_imu_0",
    "SerialNumber": "xionet-sim",
    "T_Device_Imu": {"Translation": [0.0, 0.0, 0.0], "UnitQuaternion": [1.0, [0.0, 0.0, 0.0]]},
}
"""Identity intrinsics in TLIO's calibration.json layout (the npy columns are compensated)."""


def to_array(seq: ImuSequence) -> np.ndarray:
    """The (N, 17) TLIO array of a sequence with complete sensor ground truth."""
    where = seq.source.get("path") or seq.name
    if seq.gt_q is None or seq.gt_p is None:
        raise SequenceError(where, "gt_q" if seq.gt_q is None else "gt_p",
                            "TLIO stores IMU rotated into the world by the ground-truth attitude: the sequence has none")
    if not seq.valid.all() or not (np.isfinite(seq.gt_q).all() and np.isfinite(seq.gt_p).all()):
        raise SequenceError(where, "gt_valid", "has invalid ground truth; TLIO's layout has no validity mask: trim the sequence first")
    v = seq.gt_v if seq.gt_v is not None else np.gradient(seq.gt_p, seq.t, axis=0)
    R = frames.to_scipy(seq.gt_q)
    q_xyzw = np.asarray(seq.gt_q)[:, [1, 2, 3, 0]]
    return np.column_stack([np.asarray(seq.t) / US, R.apply(seq.gyro), R.apply(seq.accel), q_xyzw, seq.gt_p, v])


def write_imu_samples(seq: ImuSequence, path) -> None:
    """``imu_samples_0.csv``: integer nanoseconds, NaN temperature, gyro and accel in the sensor frame."""
    ns = np.rint(np.asarray(seq.t, dtype=np.float64) * 1e9).astype(np.int64)
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write(IMU_SAMPLES_HEADER + "\n")
        values = np.column_stack([np.full(len(ns), np.nan), seq.gyro, seq.accel])
        fh.writelines(f"{stamp}," + ",".join(repr(x) for x in row) + "\n" for stamp, row in zip(ns.tolist(), values.tolist(), strict=True))


def write(seqs: Iterable[ImuSequence], out_dir, splits: dict[str, str] | None = None) -> list[Path]:
    """Write sequences and the three split lists into a new folder ``out_dir``, atomically.

    Split of each sequence: ``splits[name]``, else ``seq.meta["split"]``, else train.
    """
    out_dir = Path(out_dir)
    lists: dict[str, list[str]] = {s: [] for s in SPLIT_FILES}
    with atomic_dir(out_dir) as tmp:
        for seq in seqs:
            validate(seq)
            arr = to_array(seq)
            d = tmp / seq.name
            d.mkdir()
            np.save(d / NPY, arr)
            write_json_atomic(d / DESCRIPTION, {
                "columns_name(width)": COLUMNS,
                "num_rows": int(arr.shape[0]),
                "approximate_frequency_hz": round(seq.rate_hz, 3),
                "t_start_us": float(arr[0, 0]),
                "t_end_us": float(arr[-1, 0]),
            })
            write_json_atomic(d / CALIBRATION, IDENTITY_CALIBRATION)
            write_imu_samples(seq, d / IMU_SAMPLES)
            split = (splits or {}).get(seq.name) or seq.meta.get("split") or "train"
            if split not in lists:
                raise SequenceError(seq.name, "split", f"is {split!r}, expected one of {list(SPLIT_FILES)}")
            lists[split].append(seq.name)
        for split, fname in SPLIT_FILES.items():
            (tmp / fname).write_text("".join(f"{n}\n" for n in lists[split]))
    return [out_dir / n for names in lists.values() for n in names]
