"""Constant-velocity SE(3) estimate of the target from pose measurements at camera rate.

The servo runs faster than the camera and must not see a step each time a new estimate
arrives, so the loop keeps an alpha-beta filter on the object pose (position and rotation
vector about the prediction, i.e. on SE(3), never on Euler angles):

    predict:  p⁻ = p + v Δt,          R⁻ = exp([ω] Δt) R
    innovate: r_p = p_m − p⁻,         r_R = log(R_m R⁻ᵀ)
    correct:  p = p⁻ + α r_p,         R = exp([α_R r_R]) R⁻
              v = v + (β / Δt) r_p,   ω = ω + (β_R / Δt) r_R

A constant-velocity target is tracked without lag (the alpha-beta filter is type 2), and
measurement noise is attenuated. So that the servo sees no step when a correction arrives,
:meth:`TargetFilter.predict` blends from the prediction of the previous state to that of
the corrected one over ``blend_s`` after the correction was applied (smoothstep weight). Innovations above a gate are outliers (a wrong homography)
unless two successive gated measurements agree with each other, which means the target
really jumped (e.g. it moved while occluded): then the filter restarts there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labarm import lie
from labarm._validate import check_rigid
from labarm.errors import InputError

__all__ = ["TargetFilterConfig", "TargetFilter", "TRACKING_FILTER"]


@dataclass(frozen=True)
class TargetFilterConfig:
    """Tunables of :class:`TargetFilter`.

    alpha, beta: position/velocity correction gains (0 < α ≤ 1, 0 ≤ β < 4 − 2α).
    gamma: acceleration gain of the position (alpha-beta-gamma filter; 0 = constant velocity):
        a target that speeds up or reverses is followed without the velocity lag of an
        alpha-beta filter. The acceleration is extrapolated at most ``accel_horizon_s`` and
        clamped at ``max_accel_m_s2``.
    alpha_rot, beta_rot: the same for the orientation (rotation estimates of a planar target
        are noisier, and a 15 cm stand-off turns 1° of rotation noise into 2.6 mm at the tool).
    gate_m, gate_rad: innovation above which a measurement is an outlier.
    max_speed_m_s, max_rate_rad_s: clamp of the estimated target velocity.
    blend_s: time over which a correction is blended into the prediction (0 = jump).
    poly_window: 0 = the alpha-beta-gamma position filter above; N ≥ 3 = the position, velocity
        and acceleration are instead those of a least-squares quadratic in time through the last
        N accepted measurements (at their capture times), evaluated at the newest one (a
        Savitzky–Golay fit on an irregular time base: no lag for a constant acceleration, noise
        averaged over the window); the rotation keeps its alpha-beta filter.
    """

    alpha: float = 0.7
    beta: float = 0.7
    gamma: float = 0.1
    accel_horizon_s: float = 0.25
    max_accel_m_s2: float = 1.0
    alpha_rot: float = 0.3
    beta_rot: float = 0.04
    gate_m: float = 0.04
    gate_rad: float = 0.25
    max_speed_m_s: float = 0.3
    max_rate_rad_s: float = 1.0
    blend_s: float = 1.0 / 15.0
    poly_window: int = 0

    def __post_init__(self) -> None:
        for a, b in (("alpha", "beta"), ("alpha_rot", "beta_rot")):
            va, vb = getattr(self, a), getattr(self, b)
            if not 0.0 < va <= 1.0:
                raise InputError(f"{a}: expected 0 < {a} <= 1, got {va}")
            if not 0.0 <= vb < 4.0 - 2.0 * va:
                raise InputError(f"{b}: expected 0 <= {b} < 4 - 2 {a} = {4 - 2 * va}, got {vb}")
        if not 0.0 <= self.gamma < self.alpha * self.beta / (2.0 - self.alpha):
            raise InputError(f"gamma: expected 0 <= gamma < alpha·beta/(2 − alpha) = {self.alpha * self.beta / (2 - self.alpha)}, got {self.gamma}")
        if not (self.accel_horizon_s >= 0 and self.max_accel_m_s2 > 0):
            raise InputError(f"accel_horizon_s must be >= 0 and max_accel_m_s2 > 0, got {self.accel_horizon_s}, {self.max_accel_m_s2}")
        if not (isinstance(self.poly_window, int) and (self.poly_window == 0 or self.poly_window >= 3)):
            raise InputError(f"poly_window: expected 0 (off) or an int >= 3, got {self.poly_window!r}")
        if not self.blend_s >= 0:
            raise InputError(f"blend_s: expected >= 0, got {self.blend_s}")
        for name in ("gate_m", "gate_rad", "max_speed_m_s", "max_rate_rad_s"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name}: expected > 0, got {getattr(self, name)}")


# the target filter of the tracking preset (issue 17; with ServoConfig.for_tracking): position, velocity, acceleration from
# a quadratic through the last four measurements (docs/control.md, "Tracking fast targets")
TRACKING_FILTER = TargetFilterConfig(poly_window=4)


class TargetFilter:
    """Alpha-beta filter of a rigid target's pose in the robot base frame."""

    def __init__(self, config: TargetFilterConfig | None = None) -> None:
        self.config = config or TargetFilterConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the target (the next measurement initialises it)."""
        self._p = None
        self._R = None
        self._v = np.zeros(3)
        self._a = np.zeros(3)
        self._w = np.zeros(3)
        self._t = None
        self._hist: list = []  # (t, p) of the accepted measurements since the last (re)start (poly_window)
        self._pending = None  # a gated measurement (T, t) waiting for confirmation
        self._prev = None  # (p, R, v, w, t) before the last correction, for the blend
        self._t_applied = None
        self.n_rejected = 0

    @property
    def initialized(self) -> bool:
        return self._p is not None

    @property
    def t_s(self) -> float | None:
        """Time of the last accepted measurement [s]."""
        return self._t

    def _predict(self, t_s: float):
        """(p, v, R) predicted at t_s from the current state (no horizon cap)."""
        dt = t_s - self._t
        ta = min(dt, self.config.accel_horizon_s)
        p = self._p + self._v * dt + self._a * (0.5 * ta * ta + ta * (dt - ta))
        return p, self._v + self._a * ta, lie.so3_exp(self._w * dt) @ self._R

    def update(self, T_base_obj, t_s: float, t_now: float | None = None) -> bool:
        """Fuse one measurement (4, 4) taken at ``t_s`` (applied at ``t_now``, default ``t_s``:
        the blend of :meth:`predict` starts then); True when accepted, False if gated out."""
        prev = None if self._p is None else (self._p.copy(), self._R.copy(), self._v.copy(), self._w.copy(), self._a.copy(), self._t)
        ok = self._update(T_base_obj, t_s)
        if ok:
            self._prev = prev
            self._t_applied = float(t_s if t_now is None else t_now)
        return ok

    def _update(self, T_base_obj, t_s: float) -> bool:
        T = check_rigid("T_base_obj", T_base_obj, atol=1e-4)
        p_m, R_m = T[:3, 3].copy(), lie.project_to_so3(T[:3, :3])
        cfg = self.config
        if self._p is None:
            self._p, self._R, self._t = p_m, R_m, float(t_s)
            self._v[:] = 0.0
            self._w[:] = 0.0
            self._a[:] = 0.0
            self._hist = [(float(t_s), p_m.copy())]
            return True
        dt = float(t_s) - self._t
        if dt <= 0.0:
            return False  # stale or duplicate measurement
        p_pred, v_pred, R_pred = self._predict(t_s)
        r_p = p_m - p_pred
        r_R = lie.so3_log(R_m @ R_pred.T)
        if np.linalg.norm(r_p) > cfg.gate_m or np.linalg.norm(r_R) > cfg.gate_rad:
            pend = self._pending
            self._pending = (p_m, R_m, float(t_s))
            if pend is not None and float(t_s) - pend[2] < 1.0:
                dp = np.linalg.norm(p_m - pend[0])
                dr = lie.rotation_distance(R_m, pend[1])
                span = float(t_s) - pend[2]
                if dp <= cfg.gate_m + cfg.max_speed_m_s * span and dr <= cfg.gate_rad + cfg.max_rate_rad_s * span:
                    # two consistent measurements far from the prediction: the target moved; restart
                    self._p, self._R, self._t = p_m, R_m, float(t_s)
                    self._v = np.clip((p_m - pend[0]) / max(span, 1e-3), -cfg.max_speed_m_s, cfg.max_speed_m_s)
                    self._w[:] = 0.0
                    self._a[:] = 0.0
                    self._pending = None
                    self._hist = [(pend[2], pend[0].copy()), (float(t_s), p_m.copy())]
                    return True
            self.n_rejected += 1
            return False
        self._pending = None
        self._p = p_pred + cfg.alpha * r_p
        self._R = lie.so3_exp(cfg.alpha_rot * r_R) @ R_pred
        self._v = v_pred + (cfg.beta / dt) * r_p
        self._a = self._a + (2.0 * cfg.gamma / (dt * dt)) * r_p
        na = np.linalg.norm(self._a)
        if na > cfg.max_accel_m_s2:
            self._a *= cfg.max_accel_m_s2 / na
        self._w = self._w + (cfg.beta_rot / dt) * r_R
        sp = np.linalg.norm(self._v)
        if sp > cfg.max_speed_m_s:
            self._v *= cfg.max_speed_m_s / sp
        rt = np.linalg.norm(self._w)
        if rt > cfg.max_rate_rad_s:
            self._w *= cfg.max_rate_rad_s / rt
        self._t = float(t_s)
        if cfg.poly_window:
            self._fit_poly(float(t_s), p_m)
        return True

    def _fit_poly(self, t_s: float, p_m: np.ndarray) -> None:
        """Position, velocity, acceleration at ``t_s`` from the least-squares quadratic through the
        last ``poly_window`` accepted measurements (linear with fewer than 3 of them)."""
        cfg = self.config
        self._hist.append((t_s, p_m.copy()))
        self._hist = self._hist[-cfg.poly_window:]
        if len(self._hist) < 3:
            return  # the alpha-beta-gamma state until the window has three points
        tau = np.array([h[0] for h in self._hist]) - t_s
        P = np.array([h[1] for h in self._hist])
        A = np.column_stack([np.ones_like(tau), tau, tau * tau])
        c, *_ = np.linalg.lstsq(A, P, rcond=None)
        self._p = c[0]
        self._v = c[1]
        a = 2.0 * c[2]
        na = float(np.linalg.norm(a))
        self._a = a * (cfg.max_accel_m_s2 / na) if na > cfg.max_accel_m_s2 else a
        sp = float(np.linalg.norm(self._v))
        if sp > cfg.max_speed_m_s:
            self._v = self._v * (cfg.max_speed_m_s / sp)

    def predict(self, t_s: float, horizon_s: float = 0.5):
        """(T_base_obj (4, 4), twist (6,) = (v, ω) of the object origin) predicted at ``t_s``.

        Extrapolation is capped at ``horizon_s`` past the last measurement (beyond that the
        pose is frozen there and the velocity reported as zero)."""
        if self._p is None:
            raise InputError("TargetFilter.predict: no measurement yet; call update() first")
        p, R, V = self._predict_state(self._p, self._R, self._v, self._w, self._a, self._t, t_s, horizon_s, self.config.accel_horizon_s)
        b = self.config.blend_s
        if self._prev is not None and b > 0 and t_s < self._t_applied + b:
            x = min(max((t_s - self._t_applied) / b, 0.0), 1.0)
            s = x * x * (3.0 - 2.0 * x)
            p0, R0, V0 = self._predict_state(*self._prev, t_s, horizon_s, self.config.accel_horizon_s)
            p = p0 + s * (p - p0)
            R = lie.so3_exp(s * lie.so3_log(R @ R0.T)) @ R0
            V = V0 + s * (V - V0)
        return lie.make_transform(R, p), V

    def acceleration(self, t_s: float, horizon_s: float = 0.5) -> np.ndarray:
        """Linear acceleration (3,) [m/s²] of the object origin predicted at ``t_s``: the filter's
        acceleration while within ``accel_horizon_s`` (and ``horizon_s``) of the last measurement,
        zero beyond (as :meth:`predict` extrapolates); blended like :meth:`predict`."""
        if self._p is None:
            raise InputError("TargetFilter.acceleration: no measurement yet; call update() first")

        def acc(a, t0):
            dt = float(t_s) - t0
            return a.copy() if dt <= min(horizon_s, self.config.accel_horizon_s) else np.zeros(3)

        a = acc(self._a, self._t)
        b = self.config.blend_s
        if self._prev is not None and b > 0 and t_s < self._t_applied + b:
            x = min(max((t_s - self._t_applied) / b, 0.0), 1.0)
            a0 = acc(self._prev[4], self._prev[5])
            a = a0 + x * x * (3.0 - 2.0 * x) * (a - a0)
        return a

    @staticmethod
    def _predict_state(p, R, v, w, a, t0, t_s, horizon_s, accel_horizon_s):
        dt = min(float(t_s) - t0, horizon_s)
        ta = min(dt, accel_horizon_s)
        p_t = p + v * dt + a * (0.5 * ta * ta + ta * (dt - ta))
        if float(t_s) - t0 > horizon_s:
            return p_t, lie.so3_exp(w * dt) @ R, np.zeros(6)
        return p_t, lie.so3_exp(w * dt) @ R, np.concatenate([v + a * ta, w])
