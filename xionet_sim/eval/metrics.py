"""Trajectory and uncertainty metrics (numpy only; evo is the cross-check in the tests).

Two conventions, and every function says which it computes:

* Euclidean (the default, evo's): an error is the Euclidean norm of a position difference
  over the chosen ``dims`` (2: x, y; 3: x, y, z); RMSE = ``sqrt(mean_i |e_i|^2)``. This is
  evo's APE/RPE translation part.
* RoNIN (``ronin=True``): RoNIN's ``metric.py`` (Yan et al., 2020) takes
  ``sqrt(mean((est - gt) ** 2))`` over ALL coordinates, i.e. the Euclidean RMSE divided by
  ``sqrt(dims)`` (``sqrt(2)`` for its 2-D trajectories), without alignment.

Positions are ``(N, 3)`` arrays sampled at the same instants (``(N, 2)`` is accepted for 2-D).
"""

from __future__ import annotations

import numpy as np

from ..errors import BenchmarkError

ALIGNMENTS = ("none", "se3", "yaw")
RTE_WINDOW_S = 60.0
"""The paper's (and RoNIN's) relative-trajectory-error horizon, s."""


def _positions(est, gt, where: str) -> tuple[np.ndarray, np.ndarray]:
    est = np.asarray(est, dtype=float)
    gt = np.asarray(gt, dtype=float)
    if est.ndim != 2 or est.shape != gt.shape or est.shape[1] not in (2, 3):
        raise BenchmarkError(f"{where}: positions must be matching (N, 3) or (N, 2) arrays, got {est.shape} and {gt.shape}")
    if est.shape[0] == 0:
        raise BenchmarkError(f"{where}: empty trajectories")
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(gt))):
        raise BenchmarkError(f"{where}: positions contain NaN or Inf")
    return est, gt


def umeyama(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``R`` and translation ``t`` minimising ``sum_i |R x_i + t - y_i|^2`` (no scale).

    Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE PAMI 13(4), 1991: means (eqs. 34-35), cross-covariance
    ``Sigma_xy = 1/n sum (y_i - mu_y)(x_i - mu_x)^T`` (eq. 38), its SVD ``U D V^T``,
    ``S = diag(1, ..., 1, det(U) det(V))`` (eq. 43), ``R = U S V^T`` (eq. 40),
    ``t = mu_y - R mu_x`` (eq. 41 with c = 1). ``x``, ``y``: ``(N, m)``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)
    cov = (y - mu_y).T @ (x - mu_x) / x.shape[0]
    U, d, Vt = np.linalg.svd(cov)
    m = x.shape[1]
    if np.count_nonzero(d > np.finfo(float).eps) < m - 1:
        raise BenchmarkError("umeyama: degenerate point set (all points on a line or a point); cannot align")
    S = np.eye(m)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0.0:
        S[-1, -1] = -1.0
    R = U @ S @ Vt
    return R, mu_y - R @ mu_x


def align_positions(est, gt, mode: str = "se3") -> np.ndarray:
    """``est`` moved onto ``gt`` by the least-squares rigid motion of kind ``mode``.

    ``"se3"``: rotation + translation (Umeyama in 3-D). ``"yaw"``: rotation about z +
    translation -- the 2-D Umeyama problem on x, y (a rotation about z leaves z alone) with the
    3-D translation ``mu_gt - R mu_est``; the right choice for inertial odometry, whose
    gravity direction is observable and heading is not. ``"none"``: unchanged.
    """
    est, gt = _positions(est, gt, "align_positions")
    if mode == "none":
        return est.copy()
    if mode == "se3":
        R, t = umeyama(est, gt)
    elif mode == "yaw":
        R2, _ = umeyama(est[:, :2], gt[:, :2])
        m = est.shape[1]
        R = np.eye(m)
        R[:2, :2] = R2
        t = gt.mean(axis=0) - R @ est.mean(axis=0)
    else:
        raise BenchmarkError(f"align_positions: field 'align' must be one of {ALIGNMENTS}, got {mode!r}")
    return est @ R.T + t


def position_error_over_time(est, gt, dims: int = 3) -> np.ndarray:
    """``|est_k - gt_k|`` (Euclidean, first ``dims`` coordinates) per sample, m."""
    est, gt = _positions(est, gt, "position_error_over_time")
    return np.linalg.norm(est[:, :dims] - gt[:, :dims], axis=1)


def ate(est, gt, align: str = "none", dims: int = 3, ronin: bool = False) -> float:
    """Absolute trajectory error, m: RMSE of the position error after optional alignment.

    Euclidean: ``sqrt(mean_k |e_k|^2)`` over the first ``dims`` coordinates (evo's APE
    translation RMSE). ``ronin=True``: RoNIN's ``sqrt(mean(e ** 2))`` over all coordinates
    (= Euclidean / sqrt(dims)); RoNIN itself uses ``dims=2`` and ``align="none"``.
    Alignment (``"se3"``/``"yaw"``, see :func:`align_positions`) is solved in 3-D before ``dims`` is taken.
    """
    if dims not in (2, 3):
        raise BenchmarkError(f"ate: field 'dims' must be 2 or 3, got {dims}")
    est, gt = _positions(est, gt, "ate")
    est = align_positions(est, gt, align)
    e = est[:, :dims] - gt[:, :dims]
    return float(np.sqrt(np.mean(e**2))) if ronin else float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def rte(est, gt, t=None, rate_hz: float = 200.0, window_s: float = RTE_WINDOW_S, ronin: bool = False,
        dims: int = 3) -> float:
    """Relative trajectory error over ``window_s`` (the paper's 1-minute RTE), m.

    RoNIN's rule: windows of ``d = round(window_s * rate)`` samples sliding by one sample; the
    drift of window k is ``(est[k+d] - est[k]) - (gt[k+d] - gt[k])``; the RTE is its RMSE.
    Sequences of at most ``d`` samples: the end-to-end drift (``d' = N - 1``) scaled to a
    window, by ``d / (N - 1)`` (Euclidean mode: drift over N-1 steps per d steps) or by RoNIN's
    own ``d / N`` (``ronin=True``). The rate comes from ``t`` (median step) when given.
    Euclidean mode: RMSE of the drift norm (evo's RPE translation RMSE with ``delta = d`` frames,
    all pairs, identity orientations). ``ronin=True``: RMSE over all coordinates
    (= Euclidean / sqrt(dims)), which reproduces RoNIN's ``compute_ate_rte`` for ``dims=2``.
    """
    if dims not in (2, 3):
        raise BenchmarkError(f"rte: field 'dims' must be 2 or 3, got {dims}")
    est, gt = _positions(est, gt, "rte")
    est, gt = est[:, :dims], gt[:, :dims]
    if t is not None:
        t = np.asarray(t, dtype=float)
        if t.shape != (est.shape[0],) or est.shape[0] < 2 or not np.all(np.diff(t) > 0):
            raise BenchmarkError("rte: field 't' must be strictly increasing, one time per position")
        rate_hz = 1.0 / float(np.median(np.diff(t)))
    n = est.shape[0]
    if n < 2:
        raise BenchmarkError("rte: needs at least 2 samples")
    d = round(window_s * rate_hz)
    if d < 1:
        raise BenchmarkError(f"rte: window_s * rate_hz = {window_s * rate_hz} is below one sample")
    if n <= d:
        scale = d / n if ronin else d / (n - 1)
        d_used = n - 1
    else:
        scale, d_used = 1.0, d
    err = (est[d_used:] - est[:-d_used]) - (gt[d_used:] - gt[:-d_used])
    value = np.sqrt(np.mean(err**2)) if ronin else np.sqrt(np.mean(np.sum(err**2, axis=1)))
    return float(value * scale)


def distance_travelled(gt, dims: int = 3) -> float:
    """Arc length of the ground-truth path, m (sum of sample-to-sample distances)."""
    gt = np.asarray(gt, dtype=float)[:, :dims]
    return float(np.sum(np.linalg.norm(np.diff(gt, axis=0), axis=1)))


def drift_percent(est, gt, mode: str = "final", dims: int = 3) -> float:
    """Position drift as a percentage of the distance travelled (Euclidean).

    ``"final"``: ``100 |est[-1] - gt[-1]| / L`` (end-point drift, the usual PDR figure);
    ``"rmse"``: ``100 ATE / L`` (no alignment). ``L`` = ground-truth arc length.
    """
    est, gt = _positions(est, gt, "drift_percent")
    length = distance_travelled(gt, dims)
    if not length > 0.0:
        raise BenchmarkError("drift_percent: the ground truth does not move (distance travelled is 0)")
    if mode == "final":
        err = float(np.linalg.norm(est[-1, :dims] - gt[-1, :dims]))
    elif mode == "rmse":
        err = ate(est, gt, dims=dims)
    else:
        raise BenchmarkError(f"drift_percent: field 'mode' must be 'final' or 'rmse', got {mode!r}")
    return 100.0 * err / length


def _errors_covariances(err, cov, where):
    err = np.asarray(err, dtype=float)
    cov = np.asarray(cov, dtype=float)
    if err.ndim != 2 or cov.shape != err.shape + (err.shape[1],):
        raise BenchmarkError(f"{where}: expected err (M, k) and cov (M, k, k), got {err.shape} and {cov.shape}")
    return err, cov


def nees(err, cov) -> np.ndarray:
    """Normalised estimation error squared ``e_k^T C_k^-1 e_k`` per row, ``(M,)``. For
    consistent Gaussian errors of dimension k its mean is k (chi-square with k dof)."""
    err, cov = _errors_covariances(err, cov, "nees")
    try:
        sol = np.linalg.solve(cov, err[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise BenchmarkError("nees: a covariance is singular") from None
    return np.einsum("mi,mi->m", err, sol)


def coverage(err, cov, n_sigma: float = 3.0, per_axis: bool = True):
    """Fraction of errors inside the predicted ``n_sigma`` bounds.

    ``per_axis=True``: ``(k,)`` fractions of ``|e_i| <= n_sigma sqrt(C_ii)`` per axis (the
    paper's 3-sigma coverage; 99.73 % for consistent Gaussian errors at 3 sigma).
    ``per_axis=False``: one fraction, of ``e^T C^-1 e <= n_sigma^2`` (inside the ellipsoid;
    97.07 % in 3-D at 3 sigma).
    """
    err, cov = _errors_covariances(err, cov, "coverage")
    if per_axis:
        sig = np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0))
        return np.mean(np.abs(err) <= n_sigma * sig, axis=0)
    return float(np.mean(nees(err, cov) <= n_sigma**2))


def window_error_parts(pred, true, min_move_m: float = 0.3) -> dict[str, np.ndarray]:
    """A displacement error split where a network can go wrong: along the true horizontal
    motion (too short or too long: speed), across it (heading) and vertical, per window.

    ``pred``, ``true``: ``(M, 3)`` displacements in one frame whose z is vertical (the network
    frame). Returns ``along``, ``cross`` and ``vertical`` (signed, m: along < 0 is too short,
    cross > 0 to the left), ``angle_deg`` (signed horizontal direction error, NaN where the true
    window moves less than ``min_move_m``, where the direction is noise) and ``moving`` (bool).
    """
    pred, true = np.asarray(pred, dtype=float), np.asarray(true, dtype=float)
    if pred.ndim != 2 or pred.shape != true.shape or pred.shape[1] != 3:
        raise BenchmarkError(f"window_error_parts: expected pred and true (M, 3), got {pred.shape} and {true.shape}")
    err = pred - true
    length = np.linalg.norm(true[:, :2], axis=1)
    moving = length >= min_move_m
    u = np.zeros((len(true), 2))
    u[length > 0] = true[length > 0, :2] / length[length > 0, None]
    along = np.einsum("mi,mi->m", err[:, :2], u)
    cross = u[:, 0] * err[:, 1] - u[:, 1] * err[:, 0]
    angle = np.degrees(np.arctan2(pred[:, 1], pred[:, 0]) - np.arctan2(true[:, 1], true[:, 0]))
    angle = np.where(moving, (angle + 180.0) % 360.0 - 180.0, np.nan)
    return {"along": along, "cross": cross, "vertical": err[:, 2], "angle_deg": angle, "moving": moving}
