"""Time parameterization: a joint path becomes a trajectory within velocity, acceleration
and jerk limits, sampled at the control rate.

Methods (all start and end at rest and respect |q̇| ≤ qd_max, |q̈| ≤ qdd_max,
|q⃛| ≤ qddd_max of the :class:`~labarm.robot.RobotModel` times ``scale``):

* ``"ruckig"`` (default): one time-optimal jerk-limited profile per path segment, from rest
  to rest: Ruckig times the arc length s along the segment's unit direction u with the
  joint limits projected on it (|u_i| ṡ ≤ v_i, |u_i| s̈ ≤ a_i, |u_i| s⃛ ≤ j_i), so every
  joint moves in proportion and the arm stays exactly on the straight joint-space segment
  the planner checked. (Ruckig's own phase synchronization silently falls back to time
  synchronization — curved motion — when the joints' limit ratios differ, as the iiwa's
  do.) Waypoints are passed exactly (at rest).
* ``"quintic"``: a minimum-jerk quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ per segment, its duration
  the smallest for which the peaks 1.875 Δ/T, 5.774 Δ/T² and 60 Δ/T³ meet the limits.
  Also exactly on the segments; smooth up to jerk within a segment.
* ``"blend"``: does not stop at interior waypoints. Each interior waypoint is passed with
  a velocity along the bisector of its two segments (Ruckig, time synchronization between
  waypoints); the speed is halved until the motion stays within ``tolerance_rad`` of the
  path (and, with a ``checker``, collision-free when re-checked every sample). Falls back
  to a stop at the waypoints where that does not converge.

Durations of segments are rounded up to whole control periods, so waypoints fall on samples.
:func:`check_trajectory` re-checks a trajectory: limits, rest at both ends, distance to the
path, and collisions at every sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from labarm._validate import check_q
from labarm.errors import InputError
from labarm.robot import RobotModel

__all__ = ["Trajectory", "TrajectoryCheck", "time_parameterize", "check_trajectory", "METHODS", "RestToRest", "rest_to_rest"]

METHODS = ("ruckig", "quintic", "blend")

# minimum-jerk quintic: peak |s'|, |s''|, |s'''| for unit displacement and duration
_Q_V, _Q_A, _Q_J = 1.875, 10.0 / math.sqrt(3.0), 60.0


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A time-parameterized joint trajectory sampled every ``dt_s``.

    Attributes:
        t: (M,) s, from 0 to ``duration_s``.
        q, qd, qdd, qddd: (M, n) position (rad), velocity (rad/s), acceleration (rad/s²) and
            jerk (rad/s³; the mean jerk over each sample interval, backward difference of
            q̈ — the profiles have piecewise-constant jerk).
        waypoint_times_s: (K,) when the trajectory passes each path waypoint (exactly, for
            every method; "blend" passes interior waypoints without stopping).
        method: the method that produced it.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    qddd: np.ndarray
    waypoint_times_s: np.ndarray
    dt_s: float
    method: str
    _segments: tuple = field(default=(), repr=False)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def dof(self) -> int:
        return self.q.shape[1]

    def sample(self, t_s):
        """(q, qd, qdd) at time(s) ``t_s`` (scalar → (n,), (m,) → (m, n)), evaluated from
        the analytic segments; clamped to [0, duration]."""
        ts = np.atleast_1d(np.asarray(t_s, float))
        if not np.isfinite(ts).all():
            raise InputError("t_s: must be finite")
        out = np.array([self._eval(float(x)) for x in np.clip(ts, 0.0, self.duration_s)])
        q, qd, qdd = out[:, 0], out[:, 1], out[:, 2]
        if np.ndim(t_s) == 0:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def _eval(self, t: float) -> np.ndarray:
        for t0, T, kind, data in self._segments:
            if t <= t0 + T + 1e-12:
                return _eval_segment(kind, data, min(max(t - t0, 0.0), T))
        t0, T, kind, data = self._segments[-1]
        return _eval_segment(kind, data, T)


def _eval_segment(kind: str, data, tau: float) -> np.ndarray:
    if kind == "quintic":
        qa, qb, T = data
        x = tau / T
        s = x**3 * (10 - 15 * x + 6 * x * x)
        ds = 30 * x * x * (1 - x) ** 2 / T
        dds = 60 * x * (1 - x) * (1 - 2 * x) / (T * T)
        D = qb - qa
        return np.stack([qa + s * D, ds * D, dds * D])
    if kind == "hold":
        return np.stack([data, np.zeros_like(data), np.zeros_like(data)])
    if kind == "line":  # 1-DoF profile s(t) along the unit direction u from qa
        tr, qa, u = data
        p, v, a = tr.at_time(tau)
        return np.stack([qa + p[0] * u, v[0] * u, a[0] * u])
    p, v, a = data.at_time(tau)
    return np.stack([np.asarray(p), np.asarray(v), np.asarray(a)])


@dataclass(frozen=True)
class TrajectoryCheck:
    """Outcome of :func:`check_trajectory`; ratios are max |value| / limit over samples and
    joints (≤ 1 + tolerance means within limits)."""

    ok: bool
    velocity_ratio: float
    acceleration_ratio: float
    jerk_ratio: float
    within_position_limits: bool
    starts_and_ends_at_rest: bool
    max_path_deviation_rad: float
    collision_free: bool | None
    first_collision_s: float | None
    reason: str


def _limits(robot: RobotModel, scale: float):
    return robot.qd_max * scale, robot.qdd_max * scale, robot.qddd_max * scale


def _ceil_dt(T: float, dt: float) -> float:
    return max(dt, math.ceil(T / dt - 1e-9) * dt)


def _ruckig_segment(n, dt, qa, qb, va, vb, vmax, amax, jmax, phase: bool):
    import ruckig

    otg = ruckig.Ruckig(n, dt)
    inp = ruckig.InputParameter(n)
    inp.current_position = list(qa)
    inp.current_velocity = list(va)
    inp.current_acceleration = [0.0] * n
    inp.target_position = list(qb)
    inp.target_velocity = list(vb)
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(vmax)
    inp.max_acceleration = list(amax)
    inp.max_jerk = list(jmax)
    inp.synchronization = ruckig.Synchronization.Phase if phase else ruckig.Synchronization.Time
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    tr = ruckig.Trajectory(n)
    res = otg.calculate(inp, tr)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        return None
    return tr


def time_parameterize(
    robot: RobotModel,
    path,
    dt_s: float = 0.01,
    method: str = "ruckig",
    scale: float = 1.0,
    checker=None,
    tolerance_rad: float = 0.05,
) -> Trajectory:
    """A trajectory through the (K, n) ``path`` within the robot's limits × ``scale``.

    Args:
        robot: supplies qd_max, qdd_max, qddd_max (n,).
        path: (K, n) waypoints, K ≥ 1 (one waypoint gives a single sample at rest).
        dt_s: control period (s).
        method: "ruckig", "quintic" or "blend" (see the module docstring).
        scale: fraction (0, 1] of every limit to use.
        checker: optional :class:`~labarm.collision.CollisionChecker`; "blend" re-checks
            its corners with it (the other methods stay on the checked segments).
        tolerance_rad: "blend": largest allowed distance (rad) from the path.
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0):
        raise InputError(f"dt_s: expected a positive period in s, got {dt_s!r}")
    if not (math.isfinite(scale) and 0 < scale <= 1):
        raise InputError(f"scale: expected a fraction in (0, 1], got {scale!r}")
    P = check_q("path", path, robot.dof)
    if P.ndim != 2 or len(P) < 1:
        raise InputError(f"path: expected shape (K, {robot.dof}) with K ≥ 1, got {P.shape}")
    keep = np.ones(len(P), bool)
    keep[1:] = np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-12
    P = P[keep]
    n = robot.dof
    vmax, amax, jmax = _limits(robot, scale)
    dt = float(dt_s)
    segs: list = []
    if len(P) == 1:
        segs.append((0.0, 0.0, "hold", P[0].copy()))
        wp = np.array([0.0])
    elif method == "quintic":
        t0 = 0.0
        wp = [0.0]
        for qa, qb in zip(P[:-1], P[1:]):
            D = np.abs(qb - qa)
            T = float(np.max(np.maximum.reduce([_Q_V * D / vmax, np.sqrt(_Q_A * D / amax), np.cbrt(_Q_J * D / jmax)])))
            T = _ceil_dt(T, dt)
            segs.append((t0, T, "quintic", (qa.copy(), qb.copy(), T)))
            t0 += T
            wp.append(t0)
        wp = np.array(wp)
    else:
        segs, wp = _ruckig_path(P, dt, vmax, amax, jmax, method == "blend", checker, tolerance_rad, robot)
    return _sample(segs, wp, dt, method, n)


def _ruckig_path(P, dt, vmax, amax, jmax, blend, checker, tol, robot):
    n = P.shape[1]
    K = len(P)
    V = np.zeros((K, n))
    if blend and K > 2:
        V = _blend_velocities(P, vmax, amax)
    alpha = np.ones(K)
    for _attempt in range(8):
        segs, wp, t0 = [], [0.0], 0.0
        bad = np.zeros(K, bool)
        for k in range(K - 1):
            va, vb = alpha[k] * V[k], alpha[k + 1] * V[k + 1]
            moving = np.any(va != 0) or np.any(vb != 0)
            tr = _ruckig_segment(n, dt, P[k], P[k + 1], va, vb, vmax, amax, jmax, phase=False) if moving else None
            if moving and tr is None:  # infeasible boundary velocities: stop at both ends
                bad[k] = bad[k + 1] = True
            if tr is None:
                line = _line_segment(dt, P[k], P[k + 1], vmax, amax, jmax)
                T = float(line[0].duration)
                segs.append((t0, T, "line", line))
                moving = False
            else:
                T = float(tr.duration)
                segs.append((t0, T, "ruckig", tr))
            if moving:
                tt = np.arange(0.0, T + 1e-12, dt)
                qs = np.array([tr.at_time(x)[0] for x in tt])
                dev = _seg_deviation(qs, P[k], P[k + 1])
                if dev > tol:
                    bad[k] |= np.any(va != 0)
                    bad[k + 1] |= np.any(vb != 0)
                elif checker is not None and not bool(np.all(checker.is_valid(qs))):
                    bad[k] |= np.any(va != 0)
                    bad[k + 1] |= np.any(vb != 0)
            t0 += T
            wp.append(t0)
        if not bad.any():
            return segs, np.array(wp)
        alpha[bad] *= 0.5 if _attempt < 7 else 0.0
        alpha[alpha < 0.02] = 0.0
    # last resort: rest at every waypoint (always feasible, exactly on the path)
    return _ruckig_path(P, dt, vmax, amax, jmax, False, None, tol, robot)


def _line_segment(dt, qa, qb, vmax, amax, jmax):
    """Rest-to-rest time-optimal motion along the straight segment qa → qb: a 1-DoF Ruckig
    profile of the arc length s ∈ [0, L] with the tightest joint limits projected on the
    direction u (|u_i| ṡ ≤ v_i, …), so every joint stays exactly on the line."""
    d = qb - qa
    L = float(np.linalg.norm(d))
    u = d / L
    au = np.abs(u)
    with np.errstate(divide="ignore"):
        vs = float(np.min(np.where(au > 0, vmax / au, np.inf)))
        as_ = float(np.min(np.where(au > 0, amax / au, np.inf)))
        js = float(np.min(np.where(au > 0, jmax / au, np.inf)))
    tr = _ruckig_segment(1, dt, [0.0], [L], [0.0], [0.0], [vs], [as_], [js], phase=False)
    if tr is None:  # pragma: no cover - rest-to-rest with positive limits is always feasible
        raise InputError("trajectory: Ruckig could not time a rest-to-rest segment")
    return tr, qa.copy(), u


def _blend_velocities(P, vmax, amax):
    """Pass-through velocities along the bisector of each interior corner, as fast as the
    shorter adjacent segment allows (v² ≤ a·L per joint) and slowed by the corner angle."""
    K, n = P.shape
    V = np.zeros((K, n))
    for k in range(1, K - 1):
        d0, d1 = P[k] - P[k - 1], P[k + 1] - P[k]
        l0, l1 = np.linalg.norm(d0), np.linalg.norm(d1)
        u = d0 / l0 + d1 / l1
        nu = np.linalg.norm(u)
        if nu < 1e-9:
            continue
        u /= nu
        cos_half = float(np.clip(nu / 2.0, 0.0, 1.0))  # cos of half the turning angle
        with np.errstate(divide="ignore", invalid="ignore"):
            s_v = np.min(np.where(np.abs(u) > 1e-12, vmax / np.abs(u), np.inf))
            s_a = np.min(np.where(np.abs(u) > 1e-12, np.sqrt(amax * min(l0, l1) / np.abs(u)), np.inf))
        V[k] = u * min(s_v, s_a) * 0.5 * cos_half**2
    return V


def _seg_deviation(qs: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    L2 = float(d @ d)
    s = np.clip(((qs - a) @ d) / max(L2, 1e-300), 0.0, 1.0)
    return float(np.max(np.linalg.norm(qs - (a + s[:, None] * d), axis=1)))


def _sample(segs, wp, dt, method, n) -> Trajectory:
    total = segs[-1][0] + segs[-1][1]
    M = int(round(total / dt)) + 1
    t = np.arange(M) * dt
    t[-1] = total
    out = np.empty((M, 3, n))
    si = 0
    for i, ti in enumerate(t):
        while si < len(segs) - 1 and ti > segs[si][0] + segs[si][1] + 1e-9:
            si += 1
        t0, T, kind, data = segs[si]
        out[i] = _eval_segment(kind, data, min(max(ti - t0, 0.0), T))
    q, qd, qdd = out[:, 0], out[:, 1], out[:, 2]
    qddd = np.zeros_like(qdd)
    if M > 1:
        qddd[1:] = np.diff(qdd, axis=0) / np.diff(t)[:, None]
    for a in (t, q, qd, qdd, qddd, wp):
        a.setflags(write=False)
    return Trajectory(t, q, qd, qdd, qddd, np.asarray(wp, float), float(dt), method, tuple(segs))


def check_trajectory(traj: Trajectory, robot: RobotModel, path=None, checker=None, rtol: float = 1e-6) -> TrajectoryCheck:
    """Re-check a trajectory at every sample: joint velocity, acceleration and jerk within
    the limits (up to ``rtol``), positions within the joint limits, at rest at both ends,
    distance to ``path`` (if given) and collisions (if a ``checker`` is given)."""
    vr = float(np.max(np.abs(traj.qd) / robot.qd_max)) if len(traj.t) else 0.0
    ar = float(np.max(np.abs(traj.qdd) / robot.qdd_max)) if len(traj.t) else 0.0
    jr = float(np.max(np.abs(traj.qddd) / robot.qddd_max)) if len(traj.t) else 0.0
    inside = bool(np.all(robot.within_limits(traj.q, tol=1e-9)))
    rest = bool(np.allclose(traj.qd[[0, -1]], 0, atol=1e-9) and np.allclose(traj.qdd[[0, -1]], 0, atol=1e-9))
    dev = 0.0
    if path is not None:
        P = np.asarray(path, float)
        if len(P) >= 2:
            d = np.full(len(traj.q), np.inf)
            for a, b in zip(P[:-1], P[1:]):
                ab = b - a
                s = np.clip(((traj.q - a) @ ab) / max(float(ab @ ab), 1e-300), 0, 1)
                d = np.minimum(d, np.linalg.norm(traj.q - (a + s[:, None] * ab), axis=1))
            dev = float(d.max())
        else:
            dev = float(np.max(np.linalg.norm(traj.q - P[0], axis=1)))
    free, first = None, None
    if checker is not None:
        v = np.atleast_1d(checker.is_valid(traj.q))
        free = bool(v.all())
        first = None if free else float(traj.t[int(np.argmin(v))])
    problems = []
    if vr > 1 + rtol:
        problems.append(f"velocity {vr:.3f}× the limit")
    if ar > 1 + rtol:
        problems.append(f"acceleration {ar:.3f}× the limit")
    if jr > 1 + rtol:
        problems.append(f"jerk {jr:.3f}× the limit")
    if not inside:
        problems.append("outside the joint limits")
    if not rest:
        problems.append("not at rest at both ends")
    if free is False:
        problems.append(f"collision at t = {first:.3f} s")
    ok = not problems
    return TrajectoryCheck(ok, vr, ar, jr, inside, rest, dev, free, first, "ok" if ok else "; ".join(problems))


# max |dᵏs/dτᵏ| on [0, 1] of the 9th-order rest-to-rest blend s(τ) = 126τ⁵ − 420τ⁶ + 540τ⁷ − 315τ⁸ + 70τ⁹
# (zero velocity, acceleration, jerk and snap at both ends), k = 1..5
_S9 = np.array([0, 0, 0, 0, 0, 126.0, -420.0, 540.0, -315.0, 70.0])
_S9_MAX = (2.4609375, 9.371976, 78.75, 622.5327, 15120.0)


@dataclass(frozen=True, eq=False)
class RestToRest:
    """Joint trajectory through waypoints, each segment a straight joint-space line timed by
    the 9th-order blend s(τ) (starts and ends at rest with zero acceleration, jerk and snap,
    so the snap is continuous everywhere, also across waypoints). Sampled every ``dt_s``.

    Attributes: waypoints (K, n), segment_s (K − 1,) durations, t (M,), q, qd, qdd (M, n).
    ``sample(t)`` evaluates the polynomial (what :func:`labarm.control.follow_trajectory` plays)."""

    waypoints: np.ndarray
    segment_s: np.ndarray
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    def sample(self, t_s: float):
        """(q, qd, qdd) (n,) each at time ``t_s`` (clamped to [0, duration])."""
        from numpy.polynomial import polynomial as P

        t_s = min(max(float(t_s), 0.0), self.duration_s)
        if len(self.segment_s) == 0:
            z = np.zeros_like(self.waypoints[0])
            return self.waypoints[0].copy(), z, z.copy()
        edges = np.concatenate([[0.0], np.cumsum(self.segment_s)])
        i = int(min(np.searchsorted(edges, t_s, side="right") - 1, len(self.segment_s) - 1))
        T = float(self.segment_s[i])
        tau = (t_s - edges[i]) / T
        D = self.waypoints[i + 1] - self.waypoints[i]
        s0 = P.polyval(tau, _S9)
        s1 = P.polyval(tau, P.polyder(_S9, 1)) / T
        s2 = P.polyval(tau, P.polyder(_S9, 2)) / T ** 2
        return self.waypoints[i] + D * s0, D * s1, D * s2


def rest_to_rest(robot: RobotModel, path, dt_s: float = 0.01, scale: float = 1.0, sample_jerk_max=None, sample_snap_max=None) -> RestToRest:
    """Time a (K, n) joint path with the 9th-order rest-to-rest blend per segment.

    Every joint stays within ``scale`` × its velocity, acceleration and jerk limits: per
    segment of displacement D_j the duration is the largest of c₁D/v, √(c₂D/a), ∛(c₃D/j) over
    the joints (c_k = max |s⁽ᵏ⁾| of the blend), rounded up to whole periods. Optional bounds
    on the jerk and snap measured as the paper does (max differences of successive samples at
    ``dt_s``, :mod:`labarm.metrics`): ``sample_jerk_max`` / ``sample_snap_max`` (n,) or scalar
    [rad/s³, rad/s⁴] add (c₄D·dt/J)^¼ and (c₅D·dt/S)^⅕ (max |Δx| ≤ max |ẋ|·dt).

    Starts and ends at rest (zero velocity, acceleration, jerk, snap): a command stream at rest
    hands over to it, and it to anything, within the jerk limit."""
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0):
        raise InputError(f"dt_s: expected a positive period in s, got {dt_s!r}")
    if not (math.isfinite(scale) and 0 < scale <= 1):
        raise InputError(f"scale: expected a fraction in (0, 1], got {scale!r}")
    P_ = check_q("path", path, robot.dof)
    if P_.ndim != 2 or len(P_) < 1:
        raise InputError(f"path: expected shape (K, {robot.dof}) with K ≥ 1, got {P_.shape}")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(P_, axis=0), axis=1) > 1e-12])
    P_ = P_[keep]
    v, a, j = (scale * np.asarray(x, float) for x in (robot.qd_max, robot.qdd_max, robot.qddd_max))
    c1, c2, c3, c4, c5 = _S9_MAX
    segs = []
    for qa, qb in zip(P_[:-1], P_[1:]):
        D = np.abs(qb - qa)
        terms = [c1 * D / v, np.sqrt(c2 * D / a), np.cbrt(c3 * D / j)]
        if sample_jerk_max is not None:
            terms.append((c4 * D * dt_s / np.asarray(sample_jerk_max, float)) ** 0.25)
        if sample_snap_max is not None:
            terms.append((c5 * D * dt_s / np.asarray(sample_snap_max, float)) ** 0.2)
        segs.append(max(_ceil_dt(float(np.max(np.stack(terms))), dt_s), dt_s))
    segs = np.array(segs)
    n = robot.dof
    if len(segs) == 0:
        return RestToRest(P_, segs, np.array([0.0]), P_[:1].copy(), np.zeros((1, n)), np.zeros((1, n)))
    t = np.arange(0.0, segs.sum() + 0.5 * dt_s, dt_s)
    tr = RestToRest(P_, segs, t, np.zeros((len(t), n)), np.zeros((len(t), n)), np.zeros((len(t), n)))
    for k, tk in enumerate(t):
        tr.q[k], tr.qd[k], tr.qdd[k] = tr.sample(tk)
    return tr
