"""Statistics over test sequences: bootstrap intervals of a mean and paired comparisons.

Maths only (no files, no printing). Every function takes plain per-sequence values.

- :func:`bootstrap_ci`: the percentile bootstrap (Efron & Tibshirani, *An Introduction to the
  Bootstrap*, 1993, ch. 13.3) of the mean over sequences, resampling sequences with
  replacement from a fixed-seed generator, so the same values give the same interval on every
  machine.
- :func:`paired_comparison`: wins and losses of method A against method B on the sequences both
  scored, and the two-sided Wilcoxon signed-rank test (Wilcoxon 1945) of the per-sequence
  differences, as ``scipy.stats.wilcoxon`` computes it (exact distribution for small samples
  without ties or zeros).
"""

from __future__ import annotations

import math

import numpy as np

CONFIDENCE = 0.95
"""Level of the bootstrap intervals."""
BOOTSTRAP_RESAMPLES = 10_000
"""Bootstrap resamples per interval."""
BOOTSTRAP_SEED = 0
"""Seed of the bootstrap generator (every interval uses the same one: same values, same interval)."""
ALPHA = 0.05
"""Significance level of the paired tests that decide a table's bold."""
MIN_PAIRS_FOR_POWER = 6
"""Below this many pairs the two-sided signed-rank test cannot reach p < 0.05 (n = 5: p >= 0.0625)."""


def finite(values) -> np.ndarray:
    """The finite values of ``values`` (None and NaN dropped), as float64."""
    return np.asarray([float(v) for v in values if v is not None and math.isfinite(float(v))], dtype=float)


def bootstrap_ci(values, level: float = CONFIDENCE, resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float] | None:
    """Percentile-bootstrap interval of the mean of ``values``; None with fewer than 2 finite values."""
    v = finite(values)
    if len(v) < 2:
        return None
    rng = np.random.Generator(np.random.PCG64(seed))
    means = v[rng.integers(0, len(v), size=(resamples, len(v)))].mean(axis=1)
    lo, hi = np.percentile(means, [100 * (1 - level) / 2, 100 * (1 + level) / 2])
    return float(lo), float(hi)


def paired_comparison(a: dict[str, float], b: dict[str, float]) -> dict:
    """A against B on the keys (sequences) both scored with a finite value; lower is better.

    Returns ``{pairs, wins, losses, ties, mean_diff, p, low_power}``: ``wins`` counts sequences
    where A is lower, ``mean_diff`` is mean(A - B), ``p`` the two-sided Wilcoxon signed-rank
    p-value (None with no pair, 1.0 when every difference is zero), ``low_power`` is true with
    fewer than :data:`MIN_PAIRS_FOR_POWER` pairs.
    """
    from scipy.stats import wilcoxon

    keys = [k for k in a if k in b and _ok(a[k]) and _ok(b[k])]
    d = np.asarray([float(a[k]) - float(b[k]) for k in keys], dtype=float)
    out = {"pairs": len(d), "wins": int((d < 0).sum()), "losses": int((d > 0).sum()), "ties": int((d == 0).sum()),
           "mean_diff": float(d.mean()) if len(d) else float("nan"), "p": None,
           "low_power": len(d) < MIN_PAIRS_FOR_POWER}
    if len(d) == 0:
        return out
    if not np.any(d != 0):
        out["p"] = 1.0
        return out
    out["p"] = float(wilcoxon(d, alternative="two-sided").pvalue)
    return out


def _ok(v) -> bool:
    return v is not None and math.isfinite(float(v))
