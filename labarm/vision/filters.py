"""Temporal filtering of poses on SE(3) (the paper's "temporally filtered before publication"),
done on the group — never on Euler angles.

:class:`SE3Filter` is an alpha-beta (g-h) filter on SE(3) with a body-frame velocity twist:

    predict:   T⁻ = T · exp(ξ Δt)
    innovate:  e  = log(T⁻⁻¹ · T_meas)            (6,), (v, ω) in the object frame
    correct:   T  = T⁻ · exp(α e),   ξ ← ξ + (β / Δt) e

``beta = 0`` is a plain exponential moving average on the group. α and β may be given for a
reference rate or derived from a time constant. Measurements whose innovation exceeds the
gates are treated as outliers; after ``reset_after`` consecutive outliers the filter jumps to
the measurement (the object really moved).
"""

from __future__ import annotations

import math

import numpy as np

from labarm._validate import check_rigid
from labarm.errors import InputError
from labarm.lie import se3_exp, se3_log

__all__ = ["SE3Filter"]


class SE3Filter:
    """Alpha-beta filter on SE(3).

    alpha: position/orientation gain in (0, 1] (1 = no smoothing). beta: velocity gain ≥ 0
    (0 = no velocity state). max_jump_m / max_jump_rad: innovation gates. reset_after:
    consecutive gated measurements before re-initializing. max_gap_s: a longer pause between
    measurements re-initializes too.
    """

    def __init__(self, alpha: float = 0.5, beta: float = 0.1, *, max_jump_m: float = 0.05,
                 max_jump_rad: float = math.radians(20.0), reset_after: int = 3, max_gap_s: float = 1.0):
        if not 0.0 < alpha <= 1.0:
            raise InputError(f"alpha: expected a gain in (0, 1], got {alpha}")
        if not 0.0 <= beta < 2.0:
            raise InputError(f"beta: expected a gain in [0, 2), got {beta}")
        if max_jump_m <= 0 or max_jump_rad <= 0:
            raise InputError("max_jump_m, max_jump_rad: expected positive gates")
        self.alpha, self.beta = float(alpha), float(beta)
        self.max_jump_m, self.max_jump_rad = float(max_jump_m), float(max_jump_rad)
        self.reset_after = int(reset_after)
        self.max_gap_s = float(max_gap_s)
        self.reset()

    def reset(self) -> None:
        self.T: np.ndarray | None = None
        self.xi = np.zeros(6)
        self.t_s: float | None = None
        self._outliers = 0

    @property
    def initialized(self) -> bool:
        return self.T is not None

    def predict(self, t_s: float) -> np.ndarray | None:
        """Pose extrapolated to ``t_s`` (None before the first measurement)."""
        if self.T is None:
            return None
        dt = max(0.0, float(t_s) - self.t_s)
        return self.T @ se3_exp(self.xi * dt)

    def update(self, T_meas, t_s: float) -> np.ndarray:
        """Fuse a measurement (4, 4) taken at ``t_s`` seconds; returns the filtered pose."""
        T_meas = check_rigid("T_meas", T_meas, atol=1e-5)
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise InputError(f"t_s: expected a finite time in seconds, got {t_s}")
        if self.T is None or t_s - self.t_s > self.max_gap_s or t_s < self.t_s:
            self.T, self.xi, self.t_s, self._outliers = T_meas.copy(), np.zeros(6), t_s, 0
            return self.T.copy()
        dt = t_s - self.t_s
        T_pred = self.predict(t_s)
        e = se3_log(_rigidify(np.linalg.inv(T_pred) @ T_meas))
        dp = np.linalg.norm(T_pred[:3, :3] @ e[:3])
        dth = np.linalg.norm(e[3:])
        if dp > self.max_jump_m or dth > self.max_jump_rad:
            self._outliers += 1
            if self._outliers >= self.reset_after:
                self.T, self.xi, self.t_s, self._outliers = T_meas.copy(), np.zeros(6), t_s, 0
                return self.T.copy()
            self.T, self.t_s = _rigidify(T_pred), t_s
            return self.T.copy()
        self._outliers = 0
        self.T = _rigidify(T_pred @ se3_exp(self.alpha * e))
        if self.beta > 0 and dt > 0:
            self.xi = self.xi + (self.beta / dt) * e
        self.t_s = t_s
        return self.T.copy()


def _rigidify(T: np.ndarray) -> np.ndarray:
    """Re-orthonormalize the rotation (drift of repeated products)."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, 2] *= -1
        R = U @ Vt
    out = np.array(T, dtype=float, copy=True)
    out[:3, :3] = R
    out[3] = [0.0, 0.0, 0.0, 1.0]
    return out
