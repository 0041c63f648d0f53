"""SO(3)/SE(3) math: group axioms over batch shapes, near 0 and π, against scipy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from labarm import lie
from labarm.errors import InputError

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
batch_shapes = st.sampled_from([(), (1,), (5,), (2, 3)])


def unit_axis(draw_vec):
    n = np.linalg.norm(draw_vec, axis=-1, keepdims=True)
    return np.where(n > 1e-3, draw_vec / np.maximum(n, 1e-12), np.array([0.0, 0.0, 1.0]))


@st.composite
def rotvecs(draw):
    shape = draw(batch_shapes)
    axis = unit_axis(draw(arrays(np.float64, shape + (3,), elements=finite)))
    # angles concentrated at the hard places: 0, tiny, π − tiny, π
    special = st.sampled_from([0.0, 1e-12, 1e-7, 1e-3, 1.0, np.pi - 1e-3, np.pi - 1e-7, np.pi - 1e-12, np.pi])
    ang = draw(arrays(np.float64, shape, elements=st.one_of(special, st.floats(0, np.pi))))
    return axis * np.asarray(ang)[..., None]


@st.composite
def twists(draw):
    w = draw(rotvecs())
    v = draw(arrays(np.float64, w.shape, elements=finite))
    return np.concatenate([v, w], -1)


def _rot_close(A, B, atol):
    return np.abs(A - B).max(initial=0.0) <= atol


@given(rotvecs())
def test_so3_exp_log_roundtrip(rv):
    R = lie.so3_exp(rv)
    assert R.shape == rv.shape[:-1] + (3, 3)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    back = lie.so3_exp(lie.so3_log(R))
    assert _rot_close(back, R, 1e-10)
    # the log itself is exact away from the π ambiguity (axis sign flips at exactly π)
    theta = np.linalg.norm(rv, axis=-1)
    away = theta < np.pi - 1e-6
    np.testing.assert_allclose(lie.so3_log(R)[away], rv[away], atol=1e-9)


@given(rotvecs())
def test_so3_exp_matches_scipy(rv):
    ref = Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(rv.shape[:-1] + (3, 3))
    np.testing.assert_allclose(lie.so3_exp(rv), ref, atol=1e-12)


@given(twists())
def test_se3_exp_log_roundtrip(xi):
    T = lie.se3_exp(xi)
    assert T.shape == xi.shape[:-1] + (4, 4)
    np.testing.assert_allclose(lie.se3_exp(lie.se3_log(T)), T, atol=1e-8)


def test_se3_exp_closed_form_against_matrix_exponential(rng):
    from scipy.linalg import expm

    for _ in range(50):
        xi = rng.normal(size=6) * rng.choice([1e-8, 1e-3, 1.0, 3.0])
        X = np.zeros((4, 4))
        X[:3, :3] = lie.skew(xi[3:])
        X[:3, 3] = xi[:3]
        np.testing.assert_allclose(lie.se3_exp(xi), expm(X), atol=1e-11)


def test_paper_eq2_misprint_matters():
    """The printed eq. 2 ((Iθ + (1−cos θ)[ω] + (θ − sin θ)[ω]² v) as written) is not the
    matrix exponential; the corrected bracket (… )v is, for a screw with v ⟂ ω."""
    w = np.array([0.0, 0.0, 1.0])
    v = np.array([0.0, -0.5, 0.0])  # axis through (0.5, 0, 0)
    th = 1.0
    T = lie.se3_exp(np.concatenate([v, w]) * th)
    K = lie.skew(w)
    corrected = (np.eye(3) * th + (1 - np.cos(th)) * K + (th - np.sin(th)) * K @ K) @ v
    np.testing.assert_allclose(T[:3, 3], corrected, atol=1e-14)
    # rotation about a vertical axis through (0.5, 0, 0): the origin moves to
    # (0.5 − 0.5 cos θ, −0.5 sin θ, 0)
    np.testing.assert_allclose(T[:3, 3], [0.5 - 0.5 * np.cos(th), -0.5 * np.sin(th), 0.0], atol=1e-14)


@given(twists(), st.data())
def test_adjoint_and_inverse(xi, data):
    eta = data.draw(arrays(np.float64, xi.shape, elements=st.floats(-1, 1)))
    T = lie.se3_exp(xi)
    Ti = lie.inverse(T)
    np.testing.assert_allclose(T @ Ti, np.broadcast_to(np.eye(4), T.shape), atol=1e-9)
    # Ad_T η equals the vee of T [η] T⁻¹
    E = lie.se3_exp(eta * 1e-6)  # a small motion: log(T E T⁻¹) ≈ Ad_T η·1e-6
    lhs = (lie.adjoint(T) @ eta[..., None])[..., 0] * 1e-6
    rhs = lie.se3_log(T @ E @ Ti)
    scale = 1 + np.abs(lhs).max(initial=0)
    assert np.abs(lhs - rhs).max(initial=0) <= 1e-9 * scale * (1 + np.abs(xi).max(initial=0)) ** 2


@given(rotvecs())
def test_quaternion_roundtrip_and_scipy(rv):
    R = lie.so3_exp(rv)
    q = lie.quat_from_matrix(R)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert np.all(q[..., 0] >= 0)
    np.testing.assert_allclose(lie.matrix_from_quat(q), R, atol=1e-12)
    ref = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    ref = ref * np.where(ref[:, :1] < 0, -1, 1)
    q2 = q.reshape(-1, 4)
    # at exactly w = 0 both signs are valid
    same = np.minimum(np.abs(q2 - ref).max(-1), np.abs(q2 + ref).max(-1))
    assert same.max(initial=0) < 1e-10


def test_quaternion_orders():
    q_wxyz = np.array([0.9, 0.1, -0.2, 0.3])
    q_xyzw = lie.quat_xyzw_from_wxyz(q_wxyz)
    np.testing.assert_array_equal(q_xyzw, [0.1, -0.2, 0.3, 0.9])
    np.testing.assert_array_equal(lie.quat_wxyz_from_xyzw(q_xyzw), q_wxyz)


@given(arrays(np.float64, (7, 3), elements=st.floats(-3.1, 3.1)))
def test_rpy_matches_urdf_convention(rpy):
    rpy = rpy.copy()
    rpy[:, 1] = np.clip(rpy[:, 1], -1.5, 1.5)
    R = lie.matrix_from_rpy(rpy)
    np.testing.assert_allclose(R, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-12)  # extrinsic XYZ
    np.testing.assert_allclose(lie.matrix_from_rpy(lie.rpy_from_matrix(R)), R, atol=1e-10)


def test_rpy_gimbal_lock():
    for pitch in (np.pi / 2, -np.pi / 2):
        R = lie.matrix_from_rpy([0.3, pitch, -0.4])
        np.testing.assert_allclose(lie.matrix_from_rpy(lie.rpy_from_matrix(R)), R, atol=1e-9)


def test_pose_error_is_world_frame_log():
    T_a = lie.make_transform(lie.rot_z(0.2), [0.1, 0.2, 0.3])
    T_b = lie.make_transform(lie.rot_x(0.5) @ lie.rot_z(0.2), [0.4, 0.0, 0.3])
    e = lie.pose_error(T_a, T_b)
    np.testing.assert_allclose(e[:3], [0.3, -0.2, 0.0], atol=1e-15)
    np.testing.assert_allclose(e[3:], [0.5, 0.0, 0.0], atol=1e-12)
    assert np.allclose(lie.pose_error(T_a, T_a), 0)


def test_project_to_so3_and_interpolate(rng):
    R = lie.so3_exp(rng.normal(size=(10, 3)))
    noisy = R + rng.normal(scale=1e-3, size=R.shape)
    P = lie.project_to_so3(noisy)
    np.testing.assert_allclose(np.linalg.det(P), 1.0, atol=1e-12)
    assert np.all(lie.rotation_distance(P, R) < 5e-3)
    T_a = lie.se3_exp(rng.normal(size=6))
    T_b = lie.se3_exp(rng.normal(size=6))
    np.testing.assert_allclose(lie.interpolate(T_a, T_b, 0.0), T_a, atol=1e-12)
    np.testing.assert_allclose(lie.interpolate(T_a, T_b, 1.0), T_b, atol=1e-10)
    mid = lie.interpolate(T_a, T_b, 0.5)
    d1 = lie.rotation_distance(T_a[:3, :3], mid[:3, :3])
    d2 = lie.rotation_distance(mid[:3, :3], T_b[:3, :3])
    np.testing.assert_allclose(d1, d2, atol=1e-10)


@pytest.mark.parametrize(
    "call",
    [
        lambda: lie.so3_exp([1.0, 2.0]),
        lambda: lie.so3_exp([np.nan, 0.0, 0.0]),
        lambda: lie.se3_exp(np.ones((3, 5))),
        lambda: lie.se3_log(np.eye(3)),
        lambda: lie.se3_log(np.diag([1.0, 1.0, -1.0, 1.0])),
        lambda: lie.se3_log(np.full((4, 4), np.inf)),
        lambda: lie.matrix_from_quat([0.0, 0.0, 0.0, 0.0]),
        lambda: lie.skew("abc"),
    ],
)
def test_bad_input_raises_named_error(call):
    with pytest.raises(InputError) as info:
        call()
    assert "expected" in str(info.value) or "must" in str(info.value) or "zero-norm" in str(info.value) or "rigid" in str(info.value)
