"""Collision model: the robot as capsules, the scene as convex primitives, batched queries.

The robot's links are the capsules of its :class:`~labarm.robot.RobotModel` (each a segment
in a link frame plus a radius; the tool's capsules ride on the flange frame). The scene is a
set of convex primitives expressed in the robot **base** frame:

* :class:`Sphere` (centre, radius),
* :class:`Box` (pose ``T_base_box`` of its centre, half extents),
* :class:`Cylinder` (pose ``T_base_cyl`` of its centre, axis = local z, radius, half length),
* :class:`HalfSpace` (solid side ``n·x ≤ d``: a floor, a wall, a bench top extended to
  infinity).

Distances are exact signed distances (negative = penetration depth) between a capsule and a
primitive: for a capsule with segment p(t) = a + t(b − a), t ∈ [0, 1], and radius r,
d = min_t sdf(p(t)) − r. The signed distance function of a convex set is convex, so the
minimum over t is found in closed form for spheres and half-spaces and by golden-section
search (34 iterations, segment-length × 1e-7 accuracy) after a Lipschitz test that
skips the search for primitives provably farther than what matters for boxes and cylinders.
Self-collision uses the closed-form segment–segment distance (Ericson, *Real-Time Collision
Detection* §5.1.9) between capsules on links that are not adjacent.

Everything runs in one numba kernel over a batch of configurations, after
:func:`labarm.kinematics.link_frames`; bounding spheres prune far pairs and the validity
query stops at the first contact. Capsules on the base frame (frame 0) do not move, so they
are excluded from the scene test (a pedestal under the base would otherwise always
collide); they still take part in self-collision (the gripper hitting the base).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from labarm import kinematics, lie
from labarm._validate import as_float_array, check_bool, check_finite, check_number, check_q, check_rigid
from labarm.errors import InputError, ScenarioError
from labarm.robot import RobotModel

__all__ = [
    "Sphere",
    "Box",
    "Cylinder",
    "HalfSpace",
    "Scene",
    "CollisionChecker",
    "scene_from_scenario",
    "capsule_primitive_distance",
    "segment_segment_distance",
]

_SPHERE, _BOX, _CYLINDER, _HALFSPACE = 0, 1, 2, 3


def _vec3(name: str, x) -> np.ndarray:
    a = check_finite(name, as_float_array(name, x))
    if a.shape != (3,):
        raise InputError(f"{name}: expected shape (3,), got {a.shape}")
    a = a.copy()
    a.setflags(write=False)
    return a


def _positive(name: str, x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name}: expected a positive number (m), got {x!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name}: expected a positive finite number (m), got {x!r}")
    return v


def _name(cls: str, name) -> str:
    if not isinstance(name, str):
        raise InputError(f"{cls}: name: expected a string, got {type(name).__name__} {name!r}")
    return name


def _pose(name: str, T) -> np.ndarray:
    T = check_rigid(name, T)
    if T.shape != (4, 4):
        raise InputError(f"{name}: expected one (4, 4) transform, got {T.shape}")
    T = T.copy()
    T.setflags(write=False)
    return T


@dataclass(frozen=True, eq=False)
class Sphere:
    """A solid sphere: ``center`` (3,) in m, ``radius`` in m."""

    center: np.ndarray
    radius: float
    name: str = "sphere"

    def __post_init__(self) -> None:
        _name("Sphere", self.name)
        object.__setattr__(self, "center", _vec3(f"Sphere {self.name!r}: center", self.center))
        object.__setattr__(self, "radius", _positive(f"Sphere {self.name!r}: radius", self.radius))

    def transformed(self, T_new_old) -> Sphere:
        T = _pose("T_new_old", T_new_old)
        return Sphere(T[:3, :3] @ self.center + T[:3, 3], self.radius, self.name)


@dataclass(frozen=True, eq=False)
class Box:
    """A solid box: centre pose ``T_base_box`` (4, 4) and ``half_extents`` (3,) in m."""

    T_base_box: np.ndarray
    half_extents: np.ndarray
    name: str = "box"

    def __post_init__(self) -> None:
        _name("Box", self.name)
        object.__setattr__(self, "T_base_box", _pose(f"Box {self.name!r}: T_base_box", self.T_base_box))
        h = _vec3(f"Box {self.name!r}: half_extents", self.half_extents)
        if np.any(h <= 0):
            raise InputError(f"Box {self.name!r}: half_extents must all be > 0 m, got {h}")
        object.__setattr__(self, "half_extents", h)

    @classmethod
    def axis_aligned(cls, center, size, name: str = "box") -> Box:
        """An axis-aligned box from its centre (3,) and full ``size`` (3,) in m."""
        T = np.eye(4)
        T[:3, 3] = _vec3(f"Box {name!r}: center", center)
        return cls(T, 0.5 * _vec3(f"Box {name!r}: size", size), name)

    def transformed(self, T_new_old) -> Box:
        return Box(_pose("T_new_old", T_new_old) @ self.T_base_box, self.half_extents, self.name)


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A solid capped cylinder: centre pose ``T_base_cyl`` (axis = its local z), ``radius``
    and ``half_length`` in m."""

    T_base_cyl: np.ndarray
    radius: float
    half_length: float
    name: str = "cylinder"

    def __post_init__(self) -> None:
        _name("Cylinder", self.name)
        object.__setattr__(self, "T_base_cyl", _pose(f"Cylinder {self.name!r}: T_base_cyl", self.T_base_cyl))
        object.__setattr__(self, "radius", _positive(f"Cylinder {self.name!r}: radius", self.radius))
        object.__setattr__(self, "half_length", _positive(f"Cylinder {self.name!r}: half_length", self.half_length))

    def transformed(self, T_new_old) -> Cylinder:
        return Cylinder(_pose("T_new_old", T_new_old) @ self.T_base_cyl, self.radius, self.half_length, self.name)


@dataclass(frozen=True, eq=False)
class HalfSpace:
    """The solid half-space {x : n·x ≤ offset} (``normal`` points out of the solid, unit
    length after construction; ``offset`` in m). A floor at height h is
    ``HalfSpace((0, 0, 1), h)``."""

    normal: np.ndarray
    offset: float
    name: str = "halfspace"

    def __post_init__(self) -> None:
        _name("HalfSpace", self.name)
        nrm = _vec3(f"HalfSpace {self.name!r}: normal", self.normal)
        ln = float(np.linalg.norm(nrm))
        if ln < 1e-9:
            raise InputError(f"HalfSpace {self.name!r}: normal must be non-zero, got {nrm}")
        u = nrm / ln
        u.setflags(write=False)
        object.__setattr__(self, "normal", u)
        off = check_number(f"HalfSpace {self.name!r}: offset", self.offset, unit="m") / ln
        if not math.isfinite(off):
            raise InputError(f"HalfSpace {self.name!r}: offset must be finite, got {self.offset!r}")
        object.__setattr__(self, "offset", off)

    def transformed(self, T_new_old) -> HalfSpace:
        T = _pose("T_new_old", T_new_old)
        n_new = T[:3, :3] @ self.normal
        return HalfSpace(n_new, self.offset + float(n_new @ T[:3, 3]), self.name)


Primitive = Sphere | Box | Cylinder | HalfSpace
_PRIMITIVES = (Sphere, Box, Cylinder, HalfSpace)


@dataclass(frozen=True, eq=False)
class Scene:
    """Static obstacles in the robot base frame."""

    obstacles: tuple = ()
    name: str = "scene"
    _packed: tuple = field(default=(), init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.obstacles, (str, bytes, Mapping)) or not isinstance(self.obstacles, Iterable):
            raise InputError(f"Scene: obstacles: expected a sequence of Sphere, Box, Cylinder or HalfSpace, got {type(self.obstacles).__name__}")
        if not isinstance(self.name, str):
            raise InputError(f"Scene: name: expected a string, got {type(self.name).__name__}")
        obs = tuple(self.obstacles)
        seen: dict[str, int] = {}
        for i, o in enumerate(obs):
            if not isinstance(o, _PRIMITIVES):
                raise InputError(
                    f"Scene {self.name!r}: obstacle {i} is {type(o).__name__}; allowed: Sphere, Box, Cylinder, HalfSpace"
                )
            if o.name in seen:
                raise InputError(
                    f"Scene {self.name!r}: obstacles {seen[o.name]} and {i} are both named {o.name!r}; every obstacle needs its own name"
                )
            seen[o.name] = i
        object.__setattr__(self, "obstacles", obs)
        object.__setattr__(self, "_packed", _pack_scene(obs))

    def __len__(self) -> int:
        return len(self.obstacles)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.obstacles)

    def with_obstacles(self, *more) -> Scene:
        """A new scene with ``more`` primitives added."""
        return Scene(self.obstacles + tuple(more), self.name)

    def without(self, *names: str) -> Scene:
        """A new scene without the obstacles called ``names``."""
        if not all(isinstance(x, str) for x in names):
            raise InputError(f"Scene {self.name!r}: without: expected obstacle names (strings), got {names!r}")
        unknown = set(names) - set(self.names)
        if unknown:
            raise InputError(f"Scene {self.name!r}: no obstacle named {sorted(unknown)}; known: {self.names}")
        return Scene(tuple(o for o in self.obstacles if o.name not in names), self.name)

    def transformed(self, T_new_old) -> Scene:
        """Every obstacle re-expressed in another frame (e.g. world → base)."""
        return Scene(tuple(o.transformed(T_new_old) for o in self.obstacles), self.name)


def _pack_scene(obs: Sequence) -> tuple:
    m = len(obs)
    kind = np.zeros(m, np.int64)
    T_inv = np.zeros((m, 4, 4))
    par = np.zeros((m, 4))
    bc = np.zeros((m, 3))
    br = np.zeros(m)
    for i, o in enumerate(obs):
        if isinstance(o, Sphere):
            kind[i] = _SPHERE
            T_inv[i] = np.eye(4)
            par[i, 0] = o.radius
            par[i, 1:] = o.center
            bc[i] = o.center
            br[i] = o.radius
        elif isinstance(o, Box):
            kind[i] = _BOX
            T_inv[i] = lie.inverse(o.T_base_box)
            par[i, :3] = o.half_extents
            bc[i] = o.T_base_box[:3, 3]
            br[i] = float(np.linalg.norm(o.half_extents))
        elif isinstance(o, Cylinder):
            kind[i] = _CYLINDER
            T_inv[i] = lie.inverse(o.T_base_cyl)
            par[i, 0], par[i, 1] = o.radius, o.half_length
            bc[i] = o.T_base_cyl[:3, 3]
            br[i] = math.hypot(o.radius, o.half_length)
        else:
            kind[i] = _HALFSPACE
            T_inv[i] = np.eye(4)
            par[i, :3] = o.normal
            par[i, 3] = o.offset
            br[i] = np.inf
    return kind, np.ascontiguousarray(T_inv), par, bc, br


# ------------------------------------------------------------------------------------------
# Distance kernels (numba)
# ------------------------------------------------------------------------------------------

_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)
_GS_ITERS = 34


@njit(cache=True, inline="always")
def _point_sdf(kind, T_inv, par, px, py, pz):  # pragma: no cover - compiled
    if kind == _HALFSPACE:
        return par[0] * px + par[1] * py + par[2] * pz - par[3]
    x = T_inv[0, 0] * px + T_inv[0, 1] * py + T_inv[0, 2] * pz + T_inv[0, 3]
    y = T_inv[1, 0] * px + T_inv[1, 1] * py + T_inv[1, 2] * pz + T_inv[1, 3]
    z = T_inv[2, 0] * px + T_inv[2, 1] * py + T_inv[2, 2] * pz + T_inv[2, 3]
    if kind == _BOX:
        qx = abs(x) - par[0]
        qy = abs(y) - par[1]
        qz = abs(z) - par[2]
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        oz = max(qz, 0.0)
        return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)
    # cylinder about local z
    dr = math.sqrt(x * x + y * y) - par[0]
    dz = abs(z) - par[1]
    o1 = max(dr, 0.0)
    o2 = max(dz, 0.0)
    return math.sqrt(o1 * o1 + o2 * o2) + min(max(dr, dz), 0.0)


@njit(cache=True)
def _seg_prim(kind, T_inv, par, ax, ay, az, bx, by, bz, thr):  # pragma: no cover - compiled
    """Signed distance from segment a–b to a primitive (capsule radius not subtracted).

    Exact when the result is ≤ ``thr``; when the distance is provably above ``thr`` the
    search may stop early and return any sampled value (which is then also > ``thr``)."""
    ux = bx - ax
    uy = by - ay
    uz = bz - az
    if kind == _SPHERE:
        cx = par[1]  # sphere: par = (radius, centre)
        cy = par[2]
        cz = par[3]
        uu = ux * ux + uy * uy + uz * uz
        t = 0.0
        if uu > 1e-300:
            t = ((cx - ax) * ux + (cy - ay) * uy + (cz - az) * uz) / uu
            t = min(max(t, 0.0), 1.0)
        dx = ax + t * ux - cx
        dy = ay + t * uy - cy
        dz = az + t * uz - cz
        return math.sqrt(dx * dx + dy * dy + dz * dz) - par[0]
    if kind == _HALFSPACE:
        da = par[0] * ax + par[1] * ay + par[2] * az - par[3]
        db = par[0] * bx + par[1] * by + par[2] * bz - par[3]
        return min(da, db)
    fa = _point_sdf(kind, T_inv, par, ax, ay, az)
    fb = _point_sdf(kind, T_inv, par, bx, by, bz)
    fm = _point_sdf(kind, T_inv, par, ax + 0.5 * ux, ay + 0.5 * uy, az + 0.5 * uz)
    # the sdf is 1-Lipschitz in space, so along the segment (length L) the minimum between
    # two samples t_a < t_b is ≥ (f_a + f_b − L (t_b − t_a)) / 2
    L = math.sqrt(ux * ux + uy * uy + uz * uz)
    lb = min(fa + fm, fm + fb) * 0.5 - 0.25 * L
    best = min(fa, min(fb, fm))
    if lb > thr:
        return best
    # convex sdf along the segment: golden-section search on t in [0, 1]
    lo = 0.0
    hi = 1.0
    g = _GOLDEN
    t1 = hi - g * (hi - lo)
    t2 = lo + g * (hi - lo)
    f1 = _point_sdf(kind, T_inv, par, ax + t1 * ux, ay + t1 * uy, az + t1 * uz)
    f2 = _point_sdf(kind, T_inv, par, ax + t2 * ux, ay + t2 * uy, az + t2 * uz)
    for _ in range(_GS_ITERS):
        if f1 <= f2:
            hi = t2
            t2 = t1
            f2 = f1
            t1 = hi - g * (hi - lo)
            f1 = _point_sdf(kind, T_inv, par, ax + t1 * ux, ay + t1 * uy, az + t1 * uz)
        else:
            lo = t1
            t1 = t2
            f1 = f2
            t2 = lo + g * (hi - lo)
            f2 = _point_sdf(kind, T_inv, par, ax + t2 * ux, ay + t2 * uy, az + t2 * uz)
    return min(best, min(f1, f2))


@njit(cache=True)
def _seg_seg(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):  # pragma: no cover
    """Distance between segments p1–q1 and p2–q2 (Ericson §5.1.9, clamped closed form)."""
    d1x = q1x - p1x
    d1y = q1y - p1y
    d1z = q1z - p1z
    d2x = q2x - p2x
    d2y = q2y - p2y
    d2z = q2z - p2z
    rx = p1x - p2x
    ry = p1y - p2y
    rz = p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-18
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            if denom > eps * a * e:  # not parallel
                s = min(max((b * f - c * e) / denom, 0.0), 1.0)
            else:
                s = 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = p1x + d1x * s - (p2x + d2x * t)
    dy = p1y + d1y * s - (p2y + d2y * t)
    dz = p1z + d1z * s - (p2z + d2z * t)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, nogil=True)
def _kernel(F, cf, ca, cb, cr, env_mask, kind, T_inv, par, bc, br, pairs, margin, early, out):  # pragma: no cover
    """out[k] = min signed distance over (capsule, obstacle) and self pairs at config k.

    With ``early`` the scan of a configuration stops at the first distance ≤ margin (then
    ``out[k]`` is that distance, an upper bound of the true minimum)."""
    N = F.shape[0]
    C = cf.shape[0]
    M = kind.shape[0]
    P = pairs.shape[0]
    A = np.empty((C, 3))
    B = np.empty((C, 3))
    mid = np.empty((C, 3))
    hr = np.empty(C)
    for k in range(N):
        for c in range(C):
            f = cf[c]
            for r in range(3):
                A[c, r] = F[k, f, r, 0] * ca[c, 0] + F[k, f, r, 1] * ca[c, 1] + F[k, f, r, 2] * ca[c, 2] + F[k, f, r, 3]
                B[c, r] = F[k, f, r, 0] * cb[c, 0] + F[k, f, r, 1] * cb[c, 1] + F[k, f, r, 2] * cb[c, 2] + F[k, f, r, 3]
                mid[c, r] = 0.5 * (A[c, r] + B[c, r])
            dx = B[c, 0] - A[c, 0]
            dy = B[c, 1] - A[c, 1]
            dz = B[c, 2] - A[c, 2]
            hr[c] = 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz) + cr[c]
        best = np.inf
        done = False
        for c in range(C):
            if done:
                break
            if not env_mask[c]:
                continue
            for o in range(M):
                if br[o] != np.inf:
                    ex = mid[c, 0] - bc[o, 0]
                    ey = mid[c, 1] - bc[o, 1]
                    ez = mid[c, 2] - bc[o, 2]
                    lb = math.sqrt(ex * ex + ey * ey + ez * ez) - hr[c] - br[o]
                    if lb >= best or (early and lb > margin):
                        continue
                thr = (margin if early else best) + cr[c]
                d = _seg_prim(kind[o], T_inv[o], par[o], A[c, 0], A[c, 1], A[c, 2], B[c, 0], B[c, 1], B[c, 2], thr) - cr[c]
                if d < best:
                    best = d
                    if early and best <= margin:
                        done = True
                        break
        if not done:
            for p in range(P):
                i = pairs[p, 0]
                j = pairs[p, 1]
                ex = mid[i, 0] - mid[j, 0]
                ey = mid[i, 1] - mid[j, 1]
                ez = mid[i, 2] - mid[j, 2]
                lb = math.sqrt(ex * ex + ey * ey + ez * ez) - hr[i] - hr[j]
                if lb >= best or (early and lb > margin):
                    continue
                d = _seg_seg(A[i, 0], A[i, 1], A[i, 2], B[i, 0], B[i, 1], B[i, 2], A[j, 0], A[j, 1], A[j, 2], B[j, 0], B[j, 1], B[j, 2]) - cr[i] - cr[j]
                if d < best:
                    best = d
                    if early and best <= margin:
                        break
        out[k] = best


def _prim_arrays(prim) -> tuple:
    kind, T_inv, par, bc, br = _pack_scene([prim])
    return int(kind[0]), T_inv[0], par[0]


def capsule_primitive_distance(a, b, radius: float, primitive) -> float:
    """Signed distance (m) between the capsule (segment a–b (3,), ``radius``) and one
    primitive; negative values are penetration depths."""
    a = _vec3("a", a)
    b = _vec3("b", b)
    if not isinstance(primitive, _PRIMITIVES):
        raise InputError(f"primitive: expected Sphere, Box, Cylinder or HalfSpace, got {type(primitive).__name__}")
    r = check_number("radius", radius, 0.0, unit="m")
    kind, T_inv, par = _prim_arrays(primitive)
    return float(_seg_prim(kind, T_inv, par, a[0], a[1], a[2], b[0], b[1], b[2], np.inf)) - r


def segment_segment_distance(p1, q1, p2, q2) -> float:
    """Euclidean distance (m) between segments p1–q1 and p2–q2 (each (3,))."""
    v = [_vec3(nm, x) for nm, x in (("p1", p1), ("q1", q1), ("p2", p2), ("q2", q2))]
    return float(_seg_seg(*v[0], *v[1], *v[2], *v[3]))


# ------------------------------------------------------------------------------------------
# The checker
# ------------------------------------------------------------------------------------------


def default_self_pairs(robot: RobotModel, min_frame_gap: int = 2, rng: np.random.Generator | None = None) -> np.ndarray:
    """Capsule index pairs (P, 2) checked for self-collision.

    Pairs on frames less than ``min_frame_gap`` apart (the same or adjacent links) are
    skipped; so are pairs that touch at the home configuration q = 0 and the mid-range
    configuration (they overlap by construction, like a wrist housing around the next link).
    """
    caps = robot.capsules
    cand = []
    for i in range(len(caps)):
        for j in range(i + 1, len(caps)):
            if abs(caps[i].frame - caps[j].frame) >= min_frame_gap:
                cand.append((i, j))
    if not cand:
        return np.zeros((0, 2), np.int64)
    pairs = np.array(cand, np.int64)
    qs = np.stack([np.zeros(robot.dof), robot.clip(robot.q_mid)])
    F = kinematics.link_frames(robot, qs)
    keep = np.ones(len(pairs), bool)
    for F_k in F:
        for p, (i, j) in enumerate(pairs):
            ci, cj = caps[i], caps[j]
            Ai = F_k[ci.frame, :3, :3] @ ci.a + F_k[ci.frame, :3, 3]
            Bi = F_k[ci.frame, :3, :3] @ ci.b + F_k[ci.frame, :3, 3]
            Aj = F_k[cj.frame, :3, :3] @ cj.a + F_k[cj.frame, :3, 3]
            Bj = F_k[cj.frame, :3, :3] @ cj.b + F_k[cj.frame, :3, 3]
            if segment_segment_distance(Ai, Bi, Aj, Bj) - ci.radius - cj.radius <= 0.0:
                keep[p] = False
    return pairs[keep]


class CollisionChecker:
    """Validity (limits + collisions) and signed clearance of robot configurations.

    Args:
        robot: the model; its ``capsules`` are the collision geometry.
        scene: obstacles in the robot base frame (a :class:`Scene`, or a sequence of
            primitives).
        margin_m: a configuration is valid only if its clearance is > ``margin_m``.
        self_collision: also test non-adjacent link pairs (see :func:`default_self_pairs`).
        self_pairs: explicit (P, 2) capsule index pairs instead of the default.

    The checker counts the configurations it has checked in ``n_checks`` (benchmarks use it).
    """

    def __init__(
        self,
        robot: RobotModel,
        scene: Scene | Iterable = (),
        margin_m: float = 0.0,
        self_collision: bool = True,
        self_pairs=None,
    ) -> None:
        if not isinstance(robot, RobotModel):
            raise InputError(f"robot: expected a RobotModel, got {type(robot).__name__}")
        if not robot.capsules:
            raise InputError(f"robot: {robot.name} has no collision capsules")
        if not isinstance(scene, Scene):
            scene = Scene(scene)
        m = check_number("margin_m", margin_m, 0.0, unit="m")
        self.robot = robot
        self.scene = scene
        self.margin_m = m
        self.self_collision = check_bool("self_collision", self_collision)
        caps = robot.capsules
        self._cf = np.array([c.frame for c in caps], np.int64)
        self._ca = np.array([c.a for c in caps], float)
        self._cb = np.array([c.b for c in caps], float)
        self._cr = np.array([c.radius for c in caps], float)
        self._env_mask = self._cf != 0
        if not self.self_collision:
            self.pairs = np.zeros((0, 2), np.int64)
        elif self_pairs is None:
            self.pairs = default_self_pairs(robot)
        else:
            try:
                p = np.asarray(self_pairs)
                ok = p.size == 0 or np.issubdtype(p.dtype, np.integer)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InputError(f"self_pairs: expected (P, 2) integer capsule indices in 0..{len(caps) - 1}, got {type(self_pairs).__name__}")
            p = p.astype(np.int64).reshape(p.shape if p.size else (0, 2))
            if p.ndim != 2 or p.shape[1] != 2 or (p.size and (p.min() < 0 or p.max() >= len(caps))):
                raise InputError(f"self_pairs: expected (P, 2) capsule indices in 0..{len(caps) - 1}, got shape {p.shape}")
            self.pairs = np.ascontiguousarray(p)
        self._scene_arrays = scene._packed
        self.n_checks = 0

    @property
    def capsule_names(self) -> tuple[str, ...]:
        return tuple(c.name or f"capsule{i}" for i, c in enumerate(self.robot.capsules))

    def _run(self, q, early: bool) -> tuple[np.ndarray, tuple]:
        q = check_q("q", q, self.robot.dof)
        batch = q.shape[:-1]
        qf = q.reshape(-1, self.robot.dof)
        F = kinematics.link_frames(self.robot, qf)
        out = np.empty(qf.shape[0])
        kind, T_inv, par, bc, br = self._scene_arrays
        _kernel(F, self._cf, self._ca, self._cb, self._cr, self._env_mask, kind, T_inv, par, bc, br, self.pairs, self.margin_m, early, out)
        self.n_checks += qf.shape[0]
        return out, batch, qf

    def clearance(self, q):
        """Signed distance (m) from the robot to the scene and (if enabled) between its
        non-adjacent links: a float for q (n,), an array (...,) for q (..., n). Negative =
        penetration depth; +inf with nothing to collide with. Joint limits are not part of
        clearance (see :meth:`is_valid`)."""
        d, batch, _ = self._run(q, early=False)
        return float(d[0]) if batch == () else d.reshape(batch)

    def in_collision(self, q):
        """True where the clearance is ≤ ``margin_m`` (limits ignored)."""
        d, batch, _ = self._run(q, early=True)
        r = d <= self.margin_m
        return bool(r[0]) if batch == () else r.reshape(batch)

    def is_valid(self, q):
        """True where q is inside the joint limits and its clearance is > ``margin_m``:
        a bool for q (n,), a bool array (...,) for q (..., n)."""
        d, batch, qf = self._run(q, early=True)
        ok = (d > self.margin_m) & np.all((qf >= self.robot.q_lower) & (qf <= self.robot.q_upper), axis=-1)
        return bool(ok[0]) if batch == () else ok.reshape(batch)

    def __repr__(self) -> str:
        return f"CollisionChecker({self.robot.name}, {len(self.scene)} obstacles, {len(self.pairs)} self pairs, margin_m={self.margin_m})"


def scene_from_scenario(scenario, include_objects: bool = True, floor: bool = True, exclude: Sequence[str] = ()) -> Scene:
    """The collision scene of a :class:`labarm.scenario.Scenario` in the robot **base** frame.

    Takes the scenario's primitives (pedestal, bench, obstacles and, with
    ``include_objects``, the textured objects at their scenario poses), re-expressed through
    T_base_world, plus the floor (world z = 0) as a half-space when ``floor``. ``exclude``
    drops primitives by name (e.g. the object about to be grasped).
    """
    try:
        prims = scenario.primitives(include_objects=include_objects, frame="base")
        T_world_base = np.asarray(scenario.T_world_base, float)
    except AttributeError:
        raise InputError(f"scenario: expected a labarm.scenario.Scenario, got {type(scenario).__name__}") from None
    if isinstance(exclude, str):
        exclude = (exclude,)
    if isinstance(exclude, Iterable):
        exclude = tuple(exclude)
    if not isinstance(exclude, tuple) or not all(isinstance(x, str) for x in exclude):
        raise InputError(f"exclude: expected a sequence of primitive names (strings), got {exclude!r}")
    known = [p.name for p in prims]
    unknown = set(exclude) - set(known)
    if unknown:
        raise InputError(f"exclude: no primitive named {sorted(unknown)}; the scenario has {known}")
    obs = []
    for p in prims:
        if p.name in exclude:
            continue
        size = tuple(float(v) for v in p.size)
        if p.shape == "box":
            obs.append(Box(p.T_world, 0.5 * np.array(size), p.name))
        elif p.shape == "sphere":
            obs.append(Sphere(p.T_world[:3, 3], size[0], p.name))
        elif p.shape == "cylinder":
            obs.append(Cylinder(p.T_world, size[0], 0.5 * size[1], p.name))
        else:
            raise ScenarioError(f"primitive {p.name!r}: shape {p.shape!r} not supported; allowed: box, sphere, cylinder")
    if floor:
        obs.append(HalfSpace((0.0, 0.0, 1.0), 0.0, "floor").transformed(lie.inverse(T_world_base)))
    return Scene(tuple(obs), getattr(scenario, "name", "scenario"))
