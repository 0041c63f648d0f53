"""Null-space (redundancy) terms: the projector I − J⁺J and the secondary objectives."""

from __future__ import annotations

import numpy as np

from labarm._validate import as_float_array, check_finite
from labarm.errors import InputError
from labarm.ik.common import check_vector, model_constants
from labarm.robot import RobotModel

__all__ = ["nullspace_projector", "joint_limit_gradient", "rest_posture_velocity"]


def nullspace_projector(J, rcond: float = 1e-10) -> np.ndarray:
    """N = I − J⁺J (n, n) for J (6, n): J N = 0, N symmetric idempotent. Singular values below
    ``rcond``·σ_max count as zero, so at a singularity N also admits the lost direction."""
    J = check_finite("J", as_float_array("J", J))
    if J.ndim != 2:
        raise InputError(f"J: expected shape (m, n), got {J.shape}")
    n = J.shape[1]
    _, s, Vt = np.linalg.svd(J)
    r = int(np.sum(s > rcond * (s[0] if s.size else 0.0))) if s.size else 0
    V = Vt[:r]
    return np.eye(n) - V.T @ V


def joint_limit_gradient(robot: RobotModel, q) -> np.ndarray:
    """z = −(q − q_mid)/h² (n,), h the half range: the descent direction of Liégeois' (1977)
    joint-range criterion H = Σ ((q_i − mid_i)/h_i)²/2; zero for unlimited joints."""
    c = model_constants(robot)
    q = check_vector("q", q, c.lo.shape[0])
    with np.errstate(invalid="ignore"):
        z = np.where(np.isfinite(c.half_range), -(q - c.mid) / c.half_range**2, 0.0)
    return z


def rest_posture_velocity(robot: RobotModel, q, q_rest, gain: float = 1.0) -> np.ndarray:
    """z = gain·(q_rest − q) (n,): the pull toward a rest posture."""
    c = model_constants(robot)
    n = c.lo.shape[0]
    return float(gain) * (check_vector("q_rest", q_rest, n) - check_vector("q", q, n))
