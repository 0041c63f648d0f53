"""Metrics against hand-computed values on analytic signals (a minimum-jerk quintic, a
sinusoid, a ramp), known pose offsets, hypothesis properties, input checks, and the
paper's tables re-read from its LaTeX source."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labarm import lie
from labarm import metrics as M
from labarm.errors import InputError

# -- analytic signals ---------------------------------------------------------------------

T_S = 2.0
L1, L2 = 1.2, -0.5  # joint amplitudes, rad


def quintic(t, T=T_S):
    """Minimum-jerk rest-to-rest s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivatives in t."""
    u = t / T
    return (
        10 * u**3 - 15 * u**4 + 6 * u**5,
        (30 * u**2 - 60 * u**3 + 30 * u**4) / T,
        (60 * u - 180 * u**2 + 120 * u**3) / T**2,
        (60 - 360 * u + 360 * u**2) / T**3,
        (-360 + 720 * u) / T**4,
    )


@pytest.fixture(scope="module")
def quintic_traj():
    t = np.linspace(0.0, T_S, 201)  # dt = 10 ms
    s = quintic(t)
    amp = np.array([L1, L2])
    return t, [0.3 + s[0][:, None] * amp] + [d[:, None] * amp for d in s[1:]]


def test_derivatives_of_a_quintic_are_exact(quintic_traj):
    t, exact = quintic_traj
    d = M.derivatives(t, exact[0], 4)
    for k in range(1, 5):
        np.testing.assert_allclose(d[k], exact[k], atol=1e-6 * np.abs(exact[k]).max())


def test_derivatives_on_a_nonuniform_grid(rng):
    """Jittered timestamps (10 ms ± 40 %), like a logged control loop."""
    t = np.cumsum(np.r_[0.0, 0.01 * (1 + rng.uniform(-0.4, 0.4, 200))])
    s = quintic(t, T=t[-1])
    d = M.derivatives(t, L1 * s[0], 4)
    for k in range(1, 5):
        np.testing.assert_allclose(d[k][:, 0], L1 * s[k], atol=1e-6 * np.abs(L1 * s[k]).max())


def test_quintic_maxima_rms_and_smoothness(quintic_traj):
    t, ex = quintic_traj
    m = M.joint_motion_metrics(t, ex[0])
    amp = np.abs([L1, L2])
    np.testing.assert_allclose(m["max_velocity"], amp * 15 / (8 * T_S), rtol=1e-9)
    np.testing.assert_allclose(m["max_acceleration"], amp * 10 / math.sqrt(3) / T_S**2, rtol=1e-4)  # τ = (3 ± √3)/6 is off-grid
    np.testing.assert_allclose(m["max_jerk"], amp * 60 / T_S**3, rtol=1e-7)
    np.testing.assert_allclose(m["max_snap"], amp * 360 / T_S**4, rtol=1e-6)
    # ∫₀¹ (30τ²(1−τ)²)² dτ = 900·B(5,5) = 10/7 ;  ∫₀¹ (60 − 360τ + 360τ²)² dτ = 720
    np.testing.assert_allclose(m["rms_velocity"], amp / T_S * math.sqrt(10 / 7), rtol=1e-4)
    np.testing.assert_allclose(m["rms_jerk"], amp / T_S**3 * math.sqrt(720), rtol=1e-3)
    # S_func of a minimum-jerk motion: 1/√(½·720) whatever the amplitude and duration
    np.testing.assert_allclose(M.joint_smoothness(t, ex[0]), 1 / math.sqrt(360), rtol=2e-4)
    np.testing.assert_allclose(M.dimensionless_jerk(t, ex[0][:, 0]), 360, rtol=4e-4)


def test_quintic_paper_definitions_by_hand(quintic_traj):
    """VC/AP/jerk/snap = max |Δ| of successive samples of q̇, q̈, q⃛, q⁗ (dt = 10 ms)."""
    t, ex = quintic_traj
    dt = t[1] - t[0]
    m = M.joint_motion_metrics(t, ex[0])
    amp = np.abs([L1, L2])
    # snap is linear in t: every step changes it by 720 L dt / T⁵
    np.testing.assert_allclose(m["snap"], amp * 720 / T_S**5 * dt, rtol=1e-4)
    # jerk is a parabola, steepest at the ends: |j(dt) − j(0)| = L/T³ · 360 (u − u²), u = dt/T
    u = dt / T_S
    np.testing.assert_allclose(m["jerk"], amp / T_S**3 * 360 * (u - u * u), rtol=1e-5)
    # velocity and acceleration from the analytic samples
    np.testing.assert_allclose(m["vc"], np.abs(np.diff(ex[1], axis=0)).max(0), rtol=1e-6)
    np.testing.assert_allclose(m["ap"], np.abs(np.diff(ex[2], axis=0)).max(0), rtol=1e-5)
    # with the analytic velocity supplied, VC is exact
    m2 = M.joint_motion_metrics(t, ex[0], qd=ex[1])
    np.testing.assert_allclose(m2["vc"], np.abs(np.diff(ex[1], axis=0)).max(0), rtol=1e-14)


def test_paper_vc_scales_with_the_sample_period():
    """VC ≈ max|q̈|·Δt: the same motion at 4× the rate gives ~¼ of the value."""
    vals = []
    for n in (101, 401):
        t = np.linspace(0, T_S, n)
        vals.append(M.joint_motion_metrics(t, quintic(t)[0])["vc"][0])
    assert vals[1] / vals[0] == pytest.approx(0.25, rel=0.01)


def test_sinusoid_by_hand():
    """q = A sin ωt over two periods; a sample midpoint sits on the velocity's steepest point."""
    A, w = 0.7, 1.0
    dt = math.pi / 101  # (50 + ½)·dt = π/2
    t = np.arange(405) * dt  # [0, 4π]
    q = A * np.sin(w * t)
    m = M.joint_motion_metrics(t, q, qd=A * w * np.cos(w * t))
    assert m["vc"][0] == pytest.approx(2 * A * w * math.sin(w * dt / 2), rel=1e-12)
    m = M.joint_motion_metrics(t, q)
    assert m["vc"][0] == pytest.approx(2 * A * w * math.sin(w * dt / 2), rel=1e-6)
    for k, name in enumerate(("velocity", "acceleration", "jerk", "snap"), start=1):
        # cos-type derivatives peak on samples (t = 0, 2π); sin-type ones half a step off one
        peak = A * w**k * (1.0 if k % 2 else math.cos(w * dt / 2))
        assert m[f"max_{name}"][0] == pytest.approx(peak, rel=1e-6)
        assert m[f"rms_{name}"][0] == pytest.approx(A * w**k / math.sqrt(2), rel=1e-4)


def test_ramp_has_no_higher_derivatives():
    t = np.linspace(0, 1, 50)
    q = np.stack([0.2 + 0.5 * t, -t], 1)
    m = M.joint_motion_metrics(t, q)
    np.testing.assert_allclose(m["max_velocity"], [0.5, 1.0], rtol=1e-12)
    for k in ("vc", "ap", "jerk", "snap", "max_acceleration", "max_jerk", "max_snap"):
        np.testing.assert_allclose(m[k], 0.0, atol=1e-7)
    assert M.smoothness(t, q, jerk=np.zeros_like(q)) == math.inf
    assert M.smoothness(t, np.ones(50)) == 0.0  # does not move: l = 0


def test_cartesian_smoothness_of_a_straight_min_jerk_line(quintic_traj):
    t, _ = quintic_traj
    s = quintic(t)[0]
    p = np.array([0.4, -0.1, 0.3]) + s[:, None] * np.array([0.2, 0.3, -0.1])
    assert M.smoothness(t, p) == pytest.approx(1 / math.sqrt(360), rel=2e-4)
    assert M.path_length(p) == pytest.approx(math.sqrt(0.04 + 0.09 + 0.01), rel=1e-12)


def test_motion_report_keys_and_degrees(quintic_traj):
    t, ex = quintic_traj
    p = np.stack([np.cos(t), np.sin(t), 0.1 * t], 1)
    r = M.motion_report(t, ex[0], qd=ex[1], qdd=ex[2], p_tool=p)
    assert r["samples"] == 201 and r["joints"] == 2 and r["duration_s"] == pytest.approx(T_S)
    assert r["dt_s"]["mean"] == pytest.approx(0.01)
    for k in ("vc", "ap", "jerk", "snap"):
        np.testing.assert_allclose(r["paper_deg"][k], np.degrees(r[k]), rtol=1e-12)
        assert len(r[k]) == 2
    assert set(r["max"]) == {"velocity", "acceleration", "jerk", "snap"}
    np.testing.assert_allclose(r["smoothness"], 1 / math.sqrt(360), rtol=2e-4)
    assert r["smoothness_cartesian"] > 0
    # a helix arc: constant jerk norm ω³·R = 1 → ½·T·T⁵/l², l = T·√(1 + 0.01)
    assert r["smoothness_cartesian"] == pytest.approx(1 / math.sqrt(0.5 * T_S**6 / (T_S**2 * 1.01)), rel=1e-4)


# -- pose errors ----------------------------------------------------------------------------


def _pose(rpy, p):
    return lie.make_transform(lie.matrix_from_rpy(np.asarray(rpy, float)), np.asarray(p, float))


def test_pose_errors_by_hand():
    T_des = np.stack([_pose([0.1, -0.2, 0.3], [0.5, 0.0, 0.4])] * 4)
    # actual: known position offsets (mm) and small roll / yaw offsets (rad)
    dp = np.array([[1e-3, 0, 0], [-1e-3, 2e-3, 0], [0, 0, 0], [0, -2e-3, 3e-3]])
    droll = np.array([0.01, -0.01, 0.02, 0.0])
    dyaw = np.array([0.0, 0.03, 0.0, -0.03])
    T_act = np.stack([_pose([0.1 + a, -0.2, 0.3 + c], T_des[i, :3, 3] + dp[i]) for i, (a, c) in enumerate(zip(droll, dyaw))])
    r = M.pose_error_report(T_act, T_des)
    assert r["samples"] == 4
    np.testing.assert_allclose(r["max_error"], [1e-3, 2e-3, 3e-3, 0.02, 0.0, 0.03], atol=1e-12)
    rmse = [math.sqrt(2e-6 / 4), math.sqrt(8e-6 / 4), math.sqrt(9e-6 / 4), math.sqrt(6e-4 / 4), 0.0, math.sqrt(18e-4 / 4)]
    np.testing.assert_allclose(r["rmse"], rmse, atol=1e-12)
    np.testing.assert_allclose(r["table5_mm_deg"]["rmse"][:3], np.array(rmse[:3]) * 1e3, atol=1e-9)
    np.testing.assert_allclose(r["table5_mm_deg"]["max_error"][3], math.degrees(0.02), atol=1e-9)
    assert r["position_rmse_m"] == pytest.approx(math.sqrt((1 + 5 + 0 + 13) * 1e-6 / 4), rel=1e-12)
    assert r["position_max_error_m"] == pytest.approx(math.sqrt(13) * 1e-3, rel=1e-12)
    assert r["position_mean_error_m"] == pytest.approx((1 + math.sqrt(5) + 0 + math.sqrt(13)) * 1e-3 / 4, rel=1e-12)
    assert r["orientation_rmse_rad"] == pytest.approx(math.sqrt((rmse[3] ** 2 + rmse[5] ** 2) / 3), rel=1e-12)
    rel = np.swapaxes(T_des[:, :3, :3], 1, 2) @ T_act[:, :3, :3]
    angles = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert r["rotation_angle_max_rad"] == pytest.approx(angles.max(), rel=1e-6)
    assert r["rotation_angle_rmse_rad"] == pytest.approx(math.sqrt(np.mean(angles**2)), rel=1e-6)
    assert angles[3] == pytest.approx(0.03, rel=1e-9)  # a pure yaw offset


def test_yaw_error_wraps_around_pi():
    T_des = _pose([0, 0, math.radians(179)], [0, 0, 0])
    T_act = _pose([0, 0, math.radians(-179)], [0, 0, 0])
    e = M.per_axis_errors(T_act, T_des)
    assert e[0, 5] == pytest.approx(math.radians(2), abs=1e-12)
    r = M.pose_error_report(T_act[None], T_des)
    assert r["rotation_angle_max_rad"] == pytest.approx(math.radians(2), abs=1e-9)


def test_orientation_rmse_is_m4_with_the_bracket_fixed():
    assert M.orientation_rmse(0.03, 0.0, 0.04) == pytest.approx(math.sqrt((0.03**2 + 0.04**2) / 3))
    with pytest.raises(InputError, match="≥ 0"):
        M.orientation_rmse(-1.0, 0, 0)


_small = st.floats(-0.05, 0.05)


@given(st.lists(st.tuples(_small, _small, _small), min_size=2, max_size=8), st.floats(-3, 3), st.floats(-1, 1))
def test_position_rmse_is_frame_invariant_and_bounded(offsets, yaw, x0):
    d = np.array(offsets)
    p_des = np.stack([np.linspace(0.3, 0.6, len(d)), np.zeros(len(d)), np.full(len(d), 0.5)], 1)
    p_act = p_des + d
    r = M.position_rmse(p_act, p_des)
    norms = np.linalg.norm(d, axis=1)
    assert norms.mean() - 1e-12 <= r <= norms.max() + 1e-12
    R = lie.rot_z(yaw)
    assert M.position_rmse(p_act @ R.T + x0, p_des @ R.T + x0) == pytest.approx(r, abs=1e-12)


@given(st.floats(0.1, 10), st.floats(0.05, 20), st.floats(-5, 5))
def test_smoothness_is_dimensionless(amp, time_scale, offset):
    t = np.linspace(0, 1, 120)
    q = np.sin(3 * t) + 0.2 * t**2
    s0 = M.smoothness(t, q)
    assert M.smoothness(time_scale * t, offset + amp * q) == pytest.approx(s0, rel=1e-6)


# -- vision metrics -------------------------------------------------------------------------


def test_tracking_accuracy_by_hand():
    e = np.array([0.002, 0.004, np.nan, 0.012, 0.0063, 0.001, 0.03, np.nan])
    assert M.tracking_accuracy(e) == pytest.approx(4 / 8)
    considered = np.array([1, 1, 1, 1, 1, 1, 0, 0], bool)  # the last two frames are occluded
    assert M.tracking_accuracy(e, considered=considered) == pytest.approx(4 / 6)
    assert M.tracking_accuracy(e, position_tol_m=0.02, considered=considered) == pytest.approx(5 / 6)
    ang = np.array([0.01, 0.2, np.nan, 0.0, 0.0, 0.0, 0.0, np.nan])
    assert M.tracking_accuracy(e, angle_error_rad=ang, angle_tol_rad=0.1, considered=considered) == pytest.approx(3 / 6)
    with pytest.raises(InputError, match="considered"):
        M.tracking_accuracy(e, considered=np.zeros(8, bool))
    with pytest.raises(InputError, match="angle_tol_rad"):
        M.tracking_accuracy(e, angle_error_rad=ang)


def test_detection_precision_recall_by_hand():
    present = np.array([1, 1, 1, 1, 1, 0, 0, 1], bool)
    detected = np.array([1, 1, 1, 0, 1, 1, 0, 1], bool)
    correct = np.array([1, 1, 1, 0, 0, 0, 0, 1], bool)
    c = M.detection_counts(present, detected, correct)
    # TP: frames 0, 1, 2, 7; FP: 4 (wrong pose), 5 (nothing there); FN: 3 (missed), 4 (wrong)
    assert c == {"tp": 4, "fp": 2, "fn": 2, "tn": 1, "frames": 8}
    p, r = M.precision_recall(c["tp"], c["fp"], c["fn"])
    assert (p, r) == (pytest.approx(4 / 6), pytest.approx(4 / 6))
    p, r = M.precision_recall(0, 0, 3)
    assert math.isnan(p) and r == 0.0
    with pytest.raises(InputError, match="tp"):
        M.precision_recall(-1, 0, 0)
    with pytest.raises(InputError, match="detected"):
        M.detection_counts(present, detected[:3])


def test_latency_report_by_hand():
    r = M.latency_report([0.070, 0.080, 0.075, 0.075])
    assert r["mean_s"] == pytest.approx(0.075)
    assert r["fps"] == pytest.approx(1 / 0.075)
    assert r["max_s"] == pytest.approx(0.080)
    with pytest.raises(InputError, match="latency_s"):
        M.latency_report([0.07, -0.01])


# -- input checks ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "t, q, message",
    [
        ([0, 1, 2, 1.5, 4, 5], np.zeros(6), "strictly increasing"),
        ([0, 1, 1, 2, 3, 4], np.zeros(6), "strictly increasing"),
        ([0, 1, 2, 3, np.nan, 5], np.zeros(6), "NaN"),
        (np.arange(6.0), np.r_[np.zeros(5), np.nan], "NaN"),
        (np.arange(6.0), np.zeros((5, 2)), r"expected shape \(6,\) or \(6, n\)"),
        (np.arange(4.0), np.zeros(4), "at least 5 samples"),
        (np.zeros((6, 1)), np.zeros(6), r"t: expected shape \(M,\)"),
    ],
)
def test_bad_trajectories_raise(t, q, message):
    with pytest.raises(InputError, match=message):
        M.motion_report(t, q)


def test_bad_poses_raise():
    T = np.stack([np.eye(4)] * 3)
    with pytest.raises(InputError, match="T_actual"):
        M.pose_error_report(np.full((3, 4, 4), np.nan), T)
    with pytest.raises(InputError, match="T_desired"):
        M.pose_error_report(T, T[:2])
    bad = T.copy()
    bad[0, :3, :3] *= 2
    with pytest.raises(InputError, match="rigid"):
        M.pose_error_report(bad, T)
    with pytest.raises(InputError, match="qdd"):
        M.derivatives(np.arange(6.0), np.zeros(6), qdd=np.zeros(6))


# -- the paper's tables ---------------------------------------------------------------------


def _paper_source() -> str:
    here = Path(__file__).resolve()
    f = here.parents[1].parent / "shared" / "paper" / "000_bb6cf7f3e5e7faae.txt"  # shared/ lies beside the checkout, as CI lays it
    if f.is_file():
        return f.read_text()
    pytest.skip("the paper source (shared/paper) is not beside this checkout")


def _row(src: str, label: str) -> list[float]:
    m = re.search(re.escape(label) + r"\s*((?:&\s*[0-9.]+\s*)+)", src)
    assert m, label
    return [float(x) for x in re.findall(r"[0-9.]+", m.group(1))]


def test_paper_values_match_the_paper_source():
    src = _paper_source()
    pv = M.PAPER_VALUES
    assert _row(src, "Maximum error(mm/deg)") == list(pv["pose_errors"]["max_error"])
    assert _row(src, "RMSE(mm/deg)") == list(pv["pose_errors"]["rmse"])
    for key, label in (("vc", "VC "), ("ap", "AP  "), ("jerk", "Jerk  "), ("snap", "Snap   ")):
        assert _row(src, label) == list(pv["joint_motion"][key]), key
    smooth = [float(x) for x in re.findall(r"\$\s*\\theta_\{?\d\}?\$\s*&([0-9.]+)", src)]
    assert smooth == list(pv["smoothness"]["values"])
    v = pv["vision"]
    for text, number, scale, val in (
        ("Tracking Accuracy & 96.7", 96.7, 1e-2, v["tracking_accuracy"]),
        ("Detection Precision & 97.1", 97.1, 1e-2, v["detection_precision"]),
        ("Detection Recall & 96.5", 96.5, 1e-2, v["detection_recall"]),
        ("Detection Latency & 75 ms", 75, 1e-3, v["detection_latency_s"]),
    ):
        assert text in src
        assert number * scale == pytest.approx(val)
    assert "13.30 FPS" in src and v["frame_rate_hz"] == 13.30
    assert "0.63 cm" in src and v["pose_estimation_error_m"] == pytest.approx(0.0063)
    for k in ("vc", "ap", "jerk", "snap"):
        assert len(pv["joint_motion"][k]) == 7


@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=30), st.integers(0, 1000))
def test_any_non_increasing_step_is_rejected(steps, where):
    """t built from random steps: accepted iff every step is > 0."""
    steps = np.array(steps)
    k = where % len(steps)
    steps[k] = min(steps[k], 0.0)  # at least one step ≤ 0
    t = np.cumsum(np.r_[0.0, steps])
    with pytest.raises(InputError, match="strictly increasing"):
        M.joint_motion_metrics(t, np.sin(np.arange(t.size)))
    t_ok = np.cumsum(np.r_[0.0, np.abs(steps) + 1e-3])
    assert len(M.joint_motion_metrics(t_ok, np.sin(np.arange(t.size)))["vc"]) == 1


def test_chunked_stencils_equal_one_pass(rng):
    t = np.cumsum(np.r_[0.0, 0.01 * (1 + rng.uniform(-0.3, 0.3, 3000))])
    q = np.stack([np.sin(t), np.cos(2 * t)], 1)
    one = M._differentiate(t, q, 4, chunk=10**6)
    many = M._differentiate(t, q, 4, chunk=97)
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(one[0][:, 1], -2 * np.sin(2 * t), atol=1e-8)


def test_command_limits_from_the_commanded_positions_alone():
    t = np.arange(0.0, 1.0, 0.01)
    q = np.stack([t**3, 0.5 * t**2], axis=1)  # jerk 6 and 0, acceleration ≤ 6 and 1, speed ≤ 3 and 1
    lim = dict(q_lower=[-1, -1], q_upper=[1, 1], qd_max=[3.0, 1.0], qdd_max=[6.0, 1.0], qddd_max=[5.0, 1.0])
    r = M.command_limits(t, q, **lim)
    assert r["max_jerk_rad_s3"] == pytest.approx(6.0, rel=1e-6)  # divided differences of a cubic: exact
    assert r["max_jerk_joint"] == 1 and not r["jerk_limits_respected"] and not r["ok"]
    assert r["max_jerk_fraction"] == pytest.approx(6.0 / 5.0, rel=1e-6)
    assert r["velocity_limits_respected"] and r["acceleration_limits_respected"] and r["monotonic"]
    assert r["max_acceleration_fraction_per_joint"][1] == pytest.approx(1.0, rel=1e-6)
    # position: joint 1 reaches 0.99³ ≈ 0.970 of its half range from the centre (limits ±1)
    assert r["max_position_fraction"] == pytest.approx(0.99 ** 3, rel=1e-9)
    assert r["min_margin_to_position_limit_rad"] == pytest.approx(1 - 0.99 ** 3, rel=1e-9)
    t2 = t.copy()
    t2[50] = t2[49]  # two commands sharing one timestamp
    r2 = M.command_limits(t2, q, **{**lim, "qddd_max": [7.0, 1.0]})
    assert not r2["monotonic"] and r2["non_increasing_steps"] == 1 and not r2["ok"]
    with pytest.raises(InputError, match="qd_max"):
        M.command_limits(t, q, **{**lim, "qd_max": [1.0]})
