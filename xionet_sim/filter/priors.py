"""EKF settings that follow the sensor: priors and bias walks from an IMU's datasheet.

TLIO's defaults (``EkfConfig``) are for its own factory-calibrated IMU: a gyro-bias prior of
1e-4 rad/s fights a phone whose turn-on bias is ~9e-3 rad/s, and the filter then gates or
mis-explains every honest measurement (issue 12: 1199 of 2380 ground-truth updates rejected).
:func:`config_for_imu` takes the figures of an :class:`~xionet_sim.sim.imu.ImuSpec` (or any
object with the same attribute names; this module does not import the simulator):

* initial bias sigmas: turn-on bias and bias instability, root-sum-square; for the
  accelerometer also the scale-factor error on gravity (``accel_scale_factor * g``), which on a
  slowly turning device reads as a bias. The gyro's is capped at :data:`GYRO_BIAS_PRIOR_CAP`:
  the bias about the vertical is unobservable (the displacement measurement is yaw-invariant),
  so the yaw sigma grows as that prior times the elapsed time, and past ~8-10 degrees the
  update's linearisation in yaw fails (below);
* bias random walks: the datasheet's rate random walk plus the Gauss-Markov instability's
  equivalent walk ``B sqrt(2 / tau)``, floored at TLIO's values;
* the accelerometer's range, so that the filter knows a clipped sample when it sees one
  (``EkfConfig.accel_range``: a phone clipping at +-2 g while running);
* white noise: the datasheet density at the filter's rate (``N^2 * rate``), floored at TLIO's
  per-sample variances. The floor is deliberate: the state has no scale-factor,
  misalignment, clipping or lever-arm terms, and a filter told its IMU is cleaner than that
  becomes overconfident (measured on simulated sequences: densities alone gave 1.5-7x larger
  oracle errors on pedestrians than the floored values).

:data:`DEVICE_PRESETS` maps the devices of real datasets onto the presets whose figures they
share (documented in ``sim/imu.py``); :func:`static_start_gyro_bias` initialises the gyro bias
when a recording starts still.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .ekf import EkfConfig

TLIO = EkfConfig()
"""TLIO's defaults: the floors of the derived noise terms."""

GYRO_BIAS_PRIOR_CAP = 1e-3
"""Largest initial gyro-bias sigma the filter is given (rad/s). Measured with
``benchmarks/bench_oracle_budget.py`` (rung a0: the filter on an error-free copy of the IMU, 1 cm
true displacements, 4 seeds x 120 s): with the mems preset's own 5.2e-3 a Go2 sequence that
turns in place reached a yaw sigma of 8.5 deg at 45 s, the updates then moved position by
metres and with the gate off the filter diverged (1e13 m/s); ATE go2 0.84 m (max 2.13),
pedestrian 1.80 m (max 4.21). Capped at 2e-3: go2 0.51 m (max 1.80); at 1e-3: 0.09 m (max
0.23) and 0.26 m (max 0.77), and with the full sensor errors 0.70 vs 0.92 m (go2) and 6.4 vs
9.1 m (pedestrian); at 5e-4: 0.05 / 0.13 m error-free, 0.83 / 6.0 m full. 1e-3 keeps the prior
within 5-9x of the parts' real turn-on sigma (a smaller one makes the reported yaw sigma even
more optimistic). The horizontal components, observable through tilt, still converge from it
in seconds.

The networks' displacements are noisier than the oracle's 1 cm, so the linearisation allows a
wider prior there; checked with the quick suite's models at 1000 steps (3 training seeds, its 8
pedestrian test walks and 8 Tyrex recordings, the cap set through ``[ekf]``): at 3e-3 X-IONet's
pedestrian ATE went 9.98 -> 9.64 m (better on 16 of 24 sequence-seeds, p = 0.08), TLIO's 14.24
-> 13.65 m (p = 0.01), RoNIN-ResNet's 11.69 -> 12.09 m, Tyrex within 0.3 m, Go2 unchanged (its
still start sets the bias), but the oracle failed on 6 of 8 Tyrex recordings (1 at 1e-3); on 16
held-out walks (seeds 101 and 202, seed-0 models) X-IONet went 8.24 -> 7.47 m, better on 10, most
of it one walk. At 8.7e-3 (the preset's own) RoNIN-ResNet's filter became worse than its network
alone and rung a failed on 3 of 8 walks. Too little for a second, network-only cap."""

DEVICE_PRESETS = {
    "nexus5": "phone_2g",  # Tyrex Nexus 5: ~200 Hz, clips at +-2 g
    "iphone5": "phone",  # Tyrex iPhone 5: ~100 Hz, +-8 g
    "iphone4s": "phone_2g_100hz",  # Tyrex iPhone 4S: ~100 Hz, +-2 g
    "iphone": "phone",
    "go2": "mems",  # Unitree Go2 body IMU: consumer 6-axis MEMS (BMI088 class)
    "anymal": "mems",  # ANYmal's own body IMU: industrial MEMS
    "cpt7": "tactical",  # GrandTour's CPT7 (HG4930)
    "hg4930": "tactical",
    "generic": "mems",  # anything else: a consumer MEMS
}
"""Real device -> IMU preset whose error figures the filter assumes for it."""


def config_for_imu(spec, base: EkfConfig | None = None, rate_hz: float = 200.0) -> EkfConfig:
    """``base`` (default TLIO's) with priors, bias walks and noise derived from ``spec``."""
    base = base or EkfConfig()
    g = base.gravity
    bg0 = math.hypot(spec.gyro_turn_on_bias, spec.gyro_bias_instability)
    ba0 = math.sqrt(spec.accel_turn_on_bias ** 2 + spec.accel_bias_instability ** 2 + (spec.accel_scale_factor * g) ** 2)
    bg_rw = math.hypot(spec.gyro_bias_random_walk,
                       spec.gyro_bias_instability * math.sqrt(2.0 / max(spec.gyro_bias_correlation_time, 1e-9)))
    ba_rw = math.hypot(spec.accel_bias_random_walk,
                       spec.accel_bias_instability * math.sqrt(2.0 / max(spec.accel_bias_correlation_time, 1e-9)))
    return dataclasses.replace(
        base,
        init_sigma_gyro_bias=min(max(bg0, TLIO.init_sigma_gyro_bias), GYRO_BIAS_PRIOR_CAP),
        init_sigma_accel_bias=max(ba0, 1e-3),
        gyro_bias_rw=max(bg_rw, TLIO.gyro_bias_rw),
        accel_bias_rw=max(ba_rw, TLIO.accel_bias_rw),
        gyro_noise_var=max(spec.gyro_noise_density ** 2 * rate_hz, TLIO.gyro_noise_var),
        accel_noise_var=max(spec.accel_noise_density ** 2 * rate_hz, TLIO.accel_noise_var),
        accel_range=float(spec.accel_range) if math.isfinite(spec.accel_range) else 0.0,
    )


def static_start_gyro_bias(gyro: np.ndarray, accel: np.ndarray, rate_hz: float = 200.0, seconds: float = 1.0,
                           max_rate: float = 0.05, max_gyro_std: float = 0.005,
                           max_accel_std: float = 0.05) -> tuple[np.ndarray, float] | None:
    """Gyro bias and its sigma from a still start, or None when the first ``seconds`` move.

    Still means |gyro| under ``max_rate`` rad/s (a phone's turn-on bias is ~0.01) and, per
    axis, a gyro std under ``max_gyro_std`` rad/s and an accelerometer std under
    ``max_accel_std`` m/s^2: what sensor noise and a little tremor give (consumer MEMS at
    40-80 Hz bandwidth: ~1-2e-3 rad/s, ~0.015 m/s^2). A slowly moving body passes a
    magnitude test alone -- a Go2 settling after its start turns at ~0.01 rad/s with a 0.016
    std -- and its mean would be locked in as a bias. The sigma is the larger of the standard
    error of the mean and the difference of the two halves' means (a drifting rate is not a
    constant bias), floored at 1e-4 rad/s.
    """
    n = round(seconds * rate_hz)
    if len(gyro) < n or n < 10:
        return None
    w, a = np.asarray(gyro[:n], dtype=float), np.asarray(accel[:n], dtype=float)
    if (np.linalg.norm(w, axis=1).max() > max_rate or w.std(axis=0).max() > max_gyro_std
            or a.std(axis=0).max() > max_accel_std):
        return None
    halves = float(np.abs(w[: n // 2].mean(axis=0) - w[n // 2:].mean(axis=0)).max())
    sigma = max(float(w.std(axis=0).max()) / math.sqrt(n), halves, 1e-4)
    return w.mean(axis=0), sigma
