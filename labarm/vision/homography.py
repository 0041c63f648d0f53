"""Stage 2 of the paper's pipeline (§3.6, eq. v1–v2): robust homography between template and
image pixels, the projection of points through it, and the rejection of degenerate
homographies (the paper's "minimal set of geometric constraints", made explicit).
"""

from __future__ import annotations

import cv2
import numpy as np

from labarm._validate import as_float_array, check_int, check_number, check_trailing_shape
from labarm.errors import InputError

__all__ = ["HOMOGRAPHY_METHODS", "find_homography", "apply_homography", "quad_reason", "corner_error_px",
           "template_corners_px"]

# name → OpenCV robust estimator flag (USAC variants: Barath et al., OpenCV ≥ 4.5)
HOMOGRAPHY_METHODS: dict[str, int] = {
    "ransac": cv2.RANSAC,
    "lmeds": cv2.LMEDS,
    "rho": cv2.RHO,
    "usac_default": cv2.USAC_DEFAULT,
    "usac_fast": cv2.USAC_FAST,
    "usac_accurate": cv2.USAC_ACCURATE,
    "usac_prosac": cv2.USAC_PROSAC,
    "usac_magsac": cv2.USAC_MAGSAC,
}


def template_corners_px(width_px: int, height_px: int) -> np.ndarray:
    """The template image's outer corners (4, 2) in pixel coordinates, in the order
    top-left, top-right, bottom-right, bottom-left (pixel centres are integers, so the image
    border lies at −0.5 and W − 0.5)."""
    w = check_number("width_px", width_px, 0.0, lo_open=True, unit="px")
    h = check_number("height_px", height_px, 0.0, lo_open=True, unit="px")
    return np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])


def method_flag(method: str) -> int:
    if not isinstance(method, str):
        raise InputError(f"homography method: expected one of {sorted(HOMOGRAPHY_METHODS)}, got {type(method).__name__} {method!r}")
    try:
        return HOMOGRAPHY_METHODS[method]
    except KeyError:
        raise InputError(f"homography method: unknown {method!r}; expected one of {sorted(HOMOGRAPHY_METHODS)}") from None


def find_homography(src_px, dst_px, method: str = "usac_magsac", thresh_px: float = 3.0,
                    confidence: float = 0.999, max_iters: int = 5000):
    """Robust H (3, 3) with ``dst ~ H src`` from N ≥ 4 correspondences (N, 2).

    Returns ``(H, inlier_mask)``; ``H`` is None when the estimator finds no model. PROSAC
    assumes the correspondences are sorted best first.
    """
    src, dst = (_points(name, x) for name, x in (("src_px", src_px), ("dst_px", dst_px)))
    if src.shape != dst.shape:
        raise InputError(f"find_homography: src {src.shape} and dst {dst.shape} must have the same shape")
    if len(src) < 4:
        return None, np.zeros(len(src), bool)
    flag = method_flag(method)
    thresh_px = check_number("thresh_px", thresh_px, 0.0, lo_open=True, unit="px")
    confidence = check_number("confidence", confidence, 0.0, 1.0, lo_open=True, hi_open=True)
    max_iters = check_int("max_iters", max_iters, 1)
    try:
        H, mask = cv2.findHomography(src, dst, flag, float(thresh_px), maxIters=int(max_iters),
                                     confidence=float(confidence))
    except cv2.error:
        return None, np.zeros(len(src), bool)
    if H is None or not np.isfinite(H).all() or abs(H[2, 2]) < 1e-12:
        return None, np.zeros(len(src), bool)
    return H / H[2, 2], mask.ravel().astype(bool)


def _points(name: str, x) -> np.ndarray:
    a = as_float_array(name, x)
    if a.size % 2:
        raise InputError(f"{name}: expected (N, 2) pixel coordinates, got shape {a.shape}")
    return a.reshape(-1, 2)


def apply_homography(H, pts) -> np.ndarray:
    """Eq. v1–v2: (x', y') = (a/c, b/c) with (a, b, c) = H (x, y, 1); pts (..., 2) → (..., 2).
    Points mapped to c ≤ 0 (behind the camera / across the horizon) give NaN."""
    H = as_float_array("H", H)
    if H.shape != (3, 3):
        raise InputError(f"H: expected a (3, 3) homography, got shape {H.shape}")
    p = check_trailing_shape("pts", as_float_array("pts", pts), (2,))
    abc = p @ H[:, :2].T + H[:, 2]
    c = abc[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = abc[..., :2] / np.where(c > 1e-12, c, np.nan)
    return out


def _segments_intersect(p1, p2, p3, p4) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def quad_reason(corners_px, template_aspect: float = 1.0, *, min_area_px: float = 200.0,
                max_aspect_change: float = 6.0, min_angle_deg: float = 12.0,
                min_side_ratio: float = 0.08, image_size: tuple[int, int] | None = None,
                max_outside_frac: float = 0.9) -> str:
    """Why the projected template quad (4, 2) (TL, TR, BR, BL) is degenerate, or "" if it is fine.

    Rejected: non-finite corners (a corner behind the camera), self-intersecting or non-convex
    quads, a mirrored quad (the printed face seen from behind is impossible), area below
    ``min_area_px``, an interior angle below ``min_angle_deg`` (nearly collinear corners), the
    shortest side below ``min_side_ratio`` × the longest, a width/height ratio changed by more
    than ``max_aspect_change`` × relative to the template's, an angle above 180° − ``min_angle_deg``
    (three nearly collinear corners), and, with ``image_size`` (W, H),
    quads with more than ``max_outside_frac`` of their area outside the image.
    """
    c = as_float_array("corners_px", corners_px)
    if c.size != 8:
        raise InputError(f"corners_px: expected the 4 corners (4, 2) of a quad, got shape {c.shape}")
    c = c.reshape(4, 2)
    if not np.isfinite(c).all():
        return "degenerate homography: a template corner maps to infinity (behind the camera)"
    if _segments_intersect(c[0], c[1], c[2], c[3]) or _segments_intersect(c[1], c[2], c[3], c[0]):
        return "degenerate homography: the projected quad is self-intersecting"
    e = np.roll(c, -1, axis=0) - c
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if not (np.all(cross > 0) or np.all(cross < 0)):
        return "degenerate homography: the projected quad is not convex"
    if np.all(cross < 0):
        # TL→TR→BR→BL runs clockwise on screen (y down) when the face is seen from the front
        return "degenerate homography: the projected quad is mirrored (face seen from behind)"
    x, y = c[:, 0], c[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    if area < min_area_px:
        return f"degenerate homography: projected area {area:.0f} px² < {min_area_px:.0f} px²"
    sides = np.linalg.norm(e, axis=1)
    if sides.min() < min_side_ratio * sides.max():
        return f"degenerate homography: side ratio {sides.min() / sides.max():.3f} < {min_side_ratio}"
    prev = -np.roll(e, 1, axis=0)
    cosang = np.sum(e * prev, axis=1) / (sides * np.roll(sides, 1) + 1e-12)
    ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    if ang.min() < min_angle_deg:
        return f"degenerate homography: interior angle {ang.min():.1f}° < {min_angle_deg}° (extremely acute corner)"
    if ang.max() > 180.0 - min_angle_deg:
        return f"degenerate homography: interior angle {ang.max():.1f}° > {180 - min_angle_deg}° (nearly collinear corners)"
    width = 0.5 * (sides[0] + sides[2])
    height = 0.5 * (sides[1] + sides[3])
    change = (width / height) / template_aspect
    if change > max_aspect_change or change < 1.0 / max_aspect_change:
        return f"degenerate homography: aspect ratio changed {change:.2f}× (allowed 1/{max_aspect_change:g}…{max_aspect_change:g})"
    if image_size is not None:
        W, H = image_size
        poly = c.astype(np.float32)
        box = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [W - 0.5, H - 0.5], [-0.5, H - 0.5]], np.float32)
        inter, _ = cv2.intersectConvexConvex(poly, box)
        if inter < (1.0 - max_outside_frac) * area:
            return f"degenerate homography: {100 * (1 - inter / area):.0f}% of the quad lies outside the image"
    return ""


def _corners_through(H: np.ndarray, corners: np.ndarray):
    """Corners (4, 2) mapped by H compared projectively (any overall scale or sign of H), or None
    when the corners do not all lie on the same side of H's line at infinity (a corner maps to
    infinity or across the horizon) or H is not finite."""
    abc = corners @ H[:, :2].T + H[:, 2]
    if not np.isfinite(abc).all():
        return None
    w = abc[:, 2]
    eps = 1e-12 * float(np.abs(abc).max(initial=0.0))
    if not (np.all(w > eps) or np.all(w < -eps)):
        return None
    return abc[:, :2] / w[:, None]


def corner_error_px(H_est, H_true, width_px: int, height_px: int) -> float:
    """Mean distance (px) between the template's corners mapped by ``H_est`` and ``H_true``
    (the Oxford-benchmark homography error).

    Homographies are compared projectively: H and s·H give the same points for any s ≠ 0, so a
    reference stored with a negative scale (Oxford's leuven ``H1to5p`` has H[2, 2] < 0) is fine.
    ``inf`` when ``H_est`` is None, not finite, or maps a corner to infinity (its corners straddle
    the horizon). ``InputError`` when a matrix is not (3, 3), or ``H_true`` is not finite or maps a
    corner to infinity (the reference must be a valid view of the whole template)."""
    Ht = as_float_array("H_true", H_true)
    if Ht.shape != (3, 3):
        raise InputError(f"H_true: expected a (3, 3) homography, got shape {Ht.shape}")
    c = template_corners_px(width_px, height_px)
    pt = _corners_through(Ht, c)
    if pt is None:
        raise InputError("H_true: not finite, or maps a template corner to infinity (corners on both sides of its "
                         "horizon); expected the reference homography of a view of the whole template")
    if H_est is None:
        return float("inf")
    He = as_float_array("H_est", H_est)
    if He.shape != (3, 3):
        raise InputError(f"H_est: expected a (3, 3) homography or None, got shape {He.shape}")
    pe = _corners_through(He, c)
    if pe is None:
        return float("inf")
    d = np.linalg.norm(pe - pt, axis=1)
    return float(np.mean(d)) if np.isfinite(d).all() else float("inf")
