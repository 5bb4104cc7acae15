"""A phone-style game rotation vector: gyro + accelerometer fusion without a magnetometer.

Mahony, Hamel & Pflimlin, "Nonlinear Complementary Filters on the Special Orthogonal Group",
IEEE TAC 2008, eq. (32)-(33) (the explicit complementary filter with bias estimation): the
gyro is integrated; the cross product between the measured and the predicted up direction
corrects roll and pitch (proportional gain ``kp``) and estimates the gyro bias (integral gain
``ki``). Nothing observes heading, so yaw drifts with the gyro's z bias and noise, as a phone's
game rotation vector does. Like phone fusion, the accelerometer is trusted less while the
specific force departs from 1 g (walking accelerations are not gravity).

The reference for "up" is not the instantaneous accelerometer but the specific force rotated
into the world frame and averaged over ``gravity_average_s`` (a first-order low-pass): over a
stride a person's or a robot's acceleration averages to nearly zero, so the average points
along gravity while any one sample does not (running in hand: the instantaneous filter of the
paper had a median tilt error of 38-48 deg on simulated runs, the averaged one 2-3 deg). A tilt
error rotates the averaged vector away from world z, which is what the correction measures.
``gravity_average_s = 0`` is the paper's filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import frames
from .._numba import HAVE_NUMBA, njit


@dataclass(frozen=True)
class MahonyConfig:
    """Gains of the complementary filter.

    Attributes:
        kp: proportional gain on the gravity-direction error (1/s).
        ki: integral (bias) gain (1/s^2).
        accel_gate: relative departure of the (averaged) |specific force| from g at which the
            correction weight halves.
        bias_limit: clamp on the estimated gyro bias (rad/s).
        gravity_average_s: time constant of the world-frame average of the specific force that
            serves as "up" (s); 0: the instantaneous accelerometer.
    """

    kp: float = 0.3
    ki: float = 0.01
    accel_gate: float = 0.15
    bias_limit: float = 0.05
    gravity_average_s: float = 2.0


def mahony(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, q0: np.ndarray, config: MahonyConfig | None = None) -> np.ndarray:
    """World-from-sensor quaternions (N, 4) estimated from ``gyro``/``accel`` (N, 3), starting at ``q0``.

    The recursion (:func:`_mahony_loop`) is compiled when numba is installed; without it, it
    runs on plain Python floats and lists (per-sample numpy calls on 3-vectors cost more than
    the arithmetic, and this filter runs on every simulated sequence).
    """
    cfg = config or MahonyConfig()
    n = t.shape[0]
    out = np.empty((n, 4))
    w, x, y, z = (float(c) for c in frames.normalize(np.asarray(q0, dtype=float)))
    out[0] = (w, x, y, z)
    dts = np.diff(np.asarray(t, dtype=float))
    gyro, accel = np.ascontiguousarray(gyro, dtype=float), np.ascontiguousarray(accel, dtype=float)
    if not HAVE_NUMBA:
        dts, gyro, accel = dts.tolist(), gyro.tolist(), accel.tolist()
    _mahony_loop(dts, gyro, accel, w, x, y, z, frames.GRAVITY, cfg.accel_gate * frames.GRAVITY, cfg.kp, cfg.ki,
                 cfg.bias_limit, float(cfg.gravity_average_s), out)
    return frames.canonical(out)


@njit(cache=True)
def _mahony_loop(dts, gyro, accel, w, x, y, z, g, gate, kp, ki, lim, tau, out):
    """Rows 1.. of ``out`` from the initial quaternion ``(w, x, y, z)``; ``gyro``/``accel``
    indexed ``[k][axis]`` (numpy arrays compiled, lists interpreted)."""
    bx = by = bz = 0.0
    fx, fy, fz = _rotate(w, x, y, z, accel[0][0], accel[0][1], accel[0][2])  # world-frame specific force average
    for k in range(1, out.shape[0]):
        dt = dts[k - 1]
        # predicted up direction in the sensor frame = R^T e_z (third row of R)
        ux, uy, uz = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z
        ax, ay, az = accel[k][0], accel[k][1], accel[k][2]
        if tau > 0.0:
            # the measured "up": the world-frame average, seen from the sensor (R^T f)
            wx, wy, wz = _rotate(w, x, y, z, ax, ay, az)
            alpha = min(dt / tau, 1.0)
            fx, fy, fz = fx + alpha * (wx - fx), fy + alpha * (wy - fy), fz + alpha * (wz - fz)
            ax, ay, az = _rotate(w, -x, -y, -z, fx, fy, fz)
        na = math.sqrt(ax * ax + ay * ay + az * az)
        gx, gy, gz = gyro[k][0], gyro[k][1], gyro[k][2]
        ox, oy, oz = gx - bx, gy - by, gz - bz
        if na > 1e-6:
            ax, ay, az = ax / na, ay / na, az / na
            ex, ey, ez = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
            weight = 1.0 / (1.0 + (abs(na - g) / gate) ** 2)
            c = ki * weight * dt
            bx = min(max(bx - c * ex, -lim), lim)
            by = min(max(by - c * ey, -lim), lim)
            bz = min(max(bz - c * ez, -lim), lim)
            kw = kp * weight
            ox, oy, oz = ox + kw * ex, oy + kw * ey, oz + kw * ez
        # exact quaternion integration of a constant body rate over dt
        rate = math.sqrt(ox * ox + oy * oy + oz * oz)
        theta = rate * dt
        if theta > 1e-12:
            sh = math.sin(0.5 * theta) / rate
            dw, dx, dy, dz = math.cos(0.5 * theta), ox * sh, oy * sh, oz * sh
        else:
            dw, dx, dy, dz = 1.0, 0.5 * ox * dt, 0.5 * oy * dt, 0.5 * oz * dt
        w, x, y, z = (w * dw - x * dx - y * dy - z * dz,
                      w * dx + x * dw + y * dz - z * dy,
                      w * dy - x * dz + y * dw + z * dx,
                      w * dz + x * dy - y * dx + z * dw)
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w, x, y, z


@njit(cache=True)
def _rotate(w, x, y, z, vx, vy, vz):
    """``R(q) v`` for a unit quaternion (w, x, y, z); ``R(q)^T v`` with (w, -x, -y, -z)."""
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


def initial_attitude(accel0: np.ndarray, yaw: float) -> np.ndarray:
    """Roll and pitch from a first accelerometer sample, heading from a known yaw (the phone's
    game rotation vector starts from an arbitrary heading; we start it at the true one)."""
    R = frames.yaw_rotation(np.asarray(yaw)) @ frames.gravity_from_accel(accel0)
    return frames.rotmat_to_quat(R)
