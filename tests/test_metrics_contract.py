"""labarm.metrics: the JSON contracts (keys, units, values on inputs small enough to compute by
hand), argument errors naming the argument, minimum sample counts, and time axes that do not
start at 0 — written for the mutation run of labarm.metrics (docs/testing.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labarm import lie, metrics
from labarm.errors import InputError

T6 = np.array([1.0, 1.5, 2.0, 2.5, 3.0, 3.5])  # starts at 1 s: a duration is t[-1] − t[0]


def _cubic(t, c=(0.2, -0.1)):
    """q_j(t) = c_j (t − 1)³: q̇ = 3c(t − 1)², q̈ = 6c(t − 1), q⃛ = 6c, q⁗ = 0 (the stencils
    are exact for degree ≤ 6)."""
    s = (t - 1.0)[:, None]
    c = np.asarray(c)
    return c * s**3, 3 * c * s**2, 6 * c * s, np.broadcast_to(6 * c, (len(t), len(c))), np.zeros((len(t), len(c)))


def test_motion_report_contract_and_values():
    q, qd, qdd, j, _ = _cubic(T6)
    rep = metrics.motion_report(T6, q, qd=qd, qdd=qdd)
    assert set(rep) == {"samples", "joints", "duration_s", "dt_s", "units", "definition", "vc", "ap", "jerk", "snap",
                        "paper_deg", "max", "rms", "smoothness"}
    assert (rep["samples"], rep["joints"]) == (6, 2)
    assert rep["duration_s"] == 2.5
    assert rep["dt_s"] == {"min": 0.5, "mean": 0.5, "max": 0.5}
    assert rep["units"] == {"vc": "rad/s", "ap": "rad/s^2", "jerk": "rad/s^3", "snap": "rad/s^4",
                            "paper_deg": "deg/s, deg/s^2, deg/s^3, deg/s^4", "smoothness": "dimensionless",
                            "max": "rad/s .. rad/s^4", "rms": "rad/s .. rad/s^4"}
    assert rep["definition"].startswith("vc/ap/jerk/snap: max |x[k+1] - x[k]|")
    np.testing.assert_allclose(rep["vc"], np.abs(np.diff(qd, axis=0)).max(0), rtol=1e-12)
    np.testing.assert_allclose(rep["ap"], np.abs(np.diff(qdd, axis=0)).max(0), rtol=1e-12)
    np.testing.assert_allclose(rep["jerk"], 0.0, atol=1e-9)  # constant jerk: successive differences 0
    np.testing.assert_allclose(rep["paper_deg"]["vc"], np.degrees(rep["vc"]), rtol=1e-12)
    assert set(rep["paper_deg"]) == {"vc", "ap", "jerk", "snap"}
    assert set(rep["max"]) == set(rep["rms"]) == {"velocity", "acceleration", "jerk", "snap"}
    np.testing.assert_allclose(rep["max"]["velocity"], np.abs(qd).max(0), rtol=1e-12)
    np.testing.assert_allclose(rep["max"]["jerk"], np.abs(j[0]), rtol=1e-9)
    np.testing.assert_allclose(rep["rms"]["jerk"], np.abs(j[0]), rtol=1e-9)  # constant: rms = |value|
    np.testing.assert_allclose(rep["max"]["snap"], 0.0, atol=1e-8)
    # rms of q̈ = 6c(t − 1), time-weighted trapezoid over [1, 3.5]
    rms_acc = np.sqrt(np.trapezoid(qdd**2, T6, axis=0) / 2.5)
    np.testing.assert_allclose(rep["rms"]["acceleration"], rms_acc, rtol=1e-12)
    # S_func per joint: 1/√(½ ∫ (6c)² dt · T⁵ / l²) with l = |c| T³ (monotone)
    dj = 0.5 * 36 * 0.2**2 * 2.5 * 2.5**5 / (0.2 * 2.5**3) ** 2
    np.testing.assert_allclose(rep["smoothness"], [1 / math.sqrt(dj)] * 2, rtol=1e-9)
    # the same with the derivatives estimated from q alone (exact for a cubic)
    est = metrics.motion_report(T6, q, p_tool=np.column_stack([q[:, 0], q[:, 1], q[:, 0]]))
    for k in ("vc", "ap"):
        np.testing.assert_allclose(est[k], rep[k], rtol=1e-9, atol=1e-12)
    assert est["smoothness_cartesian"] > 0


def test_time_offset_changes_nothing():
    """Every figure depends on durations and spacings, not on where t starts."""
    t = np.linspace(0.0, 2.0, 41)
    q = np.column_stack([np.sin(2 * t), 0.3 * t**3, np.cos(t)])
    a, b = metrics.motion_report(t, q), metrics.motion_report(t + 7.25, q)
    assert a["duration_s"] == pytest.approx(b["duration_s"], abs=1e-12) == 2.0
    for k in ("vc", "ap", "jerk", "snap", "smoothness"):
        np.testing.assert_allclose(a[k], b[k], rtol=1e-6, atol=1e-7, err_msg=k)  # rounding of the 4th difference: ~1e-8
    for k in ("velocity", "acceleration", "jerk", "snap"):
        np.testing.assert_allclose(a["rms"][k], b["rms"][k], rtol=1e-6, atol=1e-7, err_msg=k)  # rounding of the 4th difference: ~1e-8
    x = q[:, :2]
    assert metrics.dimensionless_jerk(t + 7.25, x) == pytest.approx(metrics.dimensionless_jerk(t, x), rel=1e-6)


def test_dimensionless_jerk_of_the_minimum_jerk_motion():
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ over 2 s from t = 3 s: ½∫s⃛² dt·T⁵/l² = 360 (S_func = 1/√360);
    jerk passed or estimated; a path that does not move gives inf; a 2-column jerk for a
    1-column x is refused naming both column counts."""
    t = np.linspace(3.0, 5.0, 2001)
    tau = (t - 3.0) / 2.0
    x = 0.4 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    jerk = 0.4 * (60 - 360 * tau + 360 * tau**2) / 2.0**3
    assert metrics.dimensionless_jerk(t, x, jerk=jerk) == pytest.approx(360.0, rel=1e-5)
    assert metrics.dimensionless_jerk(t, x) == pytest.approx(360.0, rel=1e-5)
    assert metrics.smoothness(t, x) == pytest.approx(1 / math.sqrt(360), rel=1e-5)
    np.testing.assert_allclose(metrics.joint_smoothness(t, np.column_stack([x, 2 * x])), [1 / math.sqrt(360)] * 2, rtol=1e-5)
    np.testing.assert_allclose(metrics.joint_smoothness(t, x[:, None], jerk=jerk[:, None]), [1 / math.sqrt(360)], rtol=1e-5)
    assert metrics.dimensionless_jerk(t, np.zeros_like(x)) == math.inf
    with pytest.raises(InputError, match=r"^jerk: expected 1 columns like x, got 2$"):
        metrics.dimensionless_jerk(t, x, jerk=np.zeros((len(t), 2)))
    with pytest.raises(InputError, match=r"^jerk: expected shape \(2001, 1\) like q, got \(2001, 2\)$"):
        metrics.joint_smoothness(t, x, jerk=np.zeros((len(t), 2)))


def test_derivatives_orders_and_supplied_derivatives():
    q, qd, qdd, j, s = _cubic(T6)
    for order in range(5):
        d = metrics.derivatives(T6, q, order)
        assert len(d) == order + 1
        np.testing.assert_array_equal(d[0], q)
        for got, want in zip(d[1:], (qd, qdd, j, s)):
            np.testing.assert_allclose(got, want, atol=1e-9)
    d = metrics.derivatives(T6, q, 1, qd=qd, qdd=qdd)  # qdd is not needed for order 1
    assert len(d) == 2 and d[1] is not None
    d = metrics.derivatives(T6, q, 3, qd=qd, qdd=2 * qdd)  # supplied qdd is used as given
    np.testing.assert_array_equal(d[2], 2 * qdd)
    np.testing.assert_allclose(d[3], 2 * j, atol=1e-9)  # and differentiated further
    d = metrics.derivatives(T6, q, 2, qd=3 * qd)
    np.testing.assert_allclose(d[2], 3 * qdd, atol=1e-9)
    for bad in (-1, True, 1.0, "2"):
        with pytest.raises(InputError, match=r"^order: expected an integer ≥ 0, got "):
            metrics.derivatives(T6, q, bad)
    with pytest.raises(InputError, match=r"^qdd: pass qd with qdd \(the velocity cannot be recovered from the acceleration alone\)$"):
        metrics.derivatives(T6, q, 2, qdd=qdd)
    with pytest.raises(InputError, match=r"^qd: expected shape \(6,\) or \(6, n\) to match t"):
        metrics.derivatives(T6, q, 2, qd=np.zeros((5, 2)))
    with pytest.raises(InputError, match=r"^qdd: expected shape \(6,\) or \(6, n\) to match t"):
        metrics.derivatives(T6, q, 2, qd=qd, qdd=np.zeros((5, 2)))
    with pytest.raises(InputError, match=r"^qd/qdd: expected shape \(6, 2\) like q, got \(6, 3\)$"):
        metrics.derivatives(T6, q, 2, qd=np.zeros((6, 3)))
    # joint_motion_metrics uses supplied derivatives too
    m = metrics.joint_motion_metrics(T6, q, qd=2 * qd, qdd=2 * qdd)
    np.testing.assert_allclose(m["max_velocity"], 2 * np.abs(qd).max(0), rtol=1e-12)
    np.testing.assert_allclose(m["max_jerk"], 2 * np.abs(j[0]), rtol=1e-9)


def test_centred_stencils_are_more_accurate_than_one_sided():
    """Inside the grid the 7-point stencil is centred: the velocity of sin t at Δt = 0.2 s is
    off by at most 4.53e-7 inside (measured; a stencil shifted by one sample: 6.04e-7) and
    4.8e-6–7.8e-6 at the two ends (one-sided). Tolerance 5.2e-7 inside (+15 %)."""
    t = np.arange(0.0, 6.0, 0.2)
    err = np.abs(metrics.derivatives(t, np.sin(t), 1)[1][:, 0] - np.cos(t))
    assert err[3:-3].max() < 5.2e-7
    assert err[[0, -1]].min() > 10 * err[3:-3].max()


@pytest.mark.parametrize("call, message", [
    (lambda: metrics.derivatives([0, 1, 1, 2, 3, 4], np.zeros(6)), r"^t: must be strictly increasing; t\[2\] = 1.0 ≤ t\[1\] = 1.0$"),
    (lambda: metrics.derivatives([0, 1, 2, 3, 2.5, 4], np.zeros(6)), r"^t: must be strictly increasing; t\[4\] = 2.5 ≤ t\[3\] = 3.0$"),
    (lambda: metrics.derivatives([0, 1, 2, 3], np.zeros(4)), r"^t: expected at least 5 samples, got 4$"),
    (lambda: metrics.derivatives(np.zeros((5, 1)), np.zeros(5)), r"^t: expected shape \(M,\), got \(5, 1\)$"),
    (lambda: metrics.derivatives([0, 1, 2, np.nan, 4], np.zeros(5)), r"^t: contains 1 NaN"),
    (lambda: metrics.derivatives("abc", np.zeros(5)), r"^t: expected a numeric array"),
    (lambda: metrics.derivatives(np.arange(5.0), [0, 1, np.nan, 3, 4]), r"^q: contains 1 NaN"),
    (lambda: metrics.derivatives(np.arange(5.0), "abc"), r"^q: expected a numeric array"),
    (lambda: metrics.derivatives(np.arange(5.0), np.zeros(6)), r"^q: expected shape \(5,\) or \(5, n\) to match t, got \(6, 1\)$"),
    (lambda: metrics.derivatives(np.arange(5.0), np.zeros(5), 2, qd=[0, 1, np.nan, 3, 4]), r"^qd: contains 1 NaN"),
    (lambda: metrics.successive_max_difference([1.0]), r"^x: expected shape \(M, n\) with M ≥ 2, got \(1, 1\)$"),
    (lambda: metrics.successive_max_difference([1.0, np.nan]), r"^x: contains 1 NaN"),
    (lambda: metrics.successive_max_difference("ab"), r"^x: expected a numeric array"),
    (lambda: metrics.successive_max_difference(np.zeros((2, 2, 2))), r"^x: expected shape \(M, n\) with M ≥ 2, got \(2, 2, 2\)$"),
    (lambda: metrics.path_length([1.0]), r"^x: expected shape \(M, d\) with M ≥ 2, got \(1, 1\)$"),
    (lambda: metrics.path_length([1.0, np.inf]), r"^x: contains 1 NaN"),
    (lambda: metrics.path_length("ab"), r"^x: expected a numeric array"),
    (lambda: metrics.dimensionless_jerk(np.arange(5.0), np.zeros(4)), r"^x: expected shape \(5,\) or \(5, n\)"),
    (lambda: metrics.dimensionless_jerk(np.arange(5.0), np.zeros(5), jerk=np.zeros(4)), r"^jerk: expected shape \(5,\)"),
    (lambda: metrics.joint_smoothness(np.arange(5.0), np.zeros(5), jerk=np.zeros(4)), r"^jerk: expected shape \(5,\)"),
    (lambda: metrics.motion_report(np.arange(5.0), np.zeros((5, 2)), p_tool=np.zeros((4, 3))), r"^p_tool: expected shape \(5,\)"),
    (lambda: metrics.command_limits([0, 1, 2], np.zeros((3, 1)), [-1], [1], [1], [1], [1]), r"^t, q: expected shapes \(M,\) and \(M, n\) with M ≥ 4, got \(3,\) and \(3, 1\)$"),
    (lambda: metrics.command_limits([0, 1, 2, 3], np.zeros((4,)), [-1], [1], [1], [1], [1]), r"^t, q: expected shapes"),
    (lambda: metrics.command_limits([0, 1, 2, 3], np.zeros((5, 1)), [-1], [1], [1], [1], [1]), r"^t, q: expected shapes"),
    (lambda: metrics.command_limits(np.zeros((4, 1)), np.zeros((4, 1)), [-1], [1], [1], [1], [1]), r"^t, q: expected shapes"),
    (lambda: metrics.command_limits([0, 1, 2, np.nan], np.zeros((4, 1)), [-1], [1], [1], [1], [1]), r"^t: contains 1 NaN"),
    (lambda: metrics.command_limits("abcd", np.zeros((4, 1)), [-1], [1], [1], [1], [1]), r"^t: expected a numeric array"),
    (lambda: metrics.command_limits([0, 1, 2, 3], np.full((4, 1), np.nan), [-1], [1], [1], [1], [1]), r"^q: contains 4 NaN"),
    (lambda: metrics.command_limits([0, 1, 2, 3], "abcd", [-1], [1], [1], [1], [1]), r"^q: expected a numeric array"),
    (lambda: metrics.command_limits([0, 1, 2, 3], np.zeros((4, 1)), [np.nan], [1], [1], [1], [1]), r"^q_lower: contains 1 NaN"),
    (lambda: metrics.command_limits([0, 1, 2, 3], np.zeros((4, 1)), [-1], "a", [1], [1], [1]), r"^q_upper: expected a numeric array"),
    (lambda: metrics.command_limits([0, 1, 2, 3], np.zeros((4, 1)), [-1], [1], [1, 2], [1], [1]), r"^qd_max: expected shape \(1,\) like q's columns, got \(2,\)$"),
])
def test_argument_errors(call, message):
    with pytest.raises(InputError, match=message):
        call()


def test_minimum_sample_counts_are_accepted():
    assert len(metrics.derivatives(np.arange(5.0), np.zeros(5))) == 5
    np.testing.assert_array_equal(metrics.successive_max_difference([1.0, 3.0]), [2.0])
    assert metrics.path_length([[0.0, 0.0], [3.0, 4.0]]) == 5.0
    assert metrics.path_length([0.0, 1.0, -1.0]) == 3.0
    assert metrics.command_limits([0, 1, 2, 3], np.zeros((4, 1)), [-1], [1], [1], [1], [1])["ok"] is True
    assert metrics.motion_report(np.arange(5.0), np.zeros((5, 1)))["samples"] == 5


def test_command_limits_contract_with_asymmetric_limits():
    """Limits [−1, 3] (centre 1, half-range 2) on joint 1 and [−2, 0] on joint 2; a stream with
    known differences, values computed here from the definitions; t starts at 10 s."""
    t = np.array([10.0, 10.5, 11.0, 11.5, 12.0])
    q = np.array([[0.0, -1.0], [0.5, -1.0], [1.5, -1.0], [3.0, -1.2], [3.0, 0.0]])  # joint 1 touches its limit
    lo, hi = np.array([-1.0, -2.0]), np.array([3.0, 0.0])
    vmax, amax, jmax = np.array([4.0, 4.0]), np.array([4.0, 8.0]), np.array([20.0, 40.0])
    out = metrics.command_limits(t, q, lo, hi, vmax, amax, jmax)
    v = np.diff(q, axis=0) / 0.5
    a = np.diff(v, axis=0) / 0.5
    j = np.diff(a, axis=0) / 0.5
    assert out["samples"] == 5 and out["monotonic"] is True and out["non_increasing_steps"] == 0
    assert out["min_margin_to_position_limit_rad"] == 0.0
    assert out["position_limits_respected"] is True  # at a limit is within it
    assert out["max_position_fraction"] == pytest.approx(max(2.0 / 2.0, 1.0 / 1.0))
    assert out["max_velocity_fraction"] == pytest.approx(np.max(np.abs(v) / vmax))
    np.testing.assert_allclose(out["max_velocity_fraction_per_joint"], np.max(np.abs(v) / vmax, axis=0))
    np.testing.assert_allclose(out["max_acceleration_fraction_per_joint"], np.max(np.abs(a) / amax, axis=0))
    np.testing.assert_allclose(out["max_jerk_fraction_per_joint"], np.max(np.abs(j) / jmax, axis=0))
    r = np.abs(j) / jmax
    k, jj = np.unravel_index(np.argmax(r), r.shape)
    assert out["max_jerk_rad_s3"] == pytest.approx(np.abs(j).max())
    assert out["max_jerk_joint"] == jj + 1
    assert out["max_jerk_at_s"] == [10.75, 11.25][k]  # jerk samples sit at the midpoints of the acceleration ones
    assert out["velocity_limits_respected"] is True and out["acceleration_limits_respected"] is False
    assert out["jerk_limits_respected"] == bool(r.max() <= 1 + 1e-6)
    assert out["ok"] is False
    # exactly at 1 + rtol is respected
    out = metrics.command_limits(t, q, lo, hi, np.abs(v).max(0) / (1 + 1e-6), np.full(2, 1e3), np.full(2, 1e6))
    assert out["velocity_limits_respected"] is True and out["ok"] is True
    # a position 1e-9 past a limit and a repeated timestamp are reported
    q2 = q.copy()
    q2[2, 1] = 1e-9
    t2 = t.copy()
    t2[3] = t2[2]
    out = metrics.command_limits(t2, q2, lo, hi, np.full(2, 1e3), np.full(2, 1e4), np.full(2, 1e6))
    assert out["position_limits_respected"] is False and out["min_margin_to_position_limit_rad"] == pytest.approx(-1e-9)
    assert out["monotonic"] is False and out["non_increasing_steps"] == 1 and out["ok"] is False
    # the repeated sample is dropped from the differences (the first of the two is kept)
    keep = [0, 1, 2, 4]
    v2 = np.diff(q2[keep], axis=0) / np.diff(t2[keep])[:, None]
    np.testing.assert_allclose(out["max_velocity_fraction_per_joint"], np.abs(v2).max(0) / 1e3)


def test_pose_error_report_contract():
    T_d = np.stack([lie.make_transform(lie.rot_z(0.1 * k), [0.1 * k, 0.0, 0.5]) for k in range(3)])
    dp = np.array([[0.001, -0.002, 0.0], [0.0, 0.003, 0.004], [-0.002, 0.0, 0.0]])
    dyaw = np.array([0.01, -0.02, 0.0])
    T_a = T_d.copy()
    T_a[:, :3, 3] += dp
    T_a[:, :3, :3] = np.stack([lie.rot_z(dyaw[k]) @ T_d[k, :3, :3] for k in range(3)])
    rep = metrics.pose_error_report(T_a, T_d)
    assert set(rep) == {"samples", "axes", "units", "max_error", "rmse", "mean_error", "table5_mm_deg", "position_rmse_m",
                        "position_max_error_m", "position_mean_error_m", "orientation_rmse_rad", "rotation_angle_rmse_rad",
                        "rotation_angle_max_rad"}
    assert rep["samples"] == 3
    assert rep["axes"] == ["x", "y", "z", "roll", "pitch", "yaw"] and rep["units"] == ["m", "m", "m", "rad", "rad", "rad"]
    e = np.column_stack([dp, np.zeros((3, 2)), dyaw])
    np.testing.assert_allclose(rep["max_error"], np.abs(e).max(0), atol=1e-12)
    np.testing.assert_allclose(rep["rmse"], np.sqrt((e**2).mean(0)), atol=1e-12)
    np.testing.assert_allclose(rep["mean_error"], e.mean(0), atol=1e-12)
    t5 = rep["table5_mm_deg"]
    assert set(t5) == {"units", "max_error", "rmse"} and t5["units"] == ["mm", "mm", "mm", "deg", "deg", "deg"]
    np.testing.assert_allclose(t5["max_error"][:3], 1e3 * np.abs(dp).max(0), atol=1e-9)
    np.testing.assert_allclose(t5["rmse"][5], np.degrees(np.sqrt((dyaw**2).mean())), atol=1e-9)
    d = np.linalg.norm(dp, axis=1)
    assert rep["position_rmse_m"] == pytest.approx(np.sqrt((d**2).mean()), abs=1e-12)
    assert rep["position_max_error_m"] == pytest.approx(0.005, abs=1e-12)
    assert rep["position_mean_error_m"] == pytest.approx(d.mean(), abs=1e-12)
    assert rep["orientation_rmse_rad"] == pytest.approx(np.sqrt((dyaw**2).mean() / 3), abs=1e-12)
    assert rep["rotation_angle_rmse_rad"] == pytest.approx(np.sqrt((dyaw**2).mean()), abs=1e-12)
    assert rep["rotation_angle_max_rad"] == pytest.approx(0.02, abs=1e-12)
    one = metrics.pose_error_report(T_a[0], T_d[0])  # a single pose, desired (4, 4) broadcast
    assert one["samples"] == 1 and one["position_max_error_m"] == pytest.approx(np.linalg.norm(dp[0]))
    assert metrics.pose_error_report(T_a, T_d[0])["samples"] == 3
    with pytest.raises(InputError, match=r"^T_desired: expected shape \(4, 4\) or \(3, 4, 4\) to match T_actual"):
        metrics.pose_error_report(T_a, T_d[:2])
    with pytest.raises(InputError, match=r"^T_actual: expected at least one pose"):
        metrics.pose_error_report(np.zeros((0, 4, 4)), np.eye(4))
    with pytest.raises(InputError, match="^T_actual: "):
        metrics.pose_error_report(np.ones((4, 4)), np.eye(4))
    with pytest.raises(InputError, match="^T_desired: "):
        metrics.pose_error_report(np.eye(4), np.ones((4, 4)))


def test_errors_of_positions_and_orientation_rmse():
    with pytest.raises(InputError, match=r"^p_actual: expected shape \(N, 3\) with N ≥ 1, got \(0, 3\)$"):
        metrics.position_rmse(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(InputError, match=r"^p_actual: expected shape \(N, 3\) with N ≥ 1, got \(2, 2\)$"):
        metrics.position_rmse(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"^p_desired: expected shape \(2, 3\) like p_actual, got \(1, 3\)$"):
        metrics.position_rmse(np.zeros((2, 3)), np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"^p_actual: contains"):
        metrics.position_rmse(np.full((1, 3), np.nan), np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"^p_desired: contains"):
        metrics.position_rmse(np.zeros((1, 3)), np.full((1, 3), np.nan))
    assert metrics.position_rmse([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]], np.zeros((2, 3))) == pytest.approx(math.sqrt(12.5))
    assert metrics.orientation_rmse(0.3, 0.0, 0.4) == pytest.approx(math.sqrt(0.25 / 3))
    with pytest.raises(InputError, match=r"^rmse: RMSE values are ≥ 0, got \[0.1, -0.2, 0.0\]$"):
        metrics.orientation_rmse(0.1, -0.2, 0.0)
    with pytest.raises(InputError, match=r"^rmse: contains"):
        metrics.orientation_rmse(0.1, np.nan, 0.0)
    np.testing.assert_allclose(metrics.wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.5, -0.5 - 2 * np.pi, 2 * np.pi]),
                               [np.pi, np.pi, np.pi, 0.5, -0.5, 0.0], atol=1e-12)


def test_vision_metric_contracts():
    assert metrics.detection_counts([1, 1, 0, 0, 1], [1, 0, 1, 0, 1], [1, 1, 1, 1, 0]) == {"tp": 1, "fp": 2, "fn": 2, "tn": 1,
                                                                                         "frames": 5}
    assert metrics.detection_counts([True, False], [True, True]) == {"tp": 1, "fp": 1, "fn": 0, "tn": 0, "frames": 2}
    assert metrics.precision_recall(3, 1, 2) == (0.75, 0.6)
    p, r = metrics.precision_recall(0, 0, 0)
    assert math.isnan(p) and math.isnan(r)
    for bad, name in (((-1, 0, 0), "tp"), ((1, True, 0), "fp"), ((1, 0, 1.0), "fn")):
        with pytest.raises(InputError, match=f"^{name}: expected a count ≥ 0, got "):
            metrics.precision_recall(*bad)
    for args, message in ((([1, 0], [1]), r"^detected: expected shape \(2,\), got \(1,\)$"),
                          (([1, 2], [1, 0]), r"^present: expected booleans \(F,\), got dtype int"),
                          (([[1], [0, 1]], [1, 0]), r"^present: expected booleans \(F,\), got list that is not an array"),
                          (([1.0, 0.0], [1, 0]), r"^present: expected booleans \(F,\), got dtype float64$"),
                          ((np.ones((2, 2), bool), [1, 0]), r"^present: expected shape \(F,\), got \(2, 2\)$"),
                          (([1, 0], [1, 0], [1]), r"^correct: expected shape \(2,\), got \(1,\)$")):
        with pytest.raises(InputError, match=message):
            metrics.detection_counts(*args)
    lat = metrics.latency_report([0.1, 0.2, 0.3, 0.4])
    assert lat == {"frames": 4, "mean_s": pytest.approx(0.25), "median_s": pytest.approx(0.25),
                   "p95_s": pytest.approx(0.385), "max_s": 0.4, "fps": pytest.approx(4.0)}
    for bad, message in (([], r"^latency_s: expected \(F,\) positive times with F ≥ 1, got shape \(0,\)$"),
                         ([0.1, 0.0], r"^latency_s: expected \(F,\) positive times"),
                         ([[0.1]], r"^latency_s: expected \(F,\) positive times with F ≥ 1, got shape \(1, 1\)$"),
                         ([0.1, np.nan], r"^latency_s: contains"), ("ab", r"^latency_s: expected a numeric array")):
        with pytest.raises(InputError, match=message):
            metrics.latency_report(bad)


def test_tracking_accuracy_contract():
    e = np.array([0.001, 0.02, np.nan, 0.005, 0.01])
    assert metrics.tracking_accuracy(e) == pytest.approx(3 / 5)  # ≤ 1 cm, NaN = not detected
    assert metrics.tracking_accuracy(e, position_tol_m=0.0099) == pytest.approx(2 / 5)
    assert metrics.tracking_accuracy(e, considered=[1, 1, 1, 0, 0]) == pytest.approx(1 / 3)
    assert metrics.tracking_accuracy(e, detected=[1, 1, 0, 0, 1]) == pytest.approx(2 / 5)
    ang = np.array([0.01, 0.0, np.nan, 0.2, 0.05])
    assert metrics.tracking_accuracy(e, angle_error_rad=ang, angle_tol_rad=0.05) == pytest.approx(2 / 5)
    assert metrics.tracking_accuracy(e, angle_error_rad=ang, angle_tol_rad=0.3) == pytest.approx(3 / 5)
    for kw, message in ((dict(position_error_m=[]), r"^position_error_m: expected shape \(F,\) with F ≥ 1, got \(0,\)$"),
                        (dict(position_error_m=[[0.1]]), r"^position_error_m: expected shape \(F,\) with F ≥ 1, got \(1, 1\)$"),
                        (dict(position_error_m=[0.1, -0.1]), r"^position_error_m: detected frames need finite errors ≥ 0"),
                        (dict(position_error_m=[0.1, np.inf]), r"^position_error_m: detected frames need finite errors ≥ 0"),
                        (dict(position_error_m=[0.1, np.nan], detected=[1, 1]), r"^position_error_m: detected frames need"),
                        (dict(position_error_m=[0.1], position_tol_m=0.0), r"^position_tol_m: expected a positive number, got 0.0$"),
                        (dict(position_error_m=[0.1], position_tol_m=math.nan), r"^position_tol_m: expected a positive number"),
                        (dict(position_error_m=[0.1], angle_error_rad=[0.1]), r"^angle_tol_rad: expected a positive number with angle_error_rad, got None$"),
                        (dict(position_error_m=[0.1], angle_error_rad=[0.1], angle_tol_rad=0.0), r"^angle_tol_rad: expected a positive number"),
                        (dict(position_error_m=[0.1], angle_error_rad=[0.1, 0.2], angle_tol_rad=0.1), r"^angle_error_rad: expected shape \(1,\), got \(2,\)$"),
                        (dict(position_error_m=[0.1], considered=[0]), r"^considered: no frame is considered; at least one must be True$"),
                        (dict(position_error_m=[0.1], considered=[1, 0]), r"^considered: expected shape \(1,\), got \(2,\)$"),
                        (dict(position_error_m=[0.1], detected=[2]), r"^detected: expected booleans")):
        with pytest.raises(InputError, match=message):
            metrics.tracking_accuracy(**kw)


def test_supplied_derivatives_reach_every_figure():
    """qd/qdd given to motion_report and joint_motion_metrics are used as given (here 2× the
    true acceleration: every acceleration-derived figure doubles, and the jerk is its derivative),
    and a jerk given to joint_smoothness is used (2× the jerk: S_func halves)."""
    q, qd, qdd, j, _ = _cubic(T6)
    rep = metrics.motion_report(T6, q, qd=qd, qdd=2 * qdd)
    np.testing.assert_allclose(rep["max"]["acceleration"], 2 * np.abs(qdd).max(0), rtol=1e-12)
    np.testing.assert_allclose(rep["max"]["jerk"], 2 * np.abs(j[0]), rtol=1e-9)
    dj = 0.5 * 36 * 0.2**2 * 2.5 * 2.5**5 / (0.2 * 2.5**3) ** 2
    np.testing.assert_allclose(rep["smoothness"], [0.5 / math.sqrt(dj)] * 2, rtol=1e-9)  # from the supplied qdd's jerk
    m = metrics.joint_motion_metrics(T6, q, qd=qd, qdd=2 * qdd)
    np.testing.assert_allclose(m["max_acceleration"], 2 * np.abs(qdd).max(0), rtol=1e-12)
    np.testing.assert_allclose(metrics.joint_smoothness(T6, q, jerk=2 * j), [0.5 / math.sqrt(dj)] * 2, rtol=1e-9)


def test_command_limits_edge_streams():
    lim = ([-5.0], [5.0], [1.0], [1e3], [1e6])
    # the first step is the fastest: the first sample takes part in the differences
    out = metrics.command_limits([0.0, 1.0, 2.0, 3.0], [[0.0], [2.0], [2.5], [2.6]], *lim)
    assert out["max_velocity_fraction"] == pytest.approx(2.0) and out["velocity_limits_respected"] is False
    # four samples are enough for a jerk
    out = metrics.command_limits([0.0, 1.0, 2.0, 3.0], [[0.0], [0.1], [0.3], [0.6]], *lim)
    assert out["max_jerk_fraction"] == pytest.approx(0.0, abs=1e-12) and out["jerk_limits_respected"] is True
    assert out["max_acceleration_fraction"] == pytest.approx(0.1 / 1e3)
    # every timestamp repeated: reported, no derivative at all, not ok
    out = metrics.command_limits([1.0, 1.0, 1.0, 1.0], [[0.0], [0.1], [0.2], [0.3]], *lim)
    assert isinstance(out, dict) and out["monotonic"] is False and out["non_increasing_steps"] == 3 and out["ok"] is False
    assert "max_velocity_fraction" not in out


def test_more_argument_messages_and_boundaries():
    with pytest.raises(InputError, match=r"^a: expected a numeric array"):
        metrics.wrap_angle("abc")
    with pytest.raises(InputError, match=r"^T_desired: expected shape \(4, 4\) or \(3, 4, 4\) to match T_actual, got \(2, 4, 4\)$"):
        metrics.pose_error_report(np.broadcast_to(np.eye(4), (3, 4, 4)), np.broadcast_to(np.eye(4), (2, 4, 4)))
    with pytest.raises(InputError, match=r"^p_actual: expected a numeric array"):
        metrics.position_rmse("abc", np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"^p_desired: expected a numeric array"):
        metrics.position_rmse(np.zeros((1, 3)), "abc")
    with pytest.raises(InputError, match=r"^rmse: expected a numeric array"):
        metrics.orientation_rmse("a", 0.0, 0.0)
    with pytest.raises(InputError, match=r"^position_error_m: expected a numeric array"):
        metrics.tracking_accuracy("abc")
    with pytest.raises(InputError, match=r"^angle_error_rad: expected a numeric array"):
        metrics.tracking_accuracy([0.1], angle_error_rad="a", angle_tol_rad=0.1)
    with pytest.raises(InputError, match=r"^position_error_m: detected frames need finite errors ≥ 0 \(NaN only where nothing was detected\)$"):
        metrics.tracking_accuracy([0.1, -1.0])
    with pytest.raises(InputError, match=r"^detected: expected shape \(1,\), got \(2,\)$"):
        metrics.tracking_accuracy([0.1], detected=[1, 0])
    assert metrics.tracking_accuracy([0.0, 0.02]) == 0.5  # an exact estimate is accurate
    # a detected frame without an angle error is not accurate
    assert metrics.tracking_accuracy([0.001, 0.001], angle_error_rad=[np.nan, 0.01], angle_tol_rad=0.1) == 0.5
    assert metrics.detection_counts([0, 0, 1], [0, 0, 0]) == {"tp": 0, "fp": 0, "fn": 1, "tn": 2, "frames": 3}
    assert metrics.precision_recall(1, 1, 0) == (0.5, 1.0)
    assert metrics.precision_recall(1, 0, 0) == (1.0, 1.0)
    assert metrics.precision_recall(1, 0, 1) == (1.0, 0.5)
    # Table 5 in degrees on every rotation axis (a pitch error of 0.01 rad = 0.573°)
    T_d = np.eye(4)
    T_a = lie.make_transform(lie.matrix_from_rpy([0.02, 0.01, 0.03]))
    t5 = metrics.pose_error_report(T_a, T_d)["table5_mm_deg"]
    np.testing.assert_allclose(t5["max_error"][3:], np.degrees([0.02, 0.01, 0.03]), rtol=1e-9)
    np.testing.assert_allclose(t5["rmse"][3:], np.degrees([0.02, 0.01, 0.03]), rtol=1e-9)
