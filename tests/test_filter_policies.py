"""The filter's defaults beyond TLIO's algebra: midpoint input hold, gate warm-up and recovery,
divergence detection, priors from the IMU, and the oracle rung on the project's own simulators."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from xionet_sim import frames
from xionet_sim.eval.pipeline import ekf_config_for, imu_preset_of, run_ekf
from xionet_sim.filter import kernels
from xionet_sim.filter import synthetic as syn
from xionet_sim.filter.ekf import CloningEkf, EkfConfig
from xionet_sim.filter.priors import GYRO_BIAS_PRIOR_CAP, config_for_imu, static_start_gyro_bias
from xionet_sim.filter.runner import GroundTruthSource, InitialState, dead_reckoning, run_filter
from xionet_sim.sim.imu import PRESETS

PATHS = [False, True] if kernels.HAVE_NUMBA else [False]


def _init(tr):
    return InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)


def _with_path(monkeypatch, fast):
    monkeypatch.setattr(CloningEkf, "use_kernels", fast)


def test_midpoint_hold_follows_sampled_motion_better_than_zero_order_hold():
    """IMU samples of continuous motion: the trapezoid rule (midpoint hold) integrates them with
    a far smaller attitude and position error than holding each sample over its step, whose
    half-sample lag a filter would otherwise read as gyro bias."""
    tr = syn.random_walk(20.0, seed=5)
    errs = {}
    for hold in ("midpoint", "zero_order"):
        dr = dead_reckoning(tr.t, tr.gyro, tr.accel, _init(tr), hold=hold)
        att = np.linalg.norm(frames.so3_log(np.einsum("nji,njk->nik", tr.R, dr.R)), axis=1)
        errs[hold] = (att.max(), np.linalg.norm(dr.p - tr.p, axis=1).max())
    assert errs["midpoint"][0] < 0.1 * errs["zero_order"][0]
    assert errs["midpoint"][1] < 0.5 * errs["zero_order"][1]


class _Liar(GroundTruthSource):
    """Ground truth with a 5 m offset on every measurement from ``bad_from`` seconds' worth of
    samples on: the gate rejects them, and the recovery policy must take over."""

    def __init__(self, p, q, bad_from: int, offset: float = 5.0):
        super().__init__(p, 0.01, q=q)
        self.bad_from, self.offset = bad_from, offset

    def measure(self, x, i, j, R_yaw=None):
        z, cov = super().measure(x, i, j, R_yaw=R_yaw)
        return (z + self.offset if i >= self.bad_from else z), cov


@pytest.mark.parametrize("fast", PATHS)
def test_warm_up_fuses_without_the_gate_and_recovery_opens_a_window(monkeypatch, fast):
    _with_path(monkeypatch, fast)
    tr = syn.random_walk(30.0, seed=1)
    # all measurements wrong by 5 m: inside the warm-up they are fused, after it gated until the
    # recovery policy passes them ungated for recovery_s
    cfg = EkfConfig(meas_cov_scale=1.0, gate_warmup_s=5.0, recovery_s=1.0, max_gated_in_a_row=10)
    res = run_filter(tr.t, tr.gyro, tr.accel, _Liar(tr.p, tr.q, bad_from=0), cfg, _init(tr))
    st = res.stats
    t_i = res.updates.t_i - tr.t[0]
    warm = res.updates.status[(res.updates.t_j - tr.t[0]) < 5.0]
    assert len(warm) > 0 and (warm == "accepted").all()
    assert st.ungated >= len(warm) and st.recoveries >= 1 and st.forced >= 1
    assert (res.updates.status[t_i > 20.0] == "accepted").any()  # never gated for ever


def test_warm_up_and_recovery_agree_on_both_paths(monkeypatch):
    if not kernels.HAVE_NUMBA:
        pytest.skip("numba not installed: only the numpy path exists")
    tr = syn.random_walk(20.0, seed=2)
    cfg = EkfConfig(meas_cov_scale=1.0, gate_warmup_s=3.0, recovery_s=0.5, max_gated_in_a_row=5)
    out = {}
    for fast in (False, True):
        _with_path(monkeypatch, fast)
        out[fast] = run_filter(tr.t, tr.gyro, tr.accel, _Liar(tr.p, tr.q, bad_from=1600, offset=0.5), cfg, _init(tr))
    assert out[False].stats == out[True].stats
    np.testing.assert_allclose(out[False].p, out[True].p, atol=1e-6)


@pytest.mark.parametrize("fast", PATHS)
def test_a_diverging_filter_is_stopped_and_never_scored(monkeypatch, fast):
    """Absurd measurements with the gate off drive the state past any physical bound: the
    runner stops, says why, and leaves NaN rather than a finite absurd trajectory."""
    _with_path(monkeypatch, fast)
    tr = syn.random_walk(20.0, seed=3)
    cfg = EkfConfig(gate_chi2=None, meas_cov_scale=1.0)
    res = run_filter(tr.t, tr.gyro, tr.accel, _Liar(tr.p, tr.q, bad_from=600, offset=500.0), cfg, _init(tr))
    assert res.stats.diverged and res.stats.diverged_at_s is not None
    assert np.isnan(res.p[-1]).all() and np.isfinite(res.p[0]).all()
    finite = np.isfinite(res.p).all(axis=1)
    assert np.abs(res.p[finite] - tr.p[finite]).max() < 600.0
    assert set(res.updates.status) <= {"accepted", "gated", "invalid"}  # every logged row was fused


def test_priors_follow_the_imu_preset():
    phone = config_for_imu(PRESETS["phone"])
    spec = PRESETS["phone"]
    # the turn-on sigma (8.7e-3 rad/s), capped where the yaw linearisation still holds
    assert np.hypot(spec.gyro_turn_on_bias, spec.gyro_bias_instability) > GYRO_BIAS_PRIOR_CAP
    assert phone.init_sigma_gyro_bias == GYRO_BIAS_PRIOR_CAP
    assert phone.init_sigma_gyro_bias >= 10 * EkfConfig().init_sigma_gyro_bias  # TLIO's 1e-4 fights a phone
    assert phone.init_sigma_accel_bias > EkfConfig().init_sigma_accel_bias
    tactical = config_for_imu(PRESETS["tactical"])
    assert tactical.init_sigma_gyro_bias < phone.init_sigma_gyro_bias
    # white noise never below TLIO's (the state has no scale-factor or misalignment terms)
    assert tactical.gyro_noise_var == EkfConfig().gyro_noise_var


def test_real_and_simulated_sequences_find_their_imu(synthetic_sequence):
    seq = synthetic_sequence
    sim = seq.replace(meta={**seq.meta, "simulator": "pedestrian", "imu": "phone"})
    assert imu_preset_of(sim) == "phone"
    assert imu_preset_of(seq.replace(meta={"phone": "Nexus5"})) == "phone_2g"
    assert imu_preset_of(seq.replace(meta={"phone": "iPhone5"})) == "phone"
    assert imu_preset_of(seq.replace(meta={"phone": "iPhone4S"})) == "phone_2g_100hz"
    assert imu_preset_of(seq.replace(meta={})) == "mems"
    # an error-free twin takes its preset's priors; the range is among them
    twin = seq.replace(meta={**seq.meta, "simulator": "pedestrian", "imu": "error_free:phone_2g"})
    assert imu_preset_of(twin) == "phone_2g"
    assert ekf_config_for(twin).accel_range == pytest.approx(PRESETS["phone_2g"].accel_range)
    assert config_for_imu(PRESETS["ideal"]).accel_range == 0.0  # no range known: nothing counts as clipped
    cfg = ekf_config_for(sim, {"meas_cov_scale": 3.0})
    assert cfg.meas_cov_scale == 3.0 and cfg.init_sigma_gyro_bias == config_for_imu(PRESETS["phone"]).init_sigma_gyro_bias


def test_static_start_sets_the_gyro_bias():
    tr = syn.static(3.0)
    bias = np.array([0.01, -0.005, 0.008])
    rng = np.random.default_rng(0)
    gyro = tr.gyro + bias + 1e-3 * rng.standard_normal(tr.gyro.shape)
    got = static_start_gyro_bias(gyro, tr.accel)
    assert got is not None and np.allclose(got[0], bias, atol=3e-4) and 1e-4 <= got[1] < 1e-3
    moving = syn.random_walk(3.0, seed=1)
    assert static_start_gyro_bias(moving.gyro, moving.accel) is None
    # a body settling after its start (a simulated Go2: ~0.01 rad/s mean, 0.016 std, all under
    # 0.05 rad/s) is motion, not bias: taking its mean locked a 0.01 rad/s error into the filter
    t = tr.t[:, None]
    settling = 0.01 + 0.015 * np.sin(2 * np.pi * 1.3 * t + np.array([0.0, 1.0, 2.0]))
    assert np.linalg.norm(settling[:200], axis=1).max() < 0.05
    assert static_start_gyro_bias(settling, tr.accel) is None
    # a rate that drifts slowly within the noise is kept, but its sigma says how far it drifted
    ramp = gyro + 0.004 * t  # +0.004 rad/s over the first second
    assert static_start_gyro_bias(ramp, tr.accel)[1] >= 0.0015


@pytest.mark.parametrize("platform", ["go2", "pedestrian"])
def test_oracle_rung_a_on_the_simulators_with_an_ideal_imu(platform):
    """The filter fed its own IMU's true displacements (1 cm) follows a 120 s simulated walk
    to <= 0.3 m once the sensor itself is not the problem: the rung the real IMU presets then
    stand on (see the report's ladder) measures the IMU error model, not the filter."""
    if platform == "go2":
        from xionet_sim.sim.quadruped import simulate_sequence
    else:
        from xionet_sim.sim.pedestrian import simulate_sequence
    seq = simulate_sequence(platform, 120.0, 1001, "ideal")
    traj, res = run_ekf(seq, GroundTruthSource(seq.gt_p, 0.01, q=seq.gt_q),
                        ekf_config_for(seq, {"meas_cov_scale": 1.0}), target="imu")
    e = np.linalg.norm(traj.p_est - traj.p_gt, axis=1)
    assert np.sqrt(np.mean(e**2)) <= 0.3 and not res.stats.diverged
    k = np.arange(400, len(e), 400)
    nees = np.mean(np.sum(((traj.p_est[k] - traj.p_gt[k]) / res.sigma_p[k]) ** 2, axis=1))
    assert nees < 6.0


def test_gate_off_filter_on_an_error_free_go2_turning_in_place_does_not_diverge():
    """Oracle rung a0 with the gate off: a Go2 that turns in place at up to 2 rad/s, its IMU
    without errors, 1 cm true displacements. With the mems preset's own gyro-bias prior
    (5.2e-3 rad/s) the unobservable yaw sigma reached 8.5 deg at 45 s and the filter diverged
    at 47 s; with the capped prior it follows the sequence to centimetres."""
    from xionet_sim.sim.quadruped import simulate_sequence

    seq = simulate_sequence("go2", 60.0, 1002, "error_free:mems")
    cfg = ekf_config_for(seq, {"meas_cov_scale": 1.0, "gate_chi2": None})
    # no still-start bias initialisation (the robot now starts standing): it would replace the
    # prior this test is about with the still start's much smaller sigma
    traj, res = run_ekf(seq, GroundTruthSource(seq.gt_p, 0.01, q=seq.gt_q), cfg, static_bias=False, target="imu")
    e = np.linalg.norm(traj.p_est - traj.p_gt, axis=1)
    assert not res.stats.diverged and np.sqrt(np.mean(e**2)) < 0.3
    wide = dataclasses.replace(cfg, init_sigma_gyro_bias=np.hypot(PRESETS["mems"].gyro_turn_on_bias,
                                                                 PRESETS["mems"].gyro_bias_instability))
    _, res_wide = run_ekf(seq, GroundTruthSource(seq.gt_p, 0.01, q=seq.gt_q), wide, static_bias=False, target="imu")
    assert res_wide.stats.diverged  # the evidence for the cap


def test_body_displacements_into_a_phone_state_do_not_diverge():
    """Oracle rung (b): the network's target is the body, the filter's state the phone. With the
    lever variance the pipeline adds for such sequences, true body displacements do not drive
    the filter to divergence (without it they did: 4 of 4 simulated 120 s pedestrians with the
    uncapped gyro-bias prior, 2 of 3 with the capped one)."""
    from xionet_sim.sim.pedestrian import simulate_sequence

    seq = simulate_sequence("pedestrian", 120.0, 1001, "phone")
    cfg = ekf_config_for(seq, {"meas_cov_scale": 1.0})
    assert cfg.meas_cov_add > 0.0
    traj, res = run_ekf(seq, GroundTruthSource(seq.target_p, 0.01, q=seq.gt_q), cfg)
    assert not res.stats.diverged and np.isfinite(traj.p_est).all()
    bare = ekf_config_for(seq, {"meas_cov_scale": 1.0, "meas_cov_add": 0.0})
    _, res0 = run_ekf(seq, GroundTruthSource(seq.target_p, 0.01, q=seq.gt_q), bare)
    assert res0.stats.diverged  # the evidence for the added variance


def test_ground_truth_with_lost_frames_gives_invalid_measurements_not_a_crash():
    """Real recordings lose motion-capture frames (NaN): the oracle source must not fail on
    them; a measurement starting at a lost frame is NaN and counted as invalid."""
    tr = syn.random_walk(10.0, seed=4)
    q, p = tr.q.copy(), tr.p.copy()
    q[300:340], p[300:340] = np.nan, np.nan
    res = run_filter(tr.t, tr.gyro, tr.accel, GroundTruthSource(p, 0.01, q=q), EkfConfig(), _init(tr))
    assert res.stats.rejected_invalid > 0 and res.stats.accepted > 0 and not res.stats.diverged


def test_a_filter_that_knows_its_accelerometer_clips_follows_running_in_hand():
    """Oracle rung a on running with the phone in hand, an otherwise error-free IMU clipping at
    +-2 g per axis (the Nexus 5: a fifth of the samples clip): told the range, the filter lets
    the displacements carry the velocity through the clipped blocks; not told, it gates the
    honest updates and drifts (here 0.13 m told, 4.4 m not; at 120 s, seed 1002 with all sensor
    errors: 45.1 m not told, 8.5 m told, 7.0 m for the same sensor without clipping)."""
    import dataclasses

    from xionet_sim.sim import imu as imu_mod
    from xionet_sim.sim.pedestrian import simulate_sequence

    spec = dataclasses.replace(imu_mod.error_free(imu_mod.PRESETS["phone_2g"]), accel_range=2 * imu_mod.G_UNIT)
    saved = imu_mod.PRESETS["phone_2g"]
    imu_mod.PRESETS["phone_2g"] = spec
    try:
        seq = simulate_sequence("pedestrian", 40.0, 7, "phone_2g",
                                {"scenario": "straight", "placement": "running_hand", "lead_in_s": 2.0, "lead_out_s": 0.0})
    finally:
        imu_mod.PRESETS["phone_2g"] = saved
    cfg = ekf_config_for(seq, {"meas_cov_scale": 1.0})
    assert cfg.accel_range == pytest.approx(2 * imu_mod.G_UNIT)  # from the phone's preset
    ates = {}
    for told in (True, False):
        traj, res = run_ekf(seq, GroundTruthSource(seq.gt_p, 0.01, q=seq.gt_q),
                            dataclasses.replace(cfg, accel_range=cfg.accel_range if told else 0.0), target="imu")
        ates[told] = float(np.sqrt(np.nanmean(np.sum((traj.p_est - traj.p_gt) ** 2, axis=1))))
        if told:
            assert res.stats.clipped_samples > 0.1 * len(seq.t) and res.stats.rejected_gating == 0
    assert ates[True] < 0.5 and ates[True] < 0.25 * ates[False], ates
