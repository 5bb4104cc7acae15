"""The kinematic humanoid that carries the phone: model loading and exact sensor replay.

The walker prescribes every joint as a jet (value, rate, acceleration); :class:`Humanoid`
writes them to ``qpos/qvel/qacc`` and calls ``mj_inverse``, whose sensors are exact for a
prescribed motion (DESIGN.md: ``mj_forward`` would overwrite ``qacc``). Task code asks for
named quantities (slot kinematics, chest position) and never indexes ``sensordata`` itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import SimulationError
from .mjspec import add_site_sensors

MODEL_PATH = Path(__file__).resolve().parents[1] / "assets" / "humanoid.xml"
NOMINAL_HEIGHT_M = 1.75
"""Standing height the MJCF is drawn for; other heights scale every length."""

SLOTS = ("hand", "front_pocket", "back_pocket", "torso_back")
"""Phone attachment bodies ``slot_<slot>`` in the MJCF; :func:`add_phone` fills each with the
phone (6 offset joints, its box, a ``phone_<slot>`` site and its sensors)."""

SLOT_JOINTS = ("px", "py", "pz", "rz", "ry", "rx")
"""Order of the phone-to-site offset joints of every slot: slides, then intrinsic z-y-x hinges."""

_AXES = {"x": [1.0, 0.0, 0.0], "y": [0.0, 1.0, 0.0], "z": [0.0, 0.0, 1.0]}
PHONE_HALF_SIZE_M = (0.035, 0.07, 0.004)
"""Half extents of the phone's box (a 7 x 14 cm phone); it keeps its size at every body height."""
PHONE_DENSITY = 2000.0
"""kg/m^3 (about 160 g); the walker is kinematic, so it only needs to be positive."""
PHONE_RGBA = (0.1, 0.1, 0.12, 1.0)
_SENS = mujoco.mjtSensor
PHONE_SENSORS = (("acc", _SENS.mjSENS_ACCELEROMETER), ("gyro", _SENS.mjSENS_GYRO), ("pos", _SENS.mjSENS_FRAMEPOS),
                 ("quat", _SENS.mjSENS_FRAMEQUAT), ("vel", _SENS.mjSENS_FRAMELINVEL),
                 ("angvel", _SENS.mjSENS_FRAMEANGVEL))
"""Sensors ``<slot>_<suffix>`` on every phone site, in ``sensordata`` order (read by :meth:`Humanoid.slot`)."""


@dataclass
class SlotKinematics:
    """World-frame kinematics of a phone site over time (n samples)."""

    p: np.ndarray  # (n, 3) position, m
    q: np.ndarray  # (n, 4) world-from-site quaternion (w, x, y, z)
    v: np.ndarray  # (n, 3) velocity, m/s
    w: np.ndarray  # (n, 3) angular velocity, world frame, rad/s
    accel: np.ndarray  # (n, 3) specific force, site frame, m/s^2
    gyro: np.ndarray  # (n, 3) angular velocity, site frame, rad/s

    @property
    def R(self) -> np.ndarray:
        from ..frames import quat_to_rotmat

        return quat_to_rotmat(self.q)

    @property
    def a(self) -> np.ndarray:
        """World-frame acceleration (specific force rotated to world, plus gravity)."""
        from ..frames import GRAVITY_WORLD

        return np.einsum("nij,nj->ni", self.R, self.accel) + GRAVITY_WORLD


def add_phone(spec: mujoco.MjSpec, slot: str) -> None:
    """Put the phone into the slot body ``slot_<slot>``: the six offset joints ``<slot>_<j>``
    (:data:`SLOT_JOINTS`, at the body origin), the phone's box, the site ``phone_<slot>`` at its
    centre and the :data:`PHONE_SENSORS` on that site (appended to the spec's sensors)."""
    body = spec.body(f"slot_{slot}")
    if body is None:
        raise SimulationError(f"{MODEL_PATH}: body 'slot_{slot}' (phone slot '{slot}') not found")
    for j in SLOT_JOINTS:
        kind = mujoco.mjtJoint.mjJNT_SLIDE if j[0] == "p" else mujoco.mjtJoint.mjJNT_HINGE
        body.add_joint(name=f"{slot}_{j}", type=kind, axis=_AXES[j[1]])
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(PHONE_HALF_SIZE_M), density=PHONE_DENSITY,
                  rgba=list(PHONE_RGBA))
    body.add_site(name=f"phone_{slot}")
    add_site_sensors(spec, f"phone_{slot}", [(f"{slot}_{suffix}", kind) for suffix, kind in PHONE_SENSORS])


def load_model(height_m: float = NOMINAL_HEIGHT_M) -> mujoco.MjModel:
    """The MJCF scaled uniformly to ``height_m``, then a phone in every slot (:func:`add_phone`;
    the phone itself keeps its size)."""
    if not 1.2 <= height_m <= 2.2:
        raise SimulationError(f"walker height must be in [1.2, 2.2] m, got {height_m}")
    spec = mujoco.MjSpec.from_file(str(MODEL_PATH))
    s = height_m / NOMINAL_HEIGHT_M
    for body in spec.bodies:
        body.pos = np.asarray(body.pos) * s
    for geom in spec.geoms:
        geom.pos = np.asarray(geom.pos) * s
        geom.size = np.asarray(geom.size) * s
        geom.fromto = np.asarray(geom.fromto) * s
    for site in spec.sites:
        site.pos = np.asarray(site.pos) * s
    for slot in SLOTS:
        add_phone(spec, slot)
    return spec.compile()


class Humanoid:
    """Named access to the model's joints and sensors, and batched ``mj_inverse`` replay."""

    def __init__(self, height_m: float = NOMINAL_HEIGHT_M):
        self.height_m = float(height_m)
        self.model = load_model(height_m)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.joint_index = {m.joint(i).name: int(m.jnt_qposadr[i]) for i in range(m.njnt)}
        if m.nq != m.nv:
            raise SimulationError("the humanoid must have only hinge and slide joints (nq == nv)")
        self._sensor = {}
        for i in range(m.nsensor):
            s = m.sensor(i)
            self._sensor[s.name] = slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))

    @property
    def nq(self) -> int:
        return self.model.nq

    def qindex(self, name: str) -> int:
        return self.joint_index[name]

    def replay(self, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> np.ndarray:
        """``sensordata`` after ``mj_inverse`` at every row of the prescribed motion (n, nsensordata)."""
        m, d = self.model, self.data
        n = qpos.shape[0]
        out = np.empty((n, m.nsensordata))
        for k in range(n):
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            d.qacc[:] = qacc[k]
            mujoco.mj_inverse(m, d)
            out[k] = d.sensordata
        return out

    def sensor(self, sensordata: np.ndarray, name: str) -> np.ndarray:
        return sensordata[:, self._sensor[name]]

    def slot(self, sensordata: np.ndarray, slot: str) -> SlotKinematics:
        g = lambda suffix: self.sensor(sensordata, f"{slot}_{suffix}")
        q = g("quat")
        q = q * np.where(q[:, :1] < 0, -1.0, 1.0)
        return SlotKinematics(p=g("pos"), q=q, v=g("vel"), w=g("angvel"), accel=g("acc"), gyro=g("gyro"))

    def chest(self, sensordata: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity of the chest site (the body target's origin)."""
        return self.sensor(sensordata, "chest_pos"), self.sensor(sensordata, "chest_vel")

    def site_pose(self, qpos: np.ndarray, site: str) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of one configuration: site position and rotation matrix."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        sid = self.model.site(site).id
        return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()
