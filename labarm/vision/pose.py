"""6-DoF pose of a textured planar object from one RGB-D frame (the paper's §3.6, eq. v1–v5).

Pipeline (each stage gated by a named minimum and timed):

1. SIFT on the frame, FLANN kd-tree kNN with Lowe's ratio test against the template's
   descriptors — the template's own plus those of affine-simulated views (tilts), so that views
   up to ~70° off-axis still match;
2. robust homography (USAC MAGSAC++ by default; ``"ransac"`` is the paper's), an LM refit on the
   inliers, and optionally a *rectified re-match*: the frame is warped into the template by the
   first estimate and matched again, which removes the foreshortening from the descriptors;
   degenerate homographies are rejected (:func:`labarm.vision.homography.quad_reason`);
3. pose from all inliers by IPPE (``cv2.SOLVEPNP_IPPE``): both planar candidates are kept,
   refined by LM and disambiguated with depth and reprojection error;
4. depth fusion: a robust plane fitted to depth samples inside the projected quad gives the
   surface normal and the distance; the in-plane rotation comes from the PnP x axis
   orthogonalized against the normal (the paper's "orthogonalized edge"), the origin is the
   ray through the projected template centre intersected with the plane.

``pose_method="paper"`` instead follows eq. v3–v5 literally: depth read at the projected
reference points P_c, P_x, P_y (patch median, nearest valid pixel, then a plane fitted to the
inliers' depth as fallbacks), i = x/|x|, j = y/|y|, k = i × j, re-orthonormalized. The paper's
P_x = (w, h/2) and P_y = (w/2, 0) lie on the object's border, where a depth patch half reads
the background; ``reference_inset`` (default 0.5) pulls them toward the centre (0 = the paper's).

Frames: camera = OpenCV optical (x right, y down, z forward); object origin at the template
centre, x toward the template's right edge, y toward its top edge, z out of the printed face.
``corners_px`` are the template's corners top-left, top-right, bottom-right, bottom-left (as
seen in the template image) in frame pixels; in the object frame they are (−w/2, h/2, 0),
(w/2, h/2, 0), (w/2, −h/2, 0), (−w/2, −h/2, 0).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, replace

import cv2
import numpy as np

from labarm._validate import as_float_array, check_finite, check_int, check_rigid
from labarm.errors import InputError
from labarm.lie import project_to_so3
from labarm.outcome import Status
from labarm.vision.camera import Intrinsics, as_camera_matrix, back_project
from labarm.vision.features import (
    FeatureMatcher,
    Features,
    SiftDetector,
    detect_affine,
    features_key,
    load_features,
    save_features,
    to_gray,
)
from labarm.vision.homography import (
    HOMOGRAPHY_METHODS,
    apply_homography,
    find_homography,
    quad_reason,
    template_corners_px,
)

__all__ = ["PoseEstimate", "EstimatorOptions", "PlanarPoseEstimator", "detect_all", "check_depth",
           "pose_from_reference_points", "fit_plane", "to_base"]


# OpenCV's SIFT (its default enable_precise_upscale=False) finds keypoints on the image upsampled
# 2× and reports half their coordinates, without the half-pixel shift that maps pixel centres
# ((x + ½)/2 − ½): every keypoint is reported 0.25 px right of and below the pixel-centre
# convention. Measured (tests/vision/test_pose.py): the template's 0.5× copy's keypoints,
# mapped back by pixel centres alone, lay 0.25 / 0.25 px (x / y) from the full-size ones.
SIFT_OFFSET_PX = 0.25

@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """Result of one estimate. When ``found`` is False, ``reason`` says why and the pose fields
    are None. ``status`` (SUCCEEDED / FAILED) and ``ok`` follow :class:`labarm.outcome.Outcome`.

    T_cam_obj: (4, 4) object pose in the OpenCV optical camera frame (metres).
    corners_px: (4, 2) template corners TL, TR, BR, BL in frame pixels.
    inliers: homography/PnP inlier count; n_matches: ratio-test matches.
    reprojection_error_px: RMS reprojection error of the inliers under ``T_cam_obj``.
    confidence: [0, 1] from inlier count and ratio, reprojection and depth agreement, ambiguity.
    ambiguity: error ratio best/second of the two IPPE candidates (1 = indistinguishable).
    depth_used: whether depth entered the pose; depth_rms_m: RMS plane residual of depth samples.
    timings_s: seconds per stage (features, matching, homography, rectify, pose, total; "frontal":
    time of a frontal first pass that was not kept).
    mode: "detect" or "track" (set by the tracker); t_s: frame time (tracker).
    T_base_obj: pose in the robot base frame when an extrinsic ``T_base_cam`` was given.
    T_cam_obj_raw: the unfiltered pose when a tracker filtered ``T_cam_obj``.
    inlier_template_px / inlier_image_px: the (N, 2) inlier correspondences.
    """

    found: bool
    T_cam_obj: np.ndarray | None = None
    corners_px: np.ndarray | None = None
    inliers: int = 0
    reprojection_error_px: float = float("nan")
    confidence: float = 0.0
    reason: str = ""
    timings_s: dict = field(default_factory=dict)
    name: str = ""
    H: np.ndarray | None = None
    n_matches: int = 0
    ambiguity: float = float("nan")
    depth_used: bool = False
    depth_rms_m: float = float("nan")
    mode: str = "detect"
    t_s: float = float("nan")
    T_base_obj: np.ndarray | None = None
    T_cam_obj_raw: np.ndarray | None = None
    inlier_template_px: np.ndarray | None = field(default=None, repr=False)  # (N, 2) template px
    inlier_image_px: np.ndarray | None = field(default=None, repr=False)

    @property
    def status(self) -> Status:
        """The outcome convention (:class:`labarm.outcome.Outcome`): SUCCEEDED when ``found``, else
        FAILED (no detection, a bad frame: expected failures, with ``reason``)."""
        return Status.SUCCEEDED if self.found else Status.FAILED

    @property
    def ok(self) -> bool:
        """True exactly when ``status`` is SUCCEEDED (the same as ``found``)."""
        return bool(self.found)

    def as_dict(self) -> dict:
        """JSON-friendly mapping (arrays as nested lists; the inlier point lists left out; ``status``
        as its value)."""
        out = {"status": self.status.value}
        for f in fields(self):
            if f.name in ("inlier_template_px", "inlier_image_px"):
                continue
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, float) and not math.isfinite(v):
                v = None
            out[f.name] = v
        return out


@dataclass(frozen=True)
class EstimatorOptions:
    """Tunables of :class:`PlanarPoseEstimator` (all have working defaults).

    ratio: Lowe's ratio. homography_method: a key of ``HOMOGRAPHY_METHODS``. ransac_thresh_px:
    inlier threshold. min_matches / min_inliers / min_inlier_ratio: stage gates. homography_attempts:
    robust fits tried while the model is degenerate: the configured method, plain RANSAC on all
    matches, then again each without the previous model's inliers. ransac_max_iters: iteration cap
    of each robust fit (what a frame without the object costs). affine_tilts: ASIFT tilts simulated
    on the template (() = plain SIFT). affine_scale: the simulated views are made from the template
    downscaled by this factor (1 = full size; 0.5 costs about a quarter of the build). template_scales: extra downscaled template copies (each with
    its affine views) for objects seen much smaller than the template. max_per_view: keep only the
    strongest SIFT features of each simulated view (0 = all). rectify: "auto" (re-match when the view is foreshortened
    by more than ``rectify_min_tilt`` or inliers are few), "always" or "never".
    pose_method: "fused" (IPPE + depth plane), "pnp" (IPPE only), "paper" (eq. v3–v5).
    reference_inset: 0 = paper's border reference points, 1 = all at the centre.
    depth_range_m: valid depth interval. depth_patch_px: patch side for reference-point depth.
    min_depth_points: fewer valid depth samples on the object → not found (with a reason).
    rgb_only_fallback: when depth is given but unusable, return the PnP pose instead of failing.
    template_max_side_px: larger templates are downscaled (INTER_AREA) before feature extraction.
    n_features / contrast_threshold: OpenCV SIFT parameters (0 = all features; Lowe's 0.04).
    flann_checks: FLANN leaf checks. knn_k: neighbours searched with simulated views (the ratio
    test's second neighbour is the nearest one at a different template point).
    min_template_features: fewer SIFT features on the template → InputError at construction.
    frontal_first: with simulated views and ``rectify="auto"``, first match against the template's
    own features only (k = 2, a quarter of the descriptors); keep that result when it is found
    with ≥ ``rectify_min_inliers`` inliers and foreshortening ≤ ``rectify_min_tilt`` (the views
    where the simulated tilts add nothing), else match the full set as without it.
    coarse_scale: coarse-to-fine detection (0 = off: the full-resolution pipeline only; the default
    0.5 costs ≈ 0.4× of it, see docs/vision.md): SIFT on the frame downscaled by this factor
    (a quarter of the pixels at 0.5), matched and fitted as above (≥ ``coarse_min_inliers``
    inliers), then the homography refined at full resolution by pyramidal KLT of up to
    ``refine_points`` template corners from the template warped into the frame (each may move
    ≤ ``refine_max_shift_px``) and a robust refit, ``refine_iters`` times; the pose stage runs on those correspondences.
    When any of it fails, the full-resolution pipeline runs (so recall does not depend on it).
    template_cache: keep the template's features (own, affine views, scales) in an on-disk cache
    keyed by the template's pixels and the extraction options (:func:`labarm.vision.features.cache_dir`;
    ``LABARM_CACHE_DIR`` overrides, ``off`` disables); a damaged entry is rebuilt.
    """

    ratio: float = 0.8
    homography_method: str = "usac_magsac"
    ransac_thresh_px: float = 3.0
    min_matches: int = 8
    min_inliers: int = 8
    min_inlier_ratio: float = 0.0
    homography_attempts: int = 4
    ransac_max_iters: int = 2000
    affine_tilts: tuple = (math.sqrt(2.0), 2.0, 2.0 * math.sqrt(2.0))
    affine_phi_step_deg: float = 72.0
    affine_scale: float = 1.0
    max_per_view: int = 0
    template_scales: tuple = ()
    rectify: str = "auto"
    rectify_min_tilt: float = 1.6
    rectify_min_inliers: int = 40
    pose_method: str = "fused"
    reference_inset: float = 0.5
    depth_range_m: tuple = (0.1, 10.0)
    depth_patch_px: int = 7
    depth_grid: int = 16
    min_depth_points: int = 20
    rgb_only_fallback: bool = False
    template_max_side_px: int = 640
    min_template_features: int = 20
    n_features: int = 0
    contrast_threshold: float = 0.04
    flann_checks: int = 16
    knn_k: int = 8
    frontal_first: bool = True
    coarse_scale: float = 0.5
    coarse_min_inliers: int = 10
    refine_points: int = 300
    refine_max_shift_px: float = 6.0
    refine_iters: int = 1
    template_cache: bool = True

    def __post_init__(self) -> None:
        if self.homography_method not in HOMOGRAPHY_METHODS:
            raise InputError(f"homography_method: unknown {self.homography_method!r}; expected one of {sorted(HOMOGRAPHY_METHODS)}")
        if self.rectify not in ("auto", "always", "never"):
            raise InputError(f"rectify: expected 'auto', 'always' or 'never', got {self.rectify!r}")
        if self.pose_method not in ("fused", "pnp", "paper"):
            raise InputError(f"pose_method: expected 'fused', 'pnp' or 'paper', got {self.pose_method!r}")
        if not 0.0 <= self.reference_inset < 1.0:
            raise InputError(f"reference_inset: expected a value in [0, 1), got {self.reference_inset}")
        lo, hi = self.depth_range_m
        if not 0 <= lo < hi:
            raise InputError(f"depth_range_m: expected (min, max) with 0 ≤ min < max, got {self.depth_range_m}")
        if self.min_inliers < 4 or self.min_matches < 4:
            raise InputError("min_inliers, min_matches: a homography needs at least 4 correspondences")
        object.__setattr__(self, "affine_tilts", tuple(float(t) for t in self.affine_tilts))
        object.__setattr__(self, "template_scales", tuple(float(t) for t in self.template_scales))
        if not all(0.05 <= t < 1.0 for t in self.template_scales):
            raise InputError(f"template_scales: expected scales in [0.05, 1), got {self.template_scales}")
        if not (self.coarse_scale == 0 or 0.2 <= self.coarse_scale < 1.0):
            raise InputError(f"coarse_scale: expected 0 (off) or a scale in [0.2, 1), got {self.coarse_scale}")
        if not 0.1 <= self.affine_scale <= 1.0:
            raise InputError(f"affine_scale: expected a scale in [0.1, 1], got {self.affine_scale}")
        if self.coarse_min_inliers < 4 or self.refine_points < 8 or self.refine_iters < 1:
            raise InputError("coarse_min_inliers ≥ 4, refine_points ≥ 8 and refine_iters ≥ 1 are needed")


def check_frame(rgb, depth_m, frame_reason=None) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """The checks every detector makes on its input frame, in order → (grey, depth, reason):
    ``rgb`` convertible to grey (:func:`~labarm.vision.features.to_gray`), its size right for the
    camera (``frame_reason(shape_hw) -> str``, e.g. :meth:`Intrinsics.frame_reason`; None: no
    check) and ``depth_m`` (:func:`check_depth`). ``reason`` is "" when the frame can be used."""
    try:
        gray = to_gray(rgb, "rgb")
    except InputError as exc:
        return None, None, str(exc)
    why = frame_reason(gray.shape) if frame_reason is not None else ""
    if why:
        return gray, None, why
    depth, why = check_depth(depth_m, gray.shape)
    return gray, depth, why


def check_depth(depth_m, shape: tuple[int, int]) -> tuple[np.ndarray | None, str]:
    """Validate a depth image against an RGB image of ``shape`` (H, W) → (float32 depth, reason)."""
    if depth_m is None:
        return None, ""
    if not isinstance(depth_m, np.ndarray):
        return None, f"depth_m: expected a numpy array, got {type(depth_m).__name__}"
    if depth_m.ndim == 3 and depth_m.shape[2] == 1:
        depth_m = depth_m[..., 0]
    if depth_m.ndim != 2:
        return None, f"depth_m: expected shape (H, W), got {depth_m.shape}"
    if depth_m.shape != tuple(shape):
        return None, f"depth_m: shape {depth_m.shape} differs from the RGB image's {tuple(shape)}; expected aligned frames"
    if not (np.issubdtype(depth_m.dtype, np.floating)):
        return None, f"depth_m: expected float metres (float32), got dtype {depth_m.dtype} (convert with the depth scale)"
    return np.asarray(depth_m, np.float32), ""


def fit_plane(P: np.ndarray, n_iter: int = 4, min_tol_m: float = 0.002, init=None, init_tol_m: float = 0.01):
    """Robust plane n·X = d through points P (N, 3): least squares with MAD-based re-weighting
    (inliers |r| < max(3.5 σ̂, ``min_tol_m``)). With ``init = (n0, d0)`` (e.g. the RGB pose's
    plane) only points within ``init_tol_m`` of it start, so an occluder covering most of the
    face cannot capture the fit. → (n (3,), d, inlier mask, rms residual m) or None."""
    P = check_finite("P", as_float_array("P", P))
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"P: expected points of shape (N, 3), got {P.shape}")
    n_iter = check_int("n_iter", n_iter, 1)
    if len(P) < 3:
        return None
    keep = np.ones(len(P), bool)
    if init is not None:
        n0, d0 = init
        keep = np.abs(P @ n0 - d0) < init_tol_m
    n = d = None
    for _ in range(n_iter):
        if keep.sum() < 3:
            return None
        Q = P[keep]
        c = Q.mean(0)
        _, _, Vt = np.linalg.svd(Q - c, full_matrices=False)
        n = Vt[2]
        d = float(n @ c)
        r = P @ n - d
        s = 1.4826 * np.median(np.abs(r[keep]))
        new = np.abs(r) < max(3.5 * s, min_tol_m)
        if np.array_equal(new, keep):
            break
        keep = new
    if keep.sum() < 3:
        return None
    rms = float(np.sqrt(np.mean((P[keep] @ n - d) ** 2)))
    return n, d, keep, rms


def _sample_depth(depth: np.ndarray, uv: np.ndarray, lo: float, hi: float):
    """Nearest-pixel depth at uv (N, 2) → (z (N,), valid (N,), integer pixel uv (N, 2))."""
    h, w = depth.shape
    ij = np.rint(uv).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    z = np.full(len(uv), np.nan, np.float64)
    z[inside] = depth[ij[inside, 1], ij[inside, 0]]
    valid = np.isfinite(z) & (z > lo) & (z < hi)
    return z, valid, ij.astype(np.float64)


def _patch_depth(depth: np.ndarray, uv, patch: int, lo: float, hi: float) -> float:
    """Depth at pixel uv: median of the valid values in a patch; the nearest valid pixel when
    fewer than half are valid; NaN when none is."""
    h, w = depth.shape
    u, v = int(round(uv[0])), int(round(uv[1]))
    r = max(1, patch // 2)
    u0, u1, v0, v1 = max(0, u - r), min(w, u + r + 1), max(0, v - r), min(h, v + r + 1)
    if u0 >= u1 or v0 >= v1:
        return float("nan")
    P = depth[v0:v1, u0:u1].astype(np.float64)
    ok = np.isfinite(P) & (P > lo) & (P < hi)
    if not ok.any():
        return float("nan")
    if ok.sum() >= 0.5 * ok.size:
        return float(np.median(P[ok]))
    vv, uu = np.nonzero(ok)
    k = np.argmin((uu + u0 - u) ** 2 + (vv + v0 - v) ** 2)
    return float(P[vv[k], uu[k]])


def pose_from_reference_points(P_c, P_x, P_y) -> np.ndarray:
    """Eq. v4–v5 (+ the paper's "refined by enforcing orthonormality"): i = x/|x|,
    j = y/|y|, k = x × y/|x × y| with x = P_x − P_c, y = P_y − P_c; R = [i j k] projected onto
    SO(3) (SVD); translation P_c. All (3,) in the camera frame → T_cam_obj (4, 4)."""
    P_c, P_x, P_y = (check_finite(nm, as_float_array(nm, p)) for nm, p in (("P_c", P_c), ("P_x", P_x), ("P_y", P_y)))
    for nm, p in (("P_c", P_c), ("P_x", P_x), ("P_y", P_y)):
        if p.shape != (3,):
            raise InputError(f"{nm}: expected a (3,) point in the camera frame, got shape {p.shape}")
    x, y = P_x - P_c, P_y - P_c
    nx, ny = np.linalg.norm(x), np.linalg.norm(y)
    k = np.cross(x, y)
    nk = np.linalg.norm(k)
    if nx < 1e-9 or ny < 1e-9 or nk < 1e-12 * nx * ny:
        raise InputError("reference points: collinear or coincident; cannot build a frame")
    R = project_to_so3(np.column_stack([x / nx, y / ny, k / nk]))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = P_c
    return T


def to_base(result: PoseEstimate, T_base_cam) -> PoseEstimate:
    """The estimate with ``T_base_obj = T_base_cam @ T_cam_obj`` (the fixed extrinsic, §3.6)."""
    T_base_cam = check_rigid("T_base_cam", T_base_cam, atol=1e-5)
    if not result.found or result.T_cam_obj is None:
        return result
    return replace(result, T_base_obj=T_base_cam @ result.T_cam_obj)


def make_options(cls, options: dict):
    """``cls(**options)`` for an options dataclass, with an unknown name an ``InputError`` that
    lists the known ones (instead of Python's TypeError)."""
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise InputError(f"options: unknown {', '.join(map(repr, unknown))}; known: {', '.join(names)}")
    try:
        return cls(**options)
    except (TypeError, ValueError, OverflowError) as exc:  # a value of the wrong type met a comparison
        if isinstance(exc, InputError):
            raise
        raise InputError(f"options: a value of the wrong type ({exc}); given {options!r}") from None


class PlanarPoseEstimator:
    """Pose of one textured planar object (a template image printed ``size_m`` = (width, height)
    metres large) in RGB-D frames of a camera with intrinsics ``K``.

    ``template_rgb``: (h, w, 3) uint8 RGB (or grey). ``K``: :class:`Intrinsics` or a (3, 3) matrix
    (``dist`` then gives the distortion). Options: see :class:`EstimatorOptions` (pass as keyword
    arguments). ``T_base_cam`` (4, 4), when given, adds ``T_base_obj`` to every estimate.

    Errors: construction is where caller mistakes raise ``InputError`` — a useless template
    (wrong dtype or channels, smaller than 16×16 px, uniform, too few features), an invalid
    camera matrix (see :func:`~labarm.vision.camera.as_camera_matrix`), bad ``size_m`` or options.
    The per-frame methods never raise for a bad frame (the tracker depends on it): a frame of
    another size than the intrinsics' ``width × height`` (or, with a bare matrix, one whose
    principal point lies outside the frame), of the wrong dtype or channels, too small, or with a
    depth image of the wrong shape or dtype gives ``found=False`` and a reason naming what was
    wrong (see :meth:`frame_reason` and :func:`check_depth`).
    """

    def __init__(self, template_rgb, size_m, K, dist=None, *, name: str = "", T_base_cam=None, **options):
        self.options = make_options(EstimatorOptions, options)
        o = self.options
        self.name = str(name)
        self.K, self.dist = as_camera_matrix(K, dist)
        self.intrinsics = K if isinstance(K, Intrinsics) else None
        try:
            sw, sh = (float(s) for s in size_m)
        except (TypeError, ValueError):
            raise InputError(f"size_m: expected (width_m, height_m), got {size_m!r}") from None
        if not (sw > 0 and sh > 0 and math.isfinite(sw) and math.isfinite(sh)):
            raise InputError(f"size_m: expected positive finite (width_m, height_m), got {size_m!r}")
        self.size_m = (sw, sh)
        self.T_base_cam = None if T_base_cam is None else check_rigid("T_base_cam", T_base_cam, atol=1e-5)
        gray = to_gray(template_rgb, "template_rgb")
        scale = min(1.0, o.template_max_side_px / max(gray.shape))
        if scale < 1.0:
            gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        if float(gray.std()) < 2.0:
            raise InputError("template_rgb: the template is (nearly) uniform; a textured template is needed")
        self.template_gray = gray
        self.template_size_px = (gray.shape[1], gray.shape[0])
        self.detector = SiftDetector(n_features=o.n_features, contrast_threshold=o.contrast_threshold)
        key = None
        if o.template_cache:
            key = features_key(gray, {f: getattr(o, f) for f in ("n_features", "contrast_threshold", "affine_tilts",
                                                                  "affine_phi_step_deg", "max_per_view", "template_scales",
                                                                  "affine_scale")},
                               code_files=(__file__,))
        cached = load_features(key) if key else None
        if cached is not None and set(cached) == {"base", "all"}:
            base, feats = cached["base"], cached["all"]
        else:
            base, feats = self._extract(gray)
            if key and len(base) >= o.min_template_features:
                save_features(key, {"base": base, "all": feats})
        if len(base) < o.min_template_features:
            raise InputError(f"template_rgb: only {len(base)} SIFT features on the template (need ≥ "
                             f"{o.min_template_features}); use a more textured or larger template")
        self.base_features = base
        self.features = feats
        self.matcher = FeatureMatcher(feats, ratio=o.ratio, checks=o.flann_checks, k=o.knn_k if (o.affine_tilts or o.template_scales) else 2)
        self._refine_cache = None  # template pyramid and KLT corners (coarse-to-fine), built on first use
        self._base_matcher = None  # template's own features, k = 2 (frontal first pass, rectified re-matching)
        if o.affine_tilts or o.template_scales:
            self._frontal_matcher()
        w, h = self.template_size_px
        self.corners_template_px = template_corners_px(w, h)
        self.corners_obj = self.template_to_object(self.corners_template_px)

    def _extract(self, gray) -> tuple[Features, Features]:
        """SIFT on the template, its affine-simulated views and scaled copies → (own, all)."""
        o = self.options
        base = self.detector.detect(gray)
        if len(base) < o.min_template_features:
            return base, base
        parts = [base]
        if o.affine_tilts:
            parts.append(detect_affine(self.detector, gray, o.affine_tilts, o.affine_phi_step_deg, o.max_per_view,
                                       scale=o.affine_scale))
        for s in o.template_scales:
            # the template as it looks from farther away: SIFT on a downscaled copy, mapped back
            small = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            if min(small.shape) < 32:
                continue
            sx, sy = small.shape[1] / gray.shape[1], small.shape[0] / gray.shape[0]
            for f in ([self.detector.detect(small)] +
                      ([detect_affine(self.detector, small, o.affine_tilts, o.affine_phi_step_deg)] if o.affine_tilts else [])):
                if len(f):
                    # pixel centres map as (q + ½)/s − ½, but OpenCV's SIFT reports keypoints
                    # SIFT_OFFSET_PX off that convention (in every image alike), so the copy's
                    # keypoints land where the full-size template's own would be reported
                    o_ = SIFT_OFFSET_PX
                    xy = np.stack([(f.xy[:, 0] + 0.5 - o_) / sx - 0.5 + o_, (f.xy[:, 1] + 0.5 - o_) / sy - 0.5 + o_], -1).astype(np.float32)
                    parts.append(Features(xy, f.desc, (f.size / sx).astype(np.float32), f.response))
        return base, Features.concat(parts)

    # -- geometry helpers -----------------------------------------------------------------
    def template_to_object(self, uv) -> np.ndarray:
        """Template pixels (..., 2) → object-frame points (..., 3) on the face (z = 0)."""
        uv = np.asarray(uv, np.float64)
        w, h = self.template_size_px
        sw, sh = self.size_m
        x = ((uv[..., 0] + 0.5) / w - 0.5) * sw
        y = (0.5 - (uv[..., 1] + 0.5) / h) * sh
        return np.stack([x, y, np.zeros_like(x)], -1)

    def object_to_template(self, xy) -> np.ndarray:
        """Object-frame (x, y) (..., 2) in metres → template pixels (..., 2)."""
        xy = np.asarray(xy, np.float64)
        w, h = self.template_size_px
        sw, sh = self.size_m
        return np.stack([(xy[..., 0] / sw + 0.5) * w - 0.5, (0.5 - xy[..., 1] / sh) * h - 0.5], -1)

    def frame_reason(self, shape_hw) -> str:
        """Why a grey frame of ``shape_hw`` = (H, W) cannot be used with this estimator's camera,
        or "" if it can: with :class:`Intrinsics`, (H, W) must be (height, width); a bare matrix
        carries no image size, so only its principal point is checked: it must lie inside the frame,
        at least 5 % of the frame's width/height from its border (a 640×480 matrix on a 320×240
        frame puts it on the corner). A pose from a frame of another size is confidently wrong
        (0.57 m off for a 320×240 frame with 640×480 intrinsics): pass :class:`Intrinsics`."""
        h, w = int(shape_hw[0]), int(shape_hw[1])
        k = self.intrinsics
        if k is not None:
            return k.frame_reason((h, w))
        cx, cy = float(self.K[0, 2]), float(self.K[1, 2])
        mx, my = 0.05 * w, 0.05 * h
        if not (mx - 0.5 <= cx <= w - 0.5 - mx and my - 0.5 <= cy <= h - 0.5 - my):
            return (f"rgb: frame is {w}×{h} px but the camera matrix's principal point ({cx:g}, {cy:g}) is not inside "
                    "it (5 % margin); the matrix is for another image size (pass Intrinsics with width and height)")
        return ""

    def _fail(self, reason: str, timings: dict, t0: float, **kw) -> PoseEstimate:
        timings["total"] = time.perf_counter() - t0
        return PoseEstimate(False, reason=reason, timings_s=timings, name=self.name, **kw)

    # -- the pipeline ---------------------------------------------------------------------
    def estimate(self, rgb, depth_m=None) -> PoseEstimate:
        """Pose in one frame: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float32 metres aligned
        to it (0/NaN = invalid) or None (RGB only: IPPE pose, scale from ``size_m``).
        Never raises for a bad frame: returns ``found=False`` with a reason (a frame of another
        size than the intrinsics: "rgb: frame is 320×240 px but the intrinsics are for 640×480 px; …")."""
        t0 = time.perf_counter()
        timings: dict = {}
        gray, depth, why = check_frame(rgb, depth_m, self.frame_reason)
        if why:
            return self._fail(why, timings, t0)
        if self.options.coarse_scale:
            res = self._coarse_attempt(gray, depth, timings, t0)
            if res is not None:
                return res
        t = time.perf_counter()
        frame = self.detector.detect(gray)
        timings["features"] = time.perf_counter() - t
        return self.estimate_from_features(frame, gray, depth, timings=timings, t0=t0)

    def coarse_features(self, gray: np.ndarray) -> Features:
        """SIFT on the frame downscaled by ``coarse_scale`` (INTER_AREA), keypoints in full-resolution
        pixels (what :meth:`estimate_from_features` takes with ``refine=True``)."""
        s = self.options.coarse_scale or 0.5
        small = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        f = self.detector.detect(small)
        sx, sy = small.shape[1] / gray.shape[1], small.shape[0] / gray.shape[0]
        xy = np.stack([(f.xy[:, 0] + 0.5) / sx - 0.5, (f.xy[:, 1] + 0.5) / sy - 0.5], -1).astype(np.float32)
        return Features(xy.reshape(-1, 2), f.desc, (f.size / sx).astype(np.float32), f.response)

    def _coarse_attempt(self, gray, depth, timings, t0, frame: Features | None = None, t_features: float = 0.0):
        """Coarse-to-fine: SIFT on the downscaled frame (or the given coarse ``frame`` features,
        shared by several templates), match + homography as usual, KLT refinement at full
        resolution, pose. The estimate when found, else None (``timings["coarse"]`` keeps the time
        spent, the full-resolution pipeline then runs)."""
        t = time.perf_counter()
        if frame is None:
            frame = self.coarse_features(gray)
            t_features = time.perf_counter() - t
        sub: dict = {"features": t_features}
        res = self.estimate_from_features(frame, gray, depth, timings=sub, t0=t0, refine=True)
        if res.found:
            timings.update(sub)
            return replace(res, timings_s=timings)
        timings["coarse"] = time.perf_counter() - t + t_features
        return None

    def estimate_from_features(self, frame: Features, gray: np.ndarray, depth: np.ndarray | None,
                               *, timings: dict | None = None, t0: float | None = None, mask_xy=None,
                               refine: bool = False) -> PoseEstimate:
        """Stages 2–4 on precomputed frame features (shared by several templates); ``gray`` (H, W)
        uint8 and ``depth`` (H, W) float32 or None as returned by :func:`to_gray` and
        :func:`check_depth`. A frame of the wrong size gives ``found=False`` (:meth:`frame_reason`).
        ``refine``: the features are coarse (a downscaled frame): the homography needs
        ≥ ``coarse_min_inliers`` inliers and is refined by KLT at full resolution (no rectified re-match)."""
        t0 = time.perf_counter() if t0 is None else t0
        timings = {} if timings is None else timings
        o = self.options
        why = self.frame_reason(np.shape(gray))
        if why:
            return self._fail(why, timings, t0)
        try:
            t = time.perf_counter()
            if len(frame) < o.min_matches:
                return self._fail(f"too few keypoints in the frame ({len(frame)} < {o.min_matches}): blank, uniform or tiny image?", timings, t0)
            if o.frontal_first and o.rectify == "auto" and self.matcher.k > 2:
                res = self._frontal_attempt(frame, gray, depth, timings, t0, refine)
                if res is not None:
                    return res
                t = time.perf_counter()
            qi, ti, rr = self.matcher.match(frame)
            timings["matching"] = timings.get("matching", 0.0) + time.perf_counter() - t
            if len(qi) < o.min_matches:
                return self._fail(f"too few matches ({len(qi)} < {o.min_matches}): object not in view", timings, t0, n_matches=len(qi))
            order = np.argsort(rr)  # best first (PROSAC)
            src = self.features.xy[ti[order]].astype(np.float64)
            dst = frame.xy[qi[order]].astype(np.float64)
            gate = (lambda H, n: n >= o.coarse_min_inliers) if refine else None
            return self.estimate_from_matches(src, dst, gray, depth, timings=timings, t0=t0, gate=gate, refine=refine)
        except (cv2.error, np.linalg.LinAlgError, InputError) as exc:
            return self._fail(f"estimation failed: {type(exc).__name__}: {exc}", timings, t0)

    def _frontal_attempt(self, frame, gray, depth, timings, t0, refine: bool = False):
        """Cheap first pass: match against the template's own features only; the result when it
        is found, well supported and not foreshortened (nothing the simulated views or the
        rectified re-match would add), else None (timings keep the time spent)."""
        o = self.options
        t = time.perf_counter()
        qi, ti, rr = self._frontal_matcher().match(frame)
        timings["matching"] = time.perf_counter() - t
        if len(qi) < o.rectify_min_inliers:
            timings["frontal"] = timings["matching"]
            return None
        order = np.argsort(rr)
        src = self.base_features.xy[ti[order]].astype(np.float64)
        dst = frame.xy[qi[order]].astype(np.float64)
        sub: dict = {}
        def gate(H, n):
            return n >= o.rectify_min_inliers and _foreshortening(H, self.template_size_px) <= o.rectify_min_tilt

        res = self.estimate_from_matches(src, dst, gray, depth, timings=sub, t0=t0, rectify="never", gate=gate,
                                         refine=refine)
        if res.found:
            timings.update(sub)
            return replace(res, timings_s=timings)
        timings["frontal"] = time.perf_counter() - t
        return None

    def _frontal_matcher(self) -> FeatureMatcher:
        o = self.options
        if self._base_matcher is None:
            self._base_matcher = FeatureMatcher(self.base_features, ratio=o.ratio, checks=o.flann_checks, k=2)
        return self._base_matcher

    def estimate_from_matches(self, src_tmpl_px, dst_img_px, gray, depth, *, timings=None, t0=None,
                              rectify: str | None = None, mode: str = "detect", gate=None,
                              refine: bool = False) -> PoseEstimate:
        """Stages 2–4 from putative template ↔ frame correspondences (N, 2) each. ``gate``:
        optional ``(H, n_inliers) -> bool`` checked after the homography; False → not found
        (reason "homography gate"), without the pose stage. ``refine``: replace the inliers by KLT
        correspondences of the template's corners at full resolution (:meth:`_klt_refine`; not
        found when that fails) instead of the rectified re-match. A frame of the wrong size gives
        ``found=False`` (:meth:`frame_reason`)."""
        t0 = time.perf_counter() if t0 is None else t0
        timings = {} if timings is None else timings
        o = self.options
        why = self.frame_reason(np.shape(gray))
        if why:
            return self._fail(why, timings, t0, mode=mode)
        n_matches = len(src_tmpl_px)
        t = time.perf_counter()
        w, h = self.template_size_px
        pool_src, pool_dst = np.asarray(src_tmpl_px, np.float64), np.asarray(dst_img_px, np.float64)
        first_why = ""
        full_src, full_dst = pool_src, pool_dst
        for attempt in range(max(1, o.homography_attempts)):
            # attempt 2 re-runs plain RANSAC on all matches (a different sampler: USAC can miss a
            # model at ~10 % inliers); later attempts drop the previous degenerate model's inliers,
            # so a wrong dominant hypothesis (a similar label, repeated texture) cannot hide the right one
            method = o.homography_method
            if attempt == 1 and method != "ransac":
                method, pool_src, pool_dst = "ransac", full_src, full_dst
            H, mask = find_homography(pool_src, pool_dst, method, o.ransac_thresh_px, max_iters=o.ransac_max_iters)
            n = 0 if H is None else int(mask.sum())
            if H is None or n < o.min_inliers:
                why = f"too few homography inliers ({n} < {o.min_inliers})"
                if attempt == 0 and o.homography_method != "ransac" and o.homography_attempts > 1:
                    continue  # let plain RANSAC try all matches
                break
            if mask.mean() < o.min_inlier_ratio and n < 3 * o.min_inliers:
                why = f"inlier ratio {mask.mean():.2f} < {o.min_inlier_ratio} with only {n} inliers"
                break
            src, dst = pool_src[mask], pool_dst[mask]
            H, inl = _refit(src, dst, H, min(2.0, o.ransac_thresh_px))
            src, dst = src[inl], dst[inl]
            corners = apply_homography(H, self.corners_template_px)
            why = quad_reason(corners, w / h, image_size=(gray.shape[1], gray.shape[0]))
            if not why:
                break
            first_why = first_why or why
            pool_src, pool_dst = pool_src[~mask], pool_dst[~mask]
        timings["homography"] = time.perf_counter() - t
        if why:
            # a degenerate model seen on the way says more than the final "too few inliers"
            return self._fail(first_why or why, timings, t0, n_matches=n_matches)
        if gate is not None and not gate(H, len(src)):
            return self._fail("homography gate", timings, t0, n_matches=n_matches, inliers=len(src), H=H)
        rect = o.rectify if rectify is None else rectify
        if refine:
            t = time.perf_counter()
            got = self._klt_refine(H, gray)
            timings["refine"] = time.perf_counter() - t
            if got is None:
                return self._fail("coarse-to-fine: KLT refinement found too few consistent corners", timings, t0,
                                  n_matches=n_matches, inliers=len(src), H=H)
            H, src, dst, n_matches = got
            corners = apply_homography(H, self.corners_template_px)
            why = quad_reason(corners, w / h, image_size=(gray.shape[1], gray.shape[0]))
            if why:
                return self._fail(why, timings, t0, n_matches=n_matches)
            rect = "never"
        if rect != "never":
            t = time.perf_counter()
            if rect == "always" or len(src) < o.rectify_min_inliers or _foreshortening(H, self.template_size_px) > o.rectify_min_tilt:
                got = self._rectified_rematch(H, gray)
                if got is not None:
                    H2, src2, dst2 = got
                    c2 = apply_homography(H2, self.corners_template_px)
                    if not quad_reason(c2, w / h, image_size=(gray.shape[1], gray.shape[0])) and len(src2) >= o.min_inliers:
                        H, src, dst, corners = H2, src2, dst2, c2
            timings["rectify"] = time.perf_counter() - t
        t = time.perf_counter()
        res = self._pose(src, dst, H, corners, depth, n_matches, mode)
        timings["pose"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t0
        res = replace(res, timings_s=timings, inlier_template_px=src, inlier_image_px=dst)
        if res.found and self.T_base_cam is not None:
            res = replace(res, T_base_obj=self.T_base_cam @ res.T_cam_obj)
        return res

    def _refine_points(self):
        """(template pyramid [level 0, 1, …], template corners (N, 2) in level-0 px), built once."""
        if self._refine_cache is None:
            o = self.options
            g = self.template_gray
            pyr = [g]
            while min(pyr[-1].shape) >= 64 and len(pyr) < 6:
                pyr.append(cv2.pyrDown(pyr[-1]))
            h, w = g.shape
            m = max(4, int(round(0.03 * min(w, h))))
            mask = np.zeros_like(g)
            mask[m:h - m, m:w - m] = 255
            c = cv2.goodFeaturesToTrack(g, maxCorners=o.refine_points, qualityLevel=0.01,
                                        minDistance=max(4.0, min(w, h) / 40.0), mask=mask, blockSize=5)
            pts = np.zeros((0, 2)) if c is None else c.reshape(-1, 2).astype(np.float64)
            self._refine_cache = (pyr, pts)
        return self._refine_cache

    def _klt_refine(self, H, gray):
        """``refine_iters`` rounds of :meth:`_klt_once`, each from the previous round's H (the
        template re-warped, so strongly foreshortened views converge too); None when the first fails."""
        got = None
        for _ in range(self.options.refine_iters):
            nxt = self._klt_once(H if got is None else got[0], gray)
            if nxt is None:
                break
            got = nxt
        return got

    def _klt_once(self, H, gray):
        """Refine a coarse H at full resolution: the template (the pyramid level nearest the frame's
        scale) warped into the frame's bounding box of the quad, gain/offset matched to the frame,
        pyramidal KLT of its corners to the frame from their predicted positions, robust refit.
        → (H, template px (N, 2), frame px (N, 2), tracked count) or None."""
        o = self.options
        pyr, pts = self._refine_points()
        if len(pts) < o.min_inliers:
            return None
        w, h = self.template_size_px
        corners = apply_homography(H, self.corners_template_px)
        if not np.isfinite(corners).all():
            return None
        scale = math.sqrt(max(_quad_area(corners), 1.0) / (w * h))  # frame px per template px
        level = int(min(len(pyr) - 1, max(0, math.floor(math.log2(1.0 / max(scale, 1e-6))))))
        H_level = H @ np.diag([2.0 ** level, 2.0 ** level, 1.0])  # level px → frame px
        gh, gw = gray.shape
        pad = 12
        x0, y0 = (max(0, int(math.floor(v)) - pad) for v in corners.min(0))
        x1 = min(gw, int(math.ceil(corners[:, 0].max())) + pad + 1)
        y1 = min(gh, int(math.ceil(corners[:, 1].max())) + pad + 1)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        if _foreshortening(H, self.template_size_px) > o.rectify_min_tilt:
            return self._klt_rectified(H, gray, pyr, pts, level)
        A = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ H_level
        size = (x1 - x0, y1 - y0)
        warped = cv2.warpPerspective(pyr[level], A, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        inside = cv2.warpPerspective(np.full_like(pyr[level], 255), A, size, flags=cv2.INTER_NEAREST,
                                     borderMode=cv2.BORDER_CONSTANT)
        crop = gray[y0:y1, x0:x1]
        mw, sw = cv2.meanStdDev(warped, mask=inside)
        mc, sc = cv2.meanStdDev(crop, mask=inside)
        gain = float(sc[0, 0]) / max(float(sw[0, 0]), 1e-3)
        warped = cv2.convertScaleAbs(warped, alpha=gain, beta=float(mc[0, 0]) - gain * float(mw[0, 0]))
        p0 = apply_homography(H, pts) - [x0, y0]
        r = 10
        ok = np.isfinite(p0).all(1) & (p0[:, 0] >= r) & (p0[:, 1] >= r) & (p0[:, 0] < size[0] - r) & (p0[:, 1] < size[1] - r)
        if ok.sum() < o.min_inliers:
            return None
        src = pts[ok]
        p0 = np.ascontiguousarray(p0[ok], np.float32).reshape(-1, 1, 2)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(warped, crop, p0, p0.copy(), winSize=(15, 15), maxLevel=2,
                                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
                                             flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        p1 = p1.reshape(-1, 2).astype(np.float64)
        good = (st.ravel() == 1) & np.isfinite(p1).all(1) & (np.linalg.norm(p1 - p0.reshape(-1, 2), axis=1) <= o.refine_max_shift_px)
        n_tracked = int(good.sum())
        if n_tracked < max(o.coarse_min_inliers, o.min_inliers):
            return None
        src, dst = src[good], p1[good] + [x0, y0]
        H2, mask = find_homography(src, dst, o.homography_method, min(2.0, o.ransac_thresh_px), max_iters=o.ransac_max_iters)
        if H2 is None or mask.sum() < max(o.coarse_min_inliers, 0.5 * n_tracked):
            return None
        H2, inl = _refit(src[mask], dst[mask], H2, 1.0)
        src, dst = src[mask][inl], dst[mask][inl]
        if len(src) < max(o.coarse_min_inliers, 0.4 * n_tracked):
            return None
        return H2, src, dst, n_tracked

    def _klt_rectified(self, H, gray, pyr, pts, level):
        """:meth:`_klt_once` for strongly foreshortened views (> ``rectify_min_tilt``): the frame is
        warped into the template's pixels (pyramid ``level``) by H⁻¹ and the template's corners are
        tracked there, then mapped back through H — the KLT window then sees the template's own
        geometry, and the compressed axis is not aliased. Same gates; → as :meth:`_klt_once`."""
        o = self.options
        L = pyr[level]
        gh, gw = gray.shape
        pred = apply_homography(H, pts)
        r = 10
        ok = np.isfinite(pred).all(1) & (pred[:, 0] >= r) & (pred[:, 1] >= r) & (pred[:, 0] < gw - r) & (pred[:, 1] < gh - r)
        if ok.sum() < o.min_inliers:
            return None
        pts = pts[ok]
        Hs = H @ np.diag([2.0 ** level, 2.0 ** level, 1.0])
        rect = cv2.warpPerspective(gray, np.linalg.inv(Hs), (L.shape[1], L.shape[0]), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE)
        mw, sw = cv2.meanStdDev(L)
        mc, sc = cv2.meanStdDev(rect)
        gain = float(sc[0, 0]) / max(float(sw[0, 0]), 1e-3)
        Ln = cv2.convertScaleAbs(L, alpha=gain, beta=float(mc[0, 0]) - gain * float(mw[0, 0]))
        p0 = np.ascontiguousarray(pts / 2.0 ** level, np.float32).reshape(-1, 1, 2)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(Ln, rect, p0, p0.copy(), winSize=(15, 15), maxLevel=2,
                                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
                                             flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        p1 = p1.reshape(-1, 2).astype(np.float64)
        good = (st.ravel() == 1) & np.isfinite(p1).all(1) & (np.linalg.norm(p1 - p0.reshape(-1, 2), axis=1) <= o.refine_max_shift_px)
        n_tracked = int(good.sum())
        if n_tracked < max(o.coarse_min_inliers, o.min_inliers):
            return None
        src, dst = pts[good], apply_homography(Hs, p1[good])
        H2, mask = find_homography(src, dst, o.homography_method, min(2.0, o.ransac_thresh_px), max_iters=o.ransac_max_iters)
        if H2 is None or mask.sum() < max(o.coarse_min_inliers, 0.5 * n_tracked):
            return None
        H2, inl = _refit(src[mask], dst[mask], H2, 1.0)
        src, dst = src[mask][inl], dst[mask][inl]
        if len(src) < max(o.coarse_min_inliers, 0.4 * n_tracked):
            return None
        return H2, src, dst, n_tracked

    def _rectified_rematch(self, H, gray):
        """Warp the frame into template pixels with H⁻¹, SIFT + match against the template's own
        (un-simulated) features, and compose: H_new = H · H_rect. Returns (H, src, dst) or None."""
        o = self.options
        w, h = self.template_size_px
        # resample no finer than the frame's resolution on the object (saves time on small views)
        scale = min(1.0, max(0.25, math.sqrt(_quad_area(apply_homography(H, self.corners_template_px)) / (w * h)) * 1.25))
        S = np.diag([scale, scale, 1.0])
        S[0, 2] = S[1, 2] = 0.5 * scale - 0.5  # pixel-centre convention
        Hs = H @ np.linalg.inv(S)  # rectified (scaled) px → frame px
        rw, rh = max(16, int(round(w * scale))), max(16, int(round(h * scale)))
        rect = cv2.warpPerspective(gray, np.linalg.inv(Hs), (rw, rh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        f = self.detector.detect(rect)
        if len(f) < o.min_inliers:
            return None
        qi, ti, _ = self._frontal_matcher().match(f)
        if len(qi) < o.min_inliers:
            return None
        src = self.base_features.xy[ti].astype(np.float64)
        rect_xy = f.xy[qi].astype(np.float64)
        dst = apply_homography(Hs, rect_xy)  # where the feature is in the frame
        H2, mask = find_homography(src, dst, o.homography_method, o.ransac_thresh_px)
        if H2 is None or mask.sum() < o.min_inliers:
            return None
        H2, inl = _refit(src[mask], dst[mask], H2, min(1.5, o.ransac_thresh_px))
        return H2, src[mask][inl], dst[mask][inl]

    def _pose(self, src, dst, H, corners, depth, n_matches, mode) -> PoseEstimate:
        o = self.options
        lo, hi = o.depth_range_m
        obj = self.template_to_object(src)
        fail_kw = dict(n_matches=n_matches, inliers=len(src), corners_px=corners, H=H, mode=mode)
        if o.pose_method == "paper":
            if depth is None:
                return PoseEstimate(False, reason="pose_method='paper' needs a depth image", name=self.name, **fail_kw)
            T, why = self._paper_pose(H, src, dst, depth)
            if T is None:
                return PoseEstimate(False, reason=why, name=self.name, **fail_kw)
            err = _reproj_rms(T, obj, dst, self.K, self.dist)
            conf = _confidence(len(src), n_matches, err, o.ransac_thresh_px, None, 1.0)
            return PoseEstimate(True, T, corners, len(src), err, conf, "", {}, self.name, H, n_matches,
                                float("nan"), True, float("nan"), mode)
        cands = _ippe(obj, dst, self.K, self.dist)
        if not cands:
            return PoseEstimate(False, reason="IPPE found no pose", name=self.name, **fail_kw)
        samples = None
        if depth is not None:
            # depth samples on a grid inside the projected quad (10 % margin from the border)
            g = np.linspace(0.1, 0.9, o.depth_grid)
            w, h = self.template_size_px
            gu, gv = np.meshgrid(g * w - 0.5, g * h - 0.5)
            uv = apply_homography(H, np.stack([gu.ravel(), gv.ravel()], -1))
            z, valid, ij = _sample_depth(depth, uv, lo, hi)
            samples = back_project(self.K, ij[valid], z[valid], self.dist) if valid.any() else np.zeros((0, 3))
            if len(samples) < o.min_depth_points and not o.rgb_only_fallback:
                return PoseEstimate(False, reason=f"too few valid depth samples on the object ({len(samples)} < "
                                    f"{o.min_depth_points}): depth missing, NaN, zero or out of {lo}–{hi} m",
                                    name=self.name, **fail_kw)
            if len(samples) < o.min_depth_points:
                samples = None
        # rank the IPPE candidates: reprojection error, plus agreement with depth (a truncated mean
        # residual, so samples on an occluder count as "far", not as arbitrary large numbers)
        scored = []
        for T, err in cands:
            s = err / max(o.ransac_thresh_px, 1e-6)
            if samples is not None:
                tau = max(0.01, 0.03 * T[2, 3])
                r = np.abs(samples @ T[:3, 2] - float(T[:3, 2] @ T[:3, 3]))
                s += 5.0 * float(np.mean(np.minimum(r, tau))) / tau
            scored.append((s, T, err))
        scored.sort(key=lambda x: x[0])
        best_s, T, err = scored[0]
        ambiguity = float(best_s / scored[1][0]) if len(scored) > 1 and scored[1][0] > 0 else 0.0
        depth_rms = float("nan")
        depth_used = False
        if samples is not None and o.pose_method == "fused":
            why = ""
            for _, Tc, errc in scored:  # best first; the other candidate only if the best fails
                Tf, err_f, rms, why = self._fuse_depth(Tc, errc, samples, H, obj, dst)
                if Tf is not None:
                    T, err, depth_used, depth_rms = Tf, err_f, True, rms
                    break
            if not depth_used and not o.rgb_only_fallback:
                return PoseEstimate(False, reason=why, name=self.name, **fail_kw)
        conf = _confidence(len(src), n_matches, err, o.ransac_thresh_px, depth_rms if depth_used else None,
                           ambiguity if not depth_used else min(ambiguity, 0.5))
        return PoseEstimate(True, T, corners, len(src), err, conf, "", {}, self.name, H, n_matches, ambiguity,
                            depth_used, depth_rms, mode)

    def _fuse_depth(self, T, err, samples, H, obj, dst):
        """Depth fusion for one RGB candidate → (T_fused, reprojection px, plane rms m, "") or
        (None, nan, nan, reason)."""
        o = self.options
        n0 = T[:3, 2]
        # start from the RGB pose's plane; its distance is good to a few % (scale from size_m)
        plane = fit_plane(samples, init=(n0, float(n0 @ T[:3, 3])), init_tol_m=max(0.01, 0.03 * T[2, 3]))
        if plane is None or plane[2].sum() < o.min_depth_points:
            return None, float("nan"), float("nan"), (
                "depth on the object does not fit the image's plane (occluded, wrong size_m or a false match)")
        n, d, keep, rms = plane
        if n @ T[:3, 2] < 0:
            n, d = -n, -d
        Tf = _fuse(T, n, d, H, self.object_to_template(np.zeros(2)), self.K, self.dist)
        if Tf is None:
            return None, float("nan"), float("nan"), "depth plane is parallel to the viewing ray"
        # joint refinement: reprojection of the inliers and point-to-plane distances of the depth
        # samples, each weighted by its own noise (image σ from the RGB fit, depth σ from the plane
        # fit), so a small visible depth patch cannot tilt a pose the image pins down, and vice versa
        sigma_px = max(0.3, err / math.sqrt(2.0))
        sigma_m = max(0.0005, rms)
        Tf = _refine_joint(Tf, obj, dst, samples[keep], self.K, self.dist, sigma_px, sigma_m)
        err_f = _reproj_rms(Tf, obj, dst, self.K, self.dist)
        rms = float(np.sqrt(np.mean((samples[keep] @ Tf[:3, 2] - Tf[:3, 2] @ Tf[:3, 3]) ** 2)))
        # the fused pose must still explain the image: a wrong match, or an occluder read as the
        # face, shows up as a large reprojection error
        if err_f > max(2.5, 2.0 * err + 1.0):
            return None, float("nan"), float("nan"), (
                f"image and depth disagree (reprojection {err_f:.1f} px with the depth plane, {err:.1f} px without)")
        return Tf, err_f, rms, ""

    def _paper_pose(self, H, src, dst, depth):
        """Eq. v3–v5 with the paper's depth fallbacks. → (T or None, reason)."""
        o = self.options
        lo, hi = o.depth_range_m
        w, h = self.template_size_px
        a = 1.0 - o.reference_inset
        # eq. v3 in template pixels: P_c = (w/2, h/2), P_x = (w, h/2), P_y = (w/2, 0), pulled inward by the inset
        ref = np.array([[0.5, 0.5], [0.5 + 0.5 * a, 0.5], [0.5, 0.5 - 0.5 * a]]) * [w, h] - 0.5
        uv = apply_homography(H, ref)
        zs = np.array([_patch_depth(depth, p, o.depth_patch_px, lo, hi) for p in uv])
        if not np.isfinite(zs).all():
            # planar fit on the inliers' depth, intersected with the reference rays
            z, valid, ij = _sample_depth(depth, dst, lo, hi)
            if valid.sum() < 3:
                return None, f"too few valid depth values ({int(valid.sum())}) at the reference points and inliers"
            plane = fit_plane(back_project(self.K, ij[valid], z[valid], self.dist))
            if plane is None:
                return None, "inlier depth does not fit a plane"
            n, d = plane[0], plane[1]
            for k in np.nonzero(~np.isfinite(zs))[0]:
                ray = back_project(self.K, uv[k], 1.0, self.dist)
                den = float(n @ ray)
                zs[k] = d / den if abs(den) > 1e-9 else np.nan
            if not (np.isfinite(zs).all() and np.all(zs > lo)):
                return None, "depth plane fallback failed at the reference points"
        P = back_project(self.K, uv, zs, self.dist)
        try:
            return pose_from_reference_points(P[0], P[1], P[2]), ""
        except InputError as exc:
            return None, str(exc)


def detect_all(estimators, rgb, depth_m=None) -> list[PoseEstimate]:
    """Estimate several templates in one frame with one SIFT pass (the estimators must share the
    frame-SIFT settings; the first one's detector is used)."""
    ests = list(estimators)
    if not ests:
        return []
    t0 = time.perf_counter()
    try:
        gray = to_gray(rgb, "rgb")
    except InputError as exc:
        return [e._fail(str(exc), {}, t0) for e in ests]
    depth, why = check_depth(depth_m, gray.shape)
    if why:
        return [e._fail(why, {}, t0) for e in ests]
    reasons = [e.frame_reason(gray.shape) for e in ests]
    if all(reasons):  # no estimator can use this frame: skip the SIFT pass
        return [e._fail(r, {}, t0) for e, r in zip(ests, reasons)]
    return _detect_shared(ests, gray, depth, t0)


def _detect_shared(ests, gray, depth, t0) -> list[PoseEstimate]:
    """Detection of several templates in one grey frame: one coarse SIFT pass shared by the
    estimators with ``coarse_scale`` (the first one's scale), then one full-resolution SIFT pass
    for those the coarse pass did not find."""
    out: list = [None] * len(ests)
    coarse = [i for i, e in enumerate(ests) if e.options.coarse_scale and not e.frame_reason(gray.shape)]
    if coarse:
        t = time.perf_counter()
        small = ests[coarse[0]].coarse_features(gray)
        tc = time.perf_counter() - t
        for i in coarse:
            timings: dict = {}
            r = ests[i]._coarse_attempt(gray, depth, timings, t0, frame=small, t_features=tc)
            out[i] = (r, timings)
    rest = [i for i in range(len(ests)) if out[i] is None or out[i][0] is None]
    if rest:
        t = time.perf_counter()
        frame = ests[rest[0]].detector.detect(gray)
        tf = time.perf_counter() - t
        for i in rest:
            timings = out[i][1] if out[i] is not None else {}
            timings["features"] = tf
            out[i] = (ests[i].estimate_from_features(frame, gray, depth, timings=timings, t0=t0), None)
    return [r for r, _ in out]


# -- small numerical helpers ------------------------------------------------------------------
def _refit(src, dst, H, thresh_px: float, n_iter: int = 2):
    """Least-squares (LM) homography on the points within ``thresh_px``; → (H, inlier mask)."""
    inl = np.ones(len(src), bool)
    for _ in range(n_iter):
        e = np.linalg.norm(apply_homography(H, src) - dst, axis=1)
        new = np.isfinite(e) & (e < thresh_px)
        if new.sum() < 8:
            break
        inl = new
        H2, _ = cv2.findHomography(src[inl], dst[inl], 0)
        if H2 is None or not np.isfinite(H2).all() or abs(H2[2, 2]) < 1e-12:
            break
        H = H2 / H2[2, 2]
    e = np.linalg.norm(apply_homography(H, src) - dst, axis=1)
    inl = np.isfinite(e) & (e < thresh_px)
    if inl.sum() < 4:
        inl = np.ones(len(src), bool)
    return H, inl


def _quad_area(c) -> float:
    x, y = c[:, 0], c[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _foreshortening(H, size_px) -> float:
    """Ratio of the largest to the smallest singular value of H's local affine at the template
    centre (≈ 1/cos(tilt) for a pure tilt)."""
    w, h = size_px
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    eps = 1.0
    p0 = apply_homography(H, c)
    J = np.column_stack([apply_homography(H, c + [eps, 0]) - p0, apply_homography(H, c + [0, eps]) - p0]) / eps
    s = np.linalg.svd(J, compute_uv=False)
    return float(s[0] / max(s[1], 1e-12))


def _ippe(obj, img, K, dist):
    """Both IPPE candidates, each LM-refined: list of (T (4, 4), rms reprojection px)."""
    obj = np.ascontiguousarray(obj, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(img, np.float64).reshape(-1, 1, 2)
    d = dist if dist.size else None
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, d, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return []
    out = []
    for rv, tv in zip(rvecs, tvecs):
        rv, tv = rv.copy(), tv.copy()
        try:
            rv, tv = cv2.solvePnPRefineLM(obj, img, K, d, rv, tv)
        except cv2.error:
            pass
        R, _ = cv2.Rodrigues(rv)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = tv.ravel()
        if T[2, 3] <= 0:
            continue
        out.append((T, _reproj_rms(T, obj.reshape(-1, 3), img.reshape(-1, 2), K, dist)))
    return out


def _reproj_rms(T, obj, img, K, dist) -> float:
    rv, _ = cv2.Rodrigues(T[:3, :3])
    proj, _ = cv2.projectPoints(np.asarray(obj, np.float64).reshape(-1, 3), rv, T[:3, 3], K, dist if dist.size else None)
    e = proj.reshape(-1, 2) - np.asarray(img, np.float64).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def _fuse(T, n, d, H, centre_tmpl_px, K, dist):
    """Depth-fused pose: z = plane normal toward the camera, x = PnP x axis orthogonalized
    against it, origin = ray through the projected template centre ∩ plane n·X = d."""
    c_px = apply_homography(H, centre_tmpl_px[None])[0]
    if not np.isfinite(c_px).all():
        return None
    ray = back_project(K, c_px, 1.0, dist)
    # z out of the face points toward the camera: z · ray < 0 at the object's centre
    z, dd = (n, d) if n @ ray < 0 else (-n, -d)
    x = T[:3, 0] - (T[:3, 0] @ z) * z
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        return None
    x /= nx
    y = np.cross(z, x)
    den = float(z @ ray)
    if abs(den) < 1e-9:
        return None
    p = ray * (dd / den)
    if p[2] <= 0:
        return None
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x, y, z])
    out[:3, 3] = p
    return out


def _refine_joint(T, obj, img, P_depth, K, dist, sigma_px: float, sigma_m: float, n_iter: int = 5):
    """Gauss-Newton over (rvec, tvec) of T minimizing
    Σ |π(T X_i) − x_i|² / σ_px² + Σ (n·(P_j − t))² / σ_m²  — inlier reprojection plus depth
    point-to-plane residuals (n = T's z axis). Analytic Jacobians (``cv2.projectPoints`` and
    ``cv2.Rodrigues``); returns T."""
    obj = np.ascontiguousarray(obj, np.float64).reshape(-1, 3)
    img = np.asarray(img, np.float64).reshape(-1, 2)
    P = np.asarray(P_depth, np.float64).reshape(-1, 3)
    d = dist if dist.size else None
    rv = cv2.Rodrigues(T[:3, :3])[0].ravel()
    tv = T[:3, 3].copy()

    def evaluate(rv, tv, jac: bool):
        R, dR = cv2.Rodrigues(rv)
        pr, J = cv2.projectPoints(obj, rv, tv, K, d)
        r_img = ((pr.reshape(-1, 2) - img) / sigma_px).ravel()
        n = R[:, 2]
        r_dep = ((P - tv) @ n) / sigma_m
        r = np.concatenate([r_img, r_dep])
        if not jac:
            return r, None
        Ji = J[:, :6] / sigma_px
        dn = dR[:, [2, 5, 8]].T  # (3 components of n) × (3 rvec)
        Jd = np.hstack([(P - tv) @ dn, np.broadcast_to(-n, (len(P), 3))]) / sigma_m
        return r, np.vstack([Ji, Jd])

    r, J = evaluate(rv, tv, True)
    cost = float(r @ r)
    for _ in range(n_iter):
        JtJ = J.T @ J
        try:
            step = -np.linalg.solve(JtJ + 1e-9 * np.trace(JtJ) * np.eye(6), J.T @ r)
        except np.linalg.LinAlgError:
            break
        rv_n, tv_n = rv + step[:3], tv + step[3:]
        rn, Jn = evaluate(rv_n, tv_n, True)
        cn = float(rn @ rn)
        if not np.isfinite(cn) or cn > cost:
            break
        done = cost - cn < 1e-8 * max(cost, 1.0)
        rv, tv, r, J, cost = rv_n, tv_n, rn, Jn, cn
        if done:
            break
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(rv)[0]
    out[:3, 3] = tv
    return out


def _confidence(n_inl, n_matches, err_px, thresh_px, depth_rms, ambiguity) -> float:
    """A pose's confidence in [0, 1], the product of: the inlier count's saturation
    1 − exp(−n/15) (0.63 at 15 inliers); the inlier share n/matches, full from 30 % and as its
    square root below; the reprojection error's Gaussian exp(−(err / 2·thresh)²) (0 when the error
    is not finite); the depth plane's RMS Gaussian exp(−(rms / 1 cm)²) when depth was used; 0.75
    when the IPPE ambiguity ratio exceeds 0.8 (the two tilts nearly as good)."""
    c = 1.0 - math.exp(-n_inl / 15.0)
    ratio = n_inl / max(n_matches, 1)
    c *= min(1.0, math.sqrt(ratio / 0.3))
    c *= math.exp(-((err_px / (2.0 * thresh_px)) ** 2)) if math.isfinite(err_px) else 0.0
    if depth_rms is not None and math.isfinite(depth_rms):
        c *= math.exp(-((depth_rms / 0.01) ** 2))
    if math.isfinite(ambiguity) and ambiguity > 0.8:
        c *= 0.75
    return float(min(1.0, max(0.0, c)))
