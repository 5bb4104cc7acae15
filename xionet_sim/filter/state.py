"""The filter's mutable state as four arrays, and the row layout of each.

Why four arrays rather than a dozen: the compiled kernels (:mod:`.kernels`) are called once per
10-sample block, and numba types and unboxes every array argument on every call (a few tenths
of a microsecond each), so the state travels as one plain tuple ``(nominal, P, clones,
counters)`` that the kernels unpack at the top, and :class:`~.ekf.CloningEkf` hands out named
views of the same memory (``ekf.R`` is ``nominal[R]``). Plain tuples, not ``NamedTuple``:
numba dispatches a named tuple about twice as slowly. numpy-only (no numba here), so both
paths and the kernels share the layout.
"""

from __future__ import annotations

import numpy as np

R, V, P, BG, BA, V_PRIOR, P_PRIOR = slice(0, 3), 3, 4, 5, 6, 7, 8
"""Rows of ``nominal`` (9, 3): attitude (3 rows), velocity, position, gyro and accel biases, and
the propagated (pre-update) velocity and position of the last block end (first estimates)."""
NOMINAL_ROWS = 9

CLONE_R, CLONE_P, CLONE_R_FE, CLONE_P_FE = slice(0, 3), 3, slice(4, 7), 7
"""Rows of one clone slot in ``clones`` (k, 8, 3): attitude, position, and their first
estimates (the values when cloned)."""
CLONE_ROWS = 8

N_ACCEPTED, N_GATED, N_INVALID, N_FORCED, GATED_RUN = range(5)
"""Slots of ``counters`` (int64): the ``FilterStats`` outcome counts, then the current run of
consecutive gated updates (``EkfConfig.max_gated_in_a_row``)."""
N_COUNTERS = 5


def new_state(R0, v0, p0, b_g, b_a, n_clones: int, dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(nominal, P, clones, counters)`` at the initial nominal state: empty clone slots
    (identity attitude, zero position), zero covariance and counts."""
    nominal = np.zeros((NOMINAL_ROWS, 3))
    nominal[R] = R0
    nominal[V], nominal[P], nominal[BG], nominal[BA] = v0, p0, b_g, b_a
    nominal[V_PRIOR], nominal[P_PRIOR] = v0, p0
    clones = np.zeros((n_clones, CLONE_ROWS, 3))
    clones[:, CLONE_R] = clones[:, CLONE_R_FE] = np.eye(3)
    return nominal, np.zeros((dim, dim)), clones, np.zeros(N_COUNTERS, dtype=np.int64)

SIGMA_INDEX = np.r_[0:3, 6:15]
"""Error-state indices whose variances the filter reports: attitude, position, gyro and accel
biases (what ``FilterResult.sigma_*`` hold)."""
