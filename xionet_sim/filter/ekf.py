"""TLIO-style stochastic-cloning error-state EKF (numpy only; no torch in ``filter/``).

State (Liu et al., "TLIO: Tight Learned Inertial Odometry", RA-L 2020, Sec. IV):
evolving ``[R, v, p, b_g, b_a]`` (world-from-sensor attitude, world velocity and position,
gyro and accel biases) plus clones ``[R_c, p_c]`` of past states, one every ``clone_every``
samples. Error state, in this order: ``[dtheta, dv, dp, db_g, db_a]`` (15) then 6 per clone.

Rotation perturbation: LEFT (global, world frame), as in TLIO: ``R = Exp(dtheta) R_hat``. Its
z component is the heading error, so the initial yaw and roll/pitch sigmas are set directly.

Propagation (one step per IMU sample k -> k+1, ``dt = t[k+1] - t[k]``, sample k held over the
step, i.e. TLIO's discrete strapdown with zero-order hold)::

    w = gyro_k - b_g,   a = accel_k - b_a,   u = R_k a
    R_{k+1} = R_k Exp(w dt)
    v_{k+1} = v_k + (u + g) dt
    p_{k+1} = p_k + v_k dt + 1/2 (u + g) dt^2

Error-state transition of one step (first order; ``A = R_k J_l(w dt) dt = R_{k+1} J_r(w dt) dt``)::

    dtheta' = dtheta - A db_g              - A n_g
    dv'     = dv - [u]x dt dtheta - R_k dt db_a           - R_k dt n_a
    dp'     = dp + dt dv - 1/2 [u]x dt^2 dtheta - 1/2 R_k dt^2 db_a - 1/2 R_k dt^2 n_a
    db_g'   = db_g + w_bg,   db_a' = db_a + w_ba

Noise (TLIO's numbers, DESIGN.md; SI): ``n_g, n_a`` are the white noise of ONE sample, with
variances ``gyro_noise_var`` (rad/s)^2 and ``accel_noise_var`` (m/s^2)^2 -- TLIO's discrete
reading of ``sigma_ng^2 = 1e-4, sigma_na^2 = 1e-3``; at 200 Hz they equal noise densities of
7.1e-4 rad/s/sqrt(Hz) and 2.2e-3 m/s^2/sqrt(Hz). The bias random walks are continuous:
``Var(w_bg) = gyro_bias_rw^2 dt`` (rad/s/sqrt(s)), ``Var(w_ba) = accel_bias_rw^2 dt``.

Covariance propagation between clones: the clones' errors do not move, so for the ``m``
samples between two clone instants the filter accumulates the evolving block's transition and
noise exactly -- the recursion ``Phi <- F_l Phi``, ``Q <- F_l Q F_l^T + Q_l`` (15 x 15), computed
as a log-depth scan by :func:`accumulate_transition` -- and applies them once:
``P_ee <- Phi P_ee Phi^T + Q``, ``P_ec <- Phi P_ec``. This equals per-sample propagation of the
whole matrix up to rounding (a test checks it) at 1/m of the cost on the large blocks.

Measurement (TLIO eq. 9): between clones ``i`` and ``j`` (1 s apart),
``h = R_yaw(R_i)^T (p_j - p_i)`` with ``R_yaw`` the heading-only rotation of clone ``i``. The
heading is the swing-twist one, ``psi = atan2(R_10 - R_01, R_00 + R_11)``
(:func:`~xionet_sim.frames.heading_of`), not the x axis' heading ``atan2(R_10, R_00)`` that TLIO
uses: that one is undefined when the sensor's x axis is vertical (a phone held upright), where
tiny attitude errors became huge heading errors. Under a left perturbation
``dpsi = g . dtheta_i`` with ``g = [s R_21 - c R_20, -c R_21 - s R_20, c^2 + s^2] / (c^2 + s^2)``,
``s = R_10 - R_01``, ``c = R_00 + R_11`` (exactly ``e_z`` when clone i is level;
:func:`~xionet_sim.frames.heading_jacobian`), and ``dh/dpsi = -e_z x h``; hence
``H_theta_i = (-e_z x h) g^T``, ``H_p_i = -R_yaw^T``, ``H_p_j = R_yaw^T``.

Update: innovation covariance ``S = H P H^T + s C`` (``C`` the network's covariance, ``s``
``meas_cov_scale``); chi-square gate on ``r^T S^-1 r``; Joseph form
``(I - K H) P (I - K H)^T + K (s C) K^T``, expanded exactly (for any gain K) into
``P + M + M^T`` with ``M = K (S K^T / 2 - (P H^T)^T)``, evaluated as one rank-6 product and
symmetrised, so the covariance stays exactly symmetric; O(n^2) instead of O(n^3). The error
state is injected into the nominal state and reset (reset Jacobian taken as identity, as TLIO).

First-estimates Jacobians (``EkfConfig.first_estimates``, on by default; TLIO has none): the
heading and the position are unobservable from displacements, i.e. ``N = [e_z; e_z x v;
e_z x p; 0; 0; (e_z; e_z x p_c) per clone]`` and the translations; they satisfy ``H N = 0`` and
``Phi N_k = N_{k+1}`` only if every Jacobian is evaluated at one consistent set of estimates.
The filter therefore evaluates ``H`` at the clones' estimates when they were cloned, and the
first propagation step after an update at the pre-update ``v, p`` (the heading columns become
``-[v_{k+1} - v_{k|k-1} - g dt]x`` and ``-[p_{k+1} - p_{k|k-1} - v_{k|k-1} dt - g dt^2/2]x``;
Huang, Mourikis, Roumeliotis, ISER 2008; Li & Mourikis, IJRR 2013). Without this the filter
becomes overconfident in heading within minutes (test_filter_ekf shows it).

Clones live in a ring of ``window // clone_every + 1`` slots inside one preallocated
covariance; writing a new clone into the oldest slot marginalises that clone (dropping the
rows and columns of a Gaussian is its marginal).

Speed: this module's numpy code is the reference. With numba installed (optional), the same
propagation, cloning and update run as compiled kernels (:mod:`.kernels`; the block transition
there is the closed-form product of the per-step transitions, exploiting their identity
blocks), ~10x faster on the 1-hour benchmark (``benchmarks/bench_filter.py``: 20 Hz updates
117x real time on the numpy path, 1180-1300x compiled, on one core); tests check that both
paths give the same numbers up to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import frames
from ..errors import ConfigError, FilterError
from . import kernels, so3, state
from .state import SIGMA_INDEX

EVOLVING_DIM = 15
"""Error-state size of the evolving state [dtheta, dv, dp, db_g, db_a]."""

CLONE_DIM = 6
"""Error-state size of one clone [dtheta, dp]."""

THETA, VEL, POS, BG, BA = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))

INPUT_HOLDS = ("midpoint", "zero_order")
"""How IMU samples drive the propagation steps (``EkfConfig.input_hold``)."""

CHI2_3DOF_999 = 16.266236196238129
"""Chi-square 99.9 % quantile, 3 degrees of freedom (``scipy.stats.chi2.ppf(0.999, 3)``)."""

REORTHONORMALISE_EVERY = 100
"""Propagation calls between projections of the attitude back onto SO(3) (rounding drift of
the products is ~1e-16 per step, so this is hygiene, not accuracy)."""

CLIP_MARGIN = 0.99
"""A sample whose axis reaches this fraction of ``EkfConfig.accel_range`` counts as clipped
(resampling blends the first and last sample of a clipped run with its neighbours)."""

_EYE15 = np.eye(EVOLVING_DIM)
_EYE3 = np.eye(3)
_POWERS = np.arange(1, 5)
_CLONED = np.r_[0:3, 6:9]
"""Evolving error-state indices a clone copies: dtheta and dp."""


@dataclass
class EkfConfig:
    """EKF settings; defaults are TLIO's (DESIGN.md) unless said otherwise.

    Attributes:
        clone_every: samples between clones (10 = 20 Hz at 200 Hz).
        update_every: samples between updates (10 = 20 Hz); a multiple of ``clone_every``.
        window: samples between the two clones of a measurement (200 = 1 s, the network window).
        gyro_noise_var: per-sample gyro white-noise variance, (rad/s)^2 (TLIO 1e-4).
        accel_noise_var: per-sample accel white-noise variance, (m/s^2)^2 (TLIO 1e-3).
        gyro_bias_rw: gyro bias random-walk sigma, rad/s/sqrt(s) (TLIO 1e-6).
        accel_bias_rw: accel bias random-walk sigma, m/s^2/sqrt(s) (TLIO 1e-4).
        init_sigma_tilt_deg: initial roll/pitch sigma, deg (1).
        init_sigma_yaw_deg: initial heading sigma, deg (0.1).
        init_sigma_velocity: initial velocity sigma, m/s (1).
        init_sigma_position: initial position sigma, m (1e-3).
        init_sigma_gyro_bias: initial gyro-bias sigma, rad/s (1e-4).
        init_sigma_accel_bias: initial accel-bias sigma, m/s^2 (0.02).
        meas_cov_scale: factor on the network covariance (10, TLIO's choice: overlapping windows
            give correlated errors that the filter treats as independent; 1 for truly independent
            measurement noise such as ``GroundTruthSource``).
        gate_chi2: reject an update whose ``r^T S^-1 r`` exceeds this (chi-square 3 dof 99.9 %,
            16.27); ``None`` (or 0, for TOML) disables gating.
        max_gated_in_a_row: after this many consecutive gated updates the next one is fused
            without the gate (counted in ``stats.forced``); 0 never forces. Gating protects a
            filter that is right from a bad measurement; once the state has drifted outside its
            own covariance, every honest measurement looks like an outlier and a filter that
            only gates never recovers (seen on simulated running with an under-trained
            network: all updates rejected after a few seconds, kilometres of drift). 20 = one
            second of rejections at the default 20 Hz.
        first_estimates: first-estimates Jacobians (FEJ, Huang et al. 2008; Li & Mourikis 2013),
            on by default (TLIO does not use them). Global heading and position are unobservable
            from displacements; a plain EKF linearises the propagation and the clones at estimates
            that later updates move, gains spurious heading information and, over minutes,
            becomes overconfident with the yaw-rate bias absorbing the error. FEJ evaluates each
            clone's Jacobian at its estimate when cloned and corrects the first propagation step
            after an update to the pre-update estimate, which keeps the unobservable directions
            unobservable (a test shows the 10-minute NEES with and without).
        gravity: magnitude of gravity, m/s^2 (``frames.GRAVITY``).
        input_hold: what drives step ``k -> k+1``: ``"midpoint"`` (default), the mean of samples
            ``k`` and ``k+1`` (the trapezoid rule of the rate and specific-force integrals), or
            ``"zero_order"``, sample ``k`` held over the step (TLIO's). Zero-order hold lags the
            integrals by half a sample: with an ideal simulated IMU, 1 s of dead reckoning from
            the true state ends 0.76 deg / 5.7 cm off on a phone in hand (0.12 deg / 8.5 mm on
            a trotting Go2), against 0.007 deg / 1.7 cm (0.004 deg / 1 mm) with the midpoint; a
            filter with a realistic gyro-bias prior reads that lag as bias. The network window
            is always built from the raw samples.
        gate_warmup_s: no gating for this long after the start (TLIO gates only after 10 s):
            the initial covariance is a guess, and the first updates must be allowed to fix it.
        recovery_s: after ``max_gated_in_a_row`` gated updates, updates are fused without the
            gate for this long (TLIO: 1 s once updates failed for 0.5 s), so that a filter that
            drifted outside its own covariance is pulled back rather than given one update.
        max_speed: a speed above this (m/s) means the filter diverged (no pedestrian or legged
            robot the package simulates exceeds ~10 m/s).
        max_gyro_bias: a gyro-bias estimate above this (rad/s) means divergence.
        max_accel_bias: an accel-bias estimate above this (m/s^2) means divergence.
        meas_cov_add: variance (m^2) added to each axis of every measurement covariance as the
            source returns it (before ``meas_cov_scale``; the update log records the sum). It
            stands for what the measurement model leaves out: the network predicts the BODY's
            displacement while the state is the phone's, and the phone-minus-body displacement
            over 1 s has a standard deviation of 0.06-0.17 m per axis on simulated walks
            (placement-dependent: texting least, running in hand most). 0 for a sensor that is
            its own odometry target (robots).
        accel_range: the accelerometer's saturation per axis (m/s^2; 0: none known). A sample
            with an axis within :data:`CLIP_MARGIN` of it is clipped: the true specific force
            lies beyond the rail, by several m/s^2 over runs of many samples (a phone clipping at
            +-2 g while running). The block that holds such samples propagates with
            ``clip_accel_var`` times their share added to ``accel_noise_var``, so that the
            displacement updates, not the missing excess, carry the velocity through them.
        clip_accel_var: per-sample variance (m/s^2)^2 of a clipped sample. The excess is
            coherent over a run of n samples, not white: n e^2 with e ~ 3 m/s^2, n ~ 10 at 200 Hz
            gives ~100. Measured with the filter on the true displacements (oracle rung a) of
            simulated running in hand with a +-2 g phone (seeds 1002, 1003; ATE 45.1 and 11.7 m
            without, 7.0 and 4.0 m with the clipping removed from the sensor): 11.6 / 3.8 m at 1,
            9.1 / 3.9 m at 10, 8.5 / 4.0 m at 100, and no update gated from 10 on (1060 / 763
            gated without).
    """

    clone_every: int = 10
    update_every: int = 10
    window: int = 200
    gyro_noise_var: float = 1e-4
    accel_noise_var: float = 1e-3
    gyro_bias_rw: float = 1e-6
    accel_bias_rw: float = 1e-4
    init_sigma_tilt_deg: float = 1.0
    init_sigma_yaw_deg: float = 0.1
    init_sigma_velocity: float = 1.0
    init_sigma_position: float = 1e-3
    init_sigma_gyro_bias: float = 1e-4
    init_sigma_accel_bias: float = 0.02
    meas_cov_scale: float = 10.0
    gate_chi2: float | None = CHI2_3DOF_999
    max_gated_in_a_row: int = 20
    first_estimates: bool = True
    gravity: float = frames.GRAVITY
    input_hold: str = "midpoint"
    gate_warmup_s: float = 10.0
    recovery_s: float = 1.0
    max_speed: float = 30.0
    max_gyro_bias: float = 0.5
    max_accel_bias: float = 3.0
    meas_cov_add: float = 0.0
    accel_range: float = 0.0
    clip_accel_var: float = 100.0

    def __post_init__(self):
        for name in ("clone_every", "update_every", "window"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"EkfConfig: field '{name}' must be >= 1, got {getattr(self, name)}")
        if self.update_every % self.clone_every or self.window % self.clone_every:
            raise ConfigError(
                f"EkfConfig: fields 'update_every' ({self.update_every}) and 'window' ({self.window}) "
                f"must be multiples of 'clone_every' ({self.clone_every})")
        for name in ("gyro_noise_var", "accel_noise_var", "gyro_bias_rw", "accel_bias_rw", "init_sigma_tilt_deg",
                     "init_sigma_yaw_deg", "init_sigma_velocity", "init_sigma_position", "init_sigma_gyro_bias",
                     "init_sigma_accel_bias"):
            if not float(getattr(self, name)) >= 0.0:
                raise ConfigError(f"EkfConfig: field '{name}' must be >= 0, got {getattr(self, name)}")
        if self.input_hold not in INPUT_HOLDS:
            raise ConfigError(f"EkfConfig: field 'input_hold' must be one of {', '.join(INPUT_HOLDS)}, got {self.input_hold!r}")
        for name in ("gate_warmup_s", "recovery_s", "meas_cov_add", "accel_range", "clip_accel_var"):
            if not float(getattr(self, name)) >= 0.0:
                raise ConfigError(f"EkfConfig: field '{name}' must be >= 0, got {getattr(self, name)}")
        for name in ("max_speed", "max_gyro_bias", "max_accel_bias"):
            if not float(getattr(self, name)) > 0.0:
                raise ConfigError(f"EkfConfig: field '{name}' must be > 0, got {getattr(self, name)}")
        if int(self.max_gated_in_a_row) < 0:
            raise ConfigError(f"EkfConfig: field 'max_gated_in_a_row' must be >= 0, got {self.max_gated_in_a_row}")
        if not self.meas_cov_scale > 0.0:
            raise ConfigError(f"EkfConfig: field 'meas_cov_scale' must be > 0, got {self.meas_cov_scale}")
        if self.gate_chi2 is not None and self.gate_chi2 == 0.0:
            self.gate_chi2 = None  # TOML has no null: 0 disables gating there
        if self.gate_chi2 is not None and not self.gate_chi2 > 0.0:
            raise ConfigError(f"EkfConfig: field 'gate_chi2' must be > 0, or 0 / absent-as-None to disable, "
                              f"got {self.gate_chi2}")

    @property
    def n_clones(self) -> int:
        """Clone slots needed so that the clone one window back is still held."""
        return self.window // self.clone_every + 1


@dataclass
class FilterStats:
    """Counts of what happened to the measurements offered to the filter."""

    accepted: int = 0
    rejected_gating: int = 0
    rejected_invalid: int = 0
    skipped: int = 0
    """Measurement instants at which the source returned ``None``."""
    forced: int = 0
    """Accepted updates (counted in ``accepted`` too) fused without the gate after
    ``max_gated_in_a_row`` consecutive gated ones."""
    ungated: int = 0
    """Accepted updates fused without the gate in the warm-up or a recovery window."""
    recoveries: int = 0
    """Times the gate was switched off for ``recovery_s`` after repeated rejections."""
    diverged: str = ""
    """Why the filter was stopped as diverged (empty if it was not); its estimates from that
    instant on are NaN, never a finite absurd trajectory."""
    diverged_at_s: float | None = None
    clipped_samples: int = 0
    """IMU samples propagated with an accelerometer axis at its range (``EkfConfig.accel_range``)."""

    @property
    def rejected(self) -> int:
        return self.rejected_gating + self.rejected_invalid


ACCEPTED, GATED, INVALID = "accepted", "gated", "invalid"

INVALID_REASONS = {
    kernels.STATUS_INVALID_INPUT: "displacement or covariance is not finite / not 3 and 3x3",
    kernels.STATUS_INVALID_COV: "measurement covariance is not positive definite",
    kernels.STATUS_INVALID_S: "innovation covariance is not positive definite",
    kernels.STATUS_INVALID_RESULT: "update would make the state or covariance invalid",
}
"""Why an update was rejected as invalid, by kernel status (the numpy path uses the same texts)."""


@dataclass
class UpdateOutcome:
    """What one update did: ``status`` is ``accepted``, ``gated`` or ``invalid``."""

    status: str
    innovation: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    S: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    mahalanobis2: float = float("nan")
    reason: str = ""


def accumulate_transition(F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact composition of ``m`` steps ``x_{l+1} = F_l x_l + w_l`` (``Cov w_l = Q_l``):
    ``Phi = F_{m-1} ... F_0`` and ``Q = sum_l T_{l+1} Q_l T_{l+1}^T`` with the suffix products
    ``T_l = F_{m-1} ... F_l`` (``T_m = I``), computed by a Hillis-Steele scan (log2 m batched
    products) -- the same result as the recursion ``Phi <- F_l Phi, Q <- F_l Q F_l^T + Q_l``."""
    T = np.array(F)
    m = T.shape[0]
    step = 1
    while step < m:
        T[:-step] = T[step:] @ T[:-step]
        step *= 2
    if m == 1:
        return T[0], Q[0]
    Tn = T[1:]
    Qt = (Tn @ Q[:-1] @ Tn.transpose(0, 2, 1)).sum(axis=0) + Q[-1]
    return T[0], Qt


def _is_pd3(A: np.ndarray) -> bool:
    """Symmetric 3 x 3 positive definite (Sylvester: leading minors > 0), finite."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 1], A[1, 2], A[2, 2]
    m2 = a * d - b * b
    m3 = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    return bool(a > 0.0 and m2 > 0.0 and m3 > 0.0 and np.isfinite(m3))


def displacement_model(R_i: np.ndarray, p_i: np.ndarray, p_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``h = R_z(psi_i)^T (p_j - p_i)`` with ``psi_i = frames.heading_of(R_i)`` (the swing-twist
    heading) and its Jacobian w.r.t. ``[dtheta_i, dp_i, dp_j]`` (left perturbation of ``R_i``;
    derivation in the module docstring). Scalar arithmetic: it runs at every update."""
    r00, r01, r10, r11, r20, r21 = (float(R_i[a, b]) for a, b in ((0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)))
    s, c = r10 - r01, r00 + r11
    n2 = c * c + s * s
    cs = math.sqrt(n2) if n2 > 0.0 else float("nan")  # upside down with no twist: no heading -> invalid update
    cy, sy = c / cs, s / cs
    dx, dy, dz = (float(a - b) for a, b in zip(p_j, p_i))
    h0, h1 = cy * dx + sy * dy, -sy * dx + cy * dy
    g0 = (s * r21 - c * r20) / n2 if n2 > 0.0 else float("nan")
    g1 = (-c * r21 - s * r20) / n2 if n2 > 0.0 else float("nan")
    # columns: H_theta = (-e_z x h) [g0, g1, 1], then -R_yaw^T, then R_yaw^T
    H = np.array([
        [h1 * g0, h1 * g1, h1, -cy, -sy, 0.0, cy, sy, 0.0],
        [-h0 * g0, -h0 * g1, -h0, sy, -cy, 0.0, -sy, cy, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0],
    ])
    return np.array([h0, h1, dz]), H


class _View:
    """A named view of one of :class:`CloningEkf`'s state arrays (``index`` into the array held
    in attribute ``array``); assignment writes into it, so the state stays in its arrays."""

    def __init__(self, array: str, index, doc: str):
        self.array, self.index, self.__doc__ = array, index, doc

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(obj, self.array)[self.index]

    def __set__(self, obj, value) -> None:
        getattr(obj, self.array)[self.index] = value


class CloningEkf:
    """The filter. Drive it with :meth:`propagate`, :meth:`clone` and :meth:`update` (the
    runner in :mod:`xionet_sim.filter.runner` does this on a sample grid).

    ``use_kernels`` (class default: numba importable) routes propagation, cloning and updates
    through the compiled kernels of :mod:`xionet_sim.filter.kernels`; set it False on an
    instance for the numpy reference path (same numbers up to rounding).

    It is the one owner of the filter's state: four arrays (:mod:`.state`) that the kernels
    read and write whole, with ``R``, ``v``, ``p``, ``b_g``, ``b_a``, ``v_prior``, ``p_prior``,
    ``P`` and the ``clone_*`` arrays as named views (assigning one writes into the state). The
    runner's compiled loop goes through :meth:`fuse_and_run_block` and :meth:`fuse`, never
    through the arrays.
    """

    use_kernels: bool = kernels.HAVE_NUMBA

    def __init__(self, config: EkfConfig, R, v, p, b_g=None, b_a=None):
        self.config = config
        k = config.n_clones
        self.dim = EVOLVING_DIM + CLONE_DIM * k
        R = np.array(R, dtype=float).reshape(3, 3)
        v, p = np.array(v, dtype=float).reshape(3), np.array(p, dtype=float).reshape(3)
        b_g = np.zeros(3) if b_g is None else np.array(b_g, dtype=float).reshape(3)
        b_a = np.zeros(3) if b_a is None else np.array(b_a, dtype=float).reshape(3)
        # the whole mutable state, four arrays (state.py); the attributes below are views of it
        self._state = state.new_state(R, v, p, b_g, b_a, k, self.dim)
        self._nominal, _, self._clones, self._counters = self._state
        self.g = np.array([0.0, 0.0, -config.gravity])
        self._clone_every, self._n_slots = int(config.clone_every), k  # the covariance layout, fixed here
        self.clone_index = np.full(k, -1, dtype=np.int64)
        self._q_template = self._noise_template(config).reshape(4, -1)
        c = config
        tilt, yaw = np.deg2rad(c.init_sigma_tilt_deg), np.deg2rad(c.init_sigma_yaw_deg)
        sig = np.concatenate([[tilt, tilt, yaw], np.full(3, c.init_sigma_velocity), np.full(3, c.init_sigma_position),
                              np.full(3, c.init_sigma_gyro_bias), np.full(3, c.init_sigma_accel_bias)])
        self.P[:EVOLVING_DIM, :EVOLVING_DIM] = np.diag(sig**2)
        self._stats = FilterStats()
        self._blocks = 0
        self._cols = EVOLVING_DIM + CLONE_DIM * np.arange(k)[:, None] + np.arange(CLONE_DIM)
        self._log_row = np.empty((1, kernels.LOG_WIDTH))  # update()'s row for the compiled kernel
        self._model, self._model_of, self._model_add = None, None, 0.0
        self._accel_var_add = 0.0  # this block's clipping share (note_clipping)

    # ---- the state, as named views of its arrays ---------------------------------------------

    R = _View("_nominal", state.R, "attitude, world from sensor (3, 3)")
    v = _View("_nominal", state.V, "world velocity (3,)")
    p = _View("_nominal", state.P, "world position (3,)")
    b_g = _View("_nominal", state.BG, "gyro bias (3,)")
    b_a = _View("_nominal", state.BA, "accel bias (3,)")
    v_prior = _View("_nominal", state.V_PRIOR, "velocity as propagated to the last block end, before any update "
                    "(the first estimate of the next step's Jacobian)")
    p_prior = _View("_nominal", state.P_PRIOR, "position as propagated to the last block end, before any update")
    clone_R = _View("_clones", (slice(None), state.CLONE_R), "clone attitudes (k, 3, 3)")
    clone_p = _View("_clones", (slice(None), state.CLONE_P), "clone positions (k, 3)")
    clone_R_fe = _View("_clones", (slice(None), state.CLONE_R_FE), "clone attitudes when cloned (first estimates)")
    clone_p_fe = _View("_clones", (slice(None), state.CLONE_P_FE), "clone positions when cloned (first estimates)")

    @property
    def P(self) -> np.ndarray:
        """The covariance of the error state (``dim`` x ``dim``)."""
        return self._state[1]

    @P.setter
    def P(self, value) -> None:
        self._state[1][...] = value

    @property
    def stats(self) -> FilterStats:
        """What happened to the measurements so far (the outcome counts read from the state)."""
        st, n = self._stats, self._counters
        st.accepted, st.rejected_gating = int(n[state.N_ACCEPTED]), int(n[state.N_GATED])
        st.rejected_invalid, st.forced = int(n[state.N_INVALID]), int(n[state.N_FORCED])
        return st

    @property
    def counters(self) -> np.ndarray:
        """The outcome counters (``state.N_*``, a read-only view): what a compiled call changed."""
        view = self._counters.view()
        view.flags.writeable = False
        return view

    # ---- propagation -----------------------------------------------------------------------

    @staticmethod
    def _noise_template(c: EkfConfig, accel_var: float | None = None) -> np.ndarray:
        """``T (4, 15, 15)`` with ``Q_l = sum_p dt^p T[p-1]`` for every block except the
        attitude one (which depends on the step's rotation and is filled per step);
        ``accel_var`` replaces ``c.accel_noise_var``."""
        na = c.accel_noise_var if accel_var is None else accel_var
        T = np.zeros((4, EVOLVING_DIM, EVOLVING_DIM))
        eye = _EYE3
        T[0][BG, BG] = c.gyro_bias_rw**2 * eye
        T[0][BA, BA] = c.accel_bias_rw**2 * eye
        T[1][VEL, VEL] = na * eye
        T[2][VEL, POS] = T[2][POS, VEL] = 0.5 * na * eye
        T[3][POS, POS] = 0.25 * na * eye
        return T

    def note_clipping(self, accel: np.ndarray) -> None:
        """Set the next block's added accel variance from its samples ``accel (m, 3)``: the
        share with an axis at ``config.accel_range`` times ``config.clip_accel_var``."""
        c = self.config
        if not c.accel_range > 0.0 or accel.shape[0] == 0:
            self._accel_var_add = 0.0
            return
        n = int(np.count_nonzero((np.abs(accel) >= CLIP_MARGIN * c.accel_range).any(axis=1)))
        self._stats.clipped_samples += n
        self._accel_var_add = c.clip_accel_var * n / accel.shape[0]

    def _step_terms(self, gyro, accel, dt):
        """Nominal states after each of ``m`` steps and each step's transition and noise."""
        c = self.config
        dtc = dt[:, None]
        w = gyro - self.b_g
        a = accel - self.b_a
        dR, Jl = so3.exp_and_left_jacobian(w * dtc)
        R_next = so3.prefix_products(self.R, dR)  # R after each step
        R_prev = np.concatenate([self.R[None], R_next[:-1]])
        u = np.einsum("kab,kb->ka", R_prev, a)
        acc = u + self.g
        v_next = self.v + np.cumsum(acc * dtc, axis=0)
        v_prev = np.concatenate([self.v[None], v_next[:-1]])
        p_next = self.p + np.cumsum(v_prev * dtc + 0.5 * acc * dtc**2, axis=0)
        m = dt.shape[0]
        dt3 = dt[:, None, None]
        A = (R_prev @ Jl) * dt3
        Ru = so3.skew(u)
        F = np.tile(_EYE15, (m, 1, 1))
        F[:, THETA, BG] = -A
        F[:, VEL, THETA] = -Ru * dt3
        F[:, VEL, BA] = -R_prev * dt3
        F[:, POS, THETA] = -0.5 * Ru * dt3**2
        F[:, POS, VEL] = _EYE3 * dt3
        F[:, POS, BA] = -0.5 * R_prev * dt3**2
        powers = dt[:, None] ** _POWERS  # dt, dt^2, dt^3, dt^4
        template = self._q_template if self._accel_var_add == 0.0 else \
            self._noise_template(c, c.accel_noise_var + self._accel_var_add).reshape(4, -1)
        Q = (powers @ template).reshape(m, EVOLVING_DIM, EVOLVING_DIM)
        Q[:, THETA, THETA] = c.gyro_noise_var * (A @ A.transpose(0, 2, 1))
        return R_next, v_next, p_next, F, Q

    def propagate(self, gyro: np.ndarray, accel: np.ndarray, dt: np.ndarray, per_sample: bool = False):
        """Propagate through ``m`` IMU samples (``(m, 3)`` each, ``dt`` ``(m,)``).

        Returns the nominal ``(R, v, p)`` after each step, ``(m, 3, 3), (m, 3), (m, 3)``.
        ``per_sample=True`` applies every step's transition to the full covariance (the slow
        reference the block accumulation is tested against).
        """
        dt = np.asarray(dt, dtype=float)
        if dt.shape[0] == 0:
            return np.empty((0, 3, 3)), np.empty((0, 3)), np.empty((0, 3))
        if not np.all(dt > 0.0):
            raise FilterError("propagate: time steps must be positive (field 't' not strictly increasing)")
        if self.use_kernels and not per_sample:
            return self._propagate_kernel(gyro, accel, dt)
        R_next, v_next, p_next, F, Q = self._step_terms(np.asarray(gyro, float), np.asarray(accel, float), dt)
        if self.config.first_estimates:
            # linearise the first step at the pre-update estimate: the heading columns become
            # -[v_{k+1} - v_{k|k-1} - g dt]x and -[p_{k+1} - p_{k|k-1} - v_{k|k-1} dt - g dt^2/2]x
            dv = self.v - self.v_prior
            dp = self.p - self.p_prior
            F[0, VEL, THETA] -= so3.skew(dv)
            F[0, POS, THETA] -= so3.skew(dp + dv * dt[0])
        P = self.P
        e = EVOLVING_DIM
        if per_sample:
            for Fl, Ql in zip(F, Q):
                Fbig = np.eye(self.dim)
                Fbig[:e, :e] = Fl
                P[...] = Fbig @ P @ Fbig.T
                P[:e, :e] += Ql
        else:
            Phi, Qt = accumulate_transition(F, Q)
            Pee = Phi @ P[:e, :e] @ Phi.T + Qt
            P[:e, :e] = 0.5 * (Pee + Pee.T)
            Pec = Phi @ P[:e, e:]
            P[:e, e:] = Pec
            P[e:, :e] = Pec.T
        self._blocks += 1
        self.R = so3.project_to_so3(R_next[-1]) if self._blocks % REORTHONORMALISE_EVERY == 0 else R_next[-1]
        self.v = v_next[-1]
        self.p = p_next[-1]
        self.v_prior = self.v
        self.p_prior = self.p
        return R_next, v_next, p_next

    def _propagate_kernel(self, gyro, accel, dt):
        """:meth:`propagate` through the compiled block kernel (closed-form block transition)."""
        m = dt.shape[0]
        R_next, v_next, p_next = np.empty((m, 3, 3)), np.empty((m, 3)), np.empty((m, 3))
        drive = (np.ascontiguousarray(gyro, dtype=float), np.ascontiguousarray(accel, dtype=float),
                 np.ascontiguousarray(dt))
        kernels.propagate_block(self._nominal, self.P, self.kernel_model(), drive, (R_next, v_next, p_next))
        self.end_block()
        self.v_prior = self.v
        self.p_prior = self.p
        return R_next, v_next, p_next

    def kernel_model(self) -> tuple:
        """The configuration as the kernels take it: ``(g, noise, fej, scale, max_gated)`` with
        ``noise = (gyro_noise_var, accel_noise_var + the block's clipping term, gyro_bias_rw^2,
        accel_bias_rw^2)`` (formed again when ``config`` or the clipping term changes)."""
        c = self.config
        if self._model_of is not c or self._model_add != self._accel_var_add:
            noise = np.array([c.gyro_noise_var, c.accel_noise_var + self._accel_var_add, c.gyro_bias_rw**2,
                              c.accel_bias_rw**2])
            self._model = (self.g, noise, bool(c.first_estimates), float(c.meas_cov_scale), int(c.max_gated_in_a_row))
            self._model_of, self._model_add = c, self._accel_var_add
        return self._model

    def fuse_and_run_block(self, bufs: tuple, pending: tuple, block: tuple) -> None:
        """One block of the runner's compiled loop (:func:`.kernels.fuse_and_run_block`: the
        ``pending`` measurement, then propagation, results, clone, variances and window), then
        the block counted and the clone recorded. ``block = (k, a, m, slot, index, var_blk,
        win_i, x, R_yaw)``: ``index`` the clone's sample; the kernel's ``record`` is chosen here."""
        k, a, m, slot, index, var_blk, win_i, x, R_yaw = block
        reproject = (self._blocks + 1) % REORTHONORMALISE_EVERY == 0
        kernels.fuse_and_run_block(self._state, self.kernel_model(), bufs, pending,
                                   (k, a, m, slot, not reproject, var_blk, win_i, x, R_yaw))
        self.end_block()
        if slot >= 0:
            if reproject:  # the kernel cloned R before its projection: record the projected one
                self.record_clone(index, slot)
            else:
                self.clone_index[slot] = index

    def fuse(self, bufs: tuple, pending: tuple, at: int, var_row: int) -> int:
        """:func:`.kernels.fuse` the ``pending`` measurement now (the state after it into
        result row ``at``, the variances into ``var_row``); the kernel status."""
        return kernels.fuse(self._state, self.kernel_model(), bufs, pending, at, var_row)

    def end_block(self) -> None:
        """Count a propagation block; every ``REORTHONORMALISE_EVERY`` project R onto SO(3)."""
        self._blocks += 1
        if self._blocks % REORTHONORMALISE_EVERY == 0:
            self.R = so3.project_to_so3(self.R)

    # ---- clones ------------------------------------------------------------------------------

    def slot_of(self, index: int) -> int:
        return (int(index) // self._clone_every) % self._n_slots

    def _clone_cols(self, slot: int) -> np.ndarray:
        return self._cols[slot]

    def clone(self, index: int) -> None:
        """Clone the current [R, p] as the state at sample ``index`` (a multiple of
        ``clone_every``), overwriting -- i.e. marginalising -- the oldest clone."""
        if index % self.config.clone_every:
            raise FilterError(f"clone: sample index {index} is not a multiple of clone_every")
        slot = self.slot_of(index)
        if self.use_kernels:
            kernels.clone_into(self.P, EVOLVING_DIM + CLONE_DIM * slot)
        else:
            cols = self._clone_cols(slot)
            P = self.P
            P[cols, :] = P[_CLONED, :]
            P[:, cols] = P[:, _CLONED]
        self.record_clone(index, slot)

    def record_clone(self, index: int, slot: int) -> None:
        """The nominal half of :meth:`clone` (the covariance rows and columns are the caller's)."""
        self.clone_R[slot] = self.R
        self.clone_p[slot] = self.p
        self.clone_R_fe[slot] = self.R
        self.clone_p_fe[slot] = self.p
        self.clone_index[slot] = index

    # ---- update ------------------------------------------------------------------------------

    def measurement_model(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(h, H_sub, cols)``: predicted displacement (at the current clone estimates), its
        3 x 9 Jacobian w.r.t. ``[dtheta_i, dp_i, dp_j]`` (at the clones' first estimates when
        ``first_estimates``) and those nine error-state columns."""
        si, sj = self.slot_of(i), self.slot_of(j)
        if self.clone_index[si] != i or self.clone_index[sj] != j:
            raise FilterError(f"update: no clone held for samples {i} and {j} (held: {sorted(self.clone_index)})")
        h, H = displacement_model(self.clone_R[si], self.clone_p[si], self.clone_p[sj])
        if self.config.first_estimates:
            _, H = displacement_model(self.clone_R_fe[si], self.clone_p_fe[si], self.clone_p_fe[sj])
        ci, cj = self._clone_cols(si), self._clone_cols(sj)
        cols = np.concatenate([ci[:3], ci[3:], cj[3:]])
        return h, H, cols

    def update(self, i: int, j: int, z: np.ndarray, cov: np.ndarray, ungated: bool = False) -> UpdateOutcome:
        """Fuse displacement ``z`` (network frame of clone ``i``) with covariance ``cov``
        (``ungated``: without the chi-square gate, as in the warm-up and recovery windows).

        Invalid input (NaN/Inf, a covariance that is not symmetric positive definite, or an
        update that would make the state or covariance non-finite) is rejected and counted in
        ``stats.rejected_invalid``; a gated one in ``stats.rejected_gating``. Neither changes
        the state.
        """
        try:
            z = np.asarray(z, dtype=float).reshape(-1)
            cov = np.asarray(cov, dtype=float)
        except (TypeError, ValueError):
            return self._invalid("displacement or covariance is not numeric")
        if self.use_kernels and z.shape == (3,) and cov.shape == (3, 3):
            return self._update_kernel(i, j, z, cov, ungated)
        if z.shape != (3,) or cov.shape != (3, 3) or not (np.all(np.isfinite(z)) and np.all(np.isfinite(cov))):
            return self._invalid(INVALID_REASONS[kernels.STATUS_INVALID_INPUT])
        cov = 0.5 * (cov + cov.T)
        if not _is_pd3(cov):
            return self._invalid(INVALID_REASONS[kernels.STATUS_INVALID_COV])
        h, H, cols = self.measurement_model(i, j)
        P = self.P
        PHt = P[:, cols] @ H.T  # (n, 3)
        S = H @ PHt[cols] + self.config.meas_cov_scale * cov
        S = 0.5 * (S + S.T)
        r = z - h
        if not _is_pd3(S):
            return self._invalid(INVALID_REASONS[kernels.STATUS_INVALID_S])
        Sinv = np.linalg.inv(S)
        m2 = float(r @ Sinv @ r)
        gate = None if ungated else self._gate()
        if gate is not None and not m2 <= gate:
            return self._gated(r, S, m2, gate)
        K = PHt @ Sinv
        dx = K @ r
        # Joseph form, expanded: P + M + M^T with M = K Y, Y = S K^T / 2 - PHt^T, as one
        # rank-6 product [K, Y^T] [Y; K^T]
        Y = 0.5 * (S @ K.T) - PHt.T
        diag_new = np.diagonal(P) + 2.0 * np.einsum("ij,ji->i", K, Y)
        if not (np.isfinite(dx.sum()) and np.isfinite(K.sum()) and diag_new.min() > -1e-12):
            return self._invalid(INVALID_REASONS[kernels.STATUS_INVALID_RESULT])
        X = np.hstack([K, Y.T]) @ np.vstack([Y, K.T])
        X += X.T  # symmetrise the correction exactly (the product is symmetric up to rounding)
        X *= 0.5
        P += X
        self._inject(dx)
        return self._accepted(r, S, m2)

    def _update_kernel(self, i: int, j: int, z: np.ndarray, cov: np.ndarray, ungated: bool = False) -> UpdateOutcome:
        """:meth:`update` after its shape checks, through the compiled kernel (on a one-row
        update log, the layout the runner's loop logs into)."""
        ce, ns = self._clone_every, self._n_slots
        si, sj = (i // ce) % ns, (j // ce) % ns
        held = self.clone_index
        if held[si] != i or held[sj] != j:
            raise FilterError(f"update: no clone held for samples {i} and {j} (held: {sorted(held)})")
        gate = None if ungated else self._gate()
        row = self._log_row[0]
        row[kernels.LOG_Z:kernels.LOG_Z + 3], row[kernels.LOG_COV:kernels.LOG_COV + 9] = z, cov.reshape(-1)
        code, m2 = kernels.update_row(self._state, self.kernel_model(), kernels.NO_GATE if gate is None else float(gate),
                                      si, sj, row)
        if code not in (kernels.STATUS_ACCEPTED, kernels.STATUS_GATED):
            return self._invalid(INVALID_REASONS[code])
        r = row[kernels.LOG_R:kernels.LOG_R + 3].copy()
        S = row[kernels.LOG_S:kernels.LOG_S + 9].reshape(3, 3).copy()
        return self._accepted(r, S, m2) if code == kernels.STATUS_ACCEPTED else self._gated(r, S, m2, gate)

    def _gate(self) -> float | None:
        """The chi-square gate for the next update: none after too many gated in a row."""
        limit = self.config.max_gated_in_a_row
        if limit and self._counters[state.GATED_RUN] >= limit:
            return None
        return self.config.gate_chi2

    def _gated(self, r, S, m2: float, gate: float) -> UpdateOutcome:
        self._counters[state.N_GATED] += 1
        self._counters[state.GATED_RUN] += 1
        return UpdateOutcome(GATED, r, S, m2, f"r^T S^-1 r = {m2:.3g} > {gate:.3g}")

    def _accepted(self, r, S, m2: float) -> UpdateOutcome:
        n = self._counters
        n[state.N_ACCEPTED] += 1
        limit = self.config.max_gated_in_a_row
        if limit and n[state.GATED_RUN] >= limit:
            n[state.N_FORCED] += 1
        n[state.GATED_RUN] = 0
        return UpdateOutcome(ACCEPTED, r, S, m2)

    def refuse_input(self) -> UpdateOutcome:
        """Count a measurement that is not a 3-vector and a 3 x 3 matrix, refused before it reached
        the compiled kernels (as :meth:`update` counts it)."""
        return self._invalid(INVALID_REASONS[kernels.STATUS_INVALID_INPUT])

    def _invalid(self, reason: str) -> UpdateOutcome:
        self._counters[state.N_INVALID] += 1
        return UpdateOutcome(INVALID, reason=reason)

    def _inject(self, dx: np.ndarray) -> None:
        """Apply the error state to the nominal state (left rotation perturbation)."""
        dc = dx[EVOLVING_DIM:].reshape(-1, CLONE_DIM)
        # one batched exp for the evolving attitude and every clone (an empty slot has zero
        # covariance, hence a zero correction and an identity exp)
        dR = so3.exp(np.concatenate([dx[None, THETA], dc[:, :3]]))
        self.R = dR[0] @ self.R
        self.v = self.v + dx[VEL]
        self.p = self.p + dx[POS]
        self.b_g = self.b_g + dx[BG]
        self.b_a = self.b_a + dx[BA]
        self.clone_R = dR[1:] @ self.clone_R
        self.clone_p += dc[:, 3:]

    # ---- read-out ----------------------------------------------------------------------------

    def sigmas(self) -> np.ndarray:
        """1-sigma of the evolving ``[theta (rad, world axes), p (m), b_g (rad/s), b_a (m/s^2)]``, (12,)."""
        return np.sqrt(np.maximum(self.variances(), 0.0))

    def variances(self) -> np.ndarray:
        """The variances of :meth:`sigmas`, ``diag(P)[SIGMA_INDEX]`` (12,)."""
        return np.diagonal(self.P)[SIGMA_INDEX]
