"""Workspace analysis by Monte Carlo sampling of joint space (paper §3.3).

Joint configurations are drawn uniformly within the position limits, pushed through the
batched PoE kinematics (paper eq. 3–4) in chunks, and the chosen reference point is
summarised:

* **reach** — the largest distance of the point from the *shoulder* (the intersection of
  axes 1 and 2, 0.36 m above the iiwa's base; KUKA quotes "820 mm reach" this way for the
  wrist point) and, separately, from the base origin;
* **volume** — voxel occupancy at a stated voxel size, reported raw (every voxel a sample
  fell into) and boundary-corrected (occupied voxels that have an empty face neighbour are
  counted half, which removes the first-order surface bias of the raw count), with
  convergence tables against the number of samples and the voxel size, and the convex hull
  volume as an upper bound that ignores cavities;
* **dexterity** — Yoshikawa's manipulability √det(J Jᵀ) and the condition number
  σ_max/σ_min of the point Jacobian at the reference point, for the position rows (3 × n,
  m/rad) and the full 6-D Jacobian (rows (v, ω), m/rad and rad/rad), and the fraction of
  samples *near a singularity*, defined as a condition number at or above a threshold
  (default 100: the weakest Cartesian direction moves the point less than 1 % as far per
  radian as the strongest).

Reference points: ``"wrist"`` (the wrist centre, where the last three joint axes meet;
for the iiwa the origin of joint frame 6, 0.126 m behind the flange), ``"flange"`` and
``"tcp"`` (the tool point; needs a model with a tool, e.g. ``iiwa14("hand_e")``). Every
point is rigidly attached to the flange, so one pass of :func:`labarm.kinematics.fk_jacobian`
per chunk gives its position and, from the space Jacobian, its point Jacobian.

Everything here is pure numpy (plus :mod:`scipy.spatial` and :mod:`scipy.ndimage`); the
plots live in :mod:`labarm.cli.workspace`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from labarm._validate import as_float_array, check_finite, check_number, check_trailing_shape
from labarm.errors import InputError, ModelError
from labarm.kinematics import fk_jacobian
from labarm.robot import RobotModel

__all__ = [
    "REFERENCE_POINTS",
    "WorkspaceSamples",
    "VoxelVolume",
    "WorkspaceAnalysis",
    "shoulder_point",
    "wrist_centre_in_flange",
    "reference_offset",
    "point_kinematics",
    "jacobian_measures",
    "sample_workspace",
    "voxel_volume",
    "check_voxel_size",
    "volume_convergence",
    "convex_hull_volume",
    "section_grid",
    "radial_profile",
    "srs_wrist_volume",
    "analyze_workspace",
]

REFERENCE_POINTS = ("wrist", "flange", "tcp")
DEFAULT_VOXEL_M = 0.04
DEFAULT_SINGULAR_CONDITION = 100.0
DEFAULT_CHUNK = 100_000
# what volume_convergence needs before it calls a volume converged
MIN_CONVERGENCE_SAMPLES = 1000
MIN_VOXELS_ACROSS = 20
MAX_BOUNDARY_FRACTION = 0.5


# ------------------------------------------------------------------------------------------
# Reference points
# ------------------------------------------------------------------------------------------


def shoulder_point(model: RobotModel) -> np.ndarray:
    """Home position (3,) of joint 2's origin in the base frame, m — the shoulder.

    For arms whose first axis passes through it (iiwa, Franka) it never moves; for the
    iiwa it is (0, 0, 0.36), the intersection of axes 1 and 2."""
    if model.dof < 2:
        raise ModelError(f"{model.name}: a shoulder needs at least two joints, the model has {model.dof}")
    return np.array(model.M_joints[1, :3, 3])


def wrist_centre_in_flange(model: RobotModel, tol_m: float = 1e-6) -> np.ndarray:
    """The wrist centre (3,) in flange coordinates, m: the point closest (least squares) to
    the last three joint axes at home. It is fixed in every link after joint n − 3.

    Raises:
        ModelError: fewer than three revolute joints at the end of the chain, or axes that do
            not meet within ``tol_m`` (no spherical wrist).
    """
    tol_m = check_number("tol_m", tol_m, 0.0, unit="m")
    n = model.dof
    if n < 3 or any(t != "revolute" for t in model.joint_types[-3:]):
        raise ModelError(f"{model.name}: the wrist point needs three revolute joints at the end of the chain")
    A = np.zeros((3, 3))
    b = np.zeros(3)
    axes = []
    for i in range(n - 3, n):
        w = model.screw_axes[i, 3:]
        o = model.M_joints[i, :3, 3]  # a point on the axis at home
        P = np.eye(3) - np.outer(w, w)  # projector orthogonal to the axis
        A += P
        b += P @ o
        axes.append((w, o))
    if np.linalg.matrix_rank(A, tol=1e-9) < 3:
        raise ModelError(f"{model.name}: the last three joint axes are parallel; no wrist centre")
    c = np.linalg.solve(A, b)
    worst = max(float(np.linalg.norm((np.eye(3) - np.outer(w, w)) @ (c - o))) for w, o in axes)
    if worst > tol_m:
        raise ModelError(
            f"{model.name}: the last three joint axes do not meet (closest point is {worst * 1e3:.3f} mm off an axis);"
            " use point='flange' or 'tcp'"
        )
    M_f = model.M_flange
    return M_f[:3, :3].T @ (c - M_f[:3, 3])


def reference_offset(model: RobotModel, point: str) -> np.ndarray:
    """Position (3,) of the reference point in flange coordinates, m."""
    if point == "wrist":
        return wrist_centre_in_flange(model)
    if point == "flange":
        return np.zeros(3)
    if point == "tcp":
        if model.T_flange_tool is None:
            raise InputError(f"point='tcp': {model.name} has no tool; attach one (e.g. iiwa14('hand_e')) or use 'wrist'/'flange'")
        return np.array(model.T_flange_tool[:3, 3])
    raise InputError(f"point: expected one of {REFERENCE_POINTS}, got {point!r}")


def _point_from_space(T_base_flange: np.ndarray, J_space: np.ndarray, p_flange: np.ndarray):
    """Position (N, 3) of a flange-fixed point and its point Jacobian (N, 6, n) from the
    flange pose and the space Jacobian: ṗ = v_s + ω × p = v_s − [p] ω."""
    p = T_base_flange[:, :3, :3] @ p_flange + T_base_flange[:, :3, 3]
    Jv = J_space[:, :3] - np.cross(p[:, :, None], J_space[:, 3:], axis=1)
    return p, np.concatenate([Jv, J_space[:, 3:]], axis=1)


def point_kinematics(model: RobotModel, q, point: str = "wrist"):
    """(p, J): the reference point's position (..., 3) in the base frame, m, and its point
    Jacobian (..., 6, n), rows (ṗ, ω) in base-aligned axes (paper eq. 14 ordering)."""
    off = reference_offset(model, point)
    T, J = fk_jacobian(model, q, kind="space", frame="flange")
    batch = T.shape[:-2]
    p, Jp = _point_from_space(T.reshape(-1, 4, 4), J.reshape(-1, 6, model.dof), off)
    return p.reshape(batch + (3,)), Jp.reshape(batch + (6, model.dof))


def _sym3_eigvals(A: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues (..., 3) of symmetric 3 × 3 matrices in closed form (Smith 1961);
    absolute error ~1e-16 · λ_max like LAPACK's, five times faster on large batches."""
    a00, a11, a22 = A[..., 0, 0], A[..., 1, 1], A[..., 2, 2]
    a01, a02, a12 = A[..., 0, 1], A[..., 0, 2], A[..., 1, 2]
    q = (a00 + a11 + a22) / 3.0
    p = np.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * (a01**2 + a02**2 + a12**2)) / 6.0)
    ps = np.where(p > 0, p, 1.0)
    b00, b11, b22 = (a00 - q) / ps, (a11 - q) / ps, (a22 - q) / ps
    b01, b02, b12 = a01 / ps, a02 / ps, a12 / ps
    det_b = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(det_b / 2.0, -1.0, 1.0)) / 3.0
    hi = q + 2.0 * p * np.cos(phi)
    lo = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.stack([lo, 3.0 * q - hi - lo, hi], axis=-1)


def jacobian_measures(J) -> tuple[np.ndarray, np.ndarray]:
    """(manipulability, condition number) of Jacobians (..., m, n), m ≤ n.

    Manipulability √det(J Jᵀ) = ∏σ_i (Yoshikawa); condition number σ_max/σ_min (inf when
    σ_min = 0). Computed from the eigenvalues of J Jᵀ (σ_i²), which is ~3× faster than an
    SVD of the batch and exact enough for condition numbers up to ~10⁷."""
    J = check_finite("J", as_float_array("J", J))
    if J.ndim < 2 or J.shape[-2] > J.shape[-1] or J.shape[-2] == 0:
        raise InputError(f"J: expected shape (..., m, n) with 1 ≤ m ≤ n, got {J.shape}")
    A = J @ np.swapaxes(J, -1, -2)
    lam = np.clip(_sym3_eigvals(A) if A.shape[-1] == 3 else np.linalg.eigvalsh(A), 0.0, None)
    manip = np.sqrt(np.prod(lam, axis=-1))
    lo, hi = lam[..., 0], lam[..., -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(lo > 0, np.sqrt(hi / np.where(lo > 0, lo, 1.0)), np.inf)
    return manip, cond


# ------------------------------------------------------------------------------------------
# Sampling
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class WorkspaceSamples:
    """Monte Carlo samples of one reference point.

    Attributes:
        point: "wrist", "flange" or "tcp".
        positions: (N, 3) positions in the base frame, m.
        manipulability_pos: (N,) √det(J_v J_vᵀ) of the 3 × n position rows, m³/rad³.
        manipulability_6d: (N,) √det(J Jᵀ) of the 6 × n point Jacobian (mixed units).
        condition_pos: (N,) σ_max/σ_min of the position rows.
        condition_6d: (N,) σ_max/σ_min of the 6-D point Jacobian.
        shoulder_m: (3,) the shoulder point reach is measured from.
    """

    point: str
    positions: np.ndarray
    manipulability_pos: np.ndarray
    manipulability_6d: np.ndarray
    condition_pos: np.ndarray
    condition_6d: np.ndarray
    shoulder_m: np.ndarray

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])


def _check_count(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name}: expected an integer ≥ {minimum}, got {value!r}")
    if value < minimum:
        raise InputError(f"{name}: expected an integer ≥ {minimum}, got {value}")
    return int(value)


def sample_workspace(
    model: RobotModel,
    n_samples: int,
    rng: np.random.Generator,
    point: str = "wrist",
    chunk_size: int = DEFAULT_CHUNK,
    progress: Callable[[int, int], None] | None = None,
) -> WorkspaceSamples:
    """Draw ``n_samples`` configurations uniformly within the joint limits and evaluate the
    reference point and its Jacobian measures, ``chunk_size`` at a time (memory stays at
    ~0.1 kB × chunk_size). The draws do not depend on ``chunk_size``.

    Args:
        model: the arm (a tool is needed for point="tcp").
        n_samples: number of configurations, ≥ 1.
        rng: source of randomness.
        point: one of :data:`REFERENCE_POINTS`.
        chunk_size: configurations per kinematics call.
        progress: called as ``progress(done, total)`` after each chunk.
    """
    n_samples = _check_count("n_samples", n_samples)
    chunk_size = _check_count("chunk_size", chunk_size)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected numpy.random.Generator, got {type(rng).__name__}")
    off = reference_offset(model, point)
    P = np.empty((n_samples, 3))
    w3 = np.empty(n_samples)
    w6 = np.empty(n_samples)
    k3 = np.empty(n_samples)
    k6 = np.empty(n_samples)
    done = 0
    while done < n_samples:
        m = min(chunk_size, n_samples - done)
        q = model.random_q(rng, m)
        T, J = fk_jacobian(model, q, kind="space", frame="flange")
        p, Jp = _point_from_space(T, J, off)
        sl = slice(done, done + m)
        P[sl] = p
        w3[sl], k3[sl] = jacobian_measures(Jp[:, :3])
        w6[sl], k6[sl] = jacobian_measures(Jp)
        done += m
        if progress is not None:
            progress(done, n_samples)
    return WorkspaceSamples(point, P, w3, w6, k3, k6, shoulder_point(model))


# ------------------------------------------------------------------------------------------
# Volume
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VoxelVolume:
    """Voxel-occupancy volume of a point cloud.

    Attributes:
        voxel_m: edge of the cubic voxels, m.
        n_points: points used.
        n_occupied: voxels holding at least one point.
        n_boundary: occupied voxels with at least one empty face neighbour.
        occupied_m3: n_occupied · voxel³ (raw occupancy; over-estimates by ≈ area · voxel/2
            once sampling is dense, under-estimates while it is sparse).
        volume_m3: (n_occupied − n_boundary / 2) · voxel³ (boundary-corrected).
    """

    voxel_m: float
    n_points: int
    n_occupied: int
    n_boundary: int
    occupied_m3: float
    volume_m3: float


def _check_points(points) -> np.ndarray:
    P = check_finite("points", check_trailing_shape("points", as_float_array("points", points), (3,)))
    if P.ndim != 2 or P.shape[0] == 0:
        raise InputError(f"points: expected shape (N, 3) with N ≥ 1, got {P.shape}")
    return P


def _check_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name}: expected a positive number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"{name}: expected a positive finite number, got {value!r}")
    return v


MAX_VOXEL_M = 1e3


def voxel_volume(points, voxel_m: float = DEFAULT_VOXEL_M) -> VoxelVolume:
    """Volume of the region a point cloud (N, 3) fills, by voxel occupancy at ``voxel_m``."""
    from scipy import ndimage

    P = _check_points(points)
    h = _check_positive("voxel_m", voxel_m)
    if h > MAX_VOXEL_M:  # a voxel no arm's workspace needs; its volume would overflow a float
        raise InputError(f"voxel_m: expected a voxel edge in (0, {MAX_VOXEL_M:g}] m, got {voxel_m!r}")
    cells = np.floor(P / h)
    if float(np.abs(cells).max()) > 2.0**62:  # the voxel indices would not fit an int64
        raise InputError(f"voxel_m: {h:g} m is too small for points up to {float(np.abs(P).max()):g} m from the origin; use a larger voxel")
    idx = cells.astype(np.int64)
    idx -= idx.min(axis=0) - 1  # one empty layer all round
    shape = tuple(idx.max(axis=0) + 2)
    if np.prod(np.asarray(shape, dtype=float)) > 2e9:
        raise InputError(f"voxel_m: {h} m gives a grid of {shape} voxels; use a larger voxel")
    grid = np.zeros(shape, dtype=bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    occ = int(grid.sum())
    interior = int(ndimage.binary_erosion(grid).sum())  # 6-connected structuring element
    bnd = occ - interior
    return VoxelVolume(h, int(P.shape[0]), occ, bnd, occ * h**3, (occ - 0.5 * bnd) * h**3)


def check_voxel_size(model: RobotModel, voxel_m, name: str = "voxel_m") -> float:
    """``voxel_m`` as a float in (0, model.chain_length_m], or an `InputError` naming ``name``.

    The chain length (base → flange → tool point) bounds the distance of every reference
    point from the base, so a larger voxel holds the whole workspace in a few cells."""
    h = _check_positive(name, voxel_m)
    reach = model.chain_length_m
    if h > reach:
        raise InputError(
            f"{name}: {h:g} m is larger than the arm's reach ({model.name}: chain length {reach:.3f} m bounds it); "
            f"expected a voxel edge in (0, {reach:.3f}] m, well below it for a meaningful volume (default {DEFAULT_VOXEL_M} m)"
        )
    return h


def volume_convergence(
    points,
    voxel_m: float = DEFAULT_VOXEL_M,
    voxel_sizes_m: Sequence[float] = (0.02, 0.03, 0.04, 0.05, 0.08, 0.10),
    n_halvings: int = 4,
    tolerance: float = 0.02,
    hull_volume_m3: float | None = None,
    min_samples: int = MIN_CONVERGENCE_SAMPLES,
    min_voxels_across: float = MIN_VOXELS_ACROSS,
    max_boundary_fraction: float = MAX_BOUNDARY_FRACTION,
) -> dict:
    """Convergence check of :func:`voxel_volume`.

    Returns a dict with
      ``vs_samples``: volume at ``voxel_m`` for the first N/2^k points, k = n_halvings..0;
      ``vs_voxel``: volume of all points at each size in ``voxel_sizes_m``;
      ``relative_change_last_doubling``: (V(N) − V(N/2)) / V(N) of the corrected volume;
      ``reasons``: why the volume cannot be called converged (empty when it can);
      ``converged``: no reasons, i.e. all of
        * N ≥ ``min_samples`` (fewer cannot be judged: the prefixes repeat or hold noise);
        * the points span at least ``min_voxels_across`` voxels along their longest
          bounding-box edge (a coarser voxel measures the voxel, not the workspace);
        * at most ``max_boundary_fraction`` of the occupied voxels are boundary voxels
          (more: the samples are too sparse for the voxel, or the voxel too coarse for the
          shape, and the boundary correction is no longer a small correction);
        * the volume does not exceed the convex hull volume (``hull_volume_m3``, computed
          when not given), which bounds it, by more than ``tolerance`` (the voxel estimate
          of a convex set lies slightly above its hull: ~0.5 % for a cube at 25 voxels across);
        * |relative change over the last doubling| ≤ ``tolerance``.
    (The points are i.i.d. draws, so a prefix is itself a Monte Carlo sample.)
    """
    P = _check_points(points)
    n_halvings = _check_count("n_halvings", n_halvings, minimum=1)
    tol = _check_positive("tolerance", tolerance)
    min_samples = _check_count("min_samples", min_samples)
    across = _check_positive("min_voxels_across", min_voxels_across)
    max_bnd = _check_positive("max_boundary_fraction", max_boundary_fraction)
    hull = convex_hull_volume(P) if hull_volume_m3 is None else float(hull_volume_m3)
    N = P.shape[0]
    vs_n = []
    for k in range(n_halvings, -1, -1):
        m = max(1, N >> k)
        full = voxel_volume(P[:m], voxel_m)  # the last one (k = 0) is all N points
        vs_n.append({"samples": m, "volume_m3": full.volume_m3, "occupied_m3": full.occupied_m3})
    vs_h = []
    for h in voxel_sizes_m:
        v = voxel_volume(P, h)
        vs_h.append({"voxel_m": float(h), "volume_m3": v.volume_m3, "occupied_m3": v.occupied_m3})
    last, prev = vs_n[-1]["volume_m3"], vs_n[-2]["volume_m3"]
    rel = (last - prev) / last if last > 0 else math.inf
    h = full.voxel_m
    reasons = []
    if N < min_samples:
        reasons.append(f"{N:,} sample(s): at least {min_samples:,} are needed to judge convergence")
    extent = float((P.max(axis=0) - P.min(axis=0)).max())
    if extent == 0:
        reasons.append("all points coincide: they span no volume to resolve")
    elif h * across > extent:
        reasons.append(
            f"voxel {h:g} m is coarse for points spanning {extent:.3g} m ({extent / h:.3g} voxels across, "
            f"at least {across:g} needed: voxel ≤ {extent / across:.3g} m)"
        )
    frac = full.n_boundary / full.n_occupied
    if frac > max_bnd:
        reasons.append(
            f"{100 * frac:.0f} % of the {full.n_occupied:,} occupied voxels are boundary voxels (at most "
            f"{100 * max_bnd:.0f} %): too few samples for the voxel, or a voxel too coarse for the shape"
        )
    if last > hull * (1 + tol):  # a converged convex set sits within O(voxel²) of its hull
        reasons.append(
            f"the voxel volume {last:.4g} m³ exceeds the convex hull volume {hull:.4g} m³, its upper bound, by more than {100 * tol:g} %"
        )
    if not abs(rel) <= tol:
        reasons.append(f"the volume changed by {100 * rel:+.1f} % over the last doubling of N (at most ±{100 * tol:g} %)")
    return {
        "voxel_m": float(voxel_m),
        "vs_samples": vs_n,
        "vs_voxel": vs_h,
        "relative_change_last_doubling": float(rel),
        "tolerance": tol,
        "boundary_fraction": float(frac),
        "voxels_across": extent / h,
        "convex_hull_volume_m3": hull,
        "reasons": reasons,
        "converged": not reasons,
    }


def convex_hull_volume(points) -> float:
    """Volume of the convex hull of (N, 3) points, m³ (an upper bound: cavities count)."""
    from scipy.spatial import ConvexHull, QhullError

    P = _check_points(points)
    try:
        return float(ConvexHull(P).volume)
    except QhullError:  # fewer than 4 points or flat: no volume
        return 0.0


def srs_wrist_volume(upper_arm_m: float, forearm_m: float, shoulder_limit_rad: float, elbow_limit_rad: float) -> float:
    """Exact volume, m³, of the wrist-centre workspace of a spherical-shoulder / revolute-elbow
    arm like the iiwa (axis 1 vertical with ≥ ±90° range, axis 2 within ±shoulder_limit from
    vertical, axis 3 along the upper arm with ≥ ±90°, elbow ±elbow_limit).

    The wrist lies at distance r(q4) = √(a² + b² + 2ab cos q4) from the shoulder; at that
    distance it can point anywhere within the polar angle shoulder_limit + α(r) of the
    vertical, where α is the angle between the upper arm and the shoulder→wrist line. So
    V = ∫ 2π r² (1 − cos min(π, shoulder_limit + α(r))) dr over [r(elbow_limit), a + b].
    For the iiwa 14 (0.42, 0.40, 120°, 120°) this is 1.884 m³.
    """
    from scipy.integrate import quad

    a = _check_positive("upper_arm_m", upper_arm_m)
    b = _check_positive("forearm_m", forearm_m)
    s_lim = _check_positive("shoulder_limit_rad", shoulder_limit_rad)
    e_lim = _check_positive("elbow_limit_rad", elbow_limit_rad)
    r_in = math.sqrt(a * a + b * b + 2 * a * b * math.cos(min(e_lim, math.pi)))

    def shell(r: float) -> float:
        ca = (a * a + r * r - b * b) / (2 * a * r) if r > 0 else 1.0
        alpha = math.acos(min(1.0, max(-1.0, ca)))
        th = min(math.pi, s_lim + alpha)
        return 2 * math.pi * r * r * (1 - math.cos(th))

    val, _ = quad(shell, r_in, a + b, limit=200)
    return float(val)


# ------------------------------------------------------------------------------------------
# Maps
# ------------------------------------------------------------------------------------------


def section_grid(
    positions,
    values,
    cell_m: float = 0.04,
    half_width_m: float = 0.03,
    stat: str = "max",
):
    """Bin the samples of the x–z section through the base axis (|y| ≤ half_width_m) into
    square cells and reduce ``values`` per cell.

    Args:
        positions: (N, 3) points, m.
        values: (N,) value per point (e.g. manipulability).
        cell_m: cell edge, m.
        half_width_m: half thickness of the slab around y = 0, m.
        stat: "max" (the best any sampled configuration achieves there — redundant arms
            reach a point with many), "mean" or "count".

    Returns:
        (grid, x_edges, z_edges): grid (nx, nz) with NaN for empty cells; edges in m.
    """
    P = _check_points(positions)
    v = check_finite("values", as_float_array("values", values))
    if v.shape != (P.shape[0],):
        raise InputError(f"values: expected shape ({P.shape[0]},), got {v.shape}")
    h = _check_positive("cell_m", cell_m)
    w = _check_positive("half_width_m", half_width_m)
    if stat not in ("max", "mean", "count"):
        raise InputError(f"stat: expected 'max', 'mean' or 'count', got {stat!r}")
    sel = np.abs(P[:, 1]) <= w
    x, z, v = P[sel, 0], P[sel, 2], v[sel]
    lo_x = math.floor(P[:, 0].min() / h) * h
    lo_z = math.floor(P[:, 2].min() / h) * h
    nx = int(math.ceil((P[:, 0].max() - lo_x) / h)) + 1
    nz = int(math.ceil((P[:, 2].max() - lo_z) / h)) + 1
    x_edges = lo_x + h * np.arange(nx + 1)
    z_edges = lo_z + h * np.arange(nz + 1)
    ix = np.clip(((x - lo_x) / h).astype(np.int64), 0, nx - 1)
    iz = np.clip(((z - lo_z) / h).astype(np.int64), 0, nz - 1)
    flat = ix * nz + iz
    count = np.bincount(flat, minlength=nx * nz).astype(float)
    if stat == "count":
        out = count
    elif stat == "mean":
        with np.errstate(invalid="ignore"):
            out = np.bincount(flat, weights=v, minlength=nx * nz) / count
    else:
        out = np.full(nx * nz, -np.inf)
        np.maximum.at(out, flat, v)
    out = np.where(count > 0, out, np.nan).reshape(nx, nz)
    return out, x_edges, z_edges


def radial_profile(samples: WorkspaceSamples, bin_m: float = 0.05, singular_condition: float = DEFAULT_SINGULAR_CONDITION) -> list[dict]:
    """Per shell of distance from the shoulder: sample count, median position and 6-D
    manipulability, and the fraction near a singularity (condition_6d ≥ singular_condition)."""
    if not isinstance(samples, WorkspaceSamples):
        raise InputError(f"samples: expected WorkspaceSamples (from sample_workspace), got {type(samples).__name__}")
    h = _check_positive("bin_m", bin_m)
    kth = _check_positive("singular_condition", singular_condition)
    r = np.linalg.norm(samples.positions - samples.shoulder_m, axis=1)
    if r.size and float(r.max()) / h > 2.0**62:  # the shell indices would not fit an int64
        raise InputError(f"bin_m: {h:g} m is too small for samples up to {float(r.max()):g} m from the shoulder; use a larger bin")
    k = np.floor(r / h).astype(np.int64)
    rows = []
    for b in np.unique(k):
        sel = k == b
        rows.append(
            {
                "r_from_m": round(float(b * h), 9),
                "r_to_m": round(float((b + 1) * h), 9),
                "samples": int(sel.sum()),
                "manipulability_pos_median": float(np.median(samples.manipulability_pos[sel])),
                "manipulability_6d_median": float(np.median(samples.manipulability_6d[sel])),
                "near_singular_fraction": float(np.mean(samples.condition_6d[sel] >= kth)),
            }
        )
    return rows


# ------------------------------------------------------------------------------------------
# The whole analysis
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class WorkspaceAnalysis:
    """Samples plus the JSON-ready ``summary`` (see :func:`analyze_workspace`)."""

    samples: WorkspaceSamples
    summary: dict


def _stats(x: np.ndarray) -> dict:
    finite = x[np.isfinite(x)]
    if finite.size == 0:
        return {"min": math.inf, "median": math.inf, "mean": math.inf, "max": math.inf, "infinite": int(x.size)}
    return {
        "min": float(finite.min()),
        "p05": float(np.percentile(finite, 5)),
        "median": float(np.median(finite)),
        "mean": float(finite.mean()),
        "p95": float(np.percentile(finite, 95)),
        "max": float(finite.max()),
        "infinite": int(x.size - finite.size),
    }


def analyze_workspace(
    model: RobotModel,
    n_samples: int,
    rng: np.random.Generator,
    point: str = "wrist",
    voxel_m: float = DEFAULT_VOXEL_M,
    singular_condition: float = DEFAULT_SINGULAR_CONDITION,
    chunk_size: int = DEFAULT_CHUNK,
    progress: Callable[[int, int], None] | None = None,
) -> WorkspaceAnalysis:
    """Sample the workspace and summarise it (paper §3.3).

    ``summary`` keys (SI units): ``point``, ``samples``, ``shoulder_m``,
    ``max_reach_m`` (from the shoulder), ``min_reach_m`` (from the shoulder),
    ``max_reach_from_base_m``, ``max_horizontal_reach_m`` (from the base axis),
    ``z_range_m``, ``volume_m3`` (boundary-corrected voxel occupancy at ``voxel_m``),
    ``volume_occupied_m3`` (raw), ``voxel_m``, ``convex_hull_volume_m3``,
    ``volume_convergence`` (:func:`volume_convergence`), ``manipulability_pos``,
    ``manipulability_6d``, ``condition_pos``, ``condition_6d`` (statistics),
    ``near_singular`` (threshold and fractions), ``radial_profile``.
    """
    voxel_m = check_voxel_size(model, voxel_m)
    kth = _check_positive("singular_condition", singular_condition)
    if kth < 1:
        raise InputError(f"singular_condition: a condition number is ≥ 1, got {singular_condition}")
    s = sample_workspace(model, n_samples, rng, point=point, chunk_size=chunk_size, progress=progress)
    P = s.positions
    r_sh = np.linalg.norm(P - s.shoulder_m, axis=1)
    vol = voxel_volume(P, voxel_m)
    hull = convex_hull_volume(P)
    summary = {
        "robot": model.name,
        "tool": model.tool_name,
        "point": point,
        "samples": s.n,
        "shoulder_m": [float(c) for c in s.shoulder_m],
        "max_reach_m": float(r_sh.max()),
        "min_reach_m": float(r_sh.min()),
        "max_reach_from_base_m": float(np.linalg.norm(P, axis=1).max()),
        "max_horizontal_reach_m": float(np.hypot(P[:, 0], P[:, 1]).max()),
        "z_range_m": [float(P[:, 2].min()), float(P[:, 2].max())],
        "volume_m3": vol.volume_m3,
        "volume_occupied_m3": vol.occupied_m3,
        "voxel_m": voxel_m,
        "voxels_occupied": vol.n_occupied,
        "voxels_boundary": vol.n_boundary,
        "convex_hull_volume_m3": hull,
        "volume_convergence": volume_convergence(P, voxel_m, hull_volume_m3=hull),
        "manipulability_pos": _stats(s.manipulability_pos),
        "manipulability_6d": _stats(s.manipulability_6d),
        "condition_pos": _stats(s.condition_pos),
        "condition_6d": _stats(s.condition_6d),
        "near_singular": {
            "condition_threshold": kth,
            "fraction_6d": float(np.mean(s.condition_6d >= kth)),
            "fraction_pos": float(np.mean(s.condition_pos >= kth)),
        },
        "radial_profile": radial_profile(s, singular_condition=kth),
    }
    return WorkspaceAnalysis(s, summary)
