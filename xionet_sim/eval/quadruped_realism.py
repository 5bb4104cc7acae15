"""How much a simulated legged robot's IMU shakes like a real one: the trunk-IMU figures of a trot.

A trunk IMU on a trotting quadruped sees the gait's bounce (the |accel| peak at twice the gait
frequency, one per diagonal footfall) and, above it, foot impacts and frame vibration. The
figures compared, over pooled recordings resampled to :data:`ANALYSIS_RATE_HZ`:

* |accel| 5th, 50th and 95th percentiles (m/s^2) and |gyro| 50th and 95th (rad/s);
* the dominant frequency of |accel| - mean in :data:`GAIT_BAND_HZ` (the peak of the Welch
  spectra averaged over recordings), Hz;
* the vibration share: the fraction of the variance of |accel| that lies in
  :data:`VIBRATION_BAND_HZ`.

Each simulated figure must lie within :data:`TOLERANCE` of the real one (issue 15: a real Go1
trot has 5.97/9.65/17.35 m/s^2, 0.46/1.46 rad/s, 4.0 Hz and 23 %). This module does maths only;
``commands/realism.py`` reads, simulates and writes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..data.sequence import ImuSequence, resample
from .realism import relative_error, tolerance_checks, tolerance_limits, welch

ANALYSIS_RATE_HZ = 200.0
"""Both sides are resampled to this rate; the vibration band needs at least 100 Hz."""
GAIT_BAND_HZ = (0.5, 15.0)
"""Where the footfall frequency of a walk or trot can be (below the vibration band)."""
VIBRATION_BAND_HZ = (20.0, 50.0)
SPECTRUM_GRID_HZ = np.arange(0.0, ANALYSIS_RATE_HZ / 2, 0.02)
"""Common frequency grid of averaged spectra, Hz (finer than a 10 s Welch segment's 0.1 Hz)."""
ACCEL_PERCENTILES = (5, 50, 95)
GYRO_PERCENTILES = (50, 95)
TOLERANCE = 0.25
FIGURES = ("accel_p5", "accel_p50", "accel_p95", "gyro_p50", "gyro_p95", "dominant_hz", "vibration_share")


@dataclass
class QuadrupedStats:
    """The compared figures of one or more recordings."""

    n_sequences: int
    duration_s: float
    accel_p5: float
    accel_p50: float
    accel_p95: float
    gyro_p50: float
    gyro_p95: float
    dominant_hz: float
    vibration_share: float

    def summary(self) -> dict:
        return asdict(self)


GO1_TROT = QuadrupedStats(n_sequences=1, duration_s=25.0, accel_p5=5.97, accel_p50=9.65, accel_p95=17.35,
                          gyro_p50=0.46, gyro_p95=1.46, dominant_hz=4.0, vibration_share=0.23)
"""A real Unitree Go1 trotting, body IMU, 25 s at 200 Hz (the figures issue 15 reports): the
reference of ``benchmarks/bench_quadruped_realism.py`` where no recording is at hand."""


def vibration_share(f: np.ndarray, p: np.ndarray, band=VIBRATION_BAND_HZ) -> float:
    """Fraction of the variance that a Welch PSD ``p`` over frequencies ``f`` holds inside ``band``."""
    total = float(p[f > 0].sum())
    return float(p[(f >= band[0]) & (f <= band[1])].sum()) / total if total > 0 else 0.0


def dominant_frequency(psd: np.ndarray, band=GAIT_BAND_HZ) -> float:
    """The frequency of the largest ``psd`` (on :data:`SPECTRUM_GRID_HZ`) inside ``band``."""
    m = (SPECTRUM_GRID_HZ >= band[0]) & (SPECTRUM_GRID_HZ <= band[1])
    return float(SPECTRUM_GRID_HZ[m][int(np.argmax(psd[m]))])


def quadruped_stats(seqs: list[ImuSequence]) -> QuadrupedStats:
    """Pooled figures: percentiles over all samples; the dominant frequency of the recordings'
    mean spectrum (one recording that peaks at a harmonic does not move it) and the vibration
    share of each recording, both weighted by length."""
    if not seqs:
        raise ValueError("quadruped_stats: no sequences")
    acc, gyr, spectra, shares = [], [], [], []
    for s in seqs:
        r = resample(s, ANALYSIS_RATE_HZ)
        a, g = np.linalg.norm(r.accel, axis=1), np.linalg.norm(r.gyro, axis=1)
        acc.append(a)
        gyr.append(g)
        f, p = welch(a, ANALYSIS_RATE_HZ)
        spectra.append(np.interp(SPECTRUM_GRID_HZ, f, p))
        shares.append(vibration_share(f, p))
    w = np.array([len(a) for a in acc], dtype=float)
    a_all, g_all = np.concatenate(acc), np.concatenate(gyr)
    ap = np.percentile(a_all, ACCEL_PERCENTILES)
    gp = np.percentile(g_all, GYRO_PERCENTILES)
    return QuadrupedStats(n_sequences=len(seqs), duration_s=float(sum(s.duration for s in seqs)),
                          accel_p5=float(ap[0]), accel_p50=float(ap[1]), accel_p95=float(ap[2]),
                          gyro_p50=float(gp[0]), gyro_p95=float(gp[1]),
                          dominant_hz=dominant_frequency(np.average(spectra, axis=0, weights=w)),
                          vibration_share=float(np.average(shares, weights=w)))


def compare(real: QuadrupedStats, sim: QuadrupedStats) -> dict:
    """Relative error and pass/fail of every figure."""
    rel = {k: relative_error(getattr(sim, k), getattr(real, k)) for k in FIGURES}
    checks = tolerance_checks(rel, TOLERANCE)
    return {"real": real.summary(), "sim": sim.summary(), "relative_error": rel, "checks": checks,
            "passed": all(checks.values())}


def limits() -> dict:
    """The checks of :func:`compare`, in words (written into every report)."""
    return {
        **tolerance_limits(FIGURES, TOLERANCE),
        "analysis": (f"both sides resampled to {ANALYSIS_RATE_HZ:.0f} Hz; dominant |accel| frequency in "
                     f"{GAIT_BAND_HZ[0]}-{GAIT_BAND_HZ[1]} Hz; vibration share: variance of |accel| in "
                     f"{VIBRATION_BAND_HZ[0]:.0f}-{VIBRATION_BAND_HZ[1]:.0f} Hz over its total"),
    }


def format_table(result: dict) -> str:
    units = {"accel_p5": "m/s^2", "accel_p50": "m/s^2", "accel_p95": "m/s^2", "gyro_p50": "rad/s", "gyro_p95": "rad/s",
             "dominant_hz": "Hz", "vibration_share": ""}
    lines = [f"{'figure':<16} {'real':>8} {'sim':>8} {'error':>7}  check", "-" * 50]
    for k in FIGURES:
        ok = result["checks"][f"{k}_within_{int(TOLERANCE * 100)}pct"]
        lines.append(f"{k:<16} {result['real'][k]:8.3f} {result['sim'][k]:8.3f} {100 * result['relative_error'][k]:+6.0f}%"
                     f"  {'pass' if ok else 'FAIL'} {units[k]}")
    lines.append(f"real: {result['real']['n_sequences']} recordings, {result['real']['duration_s']:.0f} s; "
                 f"sim: {result['sim']['n_sequences']} sequences, {result['sim']['duration_s']:.0f} s")
    return "\n".join(lines)
