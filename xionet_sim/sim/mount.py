"""The compliant mount between a robot's trunk and its IMU board: the frame vibration a trunk IMU sees.

A MuJoCo trunk is rigid, so its IMU site sees the foot impacts only as the whole body's
response. A real IMU sits on a board held by standoffs, screws or foam, whose first mode (a few
tens of Hz, well damped) lifts the impacts' spectrum near it: issue 15's real Go1 trot holds 23 %
of the variance of |accel| between 20 and 50 Hz. The board is modelled as a base-excited
second-order system with one mode for its translation and rotation alike, applied to the ideal
trunk-site signals at the physics rate, before the IMU's own anti-alias filter and decimation.
Its absolute transmissibility

    H(s) = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2),   w = 2 pi f

has gain 1 at DC, about ``sqrt(1 + 4 zeta^2) / (2 zeta)`` at ``f`` and falls as ``1/f`` beyond:
the integrals that odometry takes keep the ground truth of the trunk site to within the board's
deflection (milliradians, fractions of a millimetre at these frequencies).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from ..errors import ConfigError

RESONANCE_HZ_RANGE = (30.0, 50.0)
"""First mode of the IMU board on its mount, Hz, uniform (domain randomisation)."""
DAMPING_RANGE = (0.35, 0.65)
"""Its damping ratio, uniform: stiff, well-damped mounts (a ratio of 0.1 would put twice the
real 20-50 Hz share into |accel|)."""
NOMINAL_HZ = 40.0
NOMINAL_DAMPING = 0.5


def transmissibility(resonance_hz: float, damping: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (b, a) of ``H(s)`` at ``rate_hz`` (bilinear transform, pre-warped at the mode)."""
    if not (resonance_hz > 0 and damping > 0 and rate_hz > 2 * resonance_hz):
        raise ConfigError(f"mount: field 'resonance_hz' must be positive and below half the rate "
                          f"({rate_hz} Hz), 'damping' positive; got {resonance_hz} Hz, {damping}")
    # pre-warped, so that the discrete filter's mode lies at resonance_hz
    w = 2.0 * rate_hz * np.tan(np.pi * resonance_hz / rate_hz)
    return signal.bilinear([2.0 * damping * w, w * w], [1.0, 2.0 * damping * w, w * w], fs=rate_hz)


class MountVibration:
    """The mount's filter with its state, so that a stream of chunks (the Gymnasium environment)
    and one whole episode (the generator) give the same signal. The first sample seen sets the
    state to rest at that value (no start-up transient)."""

    def __init__(self, resonance_hz: float, damping: float, rate_hz: float):
        self.resonance_hz, self.damping, self.rate_hz = float(resonance_hz), float(damping), float(rate_hz)
        self.b, self.a = transmissibility(self.resonance_hz, self.damping, self.rate_hz)
        self._zi = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter ``x`` (n, channels) along time; returns a new array."""
        x = np.asarray(x, dtype=float)
        if len(x) == 0:
            return x.copy()
        if self._zi is None:
            self._zi = signal.lfilter_zi(self.b, self.a)[:, None] * x[0][None, :]
        y, self._zi = signal.lfilter(self.b, self.a, x, axis=0, zi=self._zi)
        return y

    def apply(self, gyro: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The board's angular rate and specific force for the trunk site's ``gyro`` and ``accel``
        (n, 3) each: one mode for both, so one filter over the six channels."""
        y = self(np.concatenate([gyro, accel], axis=1))
        return y[:, :3], y[:, 3:]
