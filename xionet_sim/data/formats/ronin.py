"""RoNIN (Herath, Yan, Furukawa, ICRA 2020): ``data.hdf5`` + ``info.json`` per sequence folder.

Layout (one folder per sequence, anywhere under the dataset root)::

    <seq>/data.hdf5   synced/{time, gyro, gyro_uncalib, acce, magnet, game_rv [w,x,y,z], rv,
                      grav, linacce}, pose/{tango_pos, tango_ori [w,x,y,z], ekf_ori}
    <seq>/info.json   device, imu_init_gyro_bias, imu_acce_bias, imu_acce_scale,
                      start_calibration [w,x,y,z], align_tango_to_body [w,x,y,z], start_frame, ...

Calibration and orientation are applied exactly as RoNIN's own loader does
(``ronin/source/data_glob_speed.py``, ``GlobSpeedSequence.load``; heading in
``ronin/source/data_glob_heading.py``, ``HeadingSequence.load``; orientation source in
``ronin/source/data_utils.py``, ``select_orientation_source``):

* ``gyro = gyro_uncalib - imu_init_gyro_bias``; ``acce = imu_acce_scale * (acce - imu_acce_bias)``;
* the phone's attitude in the Tango world is ``tango_ori[0] * start_calibration *
  game_rv[0]^-1 * game_rv(t)`` (the game rotation vector re-anchored to the Tango frame at
  the first sample);
* the body (harness) orientation is ``tango_ori * conj(align_tango_to_body)``;
* samples before ``start_frame`` (the calibration motion) are dropped.

Mapping onto :class:`ImuSequence` (DESIGN.md: the pedestrian target is the body):

* ``body_p, body_q`` <- the Tango pose (the harness-mounted device = the odometry target);
* ``gt_q`` <- the phone attitude above (RoNIN's own reference for rotating IMU data into the
  world; it is the game rotation vector anchored to Tango, not an independent measurement);
* ``gt_p`` is left empty: RoNIN never measured where the phone was;
* ``device_q`` <- the raw ``game_rv`` (the phone's own estimate, arbitrary yaw).

The writer emits the same layout so that RoNIN's code loads simulated or converted data:
``gyro_uncalib`` and ``acce`` are the sequence's IMU samples; ``imu_init_gyro_bias`` /
``imu_end_gyro_bias`` / ``imu_acce_bias`` are the true sensor biases at the first / last
sample where the sequence carries them (``extras["gt_gyro_bias"]``, ``extras["gt_accel_bias"]``:
the simulators' error model, EuRoC's estimate), else zero; ``synced/gyro`` is
``gyro_uncalib - imu_init_gyro_bias`` (what RoNIN's loader computes); unit scales;
``game_rv`` from ``device_q`` (else ``gt_q``), ``start_calibration`` chosen so that RoNIN's
re-anchoring of ``game_rv`` is exact at the first sample, ``align_tango_to_body`` identity,
``magnet`` zeros, ``grav``/``linacce`` from ``gt_q``, ``pose/ekf_ori`` = ``gt_q``. The three
orientation errors (``gyro_integration_error``, ``grv_ori_error``, ``ekf_ori_error``, which
``select_orientation_source`` compares against its ``max_ori_error`` of 20) are measured:
:func:`orientation_errors`, the largest angle in degrees between the orientation RoNIN's
loader builds from each source and the sequence's true phone attitude ``gt_q``.
RoNIN has no validity mask, so sequences with invalid ground truth are refused by the writer.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from ... import frames
from ..._numba import njit
from ...errors import DataFormatError, SequenceError
from ..sequence import ImuSequence, validate
from ..store import write_json_atomic
from ._common import atomic_dir, check_finite, check_increasing, check_shape, check_unit_quaternions, read_with_splits
from .reading import Survey

NAME = "ronin"
DATA_FILE = "data.hdf5"
INFO_FILE = "info.json"
REQUIRED_INFO = ("imu_init_gyro_bias", "imu_acce_bias", "imu_acce_scale")
IDENTITY = [1.0, 0.0, 0.0, 0.0]
LIST_FILES = {"train": ("list_train.txt",), "val": ("list_val.txt",),
              "test": ("list_test.txt", "list_test_seen.txt", "list_test_unseen.txt")}
"""RoNIN's split lists (``lists/`` in its code repository), optional beside the data."""


def _is_sequence_dir(path: Path) -> bool:
    return (path / DATA_FILE).is_file() and (path / INFO_FILE).is_file()


def detect(path) -> bool:
    path = Path(path)
    if _is_sequence_dir(path):
        return True
    if not path.is_dir():
        return False
    return any(_is_sequence_dir(p.parent) for pattern in (f"*/{DATA_FILE}", f"*/*/{DATA_FILE}") for p in path.glob(pattern))


def survey(path, **options) -> Survey:
    """Every folder holding ``data.hdf5``; one whose ``info.json`` is missing fails on read
    (and is reported) instead of aborting the dataset."""
    path = Path(path)
    if _is_sequence_dir(path) or (path / DATA_FILE).is_file():
        return Survey([path])
    found = sorted({p.parent for p in path.rglob(DATA_FILE)}) if path.is_dir() else []
    if not found:
        raise DataFormatError(path, None, f"no RoNIN sequence folders ({DATA_FILE} + {INFO_FILE}) found")
    return Survey(found)


def sequences(path, **options) -> list[Path]:
    """Strict: every sequence folder must be complete."""
    path = Path(path)
    if _is_sequence_dir(path):
        return [path]
    if (path / DATA_FILE).is_file():
        raise DataFormatError(path / INFO_FILE, None, "file missing (RoNIN keeps calibration in info.json beside data.hdf5)")
    found = sorted({p.parent for p in path.rglob(DATA_FILE)}) if path.is_dir() else []
    if not found:
        raise DataFormatError(path, None, f"no RoNIN sequence folders ({DATA_FILE} + {INFO_FILE}) found")
    for seq_dir in found:
        if not (seq_dir / INFO_FILE).is_file():
            raise DataFormatError(seq_dir / INFO_FILE, None, "file missing (RoNIN keeps calibration in info.json beside data.hdf5)")
    return found


def _splits(root: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for base in (root, root / "lists", root.parent / "lists"):
        for split, files in LIST_FILES.items():
            for fname in files:
                f = base / fname
                if f.is_file():
                    for line in f.read_text().split():
                        out[Path(line.strip().rstrip("/")).name] = split
    return out


def sequence_name(unit, **options) -> str:
    """The name ``read(unit)`` gives its sequence (lets convert skip finished ones unread)."""
    return Path(unit).name


def read(path, use_start_frame: bool = True, **options) -> list[ImuSequence]:
    path = Path(path)
    units = sequences(path)
    splits = _splits(path if path.is_dir() and not _is_sequence_dir(path) else path.parent)
    return read_with_splits(units, lambda unit: read_sequence(unit, use_start_frame=use_start_frame), splits)


def _load_info(path: Path) -> dict:
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, None, f"not UTF-8 text (byte {exc.start}): not a RoNIN info.json") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise DataFormatError(path, None, f"not readable JSON ({exc})") from None
    if not isinstance(info, dict):
        raise DataFormatError(path, None, "expected a JSON object")
    for key in REQUIRED_INFO:
        if key not in info:
            raise DataFormatError(path, key, "missing (RoNIN's loader applies it to the raw IMU)")
        value = np.asarray(info[key], dtype=float) if _numeric(info[key]) else None
        if value is None or value.shape != (3,) or not np.isfinite(value).all():
            raise DataFormatError(path, key, f"expected 3 finite numbers, got {info[key]!r}")
    for key in ("start_calibration", "align_tango_to_body"):
        if key in info:
            value = np.asarray(info[key], dtype=float) if _numeric(info[key]) else None
            if value is None or value.shape != (4,) or abs(np.linalg.norm(value) - 1.0) > 1e-2:
                raise DataFormatError(path, key, f"expected a unit quaternion [w, x, y, z], got {info[key]!r}")
    return info


def _numeric(v) -> bool:
    try:
        np.asarray(v, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def _dataset(f: h5py.File, path: Path, key: str, width: int | None, n: int | None, required: bool = True):
    if key not in f:
        if required:
            raise DataFormatError(path, key, "dataset missing")
        return None
    value = np.asarray(f[key][()], dtype=np.float64)
    if width is None:
        value = value.reshape(-1)
        if n is not None and value.shape[0] != n:
            raise DataFormatError(path, key, f"has {value.shape[0]} samples, expected {n}")
        return value
    check_shape(path, key, value, width, n)
    return value


def read_sequence(seq_dir, use_start_frame: bool = True) -> ImuSequence:
    seq_dir = Path(seq_dir)
    data_path, info_path = seq_dir / DATA_FILE, seq_dir / INFO_FILE
    if not data_path.is_file():
        raise DataFormatError(data_path, None, "file missing")
    if not info_path.is_file():
        raise DataFormatError(info_path, None, "file missing")
    info = _load_info(info_path)
    try:
        f = h5py.File(data_path, "r")
    except OSError as exc:
        raise DataFormatError(data_path, None, f"not a readable HDF5 file ({exc})") from None
    with f:
        t = _dataset(f, data_path, "synced/time", None, None)
        n = t.shape[0]
        gyro_uncalib = _dataset(f, data_path, "synced/gyro_uncalib", 3, n)
        acce = _dataset(f, data_path, "synced/acce", 3, n)
        game_rv = _dataset(f, data_path, "synced/game_rv", 4, n, required=False)
        ori_source = "game_rv"
        if game_rv is None:
            game_rv = _dataset(f, data_path, "synced/rv", 4, n, required=False)
            ori_source = "rv" if game_rv is not None else None
        tango_pos = _dataset(f, data_path, "pose/tango_pos", 3, n, required=False)
        tango_ori = _dataset(f, data_path, "pose/tango_ori", 4, n, required=tango_pos is not None)
    check_increasing(data_path, "synced/time", t)
    check_finite(data_path, "synced/gyro_uncalib", gyro_uncalib)
    check_finite(data_path, "synced/acce", acce)
    gyro = gyro_uncalib - np.asarray(info["imu_init_gyro_bias"], dtype=float)
    accel = np.asarray(info["imu_acce_scale"], dtype=float) * (acce - np.asarray(info["imu_acce_bias"], dtype=float))

    gt_q = device_q = body_p = body_q = None
    if game_rv is not None:
        check_finite(data_path, f"synced/{ori_source}", game_rv)
        check_unit_quaternions(data_path, f"synced/{ori_source}", game_rv)
        device_q = frames.normalize(game_rv)
    if tango_pos is not None:
        check_finite(data_path, "pose/tango_pos", tango_pos)
        check_finite(data_path, "pose/tango_ori", tango_ori)
        check_unit_quaternions(data_path, "pose/tango_ori", tango_ori)
        tango_ori = frames.normalize(tango_ori)
        body_p = tango_pos
        align = np.asarray(info.get("align_tango_to_body", IDENTITY), dtype=float)
        body_q = frames.normalize(frames.quat_multiply(tango_ori, frames.quat_conjugate(align)))
        if device_q is not None:
            start_cal = np.asarray(info.get("start_calibration", IDENTITY), dtype=float)
            init_rotor = frames.quat_multiply(frames.quat_multiply(tango_ori[0], start_cal), frames.quat_conjugate(device_q[0]))
            gt_q = frames.normalize(frames.quat_multiply(init_rotor, device_q))

    start = int(info.get("start_frame", 0)) if use_start_frame else 0
    if not 0 <= start < n - 1:
        raise DataFormatError(info_path, "start_frame", f"is {start}, outside the {n} samples of {DATA_FILE}")
    seq = ImuSequence(
        name=seq_dir.name,
        t=t, gyro=gyro, accel=accel, platform="pedestrian",
        device_q=device_q, gt_q=gt_q, body_p=body_p, body_q=body_q,
        meta={
            "dataset": "ronin",
            "device": info.get("device"),
            "ori_source": ori_source,
            "start_frame": start,
            "recording_type": info.get("type"),
            "calibration": {k: info[k] for k in REQUIRED_INFO},
            "native_rate_hz": round(float(1.0 / np.median(np.diff(t))), 3),
            "ground_truth": "tango pose (body harness)" if body_p is not None else None,
            "gt_q_source": "game_rv anchored to tango (RoNIN)" if gt_q is not None else None,
        },
        source={"dataset": "ronin", "format": NAME, "path": str(seq_dir)},
    )
    if start:
        seq = seq.slice(start, n)
    return validate(seq, where=str(data_path))


# ---- writer --------------------------------------------------------------------------------

def write(seqs: Iterable[ImuSequence], out_dir, splits: dict[str, str] | None = None) -> list[Path]:
    """Write each sequence as ``out_dir/<name>/{data.hdf5, info.json}``, all or nothing.

    ``splits`` (name -> train/val/test) also writes RoNIN-style ``list_<split>.txt`` files.
    """
    out_dir = Path(out_dir)
    written: list[str] = []
    with atomic_dir(out_dir) as tmp:
        for seq in seqs:
            write_sequence(seq, tmp / seq.name)
            written.append(seq.name)
        if splits:
            for split in ("train", "val", "test"):
                names = [n for n in written if splits.get(n) == split]
                if names:
                    (tmp / f"list_{split}.txt").write_text("\n".join(names) + "\n")
    return [out_dir / n for n in written]


def _require_finite(seq: ImuSequence, name: str, value) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if not np.isfinite(value).all():
        raise SequenceError(seq.source.get("path") or seq.name, name,
                            "has invalid (NaN) samples; the RoNIN layout has no validity mask: trim or fill the sequence first")
    return value


def gyro_integration(t: np.ndarray, gyro: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """RoNIN's ``gyro_integration`` (``ronin/source/data_utils.py``): first-order quaternion
    steps ``q_i = normalize(q_{i-1} + 0.5 q_{i-1} (0, gyro_{i-1}) dt)`` from ``q0`` (w, x, y, z)."""
    return _integrate(np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(gyro, dtype=np.float64),
                      np.ascontiguousarray(q0, dtype=np.float64))


@njit(cache=True)
def _integrate(t, gyro, q0):  # numba's subset: compiled with the fast extra, plain Python without
    out = np.empty((t.shape[0], 4))
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = qw, qx, qy, qz
    for i in range(1, t.shape[0]):
        h = 0.5 * (t[i] - t[i - 1])
        wx, wy, wz = gyro[i - 1, 0], gyro[i - 1, 1], gyro[i - 1, 2]
        nw = qw + h * (-qx * wx - qy * wy - qz * wz)
        nx = qx + h * (qw * wx + qy * wz - qz * wy)
        ny = qy + h * (qw * wy - qx * wz + qz * wx)
        nz = qz + h * (qw * wz + qx * wy - qy * wx)
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw / norm, nx / norm, ny / norm, nz / norm
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = qw, qx, qy, qz
    return out


def anchored(ori: np.ndarray, tango_ori0: np.ndarray, start_cal: np.ndarray) -> np.ndarray:
    """The orientation RoNIN's ``GlobSpeedSequence.load`` makes of a source:
    ``tango_ori[0] * start_calibration * ori[0]^-1 * ori(t)``."""
    rotor = frames.quat_multiply(frames.quat_multiply(tango_ori0, start_cal), frames.quat_conjugate(ori[0]))
    return frames.quat_multiply(np.broadcast_to(rotor, ori.shape), ori)


def orientation_errors(sources: dict[str, np.ndarray], truth: np.ndarray, tango_ori0: np.ndarray,
                       start_cal: np.ndarray) -> dict[str, float]:
    """Largest angle (deg, rounded to 1e-6) between each anchored source and the true attitude."""
    out = {}
    for key, ori in sources.items():
        rel = frames.quat_multiply(frames.quat_conjugate(frames.normalize(truth)), frames.normalize(anchored(ori, tango_ori0, start_cal)))
        angle = 2.0 * np.arctan2(np.linalg.norm(rel[:, 1:], axis=1), np.abs(rel[:, 0]))  # exact near 0, unlike arccos
        out[key] = round(float(np.degrees(angle).max()), 6)
    return out


def _bias_ends(seq: ImuSequence, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(first, last) sample of ``extras[key]`` (an (N, 3) bias), zeros where it is absent."""
    b = seq.extras.get(key)
    if b is None:
        return np.zeros(3), np.zeros(3)
    b = _require_finite(seq, f"extras.{key}", b)
    if b.shape != (len(seq), 3):
        raise SequenceError(seq.name, f"extras.{key}", f"has shape {b.shape}, expected ({len(seq)}, 3)")
    return b[0], b[-1]


def write_sequence(seq: ImuSequence, seq_dir) -> None:
    seq_dir = Path(seq_dir)
    validate(seq)
    if seq.target_p is None:
        raise SequenceError(seq.name, "body_p", "RoNIN needs a trajectory (pose/tango_pos): the sequence has no ground truth")
    att = seq.gt_q if seq.gt_q is not None else seq.target_q
    if att is None:
        raise SequenceError(seq.name, "gt_q", "RoNIN needs an orientation (synced/game_rv): the sequence has none")
    tango_pos = _require_finite(seq, "body_p" if seq.body_p is not None else "gt_p", seq.target_p)
    tango_ori = _require_finite(seq, "body_q" if seq.body_q is not None else "gt_q",
                                seq.target_q if seq.target_q is not None else att)
    att = _require_finite(seq, "gt_q", att)
    game_rv = _require_finite(seq, "device_q", seq.device_q) if seq.device_q is not None else att
    start_cal = frames.canonical(frames.normalize(frames.quat_multiply(frames.quat_conjugate(tango_ori[0]), att[0])))
    grav = frames.to_scipy(att).inv().apply(-frames.GRAVITY_WORLD)  # specific force of gravity, device frame
    bg0, bg1 = _bias_ends(seq, "gt_gyro_bias")
    ba0, _ = _bias_ends(seq, "gt_accel_bias")
    gyro_cal = seq.gyro - bg0
    errors = orientation_errors({"gyro_integration_error": gyro_integration(seq.t, gyro_cal, game_rv[0]),
                                 "grv_ori_error": game_rv, "ekf_ori_error": att}, att, tango_ori[0], start_cal)
    n = len(seq)
    seq_dir.mkdir(parents=True, exist_ok=False)
    with h5py.File(seq_dir / DATA_FILE, "w", track_order=True) as f:
        s = f.create_group("synced")
        s.create_dataset("time", data=np.asarray(seq.t, dtype=np.float64), track_times=False)
        s.create_dataset("gyro", data=gyro_cal, track_times=False)
        s.create_dataset("gyro_uncalib", data=seq.gyro, track_times=False)
        s.create_dataset("acce", data=seq.accel, track_times=False)
        s.create_dataset("magnet", data=np.zeros((n, 3)), track_times=False)
        s.create_dataset("game_rv", data=game_rv, track_times=False)
        s.create_dataset("rv", data=game_rv, track_times=False)
        s.create_dataset("grav", data=grav, track_times=False)
        s.create_dataset("linacce", data=seq.accel - ba0 - grav, track_times=False)
        p = f.create_group("pose")
        p.create_dataset("tango_pos", data=tango_pos, track_times=False)
        p.create_dataset("tango_ori", data=tango_ori, track_times=False)
        p.create_dataset("ekf_ori", data=att, track_times=False)
    info = {
        "type": "simulated" if seq.source.get("kind") == "simulation" or "simulator" in seq.source else "converted",
        "device": seq.meta.get("device", "unknown"),
        "length": seq.duration,
        "date": "",
        "imu_init_gyro_bias": bg0.tolist(),
        "imu_end_gyro_bias": bg1.tolist(),
        "imu_acce_bias": ba0.tolist(),
        "imu_acce_scale": [1.0, 1.0, 1.0],
        "start_calibration": start_cal.tolist(),
        "end_calibration": start_cal.tolist(),
        "align_tango_to_body": IDENTITY,
        "start_frame": 0,
        **errors,
        "imu_reference_time": 0.0,
        "tango_reference_time": 0.0,
        "imu_time_offset": 0.0,
        "xionet_sim": {"name": seq.name, "platform": seq.platform, "meta": seq.meta, "source": seq.source},
    }
    write_json_atomic(seq_dir / INFO_FILE, info)
