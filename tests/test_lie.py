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


# -- written for the mutation run of labarm.lie (docs/testing.md) -----------------------------

_R1 = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
_T1 = np.eye(4)
_T1[:3, :3], _T1[:3, 3] = _R1, (0.1, 0.2, 0.3)
_ARGS = {  # function: (valid arguments, names of its array arguments in order)
    lie.skew: ((np.ones(3),), ("w",)),
    lie.unskew: ((np.zeros((3, 3)),), ("W",)),
    lie.so3_exp: ((np.ones(3),), ("rotvec",)),
    lie.so3_log: ((_R1,), ("R",)),
    lie.quat_from_matrix: ((_R1,), ("R",)),
    lie.matrix_from_quat: ((np.array([1.0, 0, 0, 0]),), ("quat_wxyz",)),
    lie.rotation_angle: ((_R1,), ("R",)),
    lie.rotation_distance: ((_R1, _R1), ("R_a", "R_b")),
    lie.make_transform: ((_R1, np.ones(3)), ("R", "p")),
    lie.se3_exp: ((np.ones(6),), ("xi",)),
    lie.inverse: ((_T1,), ("T",)),
    lie.adjoint: ((_T1,), ("T",)),
    lie.pose_error: ((_T1, _T1), ("T_current", "T_target")),
    lie.project_to_so3: ((_R1,), ("M",)),
    lie.matrix_from_rpy: ((np.ones(3),), ("rpy",)),
    lie.rpy_from_matrix: ((_R1,), ("R",)),
    lie.quat_wxyz_from_xyzw: ((np.ones(4),), ("q_xyzw",)),
    lie.quat_xyzw_from_wxyz: ((np.ones(4),), ("q_wxyz",)),
    lie.transform_points: ((_T1, np.ones(3)), ("T_a_b", "p_b")),
    lie.interpolate: ((_T1, _T1, 0.5), ("T_a", "T_b", "s")),
    lie.rot_x: ((0.3,), ("angle",)),
    lie.rot_y: ((0.3,), ("angle",)),
    lie.rot_z: ((0.3,), ("angle",)),
}


@pytest.mark.parametrize("fn", list(_ARGS), ids=lambda f: f.__name__)
def test_every_argument_error_names_the_argument(fn):
    """A NaN, a wrong shape and a non-numeric value each raise InputError starting with the
    argument's own name (the API's promise: the message says what was wrong where)."""
    args, names = _ARGS[fn]
    for i, name in enumerate(names):
        good = np.asarray(args[i], float)
        nan = good.copy()
        nan.flat[0] = np.nan
        bads = [nan, "abc"] + ([] if good.ndim == 0 else [np.ones(good.shape[:-1] + (good.shape[-1] + 1,))])
        for bad in bads:
            call = list(args)
            call[i] = bad
            with pytest.raises(InputError) as info:
                fn(*call)
            assert str(info.value).startswith(f"{name}: "), (name, str(info.value))
    with pytest.raises(InputError, match="^T: "):
        lie.se3_log(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match=r"^quat_wxyz: zero-norm quaternion; expected a non-zero \(w, x, y, z\)$"):
        lie.matrix_from_quat(np.zeros(4))


def test_small_angles_against_independent_references():
    """Below the series switch (θ < 1e-6) and at 1e-13: so3_exp's antisymmetric part is
    sin θ/θ [ω] (computed by numpy's sin), se3_exp is scipy's expm of the twist matrix, se3_log
    inverts expm (θ = 5e-5, below its own 1e-4 switch), so3_log inverts so3_exp at 1e-13 rad.
    Measured errors below the switch are at rounding level (≤ 2e-16 absolute); tolerances
    1e-15 absolute or 2e-15 relative. (The θ² terms of the series change R and p by < 1e-19 here: invisible in
    float64, listed as equivalent in docs/testing.md.)"""
    from scipy.linalg import expm

    rng = np.random.default_rng(4)
    for theta in (3e-7, 9e-7, 5e-5, 1e-13):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = axis * theta
        R = lie.so3_exp(w)
        np.testing.assert_allclose(0.5 * (R - R.T), np.sin(theta) / theta * lie.skew(w), rtol=2e-15, atol=0)
        np.testing.assert_allclose(lie.so3_log(R), w, rtol=2e-15, atol=0)
        assert lie.rotation_angle(R) == pytest.approx(theta, rel=1e-12)
        v = rng.normal(size=3)
        X = np.zeros((4, 4))
        X[:3, :3], X[:3, 3] = lie.skew(w), v
        T = expm(X)
        # θ = 5e-5 is above so3/se3_exp's series switch: its closed form (1 − cos θ)/θ² loses
        # ~7 digits there (measured 3.4e-13 m off expm on |v| ≈ 2 m); below it, ≤ 2e-16
        atol = 1e-12 if theta > 1e-6 else 1e-15
        np.testing.assert_allclose(lie.se3_exp(np.concatenate([v, w])), T, rtol=0, atol=atol)
        np.testing.assert_allclose(lie.se3_log(T), np.concatenate([v, w]), rtol=0, atol=1e-15)


def test_rotation_angle_and_distance_against_the_trace_formula(rng):
    """θ = arccos((tr R − 1)/2) (well conditioned away from 0 and π), over a batch of rotations
    about every axis (a rotation about x alone catches a quaternion slice that skips x)."""
    W = rng.normal(size=(30, 3))
    W *= rng.uniform(0.05, 3.0, (30, 1)) / np.linalg.norm(W, axis=1, keepdims=True)
    W[:3] = np.diag([1.2, 0.7, 2.5])
    R = lie.so3_exp(W)
    ref = np.arccos((np.trace(R, axis1=-2, axis2=-1) - 1) / 2)
    np.testing.assert_allclose(lie.rotation_angle(R), ref, atol=1e-12)
    np.testing.assert_allclose(lie.rotation_angle(R), np.linalg.norm(W, axis=1), atol=1e-12)
    R2 = lie.so3_exp(rng.normal(size=(30, 3)))
    ref = np.arccos(np.clip((np.trace(np.swapaxes(R, -1, -2) @ R2, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    np.testing.assert_allclose(lie.rotation_distance(R, R2), ref, atol=1e-7)


def test_batched_calls_equal_the_loop(rng):
    """Every batched function equals itself called element by element (batch (4,))."""
    T_a = lie.se3_exp(rng.normal(size=(4, 6)))
    T_b = lie.se3_exp(rng.normal(size=(4, 6)))
    s = rng.uniform(0, 1, 4)
    q = rng.normal(size=(4, 4))
    P = rng.normal(size=(4, 3))
    batched = {
        "pose_error": (lie.pose_error(T_a, T_b), [lie.pose_error(a, b) for a, b in zip(T_a, T_b)]),
        "interpolate": (lie.interpolate(T_a, T_b, s), [lie.interpolate(a, b, x) for a, b, x in zip(T_a, T_b, s)]),
        "xyzw": (lie.quat_xyzw_from_wxyz(q), [lie.quat_xyzw_from_wxyz(x) for x in q]),
        "wxyz": (lie.quat_wxyz_from_xyzw(q), [lie.quat_wxyz_from_xyzw(x) for x in q]),
        "transform_points": (lie.transform_points(T_a, P), [lie.transform_points(a, p) for a, p in zip(T_a, P)]),
        "rotation_angle": (lie.rotation_angle(T_a[:, :3, :3]), [lie.rotation_angle(a[:3, :3]) for a in T_a]),
    }
    for k, (got, want) in batched.items():
        np.testing.assert_allclose(got, np.stack(want), atol=1e-12, err_msg=k)
    # the element values themselves, from their definitions
    np.testing.assert_array_equal(lie.quat_xyzw_from_wxyz(q)[:, [3, 0, 1, 2]], q)
    np.testing.assert_array_equal(lie.quat_wxyz_from_xyzw(q)[:, [1, 2, 3, 0]], q)
    np.testing.assert_allclose(lie.transform_points(T_a, P), np.einsum("nij,nj->ni", T_a[:, :3, :3], P) + T_a[:, :3, 3])
    # a batch of rotations with one position (and the reverse) broadcasts
    assert lie.make_transform(T_a[:, :3, :3], np.ones(3)).shape == (4, 4, 4)
    assert lie.make_transform(np.eye(3), P).shape == (4, 4, 4)


def test_make_transform_defaults_unskew_and_points():
    p = np.array([0.1, -0.2, 0.3])
    np.testing.assert_array_equal(lie.make_transform(None, p), [[1, 0, 0, 0.1], [0, 1, 0, -0.2], [0, 0, 1, 0.3], [0, 0, 0, 1]])
    T = lie.make_transform(_R1)
    np.testing.assert_array_equal(T[:3, :3], _R1)
    np.testing.assert_array_equal(T[:3, 3], 0.0)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(lie.make_transform(), np.eye(4))
    W = np.array([[0.0, -3.0, 2.0], [3.0, 0.0, -1.0], [-2.0, 1.0, 0.0]])
    np.testing.assert_array_equal(lie.unskew(W), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(lie.unskew(np.stack([W, 2 * W])), [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    np.testing.assert_allclose(lie.transform_points(_T1, np.eye(3)), _R1.T + [0.1, 0.2, 0.3], atol=1e-15)


def test_quaternions_of_scaled_input_are_normalised():
    """matrix_from_quat normalises first; quat_from_matrix returns a unit quaternion even for a
    matrix 0.1 % off orthogonal (w ≥ 0 either way)."""
    q = Rotation.from_matrix(_R1).as_quat(scalar_first=True)
    np.testing.assert_allclose(lie.matrix_from_quat(3.0 * q), _R1, atol=1e-15)
    np.testing.assert_allclose(lie.matrix_from_quat(-0.2 * q), _R1, atol=1e-15)
    qs = lie.quat_from_matrix(1.001 * _R1)
    assert np.linalg.norm(qs) == pytest.approx(1.0, abs=1e-15) and qs[0] > 0
    np.testing.assert_allclose(qs, q, atol=1e-4)  # measured 6.1e-5 off (the matrix is off by 1e-3)


def test_rpy_gimbal_lock_gives_zero_roll_and_rounding_past_one_is_clipped():
    """At |pitch| = π/2 roll is 0 and yaw carries the rotation about z (docstring); an entry
    R[2, 0] one ulp beyond ±1 (rounding) still gives pitch ∓π/2, not NaN."""
    for pitch in (np.pi / 2, -np.pi / 2):
        R = lie.matrix_from_rpy([0.3, pitch, -0.4])
        rpy = lie.rpy_from_matrix(R)
        assert rpy[0] == 0.0 and rpy[1] == pytest.approx(pitch, abs=1e-8)
        np.testing.assert_allclose(lie.matrix_from_rpy(rpy), R, atol=1e-9)
        Rx = R.copy()
        Rx[2, 0] = -np.sign(pitch) * np.nextafter(1.0, 2.0)
        rpy = lie.rpy_from_matrix(Rx)
        assert np.isfinite(rpy).all() and rpy[1] == pytest.approx(pitch, abs=1e-12)
    rpy = np.array([0.3, 0.2, -0.4])
    np.testing.assert_allclose(lie.rpy_from_matrix(lie.matrix_from_rpy(rpy)), rpy, atol=1e-14)


def test_project_to_so3_fixes_a_reflection():
    """The nearest rotation to a reflection-contaminated matrix: det +1, and for M = R·diag(1, 1, −s)
    (s small) it is R (the SVD answer flips the smallest singular direction)."""
    M = _R1 @ np.diag([1.0, 0.9, -0.05])
    P = lie.project_to_so3(M)
    assert np.linalg.det(P) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(P, _R1, atol=1e-12)
    np.testing.assert_allclose(lie.project_to_so3(2.0 * _R1), _R1, atol=1e-14)
