"""One differential IK step: the joint velocity that realises a desired end-effector twist.

Called at camera rate by the visual-servo loop; a call costs tens of microseconds (one
compiled pass: FK + point Jacobian, a 6×n SVD, the null-space projection, the limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labarm._validate import as_float_array, check_finite
from labarm.errors import InputError
from labarm.ik import _kernels as K
from labarm.ik.common import check_seed, check_vector, model_constants
from labarm.robot import RobotModel

__all__ = ["differential_step", "differential_step_info", "DifferentialInfo"]


@dataclass(frozen=True)
class DifferentialInfo:
    """Diagnostics of one step: qd (n,) rad/s; sigma_min of the Jacobian it solved with;
    velocity_scale ∈ (0, 1] applied for the velocity limits; saturated = joints held at a
    position bound."""

    qd: np.ndarray
    sigma_min: float
    velocity_scale: float
    saturated: int


def _number(name, x, lo=0.0, strict=False):
    try:
        x = float(x)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name}: expected a number, got {x!r}") from None
    if not math.isfinite(x) or x < lo or (strict and x <= lo):
        raise InputError(f"{name}: expected a finite number {'>' if strict else '≥'} {lo}, got {x!r}")
    return x


def differential_step_info(robot: RobotModel, q, twist, dt_s: float, *, damping: float = 1e-3,
                           q_rest=None, nullspace_gain: float = 0.0, limit_gain: float = 0.0,
                           qd_max=None, position_margin_rad: float = math.radians(1.0),
                           singular_threshold: float = 0.04, damping_max: float = 0.08) -> DifferentialInfo:
    """:func:`differential_step` with its diagnostics."""
    c = model_constants(robot)
    n = c.lo.shape[0]
    q = check_vector("q", q, n)  # may lie slightly outside the limits (a simulator's soft limits)
    tw = check_finite("twist", as_float_array("twist", twist))
    if tw.shape != (6,):
        raise InputError(f"twist: expected shape (6,) = (v, ω), got {tw.shape}")
    dt = _number("dt_s", dt_s, strict=True)
    lam_min = _number("damping", damping)
    lam_max = _number("damping_max", damping_max)
    sig0 = _number("singular_threshold", singular_threshold, strict=True)
    margin = _number("position_margin_rad", position_margin_rad)
    k_rest = _number("nullspace_gain", nullspace_gain)
    k_lim = _number("limit_gain", limit_gain)
    if qd_max is None:
        vmax = c.qd_max
    else:
        vmax = check_finite("qd_max", as_float_array("qd_max", qd_max))
        if vmax.ndim == 0:
            vmax = np.full(n, float(vmax))
        if vmax.shape != (n,) or np.any(vmax <= 0):
            raise InputError(f"qd_max: expected a positive scalar or shape ({n},), got {vmax!r}")
        vmax = np.ascontiguousarray(vmax)
    if q_rest is None:
        qr, use_rest = np.zeros(n), False
    else:
        qr, use_rest = check_seed("q_rest", q_rest, c, n, (n,)), k_rest > 0
    qd = np.empty(n)
    smin, scale, nsat = K.differential(q, np.ascontiguousarray(tw), dt, c.v, c.w, c.M, c.lo, c.hi, vmax, c.mid,
                                       c.half_range, qr, use_rest, k_rest, k_lim, lam_min, lam_max, sig0, margin, qd)
    return DifferentialInfo(qd=qd, sigma_min=float(smin), velocity_scale=float(scale), saturated=int(nsat))


def differential_step(robot: RobotModel, q, twist, dt_s: float, *, damping: float = 1e-3, q_rest=None,
                      nullspace_gain: float = 0.0, limit_gain: float = 0.0, qd_max=None,
                      position_margin_rad: float = math.radians(1.0), singular_threshold: float = 0.04,
                      damping_max: float = 0.08) -> np.ndarray:
    """Joint velocity qd (n,) rad/s realising the end-effector twist (6,) = (v [m/s], ω [rad/s])
    in base-aligned axes at the end effector (the "point" Jacobian convention).

    Args:
        robot, q: the arm and its measured configuration (n,). A q outside the limits (a
            simulator's soft limits) is accepted: no joint then moves further out.
        twist: desired (v, ω) of the end effector.
        dt_s: the control period; no joint leaves [q_lower + margin, q_upper − margin] within it
            (a joint already inside the margin may not move further toward its limit).
        damping: λ_min, the damping always applied (tiny: accuracy away from singularities).
        singular_threshold, damping_max: adaptive damping λ² = λ_min² + λ_max²(1 − (σ_min/σ₀)²)
            when σ_min(J) < σ₀ = ``singular_threshold``, λ_max = ``damping_max``.
        q_rest, nullspace_gain: null-space pull gain·(q_rest − q) [1/s] toward a rest posture.
        limit_gain: null-space push away from the joint limits [1/s] (Liégeois' gradient).
        qd_max: scalar or (n,) velocity limits; None → the model's. Exceeding them scales the
            whole velocity uniformly (direction preserved).
        position_margin_rad: distance kept from the position limits.

    Joints that would cross a position bound are saturated at it and the task re-solved with
    the others (saturation in the null space); the null-space terms never disturb the task
    (J·(I − J⁺J) = 0).
    """
    return differential_step_info(robot, q, twist, dt_s, damping=damping, q_rest=q_rest, nullspace_gain=nullspace_gain,
                                  limit_gain=limit_gain, qd_max=qd_max, position_margin_rad=position_margin_rad,
                                  singular_threshold=singular_threshold, damping_max=damping_max).qd
