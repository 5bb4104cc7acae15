"""A velocity-command gait controller for position-controlled quadrupeds, the 1 kHz episode
runner that records ideal IMU signals, and :func:`simulate_sequence` for the generator.

The controller is the recipe DESIGN.md records as known to walk a Go2-sized model (no
learning): a phase clock per gait; stance feet, starting from their actual touchdown point,
move in the trunk frame at ``-(v + omega x r)`` so that the trunk moves at the commanded
velocity; swing feet travel to a Raibert foothold ``hip + v T_stance / 2 + k (v - v_cmd)``;
analytic 3-DoF leg inverse kinematics turns foot targets into joint targets for the position
actuators; a small clamped integral on the velocity error removes steady-state under-tracking;
the command is rate-limited. One addition was needed: stance joint targets are offset by the
deflection the robot's weight causes in the position servos (``ControllerParams.load_feedforward``);
without it the hip-abduction servos twist the trunk in yaw by ~3 deg at every diagonal load
change of a trot (yaw-rate swings of +-0.9 rad/s). A slow integral leveller tilts the
stance foot-height plane against the trunk's tilt (``level_gain``): on slopes the downhill
legs extend and the trunk stays within a few degrees of level (without it a Go2 walking
sideways across an 8 deg slope falls). Long stops switch to an all-feet-down stand
(stop-and-go); short ones step in place. Gaits: trot (default) and a 4-beat walk.

Timing (MuJoCo semantics, DESIGN.md): ``mj_step`` first evaluates the sensors for the current
state and then integrates, so after step ``k`` (which starts at ``t_k = k h``) ``sensordata``
describes the state at ``t_k``. The runner records it under ``t_k``; velocities (gyro, site
velocity) are then centred on ``t_k`` (:func:`center_velocities`), so that accelerometer, gyro,
pose and velocity of a row belong to the same instant and a strapdown integration of the
ideal IMU reproduces the ground truth to a millimetre over 10 s at 1 kHz.

Integrator: the bundled models use MuJoCo's semi-implicit ``Euler`` with no joint damping (the
servo damping is the actuators' ``kv``). ``implicitfast`` also walks, but its implicit damping
step makes the velocity change differ from ``h * qacc`` that the accelerometer reports, and the
strapdown check then drifts by ~0.8 m in 10 s.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from .. import frames
from .._numba import njit
from ..data.sequence import CANONICAL_RATE_HZ, ImuSequence, resample, validate
from ..errors import ConfigError, SimulationError
from .orientation_filter import mahony
from .robots import QuadrupedPhysics, RobotSpec, SceneParams, get_robot, ground_height, load_model

SIMULATOR = "xionet_sim.quadruped"
VERSION = "1"

PHYSICS_DT = 0.001
"""MuJoCo timestep of the bundled models, s (divides 1/200 s)."""
CONTROL_RATE_HZ = 200.0
"""Rate at which the controller recomputes joint targets (the physics runs at 1 kHz)."""
SETTLE_S = 0.6
"""Standing time before recording starts, s (the robot settles on its feet)."""
MAX_TILT_RAD = math.radians(50.0)
"""Trunk tilt beyond which the episode counts as a fall."""
FALL_CHECK_TICKS = 10
"""Fall detection runs every this many control ticks (20 Hz)."""
MIN_HEIGHT_FRACTION = 0.45
"""Trunk height above the feet, as a fraction of the standing height, below which it is a fall."""
IDLE_SPEED = 0.03
"""Command magnitude (m/s or rad/s) below which the robot counts as idle."""
TAIL_S = 0.05
"""Extra simulated time so that a jittered, resampled sequence still covers the duration, s."""
GROUND_PROBE_M = 5.0
"""Height from which the ground is probed by a downward ray when placing the robot, m."""
CONTACT_THRESHOLD_N = 1.0
"""Foot normal force above which a foot counts as in contact, N."""
WALK_SPEED_SCALE = 0.33
"""The 4-beat walk is slow: its command limits are this fraction of the trot's."""

GAITS = {
    # name: (phase offsets of the legs FL, FR, RL, RR; duty factor)
    "trot": ((0.0, 0.5, 0.5, 0.0), 0.5),
    "walk": ((0.0, 0.5, 0.75, 0.25), 0.75),  # 4-beat: FL, RR, FR, RL
}
# A pace (lateral pairs, offsets 0, 0.5, 0, 0.5) was tried with the same controller: it stays
# up but tracks badly (40-50 % short, yaw drift), since nothing here balances the roll about
# a lateral support line; it is left out until it has a balance term.


(P_LO, P_HI, P_RATE) = (0, 3, 6)
"""Offsets into ``GaitController._par`` (the controller's constants, one array for the compiled
tick) of the command limits and rate limits, 3 each; then single entries, then the 4 leg phase
offsets."""
(P_TAU, P_KI, P_IMAX, P_IDLE_DELAY, P_HEIGHT_TAU, P_RAIBERT, P_LEVEL_GAIN, P_LEVEL_LIM, P_LOAD_FF, P_WEIGHT, P_DUTY,
 P_PERIOD, P_SWING, P_HEIGHT, P_L1, P_L2) = range(9, 25)
P_OFFSETS = 25
P_SIZE = 29


@dataclass
class ControllerParams:
    """Gains and timing of the controller; defaults suit both bundled robots.

    Attributes:
        gait: one of :data:`GAITS`.
        period_s: gait cycle period; ``None`` takes the robot's default for the gait.
        swing_height_m: foot clearance at mid-swing; ``None`` takes the robot's default.
        raibert_gain: foothold correction per m/s of velocity error, s.
        velocity_ki: integral gain on the velocity error, 1/s.
        velocity_i_max: clamp of the integral term, m/s (and rad/s for yaw).
        velocity_tau_s: time constant of the velocity estimate's low-pass filter, s.
        height_tau_s: time constant with which stance feet return to the standing height, s.
        idle_stand_delay_s: idle time after which the robot stops stepping and stands.
        height_offset_m: change of the standing height (domain randomisation), m.
        level_gain: rate (1/s) at which the foot-height plane is tilted, in the trunk frame,
            against the trunk's tilt from the world vertical (an integral leveller: on a slope
            the downhill legs extend until the trunk is level).
        level_max_rad: clamp of that tilt.
        load_feedforward: offset stance joint targets by the deflection that carrying the
            robot's weight causes in the position servos (without it the abduction joints
            twist the trunk in yaw at every diagonal load change of a trot).
    """

    gait: str = "trot"
    period_s: float | None = None
    swing_height_m: float | None = None
    raibert_gain: float = 0.04
    velocity_ki: float = 1.0
    velocity_i_max: float = 0.2
    velocity_tau_s: float = 0.06
    height_tau_s: float = 0.05
    idle_stand_delay_s: float = 1.0
    height_offset_m: float = 0.0
    load_feedforward: bool = True
    level_gain: float = 0.5
    level_max_rad: float = 0.2


def leg_ik(p: np.ndarray, hips: np.ndarray, offsets: np.ndarray, knee_signs: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Joint angles (4, 3) that put each foot at ``p`` (4, 3), trunk frame.

    Geometry (see go2.xml): abduction about +x at ``hips``; the thigh joint sits ``offsets``
    to the side of it; thigh and calf (lengths ``l1``, ``l2``) pitch about +y. In the leg plane
    the foot is at ``x = -l1 sin q2 - l2 sin(q2 + q3)``, ``z = -l1 cos q2 - l2 cos(q2 + q3)``.
    Unreachable targets are clamped to the workspace boundary.
    """
    r = p - hips
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    L = np.sqrt(np.maximum(y * y + z * z - offsets * offsets, 1e-6))
    q1 = np.arctan2(z, y) - np.arctan2(-L, offsets)
    q1 = (q1 + np.pi) % (2.0 * np.pi) - np.pi
    c3 = (x * x + L * L - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    q3 = knee_signs * np.arccos(np.clip(c3, -1.0, 0.9995))
    gamma = np.arctan2(l2 * np.sin(q3), l1 + l2 * np.cos(q3))
    q2 = np.arctan2(-x, L) - gamma
    return np.stack([q1, q2, q3], axis=1)


def leg_fk(q: np.ndarray, hips: np.ndarray, offsets: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Foot positions (4, 3) in the trunk frame for joint angles ``q`` (4, 3); inverse of
    :func:`leg_ik` (used by tests against MuJoCo's own kinematics)."""
    q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2]
    x = -l1 * np.sin(q2) - l2 * np.sin(q2 + q3)
    zl = -l1 * np.cos(q2) - l2 * np.cos(q2 + q3)
    c, s = np.cos(q1), np.sin(q1)
    y = offsets * c - zl * s
    z = offsets * s + zl * c
    return hips + np.stack([x, y, z], axis=1)


class GaitController:
    """Velocity-command controller; call :meth:`update` at :data:`CONTROL_RATE_HZ`.

    Written for speed: a tick is one compiled call (:func:`_tick`, numba when installed) on the
    controller's state arrays and MjData's buffers, ~3 us against 5 MuJoCo steps of ~12 us
    each (~45 us interpreted, without numba).
    """

    def __init__(self, spec: RobotSpec, params: ControllerParams | None = None):
        self.spec = spec
        self.params = p = params or ControllerParams()
        if p.gait not in GAITS:
            raise ConfigError(f"field 'gait': unknown gait '{p.gait}', expected one of {sorted(GAITS)}")
        offsets, duty = GAITS[p.gait]
        self.offsets = np.array(offsets)
        g = spec.gait
        default_period = {"trot": g.trot_period_s, "walk": g.walk_period_s}[p.gait]
        self.period = p.period_s or default_period
        self.height = spec.standing_height + p.height_offset_m
        self.hips = np.array([leg.hip for leg in spec.legs])
        self.abd = np.array([leg.abduction_offset for leg in spec.legs])
        self.knee = np.array([leg.knee_sign for leg in spec.legs], dtype=float)
        self.nominal = self.hips + np.stack([np.zeros(4), self.abd, np.full(4, -self.height)], axis=1)
        # everything else the tick needs, in one array (read-only after construction)
        scale = WALK_SPEED_SCALE if p.gait == "walk" else 1.0
        par = np.zeros(P_SIZE)
        par[P_LO:P_LO + 3] = (g.min_vx * scale, -g.max_vy * scale, -g.max_yaw_rate * scale)
        par[P_HI:P_HI + 3] = (g.max_vx * scale, g.max_vy * scale, g.max_yaw_rate * scale)
        par[P_RATE:P_RATE + 3] = (g.max_accel, g.max_accel, g.max_yaw_accel)
        par[P_OFFSETS:P_OFFSETS + 4] = self.offsets
        for index, value in ((P_TAU, p.velocity_tau_s), (P_KI, p.velocity_ki), (P_IMAX, p.velocity_i_max),
                             (P_IDLE_DELAY, p.idle_stand_delay_s), (P_HEIGHT_TAU, p.height_tau_s),
                             (P_RAIBERT, p.raibert_gain), (P_LEVEL_GAIN, p.level_gain),
                             (P_LEVEL_LIM, math.tan(p.level_max_rad)), (P_LOAD_FF, float(p.load_feedforward)),
                             (P_WEIGHT, spec.mass * 9.81), (P_DUTY, duty), (P_PERIOD, self.period),
                             (P_SWING, p.swing_height_m or g.swing_height_m), (P_HEIGHT, self.height),
                             (P_L1, spec.thigh_length), (P_L2, spec.calf_length)):
            par[index] = value
        self._par = par
        self.reset()

    # -- state
    def reset(self, phys: QuadrupedPhysics | None = None) -> None:
        """Back to standing on the nominal footholds; ``phys`` (when given) caches the servo
        gains, which domain randomisation may have changed."""
        self._kp = phys.actuator_kp().copy() if phys is not None else None
        # the state, as arrays the compiled tick updates in place
        self._clock = np.array([0.0, 1.0, 1e9])  # gait phase, standing (1/0), idle time (s)
        self.targets = self.nominal.copy()  # (4, 3) foot targets, trunk frame
        self.lift = self.nominal.copy()  # (4, 3) where each swing started
        self.in_stance = np.ones(4, dtype=bool)
        self.v_filt = np.zeros(3)  # low-passed measured (vx, vy, yaw rate), trunk frame
        self.integral = np.zeros(3)  # velocity-error integral
        self.command = np.zeros(3)  # the rate-limited command
        self.level = np.zeros(2)  # leveller's height-plane slopes

    @property
    def phase(self) -> float:
        return float(self._clock[0])

    @property
    def standing(self) -> bool:
        """True while all four feet stand (the gait clock is frozen)."""
        return bool(self._clock[1])

    @property
    def idle_time(self) -> float:
        return float(self._clock[2])

    def standing_joint_angles(self) -> np.ndarray:
        return leg_ik(self.nominal, self.hips, self.abd, self.knee, self.spec.thigh_length, self.spec.calf_length)

    def leg_phases(self) -> np.ndarray:
        return (self.phase + self.offsets) % 1.0

    # -- one control tick
    def update(self, phys: QuadrupedPhysics, target_cmd, dt: float) -> np.ndarray:
        """Advance the gait by ``dt`` towards the commanded (vx, vy, yaw rate) in the trunk
        frame, write joint targets into ``phys`` and return the rate-limited command."""
        kp = self._kp if self._kp is not None else phys.actuator_kp()
        xmat, xpos, qvel, root, site_xpos, feet, ctrl, actuators = phys.controller_views()
        _tick(np.asarray(target_cmd, dtype=float), float(dt), self._par, self._clock, self.command, self.v_filt,
              self.integral, self.level, self.in_stance, self.targets, self.lift, self.nominal, self.hips, self.abd,
              self.knee, kp, xmat, xpos, qvel, root, site_xpos, feet, ctrl, actuators)
        return self.command.copy()

    @property
    def foot_targets(self) -> np.ndarray:
        """(4, 3) current foot targets in the trunk frame, m."""
        return self.targets.copy()


@njit(cache=True)
def _tick(target, dt, par, clock, command, vf, integ, level, in_stance, tg, lift, nominal, hips, abd, knee, kp, xmat,
          xpos, qvel, root, site_xpos, feet, ctrl, actuators):
    """One control tick of :class:`GaitController` (see the module docstring for the recipe):
    clamp and rate-limit the command, filter the measured trunk velocity, integrate the
    velocity error, advance the gait clock (touchdown from the actual foot position; a long
    idle freezes it with all feet down), level, then :func:`_legs`. The state arrays
    (``clock``, ``command``, ``vf``, ``integ``, ``level``, ``in_stance``, ``tg``, ``lift``)
    are updated in place; ``xmat``/``xpos``/``qvel``/``site_xpos`` are MjData's buffers
    (trunk rotation and origin, free-joint velocity at ``root``, foot sites ``feet``)."""
    # clamp to the robot's limits, then rate-limit
    cmd = np.empty(3)
    idle = True
    for j in range(3):
        want = min(max(target[j], par[P_LO + j]), par[P_HI + j])
        step = par[P_RATE + j] * dt
        c = command[j] + min(max(want - command[j], -step), step)
        cmd[j] = c
        idle = idle and abs(c) < IDLE_SPEED
    command[:] = cmd
    # measured velocity in the trunk frame: R^T v (R = world from trunk)
    r00, r01, r10, r11, r20, r21, r22 = xmat[0], xmat[1], xmat[3], xmat[4], xmat[6], xmat[7], xmat[8]
    v0, v1, v2 = qvel[root], qvel[root + 1], qvel[root + 2]
    meas = (v0 * r00 + v1 * r10 + v2 * r20, v0 * r01 + v1 * r11 + v2 * r21, qvel[root + 5])
    a = dt / (par[P_TAU] + dt)
    standing = clock[1] != 0.0
    i_max = par[P_IMAX]
    for j in range(3):
        vf[j] += a * (meas[j] - vf[j])
        if standing:
            integ[j] = 0.0
        else:
            integ[j] = min(max(integ[j] + par[P_KI] * (cmd[j] - vf[j]) * dt, -i_max), i_max)
    clock[2] = clock[2] + dt if idle else 0.0
    vx, vy, wz = cmd[0] + integ[0], cmd[1] + integ[1], cmd[2] + integ[2]

    if standing and not idle:
        standing = False
    duty = par[P_DUTY]
    stance = np.ones(4, dtype=np.bool_)
    ph = np.zeros(4)
    if not standing:
        clock[0] = (clock[0] + dt / par[P_PERIOD]) % 1.0
        touchdown = False
        for i in range(4):
            ph[i] = (clock[0] + par[P_OFFSETS + i]) % 1.0
            stance[i] = ph[i] < duty
            touchdown = touchdown or (stance[i] and not in_stance[i])
        if touchdown:
            # stance starts from the actual touchdown point (foot site in the trunk frame)
            for i in range(4):
                if stance[i] and not in_stance[i]:
                    f = feet[i]
                    d0, d1, d2 = site_xpos[f, 0] - xpos[0], site_xpos[f, 1] - xpos[1], site_xpos[f, 2] - xpos[2]
                    for j in range(3):
                        tg[i, j] = d0 * xmat[j] + d1 * xmat[3 + j] + d2 * xmat[6 + j]
            if clock[2] > par[P_IDLE_DELAY]:
                # a swing just ended: freeze the clock with every foot on the ground
                standing = True
                stance[:] = True
        for i in range(4):
            if in_stance[i] and not stance[i]:
                lift[i] = tg[i]
    in_stance[:] = stance
    clock[1] = 1.0 if standing else 0.0

    k_h = min(1.0, dt / par[P_HEIGHT_TAU])
    half = 0.5 * duty * par[P_PERIOD]
    rx = par[P_RAIBERT] * (vf[0] - cmd[0])
    ry = par[P_RAIBERT] * (vf[1] - cmd[1])
    n_st = 0
    for i in range(4):
        n_st += stance[i]
    load = par[P_WEIGHT] / max(n_st, 1) if par[P_LOAD_FF] != 0.0 else 0.0
    # integral leveller: the world up direction in the trunk frame is r2; its x, y parts are
    # the trunk's pitch and roll from level
    lim = par[P_LEVEL_LIM]
    level[0] = min(max(level[0] + par[P_LEVEL_GAIN] * r20 * dt, -lim), lim)
    level[1] = min(max(level[1] + par[P_LEVEL_GAIN] * r21 * dt, -lim), lim)
    _legs(stance, ph, tg, lift, nominal, hips, abd, knee, kp, ctrl, actuators, vx, vy, wz, dt, k_h, par[P_HEIGHT],
          level[0], level[1], half, rx, ry, duty, par[P_SWING], par[P_L1], par[P_L2], r20, r21, r22, load)


@njit(cache=True)
def _legs(stance, ph, tg, lift, nominal, hips, abd, knee, kp, ctrl, actuators, vx, vy, wz, dt, k_h, h, lv0, lv1, half,
          rx, ry, duty, swing_height, l1, l2, r20, r21, r22, load):
    """The per-leg part of :func:`_tick`: move each foot target (stance feet
    at ``-(v + omega x r)``, lowered onto the levelled height plane; swing feet along a smooth
    step towards the Raibert foothold), solve its IK, offset stance legs by the load
    deflection (``load`` > 0) and write the 12 joint targets into ``ctrl[actuators]``.
    ``tg`` (4, 3) is updated in place."""
    for i in range(4):
        x, y, z = tg[i, 0], tg[i, 1], tg[i, 2]
        if stance[i]:
            x, y = x - (vx - wz * y) * dt, y - (vy + wz * x) * dt
            z += (-h + lv0 * x + lv1 * y - z) * k_h
        else:
            si = min(max((ph[i] - duty) / (1.0 - duty), 0.0), 1.0)
            nx, ny = nominal[i, 0], nominal[i, 1]
            fx = nx + (vx - wz * ny) * half + rx
            fy = ny + (vy + wz * nx) * half + ry
            b = si * si * (3.0 - 2.0 * si)
            lx, ly, lz = lift[i, 0], lift[i, 1], lift[i, 2]
            x = lx + (fx - lx) * b
            y = ly + (fy - ly) * b
            z_end = -h + lv0 * fx + lv1 * fy
            z = lz + (z_end - lz) * b + swing_height * 0.5 * (1.0 - math.cos(2.0 * math.pi * si))
        tg[i, 0], tg[i, 1], tg[i, 2] = x, y, z
        q1, q2, q3 = _leg_ik_scalar(x - hips[i, 0], y - hips[i, 1], z - hips[i, 2], abd[i], knee[i], l1, l2)
        if stance[i] and load != 0.0:
            # load feed-forward: offset the targets by the servo deflection tau / kp under the
            # joint torques tau = -J_z^T F that balance a vertical ground reaction F = load
            # (J_z: d(foot world z)/dq)
            j1, j2, j3 = _vertical_jacobian(q1, q2, q3, abd[i], l1, l2, r20, r21, r22)
            q1, q2, q3 = q1 - j1 * load / kp[i, 0], q2 - j2 * load / kp[i, 1], q3 - j3 * load / kp[i, 2]
        ctrl[actuators[3 * i]] = q1
        ctrl[actuators[3 * i + 1]] = q2
        ctrl[actuators[3 * i + 2]] = q3


@njit(cache=True)
def _leg_ik_scalar(x, y, z, off, knee, l1, l2):
    """:func:`leg_ik` for one leg, foot relative to its hip, in scalar floats."""
    L = math.sqrt(max(y * y + z * z - off * off, 1e-6))
    q1 = math.atan2(z * off + y * L, y * off - z * L)
    c3 = (x * x + L * L - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    q3 = knee * math.acos(min(max(c3, -1.0), 0.9995))
    q2 = math.atan2(-x, L) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
    return q1, q2, q3


@njit(cache=True)
def _vertical_jacobian(q1, q2, q3, off, l1, l2, r20, r21, r22):
    """d(foot world z)/dq for one leg: the analytic derivative of :func:`leg_fk` projected
    on the world vertical (``r2*`` = last row of the world-from-trunk rotation)."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
    zl = -l1 * c2 - l2 * c23
    # d/dq1: (0, -off s1 - zl c1, off c1 - zl s1)
    j1 = r21 * (-off * s1 - zl * c1) + r22 * (off * c1 - zl * s1)
    # d/dq2, d/dq3: (dx, -dzl s1, dzl c1)
    dx2, dzl2 = -l1 * c2 - l2 * c23, l1 * s2 + l2 * s23
    dx3, dzl3 = -l2 * c23, l2 * s23
    j2 = r20 * dx2 + (-r21 * s1 + r22 * c1) * dzl2
    j3 = r20 * dx3 + (-r21 * s1 + r22 * c1) * dzl3
    return j1, j2, j3


# ---- episodes -----------------------------------------------------------------------------

@dataclass
class Episode:
    """Ideal physics-rate record of one episode (row ``k`` = the state at ``t[k]``).

    ``sensordata`` is MuJoCo's whole sensor vector per physics step; use
    :meth:`channel` with a sensor name (``imu_accel``, ``trunk_pos``, ...) to read a column group.
    ``command`` is the rate-limited command the controller followed (trunk frame).
    """

    t: np.ndarray
    sensordata: np.ndarray
    command: np.ndarray
    standing: np.ndarray
    slices: dict

    def channel(self, name: str) -> np.ndarray:
        return self.sensordata[:, self.slices[name]]


@dataclass
class Simulator:
    """A robot in a scene with its controller, ready to run episodes."""

    spec: RobotSpec
    phys: QuadrupedPhysics
    controller: GaitController

    @classmethod
    def build(cls, robot: str | RobotSpec, scene: SceneParams | None = None, params: ControllerParams | None = None):
        spec = get_robot(robot) if isinstance(robot, str) else robot
        model = load_model(spec, scene)
        if abs(model.opt.timestep - PHYSICS_DT) > 1e-12:
            raise ConfigError(f"{spec.mjcf}: field 'option/timestep': expected {PHYSICS_DT} s, got {model.opt.timestep}")
        return cls(spec, QuadrupedPhysics(spec, model), GaitController(spec, params))

    @property
    def substeps(self) -> int:
        return round(1.0 / (CONTROL_RATE_HZ * PHYSICS_DT))

    def reset(self) -> None:
        """Put the robot standing over the origin, feet on the ground, and let it settle."""
        m, d, phys, ctl = self.phys.model, self.phys.data, self.phys, self.controller
        mujoco.mj_resetData(m, d)
        q0 = ctl.standing_joint_angles()
        d.qpos[phys.joint_qpos] = q0.ravel()
        d.qpos[phys.root_qpos + 2] = 2.0 * GROUND_PROBE_M  # robot out of the way of the ground probe
        mujoco.mj_kinematics(m, d)
        ground = max(ground_height(m, d, x, y) for x, y in ctl.nominal[:, :2])
        d.qpos[phys.root_qpos + 2] = ground + ctl.height + self.spec.foot_radius + 0.003
        phys.set_joint_targets(q0)
        mujoco.mj_forward(m, d)
        ctl.reset(phys)
        zero = np.zeros(3)
        for _ in range(round(SETTLE_S * CONTROL_RATE_HZ)):
            ctl.update(phys, zero, 1.0 / CONTROL_RATE_HZ)
            mujoco.mj_step(m, d, self.substeps)
        self.check_fall(0.0)

    def check_fall(self, t: float) -> None:
        """Raise SimulationError when the trunk tilts or sinks beyond the fall limits."""
        up_z = float(self.phys.trunk_rotmat()[2, 2])  # cos(tilt)
        feet_z = self.phys.foot_positions_world()[:, 2].tolist()
        height = float(self.phys.trunk_position()[2]) - sum(feet_z) / len(feet_z)
        if up_z < math.cos(MAX_TILT_RAD) or height < MIN_HEIGHT_FRACTION * self.controller.height:
            tilt = math.degrees(math.acos(min(max(up_z, -1.0), 1.0)))
            raise SimulationError(
                f"{self.spec.name}: fell at t={t:.2f} s (tilt {tilt:.0f} deg, trunk {height:.3f} m above the feet; "
                f"limits {math.degrees(MAX_TILT_RAD):.0f} deg, {MIN_HEIGHT_FRACTION * self.controller.height:.3f} m)"
            )

    def run(self, schedule, duration: float) -> Episode:
        """Follow ``schedule`` (t -> command) for ``duration`` s, recording every physics step.

        The controller runs every ``substeps`` physics steps; each ``mj_step`` is followed by
        a copy of ``sensordata``, which then describes the state at the start of that step.
        Raises :class:`SimulationError` on a fall (checked every FALL_CHECK_TICKS control ticks).
        """
        m, d, phys, ctl = self.phys.model, self.phys.data, self.phys, self.controller
        sub = self.substeps
        ticks = round(duration * CONTROL_RATE_HZ)
        n = ticks * sub
        sens = np.empty((n, m.nsensordata))
        cmds = np.empty((ticks, 3))
        standing = np.empty(ticks, dtype=bool)
        dt_c = 1.0 / CONTROL_RATE_HZ
        step = mujoco.mj_step
        sd = d.sensordata
        k = 0
        for i in range(ticks):
            t = i * dt_c
            cmds[i] = ctl.update(phys, schedule(t), dt_c)
            standing[i] = ctl.standing
            for _ in range(sub):
                step(m, d)
                sens[k] = sd
                k += 1
            if i % FALL_CHECK_TICKS == 0:
                self.check_fall(t)
        step(m, d)
        center_velocities(sens, d.sensordata, phys)
        t_phys = np.arange(n) * PHYSICS_DT
        return Episode(t_phys, sens, np.repeat(cmds, sub, axis=0), np.repeat(standing, sub), dict(phys._slices))


def center_velocities(sens: np.ndarray, next_row: np.ndarray, phys: QuadrupedPhysics) -> None:
    """Put angular rates and linear velocities on the same instants as poses and accelerations.

    MuJoCo's semi-implicit Euler step is a leapfrog: ``v_{k+1} = v_k + h a_k`` then
    ``x_{k+1} = x_k + h v_{k+1}`` (rotations likewise with ``omega_{k+1}``), so the velocity it
    holds lags the pose by half a step. The velocity *at* ``t_k`` is ``(v_k + v_{k+1}) / 2``;
    without this, a strapdown integration of the recorded gyro and accelerometer drifts by
    ~10 cm in 10 s of trotting (rectified half-step attitude lag); with it, millimetres.
    ``next_row`` is the sensor vector of the step after the last recorded one.
    """
    for mount in phys.MOUNTS:
        for kind in ("gyro", "linvel"):
            sl = phys.sensor_slice(f"{mount}_{kind}")
            block = sens[:, sl]
            block[:-1] = 0.5 * (block[:-1] + block[1:])
            block[-1] = 0.5 * (block[-1] + next_row[sl])


# ---- domain randomisation and the generator entry point -----------------------------------

@dataclass
class Randomization:
    """One episode's draw of the randomised quantities (all SI; angles in rad).

    Attributes:
        terrain, friction, roughness_m, slope_rad: the ground (see ``SceneParams``).
        payload_kg, payload_pos: extra mass rigidly on the trunk and its position (trunk frame).
        imu_rotvec: small rotation of the actual IMU frame from the nominal mount site.
        imu_lever_m: offset of the actual IMU from the nominal mount site (site frame).
        kp_scale: relative change of every joint servo's stiffness and damping.
        period_scale: relative change of the gait period.
        gait: the gait of the episode.
    """

    terrain: str = "flat"
    friction: float = 0.9
    roughness_m: float = 0.0
    slope_rad: float = 0.0
    terrain_seed: int = 0
    payload_kg: float = 0.0
    payload_pos: tuple = (0.0, 0.0, 0.0)
    imu_rotvec: tuple = (0.0, 0.0, 0.0)
    imu_lever_m: tuple = (0.0, 0.0, 0.0)
    kp_scale: float = 1.0
    period_scale: float = 1.0
    gait: str = "trot"


TERRAIN_WEIGHTS = {"flat": 0.5, "rough": 0.3, "slope": 0.2}
FRICTION_RANGE = (0.5, 1.1)
ROUGHNESS_RANGE_M = (0.005, 0.02)
SLOPE_MAX_RAD = math.radians(8.0)
IMU_MISALIGN_SIGMA_RAD = math.radians(1.0)
IMU_LEVER_MAX_M = 0.005
PERIOD_SCALE_RANGE = (0.9, 1.1)
WALK_PROBABILITY = 0.2


def draw_randomization(spec: RobotSpec, rng: np.random.Generator, terrain: str = "random", gait: str = "random") -> Randomization:
    """Domain randomisation from ``rng`` (the ranges are the module constants above)."""
    if terrain == "random":
        names = list(TERRAIN_WEIGHTS)
        terrain = str(rng.choice(names, p=[TERRAIN_WEIGHTS[n] for n in names]))
    if gait == "random":
        # the 4-beat walk has no centre-of-mass shift: on slopes it tips over, so it is drawn
        # on flat and rough ground only
        walk = rng.random() < WALK_PROBABILITY
        gait = "walk" if walk and terrain != "slope" else "trot"
    trunk_half = 0.1 if spec.name == "go2" else 0.15
    return Randomization(
        terrain=terrain,
        friction=float(rng.uniform(*FRICTION_RANGE)),
        roughness_m=float(rng.uniform(*ROUGHNESS_RANGE_M)) if terrain == "rough" else 0.0,
        slope_rad=float(rng.uniform(-SLOPE_MAX_RAD, SLOPE_MAX_RAD)) if terrain == "slope" else 0.0,
        terrain_seed=int(rng.integers(2**31)),
        payload_kg=float(rng.uniform(0.0, spec.payload_max_kg)),
        payload_pos=(float(rng.uniform(-trunk_half, trunk_half)), float(rng.uniform(-0.03, 0.03)), 0.0),
        imu_rotvec=tuple(float(v) for v in IMU_MISALIGN_SIGMA_RAD * rng.standard_normal(3)),
        imu_lever_m=tuple(float(v) for v in rng.uniform(-IMU_LEVER_MAX_M, IMU_LEVER_MAX_M, 3)),
        kp_scale=float(rng.uniform(*spec.kp_scale_range)),
        period_scale=float(rng.uniform(*PERIOD_SCALE_RANGE)),
        gait=gait,
    )


def apply_randomization(sim: Simulator, rnd: Randomization, mount: str) -> None:
    """Write payload, servo gains and the actual IMU mounting pose into the model."""
    m, phys = sim.phys.model, sim.phys
    if phys.payload_id >= 0:
        m.body_mass[phys.payload_id] = max(rnd.payload_kg, 1e-3)
        side = 0.05  # payload treated as a 5 cm cube for its inertia
        m.body_inertia[phys.payload_id] = max(rnd.payload_kg, 1e-3) * side**2 / 6.0
        top = m.body_pos[phys.payload_id, 2]
        m.body_pos[phys.payload_id] = (rnd.payload_pos[0], rnd.payload_pos[1], top)
    ids = phys.actuator_ids
    m.actuator_gainprm[ids, 0] *= rnd.kp_scale
    m.actuator_biasprm[ids, 1] *= rnd.kp_scale
    m.actuator_biasprm[ids, 2] *= rnd.kp_scale
    site = phys.site_ids[phys.mount_site(mount)]
    q_nom = m.site_quat[site].copy()
    R_nom = frames.quat_to_rotmat(q_nom)
    m.site_pos[site] += R_nom @ np.asarray(rnd.imu_lever_m)
    m.site_quat[site] = frames.quat_multiply(q_nom, frames.rotmat_to_quat(frames.so3_exp(np.asarray(rnd.imu_rotvec))))
    mujoco.mj_setConst(m, phys.data)


def episode_to_sequence(ep: Episode, name: str, mount: str, imu_model, meta: dict, source: dict) -> ImuSequence:
    """Pass the ideal signals through the IMU model and pick ground truth at its true instants."""
    reading = imu_model.measure(ep.t, ep.channel(f"{mount}_gyro"), ep.channel(f"{mount}_accel"))
    idx = reading.index
    touch = np.stack([ep.sensordata[idx, sl.start] for key, sl in ep.slices.items() if key.endswith("_touch")], axis=1)
    gt_q = frames.canonical(frames.normalize(ep.channel(f"{mount}_quat")[idx]))
    # the robot's own attitude estimate (an onboard AHRS: gyro + accelerometer, no heading aid),
    # the non-ground-truth attitude a network-only pipeline uses at test time
    device_q = mahony(reading.t, reading.gyro, reading.accel, gt_q[0])
    extras = {
        "trunk_p": ep.channel("trunk_pos")[idx],
        "trunk_q": frames.canonical(frames.normalize(ep.channel("trunk_quat")[idx])),
        "contacts": touch > CONTACT_THRESHOLD_N,
        "command": ep.command[idx],
        # the error model's true biases, sensor frame (the EuRoC reader's names)
        "gt_gyro_bias": reading.truth["gyro_bias"],
        "gt_accel_bias": reading.truth["accel_bias"],
    }
    return ImuSequence(
        name=name, t=reading.t, gyro=reading.gyro, accel=reading.accel, platform="quadruped",
        gt_p=ep.channel(f"{mount}_pos")[idx], gt_q=gt_q, gt_v=ep.channel(f"{mount}_linvel")[idx],
        device_q=device_q, extras=extras, meta=meta, source=source,
    )


@dataclass
class SimOptions:
    """Options of :func:`simulate_sequence` (the generator passes them as a dict).

    Attributes:
        scenario: a family of :func:`xionet_sim.sim.scenarios.list_families`.
        terrain: "flat", "rough", "slope" or "random" (weighted draw).
        gait: "trot", "walk" or "random" (trot, sometimes walk).
        mount: "imu" (the robot's own IMU site) or "phone" (the phone-mount site).
        randomize: False keeps every domain-randomised quantity at its nominal value.
        name: sequence name; default ``<robot>_<seed>``.
    """

    scenario: str = "mixed"
    terrain: str = "random"
    gait: str = "random"
    mount: str = "imu"
    randomize: bool = True
    name: str | None = None


def check_options(platform: str, options: dict) -> SimOptions:
    """The options as :class:`SimOptions`, or ConfigError naming the bad field (the generator
    calls this before any simulation, and benchmark suites when they are loaded)."""
    from ..config import from_dict
    from .robots import TERRAINS
    from .scenarios import list_families

    get_robot(platform)
    opts = from_dict(SimOptions, dict(options or {}), "simulate_sequence options")
    choices = {"scenario": list_families(), "terrain": (*TERRAINS, "random"), "gait": (*GAITS, "random"),
               "mount": QuadrupedPhysics.MOUNTS}
    for key, allowed in choices.items():
        if getattr(opts, key) not in allowed:
            raise ConfigError(f"options: field '{key}' is {getattr(opts, key)!r}, expected one of {', '.join(allowed)}")
    return opts


def simulate_sequence(platform: str, duration: float, seed: int, imu: str = "mems", options: dict | None = None) -> ImuSequence:
    """One validated 200 Hz quadruped sequence (the generator's entry point).

    Ground truth is that of the actual (randomly mis-mounted) IMU frame: ``gt_p``, ``gt_q``,
    ``gt_v`` at the IMU, world frame; ``body_p``/``body_q`` are left empty so that the IMU is
    the odometry target; the trunk pose is in ``extras["trunk_p"]``/``["trunk_q"]``. A fall
    raises :class:`SimulationError`. A preset whose native rate is not 200 Hz is simulated at
    its rate and then resampled to 200 Hz, as real data would be.
    """
    from ..config import from_dict
    from .imu import ImuModel, get_preset
    from .scenarios import CommandLimits, make_schedule

    opts = from_dict(SimOptions, dict(options or {}), "simulate_sequence options")
    spec = get_robot(platform)
    root = np.random.SeedSequence(int(seed))
    rng_dr, rng_sched, rng_imu = (np.random.default_rng(s) for s in root.spawn(3))
    if opts.randomize:
        rnd = draw_randomization(spec, rng_dr, opts.terrain, opts.gait)
    else:
        rnd = Randomization(terrain="flat" if opts.terrain == "random" else opts.terrain,
                            gait="trot" if opts.gait == "random" else opts.gait)
    scene = SceneParams(rnd.terrain, rnd.friction, max(rnd.roughness_m, 1e-4), rnd.slope_rad, rnd.terrain_seed)
    g = spec.gait
    base_period = {"trot": g.trot_period_s, "walk": g.walk_period_s}.get(rnd.gait, g.trot_period_s)
    params = ControllerParams(gait=rnd.gait, period_s=base_period * rnd.period_scale)
    sim = Simulator.build(spec, scene, params)
    apply_randomization(sim, rnd, opts.mount)
    sim.reset()
    scale = WALK_SPEED_SCALE if rnd.gait == "walk" else 1.0
    schedule = make_schedule(opts.scenario, duration, rng_sched, CommandLimits.from_gait(g, scale))
    ep = sim.run(schedule, duration + TAIL_S)
    imu_spec = get_preset(imu)
    name = opts.name or f"{spec.name}_{int(seed):06d}"
    meta = {
        "robot": spec.name,
        "imu_preset": imu,
        "imu_mount": opts.mount,
        "scenario": opts.scenario,
        "gait": rnd.gait,
        "gait_period_s": sim.controller.period,
        "randomization": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(rnd).items()},
        "ground_truth": "IMU frame (actual mounting pose); trunk pose in extras trunk_p/trunk_q",
        "device_q": "Mahony gyro+accel filter on the noisy IMU, initial attitude = true attitude, no heading aid",
        "native_rate_hz": float(imu_spec.rate_hz),
    }
    source = {"simulator": SIMULATOR, "seed": int(seed), "version": VERSION, "physics_dt": PHYSICS_DT}
    seq = episode_to_sequence(ep, name, opts.mount, ImuModel(imu_spec, rng_imu), meta, source)
    if abs(imu_spec.rate_hz - CANONICAL_RATE_HZ) > 1e-9 or imu_spec.timestamp_jitter > 0:
        seq = resample(seq, CANONICAL_RATE_HZ)
    n_out = round(duration * CANONICAL_RATE_HZ) + 1
    return validate(seq.slice(0, n_out), where=name)
