"""Run the cloning EKF over an IMU stream, fed by any measurement source.

The runner owns the sample grid: it propagates the filter ``clone_every`` samples at a time,
clones the state at every multiple of ``clone_every`` (counted from the start sample), and at
every multiple of ``update_every`` at least ``window`` samples in asks the source for the
displacement between the clones ``i = j - window`` and ``j``. The source's input window is
built from the FILTER'S OWN attitude (the per-sample estimates stored as the filter reached
them), never from ground truth: ``windows.network_frame(gyro[i:j], accel[i:j], R_filter[i:j])``.

Which initialisation a benchmark uses is its choice: :meth:`InitialState.from_ground_truth`
(TLIO's and the paper's evaluation protocol: first pose and velocity from ground truth) or
:meth:`InitialState.static_start` (a sensor at rest: gravity from the accelerometer, zero
velocity, zero heading). The harness must say which in its report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .. import frames
from ..data.windows import heading_frame, network_frame
from ..errors import FilterError
from . import kernels
from .ekf import (
    _SIGMA_INDEX,
    ACCEPTED,
    GATED,
    INVALID,
    REORTHONORMALISE_EVERY,
    CloningEkf,
    EkfConfig,
    FilterStats,
    UpdateOutcome,
)
from .so3 import exp as so3_exp
from .so3 import prefix_products

STATIC_SAMPLES = 200
"""Samples averaged by :meth:`InitialState.static_start` (1 s at 200 Hz)."""


@runtime_checkable
class MeasurementSource(Protocol):
    """Anything that turns a network-frame IMU window into a displacement and covariance.

    ``measure(x, i, j)``: ``x`` is ``(6, W)`` float32 (gyro then accel, in the gravity-aligned
    frame with the heading of the filter at sample ``i``); returns ``(disp (3,), cov (3, 3))``
    for the displacement from sample ``i`` to ``j`` in that frame, or ``None`` to skip.

    A source that needs the frame itself (``GroundTruthSource(frame="filter")``) sets the class
    attribute ``uses_frame = True``; the runner then also passes ``R_yaw=`` (world from network
    frame). Learned models ignore it and need not declare it. A source that never reads the
    window (``GroundTruthSource``) may set ``uses_window = False``: the runner then does not
    build it and passes ``x=None``.
    """

    def measure(self, x: np.ndarray, i: int, j: int): ...


@dataclass
class InitialState:
    """The filter's starting state at sample ``index`` of the arrays given to :func:`run_filter`."""

    R: np.ndarray
    v: np.ndarray
    p: np.ndarray
    b_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    index: int = 0

    @classmethod
    def from_ground_truth(cls, t, gt_p, gt_q, gt_v=None, index: int = 0) -> InitialState:
        """Pose (and velocity; central difference of ``gt_p`` when ``gt_v`` is absent) at ``index``;
        biases zero."""
        t = np.asarray(t, dtype=float)
        gt_p = np.asarray(gt_p, dtype=float)
        if not 0 <= index < len(t):
            raise FilterError(f"InitialState.from_ground_truth: index {index} outside the {len(t)} samples")
        if gt_v is None:
            v = np.gradient(gt_p, t, axis=0)[index]
        else:
            v = np.asarray(gt_v, dtype=float)[index]
        R = frames.quat_to_rotmat(np.asarray(gt_q, dtype=float)[index])
        return cls(R=R, v=v.copy(), p=gt_p[index].copy(), index=index)

    @classmethod
    def static_start(cls, accel, gyro=None, n: int = STATIC_SAMPLES, index: int = 0) -> InitialState:
        """A sensor at rest over samples ``[index, index + n)``: roll/pitch from the mean specific
        force, heading 0, zero velocity and position; with ``gyro`` given its mean is the gyro
        bias (the sensor does not rotate), else the biases are zero."""
        a = np.asarray(accel, dtype=float)[index:index + n]
        if a.shape[0] == 0 or not np.all(np.isfinite(a)):
            raise FilterError("InitialState.static_start: field 'accel' has no finite samples to level on")
        R = frames.gravity_from_accel(a.mean(axis=0))
        b_g = np.zeros(3) if gyro is None else np.asarray(gyro, dtype=float)[index:index + n].mean(axis=0)
        return cls(R=R, v=np.zeros(3), p=np.zeros(3), b_g=b_g, index=index)


@dataclass
class UpdateLog:
    """Every measurement offered to the filter (struct of arrays, one row per update)."""

    i: np.ndarray
    j: np.ndarray
    t_i: np.ndarray
    t_j: np.ndarray
    displacement: np.ndarray  # (M, 3) measured, network frame of clone i
    covariance: np.ndarray  # (M, 3, 3) as returned by the source (before meas_cov_scale)
    innovation: np.ndarray  # (M, 3) z - h (NaN when invalid)
    S: np.ndarray  # (M, 3, 3) innovation covariance (NaN when invalid)
    mahalanobis2: np.ndarray  # (M,) r^T S^-1 r
    status: np.ndarray  # (M,) "accepted" | "gated" | "invalid"

    @property
    def accepted(self) -> np.ndarray:
        return self.status == ACCEPTED


@dataclass
class FilterResult:
    """Per-sample estimates (samples ``[init.index, N)``), the update log and the counts.

    ``sigma_p``/``sigma_theta``/``sigma_b_g``/``sigma_b_a`` (1-sigma; position and attitude on
    world axes) are those of the last clone instant,
    held until the next one (the covariance is only formed there).
    """

    t: np.ndarray
    R: np.ndarray
    v: np.ndarray
    p: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray
    sigma_p: np.ndarray
    sigma_theta: np.ndarray
    sigma_b_g: np.ndarray
    sigma_b_a: np.ndarray
    updates: UpdateLog
    stats: FilterStats
    config: EkfConfig

    @property
    def q(self) -> np.ndarray:
        """Attitude as scalar-first quaternions (w, x, y, z)."""
        return frames.rotmat_to_quat(self.R)


def _check_inputs(t, gyro, accel):
    t = np.asarray(t, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    n = t.shape[0]
    if gyro.shape != (n, 3) or accel.shape != (n, 3):
        raise FilterError(f"run_filter: fields 'gyro' {gyro.shape} and 'accel' {accel.shape} must be ({n}, 3)")
    if n < 2 or not np.all(np.diff(t) > 0):
        raise FilterError("run_filter: field 't' must hold at least 2 strictly increasing times")
    if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
        raise FilterError("run_filter: fields 'gyro'/'accel' contain NaN or Inf")
    return t, gyro, accel


def _as_shape(x, shape, flatten: bool = False) -> np.ndarray:
    """``x`` (flattened first if ``flatten``, as :meth:`CloningEkf.update` reads a displacement)
    as a float array of ``shape`` for the log, NaN-filled if it is not one."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return np.full(shape, np.nan)
    if flatten:
        arr = arr.reshape(-1)
    return arr if arr.shape == shape else np.full(shape, np.nan)


_STATUS_OF_CODE = np.array([ACCEPTED, GATED] + [INVALID] * 4)
"""Log status text by ``kernels.STATUS_*`` code."""

_CODE_OF_STATUS = {ACCEPTED: kernels.STATUS_ACCEPTED, GATED: kernels.STATUS_GATED, INVALID: kernels.STATUS_INVALID_INPUT}


class _UpdateRows:
    """The update log being written: preallocated arrays, one row per measurement offered; the
    floats packed in the compiled kernels' row layout (``kernels.LOG_*`` columns) so that they
    read the measurement from, and write the innovation into, the log itself."""

    def __init__(self, capacity: int):
        self.i = np.empty(capacity, dtype=np.int64)
        self.j = np.empty(capacity, dtype=np.int64)
        self.values = np.full((capacity, kernels.LOG_WIDTH), np.nan)
        self.code = np.empty(capacity, dtype=np.int8)
        self.n = 0

    def add(self, i: int, j: int, z, cov, res: UpdateOutcome) -> None:
        """Append an outcome of :meth:`CloningEkf.update` (the numpy path)."""
        u = self.n
        self.i[u], self.j[u] = i, j
        self.put(u, _as_shape(z, (3,), flatten=True), _as_shape(cov, (3, 3)))
        row = self.values[u]
        row[kernels.LOG_R:kernels.LOG_R + 3] = res.innovation
        row[kernels.LOG_S:kernels.LOG_S + 9] = np.asarray(res.S).reshape(-1)
        row[kernels.LOG_M2] = res.mahalanobis2
        self.code[u] = _CODE_OF_STATUS[res.status]
        self.n = u + 1

    def put(self, u: int, z: np.ndarray, cov: np.ndarray) -> None:
        """The measurement of row ``u``: ``z`` (3,) and ``cov`` (3, 3)."""
        row = self.values[u]
        row[kernels.LOG_Z:kernels.LOG_Z + 3] = z
        row[kernels.LOG_COV:kernels.LOG_COV + 9] = cov.reshape(-1)

    def to_log(self, t: np.ndarray) -> UpdateLog:
        n, v = self.n, self.values[:self.n]
        L = kernels
        return UpdateLog(i=self.i[:n].copy(), j=self.j[:n].copy(), t_i=t[self.i[:n]], t_j=t[self.j[:n]],
                         displacement=v[:, L.LOG_Z:L.LOG_Z + 3].copy(),
                         covariance=v[:, L.LOG_COV:L.LOG_COV + 9].reshape(n, 3, 3).copy(),
                         innovation=v[:, L.LOG_R:L.LOG_R + 3].copy(), S=v[:, L.LOG_S:L.LOG_S + 9].reshape(n, 3, 3).copy(),
                         mahalanobis2=v[:, L.LOG_M2].copy(), status=_STATUS_OF_CODE[self.code[:n]])


def run_filter(t, gyro, accel, source: MeasurementSource | None, config: EkfConfig | None = None,
               init: InitialState | None = None) -> FilterResult:
    """Propagate with every IMU sample and update from ``source`` (``None``: propagation only,
    covariance included)."""
    config = config or EkfConfig()
    t, gyro, accel = _check_inputs(t, gyro, accel)
    if init is None:
        raise FilterError("run_filter: an InitialState is required (from_ground_truth or static_start)")
    n, k0 = t.shape[0], int(init.index)
    ekf = CloningEkf(config, init.R, init.v, init.p, init.b_g, init.b_a)
    dt = np.diff(t)
    m = n - k0
    R_all = np.empty((m, 3, 3))
    v_all, p_all = np.empty((m, 3)), np.empty((m, 3))
    bg_all, ba_all = np.empty((m, 3)), np.empty((m, 3))
    # covariance diagonal (theta, p, b_g, b_a) after each block; sigmas formed once at the end
    n_blocks = (m - 1 + config.clone_every - 1) // config.clone_every
    var_blocks = np.empty((n_blocks + 1, 12))
    fast = ekf.use_kernels
    log = _UpdateRows(0 if source is None else max(0, (m - 1) // config.update_every + 1))
    step = config.clone_every

    def store(local: int) -> None:
        R_all[local], v_all[local], p_all[local] = ekf.R, ekf.v, ekf.p
        bg_all[local], ba_all[local] = ekf.b_g, ekf.b_a

    store(0)
    diag = np.diagonal(ekf.P)  # a live (read-only) view
    var_blocks[0] = diag[_SIGMA_INDEX]
    ekf.clone(0)
    sup = _Supervisor(ekf, t, k0)
    held = held_inputs(gyro, accel, config.input_hold)
    loop = _loop_kernels if fast else _loop_numpy
    loop(ekf, source, held, (gyro, accel), dt, k0, m, R_all, v_all, p_all, bg_all, ba_all, var_blocks, log, sup)
    if sup.failed_from is not None:
        for arr in (R_all, v_all, p_all, bg_all, ba_all):
            arr[sup.failed_from:] = np.nan
        var_blocks[(sup.failed_from + step - 1) // step:] = np.nan
    # sample a+1..b carries the sigmas after its block (block index ceil(local / clone_every))
    block_of = (np.arange(m) + step - 1) // step
    sig_all = np.sqrt(np.maximum(var_blocks[block_of], 0.0))
    updates = log.to_log(t)
    return FilterResult(t=t[k0:], R=R_all, v=v_all, p=p_all, b_g=bg_all, b_a=ba_all, sigma_p=sig_all[:, 3:6],
                        sigma_theta=sig_all[:, 0:3], sigma_b_g=sig_all[:, 6:9], sigma_b_a=sig_all[:, 9:12],
                        updates=updates, stats=ekf.stats, config=config)


def _add_diagonal(cov, value: float):
    """``cov + value I`` for a 3 x 3 covariance; anything else is left for the update to reject."""
    try:
        arr = np.asarray(cov, dtype=float)
    except (TypeError, ValueError):
        return cov
    return arr + value * np.eye(3) if arr.shape == (3, 3) else cov


def _measure(source, uses_frame, x, R_yaw, i, j):
    return source.measure(x, i, j, R_yaw=R_yaw) if uses_frame else source.measure(x, i, j)


def held_inputs(gyro: np.ndarray, accel: np.ndarray, hold: str = "midpoint") -> tuple[np.ndarray, np.ndarray]:
    """The inputs that drive each propagation step (``EkfConfig.input_hold``): ``midpoint`` gives
    ``(x_k + x_{k+1}) / 2`` for step ``k -> k+1`` (the last sample, never propagated past, kept)."""
    if hold == "zero_order":
        return gyro, accel
    out = []
    for x in (gyro, accel):
        h = x.copy()
        h[:-1] += x[1:]
        h[:-1] *= 0.5
        out.append(h)
    return out[0], out[1]


class _Supervisor:
    """What both loops decide the same way outside the kernels: whether an update is fused
    without the gate (the ``gate_warmup_s`` after the start, and ``recovery_s`` after a forced
    update), and whether the filter diverged (checked once a second of samples)."""

    CHECK_EVERY = 20
    """Blocks between divergence checks (1 s at the default 10-sample blocks)."""

    def __init__(self, ekf: CloningEkf, t: np.ndarray, k0: int):
        c = ekf.config
        self.ekf, self.t, self.k0 = ekf, t, k0
        self.warm_until = t[k0] + c.gate_warmup_s
        self.recovery_s = c.recovery_s
        self.ungated_until = -np.inf
        self.forced_seen = ekf.stats.forced
        self.good_until = 0  # last local sample that passed a check
        self.failed_from: int | None = None
        self._blocks = 0

    def ungated(self, b: int) -> bool:
        tb = self.t[self.k0 + b]
        return bool(tb < self.warm_until or tb < self.ungated_until)

    def after_update(self, b: int, forced: int) -> None:
        """A forced update starts a recovery window (counted in ``stats.recoveries``)."""
        if forced > self.forced_seen:
            self.forced_seen = forced
            self.ungated_until = self.t[self.k0 + b] + self.recovery_s
            self.ekf.stats.recoveries += 1

    def diverged(self, b: int, force: bool = False) -> bool:
        """Check the state at local sample ``b`` every ``CHECK_EVERY`` blocks; on divergence the
        estimates from the last good check on are void (``failed_from``) and the reason is in
        ``stats.diverged``."""
        self._blocks += 1
        if not force and self._blocks % self.CHECK_EVERY:
            return False
        ekf, c = self.ekf, self.ekf.config
        reason = ""
        diag = np.diagonal(ekf.P)
        if not (np.isfinite(ekf.v).all() and np.isfinite(ekf.p).all() and np.isfinite(diag).all()):
            reason = "state or covariance is not finite"
        elif diag.min() < -1e-9:
            reason = f"covariance lost positive definiteness (diagonal {diag.min():.3g})"
        elif float(ekf.v @ ekf.v) > c.max_speed ** 2:
            reason = f"speed {np.linalg.norm(ekf.v):.3g} m/s > max_speed {c.max_speed}"
        elif float(np.abs(ekf.b_g).max()) > c.max_gyro_bias:
            reason = f"gyro bias {np.abs(ekf.b_g).max():.3g} rad/s > max_gyro_bias {c.max_gyro_bias}"
        elif float(np.abs(ekf.b_a).max()) > c.max_accel_bias:
            reason = f"accel bias {np.abs(ekf.b_a).max():.3g} m/s^2 > max_accel_bias {c.max_accel_bias}"
        if not reason:
            self.good_until = b
            return False
        self.failed_from = self.good_until + 1
        ekf.stats.diverged = reason
        ekf.stats.diverged_at_s = float(self.t[self.k0 + b] - self.t[self.k0])
        return True


def _loop_numpy(ekf, source, held, raw, dt, k0, m, R_all, v_all, p_all, bg_all, ba_all, var_blocks, log, sup):
    """The block loop on the numpy reference path (see :func:`run_filter`)."""
    c = ekf.config
    step, upd, win = c.clone_every, c.update_every, c.window
    uses_frame = bool(getattr(source, "uses_frame", False))
    uses_window = bool(getattr(source, "uses_window", True))
    (gyro, accel), (gyro_w, accel_w) = held, raw
    diag = np.diagonal(ekf.P)
    a, blk = 0, 0
    while a < m - 1:
        b = min(a + step, m - 1)
        Rs, vs, ps = ekf.propagate(gyro[k0 + a:k0 + b], accel[k0 + a:k0 + b], dt[k0 + a:k0 + b])
        R_all[a + 1:b + 1], v_all[a + 1:b + 1], p_all[a + 1:b + 1] = Rs, vs, ps
        bg_all[a + 1:b + 1], ba_all[a + 1:b + 1] = ekf.b_g, ekf.b_a
        if b % step == 0:
            ekf.clone(b)
            if source is not None and b % upd == 0 and b >= win:
                i = b - win
                if uses_window:
                    x, R_yaw = network_frame(gyro_w[k0 + i:k0 + b], accel_w[k0 + i:k0 + b], R_all[i:b])
                else:
                    x, R_yaw = None, heading_frame(R_all[i])
                out = _measure(source, uses_frame, x, R_yaw, k0 + i, k0 + b)
                if out is None:
                    ekf.stats.skipped += 1
                else:
                    z, cov = out
                    ungated = sup.ungated(b)
                    if c.meas_cov_add > 0.0:
                        cov = _add_diagonal(cov, c.meas_cov_add)
                    res = ekf.update(i, b, z, cov, ungated=ungated)
                    log.add(k0 + i, k0 + b, z, cov, res)
                    if res.status == ACCEPTED:
                        ekf.stats.ungated += ungated
                        R_all[b], v_all[b], p_all[b] = ekf.R, ekf.v, ekf.p
                        bg_all[b], ba_all[b] = ekf.b_g, ekf.b_a
                    sup.after_update(b, ekf.stats.forced)
        blk += 1
        var_blocks[blk] = diag[_SIGMA_INDEX]
        if sup.diverged(b, force=b == m - 1):
            return
        a = b


def _loop_kernels(ekf, source, held, raw, dt, k0, m, R_all, v_all, p_all, bg_all, ba_all, var_blocks, log, sup):
    """The same loop through the compiled kernels, one call per block: the update waiting from
    the previous block (its measurement read from, its innovation written into the log's row),
    propagation, result rows, clone, variances and, before a measurement, the network window
    (``kernels.network_window`` reproduces ``network_frame``; a test compares them). The
    runner's clones are held by construction, so the slot check of :meth:`CloningEkf.update`
    is not repeated here."""
    c = ekf.config
    step, upd, win, n_clones = c.clone_every, c.update_every, c.window, c.n_clones
    uses_frame = bool(getattr(source, "uses_frame", False))
    uses_window = bool(getattr(source, "uses_window", True))
    gyro, accel = (np.ascontiguousarray(x) for x in held)
    gyro_w, accel_w = (np.ascontiguousarray(x) for x in raw)
    noise, fej, scale = ekf.kernel_noise(), bool(c.first_estimates), float(c.meas_cov_scale)
    P, g = ekf.P, ekf.g
    var_index = _SIGMA_INDEX.astype(np.int64)
    no_x, no_R_yaw = np.empty((6, 0), dtype=np.float32), np.empty((3, 3))
    values, codes, log_i, log_j = log.values, log.code, log.i, log.j
    no_z, no_cov = np.zeros(3), np.zeros((3, 3))
    pending, si, sj, z, cov = -1, 0, 0, no_z, no_cov  # the update waiting for the next call
    gate_pending, ungated_pending, pending_b = 0.0, False, 0
    # outcome counting and the gate choice happen in the kernel (kernels.fuse), on these counters
    st = ekf.stats
    counters = np.array([st.accepted, st.rejected_gating, st.rejected_invalid, st.forced, ekf._gated_run],
                        dtype=np.int64)
    gate_chi2 = kernels.NO_GATE if c.gate_chi2 is None else float(c.gate_chi2)
    cov_add = float(c.meas_cov_add)
    max_gated = int(c.max_gated_in_a_row)
    fuse_and_run_block, measure_fn = kernels.fuse_and_run_block, getattr(source, "measure", None)
    a, blk = 0, 0
    while a < m - 1:
        b = min(a + step, m - 1)
        blk += 1
        clone = b % step == 0
        slot = (b // step) % n_clones if clone else -1
        measure = clone and source is not None and b % upd == 0 and b >= win
        i = b - win
        if measure:  # a fresh array per window: a source may keep it
            x = np.empty((6, win), dtype=np.float32) if uses_window else no_x
            R_yaw = np.empty((3, 3))
        else:
            x, R_yaw = no_x, no_R_yaw
        reproject = (ekf._blocks + 1) % REORTHONORMALISE_EVERY == 0
        accepted_before = counters[kernels.N_ACCEPTED]
        fuse_and_run_block(
            pending, si, sj, scale, gate_pending, max_gated, counters, z, cov, values, codes, ekf.R, ekf.v, ekf.p,
            ekf.b_g, ekf.b_a, ekf._v_prior, ekf._p_prior, gyro, accel, gyro_w, accel_w, dt, k0 + a, b - a, g, noise,
            fej, P, R_all, v_all, p_all, bg_all, ba_all, a, slot, not reproject, ekf.clone_R, ekf.clone_p,
            ekf.clone_R_fe, ekf.clone_p_fe, var_blocks, var_index, blk, i if measure else -1, x, R_yaw)
        if pending >= 0:
            st.ungated += int(ungated_pending and counters[kernels.N_ACCEPTED] > accepted_before)
            sup.after_update(pending_b, int(counters[kernels.N_FORCED]))
        pending = -1
        ekf.end_block()
        if clone:
            if reproject:
                ekf.record_clone(b, slot)
            else:
                ekf.clone_index[slot] = b
        if measure:
            x = x if uses_window else None
            out = measure_fn(x, k0 + i, k0 + b, R_yaw=R_yaw) if uses_frame else measure_fn(x, k0 + i, k0 + b)
            if out is None:
                ekf.stats.skipped += 1
            else:
                u = log.n
                log.n = u + 1
                log_i[u], log_j[u] = k0 + i, k0 + b
                z, cov = out
                try:
                    z, cov = np.asarray(z, dtype=float).reshape(-1), np.ascontiguousarray(cov, dtype=float)
                    if cov_add > 0.0:
                        cov = _add_diagonal(cov, cov_add)
                    shaped = z.shape == (3,) and cov.shape == (3, 3)
                except (TypeError, ValueError):
                    shaped = False
                if shaped:  # logged and fused by the next call
                    pending, si, sj, pending_b = u, (i // step) % n_clones, slot, b
                    ungated_pending = sup.ungated(b)
                    gate_pending = kernels.NO_GATE if ungated_pending else gate_chi2
                else:  # not 3 and 3 x 3: rejected here, as CloningEkf.update does
                    log.put(u, _as_shape(z, (3,), flatten=True), _as_shape(cov, (3, 3)))
                    codes[u] = kernels.STATUS_INVALID_INPUT
                    counters[kernels.N_INVALID] += 1
                    z, cov = no_z, no_cov
        if sup.diverged(b, force=b == m - 1 and pending < 0):
            if pending >= 0:  # logged but never fused: not part of the record
                log.n = pending
                pending = -1
            break
        a = b
    if pending >= 0:  # a measurement at the last sample
        log.put(pending, z, cov)
        accepted_before = counters[kernels.N_ACCEPTED]
        kernels.fuse(P, si, sj, fej, scale, gate_pending, max_gated, counters, ekf.R, ekf.v, ekf.p, ekf.b_g, ekf.b_a,
                     ekf.clone_R, ekf.clone_p, ekf.clone_R_fe, ekf.clone_p_fe, values, codes, pending, R_all, v_all,
                     p_all, bg_all, ba_all, a, var_index, var_blocks, blk)
        st.ungated += int(ungated_pending and counters[kernels.N_ACCEPTED] > accepted_before)
        sup.diverged(a, force=True)
    (st.accepted, st.rejected_gating, st.rejected_invalid, st.forced, ekf._gated_run) = (int(n) for n in counters)


@dataclass
class Strapdown:
    """A dead-reckoned trajectory (samples ``[init.index, N)``)."""

    t: np.ndarray
    R: np.ndarray
    v: np.ndarray
    p: np.ndarray

    @property
    def q(self) -> np.ndarray:
        return frames.rotmat_to_quat(self.R)


def dead_reckoning(t, gyro, accel, init: InitialState, gravity: float = frames.GRAVITY,
                   hold: str = "midpoint") -> Strapdown:
    """Pure strapdown integration with the initial biases and the filter's discrete equations
    and input hold (no updates, no covariance): the comparison that shows what the
    measurements buy."""
    t, gyro, accel = _check_inputs(t, gyro, accel)
    gyro, accel = held_inputs(gyro, accel, hold)
    k0 = int(init.index)
    dt = np.diff(t[k0:])[:, None]
    w = gyro[k0:-1] - init.b_g
    a = accel[k0:-1] - init.b_a
    R0 = np.asarray(init.R, dtype=float)
    R_next = prefix_products(R0, so3_exp(w * dt))
    R = np.concatenate([R0[None], R_next])
    acc = np.einsum("kab,kb->ka", R[:-1], a) + np.array([0.0, 0.0, -gravity])
    v = np.concatenate([np.asarray(init.v, float)[None], init.v + np.cumsum(acc * dt, axis=0)])
    dp = v[:-1] * dt + 0.5 * acc * dt**2
    p = np.concatenate([np.asarray(init.p, float)[None], init.p + np.cumsum(dp, axis=0)])
    return Strapdown(t=t[k0:], R=R, v=v, p=p)


class GroundTruthSource:
    """Ground-truth displacements plus Gaussian noise of known covariance (tests, ablations).

    ``frame="true"`` (default): the displacement in the heading frame of the TRUE attitude at
    ``i`` -- what a perfect network outputs, because the network input is invariant to a heading
    error of the filter (the window is rotated by the filter's attitude and then by the inverse
    of that same attitude's heading, so a global yaw error cancels). This is the measurement
    model the filter assumes, so it keeps the filter consistent. Needs ``q``.
    ``frame="filter"``: ``R_yaw(filter at i)^T (p_j - p_i)``, the filter's own frame; it carries
    no heading information (use it to see a filter that cannot correct its heading).

    ``noise_sigma``: per-axis 1-sigma (m) of the added noise; the returned covariance is
    ``diag(noise_sigma^2)``. Same seed, same noise.
    """

    uses_frame = True
    uses_window = False

    def __init__(self, p_target, noise_sigma=0.01, seed: int = 0, frame: str = "true", q=None):
        self.p = np.asarray(p_target, dtype=float)
        self.sigma = np.broadcast_to(np.asarray(noise_sigma, dtype=float), (3,)).copy()
        if frame not in ("true", "filter"):
            raise FilterError(f"GroundTruthSource: field 'frame' must be 'true' or 'filter', got {frame!r}")
        if frame == "true":
            if q is None:
                raise FilterError("GroundTruthSource: frame='true' needs the true attitude (field 'q')")
            q = np.asarray(q, dtype=float)
            # real ground truth has lost frames (NaN): their heading is NaN, so a measurement
            # that starts there is NaN and the filter rejects it as invalid (counted)
            ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0)
            yaw = np.full(len(q), np.nan)
            yaw[ok] = frames.heading_of(frames.quat_to_rotmat(q[ok]))
            self._cos, self._sin = np.cos(yaw), np.sin(yaw)
        self.frame = frame
        self.cov = np.diag(self.sigma**2)
        self.rng = np.random.default_rng(seed)
        self._noise = np.empty((0, 3))  # sigma * standard normals drawn ahead, a block at a time
        self._next = 0
        self._tables: dict[int, np.ndarray] = {}  # j - i -> true-frame displacements for every i

    NOISE_BLOCK = 4096
    """Noise rows drawn per call of the generator: the same stream as one draw per measurement
    (``Generator.standard_normal`` fills sequentially), at a fraction of the call overhead."""

    def _true_displacements(self, w: int) -> np.ndarray:
        """``R_yaw(true at i)^T (p[i + w] - p[i])`` for every ``i``, (N - w, 3): what the filter
        asks for is always the same span, so one vectorised pass replaces per-call arithmetic."""
        table = self._tables.get(w)
        if table is None:
            d = self.p[w:] - self.p[:-w]
            table = self._in_true_frame(slice(0, len(d)), d)
            self._tables[w] = table
        return table

    def _in_true_frame(self, i, d: np.ndarray) -> np.ndarray:
        """World displacements ``d`` (..., 3) in the heading frame of the true attitude at ``i``."""
        c, s = self._cos[i], self._sin[i]
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], axis=-1)

    def measure(self, x, i: int, j: int, R_yaw=None):
        if self._next == len(self._noise):
            self._noise, self._next = self.sigma * self.rng.standard_normal((self.NOISE_BLOCK, 3)), 0
        noise = self._noise[self._next]
        self._next += 1
        if self.frame == "true" and 0 <= i < j:
            disp = self._true_displacements(j - i)[i]
        elif self.frame == "true":  # not a forward span: the same arithmetic, once
            disp = self._in_true_frame(i, self.p[j] - self.p[i])
        else:
            disp = R_yaw.T @ (self.p[j] - self.p[i])
        return disp + noise, self.cov.copy()


__all__ = [
    "ACCEPTED",
    "GATED",
    "INVALID",
    "FilterResult",
    "GroundTruthSource",
    "InitialState",
    "MeasurementSource",
    "Strapdown",
    "UpdateLog",
    "dead_reckoning",
    "run_filter",
]
