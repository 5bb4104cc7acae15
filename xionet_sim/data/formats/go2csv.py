"""Go2-style phone-on-robot log: a documented CSV layout (defined by this project).

A phone is strapped to a quadruped (Unitree Go2 class); the robot's LiDAR odometry gives the
reference trajectory. One folder per sequence::

    <seq>/imu.csv        header: timestamp,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z
                         timestamp in s (strictly increasing, ~100 Hz), gyro rad/s,
                         accel m/s^2 specific force (+9.81 up at rest), phone frame
    <seq>/odometry.csv   header: timestamp,x,y,z,qw,qx,qy,qz
                         LiDAR-odometry pose of the robot body in its odometry frame (z up),
                         same clock as imu.csv, any rate (typically 10-20 Hz)
    <seq>/meta.json      optional: {"robot": "go2", "device": "...", "platform": "quadruped",
                         "phone_in_body_q": [w,x,y,z], "phone_in_body_p": [x,y,z]}

A dataset is a folder of such sequence folders. Mapping: the odometry pose is the robot
body, i.e. the odometry target -> ``body_p/body_q``; the phone's own pose is the body pose
composed with the mount (``phone_in_body_*``, identity when not given) -> ``gt_p/gt_q``.
The phone's native rate is kept on read; ``data convert`` resamples to 200 Hz.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ... import frames
from ...errors import DataFormatError, SequenceError
from ..sequence import ImuSequence, resample_ground_truth, validate
from ..store import write_json_atomic
from ._common import atomic_dir, check_finite, check_increasing, check_unit_quaternions, load_columns

NAME = "go2csv"
IMU_FILE, ODOM_FILE, META_FILE = "imu.csv", "odometry.csv", "meta.json"
IMU_HEADER = ["timestamp", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]
ODOM_HEADER = ["timestamp", "x", "y", "z", "qw", "qx", "qy", "qz"]
GT_MAX_GAP_S = 0.5
"""Odometry poses farther apart than this (s) are a tracking loss: no ground truth between."""


def _is_sequence_dir(path: Path) -> bool:
    """A folder with either log file (a missing imu.csv is then reported by name)."""
    return (path / IMU_FILE).is_file() or (path / ODOM_FILE).is_file()


def detect(path) -> bool:
    path = Path(path)
    return _is_sequence_dir(path) or (path.is_dir() and any(_is_sequence_dir(p) for p in path.iterdir() if p.is_dir()))


def sequences(path, **options) -> list[Path]:
    path = Path(path)
    if _is_sequence_dir(path):
        return [path]
    found = sorted(p for p in path.iterdir() if p.is_dir() and _is_sequence_dir(p)) if path.is_dir() else []
    if not found:
        raise DataFormatError(path, None, f"no sequence folders with {IMU_FILE} / {ODOM_FILE} found")
    return found


def sequence_name(unit, **options) -> str:
    """The name ``read(unit)`` gives its sequence (lets convert skip finished ones unread)."""
    return Path(unit).name


def read(path, **options) -> list[ImuSequence]:
    return [read_sequence(p) for p in sequences(path)]


def _read_csv(path: Path, header: list[str], field: str) -> np.ndarray:
    if not path.is_file():
        raise DataFormatError(path, field, "file missing")
    with path.open() as fh:
        first = fh.readline().strip()
    names = [c.strip() for c in first.split(",")]
    if names != header:
        raise DataFormatError(path, "header", f"is {first!r}, expected {','.join(header)!r}")
    return load_columns(path, len(header), field, delimiter=",", skiprows=1)


def read_sequence(seq_dir) -> ImuSequence:
    seq_dir = Path(seq_dir)
    imu_path, odom_path, meta_path = seq_dir / IMU_FILE, seq_dir / ODOM_FILE, seq_dir / META_FILE
    imu = _read_csv(imu_path, IMU_HEADER, "imu")
    check_increasing(imu_path, "timestamp", imu[:, 0])
    check_finite(imu_path, "gyro", imu[:, 1:4])
    check_finite(imu_path, "accel", imu[:, 4:7])
    meta = {}
    if meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DataFormatError(meta_path, None, f"not valid UTF-8 JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise DataFormatError(meta_path, None, f"expected a JSON object, got {type(meta).__name__}")
    q_mount = np.asarray(meta.get("phone_in_body_q", [1.0, 0.0, 0.0, 0.0]), dtype=float)
    p_mount = np.asarray(meta.get("phone_in_body_p", [0.0, 0.0, 0.0]), dtype=float)
    if q_mount.shape != (4,) or abs(np.linalg.norm(q_mount) - 1.0) > 1e-3:
        raise DataFormatError(meta_path, "phone_in_body_q", "expected a unit quaternion [w, x, y, z]")
    if p_mount.shape != (3,):
        raise DataFormatError(meta_path, "phone_in_body_p", "expected [x, y, z] in metres")
    t = imu[:, 0]
    kw = {}
    if odom_path.is_file():
        odom = _read_csv(odom_path, ODOM_HEADER, "odometry")
        check_increasing(odom_path, "timestamp", odom[:, 0])
        check_finite(odom_path, "position", odom[:, 1:4])
        check_finite(odom_path, "orientation", odom[:, 4:8])
        check_unit_quaternions(odom_path, "orientation", odom[:, 4:8], tol=1e-3)
        try:
            body = resample_ground_truth(odom[:, 0], t, p=odom[:, 1:4], q=frames.normalize(odom[:, 4:8]), max_gap_s=GT_MAX_GAP_S)
        except ValueError as exc:
            raise DataFormatError(odom_path, "timestamp", f"odometry does not overlap the IMU log ({exc})") from None
        valid = body["gt_valid"]
        if not valid.any():
            raise DataFormatError(odom_path, "timestamp", "odometry does not overlap the IMU log in time")
        body_p, body_q = body["gt_p"], body["gt_q"]
        gt_q = np.full_like(body_q, np.nan)
        gt_p = np.full_like(body_p, np.nan)
        gt_q[valid] = frames.normalize(frames.quat_multiply(body_q[valid], q_mount))
        gt_p[valid] = body_p[valid] + frames.rotate(body_q[valid], np.tile(p_mount, (int(valid.sum()), 1)))
        kw = {"body_p": body_p, "body_q": body_q, "gt_p": gt_p, "gt_q": gt_q, "gt_valid": valid}
    seq = ImuSequence(
        name=seq_dir.name, t=t, gyro=imu[:, 1:4], accel=imu[:, 4:7], platform=str(meta.get("platform", "quadruped")),
        meta={"dataset": "go2csv", "robot": meta.get("robot", "go2"), "device": meta.get("device"),
              "native_rate_hz": round(float(1.0 / np.median(np.diff(t))), 3),
              "ground_truth": "lidar odometry (robot body)" if kw else None,
              "phone_in_body_q": q_mount.tolist(), "phone_in_body_p": p_mount.tolist()},
        source={"dataset": "go2csv", "format": NAME, "path": str(seq_dir)},
        **kw,
    )
    return validate(seq, where=str(imu_path))


# ---- writer --------------------------------------------------------------------------------

def write(seqs: Iterable[ImuSequence], out_dir) -> list[Path]:
    """Write each sequence as ``out_dir/<name>/{imu,odometry}.csv + meta.json``, atomically.

    Odometry rows are the target pose at the IMU timestamps where it is valid.
    """
    out_dir = Path(out_dir)
    written = []
    with atomic_dir(out_dir) as tmp:
        for seq in seqs:
            validate(seq)
            d = tmp / seq.name
            d.mkdir()
            np.savetxt(d / IMU_FILE, np.column_stack([seq.t, seq.gyro, seq.accel]), delimiter=",",
                       header=",".join(IMU_HEADER), comments="", fmt="%.17g")
            if seq.target_p is not None:
                if seq.target_q is None:
                    raise SequenceError(seq.name, "body_q", "odometry.csv needs an orientation with each position")
                ok = seq.valid & np.isfinite(seq.target_p).all(axis=1) & np.isfinite(seq.target_q).all(axis=1)
                np.savetxt(d / ODOM_FILE, np.column_stack([seq.t[ok], seq.target_p[ok], seq.target_q[ok]]), delimiter=",",
                           header=",".join(ODOM_HEADER), comments="", fmt="%.17g")
            meta = {"robot": seq.meta.get("robot", "go2"), "device": seq.meta.get("device"), "platform": seq.platform}
            for key in ("phone_in_body_q", "phone_in_body_p"):
                if key in seq.meta:
                    meta[key] = seq.meta[key]
            write_json_atomic(d / META_FILE, meta)
            written.append(out_dir / seq.name)
    return written
