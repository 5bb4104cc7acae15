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
    ACCEPTED,
    EVOLVING_DIM,
    GATED,
    INVALID,
    CloningEkf,
    EkfConfig,
    FilterStats,
    UpdateOutcome,
)
from .schedule import Schedule
from .so3 import exp as so3_exp
from .so3 import prefix_products
from .state import N_ACCEPTED, N_FORCED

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

    def grow(self, capacity: int) -> None:
        """Room for at least ``capacity`` rows (rows written so far kept)."""
        if capacity <= len(self.i):
            return
        capacity = max(capacity, 2 * len(self.i))
        self.i, self.j, self.code = (_grown(a, capacity) for a in (self.i, self.j, self.code))
        values = np.full((capacity, kernels.LOG_WIDTH), np.nan)
        values[: len(self.values)] = self.values
        self.values = values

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
    loop, m = _offline_loop(t, gyro, accel, source, config, init, "run_filter")
    while loop.a < m - 1 and not loop.stopped:
        b = loop.schedule.next_end(loop.a, m - 1)
        loop.block(b, last=b == m - 1)
    loop.close()
    return loop.result(m)


def _offline_loop(t, gyro, accel, source, config: EkfConfig | None, init: InitialState | None, who: str):
    """The block loop over a whole recorded stream, and its number of filtered samples."""
    config = config or EkfConfig()
    t, gyro, accel = _check_inputs(t, gyro, accel)
    if init is None:
        raise FilterError(f"{who}: an InitialState is required (from_ground_truth or static_start)")
    m = t.shape[0] - int(init.index)
    buf = _Buffers(m, config, source is not None)
    buf.t, buf.dt = t, np.diff(t)
    buf.gyro, buf.accel = (np.ascontiguousarray(x) for x in held_inputs(gyro, accel, config.input_hold))
    buf.gyro_w, buf.accel_w = np.ascontiguousarray(gyro), np.ascontiguousarray(accel)
    return block_loop(config, init, source, buf), m


@dataclass
class FilterJob:
    """One stream for :func:`run_filters`: samples, settings, start and the source asked for its
    measurements (kept per stream: a source may record what it decided)."""

    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    source: object
    config: EkfConfig | None = None
    init: InitialState | None = None


def run_filters(jobs: list[FilterJob], measure_many=None) -> list[FilterResult]:
    """:func:`run_filter` on several independent streams in lockstep, so that their networks
    run on a batch of windows instead of one window per call (what makes scoring many
    sequences fast on a CPU): every stream runs to its next measurement, then
    ``measure_many(asks)`` answers them together, ``asks`` a list of ``(job index, Ask)`` and
    the answer one ``(disp, cov)`` or None per ask, in order (None: each job's source answers
    its own, as in :func:`run_filter`). Each stream's operations are
    those of :func:`run_filter`; only the network's batch differs, so a stream's trajectory
    equals its own :func:`run_filter` run up to the network's float rounding at another batch
    size."""
    loops, sizes = [], []
    for n, job in enumerate(jobs):
        loop, m = _offline_loop(job.t, job.gyro, job.accel, job.source, job.config, job.init, f"run_filters: job {n}")
        loops.append(loop)
        sizes.append(m)
    if measure_many is None:
        def measure_many(asks):
            return [_measure(loops[k].source, loops[k].uses_frame, a.x, a.R_yaw, a.i, a.j) for k, a in asks]
    active = [k for k, loop in enumerate(loops) if loop.a < sizes[k] - 1]
    while active:
        asks = []
        for k in active:
            loop, m = loops[k], sizes[k]
            while loop.a < m - 1 and not loop.stopped:
                b = loop.schedule.next_end(loop.a, m - 1)
                ask = loop.start(b, last=b == m - 1)
                if ask is not None:
                    asks.append((k, ask))
                    break
        if asks:
            answers = measure_many(asks)
            if len(answers) != len(asks):
                raise FilterError(f"run_filters: measure_many answered {len(answers)} of {len(asks)} asks")
            for (k, ask), out in zip(asks, answers):
                loops[k].complete(ask, out)
        active = [k for k in active if loops[k].a < sizes[k] - 1 and not loops[k].stopped]
    results = []
    for loop, m in zip(loops, sizes):
        loop.close()
        results.append(loop.result(m))
    return results


class _Buffers:
    """What a block loop reads and writes: the inputs (absolute sample index; ``gyro``/``accel``
    held as ``EkfConfig.input_hold`` says, ``gyro_w``/``accel_w`` raw for the network window),
    the per-sample results (local rows from ``init.index``), the per-block variances and the
    update log. :func:`run_filter` sizes them once; :class:`OnlineFilter` grows them as samples
    arrive (the loops look them up on every block, so a reallocation between blocks is safe)."""

    def __init__(self, rows: int, config: EkfConfig, logs: bool):
        self.step, self.upd = int(config.clone_every), int(config.update_every)
        self.logs = logs
        self.t = self.dt = self.gyro = self.accel = self.gyro_w = self.accel_w = np.empty(0)
        self.R_all = np.empty((rows, 3, 3))
        self.v_all, self.p_all = np.empty((rows, 3)), np.empty((rows, 3))
        self.bg_all, self.ba_all = np.empty((rows, 3)), np.empty((rows, 3))
        # covariance diagonal (theta, p, b_g, b_a) after each block; sigmas formed once at the end
        self.var_blocks = np.empty(((rows - 1 + self.step - 1) // self.step + 1, 12))
        self.log = _UpdateRows(max(0, (rows - 1) // self.upd + 1) if logs else 0)

    def grow_rows(self, rows: int) -> None:
        """Room for at least ``rows`` result rows (contents kept)."""
        if rows <= len(self.R_all):
            return
        rows = max(rows, 2 * len(self.R_all))
        for name in ("R_all", "v_all", "p_all", "bg_all", "ba_all"):
            setattr(self, name, _grown(getattr(self, name), rows))
        self.var_blocks = _grown(self.var_blocks, (rows - 1 + self.step - 1) // self.step + 1)
        if self.logs:
            self.log.grow(max(0, (rows - 1) // self.upd + 1))


def _grown(arr: np.ndarray, n: int) -> np.ndarray:
    """``arr`` with room for ``n`` rows (the first ``len(arr)`` kept, the rest uninitialised)."""
    if n <= len(arr):
        return arr
    out = np.empty((n, *arr.shape[1:]), dtype=arr.dtype)
    out[: len(arr)] = arr
    return out


def _add_diagonal(cov, value: float):
    """``cov + value I`` for a 3 x 3 covariance; anything else is left for the update to reject."""
    try:
        arr = np.asarray(cov, dtype=float)
    except (TypeError, ValueError):
        return cov
    return arr + value * np.eye(3) if arr.shape == (3, 3) else cov


def _measure(source, uses_frame, x, R_yaw, i, j):
    return source.measure(x, i, j, R_yaw=R_yaw) if uses_frame else source.measure(x, i, j)


@dataclass
class Ask:
    """A block's request for a measurement: the network window ``x`` (None for a source that
    does not use it) of samples ``[i, j)`` with its frame ``R_yaw``; ``b`` and ``plan`` are the
    loop's own bookkeeping."""

    x: np.ndarray | None
    R_yaw: np.ndarray
    i: int
    j: int
    b: int
    plan: tuple[int, int, int]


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


def block_loop(config: EkfConfig, init: InitialState, source, buf: _Buffers, eager: bool = False):
    """The filter's block loop over ``buf`` from ``init``: the compiled kernels when
    ``CloningEkf.use_kernels``, else the numpy reference path. ``eager`` fuses a measurement as
    soon as it is made instead of at the start of the next block (the same operations in the
    same order; the online filter reports the updated state at once)."""
    ekf = CloningEkf(config, init.R, init.v, init.p, init.b_g, init.b_a)
    cls = _KernelLoop if ekf.use_kernels else _NumpyLoop
    return cls(ekf, source, buf, int(init.index), eager)


class _NumpyLoop:
    """The block loop on the numpy reference path (see :func:`run_filter`): :meth:`block`
    propagates from ``a`` to ``b``, clones, measures and updates; :meth:`close` ends the run;
    :meth:`result` assembles the :class:`FilterResult`."""

    def __init__(self, ekf: CloningEkf, source, buf: _Buffers, k0: int, eager: bool = False):
        c = ekf.config
        self.ekf, self.source, self.buf, self.k0, self.eager = ekf, source, buf, k0, eager
        self.step, self.win = c.clone_every, c.window
        self.schedule = Schedule(c, source is not None)
        self.uses_frame = bool(getattr(source, "uses_frame", False))
        self.uses_window = bool(getattr(source, "uses_window", True))
        self.a, self.blk, self.stopped, self.last = 0, 0, False, False
        self._store(0)
        buf.var_blocks[0] = ekf.variances()
        ekf.clone(0)
        self.sup = _Supervisor(ekf, buf.t, k0)

    def _store(self, local: int) -> None:
        ekf, buf = self.ekf, self.buf
        buf.R_all[local], buf.v_all[local], buf.p_all[local] = ekf.R, ekf.v, ekf.p
        buf.bg_all[local], buf.ba_all[local] = ekf.b_g, ekf.b_a

    def block(self, b: int, last: bool = False) -> None:
        """Propagate to ``b``, clone, measure (asking the source now) and update."""
        ask = self.start(b, last)
        if ask is not None:
            self.complete(ask, _measure(self.source, self.uses_frame, ask.x, ask.R_yaw, ask.i, ask.j))

    def start(self, b: int, last: bool = False) -> Ask | None:
        """The block up to its measurement: the :class:`Ask` to answer with :meth:`complete`,
        or None when the block has none (then it is finished). Lets :func:`run_filters` ask
        the measurements of several filters at once."""
        ekf, buf, k0, a = self.ekf, self.buf, self.k0, self.a
        ekf.note_clipping(buf.accel[k0 + a:k0 + b])
        Rs, vs, ps = ekf.propagate(buf.gyro[k0 + a:k0 + b], buf.accel[k0 + a:k0 + b], buf.dt[k0 + a:k0 + b])
        buf.R_all[a + 1:b + 1], buf.v_all[a + 1:b + 1], buf.p_all[a + 1:b + 1] = Rs, vs, ps
        buf.bg_all[a + 1:b + 1], buf.ba_all[a + 1:b + 1] = ekf.b_g, ekf.b_a
        slot, i, _ = self.schedule.at(b)
        self.last = last
        if slot >= 0:
            ekf.clone(b)
            if i >= 0:
                if self.uses_window:
                    x, R_yaw = network_frame(buf.gyro_w[k0 + i:k0 + b], buf.accel_w[k0 + i:k0 + b], buf.R_all[i:b])
                else:
                    x, R_yaw = None, heading_frame(buf.R_all[i])
                return Ask(x, R_yaw, k0 + i, k0 + b, b, (slot, i, -1))
        self._end(b)
        return None

    def complete(self, ask: Ask, out) -> None:
        """Fuse the source's answer ``out`` to ``ask`` (None: skipped) and finish the block."""
        ekf, c, b, i = self.ekf, self.ekf.config, ask.b, ask.plan[1]
        if out is None:
            ekf.stats.skipped += 1
        else:
            z, cov = out
            ungated = self.sup.ungated(b)
            if c.meas_cov_add > 0.0:
                cov = _add_diagonal(cov, c.meas_cov_add)
            res = ekf.update(i, b, z, cov, ungated=ungated)
            self.buf.log.add(self.k0 + i, self.k0 + b, z, cov, res)
            if res.status == ACCEPTED:
                ekf.stats.ungated += ungated
                self._store(b)
            self.sup.after_update(b, ekf.stats.forced)
        self._end(b)

    def _end(self, b: int) -> None:
        """The block's variances and divergence check."""
        self.blk += 1
        self.buf.var_blocks[self.blk] = self.ekf.variances()
        if self.sup.diverged(b, force=self.last):
            self.stopped = True
            return
        self.a = b

    def close(self) -> None:
        """End of the stream (nothing waits on the numpy path)."""

    def result(self, m: int) -> FilterResult:
        """The :class:`FilterResult` of local samples ``[0, m)``."""
        buf, sup, step, k0 = self.buf, self.sup, self.step, self.k0
        rows = [arr[:m] for arr in (buf.R_all, buf.v_all, buf.p_all, buf.bg_all, buf.ba_all)]
        n_blocks = (m - 1 + step - 1) // step
        var_blocks = buf.var_blocks[:n_blocks + 1]
        if sup.failed_from is not None:
            for arr in rows:
                arr[sup.failed_from:] = np.nan
            var_blocks[(sup.failed_from + step - 1) // step:] = np.nan
        # sample a+1..b carries the sigmas after its block (block index ceil(local / clone_every))
        block_of = (np.arange(m) + step - 1) // step
        sig_all = np.sqrt(np.maximum(var_blocks[block_of], 0.0))
        t = buf.t[:k0 + m]
        R_all, v_all, p_all, bg_all, ba_all = rows
        return FilterResult(t=t[k0:], R=R_all, v=v_all, p=p_all, b_g=bg_all, b_a=ba_all, sigma_p=sig_all[:, 3:6],
                            sigma_theta=sig_all[:, 0:3], sigma_b_g=sig_all[:, 6:9], sigma_b_a=sig_all[:, 9:12],
                            updates=buf.log.to_log(t), stats=self.ekf.stats, config=self.ekf.config)


class _KernelLoop(_NumpyLoop):
    """The same loop through the compiled kernels, one call per block
    (:meth:`CloningEkf.fuse_and_run_block`): the update waiting from the previous block (its
    measurement read from, its innovation written into the log's row), propagation, result
    rows, clone, variances and, before a measurement, the network window
    (``kernels.network_window`` reproduces ``network_frame``; a test compares them). The
    runner's clones are held by construction, so the slot check of :meth:`CloningEkf.update`
    is not repeated here."""

    def __init__(self, ekf: CloningEkf, source, buf: _Buffers, k0: int, eager: bool = False):
        super().__init__(ekf, source, buf, k0, eager)
        c = ekf.config
        self.no_x, self.no_R_yaw = np.empty((6, 0), dtype=np.float32), np.empty((3, 3))
        # the update waiting for the next call: (log row or -1, slot i, slot j, gate, z, cov)
        self.no_pending = (-1, 0, 0, 0.0, np.zeros(3), np.zeros((3, 3)))
        self.pending, self.ungated_pending, self.pending_b = self.no_pending, False, 0
        self.gate_chi2 = kernels.NO_GATE if c.gate_chi2 is None else float(c.gate_chi2)
        self.cov_add = float(c.meas_cov_add)

    def _bufs(self) -> tuple:
        """``(inputs, track, log)`` as the kernels take them (looked up per call: the online
        filter reallocates the buffers as samples arrive)."""
        buf, log = self.buf, self.buf.log
        return ((buf.gyro, buf.accel, buf.gyro_w, buf.accel_w, buf.dt),
                (buf.R_all, buf.v_all, buf.p_all, buf.bg_all, buf.ba_all, buf.var_blocks), (log.values, log.code))

    def start(self, b: int, last: bool = False) -> Ask | None:
        ekf, k0, a = self.ekf, self.k0, self.a
        counters, sup, pending = ekf.counters, self.sup, self.pending
        self.blk += 1
        slot, i, si = self.schedule.at(b)
        measure = i >= 0
        if measure:  # a fresh array per window: a source may keep it
            x = np.empty((6, self.win), dtype=np.float32) if self.uses_window else self.no_x
            R_yaw = np.empty((3, 3))
        else:
            x, R_yaw = self.no_x, self.no_R_yaw
        accepted_before = counters[N_ACCEPTED]
        ekf.note_clipping(self.buf.accel[k0 + a:k0 + b])
        ekf.fuse_and_run_block(self._bufs(), pending,
                               (k0 + a, a, b - a, slot, b, self.blk, i, x, R_yaw))
        if pending[0] >= 0:
            if self.ungated_pending and counters[N_ACCEPTED] > accepted_before:
                ekf.stats.ungated += 1
            sup.after_update(self.pending_b, int(counters[N_FORCED]))
        self.pending = self.no_pending
        self.last = last
        if measure:
            return Ask(x if self.uses_window else None, R_yaw, k0 + i, k0 + b, b, (slot, i, si))
        self._end(b)
        return None

    def complete(self, ask: Ask, out) -> None:
        self._take(out, ask.b, ask.plan)
        self._end(ask.b)

    def _end(self, b: int) -> None:
        """The divergence check (the measurement waits for the next block, unless ``eager``)."""
        if self.sup.diverged(b, force=self.last and self.pending[0] < 0):
            if self.pending[0] >= 0:  # logged but never fused: not part of the record
                self.buf.log.n = self.pending[0]
                self.pending = self.no_pending
            self.stopped = True
            return
        self.a = b
        if self.eager and self.pending[0] >= 0:
            self._fuse_pending(final=self.last)

    def _take(self, out, b: int, plan: tuple[int, int, int]) -> None:
        """The source's answer to the window ``[i, b)`` (``plan``: :meth:`Schedule.at`'s answer
        at ``b``); a well-shaped answer waits to be fused."""
        (slot, i, si), k0, log, ekf = plan, self.k0, self.buf.log, self.ekf
        if out is None:
            ekf.stats.skipped += 1
            return
        u = log.n
        log.n = u + 1
        log.i[u], log.j[u] = k0 + i, k0 + b
        z, cov = out
        try:
            z, cov = np.asarray(z, dtype=float).reshape(-1), np.ascontiguousarray(cov, dtype=float)
            if self.cov_add > 0.0:
                cov = _add_diagonal(cov, self.cov_add)
            shaped = z.shape == (3,) and cov.shape == (3, 3)
        except (TypeError, ValueError):
            shaped = False
        if shaped:  # logged and fused by the next call
            self.ungated_pending = self.sup.ungated(b)
            gate = kernels.NO_GATE if self.ungated_pending else self.gate_chi2
            self.pending, self.pending_b = (u, si, slot, gate, z, cov), b
        else:  # not 3 and 3 x 3: rejected here, as CloningEkf.update does
            log.put(u, _as_shape(z, (3,), flatten=True), _as_shape(cov, (3, 3)))
            log.code[u] = kernels.STATUS_INVALID_INPUT
            ekf.refuse_input()

    def _fuse_pending(self, final: bool) -> None:
        """Fuse the waiting measurement now (the end of the stream, or ``eager``), into result
        row ``a``; at the end, the last divergence check."""
        ekf, counters, pending = self.ekf, self.ekf.counters, self.pending
        self.buf.log.put(pending[0], pending[4], pending[5])
        accepted_before = counters[N_ACCEPTED]
        ekf.fuse(self._bufs(), pending, self.a, self.blk)
        if self.ungated_pending and counters[N_ACCEPTED] > accepted_before:
            ekf.stats.ungated += 1
        self.pending = self.no_pending
        if final:
            self.sup.diverged(self.a, force=True)
        else:  # what the next block's call would do after its fuse
            self.sup.after_update(self.pending_b, int(counters[N_FORCED]))

    def close(self) -> None:
        if self.pending[0] >= 0:  # a measurement at the last sample
            self._fuse_pending(final=True)


@dataclass
class Estimate:
    """The filter's state at the end of one block (every ``clone_every`` samples, 20 Hz at the
    defaults): pose, velocity, biases and the evolving-state covariance ``P`` (15 x 15, order
    attitude (world axes), velocity, position, gyro bias, accel bias), after the block's update
    when it had one (``update``: ``"accepted"``, ``"gated"``, ``"invalid"``, or ``""``)."""

    index: int
    t: float
    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray
    P: np.ndarray
    update: str = ""

    @property
    def q(self) -> np.ndarray:
        """Attitude as a scalar-first quaternion (w, x, y, z)."""
        return frames.rotmat_to_quat(self.R)


class OnlineFilter:
    """:func:`run_filter` one sample at a time: :meth:`push` (or :meth:`push_many`) takes
    samples as they arrive and returns an :class:`Estimate` per completed block; :meth:`finish`
    closes the stream and returns the :class:`FilterResult` that :func:`run_filter` gives on
    the same samples.

    It runs the same block loop (the measurement fused as soon as it is made, not one block
    later: the same operations in the same order), so the trajectory is the offline one to the
    bit. Differences only where the offline run knows the end in advance: the divergence check
    at the last sample. The filter starts at the first sample pushed (``init.index`` counts
    samples pushed before it, which are kept for windows but not filtered). Samples are checked
    (finite, time increasing) as they arrive, a bad one refused; the derived inputs (time steps, held inputs) are
    formed a block at a time, vectorised, with the operations of :func:`held_inputs`. The
    history is kept (about 50 kB per second of 200 Hz data) so that :meth:`finish` can return
    it whole.
    """

    def __init__(self, source: MeasurementSource | None, config: EkfConfig | None = None,
                 init: InitialState | None = None, capacity: int = 4096):
        if init is None:
            raise FilterError("OnlineFilter: an InitialState is required (from_ground_truth or static_start)")
        self.config = config or EkfConfig()
        self.init = init
        self.source = source
        self.k0 = int(init.index)
        self.n = 0  # samples pushed
        self._ready = 0  # samples whose derived inputs (dt, held) are formed, the last one provisionally
        self._cap = 0
        self._step = int(self.config.clone_every)
        self._midpoint = self.config.input_hold != "zero_order"
        self.buf = _Buffers(1, self.config, source is not None)
        self.loop = None
        self._grow(max(capacity, self.k0 + 2))

    def _grow(self, cap: int) -> None:
        buf = self.buf
        buf.t, buf.dt = _grown(buf.t, cap), _grown(buf.dt, cap)
        for name in ("gyro_w", "accel_w", "gyro", "accel"):
            x = getattr(buf, name)
            setattr(buf, name, _grown(x if x.ndim == 2 else np.empty((0, 3)), cap))
        buf.grow_rows(cap - self.k0)
        self._cap = cap
        if self.loop is not None:
            self.loop.sup.t = buf.t

    def push(self, t: float, gyro, accel) -> list[Estimate]:
        """One IMU sample (time s, gyro rad/s (3,), specific force m/s^2 (3,)): the estimates of
        the blocks it completes (none or one)."""
        n = self.n
        if n >= self._cap:
            self._grow(2 * self._cap)
        buf = self.buf
        if n and not t > buf.t[n - 1]:
            raise FilterError(f"OnlineFilter.push: sample {n}: field 't' = {t!r} is not after {buf.t[n - 1]!r}")
        try:
            buf.t[n], buf.gyro_w[n], buf.accel_w[n] = t, gyro, accel
        except (TypeError, ValueError) as exc:
            raise FilterError(f"OnlineFilter.push: sample {n}: fields 'gyro'/'accel' must be 3 numbers ({exc})") from None
        if not (np.isfinite(buf.gyro_w[n]).all() and np.isfinite(buf.accel_w[n]).all() and np.isfinite(t)):
            raise FilterError(f"OnlineFilter.push: sample {n}: fields 'gyro'/'accel'/'t' contain NaN or Inf")
        self.n = n + 1
        if self.loop is not None and self.loop.a + self._step > n - self.k0:
            return []  # no block completed: nothing else to do
        return self._advance()

    def push_many(self, t, gyro, accel) -> list[Estimate]:
        """Samples ``t (k,)``, ``gyro (k, 3)``, ``accel (k, 3)`` in order: the estimates of the
        blocks they complete."""
        t = np.asarray(t, dtype=float).reshape(-1)
        gyro, accel = np.asarray(gyro, dtype=float), np.asarray(accel, dtype=float)
        k, n = len(t), self.n
        if gyro.shape != (k, 3) or accel.shape != (k, 3):
            raise FilterError(f"OnlineFilter.push_many: fields 'gyro' {gyro.shape} and 'accel' {accel.shape} must be "
                              f"({k}, 3)")
        if k == 0:
            return []
        steps = np.diff(t) if not n else np.diff(np.concatenate([[self.buf.t[n - 1]], t]))
        if not np.all(steps > 0):
            bad = n + int(np.flatnonzero(~(steps > 0))[0]) + (0 if n else 1)
            raise FilterError(f"OnlineFilter.push_many: sample {bad}: field 't' is not increasing")
        if n + k > self._cap:
            self._grow(max(2 * self._cap, n + k))
        buf = self.buf
        buf.t[n:n + k], buf.gyro_w[n:n + k], buf.accel_w[n:n + k] = t, gyro, accel
        self.n = n + k
        return self._advance()

    def _prepare(self) -> None:
        """Check the samples pushed since the last call and form their time steps and held
        inputs (the newest sample's held input is itself until its successor arrives)."""
        s, n, buf = self._ready, self.n, self.buf
        if s == n:
            return
        new = slice(s, n)
        ok = np.isfinite(buf.gyro_w[new]).all(axis=1) & np.isfinite(buf.accel_w[new]).all(axis=1) & np.isfinite(buf.t[new])
        if not ok.all():
            bad = s + int(np.flatnonzero(~ok)[0])
            self.n = bad  # the stream continues from the last good sample
            raise FilterError(f"OnlineFilter: sample {bad}: fields 'gyro'/'accel'/'t' contain NaN or Inf")
        lo = max(s - 1, 0)
        buf.dt[lo:n - 1] = buf.t[lo + 1:n] - buf.t[lo:n - 1]
        for held, raw in ((buf.gyro, buf.gyro_w), (buf.accel, buf.accel_w)):
            held[lo:n] = raw[lo:n]
            if self._midpoint:  # held_inputs' (x_k + x_{k+1}) / 2, the same operations
                held[lo:n - 1] += raw[lo + 1:n]
                held[lo:n - 1] *= 0.5
        self._ready = n

    def _advance(self) -> list[Estimate]:
        """Run every block the samples pushed so far complete."""
        if self.n <= self.k0:
            return []
        self._prepare()
        if self.loop is None:
            self.loop = block_loop(self.config, self.init, self.source, self.buf, eager=True)
        out = []
        loop, step, last = self.loop, self._step, self.n - 1 - self.k0
        while not loop.stopped and loop.a + step <= last:
            loop.block(loop.a + step)
            if not loop.stopped:
                out.append(self._estimate(loop.a))
        return out

    def _estimate(self, b: int) -> Estimate:
        buf, ekf = self.buf, self.loop.ekf
        log = buf.log
        j = log.j[log.n - 1] if log.n else -1
        update = str(_STATUS_OF_CODE[log.code[log.n - 1]]) if log.n and j == self.k0 + b else ""
        return Estimate(index=self.k0 + b, t=float(buf.t[self.k0 + b]), p=buf.p_all[b].copy(), R=buf.R_all[b].copy(),
                        v=buf.v_all[b].copy(), b_g=buf.bg_all[b].copy(), b_a=buf.ba_all[b].copy(),
                        P=ekf.P[:EVOLVING_DIM, :EVOLVING_DIM].copy(), update=update)

    @property
    def diverged(self) -> str:
        """Why the filter stopped ('' while it runs)."""
        return self.loop.ekf.stats.diverged if self.loop is not None and self.loop.stopped else ""

    def finish(self) -> FilterResult:
        """End of the stream: the last partial block, then the whole run's :class:`FilterResult`."""
        m = self.n - self.k0
        if m < 2:
            raise FilterError(f"OnlineFilter.finish: {self.n} sample(s) pushed; the filter needs at least 2 after "
                              f"the initial state's index {self.k0}")
        self._advance()
        loop = self.loop
        if not loop.stopped:
            if loop.a < m - 1:
                loop.block(m - 1, last=True)
            else:  # the last block ended on the last sample: the offline run's forced check there
                loop.sup.diverged(loop.a, force=True)
        loop.close()
        return loop.result(m)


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


class _ZeroWindowed:
    """A measurement that asks for the network window and says nothing (for :func:`warm_kernels`)."""

    def measure(self, x, i, j):
        return np.zeros(3), np.eye(3)


def warm_kernels() -> None:
    """Run the filter once on a short synthetic stream, so that its compiled kernels (and the
    network-window kernel) are loaded in this process: forked workers then inherit them instead
    of each compiling or loading its own, which a first scored sequence would otherwise pay for
    (tens of seconds in a fresh checkout, where numba's cache is empty)."""
    from . import synthetic

    tr = synthetic.random_walk(3.0, seed=0)
    run_filter(tr.t, tr.gyro, tr.accel, _ZeroWindowed(), EkfConfig(),
               InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v))


__all__ = [
    "ACCEPTED",
    "GATED",
    "INVALID",
    "Ask",
    "Estimate",
    "FilterJob",
    "FilterResult",
    "GroundTruthSource",
    "InitialState",
    "MeasurementSource",
    "OnlineFilter",
    "Strapdown",
    "UpdateLog",
    "dead_reckoning",
    "run_filter",
    "run_filters",
    "warm_kernels",
]
