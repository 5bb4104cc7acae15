"""Metrics: hand-computed cases, RoNIN's own definitions, and evo as the reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xionet_sim.errors import BenchmarkError
from xionet_sim.eval import metrics

evo_traj = pytest.importorskip("evo.core.trajectory")
evo_metrics = pytest.importorskip("evo.core.metrics")
evo_geometry = pytest.importorskip("evo.core.geometry")


def _walk(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.normal(0.0, 0.01, (n, 3)) + [0.005, 0.002, 0.0], axis=0)
    est = gt + np.cumsum(rng.normal(0.0, 0.002, (n, 3)), axis=0) + [0.3, -0.2, 0.1]
    return gt, est


def _evo(p, t=None):
    n = p.shape[0]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))  # evo wants w, x, y, z
    return evo_traj.PoseTrajectory3D(positions_xyz=p.copy(), orientations_quat_wxyz=q,
                                     timestamps=np.arange(n, dtype=float) if t is None else t)


def _evo_ape(est, gt, align=False):
    ref, e = _evo(gt), _evo(est)
    if align:
        e.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    return ape.get_statistic(evo_metrics.StatisticsType.rmse)


def test_ate_hand_computed():
    gt = np.zeros((4, 3))
    est = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert metrics.ate(est, gt) == pytest.approx(np.sqrt(25.0 / 4))
    # RoNIN: sqrt(mean over all 2-D coordinates) = Euclidean / sqrt(2)
    assert metrics.ate(est, gt, dims=2, ronin=True) == pytest.approx(np.sqrt(25.0 / 8))
    assert metrics.ate(est, gt, dims=2, ronin=True) == pytest.approx(metrics.ate(est, gt, dims=2) / np.sqrt(2))


def test_ate_matches_evo_ape_unaligned_and_se3_aligned():
    gt, est = _walk()
    assert metrics.ate(est, gt) == pytest.approx(_evo_ape(est, gt), abs=1e-6)
    assert metrics.ate(est, gt, align="se3") == pytest.approx(_evo_ape(est, gt, align=True), abs=1e-6)
    assert metrics.ate(est, gt, align="se3") < metrics.ate(est, gt)


def test_umeyama_matches_evo_and_recovers_a_known_motion():
    gt, _ = _walk(500, seed=3)
    R_true = Rotation.from_rotvec([0.2, -0.1, 0.7]).as_matrix()
    t_true = np.array([1.0, -2.0, 0.5])
    moved = gt @ R_true.T + t_true
    R, t = metrics.umeyama(gt, moved)
    np.testing.assert_allclose(R, R_true, atol=1e-10)
    np.testing.assert_allclose(t, t_true, atol=1e-10)
    noisy = moved + np.random.default_rng(1).normal(0, 0.05, moved.shape)
    R, t = metrics.umeyama(gt, noisy)
    r_evo, t_evo, c = evo_geometry.umeyama_alignment(gt.T, noisy.T, with_scale=False)
    np.testing.assert_allclose(R, r_evo, atol=1e-9)
    np.testing.assert_allclose(t, t_evo, atol=1e-9)
    assert c == 1.0


def test_yaw_alignment_removes_a_heading_offset_but_not_a_tilt():
    gt, _ = _walk(800, seed=4)
    yawed = gt @ Rotation.from_euler("z", 0.4).as_matrix().T + [2.0, 1.0, -0.3]
    assert metrics.ate(yawed, gt, align="yaw") == pytest.approx(0.0, abs=1e-9)
    tilted = gt @ Rotation.from_euler("x", 0.3).as_matrix().T
    assert metrics.ate(tilted, gt, align="yaw") > 1e-3
    assert metrics.ate(tilted, gt, align="se3") == pytest.approx(0.0, abs=1e-9)


def test_rte_hand_computed_and_matches_ronin_definition():
    # a constant velocity error of 0.01 m/sample in x: every d-window drifts 0.01 d
    n, d = 50, 10
    gt = np.zeros((n, 2))
    est = np.stack([0.01 * np.arange(n), np.zeros(n)], axis=1)
    assert metrics.rte(est, gt, rate_hz=1.0, window_s=d, dims=2) == pytest.approx(0.01 * d)
    assert metrics.rte(est, gt, rate_hz=1.0, window_s=d, dims=2, ronin=True) == pytest.approx(0.01 * d / np.sqrt(2))
    # RoNIN's code, re-typed from its definition: err over delta, sqrt(mean(err ** 2))
    gt3, est3 = _walk(400, seed=5)
    gt2, est2 = gt3[:, :2], est3[:, :2]
    delta = 120
    err = est2[delta:] + gt2[:-delta] - est2[:-delta] - gt2[delta:]
    assert metrics.rte(est2, gt2, rate_hz=2.0, window_s=60.0, ronin=True, dims=2) == pytest.approx(
        np.sqrt(np.mean(err**2)))


def test_rte_short_sequence_scales_end_drift_as_ronin_does():
    gt3, est3 = _walk(300, seed=6)
    gt, est = gt3[:, :2], est3[:, :2]
    n, per_min = 300, 12000
    end = est[-1] - est[0] - (gt[-1] - gt[0])
    ronin_value = np.sqrt(np.mean(end**2)) * per_min / n
    assert metrics.rte(est, gt, rate_hz=200.0, ronin=True, dims=2) == pytest.approx(ronin_value)
    assert metrics.rte(est, gt, rate_hz=200.0, dims=2) == pytest.approx(np.linalg.norm(end) * per_min / (n - 1))


def test_rte_matches_evo_rpe_all_pairs():
    gt, est = _walk(2000, seed=7)
    delta = 400
    ref, e = _evo(gt), _evo(est)
    rpe = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=delta,
                          delta_unit=evo_metrics.Unit.frames, all_pairs=True)
    rpe.process_data((ref, e))
    expected = rpe.get_statistic(evo_metrics.StatisticsType.rmse)
    t = np.arange(2000) / 200.0
    assert metrics.rte(est, gt, t=t, window_s=2.0) == pytest.approx(expected, abs=1e-6)


def test_drift_coverage_nees():
    gt = np.stack([np.arange(11.0), np.zeros(11), np.zeros(11)], axis=1)  # 10 m straight
    est = gt.copy()
    est[-1, 1] = 0.5
    assert metrics.drift_percent(est, gt) == pytest.approx(5.0)
    assert metrics.drift_percent(est, gt, mode="rmse") == pytest.approx(100 * np.sqrt(0.25 / 11) / 10)
    rng = np.random.default_rng(0)
    m = 20000
    sig = np.array([0.1, 0.2, 0.5])
    cov = np.tile(np.diag(sig**2), (m, 1, 1))
    err = rng.standard_normal((m, 3)) * sig
    cov_frac = metrics.coverage(err, cov)
    np.testing.assert_allclose(cov_frac, 0.9973, atol=0.002)
    assert metrics.coverage(err, cov, per_axis=False) == pytest.approx(0.9707, abs=0.004)
    assert metrics.nees(err, cov).mean() == pytest.approx(3.0, rel=0.03)
    # an overconfident covariance is caught
    assert metrics.coverage(err, cov / 9.0)[0] < 0.8


def test_position_error_over_time_and_bad_input():
    gt = np.zeros((3, 3))
    est = np.array([[0, 0, 0], [3, 4, 0], [0, 0, 2.0]])
    np.testing.assert_allclose(metrics.position_error_over_time(est, gt), [0, 5, 2])
    with pytest.raises(BenchmarkError, match="matching"):
        metrics.ate(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(BenchmarkError, match="align"):
        metrics.ate(est, gt, align="sim3")
    with pytest.raises(BenchmarkError, match="NaN"):
        metrics.ate(np.full((3, 3), np.nan), gt)


def test_window_error_parts_split_speed_heading_and_height():
    true = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.1], [0.1, 0.0, 0.0]])
    # too short by 0.2 m; the right distance turned 90 deg to the left; a window that hardly moves
    pred = np.array([[0.8, 0.0, 0.0], [-2.0, 0.0, 0.3], [0.0, 0.1, 0.0]])
    parts = metrics.window_error_parts(pred, true)
    np.testing.assert_allclose(parts["along"], [-0.2, -2.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(parts["cross"], [0.0, 2.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(parts["vertical"], [0.0, 0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(parts["angle_deg"][:2], [0.0, 90.0], atol=1e-9)
    assert np.isnan(parts["angle_deg"][2]) and parts["moving"].tolist() == [True, True, False]
    # along^2 + cross^2 is the horizontal error, whatever the direction of motion
    rng = np.random.default_rng(0)
    p, t = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    parts = metrics.window_error_parts(p, t)
    np.testing.assert_allclose(parts["along"] ** 2 + parts["cross"] ** 2, np.sum((p - t)[:, :2] ** 2, axis=1))
    with pytest.raises(BenchmarkError, match="window_error_parts"):
        metrics.window_error_parts(p[:, :2], t[:, :2])
