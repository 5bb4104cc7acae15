"""Gymnasium environment: drive a simulated quadruped with velocity commands, observe its IMU.

Action: the commanded (vx, vy, yaw rate) in the trunk frame (m/s, m/s, rad/s), bounded by the
robot's command limits (``robots.GaitDefaults`` of the robot; ``action_space`` holds them). The
gait controller rate-limits it. With ``scenario`` set, the command comes from that seeded
schedule, read at every control tick, after the generator's standing lead-in (``lead_in_s``),
and the action is ignored (passive data collection through the Gymnasium API). An action that is not 3 finite numbers raises ConfigError either
way (the message names the shape or the non-finite component).

Episodes: ``reset(seed=s)`` sets the episode up as the generator does for seed ``s``
(``sim.quadruped.episode_rngs``, ``episode_randomization``, ``build_episode``) and steps through
the same ``Simulator.advance``; with the same scenario, terrain, mount and ``randomize``, the
trunk and IMU trajectories are those of ``simulate_sequence(robot, duration, s, options=
{..., "gait": "trot"})``. ``reset()`` without a seed draws one from the env's ``np_random``. The
observation that ``reset`` returns is the IMU over the last ``control_dt`` of the settling
stand (times < 0); the episode's ``t = 0`` is the end of the settling, as in the generator.

Observation: the IMU samples of the last ``control_dt`` seconds, shape ``(control_dt * 200, 6)``
float32, channels gyro x, y, z (rad/s) then accel x, y, z (m/s^2), sensor frame. Every preset
is sampled at 200 Hz here, keeping its own anti-alias bandwidth (a 100 Hz sensor's 40 Hz
cutoff), so that the shape is the same for every IMU. The IMU model runs per step on that
step's physics samples: bias processes carry over between steps; the zero-phase anti-alias
filter sees only the current step (small edge effects, unlike the generator's whole-sequence
filter), so the IMU *readings* differ from a generated sequence's while the motion is the same.

Reward: minus the norm of (achieved - commanded) planar velocity and yaw rate over the step.
Termination: a fall (trunk tilt or height limits). Truncation: ``episode_seconds``.
``info``: ground truth at each observation sample: ``gt_p``, ``gt_q``, ``gt_v`` (IMU, world),
``trunk_p``, ``trunk_q``, ``contacts`` (n, 4), ``command`` (n, 3), and ``t`` (n,).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from .. import frames
from ..errors import ConfigError, SimulationError
from ..sim.gait import CONTROL_RATE_HZ
from ..sim.imu import ImuModel, get_preset
from ..sim.quadruped import (
    CONTACT_THRESHOLD_N,
    LEAD_IN_S,
    Chunk,
    Simulator,
    build_episode,
    center_velocities,
    episode_randomization,
    episode_rngs,
    episode_schedule,
    mount_vibration,
)
from ..sim.robots import QuadrupedPhysics, get_robot

OBS_RATE_HZ = 200.0
RENDER_SIZE = (240, 320)
"""Height and width of rendered frames, pixels."""


def _checked_action(action) -> np.ndarray:
    """The action as 3 float64s, or ConfigError naming what is wrong (shape, type, NaN/Inf).

    Validated whether or not a scenario overrides it, as Pedestrian-v0 does: a NaN from a
    policy is a bug to report, not a command to clip.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"action: expected [vx, vy, yaw_rate] (3 finite numbers), got {action!r}") from None
    if a.size != 3:
        raise ConfigError(f"action: expected shape (3,) = [vx, vy, yaw_rate], got shape {a.shape}")
    a = a.reshape(3)
    if not np.all(np.isfinite(a)):
        bad = [name for name, v in zip(("vx", "vy", "yaw_rate"), a) if not np.isfinite(v)]
        raise ConfigError(f"action: non-finite {', '.join(bad)} in {a.tolist()}; expected 3 finite numbers")
    return a


class QuadrupedEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, robot: str = "go2", imu: str = "mems", render_mode: str | None = None,
                 scenario: str | None = None, episode_seconds: float = 60.0, control_dt: float = 0.05,
                 terrain: str = "flat", mount: str = "imu", randomize: bool = False, lead_in_s: float = LEAD_IN_S):
        self.spec_robot = get_robot(robot)
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"field 'render_mode': expected None or 'rgb_array', got {render_mode!r}")
        steps = control_dt * CONTROL_RATE_HZ
        if control_dt <= 0 or abs(steps - round(steps)) > 1e-9 or abs(control_dt * OBS_RATE_HZ - round(control_dt * OBS_RATE_HZ)) > 1e-9:
            raise ConfigError(f"field 'control_dt': expected a positive multiple of {1.0 / CONTROL_RATE_HZ} s, got {control_dt}")
        if mount not in QuadrupedPhysics.MOUNTS:
            raise ConfigError(f"field 'mount': unknown IMU mount {mount!r}, expected one of {QuadrupedPhysics.MOUNTS}")
        self.render_mode = render_mode
        self.imu_name = imu
        base = get_preset(imu)
        self.imu_spec = dataclasses.replace(base, rate_hz=OBS_RATE_HZ, anti_alias_cutoff_hz=base.cutoff_hz)
        self.scenario = scenario
        self.lead_in_s = float(lead_in_s)
        self.episode_seconds = float(episode_seconds)
        self.control_dt = float(control_dt)
        self.ticks = round(steps)
        self.n_obs = round(control_dt * OBS_RATE_HZ)
        self.terrain = terrain
        self.mount = mount
        self.randomize = randomize
        g = self.spec_robot.gait
        self.action_space = gym.spaces.Box(
            low=np.array([g.min_vx, -g.max_vy, -g.max_yaw_rate], dtype=np.float32),
            high=np.array([g.max_vx, g.max_vy, g.max_yaw_rate], dtype=np.float32),
            dtype=np.float32,
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.n_obs, 6), dtype=np.float32)
        self.sim: Simulator | None = None
        self._renderer = None

    # ---- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        rng_dr, rng_sched, rng_imu = episode_rngs(episode_seed)
        rnd = episode_randomization(self.spec_robot, rng_dr, self.randomize, self.terrain, "trot")
        self.sim = build_episode(self.spec_robot, rnd, self.mount)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        settle = self.sim.reset()
        self.imu_model = ImuModel(self.imu_spec, rng_imu)
        self.vibration = mount_vibration(rnd, self.sim)  # the generator's mount, state across steps
        self.schedule = None
        if self.scenario is not None:
            self.schedule = episode_schedule(self.scenario, self.episode_seconds, rng_sched, self.spec_robot, rnd,
                                             self.lead_in_s)
        self.t = 0.0
        obs, info, _ = self._observe(settle.last(self.ticks * self.sim.substeps))
        return obs, info

    def step(self, action):
        if self.sim is None:
            raise SimulationError("QuadrupedEnv.step called before reset")
        action = np.clip(_checked_action(action), self.action_space.low, self.action_space.high)
        command = self.schedule if self.schedule is not None else action
        try:
            obs, info, err = self._observe(self.sim.advance(command, self.ticks))
            terminated = False
        except SimulationError as exc:
            obs = np.zeros(self.observation_space.shape, dtype=np.float32)
            info, err, terminated = {"fall": str(exc)}, 0.0, True
        self.t += self.control_dt
        truncated = (not terminated) and self.t >= self.episode_seconds - 1e-9
        return obs, float(-err), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self.sim is None:
            return None
        m, d = self.sim.phys.model, self.sim.phys.data
        if self._renderer is None:
            self._renderer = mujoco.Renderer(m, *RENDER_SIZE)
            self._camera = mujoco.MjvCamera()
            self._camera.distance = 4.0 * self.spec_robot.standing_height + 0.6
            self._camera.elevation = -20.0
            self._camera.azimuth = 135.0
        self._camera.lookat[:] = self.sim.phys.trunk_position()
        self._renderer.update_scene(d, camera=self._camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---- internals ----------------------------------------------------------------------
    def _observe(self, chunk: Chunk):
        """Observation, info and tracking error of one control step's physics rows.

        The velocities are centred within the chunk; the last row keeps MuJoCo's own (its
        successor is not simulated yet), and no observation sample falls on it."""
        phys = self.sim.phys
        sens, cmds, t_phys = chunk.sensordata, chunk.command, chunk.t
        center_velocities(sens, sens[-1], phys)
        sl = phys.sensor_slice
        mount = self.mount
        reading = self.imu_model.measure(t_phys, *self.vibration.apply(sens[:, sl(f"{mount}_gyro")],
                                                                       sens[:, sl(f"{mount}_accel")]))
        idx = reading.index
        obs = np.concatenate([reading.gyro, reading.accel], axis=1).astype(np.float32)
        trunk_q = frames.normalize(sens[idx, sl("trunk_quat")])
        v_world = sens[:, sl(f"{mount}_linvel")]
        R = frames.quat_to_rotmat(trunk_q)
        v_body = np.einsum("nji,nj->ni", R, v_world[idx])
        gyro_t = sens[idx, sl(f"{mount}_gyro")]
        achieved = np.stack([v_body[:, 0], v_body[:, 1], gyro_t[:, 2]], axis=1).mean(axis=0)
        err = float(np.linalg.norm(achieved - cmds[idx].mean(axis=0)))
        info = {
            "t": t_phys[idx],
            "gt_p": sens[idx, sl(f"{mount}_pos")].copy(),
            "gt_q": frames.canonical(frames.normalize(sens[idx, sl(f"{mount}_quat")])),
            "gt_v": v_world[idx].copy(),
            "trunk_p": sens[idx, sl("trunk_pos")].copy(),
            "trunk_q": frames.canonical(trunk_q),
            "contacts": sens[idx][:, phys.touch_index] > CONTACT_THRESHOLD_N,
            "command": cmds[idx].copy(),
        }
        return obs, info, err
