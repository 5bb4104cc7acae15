"""The compiled EKF kernels (numba, optional) against the numpy reference path: same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from xionet_sim import frames
from xionet_sim.data.windows import network_frame
from xionet_sim.filter import kernels, so3
from xionet_sim.filter import synthetic as syn
from xionet_sim.filter.ekf import CloningEkf
from xionet_sim.filter.ekf import EkfConfig as _EkfConfig
from xionet_sim.filter.runner import GroundTruthSource, InitialState, run_filter

needs_numba = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed (optional 'fast' extra)")


def EkfConfig(**fields) -> _EkfConfig:
    """The filter in TLIO's zero-order-hold, gate-from-the-start mode: the synthetic
    trajectories here (``synthetic.py``, "discrete") are exact for that discretisation, so
    these tests check the filter's algebra to rounding. The defaults (midpoint hold, gate
    warm-up) are tested in test_filter_policies.py."""
    return _EkfConfig(**{"input_hold": "zero_order", "gate_warmup_s": 0.0, **fields})


@pytest.fixture
def numpy_path(monkeypatch):
    """Run the filter on its numpy reference path for the duration of a test."""
    monkeypatch.setattr(CloningEkf, "use_kernels", False)


class _Mixed:
    """Noisy ground truth, with NaN, non-PD covariance, an outlier, a skip, a wrong shape and a
    non-numeric displacement among them."""

    def __init__(self, tr):
        self.inner = GroundTruthSource(tr.p, 0.02, seed=3, q=tr.q)
        self.calls = 0

    def measure(self, x, i, j):
        assert x.shape == (6, 200) and x.dtype == np.float32
        self.calls += 1
        z, c = self.inner.measure(x, i, j)
        k = self.calls % 13
        return {1: (np.array([np.inf, 0, 0]), c), 2: (z, -c), 3: (z + 30.0, c), 4: None, 5: (z[:2], c),
                6: ("north", c), 7: (z[None], c)}.get(k, (z, c))


def _run_both(monkeypatch, make_source, cfg, seconds=40.0, seed=4):
    tr = syn.random_walk(seconds, seed=seed)
    gyro, accel, sg, sa = syn.add_imu_errors(tr, seed=seed + 1, gyro_bias=(2e-4, -1e-4, 3e-4))
    cfg.gyro_noise_var, cfg.accel_noise_var = sg**2, sa**2
    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v, index=3)
    out = {}
    for fast in (False, True):
        monkeypatch.setattr(CloningEkf, "use_kernels", fast)
        out[fast] = run_filter(tr.t, gyro, accel, make_source(tr), cfg, init)
    return out[False], out[True]


@needs_numba
@pytest.mark.parametrize("fej", [True, False])
def test_kernel_path_reproduces_the_numpy_filter(monkeypatch, fej):
    ref, fast = _run_both(monkeypatch, _Mixed, EkfConfig(meas_cov_scale=1.0, first_estimates=fej))
    assert fast.stats == ref.stats and ref.stats.rejected_invalid > 0 and ref.stats.rejected_gating > 0
    np.testing.assert_array_equal(fast.updates.status, ref.updates.status)
    np.testing.assert_allclose(fast.p, ref.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.v, ref.v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.R, ref.R, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast.b_g, ref.b_g, rtol=0, atol=1e-13)
    np.testing.assert_allclose(fast.b_a, ref.b_a, rtol=0, atol=1e-11)
    for name in ("sigma_p", "sigma_theta", "sigma_b_g", "sigma_b_a"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-9, atol=0)
    acc = ref.updates.accepted
    np.testing.assert_allclose(fast.updates.innovation[acc], ref.updates.innovation[acc], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.updates.S[acc], ref.updates.S[acc], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(fast.updates.mahalanobis2, ref.updates.mahalanobis2, rtol=1e-7)
    # the log: what was offered (NaN where it was not a 3-vector and a 3 x 3), in both paths
    for name in ("i", "j", "t_i", "t_j", "displacement", "covariance"):
        np.testing.assert_array_equal(getattr(fast.updates, name), getattr(ref.updates, name))
    bad_shape = ~np.isfinite(ref.updates.displacement).any(axis=1)
    assert bad_shape.sum() >= 2 and np.all(ref.updates.status[bad_shape] == "invalid")
    assert np.all(np.isnan(fast.updates.innovation[fast.updates.status == "invalid"]))


@needs_numba
def test_kernel_path_without_updates_and_with_sparse_clones(monkeypatch):
    """Propagation only, and a clone/update grid of 1 Hz (blocks of 200 samples)."""
    ref, fast = _run_both(monkeypatch, lambda tr: None, EkfConfig())
    np.testing.assert_allclose(fast.p, ref.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.sigma_p, ref.sigma_p, rtol=1e-9)
    cfg = EkfConfig(clone_every=200, update_every=200, meas_cov_scale=1.0)
    ref, fast = _run_both(monkeypatch, lambda tr: GroundTruthSource(tr.p, 0.02, seed=5, q=tr.q), cfg)
    assert fast.stats == ref.stats and ref.stats.accepted > 30
    np.testing.assert_allclose(fast.p, ref.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.sigma_theta, ref.sigma_theta, rtol=1e-9)


@needs_numba
def test_kernel_window_equals_network_frame():
    rng = np.random.default_rng(7)
    R = so3.exp(rng.normal(0, 1.0, (300, 3)))
    gyro, accel = rng.normal(0, 2, (320, 3)), rng.normal(0, 5, (320, 3))
    x, R_yaw = np.empty((6, 200), np.float32), np.empty((3, 3))
    kernels.network_window(gyro, accel, R, 20, 50, 250, x, R_yaw)
    x_ref, R_yaw_ref = network_frame(gyro[70:270], accel[70:270], R[50:250])
    np.testing.assert_allclose(R_yaw, R_yaw_ref, atol=1e-15)
    np.testing.assert_allclose(x, x_ref, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("fast", [False, True])
def test_block_propagation_equals_per_sample_on_both_paths(monkeypatch, fast):
    """The kernel's closed-form block transition (and the numpy scan) against per-sample
    propagation of the whole covariance, after an update so that first estimates act."""
    if fast and not kernels.HAVE_NUMBA:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(11)
    g200, a200 = rng.normal(0, 0.5, (200, 3)), rng.normal(0, 1, (200, 3)) + [0, 0, 9.81]
    gyro, accel = rng.normal(0, 0.8, (10, 3)), rng.normal(0, 2, (10, 3)) + [0, 0, 9.81]
    dt = 0.005 + 0.001 * rng.random(10)  # uneven steps too
    cfg = EkfConfig(gyro_bias_rw=3e-3, accel_bias_rw=2e-2)  # bias walks large enough to matter
    filters = []
    for _ in range(2):
        f = CloningEkf(cfg, so3.exp(np.array([0.3, -0.2, 0.9])), [0.4, -0.1, 0.05], [1.0, 2.0, 0.3],
                       [1e-3, -2e-3, 5e-4], [0.05, 0.02, -0.03])
        f.use_kernels = fast
        f.clone(0)
        f.propagate(g200, a200, np.full(200, 0.005))
        f.clone(200)
        h, _, _ = f.measurement_model(0, 200)
        assert f.update(0, 200, h + [0.05, -0.03, 0.02], np.eye(3) * 1e-3).status == "accepted"
        filters.append(f)
    a, b = filters
    a.propagate(gyro, accel, dt)
    b.propagate(gyro, accel, dt, per_sample=True)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-12 * np.abs(b.P).max())
    np.testing.assert_allclose(a.p, b.p, atol=1e-12)
    np.testing.assert_array_equal(a.P, a.P.T)


def test_numpy_path_fixture_runs_the_reference(numpy_path):
    """The fixture really selects the numpy path (so the comparisons above compare two paths)."""
    ekf = CloningEkf(EkfConfig(), np.eye(3), np.zeros(3), np.zeros(3))
    assert ekf.use_kernels is False


@needs_numba
def test_an_update_at_the_last_sample_is_fused_on_both_paths(monkeypatch):
    """The compiled loop fuses each measurement in the next block's call; the last one has no
    next block and is fused after the loop."""
    tr = syn.random_walk(10.0, seed=8)  # 2001 samples: the last one is an update instant
    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)
    out = {}
    for fast in (False, True):
        monkeypatch.setattr(CloningEkf, "use_kernels", fast)
        out[fast] = run_filter(tr.t, tr.gyro, tr.accel, GroundTruthSource(tr.p, 0.05, seed=1, q=tr.q),
                               EkfConfig(meas_cov_scale=1.0), init)
    ref, res = out[False], out[True]
    assert res.updates.j[-1] == len(tr.t) - 1 and res.updates.status[-1] == "accepted"
    assert res.stats == ref.stats
    np.testing.assert_allclose(res.p[-1], ref.p[-1], atol=1e-10)
    np.testing.assert_allclose(res.sigma_p[-1], ref.sigma_p[-1], rtol=1e-9)
    # the last row holds the updated state: without that one measurement it differs
    last = len(tr.t) - 1

    class SkipLast(GroundTruthSource):
        def measure(self, x, i, j, R_yaw=None):
            out = super().measure(x, i, j, R_yaw)
            return None if j == last else out

    skip = run_filter(tr.t, tr.gyro, tr.accel, SkipLast(tr.p, 0.05, seed=1, q=tr.q), EkfConfig(meas_cov_scale=1.0),
                      init)
    np.testing.assert_array_equal(skip.p[:-1], res.p[:-1])
    assert not np.array_equal(skip.p[-1], res.p[-1]) and np.all(res.sigma_p[-1] < skip.sigma_p[-1])


@pytest.mark.parametrize("fast", [False, True])
def test_a_source_without_windows_gets_none_and_the_same_result(monkeypatch, fast):
    if fast and not kernels.HAVE_NUMBA:
        pytest.skip("numba not installed")
    monkeypatch.setattr(CloningEkf, "use_kernels", fast)
    tr = syn.random_walk(12.0, seed=6)
    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)
    seen = []

    class Plain(GroundTruthSource):  # uses_window = False, inherited
        def measure(self, x, i, j, R_yaw=None):
            seen.append(x)
            return super().measure(x, i, j, R_yaw)

    class Windowed(GroundTruthSource):
        uses_window = True

    a = run_filter(tr.t, tr.gyro, tr.accel, Plain(tr.p, 0.02, seed=4, q=tr.q), EkfConfig(), init)
    b = run_filter(tr.t, tr.gyro, tr.accel, Windowed(tr.p, 0.02, seed=4, q=tr.q), EkfConfig(), init)
    assert seen and all(x is None for x in seen)
    np.testing.assert_array_equal(a.p, b.p)
    np.testing.assert_array_equal(a.updates.innovation, b.updates.innovation)


def test_ground_truth_source_noise_is_one_draw_per_measurement_in_call_order():
    """Noise drawn ahead in blocks is the stream of one ``standard_normal(3)`` per call, and the
    tabulated displacements equal the direct formula (forward spans and others)."""
    tr = syn.random_walk(3.0, seed=2)
    sigma = np.array([0.01, 0.02, 0.03])
    src = GroundTruthSource(tr.p, sigma, seed=9, q=tr.q)
    src.NOISE_BLOCK = 7  # several refills
    rng = np.random.default_rng(9)
    R = frames.quat_to_rotmat(tr.q)
    spans = [(0, 200), (10, 210), (5, 5), (300, 100), (20, 220), (400, 600)] * 3
    for i, j in spans:
        z, cov = src.measure(None, i, j)
        c, s = R[i, 0, 0] + R[i, 1, 1], R[i, 1, 0] - R[i, 0, 1]  # the swing-twist heading
        h = np.hypot(c, s)
        c, s = c / h, s / h
        d = tr.p[j] - tr.p[i]
        expected = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]) + sigma * rng.standard_normal(3)
        np.testing.assert_allclose(z, expected, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(cov, np.diag(sigma**2))


@needs_numba
def test_clipped_blocks_inflate_the_accel_noise_alike_on_both_paths(monkeypatch):
    """A clipping accelerometer (``accel_range``): both paths count the same clipped samples
    and give the same filter; the clipped blocks' velocity sigma grows beyond the unclipped run's."""
    rail = 9.0  # the synthetic walk's specific force passes 9 m/s^2 on some axis now and then

    def run(cfg):
        tr = syn.random_walk(40.0, seed=4)
        gyro, accel, sg, sa = syn.add_imu_errors(tr, seed=5)
        accel = np.clip(accel, -rail, rail)
        cfg.gyro_noise_var, cfg.accel_noise_var = sg**2, sa**2
        init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v, index=3)
        out = {}
        for fast in (False, True):
            monkeypatch.setattr(CloningEkf, "use_kernels", fast)
            out[fast] = run_filter(tr.t, gyro, accel, GroundTruthSource(tr.p, 0.02, seed=5, q=tr.q), cfg, init)
        return out[False], out[True]

    ref, fast = run(EkfConfig(meas_cov_scale=1.0, accel_range=rail))
    assert ref.stats.clipped_samples > 50 and fast.stats == ref.stats
    np.testing.assert_allclose(fast.p, ref.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.b_a, ref.b_a, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast.sigma_p, ref.sigma_p, rtol=1e-9, atol=0)
    plain, _ = run(EkfConfig(meas_cov_scale=1.0))
    assert plain.stats.clipped_samples == 0
    assert ref.sigma_p[200:].mean() > 1.05 * plain.sigma_p[200:].mean()
