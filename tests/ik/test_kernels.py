"""The compiled building blocks of labarm.ik against independent implementations:
labarm.kinematics (a different kernel), pinocchio, numpy's LAPACK SVD and the closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from labarm import ik, kinematics, lie
from labarm.ik import _kernels as K
from labarm.ik.common import model_constants
from labarm.kinematics import fk_jacobian
from labarm.robots import IIWA_REFERENCE_URDF

finite = st.floats(-3.0, 3.0, allow_nan=False, width=64)


def _fk_point(model, q):
    c = model_constants(model)
    T = np.empty((4, 4))
    J = np.empty((6, model.dof))
    K.fk_point(np.ascontiguousarray(q, dtype=float), c.v, c.w, c.M, T, J)
    return T, J


@pytest.mark.parametrize("tool", [None, "hand_e"])
def test_fk_point_matches_labarm_kinematics(tool, rng):
    from labarm.robots import iiwa14

    model = iiwa14(tool)
    Q = model.random_q(rng, 200)
    T_ref, J_ref = fk_jacobian(model, Q, kind="point")
    for q, T0, J0 in zip(Q, T_ref, J_ref):
        T, J = _fk_point(model, q)
        np.testing.assert_allclose(T, T0, atol=1e-12)
        np.testing.assert_allclose(J, J0, atol=1e-12)


def test_fk_point_matches_pinocchio(iiwa, rng):
    pin = pytest.importorskip("pinocchio")
    m = pin.buildModelFromUrdf(str(IIWA_REFERENCE_URDF))
    parent = m.getFrameId("lbr_iiwa_link_7")
    pl = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.045]))  # labarm's flange = link 7 · Tz(0.045)
    fid = m.addFrame(pin.Frame("flange", m.frames[parent].parentJoint, parent, m.frames[parent].placement * pl, pin.FrameType.OP_FRAME))
    d = m.createData()
    for q in iiwa.random_q(rng, 50):
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J_pin = pin.getFrameJacobian(m, d, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        T, J = _fk_point(iiwa, q)
        np.testing.assert_allclose(T, d.oMf[fid].homogeneous, atol=1e-9)
        np.testing.assert_allclose(J, J_pin, atol=1e-9)


def test_point_jacobian_is_derivative_of_pose_error(iiwa, rng):
    """d/dq of the error (Δp, log(R_t Rᵀ)) at the target is −J: finite differences."""
    q = iiwa.random_q(rng)
    T_t, J = _fk_point(iiwa, q)
    h = 1e-6
    for j in range(iiwa.dof):
        dq = np.zeros(iiwa.dof)
        dq[j] = h
        ep = lie.pose_error(kinematics.fk(iiwa, q + dq), T_t)
        em = lie.pose_error(kinematics.fk(iiwa, q - dq), T_t)
        np.testing.assert_allclose(-(ep - em) / (2 * h), J[:, j], atol=1e-7)


@given(arrays(np.float64, 3, elements=finite), arrays(np.float64, 3, elements=finite),
       arrays(np.float64, 3, elements=finite), st.floats(0.0, math.pi, allow_nan=False))
def test_pose_error_matches_lie(w1, axis, p, angle):
    n = np.linalg.norm(axis)
    axis = axis / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
    T = lie.make_transform(lie.so3_exp(w1), p)
    T_t = lie.make_transform(lie.so3_exp(axis * angle) @ T[:3, :3], -p)  # includes angles near π
    e = np.empty(6)
    pe, re = K.pose_error(T, T_t, e)
    e_ref = lie.pose_error(T, T_t)
    if angle < math.pi - 1e-6:  # at exactly π the sign of the axis is arbitrary
        np.testing.assert_allclose(e, e_ref, atol=1e-9)
    assert pe == pytest.approx(np.linalg.norm(e_ref[:3]), abs=1e-12)
    assert re == pytest.approx(float(lie.rotation_distance(T[:3, :3], T_t[:3, :3])), abs=1e-9)


@given(arrays(np.float64, (6, 7), elements=finite), st.integers(0, 3))
def test_svd_thin_matches_lapack(A, drop):
    A = A.copy()
    for k in range(drop):  # rank deficiency
        A[k] = A[k + 1]
    U, S, Vt = K.svd_thin(A)
    np.testing.assert_allclose(U @ np.diag(S) @ Vt, A, atol=1e-9)
    np.testing.assert_allclose(np.sort(S)[::-1], np.linalg.svd(A, compute_uv=False), atol=1e-9)
    np.testing.assert_allclose(U.T @ U, np.eye(6), atol=1e-9)


@given(arrays(np.float64, (6, 7), elements=finite), arrays(np.float64, 6, elements=finite), st.floats(1e-3, 2.0))
def test_dls_step_is_eq44(J, e, alpha):
    ref = J.T @ np.linalg.solve(J @ J.T + alpha**2 * np.eye(6), e)
    np.testing.assert_allclose(ik.dls_step(J, e, alpha), ref, rtol=1e-7, atol=1e-9)


def test_pinv_transpose_sdls_steps(iiwa, rng):
    for q in iiwa.random_q(rng, 20):
        _, J = _fk_point(iiwa, q)
        e = rng.normal(size=6) * 1e-3
        np.testing.assert_allclose(ik.pinv_step(J, e), np.linalg.pinv(J) @ e, atol=1e-10)
        np.testing.assert_allclose(ik.dls_step(J, e, 0.0), np.linalg.pinv(J) @ e, atol=1e-8)
        # Buss's transpose step: along Jᵀe, with the β that minimises |e − β J Jᵀ e| — found
        # here by least squares (lstsq) and checked as a minimum, not re-typed from the formula
        dq = ik.transpose_step(J, e)
        jt = J.T @ e
        beta = np.linalg.lstsq((J @ jt)[:, None], e, rcond=None)[0][0]
        assert beta > 0
        np.testing.assert_allclose(dq, beta * jt, rtol=1e-9, atol=1e-15)
        u = J @ jt
        res = [np.linalg.norm(e - b * u) for b in (beta, 0.99 * beta, 1.01 * beta)]
        assert res[0] < min(res[1:])
        # a small error away from singularities: SDLS's clamps are inactive and it is the
        # pseudoinverse step
        if np.linalg.svd(J, compute_uv=False)[-1] > 0.05:
            np.testing.assert_allclose(ik.sdls_step(J, e * 1e-3), np.linalg.pinv(J) @ e * 1e-3, atol=1e-10)
        # a large one: every joint change bounded by γ_max
        big = ik.sdls_step(J, e * 1e4, gamma_max=0.3)
        assert np.abs(big).max() <= 0.3 + 1e-12


def test_sdls_damps_only_the_singular_direction(iiwa):
    q = np.array([0.3, 0.5, 0.2, 1e-4, 0.4, 0.6, 0.1])  # elbow almost straight
    _, J = _fk_point(iiwa, q)
    U, S, Vt = np.linalg.svd(J)
    e_bad = U[:, -1] * 0.01  # along the near-singular direction: pinv wants a huge step
    e_good = U[:, 0] * 0.01
    assert np.abs(ik.pinv_step(J, e_bad)).max() > 10.0
    assert np.abs(ik.sdls_step(J, e_bad)).max() <= math.pi / 4 + 1e-12
    np.testing.assert_allclose(ik.sdls_step(J, e_good), np.linalg.pinv(J) @ e_good, atol=1e-9)


def test_damping_rules(iiwa):
    assert ik.paper_damping(0.0, iiwa.chain_length_m) == pytest.approx(iiwa.chain_length_m / 100)
    assert ik.paper_damping(0.5, 1.3, gain=2.0) == pytest.approx(1.0 + 0.013)
    assert ik.adaptive_damping(0.1, 0.04, 0.08) == 0.0
    assert ik.adaptive_damping(0.0, 0.04, 0.08) == pytest.approx(0.08)
    assert ik.adaptive_damping(0.02, 0.04, 0.08) == pytest.approx(0.08 * math.sqrt(0.75))


def test_nullspace_projector(iiwa, rng):
    for q in iiwa.random_q(rng, 10):
        _, J = _fk_point(iiwa, q)
        N = ik.nullspace_projector(J)
        np.testing.assert_allclose(J @ N, 0.0, atol=1e-10)
        np.testing.assert_allclose(N @ N, N, atol=1e-10)
        assert np.trace(N) == pytest.approx(1.0, abs=1e-9)  # 7 − 6
        z = rng.normal(size=7)
        out = np.empty(7)
        K.null_project(J, z, out)
        np.testing.assert_allclose(out, N @ z, atol=1e-8)
    g = ik.joint_limit_gradient(iiwa, iiwa.q_upper * 0.5)
    assert np.all(g < 0)  # pushes back toward the middle


def _sdls_reference(J, e, gamma_max):
    """Buss & Kim (2005), selectively damped least squares, written from the paper with numpy's
    LAPACK SVD, with the kernel's two "end effectors" (position rows 0–2, orientation rows 3–5):
    for each σ_i > 0, α_i = u_iᵀe, N_i = Σ_k |u_i,k|, M_i = σ_i⁻¹ Σ_j |v_ji| ρ_j with
    ρ_j = Σ_k |J_k,j| (k over the two blocks), γ_i = γ_max min(1, N_i / M_i),
    φ_i = ClampMaxAbs(α_i v_i / σ_i, γ_i); Δθ = ClampMaxAbs(Σ φ_i, γ_max)."""
    def clamp(x, d):
        m = np.abs(x).max()
        return x * (d / m) if m > d else x

    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    rho = np.linalg.norm(J[:3], axis=0) + np.linalg.norm(J[3:], axis=0)
    dq = np.zeros(J.shape[1])
    for i in range(len(S)):
        if S[i] <= 1e-12:
            continue
        N = np.linalg.norm(U[:3, i]) + np.linalg.norm(U[3:, i])
        M = np.abs(Vt[i]) @ rho / S[i]
        dq += clamp(U[:, i] @ e / S[i] * Vt[i], gamma_max * min(1.0, N / M))
    return clamp(dq, gamma_max)


def test_sdls_step_matches_the_papers_algorithm(iiwa, rng):
    """With the per-direction clamps active (large errors, small γ_max): measured agreement
    ≤ 1.6e-12 between the kernel (Jacobi SVD) and the numpy reference (LAPACK); asserted 1e-10.
    The final clamp is active in 51 of the 120 cases (measured)."""
    active = 0
    for q in iiwa.random_q(rng, 20):
        _, J = _fk_point(iiwa, q)
        for scale in (1e-2, 1.0, 30.0):
            e = rng.normal(size=6) * scale
            for gamma in (0.05, math.pi / 4):
                ref = _sdls_reference(J, e, gamma)
                np.testing.assert_allclose(ik.sdls_step(J, e, gamma_max=gamma), ref, atol=1e-10)
                active += np.abs(ref).max() >= gamma - 1e-12
    assert active > 30  # the final clamp was at work in many of the cases (51 measured)


def test_dls_without_damping_on_a_rank_deficient_jacobian_is_the_pseudoinverse(rng):
    """α = 0 and J Jᵀ singular: the Cholesky solve fails and the step falls back to the
    truncated SVD, which is the pseudoinverse step (numpy's pinv)."""
    for _ in range(10):
        J = rng.normal(size=(6, 7))
        J[5] = 0.0  # one row of zeros: rank 5
        J[4] = J[3] * 2.0  # and a repeated direction: rank 4
        e = rng.normal(size=6)
        dq = ik.dls_step(J, e, 0.0)
        np.testing.assert_allclose(dq, np.linalg.pinv(J, rcond=1e-12) @ e, atol=1e-9)
        assert np.all(np.isfinite(dq))


def _shepperd_branch(D):
    """Which of the four quaternion formulas Shepperd's method uses for D (the largest of
    tr, D00, D11, D22)."""
    return int(np.argmax([np.trace(D), D[0, 0], D[1, 1], D[2, 2]]))


def test_pose_error_in_every_branch_and_near_pi():
    """Rotations about axes close to x, y, z and generic ones, with angles from 1e-13 rad to
    π − 1e-9: the rotation part equals scipy's rotation vector of R_t Rᵀ (measured ≤ 8.9e-16
    absolute, asserted 1e-12; at 1e-13 rad measured equal, asserted relative 1e-6) and each
    of Shepperd's four branches is taken (measured 40, 23, 21, 36 of the 120)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(17)
    branches = np.zeros(4, int)
    R = Rotation.from_rotvec([0.2, -0.4, 0.9]).as_matrix()
    for k in range(120):
        T = np.eye(4)
        T[:3, :3] = R
        axis = np.eye(3)[k % 3] + (0.3 if k % 4 else 0.01) * rng.normal(size=3)
        if k % 5 == 0:
            axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = (1e-13, 0.5, 2.0, 3.0, math.pi - 1e-6, math.pi - 1e-9)[k % 6]
        D = Rotation.from_rotvec(axis * angle).as_matrix()
        if angle < 1e-12:  # R = I, so that R_t Rᵀ is D without the 1e-16 rounding of a product
            T = np.eye(4)
        Tt = np.eye(4)
        Tt[:3, :3] = D @ T[:3, :3]
        Tt[:3, 3] = [0.1, 0.2, 0.3]
        e = np.empty(6)
        pe, re = K.pose_error(T, Tt, e)
        want = Rotation.from_matrix(Tt[:3, :3] @ T[:3, :3].T).as_rotvec()
        if angle < 1e-12:
            np.testing.assert_allclose(e[3:], want, rtol=1e-6, atol=0)
        else:
            np.testing.assert_allclose(e[3:], want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(e[:3], [0.1, 0.2, 0.3], rtol=0, atol=1e-15)
        assert re == pytest.approx(np.linalg.norm(want), abs=1e-12)
        branches[_shepperd_branch(Tt[:3, :3] @ T[:3, :3].T)] += 1
    assert np.all(branches >= 15), branches


def test_pose_error_near_pi_about_axes_in_a_coordinate_plane():
    """π − 1e-9 about axes with an exactly zero component (x, y, z and axes in the x–y, y–z
    and z–x planes): the trace and one diagonal entry of R_t Rᵀ are then nearly equal and the
    branch must follow the largest diagonal entry, or 1 + tr ≈ 1e-18 is divided by; scipy's
    rotation vector agrees to 1e-12 (measured ≤ 4.5e-16)."""
    from scipy.spatial.transform import Rotation

    c, s = math.cos(0.3), math.sin(0.3)
    axes = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (c, s, 0), (s, c, 0), (0, c, s), (0, s, c), (s, 0, c), (c, 0, s)]
    for axis in axes:
        for angle in (math.pi - 1e-9, math.pi - 1e-6, 3.0):
            Tt = np.eye(4)
            Tt[:3, :3] = Rotation.from_rotvec(np.array(axis, float) * angle).as_matrix()
            e = np.empty(6)
            K.pose_error(np.eye(4), Tt, e)
            np.testing.assert_allclose(e[3:], Rotation.from_matrix(Tt[:3, :3]).as_rotvec(), rtol=0, atol=1e-12)


def test_steps_on_rank_deficient_jacobians(rng):
    """A zero first row puts a zero singular value first in the kernel's (unsorted) SVD: SDLS
    must skip that direction and still take the others (the paper's algorithm, numpy's SVD),
    adaptive damping with λ_min = λ_max = 0 is then the pseudoinverse, and the transpose step
    of an error that J cannot produce at all (J = 0) is zero."""
    for _ in range(5):
        J = rng.normal(size=(6, 7))
        J[0] = 0.0
        e = rng.normal(size=6)
        _, S, _ = K.svd_thin(J)
        assert S[0] == 0.0
        np.testing.assert_allclose(ik.sdls_step(J, e, gamma_max=10.0), _sdls_reference(J, e, 10.0), atol=1e-10)
        dq = np.empty(7)
        K.adaptive_dq(J, e, 0.02, 0.0, 0.0, dq)
        np.testing.assert_allclose(dq, np.linalg.pinv(J, rcond=1e-12) @ e, atol=1e-9)
    assert np.array_equal(ik.transpose_step(np.zeros((6, 7)), np.ones(6)), np.zeros(7))


def test_secondary_is_the_rest_pull_and_the_joint_range_gradient():
    """z = k_rest (q_rest − q) − k_lim (q − mid)/h² (Liégeois' criterion), with limits that are
    not symmetric about 0 and one unlimited joint (h = ∞: no range term)."""
    lo = np.array([-1.0, 0.2, -3.0, -0.5])
    hi = np.array([2.0, 1.0, 0.0, np.inf])
    mid = np.where(np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    half = np.where(np.isfinite(hi), 0.5 * (hi - lo), np.inf)
    q = np.array([0.3, 0.9, -2.5, 4.0])
    q_rest = np.array([1.0, 0.5, -1.0, 0.0])
    for use_rest, k_rest, k_lim in ((True, 0.7, 0.0), (False, 0.7, 0.4), (True, 0.7, 0.4), (True, 0.0, 0.4)):
        z = np.empty(4)
        K.secondary(q, q_rest, use_rest, k_rest, mid, half, k_lim, z)
        want = (k_rest * (q_rest - q) if use_rest else 0.0) - k_lim * np.where(np.isfinite(half), (q - mid) / half**2, 0.0)
        np.testing.assert_allclose(z, want, rtol=1e-15, atol=1e-16)
