"""State and motion validity on top of :class:`labarm.collision.CollisionChecker`.

A motion (straight segment in joint space) is checked in one of two ways:

* ``"discrete"``: every point at most ``resolution_rad`` apart (Euclidean) is checked, as
  OMPL's discrete motion validator does; all points of all queried edges go to the
  collision checker in one batch, coarse-to-fine (bisection order) so a blocked edge is
  usually rejected after a few points.
* ``"certified"`` (default): conservative advancement. The clearance c at a configuration
  bounds how far the robot may move: no point of a link moves by more than
  δ(Δq) = Σ_i R_i |Δq_i|, with R_i the largest distance from joint axis i to the capsules it
  carries (:func:`displacement_bounds`), and distances between links change by no more than
  δ either (measured in the lower link's frame). A piece [s₀, s₁] of the segment is
  therefore collision-free when the clearances at its two ends sum to at least δ over the
  piece; pieces are bisected until each is certified. A piece still uncertified when
  shorter than ``resolution_rad``/256 grazes an obstacle and the motion is rejected
  (conservative). So an accepted motion is collision-free everywhere, not only at samples;
  far from obstacles a 1-rad edge takes a handful of clearance queries.
"""

from __future__ import annotations

import math

import numpy as np

from labarm._validate import as_float_array, check_bool, check_finite, check_number
from labarm.collision import CollisionChecker
from labarm.errors import InputError
from labarm.planning.space import MAX_MOTION_SAMPLES, RESOLUTION_RANGE_RAD, check_path

__all__ = ["MotionValidator", "displacement_bounds", "dense_check", "MODES"]

MODES = ("certified", "discrete")


def _norms(D: np.ndarray) -> np.ndarray:
    """Row norms of (K, n) without overflow for huge finite entries (inf only when ‖·‖ is)."""
    D = np.asarray(D, float)
    if D.size == 0:
        return np.zeros(D.shape[0])
    s = np.max(np.abs(D), axis=1)
    safe = np.where(s > 0, s, 1.0)
    with np.errstate(over="ignore"):
        return s * np.linalg.norm(D / safe[:, None], axis=1)


def _check_samples(name: str, count: float, resolution_rad: float) -> None:
    if not count <= MAX_MOTION_SAMPLES:
        raise InputError(
            f"{name}: checking this motion at {resolution_rad:g} rad takes {count:.3g} configurations; at most "
            f"{MAX_MOTION_SAMPLES:g} are allowed (is it a joint-space path in rad? else raise resolution_rad)"
        )


def displacement_bounds(checker: CollisionChecker) -> np.ndarray:
    """R (n,) in m/rad: a bound on the distance from joint axis i to any capsule point it
    moves (chain length from joint i's origin to the capsule's frame + the capsule's extent
    in that frame + its radius). Prismatic joints get R_i = 1 (m per m)."""
    robot = checker.robot
    n = robot.dof
    origins = np.concatenate([robot.M_joints[:, :3, 3], robot.M_flange[None, :3, 3]], 0)  # frames 1..n+1
    seg = np.linalg.norm(np.diff(origins, axis=0), axis=1)  # |o_{k+1} − o_k|, k = 1..n
    R = np.zeros(n)
    for c in robot.capsules:
        if c.frame == 0:
            continue
        ext = max(np.linalg.norm(c.a), np.linalg.norm(c.b)) + c.radius
        for i in range(1, min(c.frame, n) + 1):  # joint i moves frames ≥ i
            chain = seg[i - 1 : c.frame - 1].sum()
            R[i - 1] = max(R[i - 1], chain + ext)
    R[np.array([t == "prismatic" for t in robot.joint_types])] = 1.0
    return R


def _bisection_order(m: int) -> np.ndarray:
    """Indices 0..m−1 of m evenly spaced interior points in coarse-to-fine order: points
    whose 1-based index has the most factors of two come first (the midpoint, then the
    quarter points, …)."""
    i = np.arange(1, m + 1)
    lowbit = i & -i
    return np.lexsort((i, -lowbit))


class MotionValidator:
    """Validity of states and straight joint-space motions.

    Args:
        checker: the collision checker (limits + collisions, margin).
        resolution_rad: Euclidean joint-space spacing of checked points (discrete mode) or
            the shortest piece that is accepted on its end points (certified mode).
        mode: "certified" or "discrete" (see the module docstring).

    ``n_motions`` and ``checker.n_checks`` count the work done.
    """

    def __init__(self, checker: CollisionChecker, resolution_rad: float = 0.01, mode: str = "certified"):
        if not isinstance(checker, CollisionChecker):
            raise InputError(f"checker: expected a CollisionChecker, got {type(checker).__name__}")
        check_number("resolution_rad", resolution_rad, *RESOLUTION_RANGE_RAD, unit="rad")
        if not isinstance(mode, str) or mode not in MODES:
            raise InputError(f"mode: expected one of {MODES}, got {mode!r}")
        self.checker = checker
        self.robot = checker.robot
        self.resolution_rad = float(resolution_rad)
        self.mode = mode
        self.R = displacement_bounds(checker)
        self._floor = self.resolution_rad / 256.0
        self.n_motions = 0

    # -- states ---------------------------------------------------------------------------
    def is_valid(self, q):
        return self.checker.is_valid(q)

    def _clearance_valid(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(clearance − margin, inside-limits) for (N, n) configurations."""
        c = np.atleast_1d(self.checker.clearance(Q)) - self.checker.margin_m
        inside = self.robot.within_limits(Q)
        return c, inside

    # -- motions --------------------------------------------------------------------------
    def check_motion(self, a, b, assume_ends_valid: bool = False) -> bool:
        """Is the straight segment a → b (each (n,)) valid?"""
        a, b = self._config("a", a), self._config("b", b)
        return bool(self.check_motions(a[None], b[None], assume_ends_valid)[0])

    def _config(self, name: str, q) -> np.ndarray:
        q = check_finite(name, as_float_array(name, q))
        if q.shape != (self.robot.dof,):
            raise InputError(f"{name}: expected a ({self.robot.dof},) configuration, got shape {q.shape}")
        return q

    def check_motions(self, A, B, assume_ends_valid: bool = False) -> np.ndarray:
        """(K,) bool: validity of the K segments A[k] → B[k] ((K, n) each), in batches.

        With ``assume_ends_valid`` the end points are taken as already checked (tree nodes)."""
        A = np.atleast_2d(check_finite("A", as_float_array("A", A)))
        B = np.atleast_2d(check_finite("B", as_float_array("B", B)))
        if A.shape != B.shape or A.ndim != 2 or A.shape[-1] != self.robot.dof:
            raise InputError(f"A, B: expected two (K, {self.robot.dof}) arrays, got {A.shape} and {B.shape}")
        check_bool("assume_ends_valid", assume_ends_valid)
        K = A.shape[0]
        self.n_motions += K
        if K == 0:
            return np.zeros(0, bool)
        if self.mode == "discrete":
            return self._discrete(A, B, assume_ends_valid)
        return self._certified(A, B, assume_ends_valid)

    def _discrete(self, A, B, assume_ends_valid) -> np.ndarray:
        K = A.shape[0]
        D = B - A
        steps_f = np.ceil(_norms(D) / self.resolution_rad)
        _check_samples("A, B", float(steps_f.sum()), self.resolution_rad)
        steps = np.maximum(1, steps_f.astype(np.int64))
        ok = np.ones(K, bool)
        if not assume_ends_valid:
            ok &= np.asarray(self.checker.is_valid(np.concatenate([A, B]))).reshape(2, K).all(axis=0)
        pts, owner, rank = [], [], []
        for k in range(K):
            m = int(steps[k]) - 1
            if m <= 0:
                continue
            s = np.arange(1, m + 1) / steps[k]
            pts.append(A[k] + s[:, None] * D[k])
            owner.append(np.full(m, k))
            r = np.empty(m, np.int64)
            r[_bisection_order(m)] = np.arange(m)
            rank.append(r)
        if not pts:
            return ok
        Q, own, rk = np.concatenate(pts), np.concatenate(owner), np.concatenate(rank)
        lo, hi, top = 0, 4, int(rk.max())
        while lo <= top:  # stages of 4, 16, 64, … points per edge, blocked edges dropped
            sel = (rk >= lo) & (rk < hi) & ok[own]
            if sel.any():
                v = np.asarray(self.checker.is_valid(Q[sel]))
                ok[np.unique(own[sel][~v])] = False
            lo, hi = hi, hi * 4
        return ok

    def _certified(self, A, B, assume_ends_valid) -> np.ndarray:
        K = A.shape[0]
        D = B - A
        wlen = np.abs(D) @ self.R  # δ per unit of s along each edge (m)
        L = np.linalg.norm(D, axis=1)
        ok = np.ones(K, bool)
        # intervals [s0, s1] of edge e whose end points are known valid with clearances c0, c1
        Q0 = np.concatenate([A, B])
        c, inside = self._clearance_valid(Q0)
        c0, c1 = c[:K], c[K:]
        if assume_ends_valid:
            c0 = np.maximum(c0, 0.0)
            c1 = np.maximum(c1, 0.0)
        else:
            ok &= (c0 > 0) & (c1 > 0) & inside[:K] & inside[K:]
        e = np.flatnonzero(ok)
        s0 = np.zeros(e.size)
        s1 = np.ones(e.size)
        c0 = c0[e]
        c1 = c1[e]
        for _ in range(64):
            if e.size == 0:
                break
            # certified if the balls around both ends cover the interval
            span = (s1 - s0) * wlen[e]
            done = np.maximum(c0, 0) + np.maximum(c1, 0) >= span
            # a piece that cannot be certified even when tiny grazes an obstacle: reject
            ok[np.unique(e[~done & ((s1 - s0) * L[e] <= self._floor)])] = False
            keep = ~done & ok[e]
            e, s0, s1, c0, c1 = e[keep], s0[keep], s1[keep], c0[keep], c1[keep]
            if e.size == 0:
                break
            sm = 0.5 * (s0 + s1)
            Qm = A[e] + sm[:, None] * D[e]
            cm, inm = self._clearance_valid(Qm)
            bad = (cm <= 0) | ~inm
            ok[np.unique(e[bad])] = False
            alive = ok[e]
            e, s0, s1, c0, c1, sm, cm = e[alive], s0[alive], s1[alive], c0[alive], c1[alive], sm[alive], cm[alive]
            # split into [s0, sm] and [sm, s1]
            e = np.concatenate([e, e])
            s0, s1 = np.concatenate([s0, sm]), np.concatenate([sm, s1])
            c0, c1 = np.concatenate([c0, cm]), np.concatenate([cm, c1])
        return ok

    def last_valid(self, a, b) -> float:
        """The largest s ∈ [0, 1] (on the discrete grid of the resolution) such that
        a → a + s (b − a) is valid; 0 if only a is (a is assumed valid)."""
        a, b = self._config("a", a), self._config("b", b)
        L = float(_norms((b - a)[None])[0])
        _check_samples("a, b", L / self.resolution_rad, self.resolution_rad)
        steps = max(1, int(math.ceil(L / self.resolution_rad)))
        s = np.arange(1, steps + 1) / steps
        v = self.checker.is_valid(a + s[:, None] * (b - a))
        if v.all():
            return 1.0
        first = int(np.argmin(v))
        return 0.0 if first == 0 else float(s[first - 1])

    def check_path(self, path) -> bool:
        """All states and all segments of a (K, n) path valid."""
        P = check_path("path", np.atleast_2d(as_float_array("path", path)), self.robot.dof)
        if len(P) == 1:
            return bool(self.checker.is_valid(P[0]))
        return bool(self.check_motions(P[:-1], P[1:]).all())


def dense_check(checker: CollisionChecker, path, resolution_rad: float = 0.005) -> tuple[bool, int]:
    """Independent re-check of a path at a fine resolution: (valid, number of invalid points).

    Every segment is sampled at ≤ ``resolution_rad`` (Euclidean) spacing including both
    ends; limits and collisions via ``checker.is_valid``."""
    if not isinstance(checker, CollisionChecker):
        raise InputError(f"checker: expected a CollisionChecker, got {type(checker).__name__}")
    resolution_rad = check_number("resolution_rad", resolution_rad, *RESOLUTION_RANGE_RAD, unit="rad")
    P = check_path("path", np.atleast_2d(as_float_array("path", path)), checker.robot.dof)
    seg = _norms(np.diff(P, axis=0))
    _check_samples("path", float(np.ceil(seg / resolution_rad).sum()), resolution_rad)
    pts = [P[:1]]
    for a, b, L in zip(P[:-1], P[1:], seg):
        m = max(1, int(math.ceil(L / resolution_rad)))
        s = np.arange(1, m + 1) / m
        pts.append(a + s[:, None] * (b - a))
    Q = np.concatenate(pts)
    v = np.atleast_1d(checker.is_valid(Q))
    return bool(v.all()), int((~v).sum())
