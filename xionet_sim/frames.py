"""Rotations, quaternions and gravity-aligned frames.

Conventions (DESIGN.md): quaternions are scalar-first ``(w, x, y, z)`` and unit norm; a
quaternion or matrix named ``R_ws``/``q_ws`` maps sensor-frame vectors into the world frame
(z up). This is the only module that knows scipy's scalar-last ``(x, y, z, w)`` order.
All functions accept a single item or a leading batch dimension.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

GRAVITY = 9.81
"""Magnitude of gravity used by every model in the package, m/s^2."""

GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY])
"""Gravity vector in the world frame (z up), m/s^2."""


def to_scipy(q_wxyz: np.ndarray) -> Rotation:
    """A scipy ``Rotation`` from scalar-first quaternions."""
    q = np.asarray(q_wxyz, dtype=float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def from_scipy(rot: Rotation) -> np.ndarray:
    """Scalar-first quaternions, with w >= 0, from a scipy ``Rotation``."""
    q = rot.as_quat()[..., [3, 0, 1, 2]]
    return canonical(q)


def canonical(q: np.ndarray) -> np.ndarray:
    """Flip sign so that w >= 0 (q and -q are the same rotation)."""
    q = np.array(q, dtype=float)
    sign = np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q * sign


def normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_rotmat(q_wxyz: np.ndarray) -> np.ndarray:
    return to_scipy(q_wxyz).as_matrix()


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Scalar-first quaternions of ``R (..., 3, 3)``; a matrix with a non-finite entry (a
    filter's estimates after it diverged are void) gives a NaN quaternion instead of an error."""
    R = np.asarray(R, dtype=float)
    ok = np.isfinite(R).all(axis=(-2, -1))
    if ok.all():
        return from_scipy(Rotation.from_matrix(R))
    q = np.full(R.shape[:-2] + (4,), np.nan)
    if ok.any():
        q[ok] = from_scipy(Rotation.from_matrix(R[ok]))
    return q


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b first, then a), scalar-first."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` by quaternions ``q`` (broadcasting over a leading batch)."""
    return to_scipy(q_wxyz).apply(v)


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]x`` so that ``skew(a) @ b == cross(a, b)``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (Rodrigues)."""
    return Rotation.from_rotvec(np.asarray(phi, dtype=float)).as_matrix()


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix ``R``."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def body_rates(q_wxyz: np.ndarray, t: np.ndarray, lag: int = 1) -> np.ndarray:
    """Mean angular rate in the body frame between samples ``k`` and ``k + lag``, (n - lag, 3),
    rad/s: ``log(R_k^T R_{k+lag}) / (t_{k+lag} - t_k)`` for world-from-body quaternions. This is
    what a gyro averaged over the same span reads, so it is how a stream is checked against a
    ground-truth or estimated attitude. Spans whose time does not increase give NaN."""
    R = to_scipy(np.asarray(q_wxyz, dtype=float))
    t = np.asarray(t, dtype=float)
    dt = t[lag:] - t[:-lag]
    return (R[:-lag].inv() * R[lag:]).as_rotvec() / np.where(dt > 0, dt, np.nan)[:, None]


def yaw_of(R: np.ndarray) -> np.ndarray:
    """Heading angle (rad) of world-from-body rotations: the angle of the body x axis
    projected on the world xy plane (ZYX Euler yaw)."""
    R = np.asarray(R, dtype=float)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def heading_of(R: np.ndarray) -> np.ndarray:
    """Heading (rad) of world-from-body rotations: the twist about world z in the swing-twist
    split ``R = R_z(psi) T`` with ``T`` a rotation about a horizontal axis (the tilt).

    ``psi = atan2(R10 - R01, R00 + R11)`` (``= 2 atan2(q_z, q_w)``). It equals the ZYX yaw of
    :func:`yaw_of` for a level body and differs from it only with tilt; unlike the x axis'
    heading it stays defined when the body x axis is vertical (a phone held upright, running
    with it in hand: pitch +-90 deg). Undefined only for a rotation by pi about a horizontal
    axis (body z pointing straight down with no twist), where ``q_w = q_z = 0``. Adds exactly
    under world-z rotations: ``heading_of(R_z(a) R) = heading_of(R) + a``.
    """
    R = np.asarray(R, dtype=float)
    return np.arctan2(R[..., 1, 0] - R[..., 0, 1], R[..., 0, 0] + R[..., 1, 1])


def heading_jacobian(R: np.ndarray) -> np.ndarray:
    """``d heading_of(Exp(dtheta) R) / d dtheta`` at 0 (left, world-frame perturbation), (..., 3).

    With ``s = R10 - R01``, ``c = R00 + R11``: ``[s R21 - c R20, -c R21 - s R20, c^2 + s^2] /
    (c^2 + s^2)``; exactly ``e_z`` for a level body.
    """
    R = np.asarray(R, dtype=float)
    s = R[..., 1, 0] - R[..., 0, 1]
    c = R[..., 0, 0] + R[..., 1, 1]
    n2 = c * c + s * s
    return np.stack([(s * R[..., 2, 1] - c * R[..., 2, 0]) / n2, (-c * R[..., 2, 1] - s * R[..., 2, 0]) / n2,
                     np.ones_like(n2)], axis=-1)


def yaw_rotation(yaw: np.ndarray) -> np.ndarray:
    """Rotation matrices about world z by ``yaw`` radians."""
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros(yaw.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def slerp(t_src: np.ndarray, q_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Spherical-linear interpolation of scalar-first quaternions onto ``t_dst``.

    ``t_dst`` must lie inside ``[t_src[0], t_src[-1]]``.
    """
    s = Slerp(np.asarray(t_src, dtype=float), to_scipy(q_src))
    return from_scipy(s(np.asarray(t_dst, dtype=float)))


def gravity_from_accel(accel: np.ndarray) -> np.ndarray:
    """Attitude (roll, pitch; yaw zero) of a static sensor whose specific force is ``accel``:
    the world-from-sensor rotation that maps the measured up direction onto world +z."""
    up = np.asarray(accel, dtype=float)
    up = up / np.linalg.norm(up)
    rot, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up])
    R = rot.as_matrix()
    return yaw_rotation(-heading_of(R)) @ R
