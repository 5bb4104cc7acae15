"""Quadruped simulation: robot kinematics, IMU/ground-truth consistency, gait tracking, falls,
scenarios and the generator entry point."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xionet_sim import frames
from xionet_sim.errors import ConfigError, SimulationError
from xionet_sim.sim.gait import leg_fk, leg_ik
from xionet_sim.sim.imu import ImuModel, get_preset
from xionet_sim.sim.quadruped import (
    ControllerParams,
    Simulator,
    episode_to_sequence,
    simulate_sequence,
)
from xionet_sim.sim.robots import ROBOTS, QuadrupedPhysics, SceneParams, get_robot, load_model
from xionet_sim.sim.scenarios import GRID_HZ, MOTION_FAMILIES, CommandLimits, Schedule, list_families, make_schedule

G = frames.GRAVITY


def strapdown(t, gyro, accel, p0, v0, q0):
    """Trapezoidal strapdown (rotation from the mean rate over each interval, velocity from
    the mean world-frame specific force plus gravity, position with the exact quadratic)."""
    n = len(t)
    R = frames.to_scipy(q0)
    p = np.empty((n, 3))
    v = np.empty((n, 3))
    p[0], v[0] = p0, v0
    gw = frames.GRAVITY_WORLD
    for k in range(n - 1):
        h = t[k + 1] - t[k]
        a0 = R.apply(accel[k]) + gw
        Rn = R * Rotation.from_rotvec(0.5 * (gyro[k] + gyro[k + 1]) * h)
        a1 = Rn.apply(accel[k + 1]) + gw
        v[k + 1] = v[k] + 0.5 * (a0 + a1) * h
        p[k + 1] = p[k] + v[k] * h + (a0 / 3.0 + a1 / 6.0) * h * h
        R = Rn
    return p, v


def fixed_schedule(segments, duration, limits=None):
    return Schedule("test", segments, duration, limits or CommandLimits())


@pytest.fixture(scope="module")
def trot_episode():
    """10 s of random manoeuvres on flat ground (ideal signals), shared by several tests."""
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    ep = sim.run(make_schedule("random", 10.0, np.random.default_rng(1)), 10.0)
    return sim, ep


# ---- robots and kinematics ------------------------------------------------------------------

@pytest.mark.parametrize("robot", ["go2", "anymal"])
def test_leg_kinematics_match_mujoco(robot):
    spec = get_robot(robot)
    phys = QuadrupedPhysics(spec, load_model(spec))
    ctl = Simulator.build(robot).controller
    rng = np.random.default_rng(0)
    q_stand = ctl.standing_joint_angles()
    for _ in range(5):
        q = q_stand + rng.uniform(-0.3, 0.3, size=(4, 3))
        phys.data.qpos[phys.joint_qpos] = q.ravel()
        mujoco.mj_kinematics(phys.model, phys.data)
        fk = leg_fk(q, ctl.hips, ctl.abd, spec.thigh_length, spec.calf_length)
        np.testing.assert_allclose(fk, phys.foot_positions_trunk(), atol=1e-9)
        np.testing.assert_allclose(leg_ik(fk, ctl.hips, ctl.abd, ctl.knee, spec.thigh_length, spec.calf_length), q, atol=1e-7)


def test_robot_registry_and_masses():
    assert {"go2", "anymal"} <= set(ROBOTS)
    for name, (lo, hi) in {"go2": (21.0, 23.0), "anymal": (45.0, 55.0)}.items():
        model = load_model(get_robot(name))
        assert lo < float(np.sum(model.body_mass)) < hi
        assert model.opt.timestep == 0.001
    with pytest.raises(ConfigError, match="unknown robot"):
        get_robot("spot")
    with pytest.raises(ConfigError, match="terrain"):
        load_model(get_robot("go2"), SceneParams("lava"))


def test_rough_terrain_is_seeded_and_bounded():
    a = load_model(get_robot("go2"), SceneParams("rough", roughness_m=0.01, terrain_seed=3))
    b = load_model(get_robot("go2"), SceneParams("rough", roughness_m=0.01, terrain_seed=3))
    c = load_model(get_robot("go2"), SceneParams("rough", roughness_m=0.01, terrain_seed=4))
    assert np.array_equal(a.hfield_data, b.hfield_data)
    assert not np.array_equal(a.hfield_data, c.hfield_data)
    heights = (a.hfield_data * a.hfield_size[0, 2]).reshape(a.hfield_nrow[0], a.hfield_ncol[0])
    assert heights.min() >= 0.0 and np.abs(heights[0]).max() == 0.0  # fades to the floor at the border
    np.testing.assert_allclose(heights[40:-40, 40:-40].std(), 0.01, rtol=0.1)  # rms roughness inside


# ---- IMU / ground-truth consistency ----------------------------------------------------------

def test_rest_reads_gravity_reaction():
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    ep = sim.run(make_schedule("stand", 3.0, np.random.default_rng(0)), 3.0)
    late = ep.t > 1.0
    f = ep.channel("imu_accel")[late]
    w = ep.channel("imu_gyro")[late]
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), G, atol=0.02)
    assert np.abs(w).max() < 2e-3
    assert ep.standing[late].all()
    # ideal preset at 200 Hz: same statement after filtering and decimation
    seq = episode_to_sequence(ep, "rest", "imu", ImuModel(get_preset("ideal"), np.random.default_rng(0)), {}, {})
    np.testing.assert_allclose(np.linalg.norm(seq.accel[seq.t > 1.0], axis=1), G, atol=0.02)


def test_mean_world_specific_force_is_gravity_reaction(trot_episode):
    _, ep = trot_episode
    q = ep.channel("imu_quat")
    f_world = frames.rotate(q, ep.channel("imu_accel"))
    v = ep.channel("imu_linvel")
    T = ep.t[-1] - ep.t[0]
    expected = np.array([0.0, 0.0, G]) + (v[-1] - v[0]) / T  # mean of (a - g) over the record
    np.testing.assert_allclose(f_world.mean(axis=0), expected, atol=2e-3)
    np.testing.assert_allclose(f_world.mean(axis=0), [0.0, 0.0, G], atol=0.15)


def test_strapdown_reproduces_ground_truth(trot_episode):
    """Noise-free IMU integrated from the true initial state follows the true IMU trajectory:
    at the 1 kHz physics rate to millimetres, at 200 Hz after the ideal preset's anti-alias
    filter and decimation to about a centimetre (over 10 s of trotting, metres travelled)."""
    _, ep = trot_episode
    P, V, Q = ep.channel("imu_pos"), ep.channel("imu_linvel"), ep.channel("imu_quat")
    assert np.linalg.norm(P[-1] - P[0]) > 1.0
    p, _v = strapdown(ep.t, ep.channel("imu_gyro"), ep.channel("imu_accel"), P[0], V[0], Q[0])
    err_1k = np.linalg.norm(p - P, axis=1).max()
    assert err_1k < 0.01, err_1k
    seq = episode_to_sequence(ep, "sd", "imu", ImuModel(get_preset("ideal"), np.random.default_rng(0)), {}, {})
    p2, _ = strapdown(seq.t, seq.gyro, seq.accel, seq.gt_p[0], seq.gt_v[0], seq.gt_q[0])
    err_200 = np.linalg.norm(p2 - seq.gt_p, axis=1).max()
    print(f"strapdown max position error over 10 s: 1 kHz {err_1k * 1000:.2f} mm, 200 Hz ideal pipeline {err_200 * 1000:.2f} mm")
    assert err_200 < 0.03, err_200


def test_site_velocity_matches_position_derivative(trot_episode):
    _, ep = trot_episode
    P, V = ep.channel("imu_pos"), ep.channel("imu_linvel")
    dpdt = (P[2:] - P[:-2]) / (ep.t[2:] - ep.t[:-2])[:, None]
    assert np.abs(dpdt - V[1:-1]).max() < 0.02


# ---- the controller ----------------------------------------------------------------------------

def tracking(ep, sched, settle_s=2.0):
    """Per steady segment: (commanded, achieved) mean trunk-frame (vx, vy, yaw rate)."""
    q = ep.channel("trunk_quat")
    R = frames.quat_to_rotmat(q)
    v_trunk = np.gradient(ep.channel("trunk_pos"), ep.t, axis=0)
    v_body = np.einsum("nji,nj->ni", R, v_trunk)
    yaw_rate = np.gradient(np.unwrap(frames.yaw_of(R)), ep.t)
    achieved = np.stack([v_body[:, 0], v_body[:, 1], yaw_rate], axis=1)
    steady = sched.steady(ep.t, settle_s)
    out = []
    for t0, t1, cmd in sched.segments:
        sel = steady & (ep.t >= t0) & (ep.t < t1)
        if sel.sum() > 500:
            out.append((np.array(cmd), achieved[sel].mean(axis=0)))
    return out


def assert_tracks(pairs, rel=0.10, abs_tol=0.03):
    assert pairs
    for cmd, got in pairs:
        tol = rel * np.abs(cmd) + abs_tol
        assert np.all(np.abs(got - cmd) <= tol), f"commanded {cmd}, achieved {got.round(3)}"


def test_go2_tracks_velocity_commands():
    segs = [(0, 6, (0.5, 0, 0)), (6, 12, (1.2, 0, 0)), (12, 18, (-0.5, 0, 0)), (18, 24, (0, 0.35, 0)),
            (24, 30, (0, 0, 1.0)), (30, 36, (0.7, 0, -0.5))]
    sched = fixed_schedule(segs, 36.0)
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    ep = sim.run(sched, 36.0)
    pairs = tracking(ep, sched)
    assert len(pairs) == 6
    assert_tracks(pairs)


def test_anymal_walks_forward_and_turns():
    segs = [(0, 6, (0.6, 0, 0)), (6, 12, (0, 0, 0.7)), (12, 18, (0.5, 0, 0.4))]
    sched = fixed_schedule(segs, 18.0, CommandLimits.from_gait(get_robot("anymal").gait))
    sim = Simulator.build("anymal", SceneParams("flat"))
    sim.reset()
    ep = sim.run(sched, 18.0)
    assert_tracks(tracking(ep, sched))


def test_walk_gait_and_stop_and_go():
    """The 4-beat walk moves with three feet mostly down; a long stop ends in a stand."""
    segs = [(0, 6, (0.3, 0, 0)), (6, 10, (0, 0, 0)), (10, 14, (0, 0, 0.4))]
    sched = fixed_schedule(segs, 14.0)
    sim = Simulator.build("go2", SceneParams("flat"), ControllerParams(gait="walk"))
    sim.reset()
    ep = sim.run(sched, 14.0)
    contacts = ep.sensordata[:, sim.phys.touch_index] > 1.0
    walking = (ep.t > 2) & (ep.t < 6)
    assert 2.4 < contacts[walking].sum(axis=1).mean() < 3.6  # a trot has 2
    assert ep.standing[(ep.t > 8.5) & (ep.t < 9.7)].all()
    assert not ep.standing[(ep.t > 11)].any()
    assert_tracks(tracking(ep, sched, settle_s=1.5), rel=0.15, abs_tol=0.04)


def test_fall_raises_simulation_error():
    sim = Simulator.build("go2", SceneParams("flat"))
    m = sim.phys.model
    m.actuator_gainprm[:, 0] *= 0.05  # servos far too weak to carry the robot
    m.actuator_biasprm[:, 1] *= 0.05
    with pytest.raises(SimulationError, match="fell"):
        sim.reset()
        sim.run(make_schedule("stand", 3.0, np.random.default_rng(0)), 3.0)


@pytest.mark.parametrize("family", MOTION_FAMILIES)
def test_no_fall_one_minute_each_family(family):
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    sched = make_schedule(family, 60.0, np.random.default_rng(11), CommandLimits.from_gait(sim.spec.gait))
    ep = sim.run(sched, 60.0)  # raises on a fall
    assert ep.t[-1] > 59.9


@pytest.mark.slow
@pytest.mark.parametrize("family", MOTION_FAMILIES)
def test_no_fall_ten_minutes_each_family(family):
    tic = time.perf_counter()
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    sched = make_schedule(family, 600.0, np.random.default_rng(7), CommandLimits.from_gait(sim.spec.gait))
    ep = sim.run(sched, 600.0)
    print(f"{family}: 600 s simulated in {time.perf_counter() - tic:.1f} s")
    assert ep.t[-1] > 599.9


# ---- scenarios -------------------------------------------------------------------------------

def test_schedules_are_seeded_rate_limited_and_bounded():
    lim = CommandLimits()
    for family in list_families():
        a = make_schedule(family, 120.0, np.random.default_rng(5), lim)
        b = make_schedule(family, 120.0, np.random.default_rng(5), lim)
        assert np.array_equal(a.values, b.values)
        rate = np.abs(np.diff(a.values, axis=0)) * GRID_HZ
        assert rate[:, :2].max() <= lim.max_accel + 1e-9 and rate[:, 2].max() <= lim.max_yaw_accel + 1e-9
        assert a.values[:, 0].max() <= lim.max_vx + 1e-9 and a.values[:, 0].min() >= lim.min_vx - 1e-9
        assert np.abs(a.values[:, 1]).max() <= lim.max_vy + 1e-9
        assert np.abs(a.values[:, 2]).max() <= lim.max_yaw_rate + 1e-9
    mixed = make_schedule("mixed", 600.0, np.random.default_rng(0), lim)
    assert (mixed.values[:, 0] < -0.1).any() and (np.abs(mixed.values[:, 1]) > 0.1).any()
    assert (np.abs(mixed.values[:, 2]) > 0.3).any() and (np.abs(mixed.values).max(axis=1) < 1e-6).any()
    with pytest.raises(ConfigError, match="scenario"):
        make_schedule("moonwalk", 10.0, np.random.default_rng(0))


# ---- the generator entry point ---------------------------------------------------------------

def test_simulate_sequence_contract_and_determinism():
    a = simulate_sequence("go2", 4.0, 7, "mems", {"terrain": "rough"})
    b = simulate_sequence("go2", 4.0, 7, "mems", {"terrain": "rough"})
    assert a.platform == "quadruped" and a.meta["robot"] == "go2" and a.meta["imu_preset"] == "mems"
    assert a.source["simulator"] == "xionet_sim.quadruped" and a.source["seed"] == 7
    assert abs(a.rate_hz - 200.0) < 1e-6 and len(a) == 801
    for key, shape in {"trunk_p": 3, "trunk_q": 4, "contacts": 4, "command": 3, "gt_gyro_bias": 3, "gt_accel_bias": 3}.items():
        assert a.extras[key].shape == (len(a), shape)
    assert a.extras["contacts"].dtype == bool
    for field in ("gyro", "accel", "gt_p", "gt_q", "gt_v"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert np.array_equal(a.extras["gt_gyro_bias"], b.extras["gt_gyro_bias"]) and np.abs(a.extras["gt_gyro_bias"]).max() > 0
    c = simulate_sequence("go2", 4.0, 8, "mems", {"terrain": "rough"})
    assert not np.array_equal(a.accel, c.accel)


def test_simulate_sequence_resamples_native_100hz_presets():
    seq = simulate_sequence("anymal", 3.0, 1, "tactical", {"terrain": "flat", "gait": "trot"})
    assert abs(seq.rate_hz - 200.0) < 1e-6
    assert seq.meta["native_rate_hz"] == 100.0
    assert seq.meta["robot"] == "anymal"


def test_imu_ground_truth_is_the_misaligned_mount():
    """With randomisation the IMU frame is rotated from the nominal site: ground truth follows
    the actual frame, so gravity seen at rest agrees with gt_q."""
    seq = simulate_sequence("go2", 3.0, 3, "ideal", {"terrain": "flat", "scenario": "stand", "gait": "trot"})
    rot = seq.meta["randomization"]["imu_rotvec"]
    assert np.linalg.norm(rot) > 1e-4
    f_world = frames.rotate(seq.gt_q[-200:], seq.accel[-200:]).mean(axis=0)
    np.testing.assert_allclose(f_world, [0, 0, G], atol=0.01)


def test_simulate_sequence_rejects_bad_input_and_stores(tmp_path):
    import json

    from xionet_sim.data.store import read_sequence, write_sequence

    with pytest.raises(ConfigError, match="robot"):
        simulate_sequence("spot", 1.0, 0, "ideal")
    with pytest.raises(ConfigError, match="colour"):
        simulate_sequence("go2", 1.0, 0, "ideal", {"colour": "red"})
    with pytest.raises(ConfigError, match="scenario"):
        simulate_sequence("go2", 1.0, 0, "ideal", {"scenario": "moonwalk"})
    seq = simulate_sequence("go2", 1.0, 2, "phone", {"mount": "phone"})
    json.dumps(seq.meta)
    json.dumps(seq.source)
    write_sequence(tmp_path / "s.h5", seq)
    back = read_sequence(tmp_path / "s.h5")
    assert np.array_equal(back.accel, seq.accel) and back.extras["contacts"].dtype == bool


@pytest.mark.parametrize("feedforward", [True, False])
def test_load_feedforward_removes_trot_yaw_wobble(feedforward):
    """Without the load feed-forward the abduction servos twist the trunk at every diagonal
    load change (yaw-rate swings near 0.6 rad/s rms while stepping in place). Without the
    stance bob: its rise and fall loads the servos beyond the static weight that the
    feed-forward offsets (0.50 rad/s rms in place with it, 0.18 without)."""
    params = ControllerParams(load_feedforward=feedforward, idle_stand_delay_s=1e9, stance_bob_m=0.0)
    sim = Simulator.build("go2", SceneParams("flat"), params)
    sim.reset()
    sched = fixed_schedule([(0.0, 0.5, (0.05, 0, 0)), (0.5, 5.0, (0.0, 0, 0))], 5.0)  # start stepping
    ep = sim.run(sched, 5.0)
    assert not ep.standing[ep.t > 1.0].any()
    yaw_rms = ep.channel("imu_gyro")[ep.t > 2.0, 2].std()
    assert (yaw_rms < 0.25) if feedforward else (yaw_rms > 0.4), yaw_rms


@pytest.mark.parametrize("gain", [0.5, 0.0])
def test_leveller_keeps_the_trunk_level_on_a_slope(gain):
    """Walking sideways across a slope: with the leveller the trunk stays within ~3 deg of
    level on 8 deg; without it (and without the attitude terms, which level the stance plane
    too) the trunk follows the 4 deg slope (and falls on 8 deg)."""
    slope = np.radians(8.0 if gain else 4.0)
    attitude = {} if gain else {"attitude_kp": 0.0, "attitude_kd": 0.0}
    sim = Simulator.build("go2", SceneParams("slope", slope_rad=slope), ControllerParams(level_gain=gain, **attitude))
    sim.reset()
    sched = fixed_schedule([(0.0, 4.0, (0.0, 0.3, 0.0))], 6.0)
    ep = sim.run(sched, 6.0)
    R = frames.quat_to_rotmat(ep.channel("trunk_quat")[ep.t > 3.0])
    tilt = np.degrees(np.arccos(R[:, 2, 2])).mean()
    assert (tilt < 3.0) if gain else (tilt > 5.0), tilt


def test_sequence_carries_an_onboard_attitude_estimate():
    """device_q is a gyro+accel estimate: tilt close to the truth, not the truth itself."""
    from xionet_sim.sim.quadruped import simulate_sequence

    seq = simulate_sequence("go2", 20.0, 3, "mems", {"scenario": "forward", "terrain": "flat"})
    assert seq.device_q is not None and np.isfinite(seq.device_q).all()
    R_dev = frames.quat_to_rotmat(seq.device_q)
    R_gt = frames.quat_to_rotmat(seq.gt_q)
    tilt_err = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", R_dev[:, 2], R_gt[:, 2]), -1, 1)))
    assert tilt_err.max() < 5.0
    assert np.abs(seq.device_q - seq.gt_q).max() > 1e-6


@pytest.mark.parametrize("speed", [0.0, 0.4])
def test_a_swing_foot_lands_at_the_planned_touchdown_speed(speed):
    """The swing target's vertical velocity at the end of the swing is -touchdown_speed_mps
    (0: the foot is put down at rest), whatever the clearance and the step."""
    from xionet_sim.sim import gait

    sim = Simulator.build("go2", SceneParams("flat"), gait.ControllerParams(touchdown_speed_mps=speed))
    sim.reset()
    c, phys = sim.controller, sim.phys
    duty, period, clearance = 0.5, c.period, 0.08
    t_swing = period * (1.0 - duty)

    def target_z(phase: float) -> float:
        tg, lift = c.nominal.copy(), c.nominal.copy()
        lift[0, 2] += 0.01  # the swing started a little above the landing height
        ctrl = np.zeros_like(phys.data.ctrl)
        gait._legs.py_func((False, True, True, False), (phase, 0.0, 0.0, 0.0), tg, lift, c.nominal, c.hips, c.abd,
                           c.knee, phys.actuator_kp(), ctrl, phys.actuator_ids, 0.4, 0.0, 0.0, 0.005, 0.1, c.height,
                           0.0, 0.0, 0.5 * duty * period, 0.0, 0.0, duty, clearance, speed * t_swing,
                           sim.spec.thigh_length, sim.spec.calf_length, 0.0, 0.0, 1.0, 0.0, 0.0)
        return float(tg[0, 2])

    eps = 1e-4
    v_end = (target_z(1.0) - target_z(1.0 - eps)) / (eps * period)
    assert v_end == pytest.approx(-speed, abs=0.01)
    assert target_z(1.0) == pytest.approx(-c.height, abs=1e-12)  # it lands on the height plane
    assert target_z(duty + 0.5 * (1 - duty)) > -c.height + 0.9 * clearance  # and clears the ground mid-swing


def test_a_lead_in_stands_first_and_shifts_the_same_draws():
    lim = CommandLimits()
    plain = make_schedule("forward", 30.0, np.random.default_rng(3), lim)
    led = make_schedule("forward", 32.0, np.random.default_rng(3), lim, lead_in_s=2.0)
    k = round(2.0 * GRID_HZ)
    assert np.abs(led.values[: k - round(0.2 * GRID_HZ)]).max() == 0.0  # standing (the smoothing blurs 0.15 s)
    np.testing.assert_allclose(led.values[k + 50 : k + 2000], plain.values[50:2000], atol=1e-12)
    with pytest.raises(ConfigError, match="lead_in_s"):
        make_schedule("forward", 10.0, np.random.default_rng(3), lim, lead_in_s=10.0)


def test_a_generated_robot_starts_still_so_the_filter_can_measure_its_gyro_bias():
    """The still start is what makes the vertical gyro bias observable (issue 12): with it, the
    bias about gravity that the filter initialises from the first second is within a few noise
    sigmas of the simulated truth, far inside the mems preset's turn-on spread (5.2e-3 rad/s).
    On a slope the leveller needs seconds: the robot settles until its trunk is still.
    (The horizontal parts may still carry a little of that creep; the filter observes those
    through tilt.)"""
    from xionet_sim.filter.priors import static_start_gyro_bias

    for seed, options in ((1, {}), (2, {}), (4, {"terrain": "slope"})):  # a slope levels slowly
        seq = simulate_sequence("go2", 6.0, seed, "mems", options)
        still = static_start_gyro_bias(seq.gyro, seq.accel, 200.0)
        assert still is not None, f"seed {seed}: the lead-in is not still"
        bias, sigma = still
        truth = seq.extras["gt_gyro_bias"][:200].mean(axis=0)
        up = frames.quat_to_rotmat(seq.gt_q[0])[2]  # world z in the sensor frame
        assert abs(float(up @ (bias - truth))) < 5e-4  # the noise of a 1 s mean is ~2.4e-4
        assert np.abs(bias - truth).max() < max(4 * sigma, 1e-3)
        assert np.linalg.norm(seq.gt_v[-200:], axis=1).mean() > 0.1  # and then it walks
    moving = simulate_sequence("go2", 6.0, 1, "mems", {"lead_in_s": 0.0})
    assert static_start_gyro_bias(moving.gyro, moving.accel, 200.0) is None
