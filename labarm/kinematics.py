"""Forward kinematics and Jacobians by screw theory, batched over leading axes.

All functions take ``q`` of shape (n,) or (..., n) and return arrays with the same leading
axes: poses (..., 4, 4), Jacobians (..., 6, n) with rows (v, ω) — linear first (paper eq. 14).

* FK is the product of exponentials T(θ) = e^[S1]θ1 ⋯ e^[Sn]θn M (paper eq. 3–4), with the
  exponential of Modern Robotics eq. 3.88 (the paper's eq. 2 misprints its bracket).
* The space Jacobian has columns J_i = Ad(e^[S1]θ1 ⋯ e^[S(i−1)]θ(i−1)) S_i (eq. 17–19).
* The body Jacobian is Ad(T⁻¹) J_s, in the end-effector frame.
* The point Jacobian maps q̇ to (ṗ, ω) of the end-effector origin in base-aligned axes
  (pinocchio's LOCAL_WORLD_ALIGNED); Cartesian IK and visual servoing use it.

Each exponential is evaluated in closed form (the same formula serves revolute and prismatic
joints, ω = 0 for the latter) inside one numba-compiled pass over the chain per sample: a
single call costs a few microseconds and 10⁵ configurations take tens of milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from labarm._validate import as_float_array, check_finite, check_q
from labarm.errors import InputError
from labarm.robot import RobotModel

__all__ = [
    "fk",
    "fk_jacobian",
    "link_frames",
    "jacobian_space",
    "jacobian_body",
    "jacobian_point",
    "manipulability",
    "condition_number",
]

_FRAMES = ("ee", "flange", "tool")


@njit(cache=True, nogil=True, inline="always")
def space_column(P, v, w, J, i):  # pragma: no cover - compiled
    """J[:, i] ← Ad(P) S_i for P = Π_{j<i} e^[S_j]θ_j held in P[:3, :4] (eq. 19):
    ω' = R ω, v' = R v + p × ω'. ``v``, ``w``: (3,) parts of S_i."""
    ox = P[0, 0] * w[0] + P[0, 1] * w[1] + P[0, 2] * w[2]
    oy = P[1, 0] * w[0] + P[1, 1] * w[1] + P[1, 2] * w[2]
    oz = P[2, 0] * w[0] + P[2, 1] * w[1] + P[2, 2] * w[2]
    J[0, i] = P[0, 0] * v[0] + P[0, 1] * v[1] + P[0, 2] * v[2] + P[1, 3] * oz - P[2, 3] * oy
    J[1, i] = P[1, 0] * v[0] + P[1, 1] * v[1] + P[1, 2] * v[2] + P[2, 3] * ox - P[0, 3] * oz
    J[2, i] = P[2, 0] * v[0] + P[2, 1] * v[1] + P[2, 2] * v[2] + P[0, 3] * oy - P[1, 3] * ox
    J[3, i] = ox
    J[4, i] = oy
    J[5, i] = oz


@njit(cache=True, nogil=True, inline="always")
def chain_step(P, th, v, w):  # pragma: no cover - compiled
    """P[:3, :4] ← P[:3, :4] · e^[S]θ in place, S = (v, ω) (MR eq. 3.88, the corrected eq. 2):
    R_e = I + sin θ [ω] + (1 − cos θ)[ω]², t_e = θ v + (1 − cos θ)[ω]v + (θ − sin θ)[ω]²v."""
    vx, vy, vz = v[0], v[1], v[2]
    wx, wy, wz = w[0], w[1], w[2]
    s = math.sin(th)
    c1 = 1.0 - math.cos(th)
    c2 = th - s
    wv0 = wy * vz - wz * vy
    wv1 = wz * vx - wx * vz
    wv2 = wx * vy - wy * vx
    t0 = th * vx + c1 * wv0 + c2 * (wy * wv2 - wz * wv1)
    t1 = th * vy + c1 * wv1 + c2 * (wz * wv0 - wx * wv2)
    t2 = th * vz + c1 * wv2 + c2 * (wx * wv1 - wy * wv0)
    e00 = 1.0 - c1 * (wy * wy + wz * wz)
    e11 = 1.0 - c1 * (wx * wx + wz * wz)
    e22 = 1.0 - c1 * (wx * wx + wy * wy)
    e01 = -s * wz + c1 * wx * wy
    e10 = s * wz + c1 * wx * wy
    e02 = s * wy + c1 * wx * wz
    e20 = -s * wy + c1 * wx * wz
    e12 = -s * wx + c1 * wy * wz
    e21 = s * wx + c1 * wy * wz
    for a in range(3):
        r0, r1, r2 = P[a, 0], P[a, 1], P[a, 2]
        P[a, 3] += r0 * t0 + r1 * t1 + r2 * t2
        P[a, 0] = r0 * e00 + r1 * e10 + r2 * e20
        P[a, 1] = r0 * e01 + r1 * e11 + r2 * e21
        P[a, 2] = r0 * e02 + r1 * e12 + r2 * e22


@njit(cache=True, nogil=True, inline="always")
def compose_into(P, M, out):  # pragma: no cover - compiled
    """out (4, 4) ← P · M for P held in P[:3, :4] and a constant M (4, 4)."""
    for a in range(3):
        r0, r1, r2, pa = P[a, 0], P[a, 1], P[a, 2], P[a, 3]
        for b in range(4):
            out[a, b] = r0 * M[0, b] + r1 * M[1, b] + r2 * M[2, b] + (pa if b == 3 else 0.0)
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True, nogil=True, inline="always")
def space_to_point(T, J, n):  # pragma: no cover - compiled
    """Space-Jacobian columns → point Jacobian of T's origin in place: ṗ = v_s + ω × p."""
    px, py, pz = T[0, 3], T[1, 3], T[2, 3]
    for i in range(n):
        ox, oy, oz = J[3, i], J[4, i], J[5, i]
        J[0, i] += oy * pz - oz * py
        J[1, i] += oz * px - ox * pz
        J[2, i] += ox * py - oy * px


@njit(cache=True, nogil=True)
def _kernel(q, v, w, M_ee, M_links, kind, T_out, J_out, F_out):  # pragma: no cover - compiled
    """One pass over the chain per sample (numba): T_out (N, 4, 4); J_out (N, 6, n) when
    kind ≥ 0 (0 space, 1 point, 2 body); F_out (N, n + 1, 4, 4) = P_i · M_links[i] when
    M_links is non-empty (joint frames, then the flange)."""
    N, n = q.shape
    want_frames = M_links.shape[0] > 0
    P = np.empty((3, 4))
    for k in range(N):
        for a in range(3):
            for b in range(4):
                P[a, b] = 1.0 if a == b else 0.0
        for i in range(n):
            if kind >= 0:
                space_column(P, v[i], w[i], J_out[k], i)
            chain_step(P, q[k, i], v[i], w[i])
            if want_frames:
                compose_into(P, M_links[i], F_out[k, i])
        compose_into(P, M_ee, T_out[k])
        if want_frames:
            compose_into(P, M_links[n], F_out[k, n])
        if kind == 1 or kind == 2:
            space_to_point(T_out[k], J_out[k], n)
        if kind == 2:  # body: Rᵀ (ṗ, ω)
            for i in range(n):
                lx, ly, lz = J_out[k, 0, i], J_out[k, 1, i], J_out[k, 2, i]
                ox, oy, oz = J_out[k, 3, i], J_out[k, 4, i], J_out[k, 5, i]
                for a in range(3):
                    J_out[k, a, i] = T_out[k, 0, a] * lx + T_out[k, 1, a] * ly + T_out[k, 2, a] * lz
                    J_out[k, 3 + a, i] = T_out[k, 0, a] * ox + T_out[k, 1, a] * oy + T_out[k, 2, a] * oz


_EMPTY_LINKS = np.zeros((0, 4, 4))
_KINDS = {"space": 0, "point": 1, "body": 2}


def _run(model: RobotModel, q, M_ee: np.ndarray, kind: int, frames: bool):
    q = check_q("q", q, model.dof)
    batch = q.shape[:-1]
    qf = np.ascontiguousarray(q.reshape(-1, model.dof))
    N, n = qf.shape
    v, w = _consts(model)
    T = np.empty((N, 4, 4))
    J = np.empty((N, 6, n)) if kind >= 0 else np.empty((N, 0, 0))
    if frames:
        F = np.empty((N, n + 1, 4, 4))
        M_links = _links_home(model)
    else:
        F = np.empty((N, 0, 4, 4))
        M_links = _EMPTY_LINKS
    _kernel(qf, v, w, M_ee, M_links, kind, T, J, F)
    return batch, T, J, F


def _consts(model: RobotModel):
    """Contiguous (v, ω) of the screw axes, cached on the (frozen) model."""
    c = model.__dict__.get("_kin_consts")
    if c is None:
        S = model.screw_axes
        c = (np.ascontiguousarray(S[:, :3]), np.ascontiguousarray(S[:, 3:]))
        object.__setattr__(model, "_kin_consts", c)
    return c


def _links_home(model: RobotModel) -> np.ndarray:
    c = model.__dict__.get("_kin_links")
    if c is None:
        c = np.ascontiguousarray(np.concatenate([model.M_joints, model.M_flange[None]], 0))
        object.__setattr__(model, "_kin_links", c)
    return c


def _ee_home(model: RobotModel, frame: str) -> np.ndarray:
    if not isinstance(frame, str):
        raise InputError(f"frame: expected one of {_FRAMES}, got {type(frame).__name__} {frame!r}")
    if frame == "ee":
        return model.M
    if frame == "flange":
        return model.M_flange
    if frame == "tool":
        if model.T_flange_tool is None:
            raise InputError(f"frame='tool': {model.name} has no tool; attach one or use 'flange'")
        return model.M
    raise InputError(f"frame: expected one of {_FRAMES}, got {frame!r}")


def fk(model: RobotModel, q, frame: str = "ee") -> np.ndarray:
    """Pose T_base_frame (..., 4, 4) at q; ``frame`` is "ee" (tool if set, else flange),
    "flange" or "tool" (paper eq. 3–4)."""
    batch, T, _, _ = _run(model, q, _ee_home(model, frame), -1, False)
    return T.reshape(batch + (4, 4))


def link_frames(model: RobotModel, q) -> np.ndarray:
    """Poses of all link frames (..., n + 2, 4, 4): the base (identity), the frame of each
    joint i (P_i · M_joints[i]) and the flange. Collision checking and drawing use them."""
    batch, _, _, F = _run(model, q, model.M_flange, -1, True)
    n = model.dof
    out = np.empty((F.shape[0], n + 2, 4, 4))
    out[:, 0] = np.eye(4)
    out[:, 1:] = F
    return out.reshape(batch + (n + 2, 4, 4))


def fk_jacobian(model: RobotModel, q, kind: str = "space", frame: str = "ee"):
    """(T, J): the pose (..., 4, 4) and a Jacobian (..., 6, n) from one pass over the chain.

    ``kind``: "space" (eq. 17–19), "body" (end-effector frame) or "point" (end-effector
    origin, base-aligned axes: ṗ = J_v q̇, ω = J_ω q̇)."""
    if not isinstance(kind, str) or kind not in _KINDS:
        raise InputError(f"kind: expected one of {tuple(_KINDS)}, got {kind!r}")
    batch, T, J, _ = _run(model, q, _ee_home(model, frame), _KINDS[kind], False)
    return T.reshape(batch + (4, 4)), J.reshape(batch + (6, model.dof))


def jacobian_space(model: RobotModel, q) -> np.ndarray:
    """Space Jacobian J_s (..., 6, n), rows (v, ω) (paper eq. 17–19): V_s = J_s q̇."""
    return fk_jacobian(model, q, kind="space")[1]


def jacobian_body(model: RobotModel, q, frame: str = "ee") -> np.ndarray:
    """Body Jacobian J_b = Ad(T⁻¹) J_s (..., 6, n), rows (v, ω) in the end-effector frame."""
    return fk_jacobian(model, q, kind="body", frame=frame)[1]


def jacobian_point(model: RobotModel, q, frame: str = "ee") -> np.ndarray:
    """Jacobian (..., 6, n) of the end-effector origin, base-aligned: (ṗ, ω) = J q̇."""
    return fk_jacobian(model, q, kind="point", frame=frame)[1]


def _singular_values(J) -> np.ndarray:
    """Singular values (..., min(m, n)) of finite Jacobians (..., m, n) with m, n ≥ 1."""
    J = check_finite("J", as_float_array("J", J))
    if J.ndim < 2 or 0 in J.shape[-2:]:
        raise InputError(f"J: expected shape (..., m, n) with m, n ≥ 1, got {J.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            return np.linalg.svd(J, compute_uv=False)
        except np.linalg.LinAlgError:  # entries near the float range overflow inside LAPACK
            raise InputError(f"J: the SVD did not converge (entries up to {np.abs(J).max():.3g}); expected a Jacobian of moderate size") from None


def manipulability(J) -> np.ndarray:
    """Yoshikawa's measure √det(J Jᵀ) (...,), from singular values for stability."""
    s = _singular_values(J)
    return np.prod(s, axis=-1)


def condition_number(J) -> np.ndarray:
    """σ_max / σ_min of J (...,); inf at a singularity."""
    s = _singular_values(J)
    with np.errstate(divide="ignore"):
        return np.where(s[..., -1] > 0, s[..., 0] / np.where(s[..., -1] > 0, s[..., -1], 1.0), np.inf)
