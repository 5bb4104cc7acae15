"""The velocity-command gait controller for position-controlled quadrupeds: its parameters,
its compiled control tick and the analytic leg kinematics (the episode runner that drives it
is :mod:`xionet_sim.sim.quadruped`).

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
sideways across an 8 deg slope falls). Proportional and rate terms on the same plane
(``attitude_kp``, ``attitude_kd``) keep the trot up at the ~0.42 s cycle that a real Go1's
trunk IMU implies (the recipe's ~0.36 s was the longest that the leveller alone held); above
``GaitDefaults.period_knee_speed`` the cycle shortens with speed. Stance legs extend by a few
millimetres through mid-stance (``stance_bob_m``, fading out towards the top speed), the
vertical bounce of a real trot. Long stops switch to an all-feet-down stand
(stop-and-go); short ones step in place. Gaits: trot (default) and a 4-beat walk.

Constants are SI; the command limits are the robot's (``robots.GaitDefaults``), read through
:func:`command_limits`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._numba import njit
from ..errors import ConfigError
from .robots import GaitDefaults, QuadrupedPhysics, RobotSpec
from .scenarios import CommandLimits

CONTROL_RATE_HZ = 200.0
"""Rate at which the controller recomputes joint targets, Hz (the physics runs at 1 kHz)."""
IDLE_SPEED = 0.03
"""Command magnitude (m/s or rad/s) below which the robot counts as idle."""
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
 P_PERIOD, P_SWING, P_HEIGHT, P_L1, P_L2, P_TOUCHDOWN, P_ATT_KP, P_ATT_KD, P_FAST_RATIO, P_KNEE_SPEED,
 P_TOP_SPEED, P_BOB) = range(9, 32)
P_OFFSETS = 32
P_SIZE = 36


def command_limits(gait_defaults: GaitDefaults, gait: str = "trot") -> CommandLimits:
    """The command bounds and rate limits of ``gait`` for a robot's ``GaitDefaults``: the
    robot's own (trot) limits, scaled by :data:`WALK_SPEED_SCALE` for the walk. The
    controller clamps to these and the scenario schedules are drawn within them."""
    return CommandLimits.from_gait(gait_defaults, WALK_SPEED_SCALE if gait == "walk" else 1.0)


@dataclass
class ControllerParams:
    """Gains and timing of the controller; defaults suit both bundled robots.

    Attributes:
        gait: one of :data:`GAITS`.
        period_s: gait cycle period; ``None`` takes the robot's default for the gait.
        swing_height_m: foot clearance at mid-swing; ``None`` takes the robot's default.
        touchdown_speed_mps: downward speed of the planned swing at its end, m/s. A swing
            that ends at rest puts the foot down without an impact; real trotting controllers
            (and their position servos' lag) land it at a few tenths of a metre per second,
            and the impact is most of what a trunk IMU sees above 10 Hz.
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
        attitude_kp, attitude_kd: proportional (per unit tilt) and rate (s) terms added to
            the leveller's foot-height plane. The leveller alone is too slow to stop the trot's
            roll rocking from growing once a cycle is longer than ~0.4 s. The gains trade
            hops against falls (Go2; hops in 25 s forward trots on seeds 200-215, flat and
            rough; falls in 60 s default sequences on seeds 1000-1049). At a 0.46 s cycle,
            kp 1.0 / kd 0.05 hopped in 8 of 32 trots (roll +-15 deg, the trunk 5-10 cm up,
            mostly on friction ~0.5); kp 0.5 / kd 0.02 hopped in none but fell in 4 of 50.
            At 0.42 s, kp 0.5 / kd 0.02 hops in 1 of 32 and falls in 1 of 50 (the previous
            controller at 0.36 s: 0 of 32, 4 of 50).
        stance_bob_m: how far a stance leg extends at mid-stance beyond the standing height,
            m; ``None`` takes the robot's default. The trunk rises over each step and falls
            onto the next diagonal pair, the bounce a trunk IMU sees on real trots (a level,
            constant-height trunk gives |accel| peaks a third too low). It fades out
            linearly between ``GaitDefaults.period_knee_speed`` and the top speed, where the
            shorter cycle and the bounce together made the trunk hop.
    """

    gait: str = "trot"
    period_s: float | None = None
    swing_height_m: float | None = None
    touchdown_speed_mps: float = 0.3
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
    attitude_kp: float = 0.5
    attitude_kd: float = 0.02
    stance_bob_m: float | None = None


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
        self.period = p.period_s or g.period_for(p.gait)
        self.height = spec.standing_height + p.height_offset_m
        self.hips = np.array([leg.hip for leg in spec.legs])
        self.abd = np.array([leg.abduction_offset for leg in spec.legs])
        self.knee = np.array([leg.knee_sign for leg in spec.legs], dtype=float)
        self.nominal = self.hips + np.stack([np.zeros(4), self.abd, np.full(4, -self.height)], axis=1)
        # everything else the tick needs, in one array (read-only after construction)
        self.limits = lim = command_limits(g, p.gait)
        # the speed-shortened cycle, the bounce and the attitude terms are the trot's: the 4-beat
        # walk kept its cycle and was stable without them (with them it kept 2.3 feet down on
        # average, not 2.4)
        trot = p.gait == "trot"
        fast_ratio = g.fast_period_ratio if trot else 1.0
        bob = (g.stance_bob_m if p.stance_bob_m is None else p.stance_bob_m) if trot else 0.0
        att_kp, att_kd = (p.attitude_kp, p.attitude_kd) if trot else (0.0, 0.0)
        par = np.zeros(P_SIZE)
        par[P_LO:P_LO + 3] = (lim.min_vx, -lim.max_vy, -lim.max_yaw_rate)
        par[P_HI:P_HI + 3] = (lim.max_vx, lim.max_vy, lim.max_yaw_rate)
        par[P_RATE:P_RATE + 3] = (lim.max_accel, lim.max_accel, lim.max_yaw_accel)
        par[P_OFFSETS:P_OFFSETS + 4] = self.offsets
        for index, value in ((P_TAU, p.velocity_tau_s), (P_KI, p.velocity_ki), (P_IMAX, p.velocity_i_max),
                             (P_IDLE_DELAY, p.idle_stand_delay_s), (P_HEIGHT_TAU, p.height_tau_s),
                             (P_RAIBERT, p.raibert_gain), (P_LEVEL_GAIN, p.level_gain),
                             (P_LEVEL_LIM, math.tan(p.level_max_rad)), (P_LOAD_FF, float(p.load_feedforward)),
                             (P_WEIGHT, spec.mass * 9.81), (P_DUTY, duty), (P_PERIOD, self.period),
                             (P_SWING, p.swing_height_m or g.swing_height_m), (P_HEIGHT, self.height),
                             (P_L1, spec.thigh_length), (P_L2, spec.calf_length),
                             (P_TOUCHDOWN, p.touchdown_speed_mps), (P_ATT_KP, att_kp),
                             (P_ATT_KD, att_kd), (P_FAST_RATIO, fast_ratio),
                             (P_KNEE_SPEED, g.period_knee_speed), (P_TOP_SPEED, max(lim.max_vx, -lim.min_vx)),
                             (P_BOB, bob)):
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
    # above the knee speed the cycle shortens, to fast_ratio of the period at the top speed,
    # and the stance bob fades out
    speed = math.sqrt(cmd[0] * cmd[0] + cmd[1] * cmd[1])
    span = max(par[P_TOP_SPEED] - par[P_KNEE_SPEED], 1e-9)
    fast = min(max((speed - par[P_KNEE_SPEED]) / span, 0.0), 1.0)
    period = par[P_PERIOD] * (1.0 + (par[P_FAST_RATIO] - 1.0) * fast)
    stance = np.ones(4, dtype=np.bool_)
    ph = np.zeros(4)
    if not standing:
        clock[0] = (clock[0] + dt / period) % 1.0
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
    half = 0.5 * duty * period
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
    s0 = level[0] + par[P_ATT_KP] * r20 - par[P_ATT_KD] * qvel[root + 4]
    s1 = level[1] + par[P_ATT_KP] * r21 + par[P_ATT_KD] * qvel[root + 3]
    _legs(stance, ph, tg, lift, nominal, hips, abd, knee, kp, ctrl, actuators, vx, vy, wz, dt, k_h, par[P_HEIGHT],
          s0, s1, half, rx, ry, duty, par[P_SWING], par[P_TOUCHDOWN] * period * (1.0 - duty),
          par[P_L1], par[P_L2], r20, r21, r22, load, par[P_BOB] * (1.0 - fast))


@njit(cache=True)
def _legs(stance, ph, tg, lift, nominal, hips, abd, knee, kp, ctrl, actuators, vx, vy, wz, dt, k_h, h, lv0, lv1, half,
          rx, ry, duty, swing_height, touchdown, l1, l2, r20, r21, r22, load, bob):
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
            # + touchdown * s^2 (1 - s): zero at both ends, slope -touchdown / T_swing at s = 1
            z += touchdown * si * si * (1.0 - si)
        tg[i, 0], tg[i, 1], tg[i, 2] = x, y, z
        if stance[i] and bob != 0.0:
            # the stance leg extends through mid-stance: the trunk rises over each step and
            # falls onto the next diagonal pair
            z -= bob * math.sin(math.pi * min(ph[i] / duty, 1.0))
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
