import numpy as np
import pytest
from helpers import make_sequence

from xionet_sim.data.sequence import ImuSequence, find_gaps, resample, resample_ground_truth, validate
from xionet_sim.errors import SequenceError, XIONetSimError


def test_valid_sequence_passes(synthetic_sequence):
    assert validate(synthetic_sequence) is synthetic_sequence
    assert synthetic_sequence.rate_hz == pytest.approx(200.0)
    assert synthetic_sequence.target_p is synthetic_sequence.gt_p


@pytest.mark.parametrize(
    "mutate, field, text",
    [
        (lambda s: s.gyro.__setitem__((10, 1), np.nan), "gyro", "non-finite"),
        (lambda s: s.accel.__setitem__((5, 0), np.inf), "accel", "non-finite"),
        (lambda s: s.t.__setitem__(7, s.t[6]), "t", "duplicate"),
        (lambda s: s.t.__setitem__(7, s.t[5]), "t", "backwards"),
        (lambda s: s.t.__setitem__(slice(100, None), s.t[100:] + 1.0), "t", "gap"),
        (lambda s: s.accel.__setitem__(slice(None), s.accel / 9.81), "accel", "units of g"),
        (lambda s: s.gyro.__setitem__(slice(None), np.degrees(s.gyro) * 20), "gyro", "deg/s"),
        (lambda s: s.gt_q.__setitem__(slice(None), s.gt_q * 1.1), "gt_q", "unit norm"),
    ],
)
def test_validation_names_field(mutate, field, text):
    seq = make_sequence()
    mutate(seq)
    with pytest.raises(SequenceError) as info:
        validate(seq, where="some/file.h5")
    msg = str(info.value)
    assert "some/file.h5" in msg and f"'{field}'" in msg and text in msg
    assert isinstance(info.value, XIONetSimError)


def test_mismatched_lengths():
    seq = make_sequence()
    seq.gyro = seq.gyro[:-1]
    with pytest.raises(SequenceError, match="'gyro'.*samples"):
        validate(seq)


def test_gap_report_gives_location():
    t = np.concatenate([np.arange(100) / 100, 2.0 + np.arange(100) / 100])
    gaps = find_gaps(t)
    assert len(gaps) == 1 and gaps[0] == pytest.approx((0.99, 2.0))


def test_resample_jittery_100hz_to_200hz():
    rng = np.random.default_rng(1)
    n = 1000
    t = np.cumsum(0.01 + 0.002 * rng.uniform(-1, 1, n))
    f = 0.7
    gyro = np.stack([np.sin(2 * np.pi * f * t)] * 3, axis=1)
    accel = gyro + np.array([0, 0, 9.81])
    yaw = 0.5 * t
    q = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)
    seq = ImuSequence("j", t, gyro, accel, "pedestrian", gt_q=q, gt_p=np.zeros((n, 3)))
    out = resample(seq, 200.0)
    assert np.allclose(np.diff(out.t), 0.005)
    assert np.allclose(out.gyro[:, 0], np.sin(2 * np.pi * f * out.t), atol=2e-3)
    yaw_out = 2 * np.arctan2(out.gt_q[:, 3], out.gt_q[:, 0])
    assert np.allclose(np.angle(np.exp(1j * (yaw_out - 0.5 * out.t))), 0.0, atol=1e-9)
    assert out.meta["resampled_hz"] == 200.0
    validate(out)


def test_resample_ground_truth_marks_missing():
    t_gt = np.arange(0, 10, 1 / 60)
    p = np.stack([t_gt, 0 * t_gt, 0 * t_gt], axis=1)
    p[300:330] = np.nan  # half a second of lost tracking
    t_imu = np.arange(0.5, 9.5, 0.005)
    gt = resample_ground_truth(t_gt, t_imu, p=p)
    lost = (t_imu > 300 / 60) & (t_imu < 329 / 60)
    assert not gt["gt_valid"][lost].any()
    assert gt["gt_valid"][~lost].mean() > 0.99
    ok = gt["gt_valid"]
    assert np.allclose(gt["gt_p"][ok, 0], t_imu[ok])
    assert np.isnan(gt["gt_p"][~ok]).all()


def test_uniform_grid_never_passes_its_end():
    from xionet_sim.data.sequence import uniform_grid

    # 100 Hz iOS-like span whose last grid point lands a rounding hair past t1
    rng = np.random.default_rng(0)
    for _ in range(200):
        t0 = rng.uniform(0.0, 10.0)
        t1 = t0 + rng.integers(10, 400) / 200.0 - rng.uniform(0, 1e-11)
        g = uniform_grid(t0, t1, 200.0)
        assert g[-1] <= t1 and np.all(np.diff(g) > 0)


def test_gravity_estimate_from_still_stretches_and_from_running():
    from xionet_sim.data.sequence import estimate_gravity, validate

    t = np.arange(0, 20, 0.005)
    still = np.tile([0.0, 0.0, 9.81], (t.size, 1)) + 0.02 * np.random.default_rng(1).standard_normal((t.size, 3))
    g = estimate_gravity(t, still, np.zeros_like(still))
    assert g.source == "quasi-static" and abs(g.value - 9.81) < 0.01
    w = 2 * np.pi * 2.8 * t
    run = np.column_stack([22 * np.cos(w), np.zeros_like(t), 9.81 + 22 * np.sin(w)])
    g = estimate_gravity(t, run, np.ones_like(run))
    assert g.source == "mean magnitude" and 9.81 < g.value < 30
    seq = make_sequence()  # 2000 samples at 200 Hz
    validate(seq.replace(accel=run[: len(seq)]))  # running in m/s^2 is valid
    with pytest.raises(SequenceError, match="units of g"):
        validate(seq.replace(accel=seq.accel / 9.81))
