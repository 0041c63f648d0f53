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
