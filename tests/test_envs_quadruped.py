"""Gymnasium quadruped environments: the API contract, determinism, observations and info."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import xionet_sim.envs  # noqa: F401  (registers the environments)
from xionet_sim import frames
from xionet_sim.envs.quadruped import QuadrupedEnv
from xionet_sim.errors import ConfigError


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("env_id", ["xionet_sim/Go2-v0", "xionet_sim/Anymal-v0"])
def test_check_env(env_id):
    env = gym.make(env_id, imu="mems")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        out.append(env.step(a)[0])
    return np.stack(out)


def test_same_seed_same_observations():
    env = QuadrupedEnv("go2", imu="mems")
    actions = [np.array([0.6, 0.0, 0.3], dtype=np.float32)] * 8
    a = rollout(env, 3, actions)
    b = rollout(env, 3, actions)
    c = rollout(env, 4, actions)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_observation_is_the_imu_and_info_the_ground_truth():
    env = QuadrupedEnv("go2", imu="ideal", control_dt=0.05)
    obs, info = env.reset(seed=0)
    assert obs.shape == (10, 6) and obs.dtype == np.float32
    # standing: gravity reaction in the accelerometer, no rotation
    np.testing.assert_allclose(np.linalg.norm(obs[:, 3:], axis=1), 9.81, atol=0.05)
    forces = []
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(np.array([0.8, 0.0, 0.0], dtype=np.float32))
        forces.append(frames.rotate(info["gt_q"], obs[:, 3:].astype(float)))
    assert not terminated and not truncated and reward <= 0.0
    assert info["gt_p"].shape == (10, 3) and info["contacts"].shape == (10, 4)
    assert info["gt_p"][-1, 0] > 0.5  # it walked forward
    # the observed specific force is the IMU's, expressed in its own frame (ideal preset): over
    # the last second (about two trot cycles) its world-vertical part averages to gravity; one
    # 50 ms step of a trot can be 4 m/s^2 off
    f_world = np.concatenate(forces[-20:])
    assert abs(f_world[:, 2].mean() - 9.81) < 0.5
    np.testing.assert_allclose(info["command"][-1], [0.8, 0.0, 0.0], atol=1e-6)


def test_scenario_mode_and_truncation():
    env = QuadrupedEnv("go2", imu="tactical", scenario="mixed", episode_seconds=1.0)
    env.reset(seed=1)
    done = False
    steps = 0
    while not done:
        _, _, terminated, truncated, _info = env.step(env.action_space.sample())
        done = terminated or truncated
        steps += 1
    assert truncated and steps == 20
    assert env.observation_space.shape == (10, 6)  # 100 Hz preset sampled at 200 Hz here


def test_render_rgb_array():
    env = QuadrupedEnv("go2", imu="ideal", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    frame = env.render()
    env.close()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 1.0


def test_bad_arguments_raise():
    with pytest.raises(ConfigError, match="control_dt"):
        QuadrupedEnv("go2", control_dt=0.0123)
    with pytest.raises(ConfigError, match="render_mode"):
        QuadrupedEnv("go2", render_mode="human")
    with pytest.raises(ConfigError, match="mount"):
        QuadrupedEnv("go2", mount="tail")
    with pytest.raises(ConfigError, match="robot"):
        QuadrupedEnv("spot")
