"""Tyrex "benchmarks-attitude-smartphones" recordings (Michel et al., PerCom 2017).

Upstream layout (``../shared/realdata/tyrex/README.md`` gives the format facts)::

    ROOT/datasets/android/<SEQ>/   accelerometer.txt, gyroscope-calibrated.txt, gyroscope.txt,
                                   rotation-vector.txt (t x y z w acc), record.properties,
                                   timeAlignment.txt          -- t in s since start
    ROOT/datasets/ios/<SEQ>/       accelerometer.txt (-g units), gyroscope.txt,
                                   attitude.txt (t qw qx qy qz), description.txt (BootTime),
                                   timeAlignment.txt          -- t in s since boot
    ROOT/datasets/qualisys/<SEQ>.mat   motion capture, 60 Hz, mm, NaN for lost frames

``<SEQ>`` is ``Subject_Phone_Disturbance_Mode`` (e.g. ``Thibaud_Nexus5_NoDist_Texting``); a
trailing token (``..._old``) is kept as ``meta["variant"]``. Beside the recordings upstream ships
``calib_*`` folders (phone on a table, no motion capture): :func:`survey` sets them aside as not
recordings, and so any folder without ``accelerometer.txt``.

What the reader does and why:

* One time base: the accelerometer timestamps (relative to the recording start; iOS minus
  ``BootTime``). The gyro and the phone's orientation estimate are interpolated onto it
  (linear / slerp), and the sequence is trimmed to the span all streams cover, so no value
  is extrapolated. The native rate is kept: resampling to 200 Hz happens in ``convert``.
* iOS accelerometers report ``-raw`` in g: specific force is ``-9.80665 * raw`` m/s^2.
* Android uses the OS's bias-compensated ``gyroscope-calibrated.txt`` unless
  ``gyro="uncalibrated"`` (raw ``gyroscope.txt`` columns 1-3, drift estimate dropped).
* iOS writes the raw rate (CMGyroData) to ``gyroscope.txt``, while its ``attitude.txt``
  (CMAttitude) comes from a bias-compensated gyro. The default ``gyro="calibrated"`` removes
  the constant bias that the phone's own attitude implies (:func:`attitude_gyro_bias`), so both
  platforms give what their OS calibrates. The shared iPhone 5's is ~0.11 rad/s about x (6
  deg/s; the motion capture gives 0.094): uncorrected, an EKF whose gyro-bias prior is a few
  1e-3 rad/s gated half of even true displacements and diverged. The removed bias is in
  ``meta["gyro_bias_removed"]``; it is per recording and non-causal (a median over the
  recording), and it carries the attitude's own errors (~0.02 rad/s against the motion
  capture here).
* Ground truth: the Qualisys rigid body holding the phone. Frame ``k`` is at mocap time
  ``k / FrameRate``; phone time = mocap time - ``timeAlignment`` offset. Positions mm -> m,
  ``Rotations`` is a column-major 3x3 rigid-body-to-world matrix. Lost frames (NaN) become
  ``gt_valid == False``, never zeros. The rigid body is the phone itself (within a few
  degrees and centimetres), so it goes to ``gt_*``; there is no separate body trajectory.
  Velocity is the central difference of the 60 Hz positions.
* Ground truth is matched to ``qualisys/<SEQ>.mat`` exactly, else ignoring case (with a note in
  ``meta["notes"]``); a recording with no motion capture reads without ground truth (noted).
  ``timeAlignment.txt`` is needed only when there is motion capture to align.
* Units are checked against gravity seen in quasi-static stretches (or the mean |accel|
  when there are none), never the median |accel|: running in hand has medians of 20+ m/s^2.
* Gaps in any sensor stream are reported in ``meta["gaps"]`` rather than rejected here.
* Known quirks: the Nexus 5 accelerometer clips at +-2 g per axis (``meta["accel_range_g"]``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ... import frames
from ...errors import DataFormatError
from ..sequence import ImuSequence, ValidationLimits, interp_linear, interp_quaternions, resample_ground_truth, validate
from ._common import (
    G_STANDARD,
    check_finite,
    check_gravity_units,
    check_increasing,
    check_unit_quaternions,
    gaps_of,
    load_columns,
    overlap,
)
from .reading import NOT_A_RECORDING, Skipped, Survey

NAME = "tyrex"

MM_TO_M = 1e-3
GT_MAX_GAP_S = 0.1
"""Ground truth interpolated across at most this much lost tracking (6 frames at 60 Hz)."""

ACCEL_RANGE_G = {"Nexus5": 2.0, "iPhone5": 8.0}
"""Accelerometer full-scale per axis (g) seen in the recordings (DESIGN.md)."""

READ_LIMITS = ValidationLimits(max_gap_s=float("inf"))
"""Gaps are reported in meta at read time, not rejected (convert resamples across them)."""

CARRYING_MODES = {
    "texting": "texting", "frontpocket": "front_pocket", "backpocket": "back_pocket", "swinging": "swinging",
    "phoning": "phoning", "ar": "ar", "runninghand": "running_hand", "runningpocket": "running_pocket",
}
"""Upstream mode tokens, matched case-insensitively (upstream spells ``BackPocket`` and
``Backpocket``), -> the carrying-mode names used across the package."""

_MODE_RE = re.compile(r"(?<=[a-z0-9])(?=[A-Z])")


def carrying_mode(mode: str) -> str:
    """``FrontPocket`` -> ``front_pocket``, ``AR`` -> ``ar``, ``Backpocket`` -> ``back_pocket``."""
    return CARRYING_MODES.get(mode.lower(), _MODE_RE.sub("_", mode).lower())


def parse_name(name: str) -> dict:
    """Subject, phone, disturbance, carrying mode and any trailing variant (``_old``) of
    ``Subject_Phone_Dist_Mode[_variant]``."""
    parts = name.split("_")
    if len(parts) < 4:
        return {"subject": None, "phone": None, "disturbance": None, "carrying_mode": carrying_mode(parts[-1]),
                "variant": None}
    mode, rest = parts[3], parts[4:]
    if mode.lower() not in CARRYING_MODES and "".join(parts[3:]).lower() in CARRYING_MODES:
        mode, rest = "".join(parts[3:]), []
    return {
        "subject": parts[0],
        "phone": parts[1],
        "disturbance": parts[2],
        "carrying_mode": carrying_mode(mode),
        "variant": "_".join(rest) or None,
    }


# ---- layout discovery ----------------------------------------------------------------------

def _is_sequence_dir(path: Path) -> bool:
    return path.is_dir() and (path / "accelerometer.txt").is_file() and (
        (path / "record.properties").is_file() or (path / "description.txt").is_file()
        or path.parent.name in ("android", "ios"))


def is_calibration(path: Path) -> bool:
    """Upstream's ``calib_*`` folders: the phone still or turned on a table, no motion capture."""
    return path.name.lower().startswith("calib")


def _datasets_dir(path: Path) -> Path | None:
    for cand in (path / "datasets", path):
        if (cand / "android").is_dir() or (cand / "ios").is_dir():
            return cand
    return None


def detect(path) -> bool:
    path = Path(path)
    return _datasets_dir(path) is not None or _is_sequence_dir(path)


def survey(path, **options) -> Survey:
    """Recording folders under ``path``; calibration folders and stray folders set aside."""
    path = Path(path)
    if _is_sequence_dir(path):
        if is_calibration(path):
            return Survey([], [Skipped(str(path), NOT_A_RECORDING, "calibration folder (calib_*: no motion capture)")])
        return Survey([path])
    root = _datasets_dir(path)
    if root is None:
        raise DataFormatError(path, None, "not a Tyrex dataset: expected datasets/android/<SEQ>/ or datasets/ios/<SEQ>/ folders, or one sequence folder with accelerometer.txt")
    units, skipped = [], []
    for p in sorted(p for sub in ("android", "ios") if (root / sub).is_dir() for p in (root / sub).iterdir()):
        if not p.is_dir() or p.name.startswith("."):
            continue
        if is_calibration(p):
            skipped.append(Skipped(str(p), NOT_A_RECORDING, "calibration folder (calib_*: no motion capture)"))
        elif not _is_sequence_dir(p):
            skipped.append(Skipped(str(p), NOT_A_RECORDING, "no accelerometer.txt"))
        else:
            units.append(p)
    if not units:
        raise DataFormatError(root, None, f"no recordings found under android/ or ios/ ({len(skipped)} folder(s) set aside)")
    return Survey(units, skipped)


def sequences(path, **options) -> list[Path]:
    return survey(path, **options).units


def sequence_name(unit, **options) -> str:
    """The name ``read(unit)`` gives its sequence (lets convert skip finished ones unread)."""
    return Path(unit).name


def read(path, gyro: str = "calibrated", **options) -> list[ImuSequence]:
    """Every recording under ``path`` (a dataset root or one recording folder).

    Strict: the first recording that fails raises. ``reading.read_dataset`` applies the
    package's skip-and-report policy over :func:`survey` instead.
    """
    return [read_sequence(p, gyro=gyro) for p in sequences(path)]


# ---- one recording -------------------------------------------------------------------------

def _read_ini(path: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for line in path.read_text(errors="replace").splitlines():
        if "=" in line and not line.strip().startswith(("#", ";", "[")):
            key, value = line.split("=", 1)
            out[key.strip()] = value.strip()
    return out


def _read_offset(seq_dir: Path) -> float | None:
    """The phone-to-mocap offset, or None when the file is absent (no ground truth then)."""
    path = seq_dir / "timeAlignment.txt"
    if not path.is_file():
        return None
    try:
        values = np.loadtxt(path, ndmin=1)
    except ValueError:
        raise DataFormatError(path, "timeAlignment", "expected one number (seconds)") from None
    if values.size != 1 or not np.isfinite(values[0]):
        raise DataFormatError(path, "timeAlignment", f"expected one finite number, got {values.size} value(s)")
    return float(values[0])


def _stream(path: Path, columns, field: str, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    data = load_columns(path, columns, field)
    t = data[:, 0] - t0
    check_increasing(path, f"{field}.time", t)
    check_finite(path, field, data[:, 1:])
    return t, data[:, 1:]


def attitude_gyro_bias(t_gyr: np.ndarray, gyr: np.ndarray, t_ori: np.ndarray, q_ori: np.ndarray,
                       where: str | Path = "attitude.txt") -> np.ndarray:
    """The constant gyro bias (3,) implied by the phone's attitude estimate: the median over the
    recording of the raw rate minus the body rate of successive attitude quaternions
    (world-from-sensor, so ``log(R_k^T R_k+1) / dt`` is the rate in the sensor frame). The
    median keeps the estimate off the attitude filter's fast corrections."""
    dt = np.diff(t_ori)
    w_att = frames.body_rates(q_ori, t_ori)
    t_mid = 0.5 * (t_ori[:-1] + t_ori[1:])
    use = (dt > 0) & (t_mid >= t_gyr[0]) & (t_mid <= t_gyr[-1])
    if use.sum() < 10:
        raise DataFormatError(where, "time", "too few attitude samples inside the gyroscope's time span "
                              "to estimate the gyro bias (read with gyro='uncalibrated')")
    return np.median(interp_linear(t_gyr, gyr, t_mid[use]) - w_att[use], axis=0)


def read_sequence(seq_dir, gyro: str = "calibrated") -> ImuSequence:
    seq_dir = Path(seq_dir)
    if gyro not in ("calibrated", "uncalibrated"):
        raise DataFormatError(seq_dir, "gyro", f"option gyro={gyro!r}; expected 'calibrated' or 'uncalibrated'")
    name = seq_dir.name
    ios = (seq_dir / "description.txt").is_file() and not (seq_dir / "record.properties").is_file()
    info = parse_name(name)
    meta: dict = {"dataset": "tyrex", **info}
    if ios:
        desc = _read_ini(seq_dir / "description.txt")
        if "BootTime" not in desc:
            raise DataFormatError(seq_dir / "description.txt", "BootTime", "missing (iOS timestamps are seconds since boot)")
        try:
            t0 = float(desc["BootTime"])
        except ValueError:
            raise DataFormatError(seq_dir / "description.txt", "BootTime", f"not a number: {desc['BootTime']!r}") from None
        t_acc, acc_raw = _stream(seq_dir / "accelerometer.txt", 4, "accelerometer", t0)
        accel = -G_STANDARD * acc_raw
        t_gyr, gyr = _stream(seq_dir / "gyroscope.txt", 4, "gyroscope", t0)
        gyro_file = "gyroscope.txt"
        t_ori, q_ori = _stream(seq_dir / "attitude.txt", 5, "attitude", t0)  # w x y z
        ori_file = seq_dir / "attitude.txt"
        meta.update(os="ios", device=f"Apple {info['phone']}" if info["phone"] else "Apple iPhone", accel_units_source="-g")
    else:
        props_path = seq_dir / "record.properties"
        props = _read_ini(props_path) if props_path.is_file() else {}
        t_acc, accel = _stream(seq_dir / "accelerometer.txt", 4, "accelerometer")
        if gyro == "calibrated":
            gyro_file = "gyroscope-calibrated.txt"
            t_gyr, gyr = _stream(seq_dir / gyro_file, 4, "gyroscope-calibrated")
        else:
            gyro_file = "gyroscope.txt"
            t_gyr, gyr = _stream(seq_dir / gyro_file, 7, "gyroscope")
            gyr = gyr[:, :3]
        ori_file = seq_dir / "rotation-vector.txt"
        t_ori, rv = _stream(ori_file, 6, "rotation-vector")
        q_ori = rv[:, [3, 0, 1, 2]]  # file order x y z w (then heading accuracy)
        device = " ".join(v for v in (props.get("Manufacturer"), props.get("Model")) if v) or info["phone"]
        meta.update(os="android", device=device, os_version=props.get("OSVersion"), accel_units_source="m/s^2")
    check_unit_quaternions(ori_file, "quaternion", q_ori)
    q_ori = frames.normalize(q_ori)
    if ios and gyro == "calibrated":
        bias = attitude_gyro_bias(t_gyr, gyr, t_ori, q_ori, ori_file)
        gyr = gyr - bias
        gyro_file = "gyroscope.txt minus the bias implied by attitude.txt"
        meta["gyro_bias_removed"] = [round(float(b), 6) for b in bias]

    # units sanity on the raw streams before anything is interpolated (running is far from 1 g)
    check_gravity_units(seq_dir / "accelerometer.txt", "accelerometer", t_acc, accel, interp_linear(t_gyr, gyr, t_acc))

    gaps = gaps_of(t_acc, "accelerometer") + gaps_of(t_gyr, "gyroscope") + gaps_of(t_ori, ori_file.stem)
    lo, hi = overlap((t_acc[0], t_acc[-1]), (t_gyr[0], t_gyr[-1]), (t_ori[0], t_ori[-1]))
    keep = (t_acc >= lo) & (t_acc <= hi)
    if keep.sum() < 2:
        raise DataFormatError(seq_dir, "time", "accelerometer, gyroscope and orientation streams do not overlap in time")
    t = t_acc[keep]
    accel = accel[keep]
    gyro_on_t = interp_linear(t_gyr, gyr, t)
    device_q = interp_quaternions(t_ori, q_ori, t)

    phone = info["phone"] or ""
    meta.update(
        native_rate_hz=round(float(1.0 / np.median(np.diff(t))), 3),
        gyro_source=gyro_file,
        gaps=gaps,
        accel_range_g=ACCEL_RANGE_G.get(phone),
        time_base="accelerometer",
    )
    notes: list[str] = []
    mocap = find_mocap(seq_dir, name)
    offset = _read_offset(seq_dir)
    meta["time_offset_s"] = offset
    gt = None
    if mocap is not None and mocap.name != f"{name}.mat":
        notes.append(f"motion capture matched case-insensitively: {mocap.name} for folder {name}")
    if mocap is not None and offset is None:
        raise DataFormatError(seq_dir / "timeAlignment.txt", "timeAlignment",
                              f"file missing: {mocap.name} exists but cannot be aligned without the phone-to-mocap offset")
    if mocap is None:
        notes.append(f"no motion capture ({_mocap_dir(seq_dir) / (name + '.mat')} not found): read without ground truth")
    else:
        gt = _read_ground_truth(mocap, t, offset)
    meta["notes"] = notes
    if gt is None:
        meta["ground_truth"] = None
    else:
        meta["ground_truth"] = "qualisys rigid body (phone holder), 60 Hz"
        meta["gt_valid_fraction"] = round(float(gt["gt_valid"].mean()), 4)
    seq = ImuSequence(
        name=name,
        t=t,
        gyro=gyro_on_t,
        accel=accel,
        platform="pedestrian",
        device_q=device_q,
        gt_p=None if gt is None else gt["gt_p"],
        gt_q=None if gt is None else gt["gt_q"],
        gt_v=None if gt is None else gt["gt_v"],
        gt_valid=None if gt is None else gt["gt_valid"],
        meta=meta,
        source={"dataset": "tyrex", "path": str(seq_dir), "format": NAME},
    )
    return validate(seq, where=str(seq_dir), limits=READ_LIMITS)


def _mocap_dir(seq_dir: Path) -> Path:
    return seq_dir.parent.parent / "qualisys"


def find_mocap(seq_dir: Path, name: str) -> Path | None:
    """``qualisys/<name>.mat``, else the one file whose name matches ignoring case (upstream
    has a ``Backpocket`` folder beside ``BackPocket.mat``); None when there is none."""
    folder = _mocap_dir(seq_dir)
    exact = folder / f"{name}.mat"
    if exact.is_file():
        return exact
    if not folder.is_dir():
        return None
    matches = sorted(p for p in folder.iterdir() if p.is_file() and p.name.lower() == f"{name}.mat".lower())
    return matches[0] if matches else None


def load_mocap(path: Path) -> dict:
    """Raw motion capture: ``t`` (mocap clock, s), ``p`` (m), ``R`` (rigid body to world), ``valid``."""
    import scipy.io

    try:
        mat = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except (OSError, ValueError, TypeError, NotImplementedError) as exc:  # scipy.io errors for corrupt files
        raise DataFormatError(path, None, f"not a readable MATLAB file ({exc})") from None
    structs = [v for k, v in mat.items() if not k.startswith("__")]
    if len(structs) != 1:
        raise DataFormatError(path, None, f"expected one struct named like the sequence, found {len(structs)} variables")
    s = structs[0]
    for fld in ("FrameRate", "RigidBodies"):
        if not hasattr(s, fld):
            raise DataFormatError(path, fld, "missing")
    rb = s.RigidBodies
    if isinstance(rb, np.ndarray):  # several rigid bodies: the phone holder is the first
        rb = rb.flat[0]
    for fld in ("Positions", "Rotations"):
        if not hasattr(rb, fld):
            raise DataFormatError(path, f"RigidBodies.{fld}", "missing")
    P = np.asarray(rb.Positions, dtype=float)
    Rf = np.asarray(rb.Rotations, dtype=float)
    if P.ndim == 3:
        P, Rf = P[0], Rf[0]
    if P.ndim != 2 or P.shape[0] != 3:
        raise DataFormatError(path, "RigidBodies.Positions", f"has shape {P.shape}, expected (3, N)")
    if Rf.shape != (9, P.shape[1]):
        raise DataFormatError(path, "RigidBodies.Rotations", f"has shape {Rf.shape}, expected (9, {P.shape[1]})")
    rate = float(s.FrameRate)
    if not np.isfinite(rate) or rate <= 0:
        raise DataFormatError(path, "FrameRate", f"is {rate}, expected a positive rate in Hz")
    n = P.shape[1]
    p = P.T * MM_TO_M
    R = Rf.T.reshape(n, 3, 3).transpose(0, 2, 1)  # column-major 3x3 per frame
    valid = np.isfinite(p).all(axis=1) & np.isfinite(R.reshape(n, 9)).all(axis=1)
    if valid.sum() < 2:
        raise DataFormatError(path, "RigidBodies.Positions", "fewer than two tracked frames")
    # a rotation matrix must be orthonormal: catches row-major / transposed exports
    RtR = np.einsum("kji,kjl->kil", R[valid], R[valid])
    err = float(np.abs(RtR - np.eye(3)).max())
    if err > 1e-3:
        raise DataFormatError(path, "RigidBodies.Rotations", f"not rotation matrices (max |R^T R - I| = {err:.2e})")
    return {"t": np.arange(n) / rate, "p": p, "R": R, "valid": valid, "rate": rate}


def _read_ground_truth(path: Path, t_imu: np.ndarray, offset: float) -> dict:
    mocap = load_mocap(path)
    valid = mocap["valid"]
    q = np.full((len(valid), 4), np.nan)
    q[valid] = frames.rotmat_to_quat(mocap["R"][valid])
    t_phone = mocap["t"] - offset
    v = np.gradient(mocap["p"], t_phone, axis=0)  # NaN next to lost frames, marked invalid below
    try:
        return resample_ground_truth(t_phone, t_imu, p=mocap["p"], q=q, v=v, valid=valid, max_gap_s=GT_MAX_GAP_S)
    except ValueError as exc:
        raise DataFormatError(path, "RigidBodies", f"ground truth does not cover the IMU recording ({exc})") from None
