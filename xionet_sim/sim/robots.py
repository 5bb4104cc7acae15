"""Quadruped platforms: a registry of robot descriptions, scene composition and a Physics wrapper.

A :class:`RobotSpec` says everything the gait controller needs to know about a robot (joint
names per leg, link lengths, hip offsets, standing height, gait defaults, IMU mounting poses); a
user adds a robot with :func:`register_robot`. :func:`compose` builds the episode's model through
``mujoco.MjSpec``: the ground (:func:`ground_spec`: flat, rough height field, slope, with the
episode's friction and tilt set on the spec), the robot attached to it (:func:`robot_spec`) and the
robot's instruments (:func:`instrument`: IMU and phone-mount sites and every sensor the recorders
read); :func:`load_model` compiles it. :class:`QuadrupedPhysics` offers named accessors (trunk
pose, IMU readings, foot positions, contacts) so that controller code never indexes raw
``qpos``/``sensordata`` (the dm_control suite's pattern).

MJCF conventions a registered robot must follow (both bundled models do): a free-jointed
trunk body; per leg a hip-abduction joint about +x, thigh and calf pitch joints about +y, a
foot site at the foot-sphere centre; one position actuator per leg joint, in leg order hip,
thigh, calf; ``<option>`` with the physics timestep. :func:`instrument` adds the rest: a site per
IMU mount at the pose in the robot's spec with the sensors ``<mount>_accel``, ``<mount>_gyro``,
``<mount>_pos``, ``<mount>_quat``, ``<mount>_linvel``; ``trunk_pos``/``trunk_quat`` on a site at the
trunk origin; a ``touch`` sensor ``<leg>_touch`` per foot site. A site or sensor the MJCF already
defines (a robot whose mount poses are None) is kept as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter

from ..errors import ConfigError, SimulationError
from .mjspec import add_site_sensors, attach_at_world, compile_spec

ASSETS = Path(__file__).resolve().parents[1] / "assets"
TERRAINS = ("flat", "rough", "slope")
SCENE_FILES = {name: ASSETS / f"scene_{name}.xml" for name in TERRAINS}

TRUNK_ORIGIN_SITE = "trunk_origin"
MJ_SITE_SIZE_M = (0.005, 0.005, 0.005)
"""MuJoCo's default site size; a sphere site draws with the first component only."""
_SENS = mujoco.mjtSensor
MOUNT_SENSORS = (("accel", _SENS.mjSENS_ACCELEROMETER), ("gyro", _SENS.mjSENS_GYRO), ("pos", _SENS.mjSENS_FRAMEPOS),
                 ("quat", _SENS.mjSENS_FRAMEQUAT), ("linvel", _SENS.mjSENS_FRAMELINVEL))
"""Sensors on every IMU mount site, ``<mount>_<suffix>``, in ``sensordata`` order."""
TRUNK_SENSORS = (("trunk_pos", _SENS.mjSENS_FRAMEPOS), ("trunk_quat", _SENS.mjSENS_FRAMEQUAT))

CONTACT_TIMECONST_S = 0.008
"""Time constant of the feet's contact with the ground (MuJoCo ``solref``, critically damped), s.
MuJoCo's default 0.02 s lets a landing foot sink and settle over ~0.1 s, a gym mat: the trunk
then feels no impact, and a simulated Go2 trot had 14 % of its |accel| power in 20-50 Hz
against 23 % for a real Go1 on a hard floor. A rubber foot on a hard floor settles within a few
hundredths of a second; 8 ms gives ~22 %. The ground geoms carry ``priority``, so their solref
is the contact's."""
ROUGH_CELL_M = 0.1
"""Height-field resolution of scene_rough.xml (40 m over 401 samples), m."""
ROUGH_BORDER_M = 2.0
"""Width of the band over which the rough patch fades to the flat floor, m."""


@dataclass(frozen=True)
class LegSpec:
    """One leg. ``hip`` is the abduction-joint position in the trunk frame (m);
    ``abduction_offset`` the signed lateral distance from it to the thigh joint (+ left);
    ``knee_sign`` is -1 where the knee bends backwards (calf angle negative), +1 forwards."""

    name: str
    hip_joint: str
    thigh_joint: str
    calf_joint: str
    foot_site: str
    hip: tuple[float, float, float]
    abduction_offset: float
    knee_sign: int = -1


@dataclass(frozen=True)
class SitePose:
    """Pose of a site in its body's frame: position (m), quaternion (w, x, y, z), and the
    site's drawn size (m; it plays no part in the physics)."""

    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    size: float = 0.005
    """Radius the site is drawn with, m."""


@dataclass(frozen=True)
class GaitDefaults:
    """Per-robot gait timing and command limits (SI units); the defaults are the Go2's.

    This is where command limits are stated: ``scenarios.CommandLimits`` defaults to these,
    ``gait.command_limits`` scales them for the walk, and the controller and the
    environments' action spaces read them from the robot.
    """

    trot_period_s: float = 0.42
    """Gait-cycle period of the trot up to ``period_knee_speed``, s. A real Go1's trunk |accel|
    peaks at 4.0 Hz, twice the gait frequency (issue 15): 0.36 s gave 5.8 Hz, 0.42 s (with the
    drawn 0.9-1.1 scale and the speed-shortened cycle) gives 4.4 Hz; 0.46 s gave 4.0 Hz but
    hopped and fell more often (``ControllerParams.attitude_kp``)."""
    fast_period_ratio: float = 0.75
    """The trot's period at the top speed as a fraction of ``trot_period_s``: above
    ``period_knee_speed`` the cycle shortens linearly towards it (legged animals and robots
    raise their step frequency with speed; a long cycle at the top speed overreaches)."""
    period_knee_speed: float = 1.0
    """Commanded planar speed above which the trot's cycle shortens, m/s."""
    walk_period_s: float = 0.64
    """Gait-cycle period of the 4-beat walk, s."""
    swing_height_m: float = 0.07
    """Foot clearance at mid-swing, m."""
    stance_bob_m: float = 0.0075
    """Extension of a stance leg at mid-stance, m (``ControllerParams.stance_bob_m``), set
    against the real Go1 trot's |accel| p95."""
    max_vx: float = 1.5
    """Largest forward speed command, m/s."""
    min_vx: float = -0.8
    """Largest backward speed command (negative), m/s."""
    max_vy: float = 0.5
    """Largest sideways speed command (either side), m/s."""
    max_yaw_rate: float = 1.5
    """Largest yaw-rate command (either way), rad/s."""
    max_accel: float = 1.0
    """Command rate limit on vx, vy, m/s^2."""
    max_yaw_accel: float = 2.0
    """Command rate limit on the yaw rate, rad/s^2."""

    def period_for(self, gait: str) -> float:
        """The default cycle period of ``gait`` ("walk"; anything else is the trot's), s."""
        return self.walk_period_s if gait == "walk" else self.trot_period_s


@dataclass(frozen=True)
class RobotSpec:
    """A quadruped the controller can drive. Legs are ordered front-left, front-right,
    rear-left, rear-right."""

    name: str
    mjcf: Path
    legs: tuple[LegSpec, LegSpec, LegSpec, LegSpec]
    thigh_length: float
    calf_length: float
    standing_height: float
    """Trunk origin above the foot-sphere centres when standing, m."""
    foot_radius: float
    mass: float
    imu_site: str = "imu"
    phone_site: str = "phone_mount"
    imu_pose: SitePose | None = None
    """Where the robot's own IMU sits on the trunk; None: the MJCF defines the site."""
    phone_pose: SitePose | None = None
    """Where a phone lies on the trunk; None: the MJCF defines the site."""
    trunk_body: str = "trunk"
    payload_body: str = "payload"
    gait: GaitDefaults = field(default_factory=GaitDefaults)
    kp_scale_range: tuple[float, float] = (0.85, 1.15)
    """Domain randomisation range of the actuator gains, relative."""
    payload_max_kg: float = 3.0


def _legs(names, hip_x, hip_y, offset, knee_signs, prefix_order=("hip", "thigh", "calf")):
    signs = ((1, 1), (1, -1), (-1, 1), (-1, -1))
    out = []
    for name, (sx, sy), knee in zip(names, signs, knee_signs):
        out.append(
            LegSpec(
                name=name,
                hip_joint=f"{name}_{prefix_order[0]}_joint",
                thigh_joint=f"{name}_{prefix_order[1]}_joint",
                calf_joint=f"{name}_{prefix_order[2]}_joint",
                foot_site=f"{name}_foot",
                hip=(sx * hip_x, sy * hip_y, 0.0),
                abduction_offset=sy * offset,
                knee_sign=knee,
            )
        )
    return tuple(out)


GO2 = RobotSpec(
    name="go2",
    mjcf=ASSETS / "go2.xml",
    legs=_legs(("FL", "FR", "RL", "RR"), 0.19, 0.05, 0.0955, (-1, -1, -1, -1)),
    thigh_length=0.213,
    calf_length=0.213,
    standing_height=0.27,
    foot_radius=0.022,
    mass=22.0,
    imu_pose=SitePose((-0.0256, 0.0, 0.0423)),
    phone_pose=SitePose((-0.06, 0.02, 0.066), (0.7071068, 0.0, 0.0, 0.7071068), size=0.01),  # on the back plate
    gait=GaitDefaults(),
    payload_max_kg=3.0,
)

ANYMAL = RobotSpec(
    name="anymal",
    mjcf=ASSETS / "anymal.xml",
    legs=_legs(("LF", "RF", "LH", "RH"), 0.277, 0.116, 0.09, (-1, -1, 1, 1)),
    thigh_length=0.30,
    calf_length=0.33,
    standing_height=0.48,
    foot_radius=0.03,
    mass=49.6,
    imu_pose=SitePose((0.05, 0.0, 0.05)),
    phone_pose=SitePose((-0.1, 0.03, 0.081), (0.7071068, 0.0, 0.0, 0.7071068), size=0.01),
    gait=GaitDefaults(
        trot_period_s=0.44,
        fast_period_ratio=1.0,
        # no real ANYmal figures to set a bounce against: with the Go2's 7.5 mm its trots'
        # |accel| p5 is 1.8 m/s^2, without 2.0 (3.7 before the mount and the attitude terms);
        # GrandTour's IMU streams would tell
        stance_bob_m=0.0,
        walk_period_s=0.8,
        swing_height_m=0.10,
        max_vx=1.2,
        min_vx=-0.6,
        max_vy=0.3,
        max_yaw_rate=1.0,
        max_accel=0.8,
        max_yaw_accel=1.5,
    ),
    payload_max_kg=5.0,
    kp_scale_range=(0.95, 1.15),  # below ~0.9 x the walk on slopes with a payload tips over
)

ROBOTS: dict[str, RobotSpec] = {}


def register_robot(spec: RobotSpec, overwrite: bool = False) -> RobotSpec:
    """Add a robot to the registry (``overwrite`` to replace one of the same name)."""
    if spec.name in ROBOTS and not overwrite:
        raise ConfigError(f"robot '{spec.name}' is already registered (pass overwrite=True to replace it)")
    if not Path(spec.mjcf).is_file():
        raise ConfigError(f"{spec.mjcf}: field 'mjcf' of robot '{spec.name}': file not found")
    ROBOTS[spec.name] = spec
    return spec


def get_robot(name: str) -> RobotSpec:
    try:
        return ROBOTS[name]
    except KeyError:
        raise ConfigError(f"field 'robot': unknown robot '{name}', expected one of {sorted(ROBOTS)}") from None


register_robot(GO2)
register_robot(ANYMAL)


# ---- scenes -------------------------------------------------------------------------------

def rough_heights(rng: np.random.Generator, nrow: int, ncol: int, rms_m: float, max_m: float,
                  correlation_m: float = 0.4) -> np.ndarray:
    """Band-limited bumps (Gaussian-filtered white noise of ``correlation_m`` length scale)
    with ``rms_m`` roughness, shifted to be >= 0, faded to zero over the border band, and
    normalised by ``max_m`` into MuJoCo's [0, 1] height-field units."""
    noise = gaussian_filter(rng.standard_normal((nrow, ncol)), sigma=correlation_m / ROUGH_CELL_M, mode="wrap")
    noise *= rms_m / max(noise.std(), 1e-12)
    noise -= noise.min()
    border = ROUGH_BORDER_M / ROUGH_CELL_M
    i = np.arange(nrow)[:, None]
    j = np.arange(ncol)[None, :]
    edge = np.minimum(np.minimum(i, nrow - 1 - i), np.minimum(j, ncol - 1 - j))
    fade = np.clip(edge / border, 0.0, 1.0)
    return np.clip(noise * fade / max_m, 0.0, 1.0)


@dataclass(frozen=True)
class SceneParams:
    """Ground of one episode. ``roughness_m`` is the rms bump height (rough scene only),
    ``slope_rad`` the incline (slope scene only), ``friction`` the sliding friction."""

    terrain: str = "flat"
    friction: float = 0.9
    roughness_m: float = 0.02
    slope_rad: float = 0.0
    terrain_seed: int = 0


def slope_quat(slope_rad: float) -> list[float]:
    """Orientation of the slope scene's floor: a rotation about world y by ``-slope_rad`` (a
    negative rotation raises the +x side, so the incline climbs towards +x). Components are
    rounded to 12 significant digits, the precision the scene has always been built with (the
    tilt used to be printed into the MJCF), so seeded sequences keep their bytes."""
    half = -0.5 * slope_rad
    return [float(f"{math.cos(half):.12g}"), 0.0, float(f"{math.sin(half):.12g}"), 0.0]


def ground_spec(scene: SceneParams) -> mujoco.MjSpec:
    """The episode's ground alone (``assets/scene_<terrain>.xml``) with its friction, and the
    slope's tilt, set on the spec. MuJoCo fixes world-body geom poses at compile time, so the
    tilt is a spec property, not a model write."""
    if scene.terrain not in TERRAINS:
        raise ConfigError(f"field 'terrain': unknown terrain '{scene.terrain}', expected one of {TERRAINS}")
    ground = mujoco.MjSpec.from_file(str(SCENE_FILES[scene.terrain]))
    for geom in ground.geoms:  # "floor", and the rough scene's "terrain"
        geom.friction = [scene.friction, *geom.friction[1:]]
        geom.solref = [CONTACT_TIMECONST_S, 1.0]
    if scene.terrain == "slope":
        ground.geom("floor").quat = slope_quat(scene.slope_rad)
    return ground


def instrument(spec: mujoco.MjSpec, robot: RobotSpec) -> mujoco.MjSpec:
    """Add ``robot``'s instruments to its parsed MJCF: the IMU and phone-mount sites on the trunk
    at ``imu_pose``/``phone_pose``, the trunk-origin site, then the sensors in ``sensordata``
    order: per mount :data:`MOUNT_SENSORS`, the trunk pose, a touch sensor per foot site."""
    trunk = spec.body(robot.trunk_body)
    if trunk is None:
        raise ConfigError(f"{robot.mjcf}: body '{robot.trunk_body}' of robot '{robot.name}' not found")
    mounts = (("imu", robot.imu_site, robot.imu_pose), ("phone", robot.phone_site, robot.phone_pose))
    for _, site, pose in mounts:
        if pose is not None and spec.site(site) is None:
            trunk.add_site(name=site, pos=list(pose.pos), quat=list(pose.quat), size=[pose.size, *MJ_SITE_SIZE_M[1:]])
    if spec.site(TRUNK_ORIGIN_SITE) is None:
        trunk.add_site(name=TRUNK_ORIGIN_SITE)
    wanted = [(site, [(f"{mount}_{suffix}", kind) for suffix, kind in MOUNT_SENSORS]) for mount, site, _ in mounts]
    wanted.append((TRUNK_ORIGIN_SITE, TRUNK_SENSORS))
    wanted += [(leg.foot_site, [(f"{leg.name}_touch", mujoco.mjtSensor.mjSENS_TOUCH)]) for leg in robot.legs]
    for site, sensors in wanted:
        add_site_sensors(spec, site, [(name, kind) for name, kind in sensors if spec.sensor(name) is None])
    return spec


def robot_spec(robot: RobotSpec) -> mujoco.MjSpec:
    """``robot``'s MJCF parsed into a spec, with its instruments (:func:`instrument`)."""
    return instrument(mujoco.MjSpec.from_file(str(robot.mjcf)), robot)


def compose(robot: RobotSpec, scene: SceneParams | None = None) -> mujoco.MjSpec:
    """The episode's scene as one spec: ``robot`` (with its instruments and its ``<option>``)
    attached to the ground at the world origin, every name kept."""
    scene = scene or SceneParams()
    ground = ground_spec(scene)
    try:
        attach_at_world(ground, robot_spec(robot))
    except ValueError as exc:
        raise ConfigError(f"{robot.mjcf}: cannot read robot '{robot.name}': {exc}") from exc
    return ground


def load_model(spec: RobotSpec, scene: SceneParams | None = None) -> mujoco.MjModel:
    """Compile :func:`compose`'s spec, then write the seeded height field into the model (a
    spec's height-field data is normalised by its maximum at compile time, which would rescale
    the bumps; ``hfield_data`` is the model's own run-time field)."""
    scene = scene or SceneParams()
    composed = compose(spec, scene)
    try:
        model = compile_spec(composed)
    except ValueError as exc:
        raise ConfigError(f"{spec.mjcf}: cannot compile robot '{spec.name}' in scene '{scene.terrain}': {exc}") from exc
    if scene.terrain == "rough":
        hid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
        nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
        max_m = float(model.hfield_size[hid, 2])
        heights = rough_heights(np.random.default_rng(scene.terrain_seed), nrow, ncol, scene.roughness_m, max_m)
        model.hfield_data[model.hfield_adr[hid]: model.hfield_adr[hid] + nrow * ncol] = heights.ravel()
    return model


def ground_height(model: mujoco.MjModel, data: mujoco.MjData, x: float, y: float, probe_m: float = 5.0) -> float:
    """Height of the ground under (x, y): a downward ray from ``probe_m``. The ray sees every
    geom, so move the robot above ``probe_m`` first (as ``Simulator.reset`` does)."""
    geomid = np.zeros(1, dtype=np.int32)
    start = np.array([x, y, probe_m])
    dist = mujoco.mj_ray(model, data, start, np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    if dist < 0:
        raise SimulationError(f"no ground under ({x:.2f}, {y:.2f})")
    return float(probe_m - dist)


# ---- physics wrapper ----------------------------------------------------------------------

class QuadrupedPhysics:
    """Named views into a MuJoCo model/data pair for one quadruped.

    Index arrays are resolved once, so each accessor is a cheap slice. Sensor values are
    those of the last ``mj_forward``/``mj_step`` evaluation: after ``mj_step`` they describe
    the state *before* the step (see :meth:`xionet_sim.sim.quadruped.Simulator.advance`).
    """

    MOUNTS = ("imu", "phone")

    def __init__(self, spec: RobotSpec, model: mujoco.MjModel, data: mujoco.MjData | None = None):
        self.spec = spec
        self.model = model
        self.data = data if data is not None else mujoco.MjData(model)

        def jid(name):
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if i < 0:
                raise ConfigError(f"{spec.mjcf}: joint '{name}' of robot '{spec.name}' not found")
            return i

        self.trunk_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.trunk_body)
        if self.trunk_id < 0 or model.body_jntnum[self.trunk_id] != 1:
            raise ConfigError(f"{spec.mjcf}: body '{spec.trunk_body}' must exist and carry one free joint")
        root = model.body_jntadr[self.trunk_id]
        self.root_qpos = int(model.jnt_qposadr[root])
        self.root_qvel = int(model.jnt_dofadr[root])
        joints = [jid(getattr(leg, f)) for leg in spec.legs for f in ("hip_joint", "thigh_joint", "calf_joint")]
        self.joint_qpos = np.array([model.jnt_qposadr[j] for j in joints])
        self.joint_qvel = np.array([model.jnt_dofadr[j] for j in joints])
        self.actuator_ids = np.array([int(np.flatnonzero(model.actuator_trnid[:, 0] == j)[0]) for j in joints])
        self.foot_sites = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, leg.foot_site) for leg in spec.legs])
        self.site_ids = {
            "imu": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, spec.imu_site),
            "phone": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, spec.phone_site),
        }
        self.payload_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.payload_body)
        self._slices = {}
        for i in range(model.nsensor):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)
            adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
            self._slices[name] = slice(adr, adr + dim)
        touch = [self.sensor_slice(f"{leg.name}_touch").start for leg in spec.legs]
        self.touch_index = np.array(touch)
        self._jacp = np.zeros((3, model.nv))
        self._bind_views()

    def _bind_views(self) -> None:
        # MjData's arrays are fixed buffers: keep numpy views so accessors skip the binding
        # layer (a measurable cost at 200 calls per simulated second)
        d = self.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._sensordata, self._site_xpos = d.sensordata, d.site_xpos
        self._trunk_xmat = d.xmat[self.trunk_id]
        self._trunk_xpos = d.xpos[self.trunk_id]

    # -- layout of sensordata, for recorders that copy the whole vector each step
    def sensor_slice(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise ConfigError(f"{self.spec.mjcf}: sensor '{name}' of robot '{self.spec.name}' not found") from None

    def mount_site(self, mount: str) -> str:
        if mount not in self.MOUNTS:
            raise ConfigError(f"field 'mount': unknown IMU mount '{mount}', expected one of {self.MOUNTS}")
        return mount

    # -- trunk
    def trunk_position(self) -> np.ndarray:
        return self._qpos[self.root_qpos: self.root_qpos + 3]

    def trunk_quat(self) -> np.ndarray:
        return self._qpos[self.root_qpos + 3: self.root_qpos + 7]

    def trunk_rotmat(self) -> np.ndarray:
        """World-from-trunk rotation matrix (from the last kinematics pass)."""
        return self._trunk_xmat.reshape(3, 3)

    def trunk_velocity_world(self) -> np.ndarray:
        """Linear velocity of the trunk origin in the world frame (free-joint convention)."""
        return self._qvel[self.root_qvel: self.root_qvel + 3]

    def trunk_angular_velocity(self) -> np.ndarray:
        """Angular velocity of the trunk in the trunk frame (free-joint convention)."""
        return self._qvel[self.root_qvel + 3: self.root_qvel + 6]

    # -- IMU at a mount site
    def imu_accel(self, mount: str = "imu") -> np.ndarray:
        """Specific force at the mount site, site frame, m/s^2."""
        return self._sensordata[self.sensor_slice(f"{self.mount_site(mount)}_accel")]

    def imu_gyro(self, mount: str = "imu") -> np.ndarray:
        return self._sensordata[self.sensor_slice(f"{self.mount_site(mount)}_gyro")]

    # -- legs
    def joint_angles(self) -> np.ndarray:
        """(4, 3) hip, thigh, calf angles per leg, rad."""
        return self._qpos[self.joint_qpos].reshape(4, 3)

    def set_joint_targets(self, q: np.ndarray) -> None:
        self._ctrl[self.actuator_ids] = np.ravel(q)

    def controller_views(self) -> tuple:
        """MjData's buffers for a compiled controller: ``(trunk xmat (9,), trunk xpos (3,), qvel,
        free-joint velocity address, site_xpos, foot site ids, ctrl, leg actuator ids)``."""
        return (self._trunk_xmat, self._trunk_xpos, self._qvel, self.root_qvel, self._site_xpos, self.foot_sites,
                self._ctrl, self.actuator_ids)

    def actuator_kp(self) -> np.ndarray:
        """(4, 3) position gains of the leg actuators, N m/rad."""
        return self.model.actuator_gainprm[self.actuator_ids, 0].reshape(4, 3)

    def foot_vertical_jacobians(self) -> np.ndarray:
        """(4, 3) d(foot world z)/d(leg joint angles), from MuJoCo's site Jacobians."""
        out = np.empty((4, 3))
        for k, site in enumerate(self.foot_sites):
            mujoco.mj_jacSite(self.model, self.data, self._jacp, None, int(site))
            out[k] = self._jacp[2, self.joint_qvel[3 * k: 3 * k + 3]]
        return out

    def foot_positions_world(self) -> np.ndarray:
        return self._site_xpos[self.foot_sites]

    def foot_positions_trunk(self) -> np.ndarray:
        """(4, 3) foot-sphere centres in the trunk frame relative to the trunk origin."""
        R = self.trunk_rotmat()
        return (self.foot_positions_world() - self._trunk_xpos) @ R

    def contact_forces(self) -> np.ndarray:
        """(4,) normal force on each foot (touch sensors), N."""
        return self._sensordata[self.touch_index]

    def contacts(self, threshold_n: float = 1.0) -> np.ndarray:
        return self.contact_forces() > threshold_n
