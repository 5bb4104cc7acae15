"""Network-frame windows (xionet_sim.data.windows) against closed-form motions."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_windows import RATE, tumbling_sequence
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from xionet_sim import frames
from xionet_sim.data.sequence import ImuSequence, resample
from xionet_sim.data.windows import (
    WINDOW,
    WindowSpec,
    attitude_for,
    make_window,
    make_windows,
    network_frame,
    window_starts,
)
from xionet_sim.errors import SequenceError

SPEC = WindowSpec()


def constant_sequence(R_ws: np.ndarray, v: np.ndarray, n: int = 600, gyro=None, accel=None) -> ImuSequence:
    t = np.arange(n) / RATE
    q = np.repeat(frames.rotmat_to_quat(R_ws)[None], n, axis=0)
    accel = np.repeat((R_ws.T @ [0.0, 0.0, frames.GRAVITY])[None], n, axis=0) if accel is None else accel
    gyro = np.zeros((n, 3)) if gyro is None else gyro
    return ImuSequence(name="c", t=t, gyro=gyro, accel=accel, platform="quadruped",
                       gt_p=np.array([1.0, -2.0, 0.5]) + t[:, None] * v, gt_q=q)


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.2, 1.2), st.floats(-np.pi, np.pi),
       st.tuples(*(st.floats(-3.0, 3.0),) * 3))
def test_constant_velocity_target_is_heading_rotated_velocity(yaw, pitch, roll, v):
    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    v = np.asarray(v)
    seq = constant_sequence(R, v)
    starts = window_starts(seq, SPEC, "gt")
    X, Y = make_windows(seq, starts, SPEC, attitude_for(seq, "gt"), dtype=np.float64)
    psi = frames.heading_of(R)  # the swing-twist heading (the ZYX yaw when level)
    expected = Rotation.from_euler("z", psi).inv().apply(v) * (WINDOW / RATE)  # R_yaw^T v * 1 s
    np.testing.assert_allclose(Y, np.broadcast_to(expected, Y.shape), atol=1e-9)
    x, y = make_window(seq, int(starts[3]), SPEC, attitude_for(seq, "gt"))
    np.testing.assert_allclose(y, expected, atol=1e-5)
    np.testing.assert_allclose(x, X[3], atol=1e-5)
    # a static attitude, whatever its tilt: accel reads +g on network z, gyro zero
    np.testing.assert_allclose(X[:, 3:], np.broadcast_to([[0.0], [0.0], [frames.GRAVITY]], X[:, 3:].shape), atol=1e-9)
    np.testing.assert_allclose(X[:, :3], 0.0, atol=1e-12)


def test_turning_tilted_sensor_reads_world_rate_and_gravity_in_network_frame():
    """R(t) = Rz(w t) R0: body rate is R(t)^T (0, 0, w), specific force R(t)^T (0, 0, g)."""
    n, w = 800, 0.9
    t = np.arange(n) / RATE
    R0 = Rotation.from_euler("ZYX", [0.4, 0.3, -0.5])
    rot = Rotation.from_euler("z", (w * t)[:, None]) * R0
    gyro = rot.inv().apply([0.0, 0.0, w])
    accel = rot.inv().apply([0.0, 0.0, frames.GRAVITY])
    seq = ImuSequence(name="turn", t=t, gyro=gyro, accel=accel, platform="quadruped",
                      gt_p=np.zeros((n, 3)), gt_q=frames.from_scipy(rot))
    R_ws = attitude_for(seq, "gt")
    for i in window_starts(seq, SPEC, "gt")[::7]:
        x, R_yaw = network_frame(seq.gyro[i:i + WINDOW], seq.accel[i:i + WINDOW], R_ws[i:i + WINDOW])
        assert x.shape == (6, WINDOW) and x.dtype == np.float32
        np.testing.assert_allclose(x[:3].T, np.broadcast_to([0.0, 0.0, w], (WINDOW, 3)), atol=1e-6)
        np.testing.assert_allclose(x[3:].T, np.broadcast_to([0.0, 0.0, frames.GRAVITY], (WINDOW, 3)), atol=1e-5)
        np.testing.assert_allclose(frames.heading_of(R_yaw), frames.heading_of(R_ws[i]), atol=1e-12)


def test_heading_invariance():
    seq = tumbling_sequence(1000, seed=3)
    psi = 1.234
    Rz = Rotation.from_euler("z", psi)
    turned = seq.replace(gt_p=Rz.apply(seq.gt_p), gt_q=frames.from_scipy(Rz * frames.to_scipy(seq.gt_q)))
    starts = window_starts(seq, SPEC, "gt")
    X, Y = make_windows(seq, starts, SPEC, attitude_for(seq, "gt"), dtype=np.float64)
    X2, Y2 = make_windows(turned, starts, SPEC, attitude_for(turned, "gt"), dtype=np.float64)
    np.testing.assert_allclose(X2, X, atol=1e-6)
    np.testing.assert_allclose(Y2, Y, atol=1e-6)
    assert np.abs(Y).max() > 0.5  # the check is not vacuous: the sensor moves
    x, y = make_window(seq, int(starts[5]), SPEC, attitude_for(seq, "gt"))
    x2, y2 = make_window(turned, int(starts[5]), SPEC, attitude_for(turned, "gt"))
    np.testing.assert_allclose(x2, x, atol=1e-5)
    np.testing.assert_allclose(y2, y, atol=1e-6)


def test_make_windows_matches_make_window_loop():
    seq = tumbling_sequence(900, seed=1)
    R_ws = attitude_for(seq, "gt")
    starts = window_starts(seq, WindowSpec(stride=37), "gt")
    X, Y = make_windows(seq, starts, SPEC, R_ws)
    assert X.shape == (starts.size, 6, WINDOW) and Y.shape == (starts.size, 3) and X.dtype == np.float32
    for m, i in enumerate(starts):
        x, y = make_window(seq, int(i), SPEC, R_ws)
        np.testing.assert_allclose(X[m], x, atol=2e-5)
        np.testing.assert_allclose(Y[m], y, atol=1e-6)
    X0, Y0 = make_windows(seq, np.zeros(0, dtype=int), SPEC, R_ws)
    assert X0.shape == (0, 6, WINDOW) and Y0.shape == (0, 3)
    with pytest.raises(IndexError):
        make_windows(seq, [len(seq) - WINDOW], SPEC, R_ws)


def test_pedestrian_target_is_the_body_not_the_phone():
    seq = tumbling_sequence(800, seed=2, platform="pedestrian", body=True)
    R_ws = attitude_for(seq, "gt")
    starts = window_starts(seq, SPEC, "gt")
    _, Y = make_windows(seq, starts, SPEC, R_ws, dtype=np.float64)
    R_yaw_T = Rotation.from_euler("z", frames.heading_of(R_ws[starts])[:, None]).inv()
    body = R_yaw_T.apply(seq.body_p[starts + WINDOW] - seq.body_p[starts])
    phone = R_yaw_T.apply(seq.gt_p[starts + WINDOW] - seq.gt_p[starts])
    np.testing.assert_allclose(Y, body, atol=1e-9)
    assert np.abs(phone - body).max() > 0.05  # the phone's swing would give another answer


def test_window_starts_count_stride_and_end():
    seq = tumbling_sequence(1000)
    starts = window_starts(seq, WindowSpec(stride=10))
    # the target needs sample i + 200, so the last start is 799 rounded down to the grid
    np.testing.assert_array_equal(starts, np.arange(0, 800, 10))
    np.testing.assert_array_equal(window_starts(seq, WindowSpec(stride=200)), [0, 200, 400, 600])
    assert window_starts(seq.slice(0, WINDOW), SPEC).size == 0
    assert window_starts(seq.slice(0, WINDOW + 1), WindowSpec(stride=1)).tolist() == [0]


def test_window_starts_skip_invalid_ground_truth_and_missing_attitude():
    seq = tumbling_sequence(1000)
    valid = np.ones(1000, dtype=bool)
    valid[500] = False
    starts = window_starts(seq.replace(gt_valid=valid), SPEC)
    # a window [i, i + 200] touches sample 500 for i in 300..500: 21 grid starts removed
    expected = [i for i in range(0, 800, 10) if not i <= 500 <= i + WINDOW]
    np.testing.assert_array_equal(starts, expected)
    assert len(expected) == 59
    # a NaN target marked valid is also refused, and a NaN attitude when attitude is asked for
    p = seq.gt_p.copy()
    p[100] = np.nan
    assert 0 not in window_starts(seq.replace(gt_p=p), SPEC)
    q = seq.gt_q.copy()
    q[700] = np.nan
    assert 600 in window_starts(seq.replace(gt_q=q), SPEC)
    assert 600 not in window_starts(seq.replace(gt_q=q), SPEC, "gt")


def test_window_starts_skip_time_gaps_and_refuse_other_rates():
    seq = tumbling_sequence(1000)
    t = seq.t.copy()
    t[600:] += 0.5  # a half-second hole between samples 599 and 600
    starts = window_starts(seq.replace(t=t), SPEC)
    # [i, i + 200] spans the step 599 -> 600 for i in 400..599
    np.testing.assert_array_equal(starts, [i for i in range(0, 800, 10) if not 400 <= i <= 599])
    slow = seq.replace(t=np.arange(1000) / 100.0)
    with pytest.raises(SequenceError, match="'t'.*100.00 Hz.*resample"):
        window_starts(slow, SPEC)
    # resampling to the canonical rate makes it usable
    assert window_starts(resample(slow, 200.0), SPEC).size > 0


def test_missing_fields_give_sequence_errors_naming_the_field():
    seq = tumbling_sequence(600)
    with pytest.raises(SequenceError, match="'gt_p'"):
        window_starts(seq.replace(gt_p=None), SPEC)
    with pytest.raises(SequenceError, match="'device_q'"):
        window_starts(seq, SPEC, "device")
    with pytest.raises(SequenceError, match="'device_q'"):
        attitude_for(seq, "device")
    with pytest.raises(SequenceError, match="'gt_q'"):
        attitude_for(seq.replace(gt_q=None), "gt")
    with pytest.raises(ValueError, match="attitude source"):
        attitude_for(seq, "ekf")
    with pytest.raises(ValueError):
        WindowSpec(stride=0)


def test_attitude_for_device_and_missing_rows():
    seq = tumbling_sequence(400)
    q = seq.gt_q.copy()
    q[5] = np.nan
    seq = seq.replace(device_q=-seq.gt_q, gt_q=q)  # -q: the same rotation
    R_gt, R_dev = attitude_for(seq, "gt"), attitude_for(seq, "device")
    assert np.isnan(R_gt[5]).all() and np.isfinite(np.delete(R_gt, 5, axis=0)).all()
    np.testing.assert_allclose(np.delete(R_dev, 5, axis=0), np.delete(R_gt, 5, axis=0), atol=1e-12)
    np.testing.assert_allclose(R_dev, frames.to_scipy(seq.device_q).as_matrix(), atol=1e-12)


def test_windows_module_does_not_import_torch():
    """The EKF (numpy only) builds its network inputs through this module."""
    import subprocess
    import sys

    code = "import sys, xionet_sim.data.windows; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
