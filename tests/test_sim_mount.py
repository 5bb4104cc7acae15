"""The compliant IMU mount: its transmissibility against the closed form, streaming, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from xionet_sim.errors import ConfigError
from xionet_sim.sim.mount import MountVibration, transmissibility

RATE = 1000.0


def closed_form(f: np.ndarray, f0: float, zeta: float) -> np.ndarray:
    """|H(j 2 pi f)| of the base-excited oscillator (absolute transmissibility)."""
    r = f / f0
    return np.sqrt(1 + (2 * zeta * r) ** 2) / np.sqrt((1 - r ** 2) ** 2 + (2 * zeta * r) ** 2)


@pytest.mark.parametrize("f0,zeta", [(40.0, 0.5), (30.0, 0.35), (50.0, 0.65)])
def test_transmissibility_matches_the_closed_form(f0, zeta):
    b, a = transmissibility(f0, zeta, RATE)
    f = np.array([0.0, 1.0, 4.0, 0.5 * f0, f0, 2 * f0, 5 * f0])
    _, h = signal.freqz(b, a, worN=f, fs=RATE)
    # unit gain at DC (the integrals odometry takes are kept), the peak at the mode, 1/f beyond;
    # the bilinear transform is exact at DC and at the pre-warped mode, close up to twice the
    # mode and lower than the closed form towards Nyquist (frequency warping)
    np.testing.assert_allclose(abs(h[0]), 1.0, atol=1e-9)
    assert abs(h[4]) == pytest.approx(np.sqrt(1 + 4 * zeta ** 2) / (2 * zeta), rel=1e-6)
    np.testing.assert_allclose(np.abs(h[:6]), closed_form(f[:6], f0, zeta), rtol=0.05)
    assert abs(h[-1]) < 0.35


def test_chunks_give_the_whole_signal_and_rest_starts_without_transient():
    rng = np.random.default_rng(0)
    gyro = rng.normal(0, 1, (3000, 3))
    accel = rng.normal(0, 1, (3000, 3)) + [0, 0, 9.81]
    whole = MountVibration(40.0, 0.5, RATE).apply(gyro, accel)
    streamed = MountVibration(40.0, 0.5, RATE)
    parts = [streamed.apply(gyro[i:i + 7], accel[i:i + 7]) for i in range(0, 3000, 7)]
    np.testing.assert_allclose(np.concatenate([p[0] for p in parts]), whole[0], atol=1e-12)
    np.testing.assert_allclose(np.concatenate([p[1] for p in parts]), whole[1], atol=1e-12)
    # a constant signal (a robot standing) passes unchanged from the first sample
    still_g, still_a = MountVibration(40.0, 0.5, RATE).apply(np.full((500, 3), 0.01), np.tile([0.1, 0, 9.81], (500, 1)))
    np.testing.assert_allclose(still_a, np.tile([0.1, 0, 9.81], (500, 1)), atol=1e-9)
    np.testing.assert_allclose(still_g, 0.01, atol=1e-12)


def test_an_impact_rings_at_the_mode_and_keeps_the_velocity_change():
    """A 2 ms vertical impact: the board rings near its mode and decays, and the velocity change
    (the integral of the specific force) is that of the trunk."""
    accel = np.zeros((2000, 3))
    accel[100:102, 2] = 200.0
    _, out = MountVibration(40.0, 0.3, RATE).apply(np.zeros_like(accel), accel)
    assert out[:, 2].sum() / RATE == pytest.approx(accel[:, 2].sum() / RATE, rel=1e-3)
    f, p = signal.periodogram(out[100:600, 2], fs=RATE)
    assert 30.0 < f[np.argmax(p[1:]) + 1] < 50.0
    assert np.abs(out[1500:, 2]).max() < 1e-3 * np.abs(out[:, 2]).max()


@pytest.mark.parametrize("f0,zeta,rate", [(0.0, 0.5, RATE), (40.0, 0.0, RATE), (600.0, 0.5, RATE)])
def test_bad_mount_parameters_are_refused(f0, zeta, rate):
    with pytest.raises(ConfigError, match="resonance_hz"):
        MountVibration(f0, zeta, rate)
