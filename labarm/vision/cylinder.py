"""6-DoF pose of a labelled bottle or vial (the label lies on a cylinder) from one RGB-D frame.

1. Depth → points on a ``stride_px`` grid with normals (cross product of the neighbours'
   differences); the support plane (RANSAC, :func:`~labarm.vision.microplate.ransac_plane`)
   and everything on it is removed (without ``up_cam``, a second plane is tried when the
   largest leaves no candidate).
2. Robust cylinder fits (:func:`fit_cylinders`): up to ``max_candidates`` cylinders, each among
   the points the previous ones left; RANSAC on pairs of points within two radii with normals —
   the axis is n₁ × n₂, the circle centre where the two normal lines meet in the plane across
   the axis, the radius their distance (within ``radius_range_m``; with ``upright``, the axis
   within ``max_tilt_deg`` of the bench normal); inliers lie within ``fit_tol_m`` of the
   surface with a normal pointing away from the axis; a hypothesis scores its inliers less its
   shell points (the space just outside a solid cylinder is empty). Then a least-squares refit
   (``scipy.optimize``, soft-L1) of axis, centre and radius on the inliers.
3. Per candidate, rotation about the axis and height: the image is unwrapped onto (arc length,
   height) of the fitted cylinder (``px_per_mm``, the visible ±``view_half_angle_deg``); SIFT
   matches of the label template against the unwrapped view vote for one translation (1-point
   RANSAC) and the best NCC peaks are further starts, each refined by ECC
   (``cv2.findTransformECC``, translation) to a fraction of a pixel and ranked by how well it
   explains the whole visible surface; arc offset / radius is the label's angle about the axis.
   The best candidate that passes (solid, enough of the label compared, ECC ≥ ``min_score``)
   is the pose.

Frames: camera = OpenCV optical. Object frame (the scenario's for a cylinder label): origin on
the surface at the label's centre, y along the axis toward the label's top (up), z out of the
surface (radial), x = y × z toward the label's right edge.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from labarm.errors import InputError
from labarm.vision.camera import Intrinsics, as_camera_matrix, back_project, project
from labarm.vision.features import to_gray
from labarm.vision.microplate import ransac_plane
from labarm.vision.pose import check_frame, make_options

__all__ = ["CylinderOptions", "CylinderEstimate", "CylinderDetector", "fit_cylinder", "fit_cylinders"]


@dataclass(frozen=True)
class CylinderOptions:
    """Tunables of :class:`CylinderDetector`.

    radius_range_m: accepted radii (default ±25 % of ``radius_m`` when given, else 5–60 mm).
    upright / max_tilt_deg: the axis must be within this of the bench normal (objects standing).
    axis_from_bench: with ``upright``, a fitted axis within 3° of the bench normal is replaced by
    it (fitted from thousands of bench points, it is the better estimate) and the centre refitted.
    fit_tol_m: RANSAC / refit inlier distance to the surface. min_inliers: fewer → not found.
    ransac_iters: pair samples. stride_px: depth sampling step. px_per_mm: unwrapped resolution.
    view_half_angle_deg: unwrapped angles either side of the direction to the camera.
    min_matches: label matches consistent with one translation. min_score: lowest ECC
    correlation of the label with the unwrapped view (0.6: in the labware benchmark every correct
    pose had ≥ 0.76 and the wrong ones 0.51–0.79 before the multi-start ECC; the half-resolution
    scene camera of the labware cell saw a correct label at 0.69). ncc_starts: NCC peaks tried as ECC starts
    beside the SIFT vote. depth_range_m: valid depth. seed: RANSAC.
    declared_radius: with ``radius_m`` given, refit the centre at that radius instead of using
    the fitted one (on by default: in the labware benchmark the fit ran up to 3 % small on the
    bottle at 0.7–0.8 m, which put the axis 0.4 mm to the side and the label's radial direction
    1.2° off; it had been off while the simulator printed labels 0.8 mm proud of the body).
    shell: the shell of a hypothesis reaches ``shell``·r outside its surface. max_shell: more
    shell points than this share of the inliers → not a solid cylinder (a plane, a bigger body).
    max_candidates: cylinders fitted one after another and tried with the label.
    min_label_cover: least share of the label on the visible surface for its correlation to
    count (a correct bottle label covers 63–72 %, a false detection on a plane's edge had 5–11 %).
    support_planes: planes tried as the support without ``up_cam``. select_on_surface: rank the
    ECC-refined label offsets by the R² of the whole visible surface (else by ECC's ρ).
    match_blur: the label template of ECC and the surface ranking is blurred by σ =
    hypot(0.8, ``match_blur`` · k) unwrapped px, k the unwrapped px per source px at the
    candidate's distance (0: a fixed 0.8 px): the unwrapped view of a far object is an upsampled
    blur of few source pixels (3 px/mm from 0.8 px/mm at 0.8 m), which a sharp label correlated
    with at ECC 0.36–0.59 on correct poses (labware benchmark, vial: recall 92.0/92.8 → 94.3/94.0 %
    on seeds 0/1 with 0.5, the bottle unchanged).
    max_radius_excess: with ``radius_m`` declared, a candidate whose fitted radius exceeds it by
    more than this share is rejected (another, bigger body; the fit on a small arc runs small, not
    large: in the labware benchmark the correct fits ran 12 % under to 1.2 % over, the two wrong
    vial detections 13 % and 21 % over). None: no check.
    label_thickness_m: the label's printed face stands this far proud of the body (paper and
    adhesive; the simulator's 0.2 mm): the label is unwrapped on that radius, which is the
    parallax of a point 0.2 mm out (on the 25 mm vial up to 0.9° of the label's angle 45° round,
    and 0.2 mm · tan(elevation) of its height, measured in the labware benchmark).
    full_res_refit: the centre is refitted on every depth pixel on the fitted surface, not the
    ``stride_px`` grid (labware benchmark, vial seed 0: the axis' sideways error σ 0.066 → 0.037 mm).
    edge_align / edge_shading / edge_robust: after ECC, the offset is refined against a model of
    the label on its body across the label's edges, with the light's variation around the
    cylinder and Huber weights (:meth:`CylinderDetector._align_edges`). ECC compares the label
    blurred on its own against the view, where the label's dark top band is blurred with the
    light body beside it, and takes no shading: its estimates ran low and to one side by an
    amount growing with distance (vial seed 0: −0.5 mm in height, −0.85° about the axis beyond
    0.6 m); with the edge model and the shading both biases are gone (docs/labware.md).
    """

    radius_range_m: tuple | None = None
    upright: bool = True
    max_tilt_deg: float = 20.0
    axis_from_bench: bool = True
    fit_tol_m: float = 0.0015
    min_inliers: int = 60
    ransac_iters: int = 400
    stride_px: int = 2
    px_per_mm: float = 3.0
    view_half_angle_deg: float = 70.0
    min_matches: int = 8
    min_score: float = 0.6
    depth_range_m: tuple = (0.1, 4.0)
    seed: int = 0
    declared_radius: bool = True
    ncc_starts: int = 3
    shell: float = 0.5
    max_shell: float = 0.25
    max_candidates: int = 3
    min_label_cover: float = 0.3
    support_planes: int = 2
    select_on_surface: bool = True
    match_blur: float = 0.5
    max_radius_excess: float | None = 0.06
    label_thickness_m: float = 0.0002
    full_res_refit: bool = True
    edge_align: bool = True
    edge_shading: bool = True
    edge_robust: float = 2.0

    def __post_init__(self) -> None:
        if self.radius_range_m is not None and not (len(self.radius_range_m) == 2 and 0 < self.radius_range_m[0] < self.radius_range_m[1]):
            raise InputError(f"radius_range_m: expected (min, max) with 0 < min < max, got {self.radius_range_m}")
        if not (isinstance(self.stride_px, int) and 1 <= self.stride_px <= 8):
            raise InputError(f"stride_px: expected an integer in [1, 8], got {self.stride_px!r}")
        if not 0.5 <= self.px_per_mm <= 10:
            raise InputError(f"px_per_mm: expected a value in [0.5, 10], got {self.px_per_mm}")
        if not 10 <= self.view_half_angle_deg <= 89:
            raise InputError(f"view_half_angle_deg: expected a value in [10, 89], got {self.view_half_angle_deg}")


@dataclass(frozen=True, eq=False)
class CylinderEstimate:
    """Result of one estimate (``found`` False: ``reason`` says why, pose fields None).

    T_cam_obj: (4, 4) label frame (module doc). confidence: [0, 1]. axis_cam / axis_point_cam:
    unit axis (up) and a point on it; radius_m: fitted radius; inliers: cylinder inlier count;
    fit_rms_m: RMS radial residual; label_matches: consistent SIFT matches; score: ECC
    correlation; angle_rad: the label centre's angle about the axis from the camera's side.
    """

    found: bool
    T_cam_obj: np.ndarray | None = None
    confidence: float = 0.0
    reason: str = ""
    name: str = ""
    axis_cam: np.ndarray | None = None
    axis_point_cam: np.ndarray | None = None
    radius_m: float = float("nan")
    inliers: int = 0
    fit_rms_m: float = float("nan")
    label_matches: int = 0
    score: float = float("nan")
    angle_rad: float = float("nan")
    shell_points: int = 0
    label_cover: float = 0.0
    edge_score: float = float("nan")
    timings_s: dict = field(default_factory=dict)


def _point_map(depth, K, stride, lo, hi):
    d = depth[::stride, ::stride].astype(np.float64)
    d[~(np.isfinite(d) & (d > lo) & (d < hi))] = np.nan
    vv, uu = np.mgrid[0:d.shape[0], 0:d.shape[1]]
    x = (uu * stride - K[0, 2]) / K[0, 0] * d
    y = (vv * stride - K[1, 2]) / K[1, 1] * d
    Pm = np.stack([x, y, d], -1)
    dx = np.full_like(Pm, np.nan)
    dy = np.full_like(Pm, np.nan)
    dx[:, 1:-1] = Pm[:, 2:] - Pm[:, :-2]
    dy[1:-1] = Pm[2:] - Pm[:-2]
    N = np.cross(dx, dy)
    nn = np.linalg.norm(N, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        N = N / nn
    flip = np.sum(N * Pm, -1) > 0  # normals toward the camera
    N[flip] *= -1
    ok = np.isfinite(Pm).all(-1) & np.isfinite(N).all(-1)
    # a normal across a depth edge is meaningless: neighbours must be within 1 cm
    ok &= np.linalg.norm(np.nan_to_num(dx, nan=1.0), axis=-1) < 0.01 * stride
    ok &= np.linalg.norm(np.nan_to_num(dy, nan=1.0), axis=-1) < 0.01 * stride
    return Pm[ok], N[ok], np.stack([uu[ok] * stride, vv[ok] * stride], -1)


def _support_planes(P, rng, min_above: int = 200, max_planes: int = 3, up=None, max_tilt_deg: float = 20.0):
    """Candidates for the plane the object stands on: of the dominant planes (RANSAC, each found
    among the points the previous ones left), those with at least ``min_above`` points in front
    of them (toward the camera) and, when ``up`` (3,) is known (gravity in the camera frame), a
    normal within ``max_tilt_deg`` of it — a camera beyond the bench's edge sees its vertical
    front face as the largest plane. Yields (n, d, inliers), largest first."""
    idx = np.arange(len(P))
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    for _ in range(max_planes):
        pl = ransac_plane(P[idx], rng, 0.004, 150)
        if pl is None:
            return
        n, d, keep = pl
        level = up is None or float(n @ up) >= cos_tilt
        if level and int(np.count_nonzero(P @ n - d > 0.004)) >= min_above:
            full = np.zeros(len(P), bool)
            full[idx[keep]] = True
            yield n, d, full
        idx = idx[~keep]
        if len(idx) < min_above:
            return


def _support_plane(P, rng, min_above: int = 200, max_planes: int = 3, up=None, max_tilt_deg: float = 20.0):
    """The first of :func:`_support_planes` → (n, d, inliers) or None."""
    return next(_support_planes(P, rng, min_above, max_planes, up, max_tilt_deg), None)


def _bilinear(img, x, y):
    """``img`` (H, W, C) at the points (x, y), bilinear, the points clamped inside → (n, C)."""
    H, W = img.shape[:2]
    x = np.clip(x, 0.0, W - 1.000001)
    y = np.clip(y, 0.0, H - 1.000001)
    x0, y0 = x.astype(np.intp), y.astype(np.intp)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return ((img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy)
            + (img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx) * fy)


def _wls(D, y, w=None):
    """Least squares D·x ≈ y with row weights w² (w as applied to the residuals), by the normal
    equations — D has a handful of well-scaled columns and thousands of rows, where an SVD per
    call cost 30 ms; a (near-)singular system falls back to lstsq."""
    Dw = D if w is None else D * w[:, None]
    yw = y if w is None else (y * w[:, None] if y.ndim == 2 else y * w)
    A = Dw.T @ Dw
    b = Dw.T @ yw
    try:
        x = np.linalg.solve(A + 1e-12 * np.trace(A) / len(A) * np.eye(len(A)), b)
        if np.all(np.isfinite(x)):
            return x
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(Dw, yw, rcond=None)[0]


def _shading_basis(theta):
    """(n, 5) functions of the surface normal's angle θ about an upright axis that span its
    diffuse light: 1, cos θ, sin θ (a directional light and the ambient, exactly) and cos 2θ,
    sin 2θ (most of a light's terminator on the visible side: max(0, cos(θ − φ)) = 1/π +
    cos(θ − φ)/2 + 2/(3π)·cos 2(θ − φ) − …)."""
    return np.column_stack([np.ones_like(theta), np.cos(theta), np.sin(theta), np.cos(2 * theta), np.sin(2 * theta)])


def _label_body_design(lab, foot, Fs):
    """Columns of the photometric model "the label on its body" at n pixels: ``lab`` the label's
    intensity there, ``foot`` its footprint (1 on the label, 0 on the bare body, between at a
    blurred edge), ``Fs`` (n, k) the functions the gains vary by (:func:`_shading_basis`, or ones)
    → (n, 2k + 1): lab · Fs (the label's gain), foot (a level on the label), (1 − foot) · Fs (the
    body's level)."""
    return np.column_stack([lab[:, None] * Fs, foot, (1.0 - foot)[:, None] * Fs])


def _cyl_residual(P, a, c, r):
    q = P - c
    q = q - np.outer(q @ a, a)
    return np.linalg.norm(q, axis=1) - r


def _basis(a):
    e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _model_masks(P, N, a, c, r, tol_m, shell):
    """Inliers (within ``tol_m`` of the surface, normal pointing away from the axis) and shell
    points (``2·tol_m`` to ``shell·r`` outside the surface, at the heights of the inliers' middle
    80 %) of the cylinder (a, c, r): a solid cylinder leaves the space around its visible surface
    empty, a plane or a larger body that a cylinder patch fits does not."""
    q = P - c
    h = q @ a
    q = q - np.outer(h, a)
    rad = np.linalg.norm(q, axis=1)
    res = rad - r
    inl = (np.abs(res) < tol_m) & (np.sum(q * N, axis=1) > 0.7 * rad)
    if shell <= 0 or not inl.any():
        return inl, np.zeros(len(P), bool)
    hi_, lo_ = h[inl].max(), h[inl].min()
    m = 0.1 * (hi_ - lo_)
    band = (res > 2 * tol_m) & (res < shell * r) & (h > lo_ + m) & (h < hi_ - m)
    return inl, band


def fit_cylinder(P, N, rng, radius_range_m, tol_m=0.0015, n_iter=400, axis_prior=None, max_tilt_deg=20.0, min_inliers=60,
                 shell=0.0, n_score=2000, n_final=4, tree=None):
    """Robust cylinder through points P (N, 3) with normals N (N, 3): RANSAC on pairs of points
    within 2 radii of each other, then least squares. A hypothesis scores its inliers, less its
    shell points when ``shell`` > 0 (see :func:`_model_masks`), counted on ``n_score`` random points
    (all when fewer); the ``n_final`` best are scored again on all points. ``tree``: a ``scipy.spatial.cKDTree`` of those points when the caller has one. → (axis (3,), point on axis (3,), radius, inlier mask, rms) or None."""
    from scipy.optimize import least_squares
    from scipy.spatial import cKDTree

    n = len(P)
    if n < max(10, min_inliers):
        return None
    rlo, rhi = radius_range_m
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    # hypotheses are scored on a random subset of the points (all hypotheses at once, numpy);
    # the pair partner of a sample is a random subset point within 2 radii of it
    S = rng.choice(n, n_score, replace=False) if n > n_score else np.arange(n)
    tree = cKDTree(P[S]) if tree is None else tree
    I = rng.integers(0, n, n_iter)
    J = np.full(n_iter, -1)
    for k, js in enumerate(tree.query_ball_point(P[I], 2.0 * rhi)):
        if js:
            for u in rng.integers(0, len(js), 3):  # a partner not too close (the normals' difference)
                j = S[js[u]]
                if np.sum((P[j] - P[I[k]]) ** 2) > (0.3 * rlo) ** 2:
                    J[k] = j
                    break
    I, J = I[J >= 0], J[J >= 0]
    A = np.cross(N[I], N[J])
    na = np.linalg.norm(A, axis=1)
    keep = na >= 0.15
    I, J, A = I[keep], J[keep], A[keep] / na[keep, None]
    if axis_prior is not None:
        keep = np.abs(A @ axis_prior) >= cos_tilt
        I, J, A = I[keep], J[keep], A[keep]
    # centre: p_i − t_i n_i = p_j − t_j n_j in the plane across the axis (least squares, 2 × 2)
    ni = N[I] - np.sum(N[I] * A, 1)[:, None] * A
    nj = N[J] - np.sum(N[J] * A, 1)[:, None] * A
    b = P[J] - P[I]
    b = b - np.sum(b * A, 1)[:, None] * A
    m00, m01, m11 = np.sum(ni * ni, 1), -np.sum(ni * nj, 1), np.sum(nj * nj, 1)
    r0, r1 = -np.sum(ni * b, 1), np.sum(nj * b, 1)
    det = m00 * m11 - m01 * m01
    ok = det > 1e-12
    with np.errstate(invalid="ignore", divide="ignore"):
        t0 = (m11 * r0 - m01 * r1) / det
        t1 = (m00 * r1 - m01 * r0) / det
    R = 0.5 * (t0 * np.sqrt(m00) + t1 * np.sqrt(m11))
    ok &= (t0 > 0) & (t1 > 0) & (R >= rlo) & (R <= rhi)
    I, A, R, ni, t0 = I[ok], A[ok], R[ok], ni[ok], t0[ok]
    C = P[I] - t0[:, None] * ni
    if axis_prior is not None:  # hypotheses along the prior too: the circle through three points
        A2, C2, R2 = _prior_hypotheses(P, S, tree, rng, n_iter, axis_prior, rlo, rhi)
        A, C, R = np.concatenate([A, A2]), np.concatenate([C, C2]), np.concatenate([R, R2])
    if not len(R):
        return None
    Ps, Ns = P[S], N[S]
    scores = np.zeros(len(R))
    for k0 in range(0, len(R), 64):
        sl = slice(k0, k0 + 64)
        a_, c_, r_ = A[sl, None, :], C[sl, None, :], R[sl, None]
        q = Ps[None] - c_
        h = np.sum(q * a_, -1)
        q = q - h[..., None] * a_
        rad = np.linalg.norm(q, axis=-1)
        res = rad - r_
        inl = (np.abs(res) < tol_m) & (np.sum(q * Ns[None], -1) > 0.7 * rad)
        cnt = inl.sum(1)
        score = cnt.astype(float)
        if shell > 0:
            hmax = np.where(inl, h, 0.0).max(1, keepdims=True)
            hmin = np.where(inl, h, 0.0).min(1, keepdims=True)
            m = 0.1 * (hmax - hmin)
            band = (res > 2 * tol_m) & (res < shell * r_) & (h > hmin + m) & (h < hmax - m)
            score -= band.sum(1)
        score[cnt * n < min_inliers * len(S)] = 0.0
        scores[sl] = score
    # the best few on the subset, scored again on all points
    best, best_score = None, 0
    for k in np.argsort(-scores)[:n_final]:
        if scores[k] <= 0:
            break
        inl, band = _model_masks(P, N, A[k], C[k], float(R[k]), tol_m, shell)
        cnt = int(inl.sum())
        score = cnt - int(band.sum())
        if cnt >= min_inliers and score > best_score:
            best, best_score = (A[k], C[k], float(R[k]), inl), score
    if best is None:
        return None
    a, c, r, inl = best
    e1, e2 = _basis(a)

    def unpack(x):
        ax = a + x[0] * e1 + x[1] * e2
        ax /= np.linalg.norm(ax)
        return ax, c + x[2] * e1 + x[3] * e2, x[4]

    for _ in range(2):
        Q = P[inl]

        def f(x, Q=Q):
            ax, cc, rr = unpack(x)
            return _cyl_residual(Q, ax, cc, rr)

        sol = least_squares(f, np.array([0.0, 0.0, 0.0, 0.0, r]), loss="soft_l1", f_scale=tol_m / 2, max_nfev=60)
        a2, c2, r2 = unpack(sol.x)
        if not rlo <= r2 <= rhi:
            break
        a, c, r = a2, c2, r2
        e1, e2 = _basis(a)
        inl, _ = _model_masks(P, N, a, c, r, tol_m, 0.0)
        if inl.sum() < min_inliers:
            return None
    rms = float(np.sqrt(np.mean(_cyl_residual(P[inl], a, c, r) ** 2)))
    return a, c, float(r), inl, rms


def _prior_hypotheses(P, S, tree, rng, n_iter, axis, rlo, rhi):
    """Cylinder hypotheses with the axis along ``axis`` (the bench normal for an upright object):
    the circle through three points within two radii of each other, projected across the axis,
    its radius within [rlo, rhi] and its centre behind the points as the camera (at the origin)
    sees them. Needs no normals: at 0.8 m the depth noise (σ ≈ 1 mm) turns the normals of
    neighbouring points by tens of degrees, and the pair hypotheses (axis = n₁ × n₂) of a small
    vial came out wrong in most draws. → (axes (k, 3), centres (k, 3), radii (k,))."""
    e1, e2 = _basis(axis)
    I = rng.integers(0, len(P), n_iter)
    near = tree.query_ball_point(P[I], 2.0 * rhi)
    n = np.array([len(js) for js in near])
    ok = n >= 3
    # two distinct neighbours of each: u0 uniform, u1 uniform among the others
    u0 = (rng.random(n_iter) * n).astype(np.intp)
    u1 = (u0 + 1 + (rng.random(n_iter) * np.maximum(n - 1, 1)).astype(np.intp)) % np.maximum(n, 1)
    J = np.array([S[js[a]] if m else -1 for js, a, m in zip(near, u0, ok)], np.intp)
    K = np.array([S[js[b]] if m else -1 for js, b, m in zip(near, u1, ok)], np.intp)
    I, J, K = I[ok], J[ok], K[ok]
    B = np.stack([e1, e2])
    a2, b2, c2 = P[I] @ B.T, P[J] @ B.T, P[K] @ B.T  # (k, 2) in the plane across the axis
    b2, c2 = b2 - a2, c2 - a2
    d = 2.0 * (b2[:, 0] * c2[:, 1] - b2[:, 1] * c2[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        bb, cc = np.sum(b2 * b2, 1), np.sum(c2 * c2, 1)
        ux = (c2[:, 1] * bb - b2[:, 1] * cc) / d
        uy = (b2[:, 0] * cc - c2[:, 0] * bb) / d
    R = np.hypot(ux, uy)
    ok = np.isfinite(R) & (R >= rlo) & (R <= rhi)
    I, ux, uy, R = I[ok], ux[ok], uy[ok], R[ok]
    C = P[I] + (ux[:, None] * e1 + uy[:, None] * e2)
    ok = np.sum((C - P[I]) * P[I], 1) > 0  # the axis behind the surface point
    return np.repeat(axis[None], int(ok.sum()), 0), C[ok], R[ok]


def fit_cylinders(P, N, rng, radius_range_m, tol_m=0.0015, n_iter=400, axis_prior=None, max_tilt_deg=20.0, min_inliers=60,
                  shell=0.5, max_models=3):
    """Up to ``max_models`` cylinders (:func:`fit_cylinder` with the shell score), each found among
    the points the previous ones left (its surface and what lies inside it over its height are
    taken out; its shell points stay, as evidence against a neighbouring patch of the same body):
    a bigger cylindrical body or a plane in view must not hide the object. A fit whose radius,
    refitted free, exceeds ``radius_range_m`` is a patch of a bigger body: its surface is taken
    out, it fills no slot, and the first such body comes last in the list with its own radius
    (a caller can say the body it saw was too big).
    → list of (axis, point on axis, radius, inlier mask over P, rms, shell points)."""
    out, bigger = [], []
    idx = np.arange(len(P))
    for _ in range(2 * max_models):
        if len(idx) < max(10, min_inliers) or len(out) >= max_models:
            break
        Pi, Ni = P[idx], N[idx]
        fit = fit_cylinder(Pi, Ni, rng, radius_range_m, tol_m, n_iter, axis_prior, max_tilt_deg, min_inliers, shell)
        if fit is None:
            break
        a, c, r, inl, rms = fit
        # a patch of a bigger body (a bottle beside a vial) holds a smaller cylinder within the
        # tolerance; with its radius free, the patch shows its true size: that body is taken out
        # whole and is no model (with the declared radius, rhi is where a fit is rejected anyway)
        _, cb, rb, _ = _refit_fixed_axis(Pi[inl], a, c, r)
        big = rb > radius_range_m[1]
        full = np.zeros(len(P), bool)
        full[idx[inl]] = True
        if big:
            c, r = cb, rb
            bigger.append((a, c, r, full, rms, 0))
        else:
            _, band = _model_masks(P, N, a, c, r, tol_m, shell)  # the shell among all points
            out.append((a, c, r, full, rms, int(band.sum())))
        q = Pi - c
        h = q @ a
        rad = np.linalg.norm(q - np.outer(h, a), axis=1)
        # a bigger body: its surface (not what its radius encloses: a plane's is huge)
        taken = ((np.abs(rad - r) < 2 * tol_m) | inl) if big else rad < r + 2 * tol_m
        taken &= (h > h[inl].min() - 0.01) & (h < h[inl].max() + 0.01)
        idx = idx[~taken]
    return out + bigger[:1]


def _circle_irls(Q, a, c, r, free_radius: bool, f_scale: float = 0.0007, iters: int = 30):
    """Centre (and with ``free_radius`` the radius) of points Q (n, 3) on a cylinder about the
    fixed axis direction a, started at (c, r): Gauss-Newton with soft-L1 weights (the IRLS of
    scipy's ``least_squares(loss="soft_l1", f_scale=…)``, the same optimum, vectorised: the scipy
    call with its numerical Jacobian was 15–20 ms on the thousands of full-resolution points)
    → (centre (3,), radius, rms residual)."""
    e1, e2 = _basis(a)
    B = np.stack([e1, e2])
    q = (Q - c) @ B.T  # (n, 2) across the axis, relative to the start
    x = np.zeros(2)
    rr = float(r)
    for _ in range(iters):
        d = q - x
        rho = np.linalg.norm(d, axis=1)
        ok = rho > 1e-12
        res = rho - rr
        w = 1.0 / np.sqrt(1.0 + (res / f_scale) ** 2)
        u = np.zeros_like(d)
        u[ok] = d[ok] / rho[ok, None]
        J = -u if not free_radius else np.column_stack([-u, -np.ones(len(u))])  # ∂res/∂(x, [r])
        Jw = J * w[:, None]
        A = J.T @ Jw
        try:
            step = np.linalg.solve(A + 1e-15 * np.eye(len(A)), -(Jw.T @ res))
        except np.linalg.LinAlgError:
            break
        x = x + step[:2]
        if free_radius:
            rr += float(step[2])
        if np.linalg.norm(step) < 1e-9:
            break
    res = np.linalg.norm(q - x, axis=1) - rr
    return c + x[0] * e1 + x[1] * e2, rr, float(np.sqrt(np.mean(res ** 2)))


def _refit_fixed_radius(Q, a, c, r):
    """Centre of points Q about a fixed axis direction a with a fixed radius r (least squares,
    soft-L1): a surface seen over a small arc pins the radius poorly, and a wrong radius moves
    the centre and scales the label's angle about the axis."""
    c2, _, rms = _circle_irls(Q, a, c, r, False)
    return c2, rms


def _refit_fixed_axis(Q, a, c, r):
    """Centre and radius of points Q about a fixed axis direction a (least squares, soft-L1)."""
    c2, r2, rms = _circle_irls(Q, a, c, r, True)
    return a, c2, r2, rms


class CylinderDetector:
    """Pose of a labelled cylinder (bottle, vial) in frames of a camera ``K``.

    ``label_rgb``: the label as printed (h, w, 3) uint8; ``label_size_m`` = (arc width, height)
    of the label on the cylinder; ``radius_m``: the declared radius (sets the default
    ``radius_range_m`` to ±25 %, and the pose uses it: ``declared_radius``). Caller mistakes raise
    ``InputError``; :meth:`estimate` never raises for a bad frame.
    """

    def __init__(self, label_rgb, label_size_m, K, dist=None, *, radius_m: float | None = None, name: str = "", **options):
        self.options = make_options(CylinderOptions, options)
        o = self.options
        self.K, self.dist = as_camera_matrix(K, dist)
        self.intrinsics = K if isinstance(K, Intrinsics) else None
        self.name = str(name)
        try:
            aw, ah = (float(s) for s in label_size_m)
        except (TypeError, ValueError):
            raise InputError(f"label_size_m: expected (arc_width_m, height_m), got {label_size_m!r}") from None
        if not (aw > 0 and ah > 0 and math.isfinite(aw) and math.isfinite(ah)):
            raise InputError(f"label_size_m: expected positive finite (arc_width_m, height_m), got {label_size_m!r}")
        self.label_size_m = (aw, ah)
        if radius_m is not None:
            radius_m = float(radius_m)
            if not (math.isfinite(radius_m) and radius_m > 0):
                raise InputError(f"radius_m: expected a positive radius in metres, got {radius_m!r}")
        self.radius_m = radius_m
        if o.radius_range_m is not None:
            self.radius_range_m = tuple(float(v) for v in o.radius_range_m)
        elif radius_m is not None:  # a fit over more than max_radius_excess is rejected: none is sought
            self.radius_range_m = (0.75 * radius_m, (1.25 if o.max_radius_excess is None else 1 + o.max_radius_excess) * radius_m)
        else:
            self.radius_range_m = (0.005, 0.06)
        g = to_gray(label_rgb, "label_rgb")
        if float(g.std()) < 2.0:
            raise InputError("label_rgb: the label is (nearly) uniform; a textured label is needed")
        ppm = o.px_per_mm
        self.label_px = (max(16, round(aw * 1000 * ppm)), max(16, round(ah * 1000 * ppm)))
        self.label = cv2.resize(g, self.label_px, interpolation=cv2.INTER_AREA)
        self.label_f = cv2.GaussianBlur(self.label, (0, 0), 0.8).astype(np.float32)  # as ECC compares it
        self._blurred: dict = {}
        self.sift = cv2.SIFT_create()
        self.kp, self.des = self.sift.detectAndCompute(self.label, None)
        if self.des is None or len(self.kp) < o.min_matches:
            raise InputError(f"label_rgb: only {0 if self.des is None else len(self.kp)} SIFT features on the label at "
                             f"{ppm} px/mm (need ≥ {o.min_matches})")
        self.label_xy = np.float32([k.pt for k in self.kp])
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)

    accepts_up = True  # estimate() takes up_cam (labarm.skills.locate passes the base's z)

    def _fail(self, reason, t0, **kw) -> CylinderEstimate:
        return CylinderEstimate(False, reason=reason, name=self.name, timings_s={"total": time.perf_counter() - t0}, **kw)

    def estimate(self, rgb, depth_m=None, up_cam=None) -> CylinderEstimate:
        """Pose in one frame: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float32 metres (needed);
        ``up_cam`` (3,): the world's up direction in the camera frame when the caller knows it
        (a camera on a calibrated arm): the bench is then the plane facing up, not the largest."""
        t0 = time.perf_counter()
        o = self.options
        gray, depth, why = check_frame(rgb, depth_m, None if self.intrinsics is None else self.intrinsics.frame_reason)
        if why:
            return self._fail(why, t0)
        if depth is None:
            return self._fail("depth_m: the cylinder detector needs a depth image (axis and radius come from depth)", t0)
        lo, hi = o.depth_range_m
        if self.dist.size and np.any(self.dist):
            return self._fail("distortion: undistort the frame first (the cylinder detector takes pinhole frames)", t0)
        P, N, uv = _point_map(depth, self.K, o.stride_px, lo, hi)
        if len(P) < 200:
            return self._fail(f"too few valid depth pixels ({len(P)})", t0)
        rng = np.random.default_rng(o.seed)
        up_hint = None
        if up_cam is not None:
            up_hint = np.asarray(up_cam, float).reshape(3)
            if not (np.all(np.isfinite(up_hint)) and np.linalg.norm(up_hint) > 1e-9):
                return self._fail(f"up_cam: expected a finite non-zero (3,) direction, got {up_cam!r}", t0)
            up_hint = up_hint / np.linalg.norm(up_hint)
        # the support plane: the largest with something in front of it; without gravity known the
        # largest may be a vertical face (a shelf's side, the bench's front) with the object not on
        # it, so a second plane is tried when the first leaves no candidate that passes
        planes = _support_planes(P, rng, up=up_hint)
        best, too_big = None, None
        for k in range(1 if up_hint is not None else o.support_planes):
            bench = next(planes, None)
            if bench is None and k > 0:
                break
            up, Pk, Nk = None, P, N
            if bench is not None:
                n, d, _ = bench
                rest = P @ n - d > 0.004  # above the bench
                up = n
                Pk, Nk = P[rest], N[rest]
            elif up_hint is not None:  # no bench in view (a grazing look): gravity is the axis prior
                up = up_hint
            fits = fit_cylinders(Pk, Nk, rng, self.radius_range_m, o.fit_tol_m, o.ransac_iters,
                                 up if (o.upright and up is not None) else None, o.max_tilt_deg, o.min_inliers,
                                 o.shell, o.max_candidates)
            # each cylinder found is a candidate; the label decides (the best correlation of those
            # whose surface and label pass the checks)
            for fit in fits:
                cand = self._candidate(gray, Pk, up, fit, depth)
                if cand.get("too_big") and too_big is None:
                    too_big = cand["reason"]
                if best is None or (cand["ok"] and not best["ok"]) or (cand["ok"] == best["ok"] and cand["score"] > best["score"]):
                    best = cand
            if best is not None and best["ok"]:
                break
        if best is None:
            return self._fail(f"no cylinder of radius {1000 * self.radius_range_m[0]:.0f}–{1000 * self.radius_range_m[1]:.0f} mm in the depth image", t0)
        kw = best["kw"]
        if not best["ok"]:
            also = f"; also in view: {too_big}" if too_big is not None and too_big != best["reason"] else ""
            return self._fail(best["reason"] + also, t0, **kw)
        return CylinderEstimate(True, best["T"], best["confidence"], "", self.name, timings_s={"total": time.perf_counter() - t0}, **kw)

    def _candidate(self, gray, P, up, fit, depth=None) -> dict:
        """The label on one fitted cylinder → dict(ok, score, reason, kw (estimate fields), T, confidence)."""
        o = self.options
        a, c, r, inl, rms, n_shell = fit
        r_fit = r
        if o.upright and o.axis_from_bench and up is not None and abs(a @ up) > math.cos(math.radians(3.0)):
            a, c, r, rms = _refit_fixed_axis(P[inl], up, c, r)
            r_fit = r
        Q = P[inl]
        if o.full_res_refit and depth is not None and o.stride_px > 1:
            Q = self._full_res_points(depth, Q, a, c, r)
        if o.declared_radius and self.radius_m is not None:
            c, rms = _refit_fixed_radius(Q, a, c, self.radius_m)
            r = self.radius_m
        if up is not None:
            if a @ up < 0:
                a = -a
        elif a @ np.array([0.0, -1.0, 0.0]) < 0:  # no bench: up = image up
            a = -a
        hs = (P[inl] - c) @ a
        c = c + float(np.median(hs)) * a  # axis point at the middle of the seen surface
        n_inl = int(inl.sum())
        kw = dict(axis_cam=a, axis_point_cam=c, radius_m=r_fit, inliers=n_inl, fit_rms_m=rms, shell_points=n_shell)
        out = dict(ok=False, score=-math.inf, kw=kw, T=None, confidence=0.0)
        if self.radius_m is not None and o.max_radius_excess is not None and r_fit > (1 + o.max_radius_excess) * self.radius_m:
            out["reason"] = (f"the fitted cylinder is larger than declared ({1000 * r_fit:.1f} mm for {1000 * self.radius_m:.1f} mm; "
                             f"max_radius_excess {o.max_radius_excess})")
            out["too_big"] = True
            return out
        if n_shell > o.max_shell * n_inl:
            out["reason"] = (f"the fitted cylinder is not a solid body ({n_shell} depth points just outside its surface, "
                             f"{n_inl} on it; max_shell {o.max_shell})")
            return out
        # unwrap onto (arc, height): e1 toward the camera, e2 = a × e1 (toward the label's right)
        tocam = -c - (-c @ a) * a
        e1 = tocam / np.linalg.norm(tocam)
        e2 = np.cross(a, e1)
        ppm = o.px_per_mm
        half = math.radians(o.view_half_angle_deg)
        rl = r + o.label_thickness_m  # the label's printed face stands proud of the body by its thickness
        h_lo, h_hi = float(hs.min() - np.median(hs)) - 0.005, float(hs.max() - np.median(hs)) + 0.005
        nw = max(8, int(round(2 * half * rl * 1000 * ppm)))
        nh = max(8, int(round((h_hi - h_lo) * 1000 * ppm)))
        s = (np.arange(nw) + 0.5) / ppm / 1000 - half * rl  # arc length on the label's face, left → right
        hh = h_hi - (np.arange(nh) + 0.5) / ppm / 1000  # height, top → bottom
        th = s / rl
        S = (c[None, None, :] + hh[:, None, None] * a[None, None, :]
             + rl * (np.cos(th)[None, :, None] * e1 + np.sin(th)[None, :, None] * e2))
        uvm = project(self.K, S.reshape(-1, 3)).reshape(nh, nw, 2).astype(np.float32)
        view = cv2.remap(gray, uvm[..., 0], uvm[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        inside = ((uvm[..., 0] >= 0) & (uvm[..., 0] <= gray.shape[1] - 1) & (uvm[..., 1] >= 0) & (uvm[..., 1] <= gray.shape[0] - 1))
        kp, des = self.sift.detectAndCompute(view, inside.astype(np.uint8) * 255)
        n_good = 0
        t = None
        if des is not None and len(kp) >= 2:
            pairs = self.matcher.knnMatch(des, self.des, k=2)
            good = [m for m, n2 in (p for p in pairs if len(p) == 2) if m.distance < 0.8 * n2.distance]
            if good:
                v_xy = np.float32([kp[m.queryIdx].pt for m in good])
                l_xy = self.label_xy[[m.trainIdx for m in good]]
                off = l_xy - v_xy  # label px = view px + offset (a pure translation on the unwrapped surface)
                votes = np.linalg.norm(off[:, None, :] - off[None, :, :], axis=2) < 2.0
                bi = int(np.argmax(votes.sum(1)))
                n_good = int(votes[bi].sum())
                if n_good >= o.min_matches:
                    t = off[votes[bi]].mean(0)
        # candidate offsets: the SIFT vote (when enough matches agree) and the best peaks of the
        # normalized cross-correlation of the whole unwrapped view over the label padded with its
        # mean (a far or blurred view has too few features; the view may show glass beside the
        # label); each refined by ECC on the overlap of the label and the visible surface, the
        # best correlation wins (one start alone locked onto a wrong arc offset in 3 of 90 views)
        starts = ([t] if t is not None else []) + self._ncc_offsets(view, o.ncc_starts)
        view_f = cv2.GaussianBlur(view, (0, 0), 0.8).astype(np.float32)
        t, score, cover, key = None, math.nan, 0.0, -math.inf
        surf = cv2.erode(inside.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        lab_f = None
        if o.match_blur:  # the label blurred as the source's pixels blur the unwrapped view
            k = float(np.linalg.norm(c)) / self.K[0, 0] * 1000 * ppm  # view px per source px
            sig = round(4 * math.hypot(0.8, o.match_blur * k)) / 4
            lab_f = self._blurred.get(sig)
            if lab_f is None:
                lab_f = self._blurred[sig] = cv2.GaussianBlur(self.label, (0, 0), sig).astype(np.float32)
        for t0_ in starts:
            t_i, s_i, c_i = self._ecc(view_f, inside, t0_, lab_f)
            if not s_i == s_i:  # NaN: no overlap to correlate
                if t is None:
                    t, cover = t_i, c_i
                continue
            k_i = self._surface_ncc(view_f, surf, t_i, lab_f, th) if o.select_on_surface else s_i
            if k_i > key:
                t, score, cover, key = t_i, s_i, c_i, k_i
        if o.edge_align and t is not None and score == score:
            t_e, e_score = self._align_edges(view_f, surf, t, sig if o.match_blur else 0.8, theta=th)
            if t_e is not None:
                t = t_e
                kw.update(edge_score=e_score)
        kw.update(label_matches=n_good, score=score, label_cover=cover)
        out["score"] = score if score == score else -math.inf
        if not score >= o.min_score:
            out["reason"] = f"the label correlates poorly with the surface (ECC {score:.2f} < {o.min_score})"
            return out
        if cover < o.min_label_cover:
            out["score"] = -math.inf
            out["reason"] = f"too little of the label on the visible surface ({100 * cover:.0f} % < {100 * o.min_label_cover:.0f} %)"
            return out
        lw, lh = self.label_px
        # label centre in view px → arc length and height
        ucv = (lw - 1) / 2.0 - t[0]
        vcv = (lh - 1) / 2.0 - t[1]
        s_c = (ucv + 0.5) / ppm / 1000 - half * rl
        h_c = h_hi - (vcv + 0.5) / ppm / 1000
        ang = s_c / rl
        z = math.cos(ang) * e1 + math.sin(ang) * e2
        T = np.eye(4)
        T[:3, 1] = a
        T[:3, 2] = z
        T[:3, 0] = np.cross(a, z)
        T[:3, 3] = c + h_c * a + r * z
        kw.update(angle_rad=ang)
        conf = float(max(0.0, min(1.0, score)) * (1.0 - 0.5 * math.exp(-n_good / 10.0)))
        out.update(ok=True, T=T, confidence=conf, reason="")
        return out

    def _full_res_points(self, depth, Q, a, c, r):
        """Every depth pixel (not only the ``stride_px`` grid) on the fitted cylinder (a, c, r)
        within ``fit_tol_m`` of its surface, over the image box and the heights of the inliers
        ``Q``: four times the points at stride 2, for the centre's refit (the sideways position of
        the axis turns the label's radial direction by offset / radius: 0.1 mm is 0.46° on the
        25 mm vial). ``Q`` itself when fewer are found."""
        o = self.options
        uv = project(self.K, Q)
        H, W = depth.shape
        u0, v0 = (max(0, int(math.floor(x)) - 2) for x in uv.min(0))
        u1, v1 = (int(math.ceil(x)) + 3 for x in uv.max(0))
        u1, v1 = min(W, u1), min(H, v1)
        if u1 <= u0 or v1 <= v0:
            return Q
        d = depth[v0:v1, u0:u1].astype(np.float64)
        vv, uu = np.mgrid[v0:v1, u0:u1]
        lo, hi = o.depth_range_m
        ok = np.isfinite(d) & (d > lo) & (d < hi)
        X = back_project(self.K, np.stack([uu[ok], vv[ok]], -1).astype(np.float64), d[ok])
        h = (X - c) @ a
        hq = (Q - c) @ a
        keep = (np.abs(_cyl_residual(X, a, c, r)) < o.fit_tol_m) & (h >= hq.min()) & (h <= hq.max())
        return X[keep] if int(keep.sum()) > len(Q) else Q

    def _edge_templates(self, sig: float):
        """The label on a bare body, blurred by ``sig`` (view px): ((H, W, 6) stack of A, B, ∂A/∂x,
        ∂A/∂y, ∂B/∂x, ∂B/∂y; pad) — A the label's intensities inside its footprint and 0 outside,
        B the footprint, both padded by ``pad`` px and then blurred, so that a combination of A, B
        and 1 − B models the view across the label's edge as the source's blur mixes label and
        body there."""
        key = ("edge", sig)
        got = self._blurred.get(key)
        if got is not None:
            return got
        pad = int(math.ceil(3 * sig)) + 3
        L = self.label.astype(np.float32)
        A = cv2.GaussianBlur(cv2.copyMakeBorder(L, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0.0), (0, 0), sig)
        B = cv2.GaussianBlur(cv2.copyMakeBorder(np.ones_like(L), pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0.0), (0, 0), sig)
        Ay, Ax = np.gradient(A)
        By, Bx = np.gradient(B)
        got = self._blurred[key] = (np.dstack([A, B, Ax, Ay, Bx, By]).astype(np.float64), pad)
        return got

    def _align_edges(self, view_f, surf, t, sig, iters: int = 30, theta=None, max_points: int = 8000):
        """Refine the label offset t (label px = view px + t) by Gauss-Newton on a model of the
        view across the label's edges, over the visible surface within the label's blurred
        footprint (:meth:`_edge_templates`): view ≈ g(θ) · A + level · B + b(θ) · (1 − B), the
        label's gain g and the bare body's level b each a combination of
        :func:`_shading_basis` of the surface normal's angle θ about the axis (``theta`` per view
        column; ``edge_shading``), else constants (:func:`_label_body_design`). The photometric
        coefficients are solved linearly at each step (variable projection); residuals beyond
        ``edge_robust`` robust σ are down-weighted (Huber: a specular highlight). Used on an even
        subsample of at most ``max_points`` pixels. → (t, the model's weighted correlation with
        the view on the label), or (None, nan) when a step was not finite, it walked more than
        3 px from t, or too little was compared."""
        stack, pad = self._edge_templates(sig)
        ys, xs = np.nonzero(surf)
        u0, v0 = xs + t[0] + pad, ys + t[1] + pad
        keep = (u0 >= 2) & (u0 <= stack.shape[1] - 3) & (v0 >= 2) & (v0 <= stack.shape[0] - 3)
        if int(keep.sum()) < 200:
            return None, math.nan
        idx = np.flatnonzero(keep)
        if len(idx) > max_points:  # an even subsample (the bottle's label near by has 50 000)
            keep = np.zeros_like(keep)
            keep[idx[np.linspace(0, len(idx) - 1, max_points).astype(np.intp)]] = True
        y = view_f[ys[keep], xs[keep]].astype(np.float64)
        # gain and body level as functions of the surface normal's angle per view column (else constants)
        Fs = _shading_basis(theta[xs[keep]]) if self.options.edge_shading and theta is not None else np.ones((len(y), 1))
        nf = Fs.shape[1]
        xs, ys = xs[keep].astype(np.float64), ys[keep].astype(np.float64)
        tt = np.asarray(t, np.float64).copy()
        wq = np.ones(len(y))
        for _ in range(iters):
            a_, b_, ax_, ay_, bx_, by_ = _bilinear(stack, xs + (tt[0] + pad), ys + (tt[1] + pad)).T
            D = _label_body_design(a_, b_, Fs)
            coef = _wls(D, y, wq)
            res = y - D @ coef
            if self.options.edge_robust > 0:
                sc = 1.4826 * float(np.median(np.abs(res))) + 1e-6
                wq = np.sqrt(np.minimum(1.0, self.options.edge_robust * sc / np.maximum(np.abs(res), 1e-12)))
                coef = _wls(D, y, wq)
                res = y - D @ coef
            g = Fs @ coef[:nf]  # ∂model/∂A and ∂model/∂B at each pixel
            gb = coef[nf] - Fs @ coef[nf + 1:]
            J = np.column_stack([g * ax_ + gb * bx_, g * ay_ + gb * by_])
            Jp = J - D @ _wls(D, J, wq)  # J orthogonal to the photometric columns (weighted)
            dt = _wls(Jp, res, wq)
            if not np.all(np.isfinite(dt)):
                return None, math.nan
            tt = tt + dt
            if np.linalg.norm(tt - t) > 3.0:
                return None, math.nan
            if np.linalg.norm(dt) < 1e-3:
                break
        # how well the model explains the view on the label: correlation over its footprint
        on = b_ > 0.5
        if int(on.sum()) < 50:
            return None, math.nan
        m_, y_, w_ = (D @ coef)[on], y[on], wq[on] ** 2
        mc, yc = m_ - np.average(m_, weights=w_), y_ - np.average(y_, weights=w_)
        den = math.sqrt(float(np.sum(w_ * mc * mc)) * float(np.sum(w_ * yc * yc)))
        return tt, (float(np.sum(w_ * mc * yc)) / den if den > 0 else math.nan)

    def _ncc_offsets(self, view, k: int = 3) -> list[np.ndarray]:
        """The ``k`` best offsets (label px = view px + t) of the NCC map, at least a quarter of
        the label's width apart."""
        lw, lh = self.label_px
        nh, nw = view.shape
        m = int(round(float(self.label.mean())))
        big = cv2.copyMakeBorder(self.label, nh, nh, nw, nw, cv2.BORDER_CONSTANT, value=m)
        res = cv2.matchTemplate(big, view, cv2.TM_CCOEFF_NORMED)
        out = []
        sup = max(2, lw // 4)
        for _ in range(max(1, k)):
            _, v, _, (x0, y0) = cv2.minMaxLoc(res)
            if not np.isfinite(v) or (out and v <= -1):
                break
            out.append(np.array([x0 - nw, y0 - nh], np.float64))
            res[max(0, y0 - sup):y0 + sup + 1, max(0, x0 - sup):x0 + sup + 1] = -2.0
        return out

    def _surface_ncc(self, view_f, surf, t, label_f=None, theta=None) -> float:
        """How well the label placed at offset t explains the whole visible surface (``surf``, view
        px): R² of the view ≈ gain · label + offset on the label's footprint and a constant (the
        bare body) beside it — the same pixels for every offset, unlike ECC's correlation, which
        covers only the label's overlap with the visible surface (on the 25 mm vial a shift of a
        quarter of the label correlated better over its smaller overlap). With ``theta`` (the
        surface normal's angle per view column) and ``edge_shading``, gain and body level vary
        by :func:`_shading_basis` (the design of :meth:`_align_edges`): under a light from one side the
        shading alone held R² to 0.31 and a wrong offset ranked 0.0008 above the right one."""
        nh, nw = view_f.shape
        M = np.float32([[1, 0, -t[0]], [0, 1, -t[1]]])
        label_f = self.label_f if label_f is None else label_f
        lab = cv2.warpAffine(label_f, M, (nw, nh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        foot = cv2.warpAffine(np.ones_like(label_f), M, (nw, nh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        y, x, f = view_f[surf].astype(np.float64), lab[surf].astype(np.float64), foot[surf].astype(np.float64)
        if len(y) < 200:
            return -math.inf
        if theta is not None and self.options.edge_shading:  # the light's variation about the axis, as _align_edges
            Fs = _shading_basis(np.broadcast_to(theta[None, :], surf.shape)[surf])
        else:
            Fs = np.ones((len(y), 1))
        X = _label_body_design(x, f, Fs)
        coef = _wls(X, y)
        ss = float(np.sum((y - y.mean()) ** 2))
        return 1.0 - float(np.sum((y - X @ coef) ** 2)) / ss if ss > 0 else -math.inf

    def _ecc(self, view_f, inside, t, label_f=None):
        """Refine the label offset t (label px = view px + t) by ECC (translation) → (t, ρ, share of the label compared): the view
        is the template, the label the input, masked to the label pixels on the visible surface."""
        lw, lh = self.label_px
        M = np.float32([[1, 0, t[0]], [0, 1, t[1]]])
        vis = cv2.warpAffine(inside.astype(np.uint8) * 255, M, (lw, lh), flags=cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        vis = cv2.erode(vis, np.ones((5, 5), np.uint8))
        cover = float(np.count_nonzero(vis)) / (lw * lh)
        if np.count_nonzero(vis) < 200:
            return t, float("nan"), cover
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-5)
        try:
            rho, W = cv2.findTransformECC(view_f, self.label_f if label_f is None else label_f, M.copy(), cv2.MOTION_TRANSLATION, crit, vis, 3)
        except cv2.error:
            return t, float("nan"), cover
        t2 = np.array([W[0, 2], W[1, 2]], np.float64)
        if np.linalg.norm(t2 - t) > 6.0:  # ECC walked off the SIFT estimate: keep the vote
            return t, float(rho), cover
        return t2, float(rho), cover
