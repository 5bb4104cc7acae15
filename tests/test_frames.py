"""Quaternion and rotation conventions of xionet_sim.frames against scipy and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from xionet_sim import frames

SETTINGS = settings(max_examples=60, deadline=None)
unit = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = st.tuples(unit, unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 0.1).map(
    lambda v: np.asarray(v) / np.linalg.norm(v))
angles = st.floats(-np.pi, np.pi, allow_nan=False)
vectors = st.tuples(*(st.floats(-10.0, 10.0, allow_nan=False),) * 3).map(np.asarray)


def same_rotation(q1, q2, atol=1e-9):
    """q and -q are the same rotation."""
    return np.allclose(q1, q2, atol=atol) or np.allclose(q1, -q2, atol=atol)


def test_scalar_first_order_on_a_known_rotation():
    # 90 deg about z, written by hand in (w, x, y, z): x axis goes to y
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(frames.rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(frames.quat_to_rotmat(q), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(frames.to_scipy(q).as_quat(), [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


@SETTINGS
@given(quaternions)
def test_scipy_round_trip_and_canonical_sign(q):
    back = frames.from_scipy(frames.to_scipy(q))
    assert back[0] >= 0.0
    assert same_rotation(back, q)
    np.testing.assert_allclose(frames.quat_to_rotmat(q), Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(), atol=1e-12)
    assert same_rotation(frames.rotmat_to_quat(frames.quat_to_rotmat(q)), q)


@SETTINGS
@given(quaternions, quaternions, vectors)
def test_multiplication_order_applies_right_factor_first(a, b, v):
    ab = frames.quat_multiply(a, b)
    np.testing.assert_allclose(frames.quat_to_rotmat(ab), frames.quat_to_rotmat(a) @ frames.quat_to_rotmat(b), atol=1e-12)
    assert same_rotation(ab, frames.from_scipy(frames.to_scipy(a) * frames.to_scipy(b)))
    np.testing.assert_allclose(frames.rotate(ab, v), frames.rotate(a, frames.rotate(b, v)), atol=1e-9)
    ident = frames.quat_multiply(a, frames.quat_conjugate(a))
    np.testing.assert_allclose(ident, [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_batched_multiply_matches_elementwise():
    rng = np.random.default_rng(0)
    a = frames.normalize(rng.standard_normal((5, 4)))
    b = frames.normalize(rng.standard_normal((5, 4)))
    batched = frames.quat_multiply(a, b)
    for k in range(5):
        np.testing.assert_allclose(batched[k], frames.quat_multiply(a[k], b[k]))


@SETTINGS
@given(vectors, vectors)
def test_skew_is_cross_product(a, b):
    np.testing.assert_allclose(frames.skew(a) @ b, np.cross(a, b), atol=1e-9)


@SETTINGS
@given(vectors.filter(lambda v: 1e-3 < np.linalg.norm(v) < 10.0))
def test_so3_exp_is_rodrigues_and_log_inverts_it(v):
    phi = v / np.linalg.norm(v) * (np.linalg.norm(v) % np.pi)  # |phi| < pi: log is unique
    theta = np.linalg.norm(phi)
    K = frames.skew(phi / theta) if theta > 0 else np.zeros((3, 3))
    rodrigues = np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * K @ K
    np.testing.assert_allclose(frames.so3_exp(phi), rodrigues, atol=1e-12)
    np.testing.assert_allclose(frames.so3_log(frames.so3_exp(phi)), phi, atol=1e-9)


@SETTINGS
@given(angles, st.floats(-1.4, 1.4), angles)
def test_yaw_of_is_zyx_yaw(yaw, pitch, roll):
    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    assert np.isclose(np.cos(frames.yaw_of(R) - yaw), 1.0, atol=1e-10)
    np.testing.assert_allclose(frames.yaw_rotation(yaw), Rotation.from_euler("z", yaw).as_matrix(), atol=1e-12)
    # the yaw-free remainder has zero yaw: what the network frame relies on
    assert abs(frames.yaw_of(frames.yaw_rotation(-frames.yaw_of(R)) @ R)) < 1e-9


@SETTINGS
@given(quaternions, angles)
def test_world_yaw_adds_to_yaw_of(q, psi):
    R = frames.quat_to_rotmat(q)
    if np.hypot(R[0, 0], R[1, 0]) < 1e-3:  # body x axis vertical: yaw undefined
        return
    d = frames.yaw_of(frames.yaw_rotation(psi) @ R) - frames.yaw_of(R) - psi
    assert np.isclose(np.cos(d), 1.0, atol=1e-9)


def test_yaw_rotation_batches():
    yaws = np.linspace(-3, 3, 7)
    R = frames.yaw_rotation(yaws)
    assert R.shape == (7, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), (7, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(frames.yaw_of(R), yaws, atol=1e-12)


@SETTINGS
@given(quaternions, quaternions)
def test_slerp_endpoints_and_midpoint(q0, q1):
    q = np.stack([q0, q1])
    out = frames.slerp([0.0, 2.0], q, [0.0, 1.0, 2.0])
    assert same_rotation(out[0], q0, 1e-9) and same_rotation(out[2], q1, 1e-9)
    # the midpoint is half the relative rotation from q0
    rel = (frames.to_scipy(q0).inv() * frames.to_scipy(q1)).as_rotvec()
    half = frames.to_scipy(q0) * Rotation.from_rotvec(rel / 2)
    np.testing.assert_allclose(frames.quat_to_rotmat(out[1]), half.as_matrix(), atol=1e-8)


def test_slerp_about_one_axis_is_linear_in_angle():
    t = np.array([0.0, 1.0])
    q = np.array([[1.0, 0.0, 0.0, 0.0], [np.cos(0.5), 0.0, np.sin(0.5), 0.0]])  # 0 -> 1 rad about y
    out = frames.slerp(t, q, np.array([0.25, 0.5, 0.75]))
    np.testing.assert_allclose(frames.so3_log(frames.quat_to_rotmat(out))[:, 1], [0.25, 0.5, 0.75], atol=1e-12)


@SETTINGS
@given(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), st.floats(0.5, 3.0))
def test_gravity_from_accel_maps_accel_to_up_with_zero_yaw(pitch, roll, scale):
    R_true = Rotation.from_euler("ZYX", [0.0, pitch, roll]).as_matrix()
    accel = scale * R_true.T @ np.array([0.0, 0.0, frames.GRAVITY])  # specific force at rest
    R = frames.gravity_from_accel(accel)
    np.testing.assert_allclose(R @ (accel / np.linalg.norm(accel)), [0.0, 0.0, 1.0], atol=1e-9)
    assert abs(frames.heading_of(R)) < 1e-9
    # tilt is determined; the heading (swing-twist) is fixed at 0
    R_expected = frames.yaw_rotation(-frames.heading_of(R_true)) @ R_true
    np.testing.assert_allclose(R, R_expected, atol=1e-8)


def test_gravity_world_points_down():
    assert frames.GRAVITY_WORLD[2] == pytest.approx(-frames.GRAVITY)
    assert np.allclose(frames.GRAVITY_WORLD[:2], 0.0)


@pytest.mark.parametrize("pitch_deg", [90.0, -90.0, 89.999, 45.0, 0.0])
def test_heading_is_defined_with_the_x_axis_vertical(pitch_deg):
    """Swing-twist heading: a world-z rotation on the left adds to it exactly, also at pitch
    +-90 deg where the x axis' heading (yaw_of) is undefined; its tilt factor has no twist."""
    for psi in (-2.5, 0.3, 1.7):
        R = Rotation.from_euler("ZYX", [psi, np.radians(pitch_deg), 0.2]).as_matrix()
        for a in (0.0, 0.9, -3.0):
            d = frames.heading_of(frames.yaw_rotation(a) @ R) - frames.heading_of(R) - a
            assert abs(np.angle(np.exp(1j * d))) < 1e-9
        T = frames.yaw_rotation(-frames.heading_of(R)) @ R
        assert abs(frames.heading_of(T)) < 1e-9
        assert abs(T[1, 0] - T[0, 1]) < 1e-9  # no twist left about z


def test_heading_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    mats = list(Rotation.random(20, random_state=4).as_matrix())
    mats += [Rotation.from_euler("ZYX", [0.4, np.pi / 2, 0.1]).as_matrix()]  # x axis vertical
    for R in mats:
        J = frames.heading_jacobian(R)
        e = 1e-6
        for k in range(3):
            d = np.zeros(3)
            d[k] = e
            fd = (frames.heading_of(Rotation.from_rotvec(d).as_matrix() @ R)
                  - frames.heading_of(Rotation.from_rotvec(-d).as_matrix() @ R)) / (2 * e)
            assert abs(np.angle(np.exp(1j * fd * 2 * e)) / (2 * e) - J[k]) < 1e-5
    assert rng is not None


def test_body_rates_read_a_constant_rotation_in_the_body_frame():
    """A body spinning at a constant body-frame rate about a tilted axis: every span, short or
    long, reads that rate (a world-frame rate would differ once the axis is not vertical)."""
    w = np.array([0.3, -1.2, 2.0])
    t = np.cumsum(np.r_[0.0, np.full(199, 0.005)])
    tilt = Rotation.from_rotvec([0.4, 0.0, 0.0])
    q = frames.from_scipy(tilt * Rotation.from_rotvec(np.outer(t, w)))
    np.testing.assert_allclose(frames.body_rates(q, t), np.tile(w, (199, 1)), atol=1e-9)
    np.testing.assert_allclose(frames.body_rates(q, t, lag=10), np.tile(w, (190, 1)), atol=1e-9)
    t_bad = t.copy()
    t_bad[5] = t_bad[4]  # a repeated timestamp: NaN, not inf
    r = frames.body_rates(q, t_bad)
    assert np.isnan(r[4]).all() and np.isfinite(np.delete(r, 4, axis=0)).all()


def test_rotmat_to_quat_gives_nan_for_a_void_matrix_and_keeps_the_rest():
    """A diverged filter's void estimates (NaN) must not stop a trajectory from being written:
    their quaternions are NaN, the others exact."""
    R = np.stack([frames.quat_to_rotmat(frames.normalize(np.array([0.9, 0.1, -0.3, 0.2]))), np.full((3, 3), np.nan),
                  np.eye(3)])
    q = frames.rotmat_to_quat(R)
    assert q.shape == (3, 4) and np.isnan(q[1]).all()
    np.testing.assert_allclose(frames.quat_to_rotmat(q[[0, 2]]), R[[0, 2]], atol=1e-12)
    assert np.isnan(frames.rotmat_to_quat(np.full((3, 3), np.nan))).all()
