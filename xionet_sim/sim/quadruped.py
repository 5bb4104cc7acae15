"""The quadruped episode runner, its domain randomisation and :func:`simulate_sequence`, the
generator's entry point. The gait controller it drives is :mod:`xionet_sim.sim.gait`.

One loop steps the robot: :meth:`Simulator.advance` runs a number of control ticks (the
controller at :data:`~xionet_sim.sim.gait.CONTROL_RATE_HZ`, MuJoCo at 1 kHz between them) and
records every physics step. :meth:`Simulator.run` is one ``advance`` over a whole episode; the
Gymnasium environment (:mod:`xionet_sim.envs.quadruped`) calls it once per ``env.step``, the
way gymnasium's ``MujocoEnv.do_simulation`` serves every MuJoCo env. Both set an episode up
with the same functions (:func:`episode_rngs`, :func:`episode_randomization`,
:func:`build_episode`), so an env episode reset with a generator seed replays the generated
sequence's motion.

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
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from .. import frames
from ..data.sequence import CANONICAL_RATE_HZ, ImuSequence, resample, validate
from ..errors import ConfigError, SimulationError
from . import mount as imu_mount
from .gait import CONTROL_RATE_HZ, GAITS, ControllerParams, GaitController, command_limits
from .orientation_filter import mahony
from .robots import QuadrupedPhysics, RobotSpec, SceneParams, get_robot, ground_height, load_model

SIMULATOR = "xionet_sim.quadruped"
VERSION = "2"  # 2: a standing lead-in, settling until the trunk is still

# ---- episode runner -------------------------------------------------------------------------
PHYSICS_DT = 0.001
"""MuJoCo timestep of the bundled models, s (divides 1/200 s)."""
SETTLE_S = 1.5
"""Least standing time before recording starts, s (the robot settles on its feet: after 0.6 s
its body IMU still rocks at ~0.01-0.02 rad/s; on flat ground after 1.5 s only sensor noise is
left)."""
SETTLED_RADPS = 0.002
"""Trunk angular speed under which the robot counts as settled, rad/s. On a slope the leveller
tilts the stance plane with a ~2 s time constant, and the trunk still turns at 0.01-0.04 rad/s
after 1.5 s: a recording that started there would read that creep as a gyro bias."""
MAX_SETTLE_S = 10.0
"""Longest settling before recording starts anyway, s."""
MAX_TILT_RAD = math.radians(50.0)
"""Trunk tilt beyond which the episode counts as a fall, rad."""
FALL_CHECK_TICKS = 10
"""Fall detection runs every this many control ticks (20 Hz)."""
MIN_HEIGHT_FRACTION = 0.45
"""Trunk height above the feet, as a fraction of the standing height, below which it is a fall."""
TAIL_S = 0.05
"""Extra simulated time so that a jittered, resampled sequence still covers the duration, s."""
GROUND_PROBE_M = 5.0
"""Height from which the ground is probed by a downward ray when placing the robot, m."""
CONTACT_THRESHOLD_N = 1.0
"""Foot normal force above which a foot counts as in contact, N."""

# ---- domain randomisation (ranges of :func:`draw_randomization`) ----------------------------
TERRAIN_WEIGHTS = {"flat": 0.5, "rough": 0.3, "slope": 0.2}
"""Probability of each terrain when the terrain is drawn."""
FRICTION_RANGE = (0.5, 1.1)
"""Sliding friction coefficient, uniform."""
ROUGHNESS_RANGE_M = (0.005, 0.02)
"""Rms bump height of the rough terrain, m, uniform."""
SLOPE_MAX_RAD = math.radians(8.0)
"""Largest incline of the slope terrain (either way), rad."""
IMU_MISALIGN_SIGMA_RAD = math.radians(1.0)
"""Standard deviation of the IMU's mounting rotation per axis, rad."""
IMU_LEVER_MAX_M = 0.005
"""Largest offset of the IMU from its nominal site per axis, m, uniform."""
PERIOD_SCALE_RANGE = (0.9, 1.1)
"""Relative change of the gait period, uniform."""
TOUCHDOWN_SPEED_RANGE_MPS = (0.3, 0.7)
"""Planned downward speed of a swing foot at touchdown, m/s (``ControllerParams``): how hard
controllers put their feet down differs from one to the next (0.15-0.45 until the trot's
cycle lengthened to 0.42 s: a longer swing with the same clearance lands faster)."""
WALK_PROBABILITY = 0.2
"""Probability of the 4-beat walk when the gait is drawn (never on slopes)."""
PAYLOAD_SIDE_M = 0.05
"""The payload is treated as a cube of this side for its inertia, m."""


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
class Chunk:
    """The physics steps of one :meth:`Simulator.advance` call, one row per step (row ``k`` =
    the state at ``t[k]``, s). Velocities are as MuJoCo holds them, half a step late: centre
    them with :func:`center_velocities` before use. ``command`` (n, 3) is the rate-limited
    command and ``standing`` (n,) the controller's all-feet-down flag of each row's tick."""

    t: np.ndarray
    sensordata: np.ndarray
    command: np.ndarray
    standing: np.ndarray

    def last(self, n: int) -> Chunk:
        """The last ``n`` rows."""
        return Chunk(self.t[-n:], self.sensordata[-n:], self.command[-n:], self.standing[-n:])


@dataclass
class Simulator:
    """A robot in a scene with its controller, ready to run episodes.

    ``tick`` counts control ticks since the end of :meth:`reset` (the episode's ``t = 0``;
    negative while settling); a schedule given to :meth:`advance` is read at ``tick / 200 Hz``.
    """

    spec: RobotSpec
    phys: QuadrupedPhysics
    controller: GaitController
    tick: int = field(default=0, init=False)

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

    def reset(self) -> Chunk:
        """Put the robot standing over the origin, feet on the ground, and let it settle with a
        zero command: :data:`SETTLE_S` at least, then until the trunk turns slower than
        :data:`SETTLED_RADPS` (at most :data:`MAX_SETTLE_S`). Returns the settling steps (``t < 0``); the
        episode's clock then stands at ``t = 0``."""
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
        least, most, more = (round(x * CONTROL_RATE_HZ) for x in (SETTLE_S, MAX_SETTLE_S, 0.1))
        self.tick = -most  # negative while settling: no fall checks, a zero command
        chunks = [self.advance(np.zeros(3), least)]
        settled = least
        while settled < most and float(np.linalg.norm(phys.trunk_angular_velocity())) > SETTLED_RADPS:
            chunks.append(self.advance(np.zeros(3), more))
            settled += more
        self.tick = 0
        sub = self.substeps
        chunk = Chunk((np.arange(settled * sub) - settled * sub) * PHYSICS_DT,
                      np.concatenate([c.sensordata for c in chunks]), np.concatenate([c.command for c in chunks]),
                      np.concatenate([c.standing for c in chunks]))
        self.check_fall(0.0)
        return chunk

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

    def advance(self, command, ticks: int) -> Chunk:
        """Run ``ticks`` control ticks from the current state, recording every physics step.

        ``command`` is a fixed (vx, vy, yaw rate) in the trunk frame or a schedule
        ``t -> command`` read at each tick's time. Each tick the controller runs once, then
        ``substeps`` ``mj_step`` calls, each followed by a copy of ``sensordata`` (the state at
        the start of that step). Raises :class:`SimulationError` on a fall (checked every
        :data:`FALL_CHECK_TICKS` ticks of the episode clock, from ``t = 0``).
        """
        m, d, phys, ctl = self.phys.model, self.phys.data, self.phys, self.controller
        sub = self.substeps
        sens = np.empty((ticks * sub, m.nsensordata))
        cmds = np.empty((ticks, 3))
        standing = np.empty(ticks, dtype=bool)
        if callable(command):
            schedule = command
        else:
            fixed = np.asarray(command, dtype=float)
            def schedule(t):
                return fixed
        dt_c = 1.0 / CONTROL_RATE_HZ
        step = mujoco.mj_step
        sd = d.sensordata
        first = self.tick
        k = 0
        for j in range(ticks):
            i = first + j
            t = i * dt_c
            cmds[j] = ctl.update(phys, schedule(t), dt_c)
            standing[j] = ctl.standing
            for _ in range(sub):
                step(m, d)
                sens[k] = sd
                k += 1
            self.tick = i + 1
            if i % FALL_CHECK_TICKS == 0 and i >= 0:  # settling (t < 0) is checked once, at its end
                self.check_fall(t)
        t_phys = (first * sub + np.arange(ticks * sub)) * PHYSICS_DT
        return Chunk(t_phys, sens, np.repeat(cmds, sub, axis=0), np.repeat(standing, sub))

    def run(self, schedule, duration: float) -> Episode:
        """Follow ``schedule`` (t -> command) for ``duration`` s from the current state (right
        after :meth:`reset`: from ``t = 0``): one :meth:`advance`, then one more step whose
        sensors centre the last row's velocities."""
        chunk = self.advance(schedule, round(duration * CONTROL_RATE_HZ))
        mujoco.mj_step(self.phys.model, self.phys.data)
        center_velocities(chunk.sensordata, self.phys.data.sensordata, self.phys)
        return Episode(chunk.t, chunk.sensordata, chunk.command, chunk.standing, dict(self.phys._slices))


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



# ---- domain randomisation -----------------------------------------------------------------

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
        touchdown_speed_mps: the swing's planned downward speed at touchdown.
        gait: the gait of the episode.
        mount_resonance_hz, mount_damping: the IMU board's mount (:mod:`xionet_sim.sim.mount`).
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
    touchdown_speed_mps: float = ControllerParams.touchdown_speed_mps
    gait: str = "trot"
    mount_resonance_hz: float = imu_mount.NOMINAL_HZ
    mount_damping: float = imu_mount.NOMINAL_DAMPING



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
        touchdown_speed_mps=float(rng.uniform(*TOUCHDOWN_SPEED_RANGE_MPS)),
        gait=gait,
        # drawn last, so that every earlier draw of a seed is what it was before the mount
        mount_resonance_hz=float(rng.uniform(*imu_mount.RESONANCE_HZ_RANGE)),
        mount_damping=float(rng.uniform(*imu_mount.DAMPING_RANGE)),
    )


def apply_randomization(sim: Simulator, rnd: Randomization, mount: str) -> None:
    """Write payload, servo gains and the actual IMU mounting pose into the model."""
    m, phys = sim.phys.model, sim.phys
    if phys.payload_id >= 0:
        m.body_mass[phys.payload_id] = max(rnd.payload_kg, 1e-3)
        m.body_inertia[phys.payload_id] = max(rnd.payload_kg, 1e-3) * PAYLOAD_SIDE_M**2 / 6.0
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


def episode_to_sequence(ep: Episode, name: str, mount: str, imu_model, meta: dict, source: dict,
                        vibration: imu_mount.MountVibration | None = None) -> ImuSequence:
    """Pass the ideal signals through the IMU board's mount (``vibration``; ``None``: a rigid
    mount) and the IMU model, and pick ground truth at the true instants of its samples."""
    gyro, accel = ep.channel(f"{mount}_gyro"), ep.channel(f"{mount}_accel")
    if vibration is not None:
        gyro, accel = vibration.apply(gyro, accel)
    reading = imu_model.measure(ep.t, gyro, accel)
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



# ---- one episode's set-up, shared by the generator and the environment ----------------------

def episode_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """The random streams of the episode with ``seed``: (domain randomisation, command
    schedule, IMU error model), spawned from one ``SeedSequence``. :func:`simulate_sequence`
    and ``QuadrupedEnv.reset(seed=...)`` both draw from these, so the same seed gives the same
    episode in either."""
    root = np.random.SeedSequence(int(seed))
    rng_dr, rng_sched, rng_imu = (np.random.default_rng(s) for s in root.spawn(3))
    return rng_dr, rng_sched, rng_imu


def episode_randomization(spec: RobotSpec, rng: np.random.Generator, randomize: bool, terrain: str = "random",
                          gait: str = "random") -> Randomization:
    """The episode's :class:`Randomization`: drawn from ``rng`` when ``randomize``, else the
    nominal values on ``terrain`` with ``gait`` ("random" is then flat ground and the trot)."""
    if randomize:
        return draw_randomization(spec, rng, terrain, gait)
    return Randomization(terrain="flat" if terrain == "random" else terrain, gait="trot" if gait == "random" else gait)


LEAD_IN_S = 2.0
"""Default recorded standing time before a scenario's first command, s (``SimOptions.lead_in_s``)."""


def episode_schedule(scenario: str, duration: float, rng: np.random.Generator, spec: RobotSpec, rnd: Randomization,
                     lead_in_s: float = LEAD_IN_S):
    """The episode's command schedule: ``scenario`` after a standing lead-in of ``lead_in_s``
    (at most half the episode), within the limits of the episode's gait."""
    from .scenarios import make_schedule

    return make_schedule(scenario, duration, rng, command_limits(spec.gait, rnd.gait),
                         lead_in_s=min(float(lead_in_s), 0.5 * float(duration)))


def mount_vibration(rnd: Randomization, sim: Simulator) -> imu_mount.MountVibration:
    """The IMU board's mount of the episode, at the simulator's physics rate."""
    return imu_mount.MountVibration(rnd.mount_resonance_hz, rnd.mount_damping, 1.0 / float(sim.phys.model.opt.timestep))


def build_episode(spec: RobotSpec, rnd: Randomization, mount: str) -> Simulator:
    """The simulator of one episode, not yet reset: the scene and gait (period scaled by
    ``rnd.period_scale``) of ``rnd``, with its payload, servo gains and IMU mounting applied."""
    scene = SceneParams(rnd.terrain, rnd.friction, max(rnd.roughness_m, 1e-4), rnd.slope_rad, rnd.terrain_seed)
    params = ControllerParams(gait=rnd.gait, period_s=spec.gait.period_for(rnd.gait) * rnd.period_scale,
                              touchdown_speed_mps=rnd.touchdown_speed_mps)
    sim = Simulator.build(spec, scene, params)
    apply_randomization(sim, rnd, mount)
    return sim


# ---- the generator entry point --------------------------------------------------------------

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
        lead_in_s: recorded standing time before the first command, s. Robots stand before
            they walk, and logs start there; a still start is what lets the filter measure the
            gyro bias (``filter.priors.static_start_gyro_bias``), whose vertical part it cannot
            observe in motion.
    """

    scenario: str = "mixed"
    terrain: str = "random"
    gait: str = "random"
    mount: str = "imu"
    randomize: bool = True
    name: str | None = None
    lead_in_s: float = LEAD_IN_S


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
    from .imu import ImuModel
    from .phones import resolve_imu

    opts = from_dict(SimOptions, dict(options or {}), "simulate_sequence options")
    spec = get_robot(platform)
    rng_dr, rng_sched, rng_imu = episode_rngs(seed)
    rnd = episode_randomization(spec, rng_dr, opts.randomize, opts.terrain, opts.gait)
    sim = build_episode(spec, rnd, opts.mount)
    sim.reset()
    schedule = episode_schedule(opts.scenario, duration, rng_sched, spec, rnd, opts.lead_in_s)
    ep = sim.run(schedule, duration + TAIL_S)
    imu_spec, phone = resolve_imu(imu, seed)
    name = opts.name or f"{spec.name}_{int(seed):06d}"
    meta = {
        "robot": spec.name,
        "imu_preset": imu,
        "imu": imu_spec.name,
        "imu_mount": opts.mount,
        "scenario": opts.scenario,
        "gait": rnd.gait,
        "gait_period_s": sim.controller.period,
        "randomization": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(rnd).items()},
        "ground_truth": "IMU frame (actual mounting pose); trunk pose in extras trunk_p/trunk_q",
        "device_q": "Mahony gyro+accel filter on the noisy IMU, initial attitude = true attitude, no heading aid",
        "native_rate_hz": float(imu_spec.rate_hz),
        **phone,
    }
    source = {"simulator": SIMULATOR, "seed": int(seed), "version": VERSION, "physics_dt": PHYSICS_DT}
    seq = episode_to_sequence(ep, name, opts.mount, ImuModel(imu_spec, rng_imu), meta, source,
                              mount_vibration(rnd, sim))
    if abs(imu_spec.rate_hz - CANONICAL_RATE_HZ) > 1e-9 or imu_spec.timestamp_jitter > 0:
        seq = resample(seq, CANONICAL_RATE_HZ)
    n_out = round(duration * CANONICAL_RATE_HZ) + 1
    return validate(seq.slice(0, n_out), where=name)
