"""ik.differential_step: the twist is realised (checked with labarm's point Jacobian and with
finite differences of FK), limits hold, the null space leaves the task alone."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from labarm import ik, kinematics, lie
from labarm.errors import InputError
from labarm.kinematics import jacobian_point


def _well_conditioned(iiwa, rng, k):
    out = []
    while len(out) < k:
        q = iiwa.random_q(rng) * 0.7
        if np.linalg.svd(jacobian_point(iiwa, q), compute_uv=False)[-1] > 0.08:
            out.append(q)
    return out


def test_realises_the_twist(iiwa, rng):
    for q in _well_conditioned(iiwa, rng, 20):
        tw = rng.normal(size=6) * np.array([0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
        qd = ik.differential_step(iiwa, q, tw, 0.01, damping=0.0)
        np.testing.assert_allclose(jacobian_point(iiwa, q) @ qd, tw, atol=1e-9)
        qd_def = ik.differential_step(iiwa, q, tw, 0.01)  # default tiny damping
        np.testing.assert_allclose(jacobian_point(iiwa, q) @ qd_def, tw, atol=1e-4 * np.linalg.norm(tw) + 1e-12)


def test_first_order_motion_matches_fk(iiwa, rng):
    """Integrate q + qd·dt and compare the pose change with the twist·dt (finite differences)."""
    dt = 1e-4
    for q in _well_conditioned(iiwa, rng, 10):
        tw = np.array([0.05, -0.02, 0.03, 0.1, -0.2, 0.05])
        qd = ik.differential_step(iiwa, q, tw, dt, damping=0.0)
        T0, T1 = kinematics.fk(iiwa, q), kinematics.fk(iiwa, q + qd * dt)
        e = lie.pose_error(T0, T1)
        np.testing.assert_allclose(e / dt, tw, atol=2e-3)


def test_velocity_limits_scale_uniformly(iiwa, rng):
    for q in _well_conditioned(iiwa, rng, 10):
        tw = np.array([1.0, -0.5, 0.8, 2.0, -1.0, 1.5])  # far beyond the joint speed limits
        free = ik.differential_step(iiwa, q, tw, 0.01, qd_max=np.full(7, 1e6), position_margin_rad=0.0)
        info = ik.differential_step_info(iiwa, q, tw, 0.01, position_margin_rad=0.0)
        if info.saturated:
            continue
        assert np.all(np.abs(info.qd) <= iiwa.qd_max + 1e-12)
        assert info.velocity_scale < 1.0
        cos = info.qd @ free / (np.linalg.norm(info.qd) * np.linalg.norm(free))
        assert cos == pytest.approx(1.0, abs=1e-12)  # direction preserved
        np.testing.assert_allclose(info.qd, free * info.velocity_scale, atol=1e-9)
        # scalar qd_max
        assert np.abs(ik.differential_step(iiwa, q, tw, 0.01, qd_max=0.3)).max() <= 0.3 + 1e-12


@given(arrays(np.float64, 7, elements=st.floats(-1.0, 1.0)), arrays(np.float64, 6, elements=st.floats(-2.0, 2.0)),
       st.floats(1e-3, 0.2))
def test_never_leaves_the_position_limits(iiwa, u, tw, dt):
    """Property: from any q within the limits, q + qd·dt stays within them, qd within |qd_max|."""
    q = np.clip(u * iiwa.q_upper * 1.02, iiwa.q_lower, iiwa.q_upper)  # many at the limits exactly
    qd = ik.differential_step(iiwa, q, tw, dt)
    assert np.all(np.isfinite(qd))
    q1 = q + qd * dt
    assert np.all(q1 >= iiwa.q_lower - 1e-12) and np.all(q1 <= iiwa.q_upper + 1e-12)
    assert np.all(np.abs(qd) <= iiwa.qd_max + 1e-12)


def test_saturated_joint_and_task_resolved_by_the_others(iiwa):
    q = np.array([0.3, 0.5, 0.2, -1.2, 0.4, 0.6, iiwa.q_upper[6]])  # joint 7 at its upper limit
    J = jacobian_point(iiwa, q)
    tw = J @ np.array([0, 0, 0, 0, 0, 0, 0.5]) * 0.2  # motion that joint 7 alone would give
    info = ik.differential_step_info(iiwa, q, tw, 0.01, damping=0.0)
    assert info.qd[6] <= 0.0  # cannot move deeper past its limit
    assert info.saturated >= 1
    # the other six joints realise the task as far as they can: the residual is smaller than
    # without any motion
    assert np.linalg.norm(J @ info.qd - tw) < 0.5 * np.linalg.norm(tw)


def test_nullspace_terms_do_not_disturb_the_task(iiwa, rng):
    q_rest = np.zeros(7)
    for q in _well_conditioned(iiwa, rng, 10):
        tw = rng.normal(size=6) * 0.05
        J = jacobian_point(iiwa, q)
        a = ik.differential_step(iiwa, q, tw, 0.01, damping=0.0, qd_max=np.full(7, 1e6))
        b = ik.differential_step(iiwa, q, tw, 0.01, damping=0.0, q_rest=q_rest, nullspace_gain=2.0, limit_gain=1.0,
                                 qd_max=np.full(7, 1e6))
        np.testing.assert_allclose(J @ b, J @ a, atol=1e-9)
        assert not np.allclose(a, b)
        # with no task the posture term moves toward the rest posture
        c = ik.differential_step(iiwa, q, np.zeros(6), 0.01, q_rest=q_rest, nullspace_gain=2.0, qd_max=np.full(7, 1e6))
        assert np.linalg.norm(q + 0.01 * c - q_rest) < np.linalg.norm(q - q_rest)


@pytest.mark.parametrize("name, q", [
    ("elbow", [0.2, 0.4, 0.1, 0.0, 0.3, 0.5, 0.1]),
    # q2 = 0 aligns axes 1 and 3, q6 = 0 axes 5 and 7: one alone leaves rank 6 (redundancy),
    # both together lose a direction
    ("shoulder+wrist", [0.2, 0.0, 0.1, -1.0, 0.3, 0.0, 0.1]),
    ("upright", [0.0] * 7),
])
def test_bounded_at_singularities(iiwa, name, q):
    q = np.array(q)
    s = np.linalg.svd(jacobian_point(iiwa, q), compute_uv=False)
    assert s[-1] < 1e-9  # truly singular
    J = jacobian_point(iiwa, q)
    U = np.linalg.svd(J)[0]
    tw = U[:, -1] * 0.05  # ask exactly for the lost direction
    info = ik.differential_step_info(iiwa, q, tw, 0.01, qd_max=np.full(7, 1e6))
    assert np.all(np.isfinite(info.qd))
    # adaptive damping: at most |tw|/(2λ_max) in the lost direction
    assert np.linalg.norm(info.qd) <= np.linalg.norm(tw) / (2 * 0.08) + 1e-9
    assert info.sigma_min < 0.04


def test_bad_input(iiwa):
    q = np.zeros(7)
    tw = np.zeros(6)
    with pytest.raises(InputError, match="twist"):
        ik.differential_step(iiwa, q, np.zeros(5), 0.01)
    with pytest.raises(InputError, match="twist"):
        ik.differential_step(iiwa, q, np.full(6, np.nan), 0.01)
    with pytest.raises(InputError, match="dt_s"):
        ik.differential_step(iiwa, q, tw, 0.0)
    with pytest.raises(InputError, match="q"):
        ik.differential_step(iiwa, np.zeros(6), tw, 0.01)
    # a measured q slightly outside the limits is not an error: nothing moves further out
    q_out = iiwa.q_upper + 0.01
    qd = ik.differential_step(iiwa, q_out, np.array([0.1, 0.1, 0.1, 0.5, 0.5, 0.5]), 0.01)
    assert np.all(qd <= 1e-15)
    with pytest.raises(InputError, match="qd_max"):
        ik.differential_step(iiwa, q, tw, 0.01, qd_max=np.zeros(7))
    with pytest.raises(InputError, match="damping"):
        ik.differential_step(iiwa, q, tw, 0.01, damping=-1.0)


def _differential_reference(model, q, tw, dt, qd_max, margin, lam_min, lam_max, sig0, q_rest=None, k_rest=0.0,
                            k_lim=0.0):
    """The four steps of ``labarm.ik._kernels.differential``'s docstring written with numpy's
    LAPACK: adaptive DLS (``solve``), the null-space projector I − J⁺J (``pinv``), saturation of
    the worst offender and re-solving without it (Flacco et al. 2012), uniform speed scaling."""
    J = jacobian_point(model, q)
    n = q.size
    lo, hi = model.q_lower, model.q_upper
    lower = np.minimum((lo + margin - q) / dt, 0.0)
    upper = np.maximum((hi - margin - q) / dt, 0.0)
    z = np.zeros(n)
    use_rest = q_rest is not None and k_rest > 0
    if use_rest:
        z += k_rest * (q_rest - q)
    if k_lim > 0:
        z -= k_lim * (q - 0.5 * (lo + hi)) / (0.5 * (hi - lo)) ** 2
    sat, fixed, Jr, twr = np.zeros(n, bool), np.zeros(n), J.copy(), tw.copy()
    for _ in range(n + 1):
        smin = np.linalg.svd(Jr, compute_uv=False).min()
        lam2 = lam_min**2 + (lam_max**2 * (1 - (smin / sig0) ** 2) if smin < sig0 else 0.0)
        qd = Jr.T @ np.linalg.solve(Jr @ Jr.T + lam2 * np.eye(6), twr)
        if use_rest or k_lim > 0:
            qd += (np.eye(n) - np.linalg.pinv(Jr, rcond=1e-10) @ Jr) @ np.where(sat, 0.0, z)
        qd[sat] = fixed[sat]
        over = np.where(sat, 0.0, np.maximum(lower - qd, 0.0) + np.maximum(qd - upper, 0.0))
        if over.max() <= 0.0:
            break
        j = int(np.argmax(over))
        sat[j] = True
        fixed[j] = lower[j] if qd[j] < lower[j] else upper[j]
        twr -= J[:, j] * fixed[j]
        Jr[:, j] = 0.0
    qd = np.clip(qd, lower, upper)
    a = np.abs(qd)
    scale = min(1.0, float(np.min(np.where(a > 0, qd_max / np.where(a > 0, a, 1.0), np.inf))))
    return qd * scale, smin, scale, int(sat.sum())


def test_differential_step_follows_the_reference_at_the_limits(iiwa):
    """60 seeded cases with joints inside the margin, at and outside the limits, twists up to
    far beyond the speed limits and both null-space terms: qd, σ_min, the speed scale and the
    number of saturated joints agree with the reference (measured |Δqd| ≤ 2.8e-13 rad/s,
    |Δσ| ≤ 3.3e-16; asserted 1e-9, 1e-12). Measured: 0–5 joints saturate (26 cases with two
    or more), the speed scale is below 1 in 35 cases."""
    rng = np.random.default_rng(21)
    lo, hi = iiwa.q_lower, iiwa.q_upper
    q_rest = np.array([0.5, -0.4, 0.3, -1.0, 0.2, 0.6, -0.5])
    counts = {"sat2": 0, "scaled": 0, "inside_margin": 0}
    for k in range(60):
        margin = (0.0, math.radians(1.0), 0.05)[k % 3]
        q = iiwa.random_q(rng) * 0.8
        for j in rng.choice(7, size=3, replace=False):  # three joints near a limit
            side = rng.integers(4)
            q[j] = (lo[j] + margin * rng.uniform(0, 1), hi[j] - margin * rng.uniform(0, 1), lo[j], hi[j])[side]
        if k % 10 == 9:
            q[rng.integers(7)] = hi[0] + 0.01 if rng.random() < 0.5 else lo[0] - 0.01  # a measured q beyond a limit
        tw = rng.normal(size=6) * (0.05, 0.5, 3.0)[k % 3 if k % 2 else (k // 2) % 3]
        dt = (0.01, 0.1)[k % 2]
        qd_max = iiwa.qd_max * (1.0, 0.3)[(k // 3) % 2]
        k_rest, k_lim = ((0.0, 0.0), (1.5, 0.0), (0.0, 0.8), (1.0, 0.5))[k % 4]
        want = _differential_reference(iiwa, q, tw, dt, qd_max, margin, 1e-3, 0.08, 0.04, q_rest, k_rest, k_lim)
        info = ik.differential_step_info(iiwa, q, tw, dt, damping=1e-3, qd_max=qd_max, position_margin_rad=margin,
                                         q_rest=q_rest, nullspace_gain=k_rest, limit_gain=k_lim)
        np.testing.assert_allclose(info.qd, want[0], rtol=0, atol=1e-9)
        assert info.sigma_min == pytest.approx(want[1], abs=1e-12)
        assert info.velocity_scale == pytest.approx(want[2], rel=1e-12)
        assert info.saturated == want[3]
        counts["sat2"] += want[3] >= 2
        counts["scaled"] += want[2] < 1.0
        counts["inside_margin"] += bool(np.any((q > lo) & (q < lo + margin)) or np.any((q < hi) & (q > hi - margin)))
    assert counts["sat2"] >= 15 and counts["scaled"] >= 20 and counts["inside_margin"] >= 10, counts


def test_differential_step_when_most_joints_saturate(iiwa):
    """Every joint inside its 0.05 rad margin and a large twist: up to 6 joints saturate one
    after the other (measured, in the 11th of these cases), each time the task is solved again
    with the rest; the kernel agrees with the reference in every case (asserted 1e-9)."""
    rng = np.random.default_rng(0)
    lo, hi = iiwa.q_lower, iiwa.q_upper
    most = 0
    for _ in range(11):
        side = rng.integers(0, 2, 7)
        q = np.where(side, hi - 0.03 * rng.uniform(0, 1, 7), lo + 0.03 * rng.uniform(0, 1, 7))
        tw = rng.normal(size=6) * 2.0
        want = _differential_reference(iiwa, q, tw, 0.01, iiwa.qd_max, 0.05, 1e-3, 0.08, 0.04)
        info = ik.differential_step_info(iiwa, q, tw, 0.01, position_margin_rad=0.05)
        np.testing.assert_allclose(info.qd, want[0], rtol=0, atol=1e-9)
        assert info.saturated == want[3]
        most = max(most, want[3])
    assert most >= 6
