"""labarm.vision.filters: SE3Filter against closed forms (EMA, identity, ramp velocity, outlier gate)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labarm.errors import InputError
from labarm.lie import make_transform, rot_z, se3_exp
from labarm.vision import SE3Filter


# -- SE3Filter --------------------------------------------------------------------------------
@given(st.floats(0.05, 1.0), st.floats(-0.3, 0.3), st.floats(-1.0, 1.0))
def test_filter_ema_matches_scalar_closed_form(alpha, step_m, step_rad):
    """beta = 0, a step in translation along x and rotation about z: the filtered offset after
    n updates is (1 − (1 − α)ⁿ) × step in both (the group EMA reduces to the scalar one)."""
    f = SE3Filter(alpha, 0.0, max_jump_m=10.0, max_jump_rad=math.pi)
    T0 = make_transform(rot_z(0.2), [0.1, 0.2, 0.7])
    f.update(T0, 0.0)
    step = se3_exp([step_m, 0, 0, 0, 0, step_rad])
    T1 = T0 @ step
    for n in range(1, 6):
        T = f.update(T1, n * 0.03)
        expect = T0 @ se3_exp(np.array([step_m, 0, 0, 0, 0, step_rad]) * (1 - (1 - alpha) ** n))
        np.testing.assert_allclose(T, expect, atol=1e-9)


def test_filter_alpha_one_is_identity_and_velocity_tracks_ramp():
    f = SE3Filter(1.0, 0.0)
    T = make_transform(rot_z(1.0), [0.3, -0.1, 0.9])
    np.testing.assert_allclose(f.update(T, 0.0), T)
    np.testing.assert_allclose(f.update(T @ se3_exp([0.01, 0, 0, 0, 0, 0.02]), 0.1), T @ se3_exp([0.01, 0, 0, 0, 0, 0.02]), atol=1e-12)
    # constant body velocity: with beta > 0 the lag vanishes, without it stays
    xi = np.array([0.05, 0.0, 0.02, 0.0, 0.0, 0.3])
    fa, fb = SE3Filter(0.5, 0.2), SE3Filter(0.5, 0.0)
    for k in range(120):
        Tk = T @ se3_exp(xi * k * 0.02)
        a, b = fa.update(Tk, k * 0.02), fb.update(Tk, k * 0.02)
    assert np.linalg.norm(a[:3, 3] - Tk[:3, 3]) < 1e-4
    assert np.linalg.norm(b[:3, 3] - Tk[:3, 3]) > 5e-4


def test_filter_gates_outliers_and_resets():
    f = SE3Filter(0.5, 0.0, max_jump_m=0.05, reset_after=3)
    T = make_transform(None, [0, 0, 1.0])
    f.update(T, 0.0)
    far = make_transform(None, [0.5, 0, 1.0])
    np.testing.assert_allclose(f.update(far, 0.03), T)  # gated
    np.testing.assert_allclose(f.update(far, 0.06), T)
    np.testing.assert_allclose(f.update(far, 0.09), far)  # third: accept the jump
    np.testing.assert_allclose(f.update(T, 5.0), T)  # long gap: re-initialize
    with pytest.raises(InputError):
        f.update(np.eye(3), 6.0)
    with pytest.raises(InputError):
        SE3Filter(0.0)


# -- every limit, message and default (the vision_filters mutation run) ------------------------------
@pytest.mark.parametrize("kw, message", [
    (dict(alpha=0.0), "alpha: expected a gain in (0, 1], got 0.0"),
    (dict(alpha=1.01), "alpha: expected a gain in (0, 1], got 1.01"),
    (dict(beta=2.0), "beta: expected a gain in [0, 2), got 2.0"),
    (dict(beta=-0.1), "beta: expected a gain in [0, 2), got -0.1"),
    (dict(max_jump_m=0.0), "max_jump_m, max_jump_rad: expected positive gates"),
    (dict(max_jump_rad=0.0), "max_jump_m, max_jump_rad: expected positive gates"),
])
def test_filter_arguments_in_full(kw, message):
    with pytest.raises(InputError) as e:
        SE3Filter(**kw)
    assert str(e.value) == message


def test_filter_limits_themselves_are_accepted():
    assert SE3Filter(alpha=1.0, beta=1.99).alpha == 1.0
    assert SE3Filter(beta=0.0).beta == 0.0


def _pose(x=0.0, rx=0.0):
    return make_transform(None, [0.1 + x, 0.2, 0.7]) @ se3_exp([0, 0, 0, rx, 0, 0])


def test_filter_defaults_gate_and_reset():
    """Defaults: gates 5 cm / 20°, a jump that persists for 3 measurements is taken, a pause over
    1 s starts afresh; a rotation about the object's x alone is gated too."""
    f = SE3Filter()
    assert (f.alpha, f.beta, f.max_jump_m, f.reset_after, f.max_gap_s) == (0.5, 0.1, 0.05, 3, 1.0)
    assert f.max_jump_rad == pytest.approx(math.radians(20.0))
    f.update(_pose(), 0.0)
    f.update(_pose(), 0.1)
    jumped = _pose(x=0.06)
    for k, t in enumerate((0.2, 0.3)):
        out = f.update(jumped, t)  # gated: the prediction (the old pose)
        assert np.linalg.norm(out[:3, 3] - _pose()[:3, 3]) < 1e-9, k
    np.testing.assert_array_equal(f.update(jumped, 0.4), jumped)  # the third: taken as it is
    np.testing.assert_allclose(f.xi, np.zeros(6))
    # after that reset the count starts at 0 again: two more outliers are gated
    back = _pose()
    for t in (0.5, 0.6):
        assert np.linalg.norm(f.update(back, t)[:3, 3] - jumped[:3, 3]) < 1e-9
    np.testing.assert_array_equal(f.update(back, 0.7), back)
    # a rotation of 25° about the object's x: gated
    g = SE3Filter()
    g.update(_pose(), 0.0)
    assert np.allclose(g.update(_pose(rx=math.radians(25)), 0.1), _pose(), atol=1e-9)
    assert not np.allclose(SE3Filter().update(_pose(rx=math.radians(15)), 0.0), _pose())
    h = SE3Filter()
    h.update(_pose(), 0.0)
    assert not np.allclose(h.update(_pose(rx=math.radians(15)), 0.1), _pose(), atol=1e-3)  # 15°: within the gate


def test_filter_gap_and_time_order():
    """A pause of exactly max_gap_s is filtered; longer, or a measurement from the past, starts
    afresh; one at the same time is filtered without touching the velocity."""
    f = SE3Filter(0.5, 0.5, max_jump_m=1.0, max_jump_rad=1.0)
    f.update(_pose(), 0.0)
    out = f.update(_pose(x=0.01), 1.0)  # exactly 1 s later: filtered (half-way)
    assert out[0, 3] == pytest.approx(0.105, abs=1e-9)
    xi = f.xi.copy()
    same = f.update(_pose(x=0.01), 1.0)  # the same time: filtered again, no velocity update (dt = 0)
    assert same[0, 3] > out[0, 3] and np.array_equal(f.xi, xi)
    np.testing.assert_array_equal(f.update(_pose(x=0.02), 0.5), _pose(x=0.02))  # from the past: afresh
    f.update(_pose(x=0.02), 0.6)
    np.testing.assert_array_equal(f.update(_pose(x=0.03), 1.61), _pose(x=0.03))  # 1.01 s later: afresh
    assert f.t_s == 1.61


def test_filter_reset_and_input_checks():
    f = SE3Filter(0.5, 0.2)
    f.update(_pose(), 0.0)
    f.update(_pose(x=0.01), 0.1)
    assert f.initialized and np.any(f.xi != 0)
    f.reset()
    assert not f.initialized and f.T is None and f.t_s is None and f.xi.shape == (6,) and not f.xi.any() and f._outliers == 0
    assert f.predict(1.0) is None
    np.testing.assert_array_equal(f.update(_pose(x=0.3), 5.0), _pose(x=0.3))
    with pytest.raises(InputError, match=r"^T_meas: not a rigid transform"):
        f.update(np.ones((4, 4)), 5.1)
    T_off = _pose()
    T_off[0, 0] += 1e-3
    with pytest.raises(InputError, match=r"^T_meas: not a rigid transform"):
        f.update(T_off, 5.1)
    T_ok = _pose()
    T_ok[0, 0] += 2e-6  # a measurement's rounding (|RᵀR − I| 4e-6 < 1e-5): accepted
    f.update(T_ok, 5.1)
    with pytest.raises(InputError) as e:
        f.update(_pose(), float("nan"))
    assert str(e.value) == "t_s: expected a finite time in seconds, got nan"


def test_rigidify_projects_onto_so3_and_leaves_its_input_alone():
    """The nearest rotation (SVD), also for a reflection (a proper rotation comes back, det +1),
    the last row restored, the input not written."""
    from labarm.vision.filters import _rigidify

    T = make_transform(rot_z(0.4), [0.1, 0.2, 0.3])
    noisy = T.copy()
    noisy[:3, :3] += 1e-4 * np.arange(9).reshape(3, 3)
    noisy[3] = [1e-3, 0, 0, 1.1]
    before = noisy.copy()
    out = _rigidify(noisy)
    np.testing.assert_array_equal(noisy, before)
    np.testing.assert_allclose(out[:3, :3].T @ out[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_array_equal(out[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(out[:3, 3], T[:3, 3])
    assert np.linalg.norm(out[:3, :3] - T[:3, :3]) < 2e-3
    M = np.diag([1.0, 1.0, -1.0, 1.0])
    M[:3, :3] = rot_z(0.3) @ M[:3, :3]  # a reflection
    R = _rigidify(M)[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    # a reflection's singular values are all 1, so the proper rotation is one flip away from it:
    # it agrees with M on two of its three singular directions (M − R has rank 1, norm 2)
    sv = np.linalg.svd(M[:3, :3] - R, compute_uv=False)
    np.testing.assert_allclose(sv, [2.0, 0.0, 0.0], atol=1e-12)
