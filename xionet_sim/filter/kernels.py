"""Optional compiled kernels for the EKF hot path (numba); the numpy code in ``ekf`` is the reference.

Why: at 200 Hz the filter runs a 10-sample propagation block, a clone and an update 20 times a
second on 3 x 3 and 15 x 15 matrices, so the numpy path spends its time in the overhead of
~125 small numpy calls per propagation block and ~150 per update, not in arithmetic. These
kernels do the same maths compiled; the runner makes one call per block (the update waiting
from the previous block, propagation, clone, window: :func:`fuse_and_run_block`), so that
the Python left per update is the source's ``measure`` and a few checks. They are used when numba is importable
(``pip install numba``, the ``fast`` extra) and ``XIONET_SIM_NO_NUMBA`` is unset; otherwise
``HAVE_NUMBA`` is False and the filter runs its numpy path. Both paths give the same numbers
up to rounding (tests run both). ``cache=True``: the first run in a fresh checkout compiles
(~20 s) and caches in ``__pycache__``; later processes load the cache (~0.2 s).

Propagation here does not build the per-step 15 x 15 transitions of ``CloningEkf._step_terms``:
it uses their closed-form product over the block (the transitions are identity plus a few
3 x 3 blocks). With ``C_l = sum_{i<l} A_i``, ``f_l = -u_l dt_l`` and ``q_l = -u_l dt_l^2 / 2``
(the first-estimates terms added at ``l = 0``), ``s_l = sum_{i>l} dt_i`` and
``g_l = s_l f_l + q_l``, ``gamma_l = -(s_l dt_l + dt_l^2 / 2)``, the block transition is::

    theta: [I, 0, 0, -C_m, 0]
    v:     [[sum f]x, I, 0, -sum [f_l]x C_l, -sum dt_l R_l]
    p:     [[sum g]x, T I, I, -sum [g_l]x C_l, sum gamma_l R_l]
    b_g, b_a: identity

and the accumulated noise is ``Q = N N^T`` with, per step, the noise inputs carried to the block
end by the suffix of the same sums (the gyro white noise ``sqrt(gyro_noise_var) A_l`` through
``[I; [sum_{i>l} f_i]x; [sum_{i>l} g_i]x]``, the accel white noise as ``dt_l I`` and
``(s_l dt_l + dt_l^2/2) I`` exactly as the numpy template, the bias walks through the bias
columns of the suffix transition). ``test_filter_ekf`` checks the result against per-sample
propagation of the whole covariance.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import HAVE_NUMBA, njit  # noqa: F401 - HAVE_NUMBA re-exported (kernels.HAVE_NUMBA)
from .so3 import SERIES_ANGLE, SMALL_ANGLE
from .state import GATED_RUN, N_ACCEPTED, N_FORCED, N_GATED, N_INVALID, SIGMA_INDEX

(STATUS_ACCEPTED, STATUS_GATED, STATUS_INVALID_INPUT, STATUS_INVALID_COV, STATUS_INVALID_S,
 STATUS_INVALID_RESULT) = range(6)
"""Update kernel outcomes: the numpy path's ``accepted``, ``gated`` and its four ``invalid`` reasons."""

NO_GATE = -1.0
"""``gate`` argument meaning "no chi-square gating"."""

LOG_Z, LOG_COV, LOG_R, LOG_S, LOG_M2, LOG_WIDTH = 0, 3, 12, 15, 24, 25
"""Columns of one row of an update log array: the measured displacement (3), its covariance
(9, row-major), the innovation (3), S (9) and ``r^T S^-1 r`` (1)."""

# Argument groups, plain tuples unpacked at the top of each kernel (see :mod:`.state` for why
# plain): ``state = (nominal, P, clones, counters)`` (:mod:`.state`); ``model = (g, noise, fej,
# scale)`` (``CloningEkf.kernel_model``); ``bufs = (inputs, track, log)`` with ``inputs = (gyro,
# accel, gyro_w, accel_w, dt)`` (held and raw samples, time steps), ``track = (R_all, v_all,
# p_all, bg_all, ba_all, var_rows)`` (the runner's result rows) and ``log = (values, codes)``
# (the update log, ``LOG_*`` columns); ``pending = (row, si, sj, gate, z, cov)`` (a measurement
# waiting to be fused: its log row, clone slots, gate or ``NO_GATE``, displacement, covariance);
# ``block = (k, a, m, slot, record, var_blk, win_i, x, R_yaw)`` (one block of the schedule).


@njit(cache=True, inline="always")
def _abc(theta2, series):
    """``sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3`` as ``so3._coefficients`` chooses them."""
    if series:
        t4 = theta2 * theta2
        return (1.0 - theta2 / 6.0 + t4 / 120.0, 0.5 - theta2 / 24.0 + t4 / 720.0,
                1.0 / 6.0 - theta2 / 120.0 + t4 / 5040.0)
    theta = math.sqrt(theta2)
    if theta < SMALL_ANGLE:
        return 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0
    s = math.sin(theta)
    return s / theta, (1.0 - math.cos(theta)) / theta2, (theta - s) / (theta2 * theta)


@njit(cache=True, inline="always")
def _exp_jl(x, y, z, a, b, c, E, J):
    """``E = I + a K + b K^2`` and ``J = I + b K + c K^2`` for ``K = [(x, y, z)]x``."""
    t2 = x * x + y * y + z * z
    K = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    v = (x, y, z)
    for r in range(3):
        for s in range(3):
            k2 = v[r] * v[s] - (t2 if r == s else 0.0)
            one = 1.0 if r == s else 0.0
            E[r, s] = one + a * K[r][s] + b * k2
            J[r, s] = one + b * K[r][s] + c * k2


@njit(cache=True, inline="always")
def _skew_times(f, M, out, scale):
    """``out += scale [f]x M`` for a 3-vector ``f`` and a 3 x 3 ``M``."""
    for s in range(3):
        out[0, s] += scale * (-f[2] * M[1, s] + f[1] * M[2, s])
        out[1, s] += scale * (f[2] * M[0, s] - f[0] * M[2, s])
        out[2, s] += scale * (-f[1] * M[0, s] + f[0] * M[1, s])


@njit(cache=True)
def propagate_block(nominal, P, model, drive, out):
    """Propagate the nominal state and the covariance through ``m`` samples, in place.

    ``drive = (gyro, accel, dt)``, ``(m, 3), (m, 3), (m,)``; ``R, v, p`` of ``nominal`` are
    overwritten with the state after the block; ``out = (R_out, v_out, p_out)`` receive the
    state after each step; ``P`` (n x n) gets ``P_ee <- Phi P_ee Phi^T + Q``,
    ``P_ec <- Phi P_ec``. ``noise`` = (gyro_noise_var, accel_noise_var, gyro_bias_rw^2,
    accel_bias_rw^2). ``fej``: linearise the first step at the nominal prior rows.
    """
    R, v, p, b_g, b_a, v_prior, p_prior = (nominal[0:3], nominal[3], nominal[4], nominal[5], nominal[6], nominal[7],
                                           nominal[8])
    g, noise, fej = model[0], model[1], model[2]
    gyro, accel, dt = drive
    R_out, v_out, p_out = out
    m = dt.shape[0]
    n = P.shape[0]
    # attitude increments: one series/trig decision for the block, as the numpy path
    phi = np.empty((m, 3))
    th2 = np.empty(m)
    mx = 0.0
    for k in range(m):
        for j in range(3):
            phi[k, j] = (gyro[k, j] - b_g[j]) * dt[k]
        th2[k] = phi[k, 0] * phi[k, 0] + phi[k, 1] * phi[k, 1] + phi[k, 2] * phi[k, 2]
        mx = max(mx, th2[k])
    series = mx < SERIES_ANGLE * SERIES_ANGLE
    s_rem = np.empty(m)  # time left after step l
    acc_t = 0.0
    for k in range(m - 1, -1, -1):
        s_rem[k] = acc_t
        acc_t += dt[k]
    T = acc_t
    Rl = np.empty((m, 3, 3))  # attitude at the start of each step
    A = np.empty((m, 3, 3))
    C = np.zeros((m + 1, 3, 3))  # C_l = sum_{i<l} A_i
    f = np.empty((m, 3))
    gth = np.empty((m, 3))
    E = np.empty((3, 3))
    J = np.empty((3, 3))
    u = np.empty(3)
    ab = np.empty(3)
    v0 = v.copy()
    p0 = p.copy()
    cum_v = np.zeros(3)
    cum_p = np.zeros(3)
    vprev = v0.copy()
    Rl[0] = R
    for k in range(m):
        a_, b_, c_ = _abc(th2[k], series)
        _exp_jl(phi[k, 0], phi[k, 1], phi[k, 2], a_, b_, c_, E, J)
        Rc = Rl[k]
        d = dt[k]
        for r in range(3):
            ab[r] = accel[k, r] - b_a[r]
        for r in range(3):
            u[r] = Rc[r, 0] * ab[0] + Rc[r, 1] * ab[1] + Rc[r, 2] * ab[2]
            for s in range(3):
                A[k, r, s] = (Rc[r, 0] * J[0, s] + Rc[r, 1] * J[1, s] + Rc[r, 2] * J[2, s]) * d
        for r in range(3):
            for s in range(3):
                C[k + 1, r, s] = C[k, r, s] + A[k, r, s]
        # nominal state, in the numpy path's order of summation (v0 + cumsum)
        for r in range(3):
            accr = u[r] + g[r]
            cum_v[r] += accr * d
            cum_p[r] += vprev[r] * d + 0.5 * accr * d * d
            v_out[k, r] = v0[r] + cum_v[r]
            p_out[k, r] = p0[r] + cum_p[r]
            vprev[r] = v_out[k, r]
            f[k, r] = -u[r] * d
            gth[k, r] = -0.5 * u[r] * d * d
        Rn = R_out[k]
        for r in range(3):
            for s in range(3):
                Rn[r, s] = Rc[r, 0] * E[0, s] + Rc[r, 1] * E[1, s] + Rc[r, 2] * E[2, s]
        if k + 1 < m:
            Rl[k + 1] = Rn
    if fej:
        for r in range(3):
            dv = v0[r] - v_prior[r]
            f[0, r] -= dv
            gth[0, r] -= (p0[r] - p_prior[r]) + dv * dt[0]
    for k in range(m):
        for r in range(3):
            gth[k, r] += s_rem[k] * f[k, r]
    # block transition (error-state order theta, v, p, b_g, b_a)
    Phi = np.eye(15)
    sf = np.zeros(3)
    sg = np.zeros(3)
    Mv = np.zeros((3, 3))
    Mg = np.zeros((3, 3))
    for k in range(m):
        sf += f[k]
        sg += gth[k]
        _skew_times(f[k], C[k], Mv, -1.0)
        _skew_times(gth[k], C[k], Mg, -1.0)
        gam = -(s_rem[k] * dt[k] + 0.5 * dt[k] * dt[k])
        for r in range(3):
            for s in range(3):
                Phi[3 + r, 12 + s] -= dt[k] * Rl[k, r, s]
                Phi[6 + r, 12 + s] += gam * Rl[k, r, s]
    for r in range(3):
        Phi[6 + r, 3 + r] = T
        for s in range(3):
            Phi[r, 9 + s] = -C[m, r, s]
            Phi[3 + r, 9 + s] = Mv[r, s]
            Phi[6 + r, 9 + s] = Mg[r, s]
    _put_skew(Phi, 3, 0, sf)
    _put_skew(Phi, 6, 0, sg)
    # noise inputs carried to the block end: N (15, 12 m), Q = N N^T
    sq_g, sq_a = math.sqrt(noise[0]), math.sqrt(noise[1])
    N = np.zeros((15, 12 * m))
    xv = np.zeros(3)  # sum_{i>l} f_i
    xg = np.zeros(3)  # sum_{i>l} g_i
    MV = np.zeros((3, 3))  # sum_{i>l} [f_i]x C_i
    MG = np.zeros((3, 3))
    RV = np.zeros((3, 3))  # -sum_{i>l} dt_i R_i
    RG = np.zeros((3, 3))  # sum_{i>l} gamma_i R_i
    tmp = np.empty((3, 3))
    Pee = np.empty((15, 15))
    for k in range(m - 1, -1, -1):
        col = 12 * k
        d = dt[k]
        # gyro white noise
        for r in range(3):
            for s in range(3):
                N[r, col + s] = sq_g * A[k, r, s]
        tmp[:] = 0.0
        _skew_times(xv, A[k], tmp, sq_g)
        N[3:6, col:col + 3] = tmp
        tmp[:] = 0.0
        _skew_times(xg, A[k], tmp, sq_g)
        N[6:9, col:col + 3] = tmp
        # accel white noise (R R^T = I, as the numpy template)
        wv = math.sqrt(noise[1]) * d
        wp = sq_a * (s_rem[k] * d + 0.5 * d * d)
        sb = math.sqrt(noise[2] * d)
        sa = math.sqrt(noise[3] * d)
        for r in range(3):
            N[3 + r, col + 3 + r] = wv
            N[6 + r, col + 3 + r] = wp
        # gyro bias walk: bias column of the suffix transition
        tmp[:] = 0.0
        _skew_times(xv, C[k + 1], tmp, 1.0)
        for r in range(3):
            for s in range(3):
                N[r, col + 6 + s] = -sb * (C[m, r, s] - C[k + 1, r, s])
                N[3 + r, col + 6 + s] = -sb * (MV[r, s] - tmp[r, s])
        tmp[:] = 0.0
        _skew_times(xg, C[k + 1], tmp, 1.0)
        for r in range(3):
            for s in range(3):
                N[6 + r, col + 6 + s] = -sb * (MG[r, s] - tmp[r, s])
            N[9 + r, col + 6 + r] = sb
        # accel bias walk
        for r in range(3):
            for s in range(3):
                N[3 + r, col + 9 + s] = sa * RV[r, s]
                N[6 + r, col + 9 + s] = sa * RG[r, s]
            N[12 + r, col + 9 + r] = sa
        # extend the suffix sums with step k (for the steps before it)
        xv += f[k]
        xg += gth[k]
        _skew_times(f[k], C[k], MV, 1.0)
        _skew_times(gth[k], C[k], MG, 1.0)
        gam = -(s_rem[k] * d + 0.5 * d * d)
        for r in range(3):
            for s in range(3):
                RV[r, s] -= d * Rl[k, r, s]
                RG[r, s] += gam * Rl[k, r, s]
    Q = np.dot(N, N.T)
    # covariance: Y = [Phi P_ee, Phi P_ec], the 15 evolving rows, in one product (BLAS; faster
    # here than summing rows over Phi's 75 nonzeros)
    Y = np.dot(Phi, P[:15])
    for r in range(15):  # Pee = Y_ee Phi^T + Q, symmetrised
        for s in range(15):
            acc = 0.0
            for q in range(15):
                acc += Y[r, q] * Phi[s, q]
            Pee[r, s] = acc + Q[r, s]
    for r in range(15):
        for s in range(15):
            P[r, s] = 0.5 * (Pee[r, s] + Pee[s, r])
        for s in range(15, n):
            P[r, s] = Y[r, s]
    for s in range(15, n):  # the mirrored block row by row (contiguous writes)
        for r in range(15):
            P[s, r] = Y[r, s]
    R[:, :] = R_out[m - 1]
    v[:] = v_out[m - 1]
    p[:] = p_out[m - 1]


@njit(cache=True)
def run_block(state, model, bufs, block):
    """The runner's block in one call: :func:`propagate_block` over samples ``k .. k + m`` of the
    full arrays, the states written straight into rows ``a + 1 .. a + m`` of the result arrays,
    the pre-update estimates recorded for first estimates, the covariance diagonal entries
    ``SIGMA_INDEX`` stored in ``var_rows[var_blk]``, and, if ``slot >= 0``, a clone into that
    slot (covariance always; the nominal ``R, p`` copies only if ``record``, i.e. unless the
    caller re-projects ``R`` first). If ``win_i >= 0``, also the network window of rows
    ``win_i .. a + m`` (:func:`network_window` into ``x``, ``R_yaw``) for the update that follows.
    ``gyro, accel`` drive the propagation (the runner's held inputs), ``gyro_w, accel_w`` are the
    raw samples the network window is built from."""
    nominal, P, clones = state[0], state[1], state[2]
    (gyro, accel, gyro_w, accel_w, dt), track = bufs[0], bufs[1]
    R_all, v_all, p_all, bg_all, ba_all, var_rows = track
    k, a, m, slot, record, var_blk, win_i, x, R_yaw = block
    propagate_block(nominal, P, model, (gyro[k:k + m], accel[k:k + m], dt[k:k + m]),
                    (R_all[a + 1:a + 1 + m], v_all[a + 1:a + 1 + m], p_all[a + 1:a + 1 + m]))
    for l in range(a + 1, a + 1 + m):
        bg_all[l] = nominal[5]
        ba_all[l] = nominal[6]
    nominal[7] = nominal[3]  # the priors: v, p before any update
    nominal[8] = nominal[4]
    if slot >= 0:
        clone_into(P, 15 + 6 * slot)
        if record:
            clones[slot, 0:3] = nominal[0:3]
            clones[slot, 4:7] = nominal[0:3]
            clones[slot, 3] = nominal[4]
            clones[slot, 7] = nominal[4]
    store_variances(P, var_rows, var_blk)
    if win_i >= 0:
        network_window(gyro_w, accel_w, R_all, k - a, win_i, a + m, x, R_yaw)


@njit(cache=True)
def store_variances(P, var_rows, row):
    """``var_rows[row] = diag(P)[SIGMA_INDEX]``."""
    for q in range(SIGMA_INDEX.shape[0]):
        var_rows[row, q] = P[SIGMA_INDEX[q], SIGMA_INDEX[q]]


@njit(cache=True)
def store_row(nominal, P, track, row, var_row):
    """Write the current state into row ``row`` of the result arrays and the covariance
    diagonal entries ``SIGMA_INDEX`` into ``var_rows[var_row]`` (after an accepted update)."""
    R_all, v_all, p_all, bg_all, ba_all, var_rows = track
    R_all[row] = nominal[0:3]
    v_all[row] = nominal[3]
    p_all[row] = nominal[4]
    bg_all[row] = nominal[5]
    ba_all[row] = nominal[6]
    store_variances(P, var_rows, var_row)


@njit(cache=True, inline="always")
def _put_skew(M, r0, c0, w):
    M[r0, c0 + 1] = -w[2]
    M[r0, c0 + 2] = w[1]
    M[r0 + 1, c0] = w[2]
    M[r0 + 1, c0 + 2] = -w[0]
    M[r0 + 2, c0] = -w[1]
    M[r0 + 2, c0 + 1] = w[0]


@njit(cache=True)
def clone_into(P, c0):
    """Copy the evolving [dtheta, dp] rows and columns of ``P`` into the clone block at ``c0``."""
    n = P.shape[0]
    src = (0, 1, 2, 6, 7, 8)
    for a in range(6):
        for s in range(n):
            P[c0 + a, s] = P[src[a], s]
    for s in range(n):
        for a in range(6):
            P[s, c0 + a] = P[s, src[a]]


@njit(cache=True)
def _displacement(R_i, p_i, p_j, h, H):
    """``ekf.displacement_model`` into ``h`` (3,) and ``H`` (3, 9)."""
    r00, r01, r10, r11, r20, r21 = R_i[0, 0], R_i[0, 1], R_i[1, 0], R_i[1, 1], R_i[2, 0], R_i[2, 1]
    s, c = r10 - r01, r00 + r11
    n2 = c * c + s * s
    cs = math.sqrt(n2) if n2 > 0.0 else np.nan
    cy, sy = c / cs, s / cs
    dx, dy, dz = p_j[0] - p_i[0], p_j[1] - p_i[1], p_j[2] - p_i[2]
    h0, h1 = cy * dx + sy * dy, -sy * dx + cy * dy
    g0 = (s * r21 - c * r20) / n2 if n2 > 0.0 else np.nan
    g1 = (-c * r21 - s * r20) / n2 if n2 > 0.0 else np.nan
    h[0], h[1], h[2] = h0, h1, dz
    H[:, :] = 0.0
    H[0, 0], H[0, 1], H[0, 2], H[0, 3], H[0, 4], H[0, 6], H[0, 7] = h1 * g0, h1 * g1, h1, -cy, -sy, cy, sy
    H[1, 0], H[1, 1], H[1, 2], H[1, 3], H[1, 4], H[1, 6], H[1, 7] = -h0 * g0, -h0 * g1, -h0, sy, -cy, -sy, cy
    H[2, 5], H[2, 8] = -1.0, 1.0


@njit(cache=True, inline="always")
def _pd3_det(M):
    """``det M`` of a symmetric 3 x 3 ``M`` if it is positive definite (Sylvester: every leading
    minor > 0) and finite, else -1 (``ekf._is_pd3`` on the numpy path)."""
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 1], M[1, 2], M[2, 2]
    m3 = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    return m3 if (a > 0.0 and a * d - b * b > 0.0 and m3 > 0.0 and np.isfinite(m3)) else -1.0


@njit(cache=True)
def update_row(state, model, gate, si, sj, entry):
    """One displacement update between the clones in slots ``si`` and ``sj`` (``CloningEkf.update``
    after its shape checks) with the displacement and covariance in the update-log row ``entry``
    (columns ``LOG_*``): finiteness and positive-definiteness checks, measurement model
    (Jacobian at the first estimates when ``fej``), gate (``gate`` or ``NO_GATE``), Joseph-form
    update and injection into the nominal state and the clones, all in place.
    Returns ``(status, m2)``; the row's innovation and S columns receive r and S (when computed).
    """
    nominal, P, clones = state[0], state[1], state[2]
    fej, scale = model[2], model[3]
    z_in = entry[LOG_Z:LOG_Z + 3]
    cov_in = entry[LOG_COV:LOG_COV + 9].reshape((3, 3))
    out_r = entry[LOG_R:LOG_R + 3]
    out_S = entry[LOG_S:LOG_S + 9].reshape((3, 3))
    for r in range(3):
        if not np.isfinite(z_in[r]):
            return STATUS_INVALID_INPUT, np.nan
        for s in range(3):
            if not np.isfinite(cov_in[r, s]):
                return STATUS_INVALID_INPUT, np.nan
    cov = 0.5 * (cov_in + cov_in.T)
    if _pd3_det(cov) <= 0.0:
        return STATUS_INVALID_COV, np.nan
    h = np.empty(3)
    H = np.empty((3, 9))
    _displacement(clones[si, 0:3], clones[si, 3], clones[sj, 3], h, H)
    if fej:
        hfe = np.empty(3)
        _displacement(clones[si, 4:7], clones[si, 7], clones[sj, 7], hfe, H)
    cols = np.empty(9, dtype=np.int64)
    for k in range(3):
        cols[k] = 15 + 6 * si + k
        cols[3 + k] = 15 + 6 * si + 3 + k
        cols[6 + k] = 15 + 6 * sj + 3 + k
    z = z_in
    n = P.shape[0]
    # HP = H P[cols, :] = (P H^T)^T (P is exactly symmetric), rows contiguous
    HP = np.zeros((3, n))
    for c in range(9):
        row = cols[c]
        for r in range(3):
            hrc = H[r, c]
            if hrc != 0.0:
                for i in range(n):
                    HP[r, i] += hrc * P[row, i]
    S = np.empty((3, 3))
    for r in range(3):
        for s in range(3):
            acc = 0.0
            for c in range(9):
                acc += H[r, c] * HP[s, cols[c]]
            S[r, s] = acc + scale * cov[r, s]
    for r in range(3):
        for s in range(3):
            out_S[r, s] = 0.5 * (S[r, s] + S[s, r])
    S[:, :] = out_S
    for r in range(3):
        out_r[r] = z[r] - h[r]
    m3 = _pd3_det(S)
    if m3 <= 0.0:
        return STATUS_INVALID_S, np.nan
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 1], S[1, 2], S[2, 2]
    # 3 x 3 inverse by cofactors (S is symmetric positive definite here)
    Sinv = np.empty((3, 3))
    Sinv[0, 0], Sinv[0, 1], Sinv[0, 2] = d * f - e * e, c * e - b * f, b * e - c * d
    Sinv[1, 1], Sinv[1, 2], Sinv[2, 2] = a * f - c * c, b * c - a * e, a * d - b * b
    Sinv[1, 0], Sinv[2, 0], Sinv[2, 1] = Sinv[0, 1], Sinv[0, 2], Sinv[1, 2]
    inv_det = 1.0 / m3
    for r in range(3):
        for s in range(3):
            Sinv[r, s] *= inv_det
    m2 = 0.0
    for r in range(3):
        m2 += out_r[r] * (Sinv[r, 0] * out_r[0] + Sinv[r, 1] * out_r[1] + Sinv[r, 2] * out_r[2])
    if gate != NO_GATE and not m2 <= gate:
        return STATUS_GATED, m2
    # K^T = Sinv^T HP, dx = K r, Y = S K^T / 2 - HP (the numpy path's Y)
    Kt = np.empty((3, n))
    Y = np.empty((3, n))
    dx = np.empty(n)
    ok = True
    for i in range(n):
        h0, h1, h2 = HP[0, i], HP[1, i], HP[2, i]
        k0 = h0 * Sinv[0, 0] + h1 * Sinv[1, 0] + h2 * Sinv[2, 0]
        k1 = h0 * Sinv[0, 1] + h1 * Sinv[1, 1] + h2 * Sinv[2, 1]
        k2 = h0 * Sinv[0, 2] + h1 * Sinv[1, 2] + h2 * Sinv[2, 2]
        Kt[0, i], Kt[1, i], Kt[2, i] = k0, k1, k2
        for r in range(3):
            Y[r, i] = 0.5 * (S[r, 0] * k0 + S[r, 1] * k1 + S[r, 2] * k2) - HP[r, i]
        dx[i] = k0 * out_r[0] + k1 * out_r[1] + k2 * out_r[2]
        d_new = P[i, i] + 2.0 * (k0 * Y[0, i] + k1 * Y[1, i] + k2 * Y[2, i])
        if not (d_new > -1e-12 and np.isfinite(dx[i]) and np.isfinite(k0 + k1 + k2)):
            ok = False
    if not ok:
        return STATUS_INVALID_RESULT, m2
    _joseph(P, Kt, Y)
    _inject(dx, nominal, clones)
    return STATUS_ACCEPTED, m2


@njit(cache=True)
def fuse(state, model, bufs, pending, at, var_row):
    """The runner's update: :func:`update_row` on the pending measurement's log row with the
    gate of ``CloningEkf._gate`` (the pending ``gate``, or none after ``max_gated`` gated in a
    row), its outcome counted in the state's counters as ``CloningEkf`` counts it, its status
    written into the log's codes (``r^T S^-1 r`` kept for accepted and gated ones, innovation
    and S set to NaN for invalid ones, as the numpy path logs them) and, if accepted, the state
    stored into result row ``at`` and the covariance diagonal entries into
    ``var_rows[var_row]``. Returns the status."""
    nominal, P, counters = state[0], state[1], state[3]
    track, (values, codes) = bufs[1], bufs[2]
    row, si, sj, gate_chi2 = pending[0], pending[1], pending[2], pending[3]
    max_gated = model[4]
    forced = max_gated > 0 and counters[GATED_RUN] >= max_gated
    gate = NO_GATE if forced else gate_chi2
    entry = values[row]
    code, m2 = update_row(state, model, gate, si, sj, entry)
    codes[row] = code
    if code == STATUS_ACCEPTED:
        entry[LOG_M2] = m2
        counters[N_ACCEPTED] += 1
        if forced:
            counters[N_FORCED] += 1
        counters[GATED_RUN] = 0
        store_row(nominal, P, track, at, var_row)
    elif code == STATUS_GATED:
        entry[LOG_M2] = m2
        counters[N_GATED] += 1
        counters[GATED_RUN] += 1
    else:
        entry[LOG_R:LOG_M2 + 1] = np.nan
        counters[N_INVALID] += 1
    return code


@njit(cache=True)
def fuse_and_run_block(state, model, bufs, pending, block):
    """One call per block of the runner: if the pending log row is ``>= 0``, first write its
    measurement ``z`` (3,), ``cov`` (3, 3) into that row and :func:`fuse` it (the state after it
    goes to result row ``a``, the variances to row ``var_blk - 1``), then :func:`run_block`."""
    row, z, cov = pending[0], pending[4], pending[5]
    if row >= 0:
        entry = bufs[2][0][row]
        for r in range(3):
            entry[LOG_Z + r] = z[r]
            for s in range(3):
                entry[LOG_COV + 3 * r + s] = cov[r, s]
        fuse(state, model, bufs, pending, block[1], block[5] - 1)
    run_block(state, model, bufs, block)


@njit(cache=True)
def _joseph(P, Kt, Y):
    """The expanded Joseph form ``P += K Y + (K Y)^T`` (``Kt = K^T``, both (3, n)), each entry
    summed as ``(K_i . Y_j) + (K_j . Y_i)`` so that the result is exactly symmetric. Four rows
    per pass share the loads of ``K_j, Y_j``: the loop is load-bound, and this is ~30 % faster
    than row by row, with the same sums."""
    n = P.shape[0]
    K0, K1, K2 = Kt[0], Kt[1], Kt[2]
    Y0, Y1, Y2 = Y[0], Y[1], Y[2]
    i = 0
    while i + 3 < n:
        a0, a1, a2, b0, b1, b2 = K0[i], K1[i], K2[i], Y0[i], Y1[i], Y2[i]
        c0, c1, c2, d0, d1, d2 = K0[i + 1], K1[i + 1], K2[i + 1], Y0[i + 1], Y1[i + 1], Y2[i + 1]
        e0, e1, e2, f0, f1, f2 = K0[i + 2], K1[i + 2], K2[i + 2], Y0[i + 2], Y1[i + 2], Y2[i + 2]
        g0, g1, g2, h0, h1, h2 = K0[i + 3], K1[i + 3], K2[i + 3], Y0[i + 3], Y1[i + 3], Y2[i + 3]
        r0, r1, r2, r3 = P[i], P[i + 1], P[i + 2], P[i + 3]
        for j in range(n):
            yj0, yj1, yj2 = Y0[j], Y1[j], Y2[j]
            kj0, kj1, kj2 = K0[j], K1[j], K2[j]
            r0[j] += (a0 * yj0 + a1 * yj1 + a2 * yj2) + (kj0 * b0 + kj1 * b1 + kj2 * b2)
            r1[j] += (c0 * yj0 + c1 * yj1 + c2 * yj2) + (kj0 * d0 + kj1 * d1 + kj2 * d2)
            r2[j] += (e0 * yj0 + e1 * yj1 + e2 * yj2) + (kj0 * f0 + kj1 * f1 + kj2 * f2)
            r3[j] += (g0 * yj0 + g1 * yj1 + g2 * yj2) + (kj0 * h0 + kj1 * h1 + kj2 * h2)
        i += 4
    while i < n:
        k0, k1, k2, y0, y1, y2 = K0[i], K1[i], K2[i], Y0[i], Y1[i], Y2[i]
        r = P[i]
        for j in range(n):
            r[j] += (k0 * Y0[j] + k1 * Y1[j] + k2 * Y2[j]) + (K0[j] * y0 + K1[j] * y1 + K2[j] * y2)
        i += 1


@njit(cache=True)
def _inject(dx, nominal, clones):
    """Left-perturbation injection of the evolving state and every clone (``CloningEkf._inject``)."""
    k = clones.shape[0]
    rv = np.empty((k + 1, 3))
    rv[0] = dx[0:3]
    for c in range(k):
        rv[c + 1] = dx[15 + 6 * c:18 + 6 * c]
    mx = 0.0
    for c in range(k + 1):
        mx = max(mx, rv[c, 0] ** 2 + rv[c, 1] ** 2 + rv[c, 2] ** 2)
    series = mx < SERIES_ANGLE * SERIES_ANGLE
    E = np.empty((3, 3))
    J = np.empty((3, 3))
    for c in range(k + 1):
        x, y, z = rv[c, 0], rv[c, 1], rv[c, 2]
        a_, b_, c_ = _abc(x * x + y * y + z * z, series)
        _exp_jl(x, y, z, a_, b_, c_, E, J)
        target = nominal[0:3] if c == 0 else clones[c - 1, 0:3]
        for s in range(3):  # target <- E target, one column at a time
            t0, t1, t2 = target[0, s], target[1, s], target[2, s]
            for r in range(3):
                target[r, s] = E[r, 0] * t0 + E[r, 1] * t1 + E[r, 2] * t2
    for r in range(3):
        nominal[3, r] += dx[3 + r]
        nominal[4, r] += dx[6 + r]
        nominal[5, r] += dx[9 + r]
        nominal[6, r] += dx[12 + r]
    for c in range(k):
        for r in range(3):
            clones[c, 3, r] += dx[18 + 6 * c + r]


@njit(cache=True)
def network_window(gyro, accel, R_ws, k0, i, j, x, R_yaw):
    """``windows.network_frame(gyro[k0 + i:k0 + j], accel[k0 + i:k0 + j], R_ws[i:j])`` into ``x``
    (6, j - i) float32 and ``R_yaw`` (3, 3), the same rotations in one compiled loop (each
    sample to the world frame, then the heading rotation: 26 products a sample instead of
    forming ``R_yaw^T R_ws`` first). An ``x`` with fewer columns gets only those (none:
    ``R_yaw`` alone, for a source without windows)."""
    yaw = math.atan2(R_ws[i, 1, 0] - R_ws[i, 0, 1], R_ws[i, 0, 0] + R_ws[i, 1, 1])  # frames.heading_of
    cy, sy = math.cos(yaw), math.sin(yaw)
    R_yaw[:, :] = 0.0
    R_yaw[0, 0], R_yaw[0, 1], R_yaw[1, 0], R_yaw[1, 1], R_yaw[2, 2] = cy, -sy, sy, cy, 1.0
    for k in range(i, i + min(j - i, x.shape[1])):
        Rk = R_ws[k]
        col = k - i
        for c, src in ((0, gyro), (3, accel)):
            s0, s1, s2 = src[k0 + k, 0], src[k0 + k, 1], src[k0 + k, 2]
            w0 = Rk[0, 0] * s0 + Rk[0, 1] * s1 + Rk[0, 2] * s2
            w1 = Rk[1, 0] * s0 + Rk[1, 1] * s1 + Rk[1, 2] * s2
            w2 = Rk[2, 0] * s0 + Rk[2, 1] * s1 + Rk[2, 2] * s2
            x[c, col] = cy * w0 + sy * w1
            x[c + 1, col] = -sy * w0 + cy * w1
            x[c + 2, col] = w2
