"""ASL / EuRoC folder layout (EuRoC MAV, TUM-VI and many visual-inertial datasets since).

Layout, one folder per sequence (``<SEQ>`` is e.g. ``MH_01_easy``, ``dataset-room1_512_16``)::

    <SEQ>/mav0/imu0/data.csv     #timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y ..,w_RS_S_z ..,
                                 a_RS_S_x [m s^-2],a_RS_S_y ..,a_RS_S_z ..
    <SEQ>/mav0/imu0/sensor.yaml  optional: T_BS (4x4, ``data:`` row-major), rate_hz, comment,
                                 noise densities
    ground truth, the first that exists (or the one named by ``ground_truth=``):
    <SEQ>/mav0/state_groundtruth_estimate0/data.csv   EuRoC batch estimate: p_RS_R (m),
                                 q_RS (w,x,y,z), v_RS_R (m/s), b_w_RS_S (rad/s), b_a_RS_S (m/s^2)
    <SEQ>/mav0/mocap0/data.csv   TUM-VI motion capture: p_RS_R, q_RS (w,x,y,z)
    <SEQ>/mav0/vicon0/data.csv   EuRoC Vicon rooms: p_RS_R, q_RS (w,x,y,z) of the marker body
    <SEQ>/mav0/leica0/data.csv   EuRoC machine hall laser tracker: p_RS_R of the prism only
    <gt>/sensor.yaml             optional: T_BS of the tracked frame

A dataset root is a folder of ``<SEQ>`` folders; one ``<SEQ>`` or ``<SEQ>/mav0`` folder reads as
one sequence. Folders without ``mav0/imu0/data.csv`` are set aside as not recordings.

What the reader does and why:

* Columns are found by their header names (units in brackets and case ignored), so a missing
  column is reported by name; a file with no ``#`` header is read in the published column order
  (noted). Timestamps are integer nanoseconds: they are parsed as int64 and the first imu0
  timestamp (``meta["t0_ns"]``) is subtracted before converting to float seconds, so no
  precision is lost (float64 holds 1.4e18 ns only to 256 ns). Ground truth shares the clock.
* Frames: ``T_BS`` of a sensor maps its frame S into the body frame B (EuRoC's B is imu0, whose
  T_BS is the identity). A ground-truth file gives the pose T_RS of its own frame S in the world
  R, so the IMU's pose is ``T_RS * inv(T_BS_gt) * T_BS_imu``; a missing sensor.yaml means the
  identity. What was applied is written to ``meta["ground_truth_extrinsic"]``. Ground-truth
  quaternions are scalar-first world-from-frame, as the package's; R is z up in EuRoC and TUM-VI.
* Velocity: state_groundtruth_estimate0's own ``v_RS_R`` (re-derived from positions when the
  extrinsic moves the point); otherwise the central difference of positions, per stretch of
  tracking (never across lost frames). The estimate's biases, rotated into imu0, are kept as
  ``extras["gt_gyro_bias"]`` and ``extras["gt_accel_bias"]`` with their means in meta.
* Ground truth is interpolated onto imu0 time; outside its span and across holes longer than
  :data:`GT_MAX_GAP_S` it is NaN with ``gt_valid == False``, never zeros. Ground truth that does
  not overlap the IMU at all is an error (a clock mismatch).
* ``leica0`` gives positions only: the sequence has ``gt_p`` (and ``gt_v``) with ``gt_q = None``,
  which :class:`ImuSequence` allows (``has_ground_truth`` is True). Its tracked point is the
  prism; its lever arm to the IMU (14 cm in EuRoC) needs the orientation to apply, so it is not
  applied and is reported in meta. Such sequences score trajectories but cannot give the
  ground-truth attitude that ``attitude="gt"`` windows and the EKF initialisation need.
* Units are checked against gravity (:func:`check_gravity_units`) before validation; gaps in
  imu0 or the ground truth are reported in ``meta["gaps"]``, not rejected, at read time.
* Platform: the layout does not say (EuRoC is a drone, TUM-VI handheld); option ``platform``
  (default ``"pedestrian"``) labels every sequence. Native rate kept; convert resamples.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ... import frames
from ...errors import ConfigError, DataFormatError
from ..sequence import ImuSequence, ValidationLimits, interp_linear, resample_ground_truth, validate
from ._common import (
    check_finite,
    check_gravity_units,
    check_increasing,
    check_unit_quaternions,
    gaps_of,
)
from ._common import sequence_name as _safe_name
from ._common import velocity_per_stretch as _velocity
from .reading import NOT_A_RECORDING, Skipped, Survey

NAME = "euroc"
MAV = "mav0"
IMU_DIR = "imu0"
DATA_CSV = "data.csv"
SENSOR_YAML = "sensor.yaml"

IMU_COLUMNS = ("w_RS_S_x", "w_RS_S_y", "w_RS_S_z", "a_RS_S_x", "a_RS_S_y", "a_RS_S_z")
_P = ("p_RS_R_x", "p_RS_R_y", "p_RS_R_z")
_Q = ("q_RS_w", "q_RS_x", "q_RS_y", "q_RS_z")
GT_SOURCES: dict[str, tuple[str, ...]] = {
    "state_groundtruth_estimate0": _P + _Q + ("v_RS_R_x", "v_RS_R_y", "v_RS_R_z", "b_w_RS_S_x", "b_w_RS_S_y",
                                              "b_w_RS_S_z", "b_a_RS_S_x", "b_a_RS_S_y", "b_a_RS_S_z"),
    "mocap0": _P + _Q,
    "vicon0": _P + _Q,
    "leica0": _P,
}
"""Ground-truth folders in the order ``ground_truth="auto"`` tries them, and their columns."""
GT_DESCRIPTION = {
    "state_groundtruth_estimate0": "state_groundtruth_estimate0: batch estimate of the IMU pose, velocity and biases",
    "mocap0": "mocap0: motion-capture pose",
    "vicon0": "vicon0: Vicon pose of the marker body",
    "leica0": "leica0: laser-tracker position of the prism (no orientation)",
}
GT_CHOICES = ("auto", "none", *GT_SOURCES)

GT_MAX_GAP_S = 0.1
"""Ground truth is not interpolated across larger holes (leica0 runs at 20 Hz, the rest faster)."""

READ_LIMITS = ValidationLimits(max_gap_s=float("inf"))
"""Gaps are reported in meta at read time, not rejected (convert resamples across them)."""

IMU_NOISE_KEYS = ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                  "accelerometer_random_walk")


# ---- layout discovery ----------------------------------------------------------------------

def _mav0_of(path: Path) -> Path | None:
    """The folder holding ``imu0/`` for a ``<SEQ>`` or ``<SEQ>/mav0`` path, else None."""
    for cand in (path, path / MAV):
        if (cand / IMU_DIR / DATA_CSV).is_file():
            return cand
    return None


def detect(path) -> bool:
    path = Path(path)
    if _mav0_of(path) is not None:
        return True
    return path.is_dir() and any(_mav0_of(p) is not None for p in path.iterdir() if p.is_dir())


def _check_options(platform, ground_truth) -> None:
    if not isinstance(platform, str) or not platform:
        raise ConfigError(f"option platform={platform!r}: expected a platform label such as 'pedestrian' or 'quadruped'")
    if ground_truth not in GT_CHOICES:
        raise ConfigError(f"option ground_truth={ground_truth!r}: expected one of {', '.join(GT_CHOICES)}")


def survey(path, platform: str = "pedestrian", ground_truth: str = "auto", **options) -> Survey:
    """Sequence folders under ``path``; folders without ``mav0/imu0/data.csv`` set aside."""
    _check_options(platform, ground_truth)
    path = Path(path)
    if _mav0_of(path) is not None:
        return Survey([path])
    if not path.is_dir():
        raise DataFormatError(path, None, "not an ASL/EuRoC dataset: no such folder")
    units, skipped = [], []
    for p in sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if _mav0_of(p) is not None:
            units.append(p)
        else:
            skipped.append(Skipped(str(p), NOT_A_RECORDING, f"no {MAV}/{IMU_DIR}/{DATA_CSV}"))
    if not units:
        raise DataFormatError(path, None, f"not an ASL/EuRoC dataset: no <SEQ>/{MAV}/{IMU_DIR}/{DATA_CSV} found "
                                          f"({len(skipped)} folder(s) set aside)")
    return Survey(units, skipped)


def sequences(path, **options) -> list[Path]:
    return survey(path, **options).units


def sequence_name(unit, **options) -> str:
    """``<SEQ>`` for ``<SEQ>`` or ``<SEQ>/mav0`` (the name ``read(unit)`` gives)."""
    unit = Path(os.path.abspath(unit))
    return _safe_name(unit.parent if unit.name == MAV else unit)


def read(path, platform: str = "pedestrian", ground_truth: str = "auto", **options) -> list[ImuSequence]:
    """Every sequence under ``path`` (a dataset root, a ``<SEQ>`` or a ``<SEQ>/mav0`` folder).

    ``ground_truth``: ``"auto"`` (the first of :data:`GT_SOURCES` present), a folder name, or
    ``"none"``. Strict: the first sequence that fails raises; ``reading.read_dataset`` applies
    the package's skip-and-report policy over :func:`survey` instead.
    """
    return [read_sequence(u, platform=platform, ground_truth=ground_truth)
            for u in sequences(path, platform=platform, ground_truth=ground_truth)]


# ---- files ---------------------------------------------------------------------------------

def _column_name(cell: str) -> str:
    """``'#timestamp [ns]'`` -> ``'timestamp'``; ``' q_RS_w []'`` -> ``'q_rs_w'``."""
    return cell.strip().lstrip("#").split("[", 1)[0].strip().lower()


def read_table(path: Path, columns: tuple[str, ...], field: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(t_ns int64 (N,), values float64 (N, len(columns)), notes)`` from an ASL ``data.csv``.

    Columns are looked up by header name; a file with no ``#`` header line is taken in the
    published order. Non-finite values are left for the caller to judge.
    """
    path = Path(path)
    notes: list[str] = []
    if not path.is_file():
        raise DataFormatError(path, field, "file missing")
    with path.open(errors="replace") as fh:
        first = fh.readline().strip()
    try:
        with np.errstate(all="ignore"):
            data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise DataFormatError(path, field, f"not a numeric table ({str(exc).splitlines()[0]})") from None
    if data.shape[0] < 2:
        raise DataFormatError(path, field, f"has {data.shape[0]} row(s), expected at least 2")
    if first.startswith("#"):
        names = [_column_name(c) for c in first.split(",")]
        if names[0] != "timestamp":
            raise DataFormatError(path, "timestamp", f"first column is {names[0]!r}, expected the timestamp (ns)")
        if data.shape[1] != len(names):
            raise DataFormatError(path, field, f"has {data.shape[1]} columns but its header names {len(names)}")
        index = []
        for col in columns:
            if col.lower() not in names:
                raise DataFormatError(path, col, f"column missing (header: {first})")
            index.append(names.index(col.lower()))
    else:
        if data.shape[1] < 1 + len(columns):
            raise DataFormatError(path, field, f"has {data.shape[1]} columns and no header, expected {1 + len(columns)}")
        index = list(range(1, 1 + len(columns)))
        notes.append(f"{path.parent.name}/{path.name} has no header: columns taken in the published order")
    try:
        t_ns = np.loadtxt(path, delimiter=",", comments="#", usecols=0, ndmin=1, dtype=np.int64)
    except (ValueError, OverflowError):
        t_f = data[:, 0]
        check_finite(path, "timestamp", t_f.reshape(-1, 1))
        t_ns = np.round(t_f).astype(np.int64)
        notes.append(f"{path.parent.name}/{path.name}: timestamps are not integer nanoseconds; parsed as floating "
                     "point (precision ~256 ns)")
    return t_ns, data[:, index], notes


def _scalar(value: str, path: Path, key: str):
    value = value.strip()
    if value.startswith("["):
        if not value.endswith("]"):
            raise DataFormatError(path, key, "unterminated list")
        try:
            return [float(v) for v in value[1:-1].split(",") if v.strip()]
        except ValueError:
            raise DataFormatError(path, key, f"expected a list of numbers, got {value!r}") from None
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value


def _strip_comment(line: str) -> str:
    if line.lstrip().startswith("#"):
        return ""
    k = line.find(" #")
    return line if k < 0 else line[:k]


def read_sensor_yaml(path: Path) -> dict | None:
    """The subset of an ASL ``sensor.yaml`` the reader uses: top-level ``key: value`` scalars
    and one level of nested mappings (``T_BS: {cols, rows, data: [...]}``); lists may span lines.

    A small parser rather than a YAML dependency: these files are flat, and anything it does
    not understand is ignored rather than guessed. None when the file is absent.
    """
    path = Path(path)
    if not path.is_file():
        return None
    lines = path.read_text(errors="replace").splitlines()
    out: dict = {}
    current: str | None = None
    i = 0
    while i < len(lines):
        line = _strip_comment(lines[i]).rstrip()
        i += 1
        if not line.strip() or line.strip() in ("---", "%YAML:1.0"):
            continue
        indent = len(line) - len(line.lstrip())
        key, sep, value = line.strip().partition(":")
        if not sep:
            continue
        key, value = key.strip(), value.strip()
        if value.startswith("[") and "]" not in value:
            while i < len(lines) and "]" not in value:
                value += " " + _strip_comment(lines[i]).strip()
                i += 1
        if indent == 0:
            if value == "":
                out[key], current = {}, key
            else:
                out[key], current = _scalar(value, path, key), None
        elif current is not None and value != "":
            out[current][key] = _scalar(value, path, f"{current}.{key}")
    return out


def extrinsic_of(yaml: dict | None, path: Path) -> np.ndarray | None:
    """``T_BS`` (4x4, frame S into body B) from a parsed sensor.yaml, checked to be rigid."""
    if yaml is None or "T_BS" not in yaml:
        return None
    block = yaml["T_BS"]
    data = block.get("data") if isinstance(block, dict) else block
    if not isinstance(data, list) or len(data) != 16:
        raise DataFormatError(path, "T_BS.data", f"expected 16 numbers (a row-major 4x4 matrix), got {data!r}")
    T = np.asarray(data, dtype=float).reshape(4, 4)
    if not np.isfinite(T).all() or np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-6:
        raise DataFormatError(path, "T_BS.data", f"last row is {T[3].tolist()}, expected [0, 0, 0, 1]")
    R = T[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > 1e-3 or np.linalg.det(R) <= 0:
        raise DataFormatError(path, "T_BS.data", f"rotation block is not a rotation (max |R^T R - I| = {err:.2e}, "
                                                 f"det = {np.linalg.det(R):.4f})")
    U, _, Vt = np.linalg.svd(R)  # files round to ~5 digits: take the nearest rotation
    T[:3, :3] = U @ Vt
    return T


# ---- one sequence --------------------------------------------------------------------------

def _round(T: np.ndarray | None) -> list | None:
    return None if T is None else np.round(T, 9).tolist()


def read_sequence(unit, platform: str = "pedestrian", ground_truth: str = "auto") -> ImuSequence:
    _check_options(platform, ground_truth)
    unit = Path(unit)
    mav0 = _mav0_of(unit)
    if mav0 is None:
        raise DataFormatError(unit / MAV / IMU_DIR / DATA_CSV, "imu0", "file missing")
    name = sequence_name(unit)
    imu_path = mav0 / IMU_DIR / DATA_CSV
    t_ns, imu, notes = read_table(imu_path, IMU_COLUMNS, "imu0")
    t0_ns = int(t_ns[0])
    t = (t_ns - t0_ns).astype(np.float64) / 1e9
    check_increasing(imu_path, "timestamp", t)
    gyro, accel = imu[:, :3], imu[:, 3:]
    check_finite(imu_path, "w_RS_S", gyro)
    check_finite(imu_path, "a_RS_S", accel)
    check_gravity_units(imu_path, "a_RS_S", t, accel, gyro)

    imu_yaml_path = mav0 / IMU_DIR / SENSOR_YAML
    imu_yaml = read_sensor_yaml(imu_yaml_path)
    T_imu = extrinsic_of(imu_yaml, imu_yaml_path)
    native = round(float(1.0 / np.median(np.diff(t))), 3)
    meta: dict = {
        "dataset": "euroc",
        "device": (imu_yaml or {}).get("comment") or None,
        "native_rate_hz": native,
        "t0_ns": t0_ns,
        "time_origin": "first imu0/data.csv timestamp (t0_ns); ground truth on the same clock",
        "imu_sensor_yaml": str(imu_yaml_path) if imu_yaml is not None else None,
        "time_base": "imu0",
    }
    declared = (imu_yaml or {}).get("rate_hz")
    if isinstance(declared, (int, float)):
        meta["rate_hz_declared"] = float(declared)
        if abs(native - declared) > 0.05 * declared:
            notes.append(f"imu0 runs at {native:.1f} Hz, sensor.yaml declares rate_hz {declared}")
    noise = {k: float(imu_yaml[k]) for k in IMU_NOISE_KEYS if isinstance((imu_yaml or {}).get(k), (int, float))}
    if noise:
        meta["imu_noise"] = noise
    gaps = gaps_of(t, "imu0")

    source = _ground_truth_source(mav0, ground_truth)
    kw: dict = {}
    extras: dict = {}
    if source is None:
        meta["ground_truth"] = None
        notes.append("no ground truth" if ground_truth != "none" else "ground truth not read (ground_truth=none)")
    else:
        gt, gt_meta, gt_notes, t_gt = _read_ground_truth(mav0, source, t0_ns, t, T_imu)
        gaps += gaps_of(t_gt, source)
        notes += gt_notes
        meta.update(gt_meta)
        kw = {k: gt[k] for k in ("gt_p", "gt_q", "gt_v", "gt_valid") if k in gt}
        extras = {k: gt[k] for k in ("gt_gyro_bias", "gt_accel_bias") if k in gt}
        meta["gt_valid_fraction"] = round(float(gt["gt_valid"].mean()), 4)
    meta["gaps"] = gaps
    meta["notes"] = notes
    seq = ImuSequence(
        name=name, t=t, gyro=gyro, accel=accel, platform=platform, extras=extras, meta=meta,
        source={"dataset": "euroc", "format": NAME, "path": str(unit)}, **kw,
    )
    return validate(seq, where=str(imu_path), limits=READ_LIMITS)


def _ground_truth_source(mav0: Path, ground_truth: str) -> str | None:
    if ground_truth == "none":
        return None
    if ground_truth != "auto":
        path = mav0 / ground_truth / DATA_CSV
        if not path.is_file():
            raise DataFormatError(path, "ground_truth", f"file missing (option ground_truth={ground_truth})")
        return ground_truth
    return next((s for s in GT_SOURCES if (mav0 / s / DATA_CSV).is_file()), None)


def _read_ground_truth(mav0: Path, source: str, t0_ns: int, t_imu: np.ndarray, T_imu: np.ndarray | None):
    """Ground truth of ``source`` carried to imu0 and sampled on its timestamps."""
    path = mav0 / source / DATA_CSV
    yaml_path = mav0 / source / SENSOR_YAML
    t_ns, data, notes = read_table(path, GT_SOURCES[source], source)
    t_gt = (t_ns - t0_ns).astype(np.float64) / 1e9
    check_increasing(path, "timestamp", t_gt)
    T_gt = extrinsic_of(read_sensor_yaml(yaml_path), yaml_path)
    # pose of imu0 in the ground-truth frame S: inv(T_BS_gt) * T_BS_imu (missing = identity)
    T_si = np.linalg.inv(T_gt if T_gt is not None else np.eye(4)) @ (T_imu if T_imu is not None else np.eye(4))
    moved = float(np.linalg.norm(T_si[:3, 3]))
    rotated = float(np.abs(T_si[:3, :3] - np.eye(3)).max()) > 1e-9
    p = data[:, 0:3]
    has_q = source != "leica0"
    extrinsic = {"T_BS_ground_truth": _round(T_gt), "T_BS_imu": _round(T_imu), "T_ground_truth_imu": _round(T_si),
                 "ground_truth_sensor_yaml": str(yaml_path) if T_gt is not None else None}
    out_v = None
    biases = None
    if has_q:
        q = data[:, 3:7]
        finite = np.isfinite(q).all(axis=1)
        check_unit_quaternions(path, "q_RS", q)
        q = np.where(finite[:, None], q, np.nan)
        q[finite] = frames.normalize(q[finite])
        if moved or rotated:
            q_si = frames.rotmat_to_quat(T_si[:3, :3])
            p = p.copy()
            p[finite] = p[finite] + frames.rotate(q[finite], np.tile(T_si[:3, 3], (int(finite.sum()), 1)))
            q[finite] = frames.normalize(frames.quat_multiply(q[finite], np.tile(q_si, (int(finite.sum()), 1))))
            extrinsic["applied"] = "pose carried to imu0: T_RS * inv(T_BS_ground_truth) * T_BS_imu"
        else:
            extrinsic["applied"] = "none needed (identity)"
        if source == "state_groundtruth_estimate0":
            R_is = T_si[:3, :3].T  # rotates S-frame vectors into imu0
            biases = (data[:, 10:13] @ R_is.T, data[:, 13:16] @ R_is.T)
            if moved:
                notes.append("state_groundtruth_estimate0 velocity re-derived from positions moved to imu0")
            else:
                out_v = data[:, 7:10]
    else:
        q = None
        if moved or rotated:
            extrinsic["applied"] = (f"not applied: position only, the {moved:.3f} m lever arm from the prism to imu0 "
                                    "needs the orientation")
            notes.append(f"leica0 gives the prism position; its {moved:.3f} m lever arm to imu0 is not applied "
                         "(no orientation)")
        else:
            extrinsic["applied"] = "none needed (identity)"
    if out_v is None:
        out_v = _velocity(t_gt, p, GT_MAX_GAP_S)
        gt_velocity = "central difference of ground-truth positions"
    else:
        gt_velocity = "v_RS_R from state_groundtruth_estimate0"
    ok = np.isfinite(p).all(axis=1) & np.isfinite(out_v).all(axis=1)
    if q is not None:
        ok &= np.isfinite(q).all(axis=1)
    if biases is not None:
        ok &= np.isfinite(biases[0]).all(axis=1) & np.isfinite(biases[1]).all(axis=1)
    try:
        gt = resample_ground_truth(t_gt, t_imu, p=p, q=q, v=out_v, valid=ok, max_gap_s=GT_MAX_GAP_S)
    except ValueError as exc:
        raise DataFormatError(path, source, f"unusable ground truth ({exc})") from None
    valid = gt["gt_valid"]
    if not valid.any():
        raise DataFormatError(path, "timestamp", f"ground truth ({t_gt[0]:.3f}-{t_gt[-1]:.3f} s) does not overlap imu0 "
                                                 f"(0-{t_imu[-1]:.3f} s after t0_ns): different clocks?")
    meta: dict = {"ground_truth": GT_DESCRIPTION[source], "ground_truth_source": source,
                  "ground_truth_extrinsic": extrinsic, "gt_velocity": gt_velocity,
                  "gt_orientation": None if q is None else "q_RS (w, x, y, z), world-from-imu0 after the extrinsic"}
    if biases is not None:
        for key, b in zip(("gt_gyro_bias", "gt_accel_bias"), biases, strict=True):
            bb = interp_linear(t_gt[ok], b[ok], t_imu)
            bb[~valid] = np.nan
            gt[key] = bb
        meta["gt_biases"] = {
            "gyro_mean_rad_s": np.round(np.nanmean(gt["gt_gyro_bias"], axis=0), 9).tolist(),
            "accel_mean_m_s2": np.round(np.nanmean(gt["gt_accel_bias"], axis=0), 9).tolist(),
            "extras": ["gt_gyro_bias", "gt_accel_bias"],
            "frame": "imu0",
        }
    return gt, meta, notes, t_gt
