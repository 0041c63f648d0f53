"""Motion and accuracy metrics of the paper (§3.7 and the result tables of §4), pure functions.

Trajectories are sampled: times ``t`` (M,) strictly increasing, s, and joint positions
``q`` (M, n), rad (or any coordinates (M, d): Cartesian positions in m). Every function
returns SI units (rad, m, s); :data:`PAPER_VALUES` holds the paper's tables in the units the
paper prints (deg, mm) and :func:`motion_report` / :func:`pose_error_report` add
degree/millimetre copies for printing beside them.

Joint-motion metrics (Table "metrics" of the paper: VC, AP, jerk, snap per joint)
------------------------------------------------------------------------------------
The paper computes "velocity continuity and higher-order motion profiles ... by evaluating
the maximum differences between successive joint values across the trajectory". labarm
reads that as, for each joint j, with q̇, q̈, q⃛, q⁗ the sampled derivatives:

* VC_j   = max_k |q̇_j[k+1] − q̇_j[k]|    (rad/s; the paper prints deg/s)
* AP_j   = max_k |q̈_j[k+1] − q̈_j[k]|    (rad/s²)
* jerk_j = max_k |q⃛_j[k+1] − q⃛_j[k]|    (rad/s³)
* snap_j = max_k |q⁗_j[k+1] − q⁗_j[k]|    (rad/s⁴)

Each is a difference of successive samples, so it scales with the sample period:
max|Δq^(i)| ≈ max|q^(i+1)| · Δt. The same trajectory sampled at 1 kHz gives values ten times
smaller than at 100 Hz. The period-independent quantities are reported too: the maxima and
RMS (trapezoidal time average) of |q̇|, |q̈|, |q⃛|, |q⁗|.

Derivatives not supplied are estimated with 7-point finite-difference stencils on the
samples (any spacing; exact for polynomials up to degree 6); the m-th derivative amplifies
rounding and measurement noise by ~1/Δtᵐ, so pass ``qd``/``qdd`` when the trajectory has
them analytically.

Smoothness (eq. 22–23, Kato et al. 2023)
----------------------------------------
S_func = 1 / √( ½ ∫ ‖x⃛‖² dt · (t₂ − t₁)⁵ / l² ),   l = Σ ‖Δx_i‖   (eq. 23)

i.e. the reciprocal square root of the dimensionless jerk (Hogan & Flash). It is
dimensionless and invariant to amplitude and duration scaling; a minimum-jerk (quintic)
point-to-point motion gives exactly 1/√360 ≈ 0.0527; larger is smoother; a motion without
jerk gives inf. Per joint, x is that joint's angle (d = 1); for the Cartesian path, the
tool position (d = 3). The integral is the trapezoid rule over the samples.

Pose errors (eq. rmsepos, m1–m4 and Table 5)
--------------------------------------------
RMSE_pos = √( (1/N) Σ ‖p_i − p̂_i‖² ). Per-axis maximum error and RMSE for x, y, z and for
roll, pitch, yaw — the paper's α, β, γ — taken as differences of the URDF roll-pitch-yaw
angles (:func:`labarm.lie.rpy_from_matrix`, R = Rz(yaw) Ry(pitch) Rx(roll)) of the actual
and desired orientations, wrapped to (−π, π] (eq. m1–m3). RMSE_orient =
√( (1/3)(RMSE_roll² + RMSE_pitch² + RMSE_yaw²) ) — eq. m4 with its bracket fixed (the
paper's bracket leaves the 1/3 on the roll term only). Euler-angle differences blow up near
pitch = ±90° (gimbal lock), so the geodesic angle of R̂ᵀR is reported beside them.

Vision metrics (the paper's performance table)
----------------------------------------------
* tracking accuracy: the fraction of the considered frames (those before the end effector
  occludes the target, as the paper counts) in which a pose estimate exists and its
  position error is within a tolerance (default 1 cm: the paper reports errors within
  ±0.63 cm) — and, optionally, its rotation error within an angle tolerance;
* detection precision TP/(TP + FP) and recall TP/(TP + FN), where a detection is a true
  positive when the object is present and the estimate is correct (within tolerance), a
  false positive otherwise, and a present object without a correct detection is a false
  negative (a wrong detection counts as both FP and FN, as in PASCAL VOC);
* latency: statistics of per-frame processing times and the frame rate 1/mean.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from labarm import lie
from labarm._validate import as_float_array, check_finite, check_rigid
from labarm.errors import InputError

__all__ = [
    "PAPER_VALUES",
    "derivatives",
    "successive_max_difference",
    "joint_motion_metrics",
    "path_length",
    "dimensionless_jerk",
    "smoothness",
    "joint_smoothness",
    "motion_report",
    "position_rmse",
    "orientation_rmse",
    "per_axis_errors",
    "pose_error_report",
    "tracking_accuracy",
    "detection_counts",
    "precision_recall",
    "latency_report",
    "wrap_angle",
    "command_limits",
]

# ------------------------------------------------------------------------------------------
# The paper's figures, in the units the paper prints them
# ------------------------------------------------------------------------------------------

PAPER_VALUES: dict = {
    "pose_errors": {
        "table": "tab:5 'Maximum error and RMSE of Cartesian motions obtained using DLS method'",
        "axes": ("x", "y", "z", "roll", "pitch", "yaw"),
        "paper_axis_names": ("x", "y", "z", "alpha", "beta", "gamma"),
        "units": ("mm", "mm", "mm", "deg", "deg", "deg"),
        "max_error": (1.06, 1.11, 0.74, 1.75, 0.94, 1.05),
        "rmse": (0.97, 0.81, 0.66, 1.05, 0.71, 0.88),
    },
    "joint_motion": {
        "table": "'metrics': Velocity Continuity, Acceleration Profile, jerk and snap of the joints",
        "joints": ("theta_1", "theta_2", "theta_3", "theta_4", "theta_5", "theta_6", "theta_7"),
        "units": {"vc": "deg/s", "ap": "deg/s^2", "jerk": "deg/s^3", "snap": "deg/s^4"},
        "definition": "maximum differences between successive samples (paper §3.7); sample period not stated",
        "vc": (0.29, 0.24, 0.11, 0.30, 0.26, 0.08, 0.24),
        "ap": (1.49, 1.08, 0.88, 1.9, 1.58, 0.75, 1.88),
        "jerk": (0.39, 0.33, 0.28, 0.41, 0.30, 0.19, 0.37),
        "snap": (0.46, 0.40, 0.37, 0.44, 0.32, 0.24, 0.43),
    },
    "smoothness": {
        "table": "tab:7 'Smoothness value of manipulator motions'",
        "joints": ("theta_1", "theta_2", "theta_3", "theta_4", "theta_5", "theta_6", "theta_7"),
        "units": "dimensionless",
        "definition": "S_func of eq. 22 per joint; the text calls lower values smoother although S_func is a reciprocal (larger = smoother)",
        "values": (0.78, 1.57, 0.81, 1.03, 0.86, 0.79, 2.14),
    },
    "vision": {
        "table": "tab:performance_metrics 'Performance Metrics for Object Tracking and Grasping'",
        "tracking_accuracy": 0.967,
        "pose_estimation_error_m": 0.0063,
        "detection_latency_s": 0.075,
        "detection_precision": 0.971,
        "detection_recall": 0.965,
        "frame_rate_hz": 13.30,
        "units": {
            "tracking_accuracy": "fraction of frames (paper: 96.7 %)",
            "pose_estimation_error_m": "m (paper: ±0.63 cm, 'mean spatial deviation')",
            "detection_latency_s": "s (paper: 75 ms per frame)",
            "detection_precision": "fraction (paper: 97.1 %)",
            "detection_recall": "fraction (paper: 96.5 %)",
            "frame_rate_hz": "Hz (paper: ~13.30 FPS)",
        },
    },
    "workspace": {"max_reach_m": 0.78, "volume_m3": 1.93, "units": {"max_reach_m": "m", "volume_m3": "m^3"}},
}

_DERIV_NAMES = ("velocity", "acceleration", "jerk", "snap")
_PAPER_KEYS = ("vc", "ap", "jerk", "snap")


# ------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------


def _check_t(t, min_samples: int) -> np.ndarray:
    t = check_finite("t", as_float_array("t", t))
    if t.ndim != 1:
        raise InputError(f"t: expected shape (M,), got {t.shape}")
    if t.shape[0] < min_samples:
        raise InputError(f"t: expected at least {min_samples} samples, got {t.shape[0]}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InputError(f"t: must be strictly increasing; t[{k + 1}] = {t[k + 1]} ≤ t[{k}] = {t[k]}")
    return t


def _check_series(name: str, x, M: int) -> np.ndarray:
    x = check_finite(name, as_float_array(name, x))
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] != M:
        raise InputError(f"{name}: expected shape ({M},) or ({M}, n) to match t, got {x.shape}")
    return x


def _check_tq(t, q, min_samples: int):
    t = _check_t(t, min_samples)
    return t, _check_series("q", q, t.shape[0])


# ------------------------------------------------------------------------------------------
# Derivatives and the joint-motion table
# ------------------------------------------------------------------------------------------


FD_WINDOW = 7  # samples per finite-difference stencil: exact for polynomials of degree ≤ 6


def _fd_stencils(t: np.ndarray, orders: int, window: int = FD_WINDOW):
    """Finite-difference weights on a (possibly non-uniform) grid: for every sample k a
    window of W = min(window, M) neighbours (centred, one-sided at the ends) and weights
    w[k, i, m] with Σ_i w[k, i, m] f(t_idx[k, i]) = f^(m)(t_k) for every polynomial f of
    degree < W (the Vandermonde system in offsets scaled by the local spacing h_k)."""
    M = t.shape[0]
    W = min(window, M)
    start = np.clip(np.arange(M) - W // 2, 0, M - W)
    idx = start[:, None] + np.arange(W)
    h = (t[idx[:, -1]] - t[idx[:, 0]]) / (W - 1)
    d = (t[idx] - t[:, None]) / h[:, None]
    V = d[:, None, :] ** np.arange(W)[None, :, None]  # V[k, p, i] = d_i^p
    rhs = np.zeros((M, W, orders + 1))
    for m in range(orders + 1):
        rhs[:, m, m] = math.factorial(m)
    return idx, np.linalg.solve(V, rhs), h


def _differentiate(t: np.ndarray, x: np.ndarray, orders: int, chunk: int = 20_000) -> list[np.ndarray]:
    """[x⁽¹⁾, …, x⁽ᵒʳᵈᵉʳˢ⁾] of x (M, n), each from one stencil applied to x itself; the
    stencils are built ``chunk`` samples at a time (memory ~3 kB per sample in flight)."""
    M = t.shape[0]
    out = [np.empty_like(x) for _ in range(orders)]
    for a in range(0, M, chunk):
        b = min(M, a + chunk)
        lo, hi = max(0, a - FD_WINDOW), min(M, b + FD_WINDOW)  # neighbours the stencils may use
        idx, w, h = _fd_stencils(t[lo:hi], orders)
        sel = slice(a - lo, b - lo)
        xs = x[lo:hi][idx[sel]]  # (b − a, W, n)
        for m in range(1, orders + 1):
            out[m - 1][a:b] = np.einsum("ki,kin->kn", w[sel, :, m], xs) / h[sel, None] ** m
    return out


def derivatives(t, q, order: int = 4, qd=None, qdd=None) -> list[np.ndarray]:
    """[q, q̇, q̈, …] up to ``order`` (M, n) each, s-based SI units.

    Each derivative comes from one 7-point finite-difference stencil on the samples
    (centred inside, one-sided at the ends, any spacing of ``t``): exact for polynomials up
    to degree 6, so a quintic's snap is exact to rounding. Rounding grows like ε·|q|/Δt^m
    for the m-th derivative, and measurement noise the same way. Supplied ``qd`` (and
    ``qdd``) replace the estimates; the higher orders are then differentiated from the
    highest one supplied."""
    if not isinstance(order, (int, np.integer)) or isinstance(order, bool) or order < 0:
        raise InputError(f"order: expected an integer ≥ 0, got {order!r}")
    t, q = _check_tq(t, q, 5)
    out = [q]
    if order == 0:
        return out
    base, base_order = q, 0
    if qd is not None:
        out.append(_check_series("qd", qd, t.shape[0]))
        base, base_order = out[1], 1
        if qdd is not None and order >= 2:
            out.append(_check_series("qdd", qdd, t.shape[0]))
            base, base_order = out[2], 2
    elif qdd is not None:
        raise InputError("qdd: pass qd with qdd (the velocity cannot be recovered from the acceleration alone)")
    for a in (out[1:]):
        if a.shape != q.shape:
            raise InputError(f"qd/qdd: expected shape {q.shape} like q, got {a.shape}")
    remaining = order - base_order
    if remaining > 0:
        out.extend(_differentiate(t, base, remaining))
    return out[: order + 1]


def successive_max_difference(x) -> np.ndarray:
    """max_k |x[k+1] − x[k]| per column of x (M, n) → (n,); the paper's VC/AP/jerk/snap
    when x is the velocity/acceleration/jerk/snap."""
    x = check_finite("x", as_float_array("x", x))
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 2:
        raise InputError(f"x: expected shape (M, n) with M ≥ 2, got {x.shape}")
    return np.abs(np.diff(x, axis=0)).max(axis=0)


def _rms(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Time-weighted RMS (trapezoid) per column."""
    return np.sqrt(np.trapezoid(x * x, t, axis=0) / (t[-1] - t[0]))


def joint_motion_metrics(t, q, qd=None, qdd=None) -> dict:
    """VC, AP, jerk and snap per joint, the paper's way and the standard way.

    Returns a dict of (n,) arrays in rad-based SI units:
      ``vc``, ``ap``, ``jerk``, ``snap``: the paper's max differences of successive samples
        of q̇, q̈, q⃛, q⁗ (rad/s, rad/s², rad/s³, rad/s⁴);
      ``max_velocity``, ``max_acceleration``, ``max_jerk``, ``max_snap``: max |q^(i)|;
      ``rms_velocity``, … ``rms_snap``: time-weighted RMS of q^(i).
    """
    t, q = _check_tq(t, q, 5)
    d = derivatives(t, q, 4, qd=qd, qdd=qdd)
    out: dict = {}
    for i, (pk, name) in enumerate(zip(_PAPER_KEYS, _DERIV_NAMES), start=1):
        out[pk] = successive_max_difference(d[i])
        out[f"max_{name}"] = np.abs(d[i]).max(axis=0)
        out[f"rms_{name}"] = _rms(t, d[i])
    return out


def command_limits(t, q, q_lower, q_upper, qd_max, qdd_max, qddd_max, rtol: float = 1e-6) -> dict:
    """Limit check of a commanded joint stream from the stream itself: positions, and the
    velocity, acceleration and jerk of the commanded positions by backward divided
    differences on the timestamps (v_k = Δq/Δt, a_k = Δv/Δt between the interval midpoints,
    j_k likewise) — independent of any generator's own velocity arrays.

    Args:
        t: (M,) command times [s]; must be strictly increasing (one timestamp per command;
            a repeated or decreasing one is reported, not raised).
        q: (M, n) commanded positions [rad]; limits (n,) each.
        rtol: relative tolerance of the ratios (rounding).

    Returns a JSON-ready dict: ``samples``, ``monotonic`` (bool) and ``non_increasing_steps``,
    ``min_margin_to_position_limit_rad``, ``max_position_fraction`` (max |q − centre| / half
    the range: 1 at a limit), ``max_velocity_fraction``,
    ``max_acceleration_fraction``, ``max_jerk_fraction`` (max over samples and joints of
    |x| / limit), per joint (``*_fraction_per_joint``), the time and joint of the worst jerk,
    the four ``*_respected`` booleans and ``ok`` (all of them and monotonic).
    """
    t = check_finite("t", as_float_array("t", t))
    q = check_finite("q", as_float_array("q", q))
    if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0] or t.shape[0] < 4:
        raise InputError(f"t, q: expected shapes (M,) and (M, n) with M ≥ 4, got {t.shape} and {q.shape}")
    n = q.shape[1]
    lim = {}
    for name, x in (("q_lower", q_lower), ("q_upper", q_upper), ("qd_max", qd_max), ("qdd_max", qdd_max), ("qddd_max", qddd_max)):
        a = check_finite(name, as_float_array(name, x))
        if a.shape != (n,):
            raise InputError(f"{name}: expected shape ({n},) like q's columns, got {a.shape}")
        lim[name] = a
    dt = np.diff(t)
    bad = int(np.count_nonzero(dt <= 0))
    keep = np.concatenate([[True], dt > 0])
    tk, qk = t[keep], q[keep]
    out: dict = {"samples": int(t.shape[0]), "monotonic": bad == 0, "non_increasing_steps": bad}
    margin = np.minimum(q - lim["q_lower"], lim["q_upper"] - q)
    out["min_margin_to_position_limit_rad"] = float(margin.min())
    half = 0.5 * (lim["q_upper"] - lim["q_lower"])
    out["max_position_fraction"] = float(np.max(np.abs(q - 0.5 * (lim["q_upper"] + lim["q_lower"])) / half))
    out["position_limits_respected"] = bool(margin.min() >= 0.0)
    x, tm = qk, tk
    ok = out["monotonic"] and out["position_limits_respected"]
    for name, key in (("velocity", "qd_max"), ("acceleration", "qdd_max"), ("jerk", "qddd_max")):
        if len(tm) < 2:
            break
        h = np.diff(tm)
        x = np.diff(x, axis=0) / h[:, None]
        tm = 0.5 * (tm[1:] + tm[:-1])
        r = np.abs(x) / lim[key]
        out[f"max_{name}_fraction"] = float(r.max())
        out[f"max_{name}_fraction_per_joint"] = r.max(axis=0)
        resp = bool(r.max() <= 1.0 + rtol)
        out[f"{name}_limits_respected"] = resp
        ok = ok and resp
        if name == "jerk":
            k, j = np.unravel_index(int(np.argmax(r)), r.shape)
            out["max_jerk_rad_s3"] = float(np.abs(x).max())
            out["max_jerk_at_s"] = float(tm[k])
            out["max_jerk_joint"] = int(j) + 1
    out["ok"] = bool(ok)
    return out


# ------------------------------------------------------------------------------------------
# Smoothness (eq. 22–23)
# ------------------------------------------------------------------------------------------


def path_length(x) -> float:
    """l = Σ ‖x[i+1] − x[i]‖ (eq. 23) of a path (M,) or (M, d)."""
    x = check_finite("x", as_float_array("x", x))
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 2:
        raise InputError(f"x: expected shape (M, d) with M ≥ 2, got {x.shape}")
    return float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum())


def dimensionless_jerk(t, x, jerk=None) -> float:
    """½ ∫ ‖x⃛‖² dt · (t₂ − t₁)⁵ / l² for a path x (M,) or (M, d) (the term under the root of
    eq. 22); ``jerk`` (M, d) replaces the finite-difference estimate. inf for a path that
    does not move (l = 0)."""
    t = _check_t(t, 5)
    x = _check_series("x", x, t.shape[0])
    j = derivatives(t, x, 3)[3] if jerk is None else _check_series("jerk", jerk, t.shape[0])
    if j.shape[1] != x.shape[1]:
        raise InputError(f"jerk: expected {x.shape[1]} columns like x, got {j.shape[1]}")
    integral = 0.5 * float(np.trapezoid((j * j).sum(axis=1), t))
    length = path_length(x)
    if length == 0.0:
        return math.inf
    return integral * (t[-1] - t[0]) ** 5 / length**2


def smoothness(t, x, jerk=None) -> float:
    """S_func of eq. 22 for a path x (M,) or (M, d) — d = 3 for the Cartesian path of the
    tool: 1/√(dimensionless jerk). Dimensionless, larger is smoother; 1/√360 for a
    minimum-jerk point-to-point motion; inf without jerk; 0 for a path that does not move."""
    dj = dimensionless_jerk(t, x, jerk)
    if dj == 0.0:
        return math.inf
    return 1.0 / math.sqrt(dj)


def joint_smoothness(t, q, jerk=None) -> np.ndarray:
    """S_func per joint (n,): eq. 22 with x = q_j alone (the paper's Table 7)."""
    t, q = _check_tq(t, q, 5)
    j = derivatives(t, q, 3)[3] if jerk is None else _check_series("jerk", jerk, t.shape[0])
    if j.shape != q.shape:
        raise InputError(f"jerk: expected shape {q.shape} like q, got {j.shape}")
    return np.array([smoothness(t, q[:, i], j[:, i]) for i in range(q.shape[1])])


def motion_report(t, q, qd=None, qdd=None, p_tool=None) -> dict:
    """Everything the demo's joint-motion tables need, JSON-ready (lists of floats).

    Args:
        t: (M,) strictly increasing sample times, s, M ≥ 5.
        q: (M, n) joint positions, rad.
        qd, qdd: optional (M, n) velocities/accelerations (else finite differences).
        p_tool: optional (M, 3) Cartesian tool positions, m, for the Cartesian S_func.

    Keys: ``samples``, ``duration_s``, ``dt_s`` (min/mean/max), ``units``, the paper's
    ``vc``/``ap``/``jerk``/``snap`` (rad-based) and ``paper_deg`` (the same in deg as the
    paper prints them), ``max``/``rms`` per derivative, ``smoothness`` per joint and
    ``smoothness_cartesian`` (when p_tool is given).
    """
    t, q = _check_tq(t, q, 5)
    m = joint_motion_metrics(t, q, qd=qd, qdd=qdd)
    d = derivatives(t, q, 3, qd=qd, qdd=qdd)
    dt = np.diff(t)
    rep = {
        "samples": int(t.shape[0]),
        "joints": int(q.shape[1]),
        "duration_s": float(t[-1] - t[0]),
        "dt_s": {"min": float(dt.min()), "mean": float(dt.mean()), "max": float(dt.max())},
        "units": {
            "vc": "rad/s", "ap": "rad/s^2", "jerk": "rad/s^3", "snap": "rad/s^4",
            "paper_deg": "deg/s, deg/s^2, deg/s^3, deg/s^4", "smoothness": "dimensionless",
            "max": "rad/s .. rad/s^4", "rms": "rad/s .. rad/s^4",
        },
        "definition": "vc/ap/jerk/snap: max |x[k+1] - x[k]| of velocity/acceleration/jerk/snap samples (scales with dt)",
    }
    for k in _PAPER_KEYS:
        rep[k] = m[k].tolist()
    rep["paper_deg"] = {k: np.degrees(m[k]).tolist() for k in _PAPER_KEYS}
    rep["max"] = {n: m[f"max_{n}"].tolist() for n in _DERIV_NAMES}
    rep["rms"] = {n: m[f"rms_{n}"].tolist() for n in _DERIV_NAMES}
    rep["smoothness"] = joint_smoothness(t, q, jerk=d[3]).tolist()
    if p_tool is not None:
        rep["smoothness_cartesian"] = smoothness(t, _check_series("p_tool", p_tool, t.shape[0]))
    return rep


# ------------------------------------------------------------------------------------------
# Pose errors (eq. rmsepos, m1–m4, Table 5)
# ------------------------------------------------------------------------------------------


def wrap_angle(a) -> np.ndarray:
    """Angles wrapped to (−π, π]."""
    a = as_float_array("a", a)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _check_poses(T_actual, T_desired):
    Ta = check_rigid("T_actual", T_actual)
    Td = check_rigid("T_desired", T_desired)
    if Ta.ndim == 2:
        Ta = Ta[None]
    if Td.ndim == 2:
        Td = np.broadcast_to(Td, Ta.shape)
    if Ta.ndim != 3 or Td.shape != Ta.shape:
        raise InputError(f"T_desired: expected shape (4, 4) or {Ta.shape} to match T_actual, got {np.shape(T_desired)}")
    if Ta.shape[0] == 0:
        raise InputError("T_actual: expected at least one pose, got an empty batch (0, 4, 4)")
    return Ta, Td


def per_axis_errors(T_actual, T_desired) -> np.ndarray:
    """Signed errors (N, 6): x, y, z (m) of actual − desired positions, and roll, pitch, yaw
    (rad) as wrapped differences of the URDF RPY angles (eq. m1–m3)."""
    Ta, Td = _check_poses(T_actual, T_desired)
    dp = Ta[:, :3, 3] - Td[:, :3, 3]
    drpy = wrap_angle(lie.rpy_from_matrix(Ta[:, :3, :3]) - lie.rpy_from_matrix(Td[:, :3, :3]))
    return np.concatenate([dp, drpy], axis=1)


def position_rmse(p_actual, p_desired) -> float:
    """Eq. rmsepos: √((1/N) Σ ‖p_i − p̂_i‖²) for positions (N, 3), m."""
    pa = check_finite("p_actual", as_float_array("p_actual", p_actual))
    pd = check_finite("p_desired", as_float_array("p_desired", p_desired))
    if pa.ndim != 2 or pa.shape[1] != 3 or pa.shape[0] == 0:
        raise InputError(f"p_actual: expected shape (N, 3) with N ≥ 1, got {pa.shape}")
    if pd.shape != pa.shape:
        raise InputError(f"p_desired: expected shape {pa.shape} like p_actual, got {pd.shape}")
    return float(np.sqrt(np.mean(np.sum((pa - pd) ** 2, axis=1))))


def orientation_rmse(rmse_roll: float, rmse_pitch: float, rmse_yaw: float) -> float:
    """Eq. m4 with the bracket fixed: √((1/3)(RMSE_roll² + RMSE_pitch² + RMSE_yaw²)), rad."""
    vals = check_finite("rmse", as_float_array("rmse", [rmse_roll, rmse_pitch, rmse_yaw]))
    if np.any(vals < 0):
        raise InputError(f"rmse: RMSE values are ≥ 0, got {vals.tolist()}")
    return float(np.sqrt(np.mean(vals**2)))


def pose_error_report(T_actual, T_desired) -> dict:
    """Pose-accuracy figures for the demo's tables (Table 5 of the paper), JSON-ready.

    Args:
        T_actual: (N, 4, 4) reached poses (e.g. T_base_tcp per waypoint or frame).
        T_desired: (N, 4, 4) or (4, 4) target poses.

    Keys: ``samples``; ``axes`` and ``units`` of the per-axis lists; ``max_error`` and
    ``rmse`` per axis (m, rad); ``mean_error`` (signed bias); ``table5_mm_deg`` (the same
    two rows in mm and deg, as the paper prints them); ``position_rmse_m`` (eq. rmsepos);
    ``position_max_error_m`` (largest ‖Δp‖); ``position_mean_error_m`` (mean ‖Δp‖, the
    paper's "pose estimation error" of the vision table); ``orientation_rmse_rad`` (eq. m4, fixed);
    ``rotation_angle_rmse_rad`` / ``rotation_angle_max_rad`` (geodesic angle of R̂ᵀR, no
    Euler convention involved).
    """
    Ta, Td = _check_poses(T_actual, T_desired)
    e = per_axis_errors(Ta, Td)
    rmse = np.sqrt(np.mean(e**2, axis=0))
    mx = np.abs(e).max(axis=0)
    ang = lie.rotation_distance(Td[:, :3, :3], Ta[:, :3, :3])
    dist = np.linalg.norm(Ta[:, :3, 3] - Td[:, :3, 3], axis=1)
    scale = np.array([1e3, 1e3, 1e3, 180 / np.pi, 180 / np.pi, 180 / np.pi])
    return {
        "samples": int(Ta.shape[0]),
        "axes": ["x", "y", "z", "roll", "pitch", "yaw"],
        "units": ["m", "m", "m", "rad", "rad", "rad"],
        "max_error": mx.tolist(),
        "rmse": rmse.tolist(),
        "mean_error": e.mean(axis=0).tolist(),
        "table5_mm_deg": {"units": ["mm", "mm", "mm", "deg", "deg", "deg"], "max_error": (mx * scale).tolist(), "rmse": (rmse * scale).tolist()},
        "position_rmse_m": position_rmse(Ta[:, :3, 3], Td[:, :3, 3]),
        "position_max_error_m": float(dist.max()),
        "position_mean_error_m": float(dist.mean()),
        "orientation_rmse_rad": orientation_rmse(*rmse[3:]),
        "rotation_angle_rmse_rad": float(np.sqrt(np.mean(ang**2))),
        "rotation_angle_max_rad": float(ang.max()),
    }


# ------------------------------------------------------------------------------------------
# Vision metrics
# ------------------------------------------------------------------------------------------


def _bool_vector(name: str, x, F: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise InputError(f"{name}: expected booleans (F,), got {type(x).__name__} that is not an array ({exc})") from None
    if a.dtype != bool:
        if a.dtype.kind not in "iu" or not np.isin(a, (0, 1)).all():
            raise InputError(f"{name}: expected booleans (F,), got dtype {a.dtype}")
        a = a.astype(bool)
    if a.ndim != 1 or (F is not None and a.shape[0] != F):
        want = "(F,)" if F is None else f"({F},)"
        raise InputError(f"{name}: expected shape {want}, got {a.shape}")
    return a


def tracking_accuracy(
    position_error_m,
    detected=None,
    position_tol_m: float = 0.01,
    angle_error_rad=None,
    angle_tol_rad: float | None = None,
    considered=None,
) -> float:
    """Fraction of the considered frames with an accurate pose estimate (the paper's
    "tracking accuracy", 96.7 %).

    Args:
        position_error_m: (F,) position error of the estimate per frame, m; NaN where there
            is no estimate.
        detected: (F,) bool, a pose was estimated (default: error is not NaN).
        position_tol_m: a frame is accurate when its error ≤ this (default 1 cm).
        angle_error_rad: optional (F,) rotation errors; then also ≤ ``angle_tol_rad``.
        considered: (F,) bool, frames that count (e.g. before the gripper occludes the
            target); default all.
    """
    e = as_float_array("position_error_m", position_error_m)
    if e.ndim != 1 or e.shape[0] == 0:
        raise InputError(f"position_error_m: expected shape (F,) with F ≥ 1, got {e.shape}")
    F = e.shape[0]
    det = ~np.isnan(e) if detected is None else _bool_vector("detected", detected, F)
    if np.any(np.isnan(e[det])) or np.any(np.isinf(e)) or np.any(e[det] < 0):
        raise InputError("position_error_m: detected frames need finite errors ≥ 0 (NaN only where nothing was detected)")
    tol = float(position_tol_m)
    if not math.isfinite(tol) or tol <= 0:
        raise InputError(f"position_tol_m: expected a positive number, got {position_tol_m!r}")
    ok = det & (np.where(det, e, np.inf) <= tol)
    if angle_error_rad is not None:
        if angle_tol_rad is None or not angle_tol_rad > 0:
            raise InputError(f"angle_tol_rad: expected a positive number with angle_error_rad, got {angle_tol_rad!r}")
        a = as_float_array("angle_error_rad", angle_error_rad)
        if a.shape != (F,):
            raise InputError(f"angle_error_rad: expected shape ({F},), got {a.shape}")
        ok &= np.where(det, np.nan_to_num(a, nan=np.inf), np.inf) <= angle_tol_rad
    cons = np.ones(F, bool) if considered is None else _bool_vector("considered", considered, F)
    if not cons.any():
        raise InputError("considered: no frame is considered; at least one must be True")
    return float(ok[cons].mean())


def detection_counts(present, detected, correct=None) -> dict:
    """TP, FP, FN, TN over frames (one target per frame).

    Args:
        present: (F,) bool, the object is in view.
        detected: (F,) bool, the detector reported it.
        correct: (F,) bool, the reported pose is within tolerance (default: every detection
            of a present object is correct).
    """
    pr = _bool_vector("present", present)
    F = pr.shape[0]
    de = _bool_vector("detected", detected, F)
    co = np.ones(F, bool) if correct is None else _bool_vector("correct", correct, F)
    tp = de & pr & co
    return {
        "tp": int(tp.sum()),
        "fp": int((de & ~tp).sum()),
        "fn": int((pr & ~tp).sum()),
        "tn": int((~de & ~pr).sum()),
        "frames": F,
    }


def precision_recall(tp: int, fp: int, fn: int) -> tuple[float, float]:
    """(precision, recall) = (TP/(TP + FP), TP/(TP + FN)); NaN when a denominator is 0."""
    for name, v in (("tp", tp), ("fp", fp), ("fn", fn)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InputError(f"{name}: expected a count ≥ 0, got {v!r}")
    p = tp / (tp + fp) if tp + fp > 0 else math.nan
    r = tp / (tp + fn) if tp + fn > 0 else math.nan
    return float(p), float(r)


def latency_report(latency_s: Sequence[float] | np.ndarray) -> dict:
    """Statistics of per-frame processing times (s): mean, median, p95, max, and the frame
    rate 1/mean the pipeline sustains (the paper: 75 ms, ~13.3 FPS)."""
    lat = check_finite("latency_s", as_float_array("latency_s", latency_s))
    if lat.ndim != 1 or lat.shape[0] == 0 or np.any(lat <= 0):
        raise InputError(f"latency_s: expected (F,) positive times with F ≥ 1, got shape {lat.shape}")
    mean = float(lat.mean())
    return {
        "frames": int(lat.shape[0]),
        "mean_s": mean,
        "median_s": float(np.median(lat)),
        "p95_s": float(np.percentile(lat, 95)),
        "max_s": float(lat.max()),
        "fps": 1.0 / mean,
    }
