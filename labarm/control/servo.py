"""Position-based visual servoing (PBVS) with the DLS differential step.

The law (the paper's tracking phase, §4: "DLS-based visual servoing that resolves incremental
pose errors in real time without global re-planning"):

1. desired tool pose from the target estimate and the grasp offset:
   T_base_tcp* = T_base_obj · T_obj_tcp;
2. 6-D error in base-aligned axes, e = (p* − p, log(R* Rᵀ)) (:func:`labarm.lie.pose_error`,
   the paper's eq. 24/47 with the SO(3) log instead of Euler differences);
3. twist V = V_ff + K e with K = diag(k_v I, k_ω I) and V_ff the target's own velocity
   carried to the tool point (feed-forward: a target moving at constant speed is followed
   without steady lag), saturated at v_max / ω_max and rate-limited (Cartesian acceleration);
4. joint velocity q̇ = ``ik.differential_step(robot, q, V, dt)`` (DLS, eq. 41–46, with
   null-space posture and limits);
5. joint-space guard: velocity limits (uniform scaling), braking distance to the position
   limits (|q̇_i| ≤ √(2 a_i d_i)), acceleration limits (uniform scaling of Δq̇), so the
   command is always feasible, also when the target runs out of reach.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from labarm import kinematics, lie
from labarm._validate import check_q, check_rigid
from labarm.control.limits import jerk_limited_velocity, stop_speed
from labarm.errors import InputError
from labarm.robot import RobotModel

__all__ = [
    "ReachLimit",
    "ServoConfig",
    "ServoStep",
    "PBVSServo",
    "pbvs_twist",
    "point_twist",
    "point_acceleration",
    "limit_joint_velocity",
    "smooth_joint_velocity",
    "saturate_twist",
]

StepFn = Callable[..., np.ndarray]


@dataclass(frozen=True)
class ServoConfig:
    """Gains and limits of the servo (SI units).

    kp_lin_1_s, kp_ang_1_s: proportional gains on position [m → m/s] and rotation [rad → rad/s].
    v_max_m_s, w_max_rad_s: twist saturation.
    a_max_m_s2, alpha_max_rad_s2: Cartesian rate limit of the commanded twist.
    feedforward: add the target's velocity (from the target filter).
    qd_fraction, qdd_fraction: fraction of the robot's joint velocity/acceleration limits used.
    joint_margin_rad: keep-out band inside the position limits (braking stops before it).
    nullspace_gain: posture gain passed to the differential step (toward ``q_rest``).
    damping: DLS damping passed to the differential step (None: the solver's default).
    reference_hz: natural frequency of the critically damped second-order filter that turns
        the target stream into a C¹ reference (0 = use the target directly).
    reach_fraction: clamp the desired tool pose into this fraction of the arm's reach
        (:class:`ReachLimit`; None = off): a target out of reach is followed to the
        boundary, where the arm comes to rest instead of straining at the singularity.
    smoothing_s: time constant of the jerk-limited first-order filter on q̇ (0 = off).
    lift_accel_cap: give the jerk limiter the DLS velocity (within the velocity and braking
        limits) as the goal its no-overshoot rule winds down for, instead of the first-order
        filter's next sample (which caps every joint at ≈ 27 % of its acceleration limit; see
        docs/control.md). Off by default: with the default 30 ms filter it raises the jerk of a
        noisy stream; :meth:`for_tracking` turns it on with ``reference_hz=0, smoothing_s=0.1``.
    qddd_fraction: fraction of the robot's jerk limits the command stream may use: every
        step (tracking, braking, hand-overs) ends in :func:`~labarm.control.limits.jerk_limited_velocity`,
        so the finite differences of the commanded positions stay within qd_fraction,
        qdd_fraction and qddd_fraction of the model's limits by construction.
    """

    kp_lin_1_s: float = 3.0
    kp_ang_1_s: float = 3.0
    v_max_m_s: float = 0.25
    w_max_rad_s: float = 1.0
    a_max_m_s2: float = 1.0
    alpha_max_rad_s2: float = 4.0
    feedforward: bool = True
    qd_fraction: float = 0.9
    qdd_fraction: float = 0.9
    joint_margin_rad: float = math.radians(2.0)
    nullspace_gain: float = 0.5
    damping: float | None = None
    smoothing_s: float = 0.03
    reference_hz: float = 2.0
    reach_fraction: float | None = 0.95
    qddd_fraction: float = 0.95
    lift_accel_cap: bool = False
    accel_feedforward: bool = False

    @classmethod
    def for_tracking(cls, **changes) -> ServoConfig:
        """The tracking preset (issue 17; with ``labarm.control.TRACKING_FILTER``): the
        limiter's acceleration cap lifted (``lift_accel_cap``), no second-order reference filter
        (``reference_hz=0``: the target filter's prediction and velocity go straight in) and a
        100 ms velocity filter (``smoothing_s=0.1``) that keeps the jerk at the old default's;
        measured in docs/control.md ("Tracking fast targets"). ``changes`` override fields."""
        return cls(**{"lift_accel_cap": True, "reference_hz": 0.0, "smoothing_s": 0.1, **changes})

    def __post_init__(self) -> None:
        for name in ("kp_lin_1_s", "kp_ang_1_s", "v_max_m_s", "w_max_rad_s", "a_max_m_s2", "alpha_max_rad_s2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"ServoConfig.{name}: expected a finite value > 0, got {v}")
        for name in ("qd_fraction", "qdd_fraction", "qddd_fraction"):
            v = getattr(self, name)
            if not 0 < v <= 1:
                raise InputError(f"ServoConfig.{name}: expected 0 < value <= 1, got {v}")
        if not 0 <= self.joint_margin_rad < 0.5:
            raise InputError(f"ServoConfig.joint_margin_rad: expected 0 <= margin < 0.5 rad, got {self.joint_margin_rad}")
        if not (math.isfinite(self.smoothing_s) and self.smoothing_s >= 0):
            raise InputError(f"ServoConfig.smoothing_s: expected >= 0, got {self.smoothing_s}")
        if not (math.isfinite(self.reference_hz) and self.reference_hz >= 0):
            raise InputError(f"ServoConfig.reference_hz: expected >= 0, got {self.reference_hz}")
        if self.reach_fraction is not None and not 0.5 < self.reach_fraction <= 1.0:
            raise InputError(f"ServoConfig.reach_fraction: expected None or 0.5 < fraction <= 1, got {self.reach_fraction}")
        if not self.nullspace_gain >= 0:
            raise InputError(f"ServoConfig.nullspace_gain: expected >= 0, got {self.nullspace_gain}")


@dataclass(frozen=True)
class ServoStep:
    """One servo cycle: the joint velocity (n,) [rad/s] and next position set-point (n,) [rad],
    the commanded twist (6,) (v [m/s], ω [rad/s]) and the pose error (6,) (m, rad) it acted on."""

    qd: np.ndarray
    q_next: np.ndarray
    twist: np.ndarray
    error: np.ndarray


@dataclass(frozen=True, eq=False)
class ReachLimit:
    """Reachable set of a spherical-wrist arm (S-R-S like the iiwa, or any arm whose wrist
    centre lies on the tool axis): the wrist centre p_w = p_tcp − d_w·z_tcp must stay within
    r_max of the shoulder point p_s (fixed in the base frame: it lies on joint 1's axis).

    Attributes: shoulder_m (3,), wrist_offset_m d_w, reach_m r_max (shoulder → wrist, arm
    straight), fraction (of r_max allowed).

    When joints 1–3 turn about axes through the shoulder point and joints 5–7 about axes
    through the wrist centre (S-R-S), the shoulder → wrist distance is a function of the
    elbow angle alone, |r|²(θ) = C + 2R·cos(θ − φ) (law of cosines about the elbow axis), so
    the reach boundary is a band of the elbow joint around its straight angle φ:
    ``elbow`` = (joint index, φ, half-width) of the band |θ − φ| < w where |r| > fraction·r_max
    (None for other arms). The servo brakes the elbow before the band like before a joint
    limit, so the arm arrives at the boundary at rest instead of overshooting it."""

    shoulder_m: np.ndarray
    wrist_offset_m: float
    reach_m: float
    fraction: float = 0.97
    elbow: tuple[int, float, float] | None = None

    @classmethod
    def from_robot(cls, robot: RobotModel, fraction: float = 0.97) -> ReachLimit | None:
        """From the home geometry: shoulder = joint 2 origin, elbow = joint 4, wrist = joint 6
        (needs ≥ 6 joints, joint 2 on joint 1's axis and the wrist on the tool axis; None otherwise)."""
        if robot.dof < 6:
            return None
        P = robot.M_joints[:, :3, 3]
        S1 = robot.screw_axes[0]
        w1, v1 = S1[3:], S1[:3]
        if np.linalg.norm(w1) < 0.5:
            return None
        # distance of joint 2's origin from joint 1's axis (point on axis: w × v for a unit w)
        a1 = np.cross(w1, v1)
        if np.linalg.norm(np.cross(P[1] - a1, w1)) > 1e-6:
            return None
        M = robot.M
        z = M[:3, 2]
        d = M[:3, 3] - P[5]
        d_w = float(d @ z)
        if np.linalg.norm(d - d_w * z) > 1e-6 or d_w <= 0:
            return None
        reach = float(np.linalg.norm(P[3] - P[1]) + np.linalg.norm(P[5] - P[3]))
        return cls(P[1].copy(), d_w, reach, fraction, _elbow_band(robot, P[1], P[5], fraction * reach))

    def clamp(self, T_base_tcp) -> tuple[np.ndarray, bool]:
        """(T (4, 4), clamped): the pose translated (orientation kept) so its wrist centre is
        within fraction·r_max of the shoulder; ``clamped`` tells whether it had to move."""
        T = np.array(T_base_tcp, float)
        p_w = T[:3, 3] - self.wrist_offset_m * T[:3, 2]
        r = p_w - self.shoulder_m
        nr = float(np.linalg.norm(r))
        lim = self.fraction * self.reach_m
        if nr <= lim:
            return T, False
        T[:3, 3] += r * (lim / nr - 1.0)
        return T, True


def _elbow_band(robot: RobotModel, p_shoulder, p_wrist, r_lim: float, tol: float = 1e-6) -> tuple[int, float, float] | None:
    """(3, φ, w): the band |θ₄ − φ| < w of joint 4 (index 3) in which the shoulder → wrist
    distance exceeds ``r_lim``, for an arm whose joints 1–3 turn about the shoulder point and
    5–7 about the wrist centre (home geometry); None for any other arm or when no such band
    exists. Rotating b = p_w − p_e about the elbow axis w by θ:
    |r|² = |a|² + |b|² − 2 a·(b∥ + cos θ b⊥ + sin θ w × b⊥), a = p_s − p_e."""
    if robot.dof != 7:
        return None
    S = robot.screw_axes
    def through(i, p):  # joint i's axis passes through point p (space frame, home)
        w, v = S[i, 3:], S[i, :3]
        return np.linalg.norm(np.cross(w, v) - p + np.dot(p, w) * w - np.dot(np.cross(w, v), w) * w) < tol if np.linalg.norm(w) > 0.5 else False
    if not (all(through(i, p_shoulder) for i in (0, 1, 2)) and all(through(i, p_wrist) for i in (4, 5, 6))):
        return None
    w = S[3, 3:] / np.linalg.norm(S[3, 3:])
    p_e = robot.M_joints[3, :3, 3]
    a = np.asarray(p_shoulder, float) - p_e
    b = np.asarray(p_wrist, float) - p_e
    b_par = np.dot(b, w) * w
    b_perp = b - b_par
    C = float(a @ a + b @ b - 2.0 * a @ b_par)
    al, be = float(a @ b_perp), float(a @ np.cross(w, b_perp))
    R = math.hypot(al, be)
    if R < tol:
        return None
    c = (r_lim * r_lim - C) / (2.0 * R)  # |r|² = C + 2R cos(θ − φ) > r_lim² ⇔ cos(θ − φ) > c
    if not -1.0 < c < 1.0:
        return None
    return 3, math.atan2(-be, -al), math.acos(c)


def point_twist(twist_obj, p_obj, p_point) -> np.ndarray:
    """Twist (6,) of a point rigidly attached to a body: v_point = v_obj + ω × (p_point − p_obj).

    ``twist_obj`` = (v of the body origin, ω), base-aligned; positions (3,) in the base frame."""
    t = np.asarray(twist_obj, float)
    w = t[3:]
    return np.concatenate([t[:3] + np.cross(w, np.asarray(p_point, float) - np.asarray(p_obj, float)), w])


def point_acceleration(accel_obj, twist_obj, p_obj, p_point) -> np.ndarray:
    """Linear acceleration (3,) of a point rigidly attached to a body whose origin accelerates at
    ``accel_obj`` (3,) and turns at ω (``twist_obj[3:]``, angular acceleration taken as zero):
    a_point = a_obj + ω × (ω × (p_point − p_obj))."""
    w = np.asarray(twist_obj, float)[3:]
    r = np.asarray(p_point, float) - np.asarray(p_obj, float)
    return np.asarray(accel_obj, float) + np.cross(w, np.cross(w, r))


def pbvs_twist(T_base_tcp, T_base_tcp_des, twist_ff, kp_lin_1_s: float, kp_ang_1_s: float):
    """(twist (6,), error (6,)): V = V_ff + diag(k_v, k_ω) e with e = pose_error(T, T*)."""
    e = lie.pose_error(T_base_tcp, T_base_tcp_des)
    V = np.asarray(twist_ff, float).copy()
    V[:3] += kp_lin_1_s * e[:3]
    V[3:] += kp_ang_1_s * e[3:]
    return V, e


def saturate_twist(V, v_max: float, w_max: float) -> np.ndarray:
    """Scale the linear and angular parts of V (6,) down to norms ≤ v_max, w_max."""
    V = np.array(V, float)
    nv, nw = np.linalg.norm(V[:3]), np.linalg.norm(V[3:])
    if nv > v_max:
        V[:3] *= v_max / nv
    if nw > w_max:
        V[3:] *= w_max / nw
    return V


def limit_joint_velocity(
    robot: RobotModel,
    q,
    qd_des,
    qd_prev,
    dt_s: float,
    qd_fraction: float = 0.9,
    qdd_fraction: float = 0.9,
    margin_rad: float = math.radians(2.0),
) -> np.ndarray:
    """Make a joint velocity command (n,) feasible for one period ``dt_s``.

    In order: velocity limits by uniform scaling (direction kept); per joint, the speed
    toward a position limit is capped by the braking distance √(2 a d) (a = the joint's
    acceleration limit, d = distance to the limit minus ``margin_rad``), so the arm can
    always stop before the limit; the change from ``qd_prev`` is scaled uniformly to the
    acceleration limits.
    """
    n = robot.dof
    q = check_q("q", q, n)
    qd = check_q("qd_des", qd_des, n).copy()
    qd_prev = check_q("qd_prev", qd_prev, n)
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise InputError(f"dt_s: expected a finite value > 0, got {dt_s}")
    vmax = qd_fraction * robot.qd_max
    amax = qdd_fraction * robot.qdd_max
    s = np.max(np.abs(qd) / vmax)
    if s > 1.0:
        qd /= s
    # braking distance: reachable stop before q_upper − margin / after q_lower + margin;
    # the −a·dt term accounts for one period of travel before braking starts
    d_up = np.maximum(robot.q_upper - margin_rad - q, 0.0)
    d_lo = np.maximum(q - (robot.q_lower + margin_rad), 0.0)
    v_up = np.maximum(np.sqrt(2.0 * amax * d_up + (amax * dt_s) ** 2) - amax * dt_s, 0.0)
    v_lo = np.maximum(np.sqrt(2.0 * amax * d_lo + (amax * dt_s) ** 2) - amax * dt_s, 0.0)
    qd = np.clip(qd, -v_lo, v_up)
    dqd = qd - qd_prev
    s = np.max(np.abs(dqd) / (amax * dt_s))
    if s > 1.0:
        qd = qd_prev + dqd / s
    return qd


def smooth_joint_velocity(qd_des, qd_prev, qdd_prev, dt_s: float, tau_s: float, qdd_max, qddd_max=None):
    """(q̇, q̈): a first-order approach of q̇ to ``qd_des`` with time constant ``tau_s``,
    acceleration within ``qdd_max`` and, when ``qddd_max`` is given, changing by at most
    ``qddd_max·dt`` per period (uniform scaling): q̈* = (q̇* − q̇)/τ,
    q̈ = q̈_prev + sat(q̈* − q̈_prev), q̇ = q̇_prev + q̈ dt.

    The servo uses it without the jerk cap: inside the position loop a hard jerk limit at
    the iiwa's assumed 15–25 rad/s³ turns estimation noise into a limit cycle (measured);
    the reference filter upstream is what keeps the jerk low."""
    qd_des = np.asarray(qd_des, float)
    qd_prev = np.asarray(qd_prev, float)
    qdd_prev = np.asarray(qdd_prev, float)
    if tau_s <= 0:
        qd = qd_des
        return qd, (qd - qd_prev) / dt_s
    qdd_star = (qd_des - qd_prev) / max(tau_s, dt_s)
    s = np.max(np.abs(qdd_star) / qdd_max)
    if s > 1.0:
        qdd_star = qdd_star / s
    dqdd = qdd_star - qdd_prev
    if qddd_max is not None:
        s = np.max(np.abs(dqdd) / (np.asarray(qddd_max, float) * dt_s))
        if s > 1.0:
            dqdd = dqdd / s
    qdd = qdd_prev + dqdd
    return qd_prev + qdd * dt_s, qdd


def _default_step_fn() -> StepFn:
    from labarm import ik  # lazy: control depends on ik only when servoing

    return ik.differential_step


class PBVSServo:
    """Stateful PBVS controller for one target offset ``T_obj_tcp``.

    State: the previous joint velocity and twist (for the acceleration limits) and the rest
    posture for the null-space term. ``step`` is called every control period with the
    target pose predicted for that instant; ``brake`` decelerates to a stop.

    Args:
        robot: the arm model (end effector = the TCP).
        T_obj_tcp: desired tool pose in the object frame (4, 4), e.g. 15 cm in front of the
            face, tool z into it.
        config: gains and limits.
        step_fn: the differential IK step, ``step_fn(robot, q, twist, dt_s, **options)`` →
            q̇ (n,); default ``labarm.ik.differential_step``.
    """

    def __init__(self, robot: RobotModel, T_obj_tcp, config: ServoConfig | None = None, step_fn: StepFn | None = None) -> None:
        self.robot = robot
        self.T_obj_tcp = check_rigid("T_obj_tcp", T_obj_tcp).copy()
        self.config = config or ServoConfig()
        self._step_fn = step_fn
        self.q_rest: np.ndarray | None = None
        c = self.config
        self.reach = None if c.reach_fraction is None else ReachLimit.from_robot(robot, c.reach_fraction)
        self.reach_clamped = False
        self.reset()

    @property
    def step_fn(self) -> StepFn:
        if self._step_fn is None:
            self._step_fn = _default_step_fn()
        return self._step_fn

    def reset(self, qd0=None, twist0=None, q_rest=None, qdd0=None) -> None:
        """Start from joint velocity ``qd0``, acceleration ``qdd0`` and twist ``twist0`` (the
        previous phase's full command state at the hand-over; default rest). The jerk limit
        holds across the hand-over only when qd0 and qdd0 are the previous stream's own."""
        n = self.robot.dof
        self.qd_prev = np.zeros(n) if qd0 is None else check_q("qd0", qd0, n).copy()
        self.twist_prev = np.zeros(6) if twist0 is None else np.asarray(twist0, float).copy()
        self.qdd_prev = np.zeros(n) if qdd0 is None else check_q("qdd0", qdd0, n).copy()
        self._ref = None  # (p (3,), R (3, 3), V (6,)) of the smoothed object reference
        if q_rest is not None:
            self.q_rest = check_q("q_rest", q_rest, n).copy()

    def _reference(self, T_base_obj, twist_obj, dt_s: float):
        """Critically damped 2nd-order tracking of the target: ë = −ω² e − 2ω ė on SE(3)
        (position and rotation vector), with the target's own twist as velocity reference."""
        wn = 2.0 * math.pi * self.config.reference_hz
        T = np.asarray(T_base_obj, float)
        V_t = np.asarray(twist_obj, float)
        if wn == 0.0:
            return T, V_t
        if self._ref is None:
            self._ref = (T[:3, 3].copy(), T[:3, :3].copy(), V_t.copy())
            return T, V_t
        p, R, V = self._ref
        e = np.concatenate([T[:3, 3] - p, lie.so3_log(T[:3, :3] @ R.T)])
        a = wn * wn * e + 2.0 * wn * (V_t - V)
        V = V + a * dt_s
        p = p + V[:3] * dt_s
        R = lie.so3_exp(V[3:] * dt_s) @ R
        self._ref = (p, R, V)
        return lie.make_transform(R, p), V

    def desired_tcp(self, T_base_obj) -> np.ndarray:
        """T_base_tcp* = T_base_obj · T_obj_tcp (4, 4)."""
        return np.asarray(T_base_obj, float) @ self.T_obj_tcp

    def _finish(self, q, qd_des, dt_s, twist, e, smooth: bool = True) -> ServoStep:
        c = self.config
        r = self.robot
        vmax, amax, jmax = c.qd_fraction * r.qd_max, c.qdd_fraction * r.qdd_max, c.qddd_fraction * r.qddd_max
        # braking goes straight to the jerk-limited step (it reaches rest in finite time;
        # the first-order filter would only approach it exponentially)
        qd_s = smooth_joint_velocity(qd_des, self.qd_prev, self.qdd_prev, dt_s, c.smoothing_s, amax)[0] if smooth else np.asarray(qd_des, float)
        qd = limit_joint_velocity(r, q, qd_s, self.qd_prev, dt_s, c.qd_fraction, c.qdd_fraction, c.joint_margin_rad)
        # keep-out band inside the limits; a joint already inside the band is not pushed out
        # in one jump (that would fake a velocity), it just may not go further in
        lo = np.minimum(q, self.robot.q_lower + 0.5 * c.joint_margin_rad)
        hi = np.maximum(q, self.robot.q_upper - 0.5 * c.joint_margin_rad)
        qd = (np.clip(q + qd * dt_s, lo, hi) - q) / dt_s
        # jerk-limited stop before the keep-out band (one period of travel and the current
        # acceleration's wind-down included), then the jerk-limited step itself
        d_up = r.q_upper - c.joint_margin_rad - q - np.abs(self.qd_prev) * dt_s - np.maximum(self.qdd_prev, 0.0) ** 3 / (6.0 * jmax * jmax)
        d_lo = q - (r.q_lower + c.joint_margin_rad) - np.abs(self.qd_prev) * dt_s - np.maximum(-self.qdd_prev, 0.0) ** 3 / (6.0 * jmax * jmax)
        v_lo, v_up = stop_speed(d_lo, amax, jmax), stop_speed(d_up, amax, jmax)
        self._brake_before_reach(q, dt_s, amax, jmax, v_lo, v_up)
        qd = np.clip(qd, -v_lo, v_up)
        goal = None
        if smooth and c.lift_accel_cap:
            # the limiter's no-overshoot rule winds down toward where the filter is heading (the
            # DLS velocity within the velocity and braking limits), not toward the filter's next sample
            g = np.asarray(qd_des, float)
            s = float(np.max(np.abs(g) / vmax))
            goal = np.clip(g / s if s > 1.0 else g, -v_lo, v_up)
        qd, qdd = jerk_limited_velocity(qd, self.qd_prev, self.qdd_prev, dt_s, vmax, amax, jmax, qd_goal=goal)
        q_next = np.clip(q + qd * dt_s, r.q_lower, r.q_upper)  # the hard limits: never reached in practice
        qd = (q_next - q) / dt_s
        self.qdd_prev = (qd - self.qd_prev) / dt_s
        self.qd_prev = qd
        self.twist_prev = twist
        return ServoStep(qd=qd, q_next=q_next, twist=twist, error=e)

    def _brake_before_reach(self, q, dt_s: float, amax, jmax, v_lo, v_up) -> None:
        """The reach boundary as a position limit of the elbow (:class:`ReachLimit`
        ``elbow``): cap its speed toward the band |θ − φ| < w so that a jerk-limited stop
        (one period of travel and the acceleration's wind-down included) ends before the
        band; inside the band it may only leave. Updates ``v_lo``/``v_up`` (n,) in place."""
        band = None if self.reach is None else self.reach.elbow
        if band is None:
            return
        i, phi, w = band
        x = math.remainder(float(q[i]) - phi, 2.0 * math.pi)
        v, a = float(self.qd_prev[i]), float(self.qdd_prev[i])
        if x <= -w:  # below the band: it is an upper limit
            d = -w - x - abs(v) * dt_s - max(a, 0.0) ** 3 / (6.0 * jmax[i] ** 2)
            v_up[i] = min(v_up[i], float(stop_speed(d, amax[i], jmax[i])))
        elif x >= w:  # above the band: a lower limit
            d = x - w - abs(v) * dt_s - max(-a, 0.0) ** 3 / (6.0 * jmax[i] ** 2)
            v_lo[i] = min(v_lo[i], float(stop_speed(d, amax[i], jmax[i])))
        elif x < 0.0:
            v_up[i] = 0.0
        else:
            v_lo[i] = 0.0

    def step(self, q, T_base_obj, twist_obj, dt_s: float, weight: float = 1.0, accel_obj=None) -> ServoStep:
        """One PBVS cycle at joint set-point ``q`` (n,).

        Args:
            T_base_obj: target pose (4, 4) predicted for this instant.
            twist_obj: target twist (6,) (v of its origin, ω), base-aligned.
            dt_s: control period [s].
            weight: 0…1 blend of the servo twist (the watchdog's hand-over/re-acquisition
                ramp; 0 = come to rest).
        """
        c = self.config
        q = check_q("q", q, self.robot.dof)
        T_base_tcp = kinematics.fk(self.robot, q)
        T_base_obj, twist_obj = self._reference(T_base_obj, twist_obj, dt_s)
        T_des = self.desired_tcp(T_base_obj)
        ff = point_twist(twist_obj, np.asarray(T_base_obj)[:3, 3], T_des[:3, 3]) if c.feedforward else np.zeros(6)
        if c.feedforward and c.accel_feedforward and accel_obj is not None and c.smoothing_s > 0:
            # lead of the first-order velocity filter: it passes v + τ·v̇ as v (no lag on a smooth target)
            ff[:3] += c.smoothing_s * point_acceleration(accel_obj, twist_obj, np.asarray(T_base_obj)[:3, 3], T_des[:3, 3])
        self.reach_clamped = False
        if self.reach is not None:
            T_des, self.reach_clamped = self.reach.clamp(T_des)
            if self.reach_clamped:
                ff = np.zeros(6)  # the boundary point does not move with the target
        V, e = pbvs_twist(T_base_tcp, T_des, ff, c.kp_lin_1_s, c.kp_ang_1_s)
        V = saturate_twist(float(np.clip(weight, 0.0, 1.0)) * V, c.v_max_m_s, c.w_max_rad_s)
        # Cartesian rate limit
        dV = V - self.twist_prev
        lim = np.array([c.a_max_m_s2] * 3 + [c.alpha_max_rad_s2] * 3) * dt_s
        nv, nw = np.linalg.norm(dV[:3]), np.linalg.norm(dV[3:])
        if nv > lim[0]:
            dV[:3] *= lim[0] / nv
        if nw > lim[3]:
            dV[3:] *= lim[3] / nw
        V = self.twist_prev + dV
        opts = {"q_rest": self.q_rest, "nullspace_gain": c.nullspace_gain, "qd_max": c.qd_fraction * self.robot.qd_max}
        if c.damping is not None:
            opts["damping"] = c.damping
        qd_des = np.asarray(self.step_fn(self.robot, q, V, dt_s, **opts), float)
        if qd_des.shape != (self.robot.dof,) or not np.isfinite(qd_des).all():
            qd_des = np.zeros(self.robot.dof)
        return self._finish(q, qd_des, dt_s, V, e)

    def brake(self, q, dt_s: float) -> ServoStep:
        """Decelerate to rest within the velocity, acceleration and jerk limits (the
        watchdog's hold; from any state of the stream, in finite time)."""
        q = check_q("q", q, self.robot.dof)
        c = self.config
        lim_v = c.a_max_m_s2 * dt_s
        lim_w = c.alpha_max_rad_s2 * dt_s
        V = self.twist_prev.copy()
        nv, nw = np.linalg.norm(V[:3]), np.linalg.norm(V[3:])
        V[:3] *= max(nv - lim_v, 0.0) / nv if nv > 0 else 0.0
        V[3:] *= max(nw - lim_w, 0.0) / nw if nw > 0 else 0.0
        return self._finish(q, np.zeros(self.robot.dof), dt_s, V, np.zeros(6), smooth=False)
