"""labarm.control.target: the target filter (constant velocity and acceleration, outlier gate, restart, blend)."""

from __future__ import annotations

import numpy as np
import pytest

from labarm import lie
from labarm.control import (
    TargetFilter,
    TargetFilterConfig,
)
from labarm.errors import InputError


def random_pose(rng, scale=0.5):
    return lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.normal(size=3) * scale)


def test_target_filter_tracks_constant_velocity_without_lag(rng):
    f = TargetFilter()
    v = np.array([0.05, -0.02, 0.01])
    w = np.array([0.0, 0.0, 0.2])
    T0 = random_pose(rng)
    truth = lambda t: lie.make_transform(lie.so3_exp(w * t) @ T0[:3, :3], T0[:3, 3] + v * t)  # noqa: E731
    for k in range(200):
        assert f.update(truth(k / 15), k / 15)
    T, tw = f.predict(200 / 15 + 0.05)
    np.testing.assert_allclose(T[:3, 3], truth(200 / 15 + 0.05)[:3, 3], atol=1e-6)
    assert lie.rotation_distance(T[:3, :3], truth(200 / 15 + 0.05)[:3, :3]) < 1e-4
    np.testing.assert_allclose(tw, np.concatenate([v, w]), atol=1e-4)


def test_target_filter_gates_outliers_and_restarts_on_a_real_jump(rng):
    f = TargetFilter(TargetFilterConfig(gate_m=0.03))
    T0 = random_pose(rng)
    for k in range(10):
        f.update(T0, k * 0.1)
    far = T0.copy()
    far[:3, 3] += [0.2, 0, 0]
    assert not f.update(far, 1.0)  # a single far measurement is an outlier
    assert f.update(T0, 1.1)  # the track continues where it was
    assert f.n_rejected == 1
    assert not f.update(far, 1.2)
    assert f.update(far, 1.3)  # two consistent far ones: the target did move; restart there
    np.testing.assert_allclose(f.predict(1.3 + f.config.blend_s)[0][:3, 3], far[:3, 3])  # after the blend
    with pytest.raises(InputError, match="alpha"):
        TargetFilterConfig(alpha=0.0)
    with pytest.raises(InputError, match="predict"):
        TargetFilter().predict(0.0)


def test_target_filter_follows_constant_acceleration(rng):
    """alpha-beta-gamma: a constantly accelerating target is predicted without steady lag."""
    f = TargetFilter(TargetFilterConfig(blend_s=0.0, max_speed_m_s=10.0))
    a = np.array([0.2, -0.1, 0.05])
    T0 = random_pose(rng)
    truth = lambda t: lie.make_transform(T0[:3, :3], T0[:3, 3] + 0.5 * a * t * t)  # noqa: E731
    for k in range(300):
        f.update(truth(k / 15), k / 15)
    t = 299 / 15 + 0.05
    T, tw = f.predict(t)
    np.testing.assert_allclose(T[:3, 3], truth(t)[:3, 3], atol=1e-6)
    np.testing.assert_allclose(tw[:3], a * t, atol=1e-5)
    f0 = TargetFilter(TargetFilterConfig(gamma=0.0, blend_s=0.0, max_speed_m_s=10.0))
    for k in range(300):
        f0.update(truth(k / 15), k / 15)
    assert np.linalg.norm(f0.predict(t)[0][:3, 3] - truth(t)[:3, 3]) > 1e-3  # the alpha-beta filter lags


def test_target_filter_blend_makes_the_prediction_continuous(rng):
    f = TargetFilter(TargetFilterConfig(blend_s=0.1, gamma=0.0))
    T0 = random_pose(rng)
    f.update(T0, 0.0)
    T1 = T0.copy()
    T1[:3, 3] += [0.01, 0.0, 0.0]
    before = f.predict(0.2)[0]
    assert f.update(T1, 0.1, t_now=0.2)
    np.testing.assert_allclose(f.predict(0.2)[0], before, atol=1e-12)  # no jump when applied
    mid = f.predict(0.25)[0][:3, 3]
    after = f.predict(0.3 + 1e-9)[0][:3, 3]
    assert before[0, 3] < mid[0] < after[0]
    # oracles through the public API: a filter without blending (applies the update at once)
    # and one that never saw T1; after blend_s the blended filter is the unblended one, and
    # half-way (smoothstep(½) = ½) it is the midpoint of the two predictions
    sharp = TargetFilter(TargetFilterConfig(blend_s=0.0, gamma=0.0))
    old = TargetFilter(TargetFilterConfig(blend_s=0.0, gamma=0.0))
    sharp.update(T0, 0.0)
    old.update(T0, 0.0)
    assert sharp.update(T1, 0.1, t_now=0.2)
    for t in (0.3 + 1e-9, 0.35, 0.5):
        np.testing.assert_allclose(f.predict(t)[0], sharp.predict(t)[0], atol=1e-12)
        np.testing.assert_allclose(f.predict(t)[1], sharp.predict(t)[1], atol=1e-12)
    np.testing.assert_allclose(mid, 0.5 * (old.predict(0.25)[0][:3, 3] + sharp.predict(0.25)[0][:3, 3]), atol=1e-12)


def test_poly_window_follows_a_constant_acceleration_exactly_and_averages_noise(rng):
    """``poly_window`` = N: a quadratic through the last N measurements. A constant-acceleration
    target (irregular capture times, as with dropped frames) is predicted exactly — position,
    velocity and the acceleration extrapolated — and on noisy measurements of a still target the
    position scatter is below the raw noise (averaged over the window)."""
    from labarm.control import TRACKING_FILTER

    assert TRACKING_FILTER.poly_window == 4
    a = np.array([0.4, -0.2, 0.1])
    v0 = np.array([0.05, 0.02, 0.0])
    T0 = random_pose(rng)
    truth = lambda t: lie.make_transform(T0[:3, :3], T0[:3, 3] + v0 * t + 0.5 * a * t * t)  # noqa: E731
    f = TargetFilter(TargetFilterConfig(poly_window=4, blend_s=0.0, accel_horizon_s=1.0, max_accel_m_s2=5.0, max_speed_m_s=2.0))
    ts = np.cumsum(rng.choice([1 / 15, 2 / 15], size=12))
    for t in ts:
        assert f.update(truth(t), t)
    t_q = ts[-1] + 0.12
    T, tw = f.predict(t_q, horizon_s=1.0)
    np.testing.assert_allclose(T[:3, 3], truth(t_q)[:3, 3], atol=1e-9)
    np.testing.assert_allclose(tw[:3], v0 + a * t_q, atol=1e-8)
    # noise: σ = 1 mm on a still target; the filtered position scatters less than the raw one
    g = TargetFilter(TargetFilterConfig(poly_window=4, blend_s=0.0))
    P = []
    for k in range(300):
        Tm = T0.copy()
        Tm[:3, 3] += rng.normal(0.0, 0.001, 3)
        g.update(Tm, k / 15)
        if k > 10:
            P.append(g.predict(k / 15)[0][:3, 3])
    scatter = float(np.sqrt(np.mean(np.sum((np.array(P) - T0[:3, 3]) ** 2, axis=1)) / 3))
    assert 0.2e-3 < scatter < 1.0e-3, scatter
    with pytest.raises(InputError, match="poly_window"):
        TargetFilterConfig(poly_window=2)


def test_tracking_preset_of_the_servo():
    from labarm.control import ServoConfig

    c = ServoConfig.for_tracking()
    assert c.lift_accel_cap and c.reference_hz == 0.0 and c.smoothing_s == 0.1
    assert ServoConfig.for_tracking(kp_lin_1_s=2.0).kp_lin_1_s == 2.0 and not ServoConfig().lift_accel_cap


def test_acceleration_of_a_constant_acceleration_target(rng):
    """``acceleration``: the quadratic's acceleration while within ``accel_horizon_s`` of the last
    measurement (exact for a constant-acceleration target), zero beyond it, blended like
    ``predict`` after a correction; an error before the first measurement."""
    a = np.array([0.4, -0.2, 0.1])
    T0 = random_pose(rng)
    truth = lambda t: lie.make_transform(T0[:3, :3], T0[:3, 3] + 0.5 * a * t * t)  # noqa: E731
    f = TargetFilter(TargetFilterConfig(poly_window=4, blend_s=0.0, max_accel_m_s2=5.0, max_speed_m_s=2.0))
    with pytest.raises(InputError, match="acceleration"):
        f.acceleration(0.0)
    for k in range(8):
        f.update(truth(k / 15), k / 15)
    np.testing.assert_allclose(f.acceleration(7 / 15 + 0.1), a, atol=1e-9)
    np.testing.assert_array_equal(f.acceleration(7 / 15 + f.config.accel_horizon_s + 0.01), np.zeros(3))
    g = TargetFilter(TargetFilterConfig(poly_window=3, max_accel_m_s2=5.0, max_speed_m_s=2.0))
    for k in range(3):
        g.update(truth(k / 15), k / 15)
    a0 = g.acceleration(2 / 15 + g.config.blend_s)  # the previous blend is over
    g.update(lie.make_transform(T0[:3, :3], truth(3 / 15)[:3, 3] + [0.001, 0, 0]), 3 / 15)  # a correction: blended in
    a_mid, a_end = g.acceleration(3 / 15 + 0.5 * g.config.blend_s), g.acceleration(3 / 15 + g.config.blend_s)
    np.testing.assert_allclose(a_mid, 0.5 * (a0 + a_end), atol=1e-9)
    assert np.linalg.norm(a_end - a0) > 0.1
