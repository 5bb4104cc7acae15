"""The cloning EKF: closed-form motion, Jacobians by finite differences, consistency, guards."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from xionet_sim import frames
from xionet_sim.config import load_toml
from xionet_sim.data.windows import network_frame
from xionet_sim.errors import ConfigError, FilterError
from xionet_sim.eval import metrics
from xionet_sim.filter import so3
from xionet_sim.filter import synthetic as syn
from xionet_sim.filter.ekf import CHI2_3DOF_999, CloningEkf
from xionet_sim.filter.ekf import EkfConfig as _EkfConfig
from xionet_sim.filter.runner import GroundTruthSource, InitialState, dead_reckoning, run_filter

EXACT = {"meas_cov_scale": 1.0, "gate_chi2": None, "gyro_noise_var": 1e-12, "accel_noise_var": 1e-10}
"""A filter told the truth: noise-free IMU, measurement covariance as given."""


def EkfConfig(**fields) -> _EkfConfig:
    """The filter in TLIO's zero-order-hold, gate-from-the-start mode: the synthetic
    trajectories here (``synthetic.py``, "discrete") are exact for that discretisation, so
    these tests check the filter's algebra to rounding. The defaults (midpoint hold, gate
    warm-up) are tested in test_filter_policies.py."""
    return _EkfConfig(**{"input_hold": "zero_order", "gate_warmup_s": 0.0, **fields})


def _gt_init(tr, **kw):
    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)
    for k, v in kw.items():
        setattr(init, k, v)
    return init


# ---- so3 helpers -------------------------------------------------------------------------------

def test_so3_exp_matches_frames_and_left_jacobian_by_finite_differences():
    rng = np.random.default_rng(0)
    phi = np.concatenate([rng.normal(0, 1.0, (20, 3)), rng.normal(0, 1e-6, (5, 3)), np.zeros((1, 3))])
    np.testing.assert_allclose(so3.exp(phi), frames.so3_exp(phi), atol=1e-14)
    np.testing.assert_allclose(so3.skew(phi), frames.skew(phi))
    for p in phi[:5]:
        _, Jl = so3.exp_and_left_jacobian(p)
        eps = 1e-6
        for k in range(3):
            d = np.zeros(3)
            d[k] = eps
            # Exp(phi + d) = Exp(J_l d) Exp(phi)  =>  J_l e_k = Log(Exp(phi + d) Exp(phi)^T) / eps
            col = frames.so3_log(so3.exp(p + d) @ so3.exp(p).T) / eps
            np.testing.assert_allclose(Jl[:, k], col, atol=1e-6)


def test_prefix_products_equal_sequential_products():
    dR = so3.exp(np.random.default_rng(1).normal(0, 0.3, (37, 3)))
    R0 = so3.exp(np.array([0.1, 0.2, 0.3]))
    out = so3.prefix_products(R0, dR)
    R = R0
    for k in range(37):
        R = R @ dR[k]
        np.testing.assert_allclose(out[k], R, atol=1e-13)


def test_network_input_is_invariant_to_a_global_heading_error():
    """Why GroundTruthSource(frame='true') models a perfect network: the window rotated by an
    attitude with a global yaw error is the same window."""
    tr = syn.random_walk(3.0, seed=2)
    x, _ = network_frame(tr.gyro[:200], tr.accel[:200], tr.R[:200])
    x_err, _ = network_frame(tr.gyro[:200], tr.accel[:200], frames.yaw_rotation(0.7) @ tr.R[:200])
    np.testing.assert_allclose(x_err, x, atol=1e-5)


# ---- closed-form motion --------------------------------------------------------------------------

def test_static_imu_keeps_the_filter_at_rest():
    tr = syn.static(10.0)
    res = run_filter(tr.t, tr.gyro, tr.accel, None, EkfConfig(), _gt_init(tr))
    assert np.abs(res.p).max() < 1e-9 and np.abs(res.v).max() < 1e-9
    np.testing.assert_allclose(res.R, np.broadcast_to(np.eye(3), res.R.shape), atol=1e-12)
    # and with (exact, zero) displacement measurements it stays there while its sigmas shrink
    src = GroundTruthSource(tr.p, 1e-4, seed=0, q=tr.q)
    res = run_filter(tr.t, tr.gyro, tr.accel, src, EkfConfig(**EXACT), _gt_init(tr, v=np.array([0.05, 0, 0])))
    assert res.stats.accepted == 181
    assert np.linalg.norm(res.p[-1]) < 1e-3 and np.linalg.norm(res.v[-1]) < 1e-3


@pytest.mark.parametrize("make", [syn.constant_velocity, syn.constant_turn])
@pytest.mark.parametrize("sampling", ["discrete", "sampled"])
def test_constant_velocity_and_turn_stay_within_millimetres(make, sampling):
    """Exact IMU (either sampling) and 0.1 mm displacement noise: under 1 mm for 20 s."""
    tr = make(duration_s=20.0, sampling=sampling)
    src = GroundTruthSource(tr.p, 1e-4, seed=1, q=tr.q)
    res = run_filter(tr.t, tr.gyro, tr.accel, src, EkfConfig(**EXACT), _gt_init(tr))
    err = np.linalg.norm(res.p - tr.p, axis=1)
    assert err.max() < 1e-3, err.max()
    assert res.stats.accepted == len(res.updates.i) == 381 and res.stats.rejected == 0


def test_an_initial_velocity_error_is_removed_on_a_turn():
    """5 cm/s of initial velocity error: 6 cm of drift before the first update (t = 1 s), then
    millimetres. (On a straight line the heading and the velocity direction form one
    unobservable mode, so there a velocity error leaves a slowly growing heading offset.)"""
    tr = syn.constant_turn(duration_s=20.0, sampling="sampled")
    src = GroundTruthSource(tr.p, 1e-4, seed=1, q=tr.q)
    res = run_filter(tr.t, tr.gyro, tr.accel, src, EkfConfig(**EXACT),
                     _gt_init(tr, v=tr.v[0] + np.array([0.05, -0.03, 0.0])))
    err = np.linalg.norm(res.p - tr.p, axis=1)
    assert err[:200].max() > 0.04
    assert err[400:].max() < 6e-3, err[400:].max()
    assert np.abs(res.v[-1] - tr.v[-1]).max() < 1e-3


def test_dead_reckoning_is_the_filters_propagation():
    tr = syn.random_walk(5.0, seed=3)
    init = _gt_init(tr)
    dr = dead_reckoning(tr.t, tr.gyro, tr.accel, init, hold="zero_order")
    res = run_filter(tr.t, tr.gyro, tr.accel, None, EkfConfig(), init)
    np.testing.assert_allclose(dr.p, res.p, atol=1e-9)
    np.testing.assert_allclose(dr.R, res.R, atol=1e-12)
    # discrete-consistent IMU: strapdown reproduces the trajectory up to the trapezoid rule
    trd = syn.random_walk(5.0, seed=3, sampling="discrete")
    drd = dead_reckoning(trd.t, trd.gyro, trd.accel, _gt_init(trd), hold="zero_order")
    assert np.abs(drd.p - trd.p).max() < 1e-4
    np.testing.assert_allclose(drd.R, trd.R, atol=1e-10)


# ---- linearisation -------------------------------------------------------------------------------

def _filter_with_clones(seed=0):
    rng = np.random.default_rng(seed)
    R0 = so3.exp(np.array([0.25, -0.35, 1.1]))  # tilted: roll/pitch couple into the heading
    ekf = CloningEkf(EkfConfig(), R0, [0.5, 0.2, 0.0], [1.0, 2.0, 0.3])
    ekf.clone(0)
    ekf.propagate(rng.normal(0, 0.5, (200, 3)), rng.normal(0, 1, (200, 3)) + [0, 0, 9.81], np.full(200, 0.005))
    ekf.clone(200)
    return ekf


def test_measurement_jacobian_matches_finite_differences():
    ekf = _filter_with_clones()
    h0, H, cols = ekf.measurement_model(0, 200)
    si, sj = ekf.slot_of(0), ekf.slot_of(200)
    eps = 1e-7
    num = np.zeros((3, 9))
    for k in range(9):
        d = np.zeros(3)
        d[k % 3] = eps
        saved = ekf.clone_R.copy(), ekf.clone_p.copy()
        if k < 3:
            ekf.clone_R[si] = so3.exp(d) @ ekf.clone_R[si]  # left perturbation
        elif k < 6:
            ekf.clone_p[si] += d
        else:
            ekf.clone_p[sj] += d
        num[:, k] = (ekf.measurement_model(0, 200)[0] - h0) / eps
        ekf.clone_R, ekf.clone_p = saved
    np.testing.assert_allclose(H, num, atol=1e-6)
    assert np.abs(H[:, :3]).max() > 0.1  # the heading part is really there
    # a global rotation about z (heading) and a global translation are unobservable: H N = 0
    ez = np.array([0.0, 0.0, 1.0])
    n_yaw = np.concatenate([ez, np.cross(ez, ekf.clone_p[si]), np.cross(ez, ekf.clone_p[sj])])
    n_trans = np.concatenate([np.zeros((3, 3)), np.eye(3), np.eye(3)])
    np.testing.assert_allclose(H @ n_yaw, 0.0, atol=1e-12)
    np.testing.assert_allclose(H @ n_trans, 0.0, atol=1e-12)
    assert list(cols[:3]) == list(range(15 + 6 * si, 15 + 6 * si + 3))


def test_block_covariance_propagation_equals_per_sample_propagation():
    rng = np.random.default_rng(4)
    gyro, accel = rng.normal(0, 0.8, (10, 3)), rng.normal(0, 2, (10, 3)) + [0, 0, 9.81]
    dt = 0.005 + 0.001 * rng.random(10)  # uneven steps too
    a, b = _filter_with_clones(1), _filter_with_clones(1)
    for f in (a, b):  # an update first, so that the first-estimates correction is non-zero
        h, _, _ = f.measurement_model(0, 200)
        assert f.update(0, 200, h + [0.05, -0.03, 0.02], np.eye(3) * 1e-3).status == "accepted"
        assert np.linalg.norm(f.v - f.v_prior) > 1e-3
    a.propagate(gyro, accel, dt)
    b.propagate(gyro, accel, dt, per_sample=True)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-12 * np.abs(b.P).max())
    np.testing.assert_allclose(a.p, b.p)
    np.testing.assert_array_equal(a.P, a.P.T)


def test_first_estimates_keep_the_heading_direction_unobservable_in_propagation():
    """After an update moved v and p, the block transition maps the heading null vector at the
    pre-update (first) estimates onto the one at the propagated estimates; without FEJ it does not."""
    rng = np.random.default_rng(6)
    gyro, accel = rng.normal(0, 0.8, (10, 3)), rng.normal(0, 2, (10, 3)) + [0, 0, 9.81]
    dt = np.full(10, 0.005)
    ez = np.array([0.0, 0.0, 1.0])
    for fej in (True, False):
        f = _filter_with_clones(2)
        f.config = EkfConfig(first_estimates=fej)
        h, _, _ = f.measurement_model(0, 200)
        f.update(0, 200, h + [0.3, -0.2, 0.1], np.eye(3) * 1e-3)
        n_before = np.concatenate([ez, np.cross(ez, f.v_prior), np.cross(ez, f.p_prior), np.zeros(6)])
        P0 = f.P.copy()
        f.P[:] = 0.0
        f.P[:15, :15] = np.outer(n_before, n_before)  # propagate the null vector as a covariance
        f.config = EkfConfig(first_estimates=fej, gyro_noise_var=0.0, accel_noise_var=0.0, gyro_bias_rw=0.0,
                             accel_bias_rw=0.0)
        f._q_template = f._noise_template(f.config).reshape(4, -1)
        f.propagate(gyro, accel, dt)
        n_after = np.concatenate([ez, np.cross(ez, f.v), np.cross(ez, f.p), np.zeros(6)])
        residual = np.abs(f.P[:15, :15] - np.outer(n_after, n_after)).max()
        if fej:
            assert residual < 1e-12, residual
        else:
            assert residual > 1e-3, residual
        f.P[:] = P0


def test_propagation_jacobian_matches_finite_differences_of_the_nominal_model():
    """F (accumulated over a block) against re-propagating a perturbed nominal state."""
    rng = np.random.default_rng(5)
    gyro, accel = rng.normal(0, 0.8, (10, 3)), rng.normal(0, 2, (10, 3)) + [0, 0, 9.81]
    dt = np.full(10, 0.005)
    base = CloningEkf(EkfConfig(), so3.exp(np.array([0.2, 0.1, -0.4])), [1.0, 0.5, 0.1], [0.0, 0.0, 0.0],
                      [0.01, -0.02, 0.005], [0.1, 0.0, -0.1])
    _, _, _, F, Q = base._step_terms(gyro, accel, dt)
    from xionet_sim.filter.ekf import accumulate_transition
    Phi, _ = accumulate_transition(F, Q)

    def run(dx):
        e = CloningEkf(EkfConfig(), base.R, base.v, base.p, base.b_g, base.b_a)
        e._inject(np.concatenate([dx, np.zeros(e.dim - 15)]))
        e.propagate(gyro, accel, dt)
        return e

    ref = run(np.zeros(15))
    eps = 1e-7
    num = np.zeros((15, 15))
    for k in range(15):
        dx = np.zeros(15)
        dx[k] = eps
        e = run(dx)
        num[0:3, k] = frames.so3_log(e.R @ ref.R.T) / eps
        num[3:6, k] = (e.v - ref.v) / eps
        num[6:9, k] = (e.p - ref.p) / eps
        num[9:12, k] = (e.b_g - ref.b_g) / eps
        num[12:15, k] = (e.b_a - ref.b_a) / eps
    np.testing.assert_allclose(Phi, num, atol=2e-6)


# ---- estimation ----------------------------------------------------------------------------------

def _noisy_walk(duration, seed, gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0)):
    tr = syn.random_walk(duration, seed=seed, sampling="discrete")  # the noise model is then exact
    gyro, accel, sg, sa = syn.add_imu_errors(tr, seed=seed + 100, gyro_bias=gyro_bias, accel_bias=accel_bias)
    cfg = EkfConfig(gyro_noise_var=sg**2, accel_noise_var=sa**2, gyro_bias_rw=1e-6, accel_bias_rw=1e-5,
                    init_sigma_gyro_bias=2e-3, init_sigma_accel_bias=0.1, meas_cov_scale=1.0)
    return tr, gyro, accel, cfg


def test_injected_biases_are_estimated():
    """Accel biases and the tilt-axis gyro biases are well observed in two minutes of walking;
    the heading-rate bias (gyro z) only weakly, so it is checked against its own sigma."""
    bg, ba = np.array([1e-3, -1.5e-3, 1e-3]), np.array([0.06, -0.05, 0.08])
    tr, gyro, accel, cfg = _noisy_walk(120.0, seed=11, gyro_bias=bg, accel_bias=ba)
    src = GroundTruthSource(tr.p, 0.01, seed=12, q=tr.q)
    res = run_filter(tr.t, gyro, accel, src, cfg, _gt_init(tr))
    assert np.all(np.abs(res.b_a[-1] - ba) < 0.05 * np.abs(ba)), (res.b_a[-1], ba)
    assert np.all(np.abs(res.b_g[-1, :2] - bg[:2]) < 0.1 * np.abs(bg[:2])), (res.b_g[-1], bg)
    assert np.all(np.abs(res.b_g[-1] - bg) < 3.0 * res.sigma_b_g[-1])
    assert np.all(np.abs(res.b_a[-1] - ba) < 3.0 * res.sigma_b_a[-1])
    assert res.sigma_b_g[-1, 2] < 0.5 * cfg.init_sigma_gyro_bias  # learned something about z
    assert np.all(res.sigma_b_a[-1] < 0.1 * cfg.init_sigma_accel_bias)
    # convergence, not luck: the estimates after 10 s were further off than the final ones
    k = 2000
    assert np.linalg.norm(res.b_a[k] - ba) > 2 * np.linalg.norm(res.b_a[-1] - ba)
    assert np.linalg.norm(res.b_g[k, :2] - bg[:2]) > 2 * np.linalg.norm(res.b_g[-1, :2] - bg[:2])


def _position_nees(res, tr):
    """Mean position NEES (dimension 3, per-axis marginal sigmas) every 2 s after the first 2 s.
    One run's errors are correlated in time, so this is a coarse check: its tolerance is wide,
    but a filter that is over- or under-confident by 3x in sigma fails it."""
    k = np.arange(400, len(tr.t), 400)
    return float(np.mean(np.sum(((res.p[k] - tr.p[k]) / res.sigma_p[k]) ** 2, axis=1)))


def test_ten_minute_walk_beats_dead_reckoning_and_is_consistent():
    tr, gyro, accel, cfg = _noisy_walk(600.0, seed=21, gyro_bias=(3e-4, -2e-4, 4e-4), accel_bias=(0.03, -0.02, 0.04))
    sigma = np.array([0.02, 0.02, 0.01])
    init = _gt_init(tr)
    res = run_filter(tr.t, gyro, accel, GroundTruthSource(tr.p, sigma, seed=22, q=tr.q), cfg, init)
    dr = dead_reckoning(tr.t, gyro, accel, init)
    ate_ekf, ate_dr = metrics.ate(res.p, tr.p), metrics.ate(dr.p, tr.p)
    assert ate_ekf < 0.01 * ate_dr, (ate_ekf, ate_dr)
    assert ate_ekf < 5.0
    # innovation consistency (measurement dimension 3): NIS mean 3, and its chi2(3) quantile
    acc = res.updates.accepted
    nis = res.updates.mahalanobis2[acc]
    assert acc.sum() >= 0.99 * len(acc)
    assert 2.8 < nis.mean() < 3.2, nis.mean()
    assert 0.98 < np.mean(nis < chi2.ppf(0.99, 3)) < 1.0
    # state consistency, position block (dimension 3)
    nees_fej = _position_nees(res, tr)
    assert 1.0 / 3.0 < nees_fej < 9.0, nees_fej
    # the plain EKF (no first-estimates Jacobians) gains spurious heading information and
    # becomes overconfident over the 10 minutes: the reason FEJ is on by default
    cfg.first_estimates = False
    plain = run_filter(tr.t, gyro, accel, GroundTruthSource(tr.p, sigma, seed=22, q=tr.q), cfg, init)
    assert _position_nees(plain, tr) > 3.0 * nees_fej


# ---- guards ---------------------------------------------------------------------------------------

class _Faulty:
    """Exact measurements, except NaN, a non-PD covariance and a 50 m outlier at chosen updates."""

    def __init__(self, tr):
        self.inner = GroundTruthSource(tr.p, 0.01, seed=0, q=tr.q)
        self.calls = 0

    def measure(self, x, i, j):
        self.calls += 1
        z, c = self.inner.measure(x, i, j)
        if self.calls % 10 == 1:
            return np.array([np.nan, 0, 0]), c
        if self.calls % 10 == 2:
            return z, -c
        if self.calls % 10 == 3:
            return z + 50.0, c
        if self.calls % 10 == 4:
            return None
        return z, c


def test_bad_measurements_are_rejected_counted_and_never_propagated():
    tr = syn.random_walk(30.0, seed=5)
    src = _Faulty(tr)
    res = run_filter(tr.t, tr.gyro, tr.accel, src, EkfConfig(meas_cov_scale=1.0), _gt_init(tr))
    n = src.calls
    assert res.stats.rejected_invalid == 2 * ((n + 9) // 10) - (1 if n % 10 == 1 else 0)
    assert res.stats.rejected_gating == len(range(3, n + 1, 10))
    assert res.stats.skipped == len(range(4, n + 1, 10))
    assert res.stats.accepted == len(res.updates.i) - res.stats.rejected
    assert set(np.unique(res.updates.status)) == {"accepted", "gated", "invalid"}
    assert np.all(np.isfinite(res.p)) and np.all(np.isfinite(res.sigma_p))
    assert metrics.ate(res.p, tr.p) < 0.05
    gated = res.updates.status == "gated"
    assert np.all(res.updates.mahalanobis2[gated] > CHI2_3DOF_999)


def test_config_defaults_toml_and_errors(tmp_path):
    assert CHI2_3DOF_999 == pytest.approx(chi2.ppf(0.999, 3), rel=1e-12)
    c = EkfConfig()
    assert (c.clone_every, c.update_every, c.window, c.n_clones) == (10, 10, 200, 21)
    path = tmp_path / "ekf.toml"
    path.write_text("[ekf]\nmeas_cov_scale = 3\nupdate_every = 20\ngate_chi2 = 11.3\n")
    c = load_toml(_EkfConfig, path, "ekf")
    assert c.meas_cov_scale == 3.0 and c.update_every == 20 and c.gate_chi2 == 11.3
    path.write_text("[ekf]\ngate_chi2 = 0\nfirst_estimates = false\n")
    c = load_toml(_EkfConfig, path, "ekf")
    assert c.gate_chi2 is None and c.first_estimates is False
    path.write_text("[ekf]\nupdate_every = 15\n")
    with pytest.raises(ConfigError, match="clone_every"):
        load_toml(_EkfConfig, path, "ekf")
    path.write_text("[ekf]\nmeas_cov_scal = 3\n")
    with pytest.raises(ConfigError, match="meas_cov_scal"):
        load_toml(_EkfConfig, path, "ekf")
    tr = syn.static(2.0)
    with pytest.raises(FilterError, match="gyro"):
        run_filter(tr.t, tr.gyro[:-1], tr.accel, None, EkfConfig(), _gt_init(tr))
    bad = tr.gyro.copy()
    bad[5, 0] = np.nan
    with pytest.raises(FilterError, match="NaN"):
        run_filter(tr.t, bad, tr.accel, None, EkfConfig(), _gt_init(tr))


def test_static_start_levels_on_gravity():
    R_true = so3.exp(np.array([0.1, -0.2, 0.0]))
    accel = np.tile(R_true.T @ np.array([0, 0, 9.81]), (300, 1))
    gyro = np.tile([1e-3, -2e-3, 5e-4], (300, 1))
    init = InitialState.static_start(accel, gyro)
    np.testing.assert_allclose(init.R @ accel[0], [0, 0, 9.81], atol=1e-9)
    assert frames.heading_of(init.R) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(init.b_g, gyro[0])
    assert np.all(init.v == 0)


def test_ground_truth_source_frames_and_result_quaternions():
    tr = syn.random_walk(4.0, seed=8)
    R_yaw = frames.yaw_rotation(0.3)
    true_src = GroundTruthSource(tr.p, 0.0, seed=0, q=tr.q)
    filt_src = GroundTruthSource(tr.p, 0.0, seed=0, frame="filter")
    d = tr.p[250] - tr.p[50]
    z, cov = true_src.measure(None, 50, 250)
    np.testing.assert_array_equal(cov, 0.0)
    np.testing.assert_allclose(z, frames.yaw_rotation(frames.heading_of(tr.R[50])).T @ d, atol=1e-12)
    z, _ = filt_src.measure(None, 50, 250, R_yaw=R_yaw)
    np.testing.assert_allclose(z, R_yaw.T @ d, atol=1e-12)
    with pytest.raises(FilterError, match="'q'"):
        GroundTruthSource(tr.p, 0.01)
    res = run_filter(tr.t, tr.gyro, tr.accel, filt_src, EkfConfig(), _gt_init(tr))
    assert res.stats.accepted == 0 and res.stats.rejected_invalid == 61  # zero noise: singular covariance
    res = run_filter(tr.t, tr.gyro, tr.accel, GroundTruthSource(tr.p, 0.01, frame="filter"), EkfConfig(),
                     _gt_init(tr))
    assert res.stats.accepted == 61
    np.testing.assert_allclose(frames.quat_to_rotmat(res.q), res.R, atol=1e-9)


def test_start_index_offsets_the_run_and_the_source_indices():
    tr = syn.random_walk(4.0, seed=9)
    k0 = 37
    seen = []

    class Recorder(GroundTruthSource):
        uses_window = True  # it checks the window

        def measure(self, x, i, j, R_yaw=None):
            seen.append((i, j))
            assert x.shape == (6, 200) and x.dtype == np.float32
            return super().measure(x, i, j, R_yaw)

    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v, index=k0)
    res = run_filter(tr.t, tr.gyro, tr.accel, Recorder(tr.p, 0.01, q=tr.q), EkfConfig(), init)
    assert len(res.t) == len(tr.t) - k0 and res.t[0] == tr.t[k0]
    assert seen[0] == (k0, k0 + 200) and all(j - i == 200 and (i - k0) % 10 == 0 for i, j in seen)
    np.testing.assert_array_equal(res.updates.i, [i for i, _ in seen])
    assert metrics.ate(res.p, tr.p[k0:]) < 0.02


@pytest.mark.parametrize("limit", [0, 20])
def test_a_lost_filter_recovers_only_with_forced_updates(limit):
    """Start 1 m/s off with a covariance that claims 1 cm/s: every honest measurement then looks
    like an outlier. A filter that only gates drifts for good; after ``max_gated_in_a_row``
    rejections the next measurement is fused and the filter locks back on (the position error
    collected while lost stays: displacements do not observe absolute position)."""
    tr = syn.constant_turn(duration_s=30.0, sampling="discrete")
    src = GroundTruthSource(tr.p, 0.01, seed=2, q=tr.q)
    cfg = EkfConfig(meas_cov_scale=1.0, init_sigma_velocity=0.01, max_gated_in_a_row=limit)
    res = run_filter(tr.t, tr.gyro, tr.accel, src, cfg, _gt_init(tr, v=tr.v[0] + np.array([1.0, 0.0, 0.0])))
    err = np.linalg.norm(res.p - tr.p, axis=1)
    assert res.stats.rejected_gating > 0
    if limit == 0:
        assert res.stats.forced == 0 and res.stats.accepted < 10
        assert err[-1] > 50.0
    else:
        assert res.stats.forced >= 1
        assert np.all(res.updates.status[-100:] == "accepted")
        assert np.abs(res.v[-1] - tr.v[-1]).max() < 0.05
        assert abs(err[-1] - err[-1000]) < 0.05 and err[-1] < 2.0


def test_forced_updates_are_the_same_on_both_paths():
    """The numpy and compiled paths count forced updates identically."""
    from xionet_sim.filter import kernels

    if not kernels.HAVE_NUMBA:
        pytest.skip("numba not installed: only the numpy path exists")
    tr = syn.constant_turn(duration_s=15.0, sampling="discrete")
    cfg = EkfConfig(meas_cov_scale=1.0, init_sigma_velocity=0.01, max_gated_in_a_row=5)
    init = _gt_init(tr, v=tr.v[0] + np.array([1.0, 0.0, 0.0]))
    out = []
    for use in (False, True):
        old = CloningEkf.use_kernels
        CloningEkf.use_kernels = use
        try:
            res = run_filter(tr.t, tr.gyro, tr.accel, GroundTruthSource(tr.p, 0.01, seed=2, q=tr.q), cfg, init)
        finally:
            CloningEkf.use_kernels = old
        out.append(res)
    assert out[0].stats == out[1].stats and out[0].stats.forced > 0
    assert np.abs(out[0].p - out[1].p).max() < 1e-6
