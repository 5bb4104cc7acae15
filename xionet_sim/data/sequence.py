"""The one in-memory sequence model every reader, simulator and trainer speaks.

An :class:`ImuSequence` holds an IMU stream in the sensor frame and, where known, ground truth
sampled on the IMU's own timestamps. Readers resample ground truth onto IMU time so that
index ``k`` of every array refers to the same instant; samples with no ground truth (a lost
motion-capture frame) are marked in ``gt_valid`` rather than filled with zeros.

Conventions (DESIGN.md): SI units, world z up, quaternions scalar-first and world-from-sensor.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import frames
from ..errors import SequenceError

PLATFORMS = ("pedestrian", "quadruped")
"""Platform labels known to the package. Others are allowed (a user may add a platform); the
classifier learns whatever labels its training set contains."""

CANONICAL_RATE_HZ = 200.0

# Arrays of shape (N, ...) that follow the IMU timestamps. Order matters only for display.
TIME_ALIGNED_FIELDS = (
    "gyro",
    "accel",
    "device_q",
    "gt_p",
    "gt_q",
    "gt_v",
    "body_p",
    "body_q",
    "gt_valid",
)
_WIDTH = {
    "gyro": 3,
    "accel": 3,
    "device_q": 4,
    "gt_p": 3,
    "gt_q": 4,
    "gt_v": 3,
    "body_p": 3,
    "body_q": 4,
}
QUATERNION_FIELDS = ("device_q", "gt_q", "body_q")


@dataclass
class ImuSequence:
    """An IMU recording or simulation with its labels.

    Attributes:
        name: unique within a dataset; used as the file stem in the store.
        t: (N,) float64 seconds, strictly increasing.
        gyro: (N, 3) angular rate in the sensor frame, rad/s.
        accel: (N, 3) specific force in the sensor frame, m/s^2 (+9.81 up at rest).
        platform: ``"pedestrian"``, ``"quadruped"`` or a user-added label.
        device_q: (N, 4) the device's own orientation estimate (a phone's game rotation
            vector), world-from-sensor, if the source has one.
        gt_p, gt_q, gt_v: ground-truth position, orientation, velocity of the IMU (sensor).
        body_p, body_q: the odometry target when it is not the sensor itself (a pedestrian's
            body while the phone moves freely). ``target_p`` falls back to ``gt_p``.
        gt_valid: (N,) bool, False where ground truth is missing.
        extras: further time-aligned arrays (foot contacts, commands, ...), each (N, ...).
        meta: device, sensor and scenario facts (JSON-serialisable).
        source: provenance: dataset or simulator, path, seed (JSON-serialisable).
    """

    name: str
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    platform: str
    device_q: np.ndarray | None = None
    gt_p: np.ndarray | None = None
    gt_q: np.ndarray | None = None
    gt_v: np.ndarray | None = None
    body_p: np.ndarray | None = None
    body_q: np.ndarray | None = None
    gt_valid: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    # ---- derived views -------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """Median sample rate."""
        return float(1.0 / np.median(np.diff(self.t))) if len(self) > 1 else 0.0

    @property
    def has_ground_truth(self) -> bool:
        return self.gt_p is not None or self.body_p is not None

    @property
    def target_p(self) -> np.ndarray | None:
        """Position whose displacement odometry estimates (the body for pedestrians)."""
        return self.body_p if self.body_p is not None else self.gt_p

    @property
    def target_q(self) -> np.ndarray | None:
        return self.body_q if self.body_q is not None else self.gt_q

    @property
    def valid(self) -> np.ndarray:
        """Per-sample ground-truth validity (all True when no mask is stored)."""
        if self.gt_valid is None:
            return np.ones(len(self), dtype=bool)
        return self.gt_valid

    def arrays(self) -> dict[str, np.ndarray]:
        """Every time-aligned array that is present, ``t`` and extras included."""
        out = {"t": self.t}
        for name in TIME_ALIGNED_FIELDS:
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        for key, value in self.extras.items():
            out[f"extras/{key}"] = value
        return out

    def replace(self, **changes) -> ImuSequence:
        return dataclasses.replace(self, **changes)

    def slice(self, start: int, stop: int) -> ImuSequence:
        """Samples ``start:stop`` (a view where numpy allows)."""
        changes = {"t": self.t[start:stop]}
        for name in TIME_ALIGNED_FIELDS:
            value = getattr(self, name)
            if value is not None:
                changes[name] = value[start:stop]
        changes["extras"] = {k: v[start:stop] for k, v in self.extras.items()}
        return self.replace(**changes)


# ---- validation ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ValidationLimits:
    """Thresholds used by :func:`validate`; every default documented here once.

    Attributes:
        max_gap_s: largest allowed step between timestamps (s); ``None`` derives it as
            ``gap_factor`` times the median step.
        gap_factor: multiple of the median step counted as a gap when ``max_gap_s`` is None.
        accel_g_band: a gravity estimate (:func:`estimate_gravity`) inside this band means
            the accelerometer is in units of g, not m/s^2.
        accel_g_band_moving: the same for the fallback estimate (mean |accel|) of a sequence
            with no quasi-static stretch; it may reach ~2.5 g when running, so the band is wider.
        gyro_degps_limit: a 99.9th-percentile |gyro| above this (rad/s; 2000 deg/s is 34.9
            rad/s, the largest range of common MEMS) means the gyro is in deg/s.
        quat_norm_tol: allowed deviation of a quaternion norm from 1.
    """

    max_gap_s: float | None = None
    gap_factor: float = 5.0
    accel_g_band: tuple[float, float] = (0.5, 2.0)
    accel_g_band_moving: tuple[float, float] = (0.5, 5.0)
    gyro_degps_limit: float = 40.0
    quat_norm_tol: float = 1e-3


def validate(seq: ImuSequence, where: str | None = None, limits: ValidationLimits | None = None) -> ImuSequence:
    """Check a sequence and raise :class:`SequenceError` naming ``where`` and the field.

    Returns the sequence unchanged so calls can be chained.
    """
    lim = limits or ValidationLimits()
    where = where or seq.source.get("path") or seq.name

    def fail(fld: str, message: str):
        raise SequenceError(where, fld, message)

    t = np.asarray(seq.t)
    if t.ndim != 1 or t.shape[0] < 2:
        fail("t", f"expected a 1-D array of at least 2 timestamps, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        fail("t", f"non-finite timestamp at sample {k}")
    n = t.shape[0]
    for name in TIME_ALIGNED_FIELDS:
        value = getattr(seq, name)
        if value is None:
            if name in ("gyro", "accel"):
                fail(name, "missing")
            continue
        value = np.asarray(value)
        if value.shape[0] != n:
            fail(name, f"has {value.shape[0]} samples but t has {n}")
        if name in _WIDTH and value.shape[1:] != (_WIDTH[name],):
            fail(name, f"expected shape (N, {_WIDTH[name]}), got {value.shape}")
    for key, value in seq.extras.items():
        if np.asarray(value).shape[0] != n:
            fail(f"extras/{key}", f"has {np.asarray(value).shape[0]} samples but t has {n}")

    dt = np.diff(t)
    if np.any(dt == 0.0):
        k = int(np.flatnonzero(dt == 0.0)[0])
        fail("t", f"duplicate timestamp {t[k]:.6f} s at samples {k} and {k + 1}")
    if np.any(dt < 0.0):
        k = int(np.flatnonzero(dt < 0.0)[0])
        fail("t", f"time goes backwards at sample {k + 1} ({t[k]:.6f} s -> {t[k + 1]:.6f} s)")
    gaps = find_gaps(t, lim.max_gap_s, lim.gap_factor)
    if gaps:
        shown = ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in gaps[:3])
        more = f" and {len(gaps) - 3} more" if len(gaps) > 3 else ""
        fail("t", f"{len(gaps)} gap(s) longer than allowed: {shown}{more}")

    for name in ("gyro", "accel"):
        value = np.asarray(getattr(seq, name))
        bad = ~np.isfinite(value).all(axis=1)
        if bad.any():
            fail(name, f"{int(bad.sum())} non-finite sample(s), first at sample {int(np.flatnonzero(bad)[0])} (t={t[np.flatnonzero(bad)[0]]:.3f} s)")
    grav = estimate_gravity(t, seq.accel, seq.gyro)
    lo, hi = lim.accel_g_band if grav.source == "quasi-static" else lim.accel_g_band_moving
    if lo <= grav.value <= hi:
        fail("accel", f"gravity estimated as {grav.value:.3f} ({grav.describe()}): looks like units of g, "
                      "expected m/s^2 (about 9.81 at rest)")
    gyro_norm = np.linalg.norm(seq.gyro, axis=1)
    p999 = float(np.percentile(gyro_norm, 99.9))
    if p999 > lim.gyro_degps_limit:
        fail("gyro", f"99.9th-percentile |gyro| is {p999:.1f}: looks like deg/s, expected rad/s")

    for name in QUATERNION_FIELDS:
        value = getattr(seq, name)
        if value is None:
            continue
        value = np.asarray(value)
        ok = seq.valid if name != "device_q" else np.ones(n, dtype=bool)
        finite = np.isfinite(value).all(axis=1)
        if np.any(ok & ~finite):
            k = int(np.flatnonzero(ok & ~finite)[0])
            fail(name, f"non-finite quaternion at sample {k} where ground truth is marked valid")
        norm_err = np.abs(np.linalg.norm(value[ok & finite], axis=1) - 1.0)
        if norm_err.size and norm_err.max() > lim.quat_norm_tol:
            fail(name, f"quaternions are not unit norm (largest |norm - 1| = {norm_err.max():.2e})")
    for name in ("gt_p", "gt_v", "body_p"):
        value = getattr(seq, name)
        if value is not None:
            bad = seq.valid & ~np.isfinite(value).all(axis=1)
            if bad.any():
                fail(name, f"non-finite value at sample {int(np.flatnonzero(bad)[0])} where ground truth is marked valid")
    return seq


@dataclass(frozen=True)
class GravityEstimate:
    """What an accelerometer stream says |g| is, in the stream's own units.

    ``source`` is ``"quasi-static"`` (median |accel| over still stretches: the direct reading
    of gravity) or ``"mean magnitude"`` (no still stretch: mean |accel|, which is at least |g|
    for any motion that ends about as fast as it started, since |a| is frame-independent and
    mean |a| >= |mean a_world| = |g + delta_v / T|; running lifts it to ~1.5-2.5 g).
    """

    value: float
    source: str
    static_s: float

    def describe(self) -> str:
        if self.source == "quasi-static":
            return f"median |accel| over {self.static_s:.1f} s of quasi-static samples"
        return "mean |accel|; no quasi-static stretch found"


def estimate_gravity(t: np.ndarray, accel: np.ndarray, gyro: np.ndarray | None = None, window_s: float = 0.5,
                     rel_std: float = 0.05, max_gyro: float = 0.5, min_static_s: float = 0.5) -> GravityEstimate:
    """Gravity's magnitude from the still parts of a recording, robust to running and jumping.

    Why not the median |accel|: a phone in a running hand reads a median of 20-24 m/s^2 with
    correct units. A window of ``window_s`` is quasi-static when the standard deviation of
    |accel| is under ``rel_std`` of its mean (scale-free, so it works whatever the units) and
    |gyro| stays under ``max_gyro`` rad/s. With at least ``min_static_s`` of such samples the
    estimate is their median |accel|; otherwise the mean |accel| (see :class:`GravityEstimate`).
    """
    from scipy.ndimage import maximum_filter1d, uniform_filter1d

    t = np.asarray(t, dtype=float)
    norm = np.linalg.norm(np.asarray(accel, dtype=float), axis=1)
    n = norm.shape[0]
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    w = round(window_s / dt) if dt > 0 else n
    if 3 <= w <= n:
        mean = uniform_filter1d(norm, w, mode="nearest")
        var = np.maximum(uniform_filter1d(norm * norm, w, mode="nearest") - mean * mean, 0.0)
        still = np.sqrt(var) < rel_std * np.abs(mean)
        if gyro is not None:
            still &= maximum_filter1d(np.linalg.norm(np.asarray(gyro, dtype=float), axis=1), w, mode="nearest") < max_gyro
        if still.sum() * dt >= min_static_s:
            return GravityEstimate(float(np.median(norm[still])), "quasi-static", float(still.sum() * dt))
    return GravityEstimate(float(norm.mean()), "mean magnitude", 0.0)


def find_gaps(t: np.ndarray, max_gap_s: float | None = None, gap_factor: float = 5.0) -> list[tuple[float, float]]:
    """Intervals ``(t_before, t_after)`` where the step between samples exceeds the limit."""
    t = np.asarray(t, dtype=float)
    dt = np.diff(t)
    if dt.size == 0:
        return []
    limit = max_gap_s if max_gap_s is not None else gap_factor * float(np.median(dt))
    idx = np.flatnonzero(dt > limit)
    return [(float(t[i]), float(t[i + 1])) for i in idx]


# ---- resampling ---------------------------------------------------------------------------

def uniform_grid(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """Timestamps ``t0 + k / rate`` inside ``[t0, t1]`` (computed from k to avoid drift)."""
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    # the tolerance above may admit a last point a hair past t1: clamp it, or interpolants
    # that refuse to extrapolate (slerp) would leave it NaN
    return np.minimum(t0 + np.arange(n, dtype=np.float64) / rate_hz, t1)


def interp_linear(t_src: np.ndarray, x: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Column-wise linear interpolation of ``x`` (N, ...) onto ``t_dst``."""
    x = np.asarray(x)
    flat = x.reshape(x.shape[0], -1).astype(np.float64)
    out = np.empty((t_dst.shape[0], flat.shape[1]))
    for j in range(flat.shape[1]):
        out[:, j] = np.interp(t_dst, t_src, flat[:, j])
    return out.reshape((t_dst.shape[0],) + x.shape[1:])


def interp_quaternions(t_src: np.ndarray, q: np.ndarray, t_dst: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Slerp onto ``t_dst``; samples with invalid or non-finite input are skipped."""
    q = np.asarray(q, dtype=float)
    ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0)
    if valid is not None:
        ok &= valid
    out = np.full((t_dst.shape[0], 4), np.nan)
    if ok.sum() < 2:
        return out
    ts, qs = t_src[ok], frames.normalize(q[ok])
    inside = (t_dst >= ts[0]) & (t_dst <= ts[-1])
    out[inside] = frames.slerp(ts, qs, t_dst[inside])
    return out


def resample_ground_truth(
    t_gt: np.ndarray,
    t_imu: np.ndarray,
    p: np.ndarray | None = None,
    q: np.ndarray | None = None,
    v: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    max_gap_s: float = 0.1,
) -> dict[str, np.ndarray]:
    """Interpolate ground truth sampled at ``t_gt`` onto IMU time.

    Where the nearest valid ground-truth samples are more than ``max_gap_s`` apart (lost
    tracking) or ``t_imu`` lies outside the ground-truth span, the result is marked invalid
    in ``gt_valid`` and filled with NaN, never with made-up values.
    """
    t_gt = np.asarray(t_gt, dtype=float)
    t_imu = np.asarray(t_imu, dtype=float)
    ok = np.ones(t_gt.shape[0], dtype=bool) if valid is None else np.asarray(valid, dtype=bool).copy()
    for arr in (p, q, v):
        if arr is not None:
            ok &= np.isfinite(arr).all(axis=1)
    if ok.sum() < 2:
        raise ValueError("fewer than two valid ground-truth samples")
    tg = t_gt[ok]
    # validity: the bracketing valid samples must be close enough
    idx = np.searchsorted(tg, t_imu)
    inside = (idx > 0) & (idx < tg.shape[0]) | (t_imu == tg[0])
    lo = np.clip(idx - 1, 0, tg.shape[0] - 1)
    hi = np.clip(idx, 0, tg.shape[0] - 1)
    gap = tg[hi] - tg[lo]
    gt_valid = inside & (gap <= max_gap_s) & (t_imu >= tg[0]) & (t_imu <= tg[-1])
    out: dict[str, np.ndarray] = {"gt_valid": gt_valid}
    if p is not None:
        pp = interp_linear(tg, np.asarray(p)[ok], t_imu)
        pp[~gt_valid] = np.nan
        out["gt_p"] = pp
    if v is not None:
        vv = interp_linear(tg, np.asarray(v)[ok], t_imu)
        vv[~gt_valid] = np.nan
        out["gt_v"] = vv
    if q is not None:
        qq = interp_quaternions(tg, np.asarray(q)[ok], t_imu)
        qq[~gt_valid] = np.nan
        out["gt_q"] = qq
    return out


def resample(seq: ImuSequence, rate_hz: float = CANONICAL_RATE_HZ) -> ImuSequence:
    """The sequence on a uniform grid at ``rate_hz``: linear for IMU, positions and
    velocities, slerp for orientations, nearest-previous for boolean and integer extras.

    Ground truth that was invalid at either neighbour stays invalid.
    """
    t_src = np.asarray(seq.t, dtype=float)
    t_dst = uniform_grid(float(t_src[0]), float(t_src[-1]), rate_hz)
    valid_src = seq.valid
    # a destination sample is valid only when both bracketing source samples are valid
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 1)
    idx_hi = np.clip(idx + 1, 0, len(t_src) - 1)
    valid_dst = valid_src[idx] & valid_src[idx_hi]
    changes: dict[str, Any] = {"t": t_dst}
    for name in ("gyro", "accel", "gt_p", "gt_v", "body_p"):
        value = getattr(seq, name)
        if value is not None:
            changes[name] = interp_linear(t_src, value, t_dst)
    for name in QUATERNION_FIELDS:
        value = getattr(seq, name)
        if value is not None:
            changes[name] = interp_quaternions(t_src, value, t_dst, None if name == "device_q" else valid_src)
    if seq.gt_valid is not None:
        changes["gt_valid"] = valid_dst
        for name in ("gt_p", "gt_v", "body_p", "gt_q", "body_q"):
            if name in changes:
                changes[name][~valid_dst] = np.nan
    extras = {}
    for key, value in seq.extras.items():
        value = np.asarray(value)
        if value.dtype.kind in "biu":
            extras[key] = value[idx]
        else:
            extras[key] = interp_linear(t_src, value, t_dst).astype(value.dtype)
    changes["extras"] = extras
    meta = dict(seq.meta)
    meta.setdefault("native_rate_hz", round(seq.rate_hz, 3))
    meta["resampled_hz"] = rate_hz
    changes["meta"] = meta
    return seq.replace(**changes)
