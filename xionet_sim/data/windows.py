"""Network-frame windows: the one definition of what a network sees and what it predicts.

TLIO convention (DESIGN.md): a window of ``W`` IMU samples ``[i, i + W)`` is rotated, sample by
sample, into the world frame by an attitude estimate and then by the inverse of the heading
(yaw-only rotation) of the window's first sample. The input is therefore gravity-aligned and
heading-invariant. The target is the displacement of the odometry target from sample ``i``
to sample ``j = i + W`` (exactly one window length later) expressed in that same frame::

    x = [R_yaw(i)^T R_ws(k) gyro(k);  R_yaw(i)^T R_ws(k) accel(k)]   for k in [i, i + W)
    y = R_yaw(i)^T (p(j) - p(i))

The attitude ``R_ws`` is ground truth for training and the device's own estimate (a phone's
game rotation vector) or the EKF's at test time. The odometry target ``p`` is the body for
pedestrians (``ImuSequence.target_p``), the sensor otherwise.

This module is numpy only, so the EKF can build its network inputs without torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import frames
from ..errors import SequenceError
from .sequence import CANONICAL_RATE_HZ, ImuSequence

WINDOW = 200
"""Samples per window: 1 s at the canonical 200 Hz."""

TRAIN_STRIDE = 10
"""Samples between consecutive training windows (RoNIN's and TLIO's choice: 20 windows/s)."""

RATE_TOLERANCE = 0.01
"""Allowed relative difference between a sequence's median rate and ``WindowSpec.rate_hz``."""

STEP_TOLERANCE = 0.5
"""A time step further than this fraction of the nominal step from ``1 / rate_hz`` is a gap:
no window may span it (its 200 samples would not be 1 s)."""

ATTITUDE_SOURCES = {"gt": "gt_q", "device": "device_q"}
"""Attitude source name -> the ``ImuSequence`` field (world-from-sensor quaternions) it reads."""


@dataclass(frozen=True)
class WindowSpec:
    """How windows are cut from a sequence.

    Attributes:
        length: samples per window (default 200: 1 s at 200 Hz, the paper's window).
        stride: samples between consecutive window starts (default 10 for training, as RoNIN
            and TLIO; use a larger stride, e.g. 200, for non-overlapping evaluation windows).
        rate_hz: the sample rate windows assume (default 200 Hz, the canonical rate);
            sequences at another rate are refused rather than silently cut into windows that
            do not last ``length / rate_hz`` seconds.
    """

    length: int = WINDOW
    stride: int = TRAIN_STRIDE
    rate_hz: float = CANONICAL_RATE_HZ

    def __post_init__(self):
        if int(self.length) < 2 or int(self.stride) < 1 or not self.rate_hz > 0:
            raise ValueError(f"WindowSpec needs length >= 2, stride >= 1, rate_hz > 0; got {self}")


# ---- core maths (shared with the EKF) ------------------------------------------------------

def heading_frame(R_ws_first: np.ndarray) -> np.ndarray:
    """The heading-only rotation ``R_yaw`` (world from network frame) of an attitude; the
    heading is the swing-twist one (:func:`~xionet_sim.frames.heading_of`), defined also when
    the sensor's x axis is vertical."""
    return frames.yaw_rotation(frames.heading_of(R_ws_first))


def network_frame(gyro: np.ndarray, accel: np.ndarray, R_ws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate one window into the network frame.

    Args:
        gyro, accel: (W, 3) sensor-frame samples.
        R_ws: (W, 3, 3) world-from-sensor attitude of each sample.

    Returns:
        ``(x, R_yaw)``: x is (6, W) float32, channels gyro x,y,z then accel x,y,z;
        ``R_yaw`` (3, 3) is the world-from-network-frame rotation used.
    """
    R_yaw = heading_frame(R_ws[0])
    R_nw = R_yaw.T @ R_ws  # (W, 3, 3) network-from-sensor
    g = np.einsum("kab,kb->ka", R_nw, gyro)
    a = np.einsum("kab,kb->ka", R_nw, accel)
    return np.concatenate([g, a], axis=1).T.astype(np.float32), R_yaw


def displacement_in_frame(p_start: np.ndarray, p_end: np.ndarray, R_yaw: np.ndarray) -> np.ndarray:
    """``R_yaw^T (p_end - p_start)``: a world displacement expressed in the network frame."""
    return R_yaw.T @ (np.asarray(p_end, dtype=float) - np.asarray(p_start, dtype=float))


# ---- where windows may start ---------------------------------------------------------------

def check_rate(t: np.ndarray, spec: WindowSpec, where: str) -> None:
    """Raise :class:`SequenceError` unless the median rate of ``t`` is ``spec.rate_hz``."""
    t = np.asarray(t, dtype=float)
    if t.shape[0] < 2:
        return
    rate = 1.0 / float(np.median(np.diff(t)))
    if abs(rate - spec.rate_hz) > RATE_TOLERANCE * spec.rate_hz:
        raise SequenceError(
            where, "t",
            f"median rate is {rate:.2f} Hz but windows expect {spec.rate_hz:g} Hz: "
            "resample first (xionet_sim.data.sequence.resample)",
        )


def valid_starts(t: np.ndarray, ok: np.ndarray, spec: WindowSpec) -> np.ndarray:
    """Window starts on the stride grid ``0, stride, 2 stride, ...`` whose samples
    ``[i, i + length]`` (the end sample included: it carries the target) are all ``ok`` and
    whose time steps are all within ``STEP_TOLERANCE`` of ``1 / rate_hz``.

    This is the one rule; :func:`window_starts` and the torch dataset's index both call it.
    """
    t = np.asarray(t, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    n, w = t.shape[0], int(spec.length)
    if n < w + 1:
        return np.zeros(0, dtype=np.int64)
    nominal = 1.0 / spec.rate_hz
    step_ok = np.abs(np.diff(t) - nominal) <= STEP_TOLERANCE * nominal
    # prefix sums of failures: window [i, i+w] is clean iff no failure in samples i..i+w
    # and no bad step among steps i..i+w-1
    bad_samples = np.concatenate([[0], np.cumsum(~ok)])
    bad_steps = np.concatenate([[0], np.cumsum(~step_ok)])
    starts = np.arange(0, n - w, int(spec.stride), dtype=np.int64)
    clean = (bad_samples[starts + w + 1] == bad_samples[starts]) & (bad_steps[starts + w] == bad_steps[starts])
    return starts[clean]


def _attitude_field(source: str) -> str:
    if source not in ATTITUDE_SOURCES:
        raise ValueError(f"attitude source {source!r}: expected one of {sorted(ATTITUDE_SOURCES)}")
    return ATTITUDE_SOURCES[source]


def usable_samples(valid: np.ndarray, target_p: np.ndarray, q: np.ndarray | None) -> np.ndarray:
    """Samples with valid ground truth, a finite target and (if given) a finite, non-zero
    attitude quaternion."""
    ok = np.asarray(valid, dtype=bool) & np.isfinite(target_p).all(axis=1)
    if q is not None:
        ok &= np.isfinite(q).all(axis=1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 0.5)
    return ok


def window_starts(seq: ImuSequence, spec: WindowSpec = WindowSpec(), attitude: str | None = None) -> np.ndarray:
    """Start indices of the windows of ``seq`` that have a target.

    A start ``i`` qualifies when samples ``[i, i + length]`` all have valid ground truth
    (``seq.valid``) and a finite target position, and, if ``attitude`` (``"gt"`` or
    ``"device"``) is given, a finite attitude. Raises :class:`SequenceError` when the
    sequence has no target trajectory or is not at ``spec.rate_hz``.
    """
    where = seq.source.get("path") or seq.name
    if seq.target_p is None:
        raise SequenceError(where, "gt_p", "missing: windows need a target trajectory (gt_p or body_p)")
    check_rate(seq.t, spec, where)
    q = None
    if attitude is not None:
        q = getattr(seq, _attitude_field(attitude))
        if q is None:
            raise SequenceError(where, _attitude_field(attitude), f"missing: attitude source {attitude!r} needs it")
    return valid_starts(seq.t, usable_samples(seq.valid, seq.target_p, q), spec)


# ---- attitude and windows ------------------------------------------------------------------

def quats_to_rotmats(q: np.ndarray) -> np.ndarray:
    """(N, 4) world-from-sensor quaternions -> (N, 3, 3); non-finite or zero rows give NaN
    matrices (missing attitude stays visibly missing)."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1)
    good = np.isfinite(norm) & (norm > 0.5)
    if good.all():  # the common case, without the masked copies
        return frames.quat_to_rotmat(q / norm[..., None])
    out = np.full(q.shape[:-1] + (3, 3), np.nan)
    if good.any():
        out[good] = frames.quat_to_rotmat(q[good] / norm[good][..., None])
    return out


def attitude_for(seq: ImuSequence, source: str = "gt") -> np.ndarray:
    """World-from-sensor attitude (N, 3, 3) of every sample.

    ``"gt"`` reads ``gt_q`` (training); ``"device"`` reads ``device_q``, the phone's own
    estimate (test time in RoNIN-style pipelines). The EKF path does not come here: it passes
    its own attitude straight to :func:`network_frame`.
    """
    name = _attitude_field(source)
    q = getattr(seq, name)
    if q is None:
        raise SequenceError(seq.source.get("path") or seq.name, name, f"missing: attitude source {source!r} needs it")
    return quats_to_rotmats(q)


def make_window(seq: ImuSequence, i: int, spec: WindowSpec, R_ws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The network input ``x`` (6, length) float32 and target ``y`` (3,) float32 of the
    window starting at sample ``i``; ``R_ws`` is the (N, 3, 3) attitude of the sequence."""
    w = int(spec.length)
    x, R_yaw = network_frame(seq.gyro[i:i + w], seq.accel[i:i + w], R_ws[i:i + w])
    p = seq.target_p
    return x, displacement_in_frame(p[i], p[i + w], R_yaw).astype(np.float32)


def make_windows(
    seq: ImuSequence, starts: np.ndarray, spec: WindowSpec, R_ws: np.ndarray, dtype=np.float32
) -> tuple[np.ndarray, np.ndarray]:
    """Every window at ``starts`` at once: ``X`` (M, 6, length) and ``Y`` (M, 3).

    Same maths as :func:`make_window`, reordered for speed: each sample is rotated into the
    world frame once (``R_ws(k) v(k)``), then each window only needs its heading rotation
    ``R_yaw(i)^T``, which the associativity of the matrix product makes identical.
    The output takes ``M * 6 * length`` values (4.8 kB a window in float32): pass the starts
    of a long sequence in chunks, or serve them lazily with ``data.dataset.WindowDataset``.
    """
    starts = np.asarray(starts, dtype=np.int64)
    w = int(spec.length)
    if starts.size == 0:
        return np.zeros((0, 6, w), dtype=dtype), np.zeros((0, 3), dtype=dtype)
    if starts.min() < 0 or starts.max() + w >= len(seq):
        raise IndexError(f"window starts must lie in [0, {len(seq) - w - 1}]")
    lo, hi = int(starts.min()), int(starts.max()) + w
    R = R_ws[lo:hi]
    world = np.concatenate(
        [np.einsum("kab,kb->ka", R, seq.gyro[lo:hi]), np.einsum("kab,kb->ka", R, seq.accel[lo:hi])], axis=1
    )  # (hi - lo, 6)
    R_yaw_T = np.swapaxes(heading_frame(R_ws[starts]), -1, -2)  # (M, 3, 3) network-from-world
    idx = (starts - lo)[:, None] + np.arange(w)  # (M, W)
    X = np.empty((starts.size, 6, w), dtype=dtype)
    X[:, :3] = np.einsum("mab,mkb->mak", R_yaw_T, world[idx, :3])
    X[:, 3:] = np.einsum("mab,mkb->mak", R_yaw_T, world[idx, 3:])
    p = np.asarray(seq.target_p, dtype=float)
    Y = np.einsum("mab,mb->ma", R_yaw_T, p[starts + w] - p[starts]).astype(dtype)
    return X, Y
