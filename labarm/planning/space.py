"""Joint space: sampling (uniform and informed), distance, interpolation, edge discretization.

The metric is Euclidean in radians, so a path's length is Σ‖q_{k+1} − q_k‖ (the quantity
RRT* minimizes and `labarm bench plan` reports, the same as OMPL's RealVectorStateSpace).
"""

from __future__ import annotations

import math

import numpy as np

from labarm._validate import as_float_array, check_finite
from labarm.errors import InputError
from labarm.robot import RobotModel

__all__ = ["JointSpace", "path_length", "unit_ball_volume", "check_path", "RESOLUTION_RANGE_RAD", "MAX_MOTION_SAMPLES"]

RESOLUTION_RANGE_RAD = (1e-4, math.pi)  # allowed motion-check resolutions (rad)
MAX_MOTION_SAMPLES = 10_000_000  # configurations one discretized check may take (memory bound)


def check_path(name: str, path, n: int, min_len: int = 1) -> np.ndarray:
    """A finite (K, n) joint path with K ≥ ``min_len``, or an `InputError` naming ``name``."""
    P = check_finite(name, as_float_array(name, path))
    if P.ndim != 2 or P.shape[1] != n or P.shape[0] < min_len:
        raise InputError(f"{name}: expected a ({'K' if min_len <= 1 else f'K ≥ {min_len}'}, {n}) path of {n}-joint configurations with K ≥ {min_len}, got shape {P.shape}")
    return P


def unit_ball_volume(d: int) -> float:
    """ζ_d, the volume of the unit ball in ℝ^d."""
    return math.pi ** (d / 2) / math.gamma(d / 2 + 1)


def path_length(path) -> float:
    """Σ ‖q_{k+1} − q_k‖ (rad) of a (K, n) path; 0 for fewer than two points."""
    P = as_float_array("path", path)
    if P.ndim != 2 or len(P) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())


class JointSpace:
    """The box of joint limits of ``robot`` (unlimited joints are taken as ±π)."""

    def __init__(self, robot: RobotModel):
        if not isinstance(robot, RobotModel):
            raise InputError(f"robot: expected a RobotModel, got {type(robot).__name__}")
        self.robot = robot
        self.dim = robot.dof
        self.lower = np.where(np.isfinite(robot.q_lower), robot.q_lower, -math.pi)
        self.upper = np.where(np.isfinite(robot.q_upper), robot.q_upper, math.pi)
        self.measure = float(np.prod(self.upper - self.lower))
        self.max_extent = float(np.linalg.norm(self.upper - self.lower))

    def sample_uniform(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size, n) configurations uniform in the limit box."""
        return rng.uniform(self.lower, self.upper, size=(size, self.dim))

    def distance(self, a, b) -> np.ndarray:
        """‖a − b‖ (rad), broadcast over leading axes."""
        return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)

    @staticmethod
    def interpolate(a, b, s) -> np.ndarray:
        """a + s (b − a); s scalar or (m,) → (n,) or (m, n)."""
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        s = np.asarray(s, float)
        return a + s[..., None] * (b - a) if s.ndim else a + float(s) * (b - a)

    def inside(self, q) -> np.ndarray:
        q = np.asarray(q)
        return np.all((q >= self.lower) & (q <= self.upper), axis=-1)

    def sample_informed(self, rng: np.random.Generator, start, goals, c_best: float, size: int) -> np.ndarray:
        """Samples of the informed set {q : ‖q − start‖ + min_g ‖q − g‖ < c_best} ∩ limits
        (Gammell et al. 2014): a goal is drawn per sample among those whose ellipsoid is
        non-empty, then the sample is uniform in that prolate hyperspheroid; samples outside
        the joint limits are rejected (at most ``size`` returned, possibly fewer)."""
        start = np.asarray(start, float)
        goals = np.atleast_2d(np.asarray(goals, float))
        c_min = np.linalg.norm(goals - start, axis=1)
        ok = np.flatnonzero(c_min < c_best)
        if ok.size == 0 or not math.isfinite(c_best):
            return self.sample_uniform(rng, size)
        d = self.dim
        gi = rng.choice(ok, size=size)
        # uniform in the unit ball
        x = rng.normal(size=(size, d))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        x *= rng.random(size)[:, None] ** (1.0 / d)
        out = np.empty((size, d))
        for g in np.unique(gi):
            m = gi == g
            cm = c_min[g]
            centre = 0.5 * (start + goals[g])
            a1 = (goals[g] - start) / max(cm, 1e-12)
            # rotation taking e1 to a1 (Householder reflection is enough: it is orthogonal)
            e1 = np.zeros(d)
            e1[0] = 1.0
            v = e1 - a1
            nv = np.linalg.norm(v)
            H = np.eye(d) - 2.0 * np.outer(v, v) / (nv * nv) if nv > 1e-12 else np.eye(d)
            r1 = 0.5 * c_best
            ri = 0.5 * math.sqrt(max(c_best * c_best - cm * cm, 0.0))
            L = np.full(d, ri)
            L[0] = r1
            out[m] = centre + (x[m] * L) @ H.T
        return out[self.inside(out)]

    def gamma_rrt_star(self, free_fraction: float = 1.0) -> float:
        """γ* = 2 (1 + 1/d)^{1/d} (μ(X_free)/ζ_d)^{1/d} of Karaman & Frazzoli (2011), with
        μ(X_free) ≤ μ(limit box)·``free_fraction``."""
        d = self.dim
        return 2.0 * (1.0 + 1.0 / d) ** (1.0 / d) * (self.measure * free_fraction / unit_ball_volume(d)) ** (1.0 / d)

    def check(self, name: str, q) -> np.ndarray:
        q = as_float_array(name, q)
        if q.shape != (self.dim,) or not np.isfinite(q).all():
            raise InputError(f"{name}: expected a finite ({self.dim},) configuration, got shape {q.shape}")
        return q
