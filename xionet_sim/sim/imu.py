"""IMU error model shared by every simulator: ideal physics-rate signals in, a real sensor's output out.

A simulator hands :meth:`ImuModel.measure` the exact angular rate and specific force at the
sensor (MuJoCo ``gyro``/``accelerometer`` sensors at the physics rate, or analytic derivatives
of a kinematic trajectory). The model then does what the sensor chain does:

1. anti-alias low-pass (Butterworth, order ``ANTI_ALIAS_ORDER``, cutoff ``anti_alias_cutoff_hz``
   or 0.4 x output rate) applied forward and backward (``scipy.signal.sosfiltfilt``). Zero phase
   means no group delay, so output sample ``k`` belongs to the true instant ``t[index[k]]``
   and ground truth needs no shifting. (The forward-backward pass squares the magnitude
   response: -6 dB at the cutoff, twice the dB of one pass in the stopband.)
2. decimation by the integer ratio physics rate / output rate (``index = 0, q, 2q, ...``);
3. the error model below, on the output grid (rate ``r``, step ``dt = 1 / r``);
4. saturation at +-range, then quantisation to the resolution step (an ADC clips, then rounds);
5. reported timestamps = true instants + jitter.

Discrete-time error model, per sensor (gyro or accel) and axis, all draws standard normal ``w``:

    y_k   = Q(sat(M u_k + b_k + n_k))                 u_k: ideal filtered, decimated signal
    M     = (I + diag(s)) (I + A)                      s_i ~ N(0, scale_factor^2),
                                                       A_ij ~ N(0, misalignment^2) (i != j), A_ii = 0
    n_k   = N sqrt(r) w                                white noise, N = noise density
    b_k   = b_0 + sum_j g_jk + c_k                     b_0 ~ N(0, turn_on_bias^2), once per sensor
    g_j,k+1 = phi_j g_jk + sigma_g sqrt(1 - phi_j^2) w,  phi_j = exp(-dt / T_j), g_j0 ~ N(0, sigma_g^2)
    c_k+1 = c_k + K sqrt(dt) w,  c_0 = 0               rate random walk, K = bias_random_walk

Bias instability B is flicker (1/f) noise, whose Allan deviation is flat at 0.664 B (IEEE Std
952). A single Gauss-Markov process gives a hump, not a floor, so the model sums
``GM_TERMS`` Gauss-Markov processes of equal variance with correlation times
``T_j = T / GM_RATIO**j`` (``T`` = ``bias_correlation_time``, the longest), the textbook
approximation of 1/f noise by a bank of first-order Markov processes: their Allan deviation is
flat within about +-5 % from 1.89 T / GM_RATIO**(GM_TERMS-1) to 1.89 T, and ``sigma_g`` is set
so that the flat level is 0.664 B. Beyond ``T`` the bias wanders only through the random walk.

Successive :meth:`ImuModel.measure` calls continue the bias processes (one sensor, one
power-on); the turn-on bias, scale factors and misalignment are drawn once in the constructor.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path

import numpy as np
from scipy import signal

from ..errors import ConfigError, SimulationError
from .allan import BIAS_INSTABILITY_FACTOR, gauss_markov_adev

ANTI_ALIAS_ORDER = 4
"""Butterworth order of the anti-alias filter (one pass; the zero-phase pass doubles the dB)."""

DEFAULT_CUTOFF_FRACTION = 0.4
"""Anti-alias cutoff as a fraction of the output rate when a spec leaves it None."""

GM_TERMS = 3
"""Gauss-Markov processes summed to approximate the flicker floor of bias instability."""

GM_RATIO = 10.0
"""Ratio between successive correlation times of the bank (one per decade)."""

EDGE_PAD_PERIODS = 10.0
"""Odd-extension padding at each end of the record, in periods of the cutoff: long enough for
the filter's start-up transient to decay before the record begins."""

JITTER_CLIP = 0.25
"""Jitter is clipped to +- this fraction of the output step so timestamps stay increasing."""

RATE_TOLERANCE = 1e-6
"""Relative tolerance on 'uniform' physics steps and on the integer rate ratio."""

DEG = math.pi / 180.0
HOUR = 3600.0
G_UNIT = 9.80665
"""Standard gravity (m/s^2): converts datasheet figures in g, mg and micro-g."""
MICRO_G = 1e-6 * G_UNIT
MILLI_G = 1e-3 * G_UNIT


@dataclass(frozen=True)
class ImuSpec:
    """One IMU's datasheet, in SI units (conversions from datasheet units in :data:`PRESETS`).

    Attributes:
        name: label written into sequence metadata.
        rate_hz: native output rate, Hz.
        gyro_noise_density: white rate noise N, rad/s/sqrt(Hz) (angle random walk: deg/sqrt(h) = N * 60 / DEG).
        gyro_bias_instability: B, rad/s; the Allan deviation's flat floor is 0.664 B.
        gyro_bias_correlation_time: s, longest correlation time of the Gauss-Markov bank.
        gyro_bias_random_walk: K, rad/s^2/sqrt(Hz) (rate random walk).
        gyro_turn_on_bias: rad/s, 1-sigma per axis, drawn once per sequence.
        accel_noise_density: m/s^2/sqrt(Hz) (velocity random walk).
        accel_bias_instability: m/s^2.
        accel_bias_correlation_time: s.
        accel_bias_random_walk: m/s^3/sqrt(Hz).
        accel_turn_on_bias: m/s^2, 1-sigma per axis.
        gyro_scale_factor: 1-sigma scale-factor error per axis, fraction.
        accel_scale_factor: 1-sigma scale-factor error per axis, fraction.
        gyro_misalignment: 1-sigma of each off-diagonal coupling (non-orthogonality), rad.
        accel_misalignment: rad.
        gyro_range: saturation, rad/s (inf: none).
        accel_range: saturation, m/s^2 (inf: none).
        gyro_resolution: quantisation step, rad/s (0: none).
        accel_resolution: quantisation step, m/s^2 (0: none).
        timestamp_jitter: 1-sigma of the reported timestamp about the true instant, s.
        anti_alias_cutoff_hz: anti-alias cutoff, Hz; None means 0.4 * rate_hz.
    """

    name: str
    rate_hz: float
    gyro_noise_density: float = 0.0
    gyro_bias_instability: float = 0.0
    gyro_bias_correlation_time: float = 1.0
    gyro_bias_random_walk: float = 0.0
    gyro_turn_on_bias: float = 0.0
    accel_noise_density: float = 0.0
    accel_bias_instability: float = 0.0
    accel_bias_correlation_time: float = 1.0
    accel_bias_random_walk: float = 0.0
    accel_turn_on_bias: float = 0.0
    gyro_scale_factor: float = 0.0
    accel_scale_factor: float = 0.0
    gyro_misalignment: float = 0.0
    accel_misalignment: float = 0.0
    gyro_range: float = math.inf
    accel_range: float = math.inf
    gyro_resolution: float = 0.0
    accel_resolution: float = 0.0
    timestamp_jitter: float = 0.0
    anti_alias_cutoff_hz: float | None = None

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in ("name", "anti_alias_cutoff_hz"):
                continue
            if not isinstance(value, (int, float)) or math.isnan(value) or value < 0:
                raise ConfigError(f"ImuSpec {self.name!r}: field '{f.name}' must be a non-negative number, got {value!r}")
        for f in ("rate_hz", "gyro_bias_correlation_time", "accel_bias_correlation_time", "gyro_range", "accel_range"):
            if not getattr(self, f) > 0:
                raise ConfigError(f"ImuSpec {self.name!r}: field '{f}' must be positive, got {getattr(self, f)!r}")
        if not math.isfinite(self.rate_hz):
            raise ConfigError(f"ImuSpec {self.name!r}: field 'rate_hz' must be finite")
        if not 0 < self.cutoff_hz < 0.5 * self.rate_hz:
            raise ConfigError(
                f"ImuSpec {self.name!r}: field 'anti_alias_cutoff_hz' must lie in (0, {0.5 * self.rate_hz}) Hz "
                f"(below the output Nyquist), got {self.anti_alias_cutoff_hz!r}"
            )

    @property
    def cutoff_hz(self) -> float:
        return DEFAULT_CUTOFF_FRACTION * self.rate_hz if self.anti_alias_cutoff_hz is None else float(self.anti_alias_cutoff_hz)

    def sensor(self, kind: str) -> _SensorSpec:
        """The gyro or accel half of the spec, under neutral names."""
        return _SensorSpec(*(getattr(self, f"{kind}_{f.name}") for f in dataclasses.fields(_SensorSpec)))


@dataclass(frozen=True)
class _SensorSpec:
    noise_density: float
    bias_instability: float
    bias_correlation_time: float
    bias_random_walk: float
    turn_on_bias: float
    scale_factor: float
    misalignment: float
    range: float
    resolution: float


@cache
def gm_bank_level(terms: int = GM_TERMS, ratio: float = GM_RATIO) -> float:
    """Flat Allan-deviation level of the unit-variance Gauss-Markov bank (RMS over its band)."""
    longest = 1.0
    band = np.logspace(np.log10(1.8926 * longest / ratio ** (terms - 1)), np.log10(1.8926 * longest), 200)
    avar = sum(gauss_markov_adev(band, 1.0, longest / ratio**j) ** 2 for j in range(terms))
    return float(np.sqrt(np.mean(avar)))


def gm_sigma(bias_instability: float) -> float:
    """Stationary sigma of each bank term that puts the Allan floor at 0.664 B."""
    return BIAS_INSTABILITY_FACTOR * bias_instability / gm_bank_level()


def _bits(range_: float, bits: int) -> float:
    """Quantisation step of a signed ``bits``-bit converter spanning +-range."""
    return 2.0 * range_ / 2**bits


# ---- presets (datasheet-like figures; sources in words in docs/imu_presets.md) -------------

_TACTICAL_GYRO_RANGE = 400 * DEG
_TACTICAL_ACCEL_RANGE = 20 * G_UNIT
_MEMS_GYRO_RANGE = 2000 * DEG
_MEMS_ACCEL_RANGE = 24 * G_UNIT
_PHONE_GYRO_RANGE = 2000 * DEG
_PHONE_ACCEL_RANGE = 8 * G_UNIT

PRESETS: dict[str, ImuSpec] = {
    "ideal": ImuSpec(name="ideal", rate_hz=200.0),
    "tactical": ImuSpec(
        name="tactical",
        rate_hz=100.0,  # CPT7 IMU topic in GrandTour
        gyro_noise_density=0.04 * DEG / 60.0,  # ARW 0.04 deg/sqrt(h)
        gyro_bias_instability=0.25 * DEG / HOUR,
        gyro_bias_correlation_time=12_500.0,
        gyro_bias_random_walk=0.06 * DEG / HOUR / 60.0,  # 0.06 deg/h/sqrt(h)
        gyro_turn_on_bias=7.0 * DEG / HOUR,
        accel_noise_density=0.06 / 60.0,  # VRW 0.06 m/s/sqrt(h)
        accel_bias_instability=25.0 * MICRO_G,
        accel_bias_correlation_time=2_300.0,
        accel_bias_random_walk=2.3e-6,
        accel_turn_on_bias=1.0 * MILLI_G,
        gyro_scale_factor=300e-6,
        accel_scale_factor=300e-6,
        gyro_misalignment=0.1e-3,
        accel_misalignment=0.1e-3,
        gyro_range=_TACTICAL_GYRO_RANGE,
        accel_range=_TACTICAL_ACCEL_RANGE,
        gyro_resolution=_bits(_TACTICAL_GYRO_RANGE, 24),
        accel_resolution=_bits(_TACTICAL_ACCEL_RANGE, 24),
        timestamp_jitter=1e-6,
    ),
    "mems": ImuSpec(
        name="mems",
        rate_hz=200.0,
        gyro_noise_density=0.014 * DEG,  # deg/s/sqrt(Hz)
        gyro_bias_instability=5.0 * DEG / HOUR,
        gyro_bias_correlation_time=14_000.0,
        gyro_bias_random_walk=9.2e-8,
        gyro_turn_on_bias=0.3 * DEG,  # zero-rate offset +-1 deg/s max
        accel_noise_density=175.0 * MICRO_G,
        accel_bias_instability=40.0 * MICRO_G,
        accel_bias_correlation_time=2_600.0,
        accel_bias_random_walk=3.4e-6,
        accel_turn_on_bias=7.0 * MILLI_G,  # zero-g offset +-20 mg max
        gyro_scale_factor=3e-3,
        accel_scale_factor=5e-3,
        gyro_misalignment=2e-3,
        accel_misalignment=2e-3,
        gyro_range=_MEMS_GYRO_RANGE,
        accel_range=_MEMS_ACCEL_RANGE,
        gyro_resolution=_bits(_MEMS_GYRO_RANGE, 16),
        accel_resolution=_bits(_MEMS_ACCEL_RANGE, 16),
        timestamp_jitter=20e-6,
    ),
    "phone": ImuSpec(
        name="phone",
        rate_hz=100.0,
        gyro_noise_density=0.01 * DEG,
        gyro_bias_instability=10.0 * DEG / HOUR,
        gyro_bias_correlation_time=1_800.0,
        gyro_bias_random_walk=5.2e-7,
        gyro_turn_on_bias=0.5 * DEG,
        accel_noise_density=150.0 * MICRO_G,
        accel_bias_instability=60.0 * MICRO_G,
        accel_bias_correlation_time=850.0,
        accel_bias_random_walk=9.0e-6,
        accel_turn_on_bias=10.0 * MILLI_G,
        gyro_scale_factor=5e-3,
        accel_scale_factor=1e-2,
        gyro_misalignment=5e-3,
        accel_misalignment=5e-3,
        gyro_range=_PHONE_GYRO_RANGE,
        accel_range=_PHONE_ACCEL_RANGE,  # iPhone 5: +-8 g
        gyro_resolution=_bits(_PHONE_GYRO_RANGE, 16),
        accel_resolution=_bits(_PHONE_ACCEL_RANGE, 16),
        timestamp_jitter=100e-6,  # Tyrex iPhone 5: std of successive steps 0.05-0.3 ms
    ),
}
PRESETS["phone_2g"] = dataclasses.replace(
    PRESETS["phone"],
    name="phone_2g",
    rate_hz=200.0,  # Nexus 5 in Tyrex: native ~200 Hz
    accel_range=2 * G_UNIT,  # Nexus 5 clips at +-2 g per axis
    accel_resolution=_bits(2 * G_UNIT, 16),
    timestamp_jitter=20e-6,
)
PRESETS["phone_2g_100hz"] = dataclasses.replace(
    PRESETS["phone"],
    name="phone_2g_100hz",
    accel_range=2 * G_UNIT,  # early iPhones run their LIS331-class accelerometer in its +-2 g mode
    accel_resolution=_bits(2 * G_UNIT, 16),
)
PRESETS["phone_8g_200hz"] = dataclasses.replace(
    PRESETS["phone"],
    name="phone_8g_200hz",
    rate_hz=200.0,  # Android phones logged at 200 Hz (RoNIN's collection)
    gyro_noise_density=0.007 * DEG,  # BMI160 / LSM6DS3 class
    accel_noise_density=120.0 * MICRO_G,
    timestamp_jitter=50e-6,
)
ALIASES = {"hg4930": "tactical", "cpt7": "tactical", "bmi088": "mems", "iphone": "phone", "iphone5": "phone",
           "nexus5": "phone_2g", "iphone4s": "phone_2g_100hz", "android": "phone_8g_200hz"}
for _alias, _target in ALIASES.items():
    PRESETS[_alias] = PRESETS[_target]


ERROR_FREE_PREFIX = "error_free:"
"""``get_preset("error_free:mems")``: that preset's rate and anti-alias filter without any error."""


def error_free(spec: ImuSpec) -> ImuSpec:
    """``spec`` with every error term removed but its rate and anti-alias filter kept: the same
    sampled motion an ideal sensor of that kind would report (the oracle ladder's bottom rung)."""
    return ImuSpec(name=f"{ERROR_FREE_PREFIX}{spec.name}", rate_hz=spec.rate_hz, anti_alias_cutoff_hz=spec.cutoff_hz)


def get_preset(name: str) -> ImuSpec:
    """The preset called ``name`` (case-insensitive), ``error_free:NAME`` (:func:`error_free`
    of it), or an ImuSpec read from a TOML file's [imu] table."""
    if str(name).lower().startswith(ERROR_FREE_PREFIX):
        return error_free(get_preset(str(name)[len(ERROR_FREE_PREFIX):]))
    if str(name).endswith(".toml"):
        from ..config import load_toml

        return load_toml(ImuSpec, Path(name), "imu")
    key = str(name).lower()
    if key not in PRESETS:
        raise ConfigError(f"IMU preset {name!r} unknown; known presets: {', '.join(sorted(PRESETS))} (or a .toml file with an [imu] table; the simulators also take the phone fleet 'phones')")
    return PRESETS[key]


# ---- the model ------------------------------------------------------------------------------

@dataclass
class ImuReading:
    """What the sensor reports, with the error realisation that produced it.

    Attributes:
        t: (M,) reported timestamps (true instants + jitter), s.
        gyro: (M, 3) rad/s, sensor frame.
        accel: (M, 3) m/s^2, specific force.
        index: (M,) int, index into the physics-rate input of each sample's true instant.
        truth: ``t_true`` (M,), ``gyro_ideal``/``accel_ideal`` (M, 3) filtered decimated inputs,
            ``gyro_bias``/``accel_bias`` (M, 3) total additive bias, ``gyro_turn_on``/``accel_turn_on``
            (3,), ``gyro_matrix``/``accel_matrix`` (3, 3) scale-and-misalignment matrices.
    """

    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    index: np.ndarray
    truth: dict = field(default_factory=dict)


class _SensorErrors:
    """Error state of one triad (gyro or accel): constants drawn once, bias processes carried on."""

    def __init__(self, spec: _SensorSpec, rng: np.random.Generator):
        self.spec = spec
        self.turn_on = spec.turn_on_bias * rng.standard_normal(3)
        scale = spec.scale_factor * rng.standard_normal(3)
        coupling = spec.misalignment * rng.standard_normal((3, 3))
        np.fill_diagonal(coupling, 0.0)
        self.matrix = (np.eye(3) + np.diag(scale)) @ (np.eye(3) + coupling)
        self.sigma_gm = gm_sigma(spec.bias_instability)
        self.gm_times = spec.bias_correlation_time / GM_RATIO ** np.arange(GM_TERMS)
        self.gm_state = self.sigma_gm * rng.standard_normal((GM_TERMS, 3))  # stationary start
        self.walk_state = np.zeros(3)

    def bias_and_noise(self, m: int, rate_hz: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(bias (m,3), white noise (m,3)) for the next ``m`` samples at ``rate_hz``; advances the state."""
        s, dt = self.spec, 1.0 / rate_hz
        noise = s.noise_density * math.sqrt(rate_hz) * rng.standard_normal((m, 3)) if s.noise_density > 0 else np.zeros((m, 3))
        bias = np.broadcast_to(self.turn_on, (m, 3)).copy()
        if self.sigma_gm > 0:
            for j, tau in enumerate(self.gm_times):
                phi = math.exp(-dt / tau)
                drive = self.sigma_gm * math.sqrt(1.0 - phi * phi) * rng.standard_normal((m, 3))
                # g_k = phi g_{k-1} + drive_k, starting from the carried state
                g, _ = signal.lfilter([1.0], [1.0, -phi], drive, axis=0, zi=(phi * self.gm_state[j])[None, :])
                bias += g
                self.gm_state[j] = g[-1]
        if s.bias_random_walk > 0:
            steps = s.bias_random_walk * math.sqrt(dt) * rng.standard_normal((m, 3))
            walk = self.walk_state + np.cumsum(steps, axis=0) - steps  # c_0 is the carried state
            bias += walk
            self.walk_state = walk[-1] + steps[-1]
        return bias, noise

    def apply(self, ideal: np.ndarray, bias: np.ndarray, noise: np.ndarray) -> np.ndarray:
        out = ideal @ self.matrix.T + bias + noise
        if math.isfinite(self.spec.range):
            np.clip(out, -self.spec.range, self.spec.range, out=out)
        if self.spec.resolution > 0:
            out = np.round(out / self.spec.resolution) * self.spec.resolution
        return out


class ImuModel:
    """One physical IMU: constant errors drawn at construction, :meth:`measure` for its output."""

    def __init__(self, spec: ImuSpec, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng
        self.gyro = _SensorErrors(spec.sensor("gyro"), rng)
        self.accel = _SensorErrors(spec.sensor("accel"), rng)

    def errors(self, m: int, rate_hz: float | None = None) -> dict[str, np.ndarray]:
        """Bias and white noise of both triads for ``m`` output samples (the path :meth:`measure` takes).

        ``rate_hz`` defaults to the spec's rate; another rate samples the same continuous-time
        processes on a coarser or finer grid (long static records for Allan analysis).
        """
        rate = self.spec.rate_hz if rate_hz is None else float(rate_hz)
        gb, gn = self.gyro.bias_and_noise(m, rate, self.rng)
        ab, an = self.accel.bias_and_noise(m, rate, self.rng)
        return {"gyro_bias": gb, "gyro_noise": gn, "accel_bias": ab, "accel_noise": an}

    def measure(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> ImuReading:
        """The sensor's output for IDEAL physics-rate signals ``t`` (N,), ``gyro``, ``accel`` (N, 3).

        ``t`` must be uniform at an integer multiple of ``spec.rate_hz`` (1000 -> 200 or 100,
        400 -> 200 or 100, ...); anything else raises SimulationError. See the module
        docstring for the filter, the decimation and the error equations.
        """
        t, gyro, accel = _check_inputs(t, gyro, accel)
        phys_rate, q = _decimation_ratio(t, self.spec.rate_hz)
        cutoff = self.spec.cutoff_hz
        if cutoff >= 0.5 * phys_rate:
            raise SimulationError(f"ImuModel.measure: field 't': physics rate {phys_rate:.6g} Hz cannot carry the {cutoff:.6g} Hz anti-alias cutoff of IMU {self.spec.name!r}")
        index = np.arange(0, t.shape[0], q, dtype=np.int64)
        gyro_i = _antialias(gyro, cutoff, phys_rate)[index]
        accel_i = _antialias(accel, cutoff, phys_rate)[index]
        m = index.shape[0]
        err = self.errors(m)
        gyro_out = self.gyro.apply(gyro_i, err["gyro_bias"], err["gyro_noise"])
        accel_out = self.accel.apply(accel_i, err["accel_bias"], err["accel_noise"])
        t_true = t[index]
        t_out = t_true.copy()
        if self.spec.timestamp_jitter > 0:
            limit = JITTER_CLIP / self.spec.rate_hz
            t_out = t_out + np.clip(self.spec.timestamp_jitter * self.rng.standard_normal(m), -limit, limit)
        truth = {
            "t_true": t_true,
            "gyro_ideal": gyro_i,
            "accel_ideal": accel_i,
            "gyro_bias": err["gyro_bias"],
            "accel_bias": err["accel_bias"],
            "gyro_turn_on": self.gyro.turn_on.copy(),
            "accel_turn_on": self.accel.turn_on.copy(),
            "gyro_matrix": self.gyro.matrix.copy(),
            "accel_matrix": self.accel.matrix.copy(),
        }
        return ImuReading(t=t_out, gyro=gyro_out, accel=accel_out, index=index, truth=truth)


def _check_inputs(t, gyro, accel):
    t = np.asarray(t, dtype=np.float64)
    gyro = np.asarray(gyro, dtype=np.float64)
    accel = np.asarray(accel, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        raise SimulationError(f"ImuModel.measure: field 't': expected (N,) with N >= 2, got shape {t.shape}")
    for name, x in (("gyro", gyro), ("accel", accel)):
        if x.shape != (t.shape[0], 3):
            raise SimulationError(f"ImuModel.measure: field '{name}': expected shape ({t.shape[0]}, 3), got {x.shape}")
        if not np.isfinite(x).all():
            raise SimulationError(f"ImuModel.measure: field '{name}': non-finite value at sample {int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])}")
    if not np.isfinite(t).all():
        raise SimulationError("ImuModel.measure: field 't': non-finite timestamp")
    return t, gyro, accel


def _decimation_ratio(t: np.ndarray, rate_hz: float) -> tuple[float, int]:
    """(physics rate, integer decimation factor), or SimulationError when ``t`` does not allow one."""
    dt = np.diff(t)
    step = float(np.mean(dt))
    if step <= 0 or np.max(np.abs(dt - step)) > RATE_TOLERANCE * step + 1e-12:
        raise SimulationError("ImuModel.measure: field 't': physics timestamps must be uniform and increasing")
    phys_rate = 1.0 / step
    ratio = phys_rate / rate_hz
    q = round(ratio)
    if q < 1 or abs(ratio - q) > RATE_TOLERANCE * ratio:
        raise SimulationError(
            f"ImuModel.measure: field 't': physics rate {phys_rate:.6g} Hz is not an integer multiple of the IMU rate {rate_hz:.6g} Hz"
        )
    return phys_rate, q


@lru_cache(maxsize=64)
def _butter(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    return signal.butter(ANTI_ALIAS_ORDER, cutoff_hz, btype="low", fs=rate_hz, output="sos")


def _antialias(x: np.ndarray, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """Zero-phase low-pass of ``x`` (N, 3) along time.

    The record is extended at both ends by odd symmetry about its end samples (the scipy
    default, over ``EDGE_PAD_PERIODS`` cutoff periods): exact for smooth motion (a ramp or a
    slow sine comes through to 1e-6) but it pins each end sample to its raw value, so
    vibration above the cutoff leaks into the first and last ~50 ms (10 output samples at
    200 Hz, decaying from full amplitude). Simulators start and end at rest or in smooth
    motion, where this does not matter; a caller with a vibrating start should simulate a
    little longer and drop the ends. Filters the deviation from the first sample so that a
    constant input comes out bit-exact (a linear filter gives the same result).
    """
    sos = _butter(cutoff_hz, rate_hz)
    x0 = x[:1]
    pad = min(x.shape[0] - 1, math.ceil(EDGE_PAD_PERIODS * rate_hz / cutoff_hz))
    return x0 + signal.sosfiltfilt(sos, x - x0, axis=0, padlen=pad)


# ---- documentation ------------------------------------------------------------------------

_TABLE_ROWS = (
    # (label, attribute, factor from SI, format)
    ("output rate (Hz)", "rate_hz", 1.0, "{:.0f}"),
    ("anti-alias cutoff (Hz)", "cutoff_hz", 1.0, "{:.0f}"),
    ("gyro noise density (deg/s/sqrt(Hz))", "gyro_noise_density", 1 / DEG, "{:.4g}"),
    ("gyro angle random walk (deg/sqrt(h))", "gyro_noise_density", 60 / DEG, "{:.3g}"),
    ("gyro bias instability (deg/h)", "gyro_bias_instability", HOUR / DEG, "{:.3g}"),
    ("gyro bias correlation time (s)", "gyro_bias_correlation_time", 1.0, "{:.0f}"),
    ("gyro rate random walk (deg/h/sqrt(h))", "gyro_bias_random_walk", HOUR * 60 / DEG, "{:.3g}"),
    ("gyro turn-on bias 1-sigma (deg/s)", "gyro_turn_on_bias", 1 / DEG, "{:.3g}"),
    ("accel noise density (micro-g/sqrt(Hz))", "accel_noise_density", 1 / MICRO_G, "{:.4g}"),
    ("accel bias instability (micro-g)", "accel_bias_instability", 1 / MICRO_G, "{:.3g}"),
    ("accel bias correlation time (s)", "accel_bias_correlation_time", 1.0, "{:.0f}"),
    ("accel bias random walk (micro-g/sqrt(s))", "accel_bias_random_walk", 1 / MICRO_G, "{:.3g}"),
    ("accel turn-on bias 1-sigma (mg)", "accel_turn_on_bias", 1 / MILLI_G, "{:.3g}"),
    ("gyro scale factor 1-sigma (ppm)", "gyro_scale_factor", 1e6, "{:.0f}"),
    ("accel scale factor 1-sigma (ppm)", "accel_scale_factor", 1e6, "{:.0f}"),
    ("gyro misalignment 1-sigma (mrad)", "gyro_misalignment", 1e3, "{:.3g}"),
    ("accel misalignment 1-sigma (mrad)", "accel_misalignment", 1e3, "{:.3g}"),
    ("gyro range (+- deg/s)", "gyro_range", 1 / DEG, "{:.0f}"),
    ("accel range (+- g)", "accel_range", 1 / G_UNIT, "{:.0f}"),
    ("gyro resolution (deg/s)", "gyro_resolution", 1 / DEG, "{:.3g}"),
    ("accel resolution (mg)", "accel_resolution", 1 / MILLI_G, "{:.3g}"),
    ("timestamp jitter 1-sigma (ms)", "timestamp_jitter", 1e3, "{:.3g}"),
)

TABLE_PRESETS = ("ideal", "tactical", "mems", "phone", "phone_2g", "phone_2g_100hz", "phone_8g_200hz")


def imu_table_markdown() -> str:
    """The one table of the presets (rows: parameters in datasheet units; columns: presets)."""
    aliases = {p: [a for a, target in ALIASES.items() if target == p] for p in TABLE_PRESETS}
    header = [f"`{p}`" + (f" ({', '.join(aliases[p])})" if aliases[p] else "") for p in TABLE_PRESETS]
    lines = ["| parameter | " + " | ".join(header) + " |", "|---" * (len(TABLE_PRESETS) + 1) + "|"]
    for label, attr, factor, fmt in _TABLE_ROWS:
        cells = []
        for p in TABLE_PRESETS:
            value = getattr(PRESETS[p], attr) * factor
            if math.isinf(value):
                cells.append("none")
            elif attr.endswith("correlation_time") and getattr(PRESETS[p], attr.replace("correlation_time", "instability")) == 0:
                cells.append("-")
            elif value == 0 and attr not in ("rate_hz",):
                cells.append("0")
            else:
                cells.append(fmt.format(value))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
