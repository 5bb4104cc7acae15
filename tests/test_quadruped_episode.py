"""One episode path for the quadruped generator and its Gymnasium env: ``Simulator.advance`` is
the loop of both, ``episode_rngs`` their random streams; defaults are stated once."""

from __future__ import annotations

import argparse
import dataclasses

import mujoco
import numpy as np
import pytest

from xionet_sim.commands import generate as generate_cmd
from xionet_sim.envs.quadruped import QuadrupedEnv
from xionet_sim.sim.gait import P_HI, P_LO, P_RATE, WALK_SPEED_SCALE, ControllerParams, GaitController, command_limits
from xionet_sim.sim.generate import GenerateConfig
from xionet_sim.sim.quadruped import CONTROL_RATE_HZ, Simulator, center_velocities, episode_rngs, simulate_sequence
from xionet_sim.sim.robots import GaitDefaults, SceneParams, get_robot
from xionet_sim.sim.scenarios import CommandLimits, make_schedule


@pytest.mark.parametrize("options", [
    {"terrain": "rough", "mount": "phone", "randomize": True},
    {"terrain": "flat", "mount": "imu", "randomize": False},
])
def test_env_episode_with_the_generator_seed_reproduces_the_sequence(options):
    """Same seed, same scenario: the env's trunk and IMU trajectories, contacts and commands are
    the generated sequence's, bit for bit (same random streams, same set-up, same loop; the
    velocities are centred from the same two rows). The IMU *readings* are not compared: the
    env filters each step on its own (documented in the env)."""
    seed, seconds = 11, 2.0
    seq = simulate_sequence("go2", seconds, seed, "ideal", {"scenario": "mixed", "gait": "trot", **options})
    env = QuadrupedEnv("go2", imu="ideal", scenario="mixed", episode_seconds=seconds, control_dt=0.05,
                       terrain=options["terrain"], mount=options["mount"], randomize=options["randomize"])
    env.reset(seed=seed)
    infos, truncated = [], False
    while not truncated:
        _, _, terminated, truncated, info = env.step(np.zeros(3))
        assert not terminated
        infos.append(info)
    got = {k: np.concatenate([i[k] for i in infos]) for k in infos[0]}
    n = len(got["t"])
    assert n == round(seconds * 200) and len(seq.t) == n + 1
    np.testing.assert_allclose(got["t"], seq.t[:n], rtol=0, atol=1e-12)  # k * 1e-3 s, summed differently
    pairs = {"gt_p": seq.gt_p, "gt_q": seq.gt_q, "gt_v": seq.gt_v, "trunk_p": seq.extras["trunk_p"],
             "trunk_q": seq.extras["trunk_q"], "contacts": seq.extras["contacts"], "command": seq.extras["command"]}
    for key, ref in pairs.items():
        np.testing.assert_array_equal(got[key], ref[:n], err_msg=key)
    assert np.ptp(got["trunk_p"][:, :2], axis=0).max() > 0.05  # the schedule did move it
    # another seed is another episode (after the standing lead-in, which unrandomised flat
    # ground makes the same for every seed)
    env.reset(seed=seed + 1)
    other = np.concatenate([env.step(np.zeros(3))[4]["trunk_p"] for _ in infos])
    assert not np.array_equal(other, got["trunk_p"])


def test_run_is_advance_in_any_pieces():
    """``run`` = one ``advance`` over the episode; advancing in uneven pieces (the env's way)
    steps through the same states and reads the schedule at the same times."""
    sched = make_schedule("forward", 1.0, np.random.default_rng(3), command_limits(get_robot("go2").gait))
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    ep = sim.run(sched, 1.0)
    sim.reset()
    assert sim.tick == 0
    chunks = [sim.advance(sched, k) for k in (7, 50, 1, 142)]
    assert sim.tick == round(1.0 * CONTROL_RATE_HZ)
    mujoco.mj_step(sim.phys.model, sim.phys.data)
    sens = np.concatenate([c.sensordata for c in chunks])
    center_velocities(sens, sim.phys.data.sensordata, sim.phys)
    np.testing.assert_array_equal(sens, ep.sensordata)
    np.testing.assert_array_equal(np.concatenate([c.command for c in chunks]), ep.command)
    np.testing.assert_array_equal(np.concatenate([c.t for c in chunks]), ep.t)
    assert np.abs(ep.command).max() > 0.1


def test_episode_rngs_are_independent_seeded_streams():
    a, b = episode_rngs(5), episode_rngs(5)
    draws = [r.random(4) for r in a]
    assert all(np.array_equal(x, r.random(4)) for x, r in zip(draws, b))
    assert not np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[0], episode_rngs(6)[0].random(4))


def test_command_limits_are_the_robots_gait_defaults():
    assert CommandLimits() == CommandLimits.from_gait(GaitDefaults())
    for robot in ("go2", "anymal"):
        g = get_robot(robot).gait
        for gait, scale in (("trot", 1.0), ("walk", WALK_SPEED_SCALE)):
            lim = command_limits(g, gait)
            assert lim.max_vx == g.max_vx * scale and lim.min_vx == g.min_vx * scale
            ctl = GaitController(get_robot(robot), ControllerParams(gait=gait))
            assert ctl.period == g.period_for(gait) == (g.walk_period_s if gait == "walk" else g.trot_period_s)
            np.testing.assert_array_equal(ctl._par[P_LO:P_LO + 3], [lim.min_vx, -lim.max_vy, -lim.max_yaw_rate])
            np.testing.assert_array_equal(ctl._par[P_HI:P_HI + 3], [lim.max_vx, lim.max_vy, lim.max_yaw_rate])
            np.testing.assert_array_equal(ctl._par[P_RATE:P_RATE + 3], [g.max_accel, g.max_accel, g.max_yaw_accel])
        env = QuadrupedEnv(robot)
        trot = command_limits(g, "trot")
        np.testing.assert_array_equal(env.action_space.high, np.float32([trot.max_vx, trot.max_vy, trot.max_yaw_rate]))


def test_generate_help_states_the_config_defaults(monkeypatch):
    """The help texts read GenerateConfig's defaults: change one and the help follows."""
    fields = {f.name: f for f in dataclasses.fields(GenerateConfig)}
    monkeypatch.setattr(fields["sequences"], "default", 123)
    monkeypatch.setattr(fields["duration"], "default", 4.5)
    parser = argparse.ArgumentParser(prog="x")
    generate_cmd.register(parser.add_subparsers())
    sub = parser._subparsers._group_actions[0].choices["generate"]
    helps = {a.dest: a.help for a in sub._actions}
    assert "(default 123)" in helps["sequences"] and "(default 4.5)" in helps["duration"]
    assert f"(default {GenerateConfig.max_attempts})" in helps["max_attempts"]
