"""FK and Jacobians of the iiwa 14 against pinocchio, finite differences and the datasheet."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from labarm import kinematics, lie
from labarm.errors import InputError
from labarm.robot import load_urdf
from labarm.robots import HAND_E_TCP_Z_M, IIWA_REFERENCE_URDF, iiwa14

pin = pytest.importorskip("pinocchio")
IIWA_URDF = str(IIWA_REFERENCE_URDF)


@pytest.fixture(scope="module")
def pin_iiwa():
    model = pin.buildModelFromUrdf(IIWA_URDF)
    return model, model.createData(), model.getFrameId("lbr_iiwa_link_7")


def _pin_pose_jac(pin_iiwa, q):
    model, data, fid = pin_iiwa
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[fid].homogeneous.copy(), pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).copy()


def test_datasheet_geometry(iiwa):
    """Home pose: axes 2, 4, 6 at 0.36, 0.78, 1.18 m; flange at 1.306 m (KUKA datasheet)."""
    assert iiwa.dof == 7
    np.testing.assert_allclose(iiwa.M_flange[:3, 3], [0.0, 0.0, 1.306], atol=1e-12)
    np.testing.assert_allclose(iiwa.M_flange[:3, :3], np.eye(3), atol=1e-12)
    # revolute axes through the z axis: v = −ω × p, so the axis heights are recoverable
    heights = {1: 0.36, 3: 0.78, 5: 1.18}
    for i, h in heights.items():
        w, v = iiwa.screw_axes[i, 3:], iiwa.screw_axes[i, :3]
        np.testing.assert_allclose(np.abs(w), [0, 1, 0], atol=1e-12)
        np.testing.assert_allclose(v, -np.cross(w, [0, 0, h]), atol=1e-12)
    np.testing.assert_allclose(np.degrees(iiwa.q_upper), [170, 120, 170, 120, 170, 120, 175])
    np.testing.assert_allclose(np.degrees(iiwa.qd_max), [85, 85, 100, 75, 130, 135, 135])
    assert iiwa.chain_length_m == pytest.approx(1.306)


def test_fk_matches_pinocchio_up_to_constant_offset(iiwa, pin_iiwa, rng):
    qs = iiwa.random_q(rng, 300)
    T_ours = iiwa.fk(qs)
    offsets = []
    for q, T in zip(qs, T_ours):
        T_pin, _ = _pin_pose_jac(pin_iiwa, q)
        offsets.append(np.linalg.inv(T_pin) @ T)
    offsets = np.array(offsets)
    # one constant transform: link 7 → flange = 45 mm along z
    expected = np.eye(4)
    expected[2, 3] = 0.045
    np.testing.assert_allclose(offsets, np.broadcast_to(expected, offsets.shape), atol=1e-9)


def test_point_jacobian_matches_pinocchio(iiwa, pin_iiwa, rng):
    """Our flange point Jacobian vs pinocchio's LOCAL_WORLD_ALIGNED Jacobian of link 7,
    shifted by the 45 mm offset: ṗ_flange = ṗ_7 + ω × (p_flange − p_7)."""
    for q in iiwa.random_q(rng, 50):
        T_pin, J_pin = _pin_pose_jac(pin_iiwa, q)
        T, J = kinematics.fk_jacobian(iiwa, q, kind="point")
        r = T[:3, 3] - T_pin[:3, 3]
        J_shift = J_pin.copy()
        J_shift[:3] += -lie.skew(r) @ J_pin[3:]
        np.testing.assert_allclose(J, J_shift, atol=1e-9)


def test_space_jacobian_matches_pinocchio_world(iiwa, pin_iiwa, rng):
    model, data, fid = pin_iiwa
    for q in iiwa.random_q(rng, 30):
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        J_world = pin.getFrameJacobian(model, data, fid, pin.WORLD)  # spatial velocity at the origin
        np.testing.assert_allclose(iiwa.jacobian_space(q), J_world, atol=1e-9)


def _fd_point_jacobian(model, q, eps=1e-6):
    n = model.dof
    J = np.zeros((6, n))
    for i in range(n):
        dq = np.zeros(n)
        dq[i] = eps
        Tp, Tm = model.fk(q + dq), model.fk(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
        J[3:, i] = lie.so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * eps)
    return J


@pytest.mark.parametrize("tool", [None, "hand_e"])
def test_jacobians_against_finite_differences(tool, rng):
    robot = iiwa14(tool)
    for q in robot.random_q(rng, 20):
        T, Jp = kinematics.fk_jacobian(robot, q, kind="point")
        np.testing.assert_allclose(Jp, _fd_point_jacobian(robot, q), atol=1e-8)
        # space Jacobian: V_s = Ad_T V_b, and body twist from FD of T⁻¹ dT
        Jb = kinematics.jacobian_body(robot, q)
        Js = kinematics.jacobian_space(robot, q)
        np.testing.assert_allclose(lie.adjoint(T) @ Jb, Js, atol=1e-12)
        eps = 1e-6
        for i in range(robot.dof):
            dq = np.zeros(robot.dof)
            dq[i] = eps
            xi_b = lie.se3_log(lie.inverse(robot.fk(q - dq)) @ robot.fk(q + dq)) / (2 * eps)
            np.testing.assert_allclose(Jb[:, i], xi_b, atol=1e-7)


def test_hand_e_tool_offset(iiwa, iiwa_hand_e, rng):
    for q in iiwa.random_q(rng, 10):
        T_f = iiwa.fk(q)
        T_t = iiwa_hand_e.fk(q)
        np.testing.assert_allclose(T_t[:3, 3], T_f[:3, 3] + HAND_E_TCP_Z_M * T_f[:3, 2], atol=1e-12)
        np.testing.assert_allclose(iiwa_hand_e.fk(q, frame="flange"), T_f, atol=1e-15)
    with pytest.raises(InputError, match="no tool"):
        iiwa.fk(np.zeros(7), frame="tool")


@pytest.mark.parametrize("shape", [(7,), (1, 7), (4, 7), (2, 3, 7)])
def test_batch_shapes_agree_with_single(iiwa_hand_e, shape, rng):
    q = iiwa_hand_e.random_q(rng, shape[:-1]) if len(shape) > 1 else iiwa_hand_e.random_q(rng)
    T, J = kinematics.fk_jacobian(iiwa_hand_e, q, kind="point")
    F = kinematics.link_frames(iiwa_hand_e, q)
    assert T.shape == shape[:-1] + (4, 4)
    assert J.shape == shape[:-1] + (6, 7)
    assert F.shape == shape[:-1] + (9, 4, 4)
    flat = q.reshape(-1, 7)
    for k, qk in enumerate(flat):
        Tk, Jk = kinematics.fk_jacobian(iiwa_hand_e, qk, kind="point")
        np.testing.assert_allclose(T.reshape(-1, 4, 4)[k], Tk, atol=1e-14)
        np.testing.assert_allclose(J.reshape(-1, 6, 7)[k], Jk, atol=1e-14)


def test_link_frames_match_pinocchio_joint_placements(iiwa, pin_iiwa, rng):
    model, data, _ = pin_iiwa
    for q in iiwa.random_q(rng, 20):
        pin.forwardKinematics(model, data, q)
        F = iiwa.link_frames(q)
        for i in range(7):
            np.testing.assert_allclose(F[i + 1], data.oMi[i + 1].homogeneous, atol=1e-9)
        np.testing.assert_allclose(F[0], np.eye(4))
        np.testing.assert_allclose(F[8], iiwa.fk(q), atol=1e-14)


def test_manipulability_and_condition_number(iiwa):
    q_sing = np.zeros(7)  # stretched straight up: wrist and shoulder singular
    J = iiwa.jacobian_space(q_sing)
    assert kinematics.manipulability(J) < 1e-12
    assert kinematics.condition_number(J) > 1e12
    q = np.array([0.3, 0.8, -0.2, -1.4, 0.4, 1.0, 0.1])
    J = iiwa.jacobian_point(q)
    s = np.linalg.svd(J, compute_uv=False)
    assert kinematics.manipulability(J) == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)
    assert kinematics.condition_number(J) == pytest.approx(s[0] / s[-1])


@given(arrays(np.float64, (7,), elements=st.sampled_from([np.nan, np.inf, -np.inf, 0.1])))
def test_non_finite_joints_are_rejected(q):
    if np.isfinite(q).all():
        return
    with pytest.raises(InputError, match="NaN/inf"):
        iiwa14().fk(q)


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros((3, 8)), np.zeros(()), "abc", [[1, 2], [3]]])
def test_wrong_shapes_are_rejected(bad):
    with pytest.raises(InputError, match="q"):
        kinematics.fk(iiwa14(), bad)


def test_urdf_loader_reproduces_iiwa14(iiwa):
    model = load_urdf(IIWA_URDF)
    assert model.dof == 7
    assert model.base_link == "lbr_iiwa_link_0" and model.tip_link == "lbr_iiwa_link_7"
    np.testing.assert_allclose(model.screw_axes, iiwa.screw_axes, atol=1e-9)
    np.testing.assert_allclose(model.M_joints, iiwa.M_joints, atol=1e-9)
    np.testing.assert_allclose(model.q_lower, iiwa.q_lower, atol=1e-9)
    np.testing.assert_allclose(model.q_upper, iiwa.q_upper, atol=1e-9)
    # the URDF tip is link 7; labarm's flange sits 45 mm further along z
    off = np.linalg.inv(model.M_flange) @ iiwa.M_flange
    np.testing.assert_allclose(off[:3, 3], [0, 0, 0.045], atol=1e-9)


def test_urdf_prismatic_continuous_and_fixed():
    urdf = """<robot name="toy">
      <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="tip"/>
      <joint name="slide" type="prismatic"><parent link="base"/><child link="a"/>
        <origin xyz="0 0 0.1"/><axis xyz="1 0 0"/><limit lower="-0.2" upper="0.3" velocity="0.5"/></joint>
      <joint name="spin" type="continuous"><parent link="a"/><child link="b"/>
        <origin xyz="0 0 0.2" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 1"/></joint>
      <joint name="mount" type="fixed"><parent link="b"/><child link="c"/><origin xyz="0.5 0 0"/></joint>
      <joint name="tipj" type="fixed"><parent link="c"/><child link="tip"/><origin xyz="0 0 0.05"/></joint>
    </robot>"""
    m = load_urdf(urdf)
    assert m.joint_types == ("prismatic", "revolute") and m.dof == 2
    assert np.isinf(m.q_upper[1])
    # home: tip at (0, 0.5, 0.35) after the 90° yaw of the spin frame
    np.testing.assert_allclose(m.fk([0.0, 0.0])[:3, 3], [0.0, 0.5, 0.35], atol=1e-12)
    # slide 0.1 along x, spin 90° more: the 0.5 m arm points along −x
    np.testing.assert_allclose(m.fk([0.1, math.pi / 2])[:3, 3], [0.1 - 0.5, 0.0, 0.35], atol=1e-12)
    np.testing.assert_allclose(m.jacobian_point([0.1, 0.3]), _fd_point_jacobian(m, np.array([0.1, 0.3])), atol=1e-8)


@pytest.mark.parametrize(
    "text, message",
    [
        ("<robot><link name='a'>", "malformed XML"),
        ("<robo/>", "expected <robot>"),
        ("<robot name='x'><link name='a'/></robot>", "no moving joint"),
        (
            "<robot><link name='a'/><link name='b'/><joint name='j' type='floating'><parent link='a'/><child link='b'/></joint></robot>",
            "unsupported type 'floating'",
        ),
        (
            "<robot><link name='a'/><joint name='j' type='revolute'><parent link='a'/><child link='zz'/></joint></robot>",
            "missing link 'zz'",
        ),
        (
            "<robot><link name='a'/><link name='b'/><link name='c'/>"
            "<joint name='j1' type='revolute'><parent link='a'/><child link='b'/><limit lower='-1' upper='1'/></joint>"
            "<joint name='j2' type='revolute'><parent link='a'/><child link='c'/><limit lower='-1' upper='1'/></joint></robot>",
            "branches into leaves",
        ),
        (
            "<robot><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/><child link='b'/></joint></robot>",
            "needs <limit",
        ),
        (
            "<robot><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/><child link='b'/>"
            "<origin xyz='0 0'/><limit lower='-1' upper='1'/></joint></robot>",
            "must be 3 finite numbers",
        ),
    ],
)
def test_urdf_errors_name_the_problem(text, message):
    from labarm.errors import ModelError

    with pytest.raises(ModelError, match=message):
        load_urdf(text)


def test_urdf_missing_file_and_tip():
    from labarm.errors import ModelError

    with pytest.raises(ModelError, match="no such file"):
        load_urdf("/nonexistent/robot.urdf")
    with pytest.raises(ModelError, match="tip_link 'nope' not found"):
        load_urdf(IIWA_URDF, tip_link="nope")


def test_limits_helpers(iiwa, rng):
    q = iiwa.random_q(rng, 100)
    assert iiwa.within_limits(q).all()
    out = q.copy()
    out[0, 3] = 3.0
    assert not iiwa.within_limits(out)[0]
    assert iiwa.within_limits(iiwa.clip(out)).all()
    with pytest.raises(InputError, match="Generator"):
        iiwa.random_q(np.random.RandomState(0))
