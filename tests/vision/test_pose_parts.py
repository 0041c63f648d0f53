"""The parts of labarm.vision.pose tested alone, each against values worked out by hand or by an
independent solver: the depth sampling (patch median, nearest valid pixel), the robust plane on a
designed residual set whose inlier mask follows from the docstring's rule, the depth-fused origin,
the joint image + depth refinement against scipy's least_squares on the same cost, the paper's
eq. v3–v5 on an analytic depth image, and detect_all's shared passes against one ``estimate`` per
template. The whole-pipeline figures are in test_pose.py; these pin what the pipeline's accuracy
tolerances cannot see."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from labarm.errors import InputError
from labarm.lie import make_transform, matrix_from_rpy, rotation_distance, so3_exp
from labarm.vision import Intrinsics, PlanarPoseEstimator, corner_error_px, detect_all, fit_plane
from labarm.vision import pose as P
from labarm.vision.pose import EstimatorOptions, PoseEstimate, check_depth, check_frame, make_options, to_base
from labarm.vision.synthetic import (
    SceneGenerator,
    SceneOptions,
    default_intrinsics,
    look_at_pose,
    object_homography,
    photo,
    procedural_texture,
)

SIZE = (0.18, 0.12)
K = default_intrinsics()


@pytest.fixture(scope="module")
def paper_est(template):
    return PlanarPoseEstimator(template, SIZE, K, name="cat", pose_method="paper", affine_tilts=(), coarse_scale=0.0)


# -- depth sampling -------------------------------------------------------------------------
def _rings(n: int, centre: tuple[int, int], values: dict[int, float], default: float) -> np.ndarray:
    """An n×n depth image whose value depends on the Chebyshev distance to ``centre`` (u, v)."""
    v, u = np.mgrid[0:n, 0:n]
    ring = np.maximum(np.abs(u - centre[0]), np.abs(v - centre[1]))
    out = np.full((n, n), default, np.float32)
    for k, z in values.items():
        out[ring == k] = z
    return out


def test_patch_depth_is_the_median_of_a_patch_of_side_patch():
    """Patch 7 → the 7×7 window: the centre and ring 3 (25 px) at 3 m, rings 1–2 (24 px) at 1 m →
    median 3 m; a 5×5 window would give 1 m (24 of 25 at 1 m), a 9×9 one 1 m (ring 4 at 1 m)."""
    d = _rings(21, (10, 10), {0: 3.0, 1: 1.0, 2: 1.0, 3: 3.0, 4: 1.0}, 1.0)
    assert P._patch_depth(d, (10, 10), 7, 0.1, 10.0) == 3.0
    assert P._patch_depth(d, (10.4, 9.6), 7, 0.1, 10.0) == 3.0  # rounded to the pixel (10, 10)
    assert P._patch_depth(d, (10, 10), 5, 0.1, 10.0) == 1.0
    assert P._patch_depth(d, (10, 10), 9, 0.1, 10.0) == 1.0
    # a skewed patch: the median, not the mean (24 px at 5 m, 25 at 1 m → 1 m; the mean is 2.96 m)
    e = _rings(21, (10, 10), {0: 1.0, 1: 5.0, 2: 5.0, 3: 1.0}, 1.0)
    assert P._patch_depth(e, (10, 10), 7, 0.1, 10.0) == 1.0
    # patch 1 or 2 still means a 3×3 window (r = max(1, patch // 2)): 1 centre at 3 m, 8 at 1 m
    assert P._patch_depth(d, (10, 10), 1, 0.1, 10.0) == 1.0
    assert P._patch_depth(_rings(21, (10, 10), {1: 3.0}, 1.0), (10, 10), 2, 0.1, 10.0) == 3.0


def test_patch_depth_takes_the_nearest_valid_pixel_when_fewer_than_half_are_valid():
    d = np.full((21, 21), np.nan, np.float32)
    d[10, 13] = 2.0  # 3 px right of the centre
    d[12, 11] = 1.5  # √5 px away: the nearest
    d[10, 7] = 4.0
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) == 1.5
    d[10, 10] = 0.05  # below the valid range: not a candidate
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) == 1.5
    d[10, 10] = 0.25  # the range's ends are excluded too (0.25 and 10 are exact in float32)
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) == 1.5
    d[10, 10] = 10.0
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) == 1.5
    d[10, 10] = 3.0
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) == 3.0
    assert math.isnan(P._patch_depth(np.zeros((21, 21), np.float32), (10, 10), 7, 0.25, 10.0))


def test_patch_depth_at_the_border_and_outside():
    """At the corner the 7×7 window is clipped to 4×4 (16 px): exactly half valid (8) is a median;
    7 valid is the nearest pixel. A centre beyond the image by more than the window is NaN."""
    d = np.full((12, 12), np.nan, np.float32)
    d[0:2, 0:4] = 2.0  # 8 valid, in rows 0–1
    d[0, 0] = 1.0
    assert P._patch_depth(d, (0, 0), 7, 0.1, 10.0) == 2.0  # median of seven 2's and a 1
    d[1, 3] = np.nan  # 7 valid: the nearest, (0, 0) itself
    assert P._patch_depth(d, (0, 0), 7, 0.1, 10.0) == 1.0
    full = np.ones((12, 12), np.float32)
    assert P._patch_depth(full, (-3, 5), 7, 0.1, 10.0) == 1.0  # the window's edge still overlaps
    assert math.isnan(P._patch_depth(full, (-4, 5), 7, 0.1, 10.0))
    assert math.isnan(P._patch_depth(full, (5, 15), 7, 0.1, 10.0))
    assert math.isnan(P._patch_depth(full, (15, 5), 7, 0.1, 10.0))
    assert math.isnan(P._patch_depth(full, (5, -4), 7, 0.1, 10.0))


def test_sample_depth_nearest_pixel_inside_and_in_range():
    d = np.arange(12, dtype=np.float32).reshape(3, 4) + 1.0  # depth[v, u] = 4 v + u + 1
    uv = np.array([[0.4, 0.4], [2.6, 1.2], [3.4, 2.4], [3.6, 0.0], [-0.6, 1.0], [1.0, 2.6], [0.0, 0.0]])
    z, valid, ij = P._sample_depth(d, uv, 1.0, 12.0)
    np.testing.assert_array_equal(ij, [[0, 0], [3, 1], [3, 2], [4, 0], [-1, 1], [1, 3], [0, 0]])
    np.testing.assert_array_equal(z[:3], [1.0, 8.0, 12.0])
    assert np.isnan(z[3:6]).all() and z[6] == 1.0
    # the range's ends are excluded: depth 1 (lo) and 12 (hi) are not valid
    np.testing.assert_array_equal(valid, [False, True, False, False, False, False, False])
    assert ij.dtype == np.float64


# -- the robust plane -------------------------------------------------------------------------
def _paired_plane_points(residuals_mm, rng):
    """Points on z = 0.5 m (n = (0, 0, 1), d = 0.5) at ± each residual, the two of a pair at the
    same (x, y): every symmetric subset has its least-squares plane exactly on z = 0.5."""
    xy = rng.uniform(-0.1, 0.1, (len(residuals_mm), 2))
    r = np.asarray(residuals_mm, float) * 1e-3
    top = np.column_stack([xy, 0.5 + r])
    bottom = np.column_stack([xy, 0.5 - r])
    return np.vstack([top, bottom]), np.concatenate([r, -r])


def test_fit_plane_inlier_rule_on_designed_residuals(rng):
    """|r| < max(3.5 σ̂, min_tol) with σ̂ = 1.4826 MAD: 80 points at ±1 mm make σ̂ = 1.4826 mm,
    so the bound is 5.189 mm — the pair at 5.0 mm is in, the pair at 5.4 mm and the outliers at
    30 mm are out (a 2.4826 or 4.5 factor, or a mean for the median, would take 5.4 in)."""
    P_, r = _paired_plane_points([1.0] * 40 + [5.0, 5.4, 30.0, 30.0], rng)
    n, d, keep, rms = fit_plane(P_)
    s = np.sign(n[2])
    np.testing.assert_allclose(s * n, [0, 0, 1], atol=1e-12)
    assert s * d == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_array_equal(keep, np.abs(r) < 5.189e-3)
    assert keep.sum() == 82
    assert rms == pytest.approx(math.sqrt((80 * 1.0 + 2 * 25.0) / 82) * 1e-3, rel=1e-9)
    # the floor: min_tol 6 mm takes the 5.4 mm pair in, not the outliers
    _, _, keep6, _ = fit_plane(P_, min_tol_m=0.006)
    np.testing.assert_array_equal(keep6, np.abs(r) < 6e-3)
    # a floor above everything keeps all
    assert fit_plane(P_, min_tol_m=0.05)[2].all()


def test_fit_plane_start_from_init_against_a_majority_occluder(rng):
    """240 of 400 points on an occluder 5 cm in front: from all points the fit settles between
    the two; from ``init`` (the face's plane, ``init_tol`` 1 cm) it keeps exactly the face."""
    face, _ = _paired_plane_points([0.5] * 80, rng)
    occ, _ = _paired_plane_points([0.5] * 120, rng)
    occ[:, 2] -= 0.05
    P_ = np.vstack([face, occ])
    n, d, keep, _ = fit_plane(P_)
    assert abs(abs(d) - 0.5) > 0.01 and keep[160:].any()
    n, d, keep, _ = fit_plane(P_, init=(np.array([0.0, 0.0, 1.0]), 0.5))
    assert np.sign(n[2]) * d == pytest.approx(0.5, abs=1e-12)
    assert keep[:160].all() and not keep[160:].any()
    # an init plane 2 cm off starts from no point within 1 cm → None; with init_tol 3 cm it does
    assert fit_plane(P_, init=(np.array([0.0, 0.0, 1.0]), 0.52)) is None
    got = fit_plane(P_, init=(np.array([0.0, 0.0, 1.0]), 0.52), init_tol_m=0.03)
    assert got is not None and np.sign(got[0][2]) * got[1] == pytest.approx(0.5, abs=1e-12)


def test_fit_plane_bad_and_degenerate_input():
    assert fit_plane(np.zeros((2, 3))) is None
    assert fit_plane(np.zeros((0, 3))) is None
    with pytest.raises(InputError, match=r"P: expected points of shape \(N, 3\), got \(4, 2\)"):
        fit_plane(np.zeros((4, 2)))
    with pytest.raises(InputError, match="n_iter"):
        fit_plane(np.eye(3), n_iter=0)
    with pytest.raises(InputError, match="P"):
        fit_plane(np.array([[0, 0, np.nan]] * 3))
    # three points: exactly their plane, rms 0
    n, d, keep, rms = fit_plane(np.array([[0.0, 0, 1], [1, 0, 1], [0, 1, 1]]), n_iter=1)
    assert abs(n[2]) == pytest.approx(1.0) and abs(d) == pytest.approx(1.0) and keep.all() and rms < 1e-15


# -- depth fusion -------------------------------------------------------------------------------
def _truth():
    return look_at_pose([0.04, -0.03, 0.6], math.radians(35), 0.8, 0.4)


def test_fuse_takes_the_plane_for_z_and_the_ray_through_the_centre_for_the_origin():
    """With the true plane and homography, the fused pose is the truth whatever the RGB pose's
    tilt (only its x axis, projected onto the plane, is used) and whichever sign the plane has."""
    T = _truth()
    H = object_homography(K.K, T, (360, 240), SIZE)
    est_centre = np.array([(360 - 1) / 2, (240 - 1) / 2])  # the template pixel of the object origin
    n, d = T[:3, 2], float(T[:3, 2] @ T[:3, 3])
    rgb = T.copy()
    rgb[:3, :3] = T[:3, :3] @ matrix_from_rpy([0.03, -0.02, 0.0])  # tilted RGB pose, same yaw to first order
    for nn, dd in ((n, d), (-n, -d)):
        out = P._fuse(rgb, nn, dd, H, est_centre, K.K, np.zeros(0))
        np.testing.assert_allclose(out[:3, 3], T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(out[:3, 2], T[:3, 2], atol=1e-12)
        x = rgb[:3, 0] - (rgb[:3, 0] @ n) * n
        np.testing.assert_allclose(out[:3, 0], x / np.linalg.norm(x), atol=1e-12)
        np.testing.assert_allclose(out[:3, :3].T @ out[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(out[:3, :3]) == pytest.approx(1.0) and np.array_equal(out[3], [0, 0, 0, 1])
    # the RGB x axis along the normal, a plane behind the camera, a plane along the ray: no pose
    bad = T.copy()
    bad[:3, 0] = n
    assert P._fuse(bad, n, d, H, est_centre, K.K, np.zeros(0)) is None
    ray = np.linalg.solve(K.K, np.r_[P.apply_homography(H, est_centre[None])[0], 1.0])
    assert P._fuse(rgb, n, -d if n @ ray < 0 else d, H, est_centre, K.K, np.zeros(0)) is None
    side = np.cross(ray, [1.0, 0, 0])
    side /= np.linalg.norm(side)
    assert P._fuse(rgb, side, 0.1, H, est_centre, K.K, np.zeros(0)) is None


def _joint_problem(rng, n_img=30, n_dep=60, dist=None):
    dist = np.zeros(0) if dist is None else dist
    T = _truth()
    obj = np.column_stack([rng.uniform(-0.09, 0.09, n_img), rng.uniform(-0.06, 0.06, n_img), np.zeros(n_img)])
    rv = cv2.Rodrigues(T[:3, :3])[0]
    img = cv2.projectPoints(obj, rv, T[:3, 3], K.K, dist if dist.size else None)[0].reshape(-1, 2)
    img = img + rng.normal(0, 0.3, img.shape)
    face = np.column_stack([rng.uniform(-0.08, 0.08, n_dep), rng.uniform(-0.05, 0.05, n_dep), np.zeros(n_dep)])
    Pd = face @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 0.001, (n_dep, 1)) * T[:3, 2]
    return T, obj, img, Pd


def _scipy_joint(T0, obj, img, Pd, dist, s_px, s_m):
    """The same cost, minimised by scipy (finite-difference Jacobian, trust region)."""
    def res(x):
        R = cv2.Rodrigues(x[:3])[0]
        pr = cv2.projectPoints(obj, x[:3], x[3:], K.K, dist if dist.size else None)[0].reshape(-1, 2)
        return np.concatenate([((pr - img) / s_px).ravel(), ((Pd - x[3:]) @ R[:, 2]) / s_m])

    x0 = np.r_[cv2.Rodrigues(T0[:3, :3])[0].ravel(), T0[:3, 3]]
    x = least_squares(res, x0, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    return make_transform(cv2.Rodrigues(x[:3])[0], x[3:])


@pytest.mark.parametrize("sigmas, dist", [((0.3, 0.001), np.zeros(0)), ((0.3, 0.00005), np.zeros(0)),
                                          ((5.0, 0.001), np.array([0.1, -0.05, 0.001, 0.002, 0.0]))])
def test_refine_joint_reaches_the_least_squares_optimum(rng, sigmas, dist):
    """From a start 2 mm / 0.6° off, ``_refine_joint`` lands on scipy's optimum of the same
    weighted cost (image residuals / σ_px, point-to-plane / σ_m) to 2 µm / 0.001°; the weights
    matter (the three σ pairs give optima mm apart), and distortion is honoured."""
    s_px, s_m = sigmas
    T, obj, img, Pd = _joint_problem(rng, dist=dist)
    T0 = T.copy()
    T0[:3, :3] = T[:3, :3] @ matrix_from_rpy([0.008, -0.006, 0.004])
    T0[:3, 3] += [0.0015, -0.001, 0.001]
    got = P._refine_joint(T0, obj, img, Pd, K.K, dist, s_px, s_m)
    ref = _scipy_joint(T0, obj, img, Pd, dist, s_px, s_m)
    assert np.linalg.norm(got[:3, 3] - ref[:3, 3]) < 2e-6
    assert math.degrees(rotation_distance(got[:3, :3], ref[:3, :3])) < 1e-3
    np.testing.assert_array_equal(got[3], [0, 0, 0, 1])
    # and it moved: the start was 2 mm off, the optimum is within 1 mm of the truth
    assert np.linalg.norm(got[:3, 3] - T[:3, 3]) < 1e-3 < np.linalg.norm(T0[:3, 3] - T[:3, 3])


def test_refine_joint_weights_decide_between_image_and_depth(rng):
    """A depth plane 5 mm behind the image's: a tight σ_m puts the pose on the depth plane, a
    tight σ_px keeps the image's distance."""
    T, obj, img, Pd = _joint_problem(rng)
    img = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K.K, None)[0].reshape(-1, 2)
    Pd_far = Pd + 0.005 * T[:3, 2] * -1.0  # 5 mm farther from the camera (z points to it)
    deep = P._refine_joint(T, obj, img, Pd_far, K.K, np.zeros(0), 10.0, 0.0001, n_iter=20)
    plane_off = float(np.mean((Pd_far - deep[:3, 3]) @ deep[:3, 2]))
    assert abs(plane_off) < 0.0007, plane_off
    sharp = P._refine_joint(T, obj, img, Pd_far, K.K, np.zeros(0), 0.01, 0.05, n_iter=20)
    assert np.linalg.norm(sharp[:3, 3] - T[:3, 3]) < 2e-4


# -- the paper's eq. v3–v5 on an analytic depth image -------------------------------------------
def _plane_depth(T, H, size_px, bg_m=1.5, holes=()):
    """Depth (480, 640) of the face plane where the face is (through H⁻¹), ``bg_m`` elsewhere;
    ``holes``: pixels (u, v) around which a 9×9 block is NaN."""
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    n, d = T[:3, 2], float(T[:3, 2] @ T[:3, 3])
    z = d / (rays @ n)
    t = P.apply_homography(np.linalg.inv(H), np.stack([u.ravel(), v.ravel()], -1)).reshape(480, 640, 2)
    w, h = size_px
    on = (t[..., 0] >= -0.5) & (t[..., 0] <= w - 0.5) & (t[..., 1] >= -0.5) & (t[..., 1] <= h - 0.5)
    depth = np.where(on, z, bg_m).astype(np.float32)
    for hu, hv in holes:
        iu, iv = int(round(hu)), int(round(hv))
        depth[iv - 4:iv + 5, iu - 4:iu + 5] = np.nan
    return depth


def _ref_px(est, H):
    w, h = est.template_size_px
    a = 1.0 - est.options.reference_inset
    ref = np.array([[0.5, 0.5], [0.5 + 0.5 * a, 0.5], [0.5, 0.5 - 0.5 * a]]) * [w, h] - 0.5
    return P.apply_homography(H, ref)


def test_paper_pose_on_a_fronto_parallel_face_is_exact(paper_est):
    """Constant depth (a face square to the optical axis, turned 0.7 rad in plane, background
    1.5 m away): the reference points' patches read the face exactly, and eq. v3–v5 give the true
    pose to 1e-9. A wrong reference point (outside the face at inset ½, or a swapped axis) reads
    the background or turns the frame."""
    T = make_transform(matrix_from_rpy([0.0, 0.0, 0.7]), [0.03, -0.02, 0.55])
    H = object_homography(K.K, T, (360, 240), SIZE)
    depth = _plane_depth(T, H, (360, 240))
    src = np.array([[40.0, 30.0], [300.0, 50.0], [180.0, 200.0], [90.0, 180.0], [320.0, 220.0]])
    Tp, why = paper_est._paper_pose(H, src, P.apply_homography(H, src), depth)
    assert why == ""
    np.testing.assert_allclose(Tp, T, rtol=0, atol=5e-8)  # the float32 depth image: 0.55 m is stored 1.2e-8 m off


def test_paper_pose_falls_back_to_the_inliers_plane_at_holes(paper_est):
    """Holes at all three reference points: the plane through the inliers' depth, intersected with
    the reference rays, gives the pose; exact on a fronto-parallel face, within the depth rounding
    (0.5 px of slope) on a 30° tilt."""
    # (exact up to the float32 depth image: 0.6 m is stored 2.4e-8 m off)
    for T, tol_m, tol_deg in ((make_transform(matrix_from_rpy([0.0, 0.0, -0.4]), [0.0, 0.01, 0.6]), 1e-7, 1e-5),
                              (look_at_pose([0.02, 0.0, 0.55], math.radians(30), 0.5, 0.2), 1e-3, 1.0)):
        H = object_homography(K.K, T, (360, 240), SIZE)
        depth = _plane_depth(T, H, (360, 240), holes=_ref_px(paper_est, H))
        src = np.stack(np.meshgrid(np.linspace(20, 340, 6), np.linspace(15, 225, 5)), -1).reshape(-1, 2)
        src = src[np.min(np.linalg.norm(P.apply_homography(H, src)[:, None] - _ref_px(paper_est, H)[None], axis=2), 1) > 8]
        assert all(math.isnan(P._patch_depth(depth, p, 7, 0.1, 10.0)) for p in _ref_px(paper_est, H))
        Tp, why = paper_est._paper_pose(H, src, P.apply_homography(H, src), depth)
        assert why == "", why
        assert np.linalg.norm(Tp[:3, 3] - T[:3, 3]) < tol_m
        assert math.degrees(rotation_distance(Tp[:3, :3], T[:3, :3])) < tol_deg


def _square_on_face():
    """A face square to the optical axis at 0.55 m, its homography and four correspondences."""
    T = make_transform(np.eye(3), [0.0, 0.0, 0.55])
    H = object_homography(K.K, T, (360, 240), SIZE)
    src = np.array([[40.0, 30.0], [300.0, 50.0], [180.0, 200.0], [90.0, 180.0]])
    return T, H, src, P.apply_homography(H, src)


def test_paper_pose_reasons(paper_est):
    T, H, src, dst = _square_on_face()
    empty = np.full((480, 640), np.nan, np.float32)
    assert paper_est._paper_pose(H, src, dst, empty) == (
        None, "too few valid depth values (0) at the reference points and inliers")
    # holes at the reference points and only two valid inliers
    depth = _plane_depth(T, H, (360, 240), holes=_ref_px(paper_est, H))
    depth2 = np.full_like(depth, np.nan)
    for u, v in np.rint(dst[:2]).astype(int):
        depth2[v, u] = depth[v, u]
    assert paper_est._paper_pose(H, src, dst, depth2)[1] == (
        "too few valid depth values (2) at the reference points and inliers")
    # inliers only at the face's left edge, on a steep plane (0.5 m at template x 20, 0.15 m at x 60):
    # extrapolated to the reference points it lies nearer than the valid range's 0.1 m
    edge = np.array([[20.0, 30.0], [20.0, 200.0], [60.0, 30.0], [60.0, 200.0]])
    edge_px = P.apply_homography(H, edge)
    wall = np.full_like(depth, np.nan)
    ij = np.rint(edge_px).astype(int)
    wall[ij[:, 1], ij[:, 0]] = [0.5, 0.5, 0.15, 0.15]
    assert paper_est._paper_pose(H, edge, edge_px, wall) == (None, "depth plane fallback failed at the reference points")
    r = paper_est.estimate(np.zeros((480, 640, 3), np.uint8), None)
    assert not r.found
    # the estimator's own message when there is no depth image at all
    res = paper_est._pose(src, dst, H, P.apply_homography(H, paper_est.corners_template_px), None, 4, "detect")
    assert not res.found and res.reason == "pose_method='paper' needs a depth image"


# -- detect_all: shared passes equal one estimate() per template ----------------------------------
@pytest.fixture(scope="module")
def three(template):
    label = procedural_texture(np.random.default_rng(3), 300, 300)
    cat = PlanarPoseEstimator(template, SIZE, K, name="cat")  # coarse-to-fine (default)
    lab = PlanarPoseEstimator(label, (0.12, 0.12), K, name="label", coarse_scale=0.0)  # full path only
    never = PlanarPoseEstimator(template, SIZE, K, name="never", coarse_min_inliers=100_000)  # coarse always fails
    gen = SceneGenerator({"cat": (template, SIZE), "label": (label, (0.12, 0.12))}, np.random.default_rng(17),
                         backgrounds=[photo("coffee")], options=SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 0)))
    T_cat = look_at_pose([-0.08, 0.0, 0.6], math.radians(20), 0.0, 0.2)
    T_lab = look_at_pose([0.1, 0.02, 0.65], math.radians(25), 1.0, 2.0)
    bg = gen._background()
    f = gen.frame("cat", T_cam_obj=T_cat, present=True, static=(bg[0], bg[1], [(label, (0.12, 0.12), T_lab)]))
    return cat, lab, never, f


def test_detect_all_equals_one_estimate_per_template(three):
    """One coarse pass and one full pass shared: every estimate equals that template's own
    ``estimate`` (pose, homography, inliers, reason), the coarse one came from the coarse pass,
    the others from the full pass with its feature time recorded."""
    cat, lab, never, f = three
    got = detect_all([cat, lab, never], f.rgb, f.depth_m)
    assert [r.name for r in got] == ["cat", "label", "never"]
    for est, r in zip((cat, lab, never), got):
        own = est.estimate(f.rgb, f.depth_m)
        assert r.found and own.found, (r.reason, own.reason)
        assert np.array_equal(r.T_cam_obj, own.T_cam_obj) and np.array_equal(r.H, own.H)
        assert np.array_equal(r.inlier_image_px, own.inlier_image_px) and r.n_matches == own.n_matches
        assert r.timings_s["features"] > 0 and r.timings_s["total"] >= r.timings_s["features"]
    c, lb, nv = (r.timings_s for r in got)
    assert "refine" in c and "coarse" not in c  # found on the coarse pass
    assert "refine" not in lb and "coarse" not in lb  # coarse_scale 0: the full pass only
    assert "coarse" in nv and "refine" not in nv  # its coarse attempt failed, then the full pass
    assert lb["features"] == nv["features"]  # the one full-resolution pass, timed once
    assert c["features"] != lb["features"]


def test_detect_all_bad_frames_and_unusable_estimators(three, template):
    cat, lab, never, f = three
    assert detect_all([], f.rgb, f.depth_m) == []
    r = detect_all([cat, lab], "no image", None)
    assert [x.found for x in r] == [False, False] and all(x.reason.startswith("rgb:") for x in r)
    r = detect_all([cat, lab], f.rgb, f.depth_m[:100])
    assert [x.found for x in r] == [False, False] and all("differs from the RGB image's" in x.reason for x in r)
    # an estimator for another image size fails with its reason; the others are unaffected
    small = PlanarPoseEstimator(template, SIZE, Intrinsics(300, 300, 159.5, 119.5, 320, 240), name="small")
    r_small, r_cat = detect_all([small, cat], f.rgb, f.depth_m)
    assert not r_small.found and r_small.reason == small.frame_reason((480, 640)) != ""
    assert r_cat.found and np.array_equal(r_cat.T_cam_obj, cat.estimate(f.rgb, f.depth_m).T_cam_obj)
    # none can use the frame: no SIFT pass at all, every reason given
    only = detect_all([small], f.rgb, f.depth_m)
    assert not only[0].found and only[0].reason == r_small.reason and set(only[0].timings_s) == {"total"}


# -- options, results, frame checks: every message in full, every limit at its boundary -----------
@pytest.mark.parametrize("bad, message", [
    (dict(homography_method="lmeds2"), "homography_method: unknown 'lmeds2'; expected one of "),
    (dict(rectify="sometimes"), "rectify: expected 'auto', 'always' or 'never', got 'sometimes'"),
    (dict(pose_method="magic"), "pose_method: expected 'fused', 'pnp' or 'paper', got 'magic'"),
    (dict(reference_inset=1.0), "reference_inset: expected a value in [0, 1), got 1.0"),
    (dict(reference_inset=-0.01), "reference_inset: expected a value in [0, 1), got -0.01"),
    (dict(depth_range_m=(0.5, 0.5)), "depth_range_m: expected (min, max) with 0 ≤ min < max, got (0.5, 0.5)"),
    (dict(depth_range_m=(-0.1, 2.0)), "depth_range_m: expected (min, max) with 0 ≤ min < max, got (-0.1, 2.0)"),
    (dict(min_inliers=3), "min_inliers, min_matches: a homography needs at least 4 correspondences"),
    (dict(min_matches=3), "min_inliers, min_matches: a homography needs at least 4 correspondences"),
    (dict(template_scales=(0.5, 1.0)), "template_scales: expected scales in [0.05, 1), got (0.5, 1.0)"),
    (dict(template_scales=(0.04,)), "template_scales: expected scales in [0.05, 1), got (0.04,)"),
    (dict(coarse_scale=0.19), "coarse_scale: expected 0 (off) or a scale in [0.2, 1), got 0.19"),
    (dict(coarse_scale=1.0), "coarse_scale: expected 0 (off) or a scale in [0.2, 1), got 1.0"),
    (dict(affine_scale=0.09), "affine_scale: expected a scale in [0.1, 1], got 0.09"),
    (dict(affine_scale=1.01), "affine_scale: expected a scale in [0.1, 1], got 1.01"),
    (dict(coarse_min_inliers=3), "coarse_min_inliers ≥ 4, refine_points ≥ 8 and refine_iters ≥ 1 are needed"),
    (dict(refine_points=7), "coarse_min_inliers ≥ 4, refine_points ≥ 8 and refine_iters ≥ 1 are needed"),
    (dict(refine_iters=0), "coarse_min_inliers ≥ 4, refine_points ≥ 8 and refine_iters ≥ 1 are needed"),
])
def test_estimator_options_messages(bad, message):
    with pytest.raises(InputError) as exc:
        EstimatorOptions(**bad)
    assert str(exc.value).startswith(message), str(exc.value)


def test_estimator_options_limits_themselves_are_accepted():
    o = EstimatorOptions(reference_inset=0.0, depth_range_m=(0.0, 0.01), min_inliers=4, min_matches=4,
                         template_scales=[0.05, 0.99], coarse_scale=0.2, affine_scale=0.1, affine_tilts=[2, 3],
                         coarse_min_inliers=4, refine_points=8, refine_iters=1, rectify="always", pose_method="paper",
                         homography_method="ransac")
    assert o.affine_tilts == (2.0, 3.0) and all(type(t) is float for t in o.affine_tilts + o.template_scales)
    assert o.template_scales == (0.05, 0.99)
    assert EstimatorOptions(coarse_scale=0.0, affine_scale=1.0, rectify="never", pose_method="pnp").coarse_scale == 0.0
    assert EstimatorOptions(coarse_scale=0.999).coarse_scale == 0.999


def test_make_options_names_unknown_and_wrongly_typed_values():
    with pytest.raises(InputError) as exc:
        make_options(EstimatorOptions, {"zeta": 1, "alpha": 2, "ratio": 0.7})
    assert str(exc.value).startswith("options: unknown 'alpha', 'zeta'; known: ratio, homography_method, ransac_thresh_px,")
    with pytest.raises(InputError) as exc:
        make_options(EstimatorOptions, {"coarse_scale": "half"})
    assert str(exc.value).startswith("options: a value of the wrong type (") and "given {'coarse_scale': 'half'}" in str(exc.value)
    with pytest.raises(InputError, match=r"^coarse_scale: expected 0"):  # an InputError passes through unchanged
        make_options(EstimatorOptions, {"coarse_scale": 5.0})
    assert make_options(EstimatorOptions, {"ratio": 0.7}).ratio == 0.7


def test_pose_estimate_as_dict_status_and_ok():
    T = make_transform(np.eye(3), [0.1, 0.2, 0.3])
    r = PoseEstimate(True, T, np.zeros((4, 2)), 12, 0.4, 0.9, "", {"total": 0.01}, "cat", np.eye(3), 20,
                     float("nan"), True, 0.001, "track", 1.5, None, None, np.ones((12, 2)), np.ones((12, 2)))
    d = r.as_dict()
    assert d["status"] == "succeeded" and r.ok is True and r.status.value == "succeeded"
    assert set(d) == {"status"} | {f for f in PoseEstimate.__dataclass_fields__} - {"inlier_template_px", "inlier_image_px"}
    assert d["T_cam_obj"] == T.tolist() and d["H"] == np.eye(3).tolist() and d["corners_px"] == [[0.0, 0.0]] * 4
    assert d["ambiguity"] is None and d["reprojection_error_px"] == 0.4 and d["t_s"] == 1.5 and d["depth_rms_m"] == 0.001
    assert d["inliers"] == 12 and d["n_matches"] == 20 and d["mode"] == "track" and d["timings_s"] == {"total": 0.01}
    assert d["T_base_obj"] is None and d["name"] == "cat" and d["found"] is True
    f = PoseEstimate(0, reason="no")
    assert f.ok is False and f.status.value == "failed" and f.as_dict()["status"] == "failed"
    assert f.as_dict()["reprojection_error_px"] is None and f.as_dict()["T_cam_obj"] is None
    assert f.as_dict()["confidence"] == 0.0


def test_to_base_leaves_a_miss_alone_and_checks_the_extrinsic():
    T_bc = make_transform(matrix_from_rpy([0.1, -0.2, 0.3]), [0.5, 0.0, 1.0])
    miss = PoseEstimate(False, reason="not here")
    with pytest.raises(InputError, match="^T_base_cam: not a rigid transform"):  # checked even for a miss
        to_base(miss, np.ones((4, 4)))
    assert to_base(miss, T_bc) is miss
    odd = PoseEstimate(True, None)
    assert to_base(odd, T_bc) is odd
    hit = PoseEstimate(True, make_transform(np.eye(3), [0.0, 0.0, 0.5]))
    np.testing.assert_allclose(to_base(hit, T_bc).T_base_obj, T_bc @ hit.T_cam_obj, atol=1e-15)


def test_check_depth_messages_and_conversions():
    shape = (4, 5)
    assert check_depth(None, shape) == (None, "")
    assert check_depth([[1.0]], shape) == (None, "depth_m: expected a numpy array, got list")
    assert check_depth(np.zeros((4, 5, 2)), shape) == (None, "depth_m: expected shape (H, W), got (4, 5, 2)")
    assert check_depth(np.zeros(20), shape) == (None, "depth_m: expected shape (H, W), got (20,)")
    assert check_depth(np.zeros((5, 4)), shape) == (
        None, "depth_m: shape (5, 4) differs from the RGB image's (4, 5); expected aligned frames")
    assert check_depth(np.zeros((4, 5), np.uint16), shape) == (
        None, "depth_m: expected float metres (float32), got dtype uint16 (convert with the depth scale)")
    d, why = check_depth(np.full((4, 5, 1), 0.5), shape)  # (H, W, 1) float64 → (H, W) float32
    assert why == "" and d.shape == shape and d.dtype == np.float32 and (d == 0.5).all()


def test_check_frame_order_of_checks():
    K640 = Intrinsics(600, 600, 319.5, 239.5, 640, 480)
    rgb = np.zeros((480, 640, 3), np.uint8)
    assert check_frame("x", None, K640.frame_reason)[:2] == (None, None)
    gray, depth, why = check_frame(rgb[:240, :320], np.zeros((240, 320), np.float32), K640.frame_reason)
    assert gray.shape == (240, 320) and depth is None and why == K640.frame_reason((240, 320)) != ""
    gray, depth, why = check_frame(rgb, np.zeros((480, 640), np.uint16), K640.frame_reason)
    assert gray.shape == (480, 640) and depth is None and why.startswith("depth_m: expected float metres")
    gray, depth, why = check_frame(rgb, np.zeros((480, 640), np.float32))  # no size check
    assert why == "" and depth.shape == (480, 640)
    assert check_frame(rgb[:240, :320], None)[2] == ""


def test_frame_reason_of_a_bare_matrix_is_the_principal_point_margin(template):
    """5 % of 640 is 32 px: cx ∈ [31.5, 607.5] on a 640-wide frame, cy ∈ [23.5, 455.5] on 480."""
    for cx, cy, ok in ((31.5, 240.0, True), (31.4, 240.0, False), (607.5, 240.0, True), (607.6, 240.0, False),
                       (320.0, 23.5, True), (320.0, 23.4, False), (320.0, 455.5, True), (320.0, 455.6, False)):
        e = PlanarPoseEstimator(template, SIZE, np.array([[600.0, 0, cx], [0, 600.0, cy], [0, 0, 1]]), affine_tilts=())
        why = e.frame_reason((480, 640))
        assert (why == "") == ok, (cx, cy, why)
        if not ok:
            assert why == (f"rgb: frame is 640×480 px but the camera matrix's principal point ({cx:g}, {cy:g}) is not inside "
                           "it (5 % margin); the matrix is for another image size (pass Intrinsics with width and height)")


def test_estimator_construction_checks_and_derived_state(template):
    big = cv2.resize(template, (800, 533), interpolation=cv2.INTER_AREA)
    e = PlanarPoseEstimator(big, SIZE, K, affine_tilts=(), name=7)
    assert e.template_size_px == (640, 426) and e.name == "7" and e.matcher.k == 2 and e._base_matcher is None
    assert e.intrinsics is K and e.size_m == (0.18, 0.12) and all(type(s) is float for s in e.size_m)
    np.testing.assert_allclose(e.corners_obj, [[-0.09, 0.06, 0], [0.09, 0.06, 0], [0.09, -0.06, 0], [-0.09, -0.06, 0]], atol=1e-15)
    a = PlanarPoseEstimator(template, SIZE, K, affine_tilts=(2.0,), knn_k=5)
    assert a.matcher.k == 5 and a._base_matcher is not None and a._base_matcher.k == 2
    s = PlanarPoseEstimator(template, SIZE, K, affine_tilts=(), template_scales=(0.5,), knn_k=6)
    assert s.matcher.k == 6 and len(s.features) > len(s.base_features)
    with pytest.raises(InputError, match=r"^size_m: expected \(width_m, height_m\), got 0.1$"):
        PlanarPoseEstimator(template, 0.1, K)
    with pytest.raises(InputError, match=r"^size_m: expected positive finite \(width_m, height_m\), got \(0.1, inf\)$"):
        PlanarPoseEstimator(template, (0.1, float("inf")), K)
    with pytest.raises(InputError, match=r"^size_m: expected positive finite"):
        PlanarPoseEstimator(template, (0.0, 0.1), K)
    with pytest.raises(InputError, match="T_base_cam"):
        PlanarPoseEstimator(template, SIZE, K, T_base_cam=np.ones((4, 4)))
    with pytest.raises(InputError, match=r"^template_rgb: the template is \(nearly\) uniform; a textured template is needed$"):
        PlanarPoseEstimator(np.full((100, 100), 50, np.uint8) + (np.arange(100) % 2).astype(np.uint8)[None], SIZE, K)
    with pytest.raises(InputError, match=r"^template_rgb: only \d+ SIFT features on the template \(need ≥ 100000\); "):
        PlanarPoseEstimator(template, SIZE, K, min_template_features=100_000, affine_tilts=())
    T_bc = make_transform(np.eye(3), [0.0, 0.0, 1.0])
    assert np.array_equal(PlanarPoseEstimator(template, SIZE, K, T_base_cam=T_bc, affine_tilts=()).T_base_cam, T_bc)


# -- the coarse-to-fine refinement alone (KLT of the template's corners at full resolution) ----------
@pytest.fixture(scope="module")
def klt_est(template):
    return PlanarPoseEstimator(template, SIZE, K, name="cat")


def _warped(template, T, bg=None):
    H = object_homography(K.K, T, (360, 240), SIZE)
    bg = cv2.resize(photo("hubble_deep_field"), (640, 480)) if bg is None else bg
    img = cv2.warpPerspective(template, H, (640, 480))
    mask = cv2.warpPerspective(np.ones(template.shape[:2], np.uint8), H, (640, 480)) > 0
    img = np.where(mask[..., None], img, bg).astype(np.uint8)
    return H, cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _rough(H, rng, sigma_px=1.0):
    """H with its four corners moved by N(0, sigma_px) px: a coarse pass's homography."""
    c = np.array([[-0.5, -0.5], [359.5, -0.5], [359.5, 239.5], [-0.5, 239.5]])
    cc = P.apply_homography(H, c) + rng.normal(0, sigma_px, (4, 2))
    return cv2.getPerspectiveTransform(c.astype(np.float32), cc.astype(np.float32)).astype(np.float64)


@pytest.mark.parametrize("z, tilt_deg, level, rectified", [
    (0.3, 0, 0, False), (0.45, 30, 0, False), (0.55, 45, 1, False), (0.8, 20, 1, False),
    (0.2, 55, 0, True), (0.35, 65, 0, True), (0.55, 62, 1, True), (0.9, 60, 2, True)])
def test_klt_once_refines_a_rough_homography(klt_est, template, z, tilt_deg, level, rectified):
    """Noise-free views at pyramid levels 0–2, plain and (foreshortening > 1.6) rectified: from a
    homography ~1 px off at the corners, one KLT round lands within 0.3 px (measured 0.03–0.21 px)
    with ≥ 280 of the 300 template corners tracked and kept (measured ≥ 289)."""
    from labarm.vision.pose import _foreshortening

    rng = np.random.default_rng(int(z * 100) + tilt_deg)
    T = look_at_pose([0.0, 0.0, z], math.radians(tilt_deg), math.radians(20), math.radians(10))
    H, gray = _warped(template, T)
    scale = math.sqrt(P._quad_area(P.apply_homography(H, klt_est.corners_template_px)) / (360 * 240))
    assert int(max(0, math.floor(math.log2(1 / scale)))) == level
    assert (_foreshortening(H, (360, 240)) > klt_est.options.rectify_min_tilt) == rectified
    H0 = _rough(H, rng)
    assert corner_error_px(H0, H, 360, 240) > 0.5
    got = klt_est._klt_once(H0, gray)
    assert got is not None
    H2, src, dst, n = got
    assert corner_error_px(H2, H, 360, 240) < 0.3
    assert n >= 280 and len(src) == len(dst) >= 280 and len(src) <= n
    # the correspondences are template corners and their true images: each within the refit's
    # 1 px, RMS below 0.25 px (measured 0.06–0.16)
    e = np.linalg.norm(dst - P.apply_homography(H, src), axis=1)
    assert e.max() < 1.0 and math.sqrt(np.mean(e ** 2)) < 0.25, (e.max(), math.sqrt(np.mean(e ** 2)))
    _, corners = klt_est._refine_points()
    assert all(any(np.array_equal(s, c) for c in corners[:400]) for s in src[:20])


def test_refine_points_are_good_corners_inside_a_margin(klt_est):
    """The template pyramid halves down to ≥ 64 px (at most 6 levels) and the KLT points are
    Shi–Tomasi corners ≥ 3 % of the shorter side from the border, ≥ max(4, side/40) px apart."""
    pyr, pts = klt_est._refine_points()
    assert [p.shape for p in pyr] == [(240, 360), (120, 180), (60, 90)]
    assert pts.dtype == np.float64 and pts.shape == (300, 2)  # refine_points
    m = round(0.03 * 240)
    assert pts[:, 0].min() >= m and pts[:, 1].min() >= m and pts[:, 0].max() < 360 - m and pts[:, 1].max() < 240 - m
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 1e9
    assert d.min() >= 6.0 - 1e-9  # 240 / 40
    assert klt_est._refine_points() is klt_est._refine_points()  # built once
    few = PlanarPoseEstimator(klt_est.template_gray, SIZE, K, refine_points=8, affine_tilts=())
    assert few._refine_points()[1].shape == (8, 2)
    # a level of exactly 64 px is halved once more (the six-level cap needs a template over 640 px: template_max_side_px)
    wide = PlanarPoseEstimator(cv2.resize(photo("chelsea"), (256, 128), interpolation=cv2.INTER_AREA), SIZE, K, affine_tilts=())
    assert [p.shape for p in wide._refine_points()[0]] == [(128, 256), (64, 128), (32, 64)]
    big = PlanarPoseEstimator(cv2.resize(photo("chelsea"), (640, 640), interpolation=cv2.INTER_AREA), SIZE, K, affine_tilts=())
    assert [p.shape[0] for p in big._refine_points()[0]] == [640, 320, 160, 80, 40]


def test_klt_gates_return_none(klt_est, template):
    rng = np.random.default_rng(5)
    T = look_at_pose([0.0, 0.0, 0.5], math.radians(30), 0.3, 0.2)
    H, gray = _warped(template, T)
    # a homography that puts the template off the frame, or collapses it to a few pixels
    off = np.array([[1.0, 0, 5000.0], [0, 1.0, 0], [0, 0, 1.0]]) @ H
    assert klt_est._klt_once(off, gray) is None
    assert klt_est._klt_once(np.diag([0.01, 0.01, 1.0]), gray) is None
    assert klt_est._klt_once(np.full((3, 3), np.nan), gray) is None
    # a frame without the object: the corners do not track consistently
    blank = cv2.cvtColor(cv2.resize(photo("coffee"), (640, 480)), cv2.COLOR_RGB2GRAY)
    assert klt_est._klt_once(_rough(H, rng), blank) is None
    # refine_iters rounds: the second starts from the first's H and is at least as good
    two = PlanarPoseEstimator(template, SIZE, K, refine_iters=2)
    H0 = _rough(H, rng, 1.5)
    one_round = klt_est._klt_refine(H0, gray)
    two_rounds = two._klt_refine(H0, gray)
    assert corner_error_px(two_rounds[0], H, 360, 240) < 0.2 and corner_error_px(one_round[0], H, 360, 240) < 0.2
    assert klt_est._klt_refine(off, gray) is None


# -- second pass, after the mutation run's first 1000 (22 Dec) ----------------------------------------
def test_paper_pose_undistorts_the_reference_rays(template):
    """With lens distortion (k1 = −0.25) and a face square to the optical axis at 0.55 m (the
    depth is 0.55 everywhere whatever the distortion), the origin is the undistorted ray of the
    centre pixel at that depth, both from the patches and from the inliers' plane at holes; a
    distortion-free ray lies millimetres away."""
    from labarm.vision.camera import back_project

    Kd = Intrinsics(615.0, 615.0, 319.5, 239.5, 640, 480, (-0.25, 0.08, 0.0, 0.0, 0.0))
    est = PlanarPoseEstimator(template, SIZE, Kd, pose_method="paper", affine_tilts=(), coarse_scale=0.0)
    T = make_transform(matrix_from_rpy([0.0, 0.0, 0.3]), [0.12, -0.08, 0.55])
    H = object_homography(Kd.K, T, (360, 240), SIZE)  # template → undistorted pixels, used as the image's
    depth = np.full((480, 640), 0.55, np.float32)
    src = np.array([[40.0, 30.0], [300.0, 50.0], [180.0, 200.0], [90.0, 180.0], [320.0, 220.0]])
    dst = P.apply_homography(H, src)
    uv = _ref_px(est, H)
    for d in (depth, _plane_depth(T, H, (360, 240), bg_m=0.55, holes=uv)):
        Tp, why = est._paper_pose(H, src, dst, d)
        assert why == "", why
        want = 0.55 * back_project(Kd.K, uv[0], 1.0, Kd.dist)
        np.testing.assert_allclose(Tp[:3, 3], want, atol=1e-6)
        assert np.linalg.norm(Tp[:3, 3] - 0.55 * back_project(Kd.K, uv[0], 1.0)) > 2e-3
        # the whole frame: eq. v4–v5 on the three undistorted reference points (x, y not orthogonal
        # under the distortion, so the projection onto SO(3) turns both)
        from labarm.vision import pose_from_reference_points

        refs = [0.55 * back_project(Kd.K, p, 1.0, Kd.dist) for p in uv]
        np.testing.assert_allclose(Tp, pose_from_reference_points(*refs), atol=1e-6)


def test_paper_pose_three_valid_inlier_depths_are_enough(paper_est):
    T, H, src, dst = _square_on_face()
    d = np.full((480, 640), np.nan, np.float32)
    for u, v in np.rint(dst[:3]).astype(int):
        d[v, u] = 0.55
    Tp, why = paper_est._paper_pose(H, src, dst, d)
    assert why == "" and np.linalg.norm(Tp[:3, 3] - T[:3, 3]) < 1e-6


def test_patch_depth_nearest_is_by_euclidean_distance():
    """The nearest valid pixel by (du² + dv²): (1, 2) at √5 beats (0, −3) at 3 and (±3, 0)."""
    d = np.full((21, 21), np.nan, np.float32)
    d[12, 11] = 1.5
    d[7, 10] = 6.0
    d[10, 13] = 2.0
    d[10, 7] = 4.0
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) == 1.5
    d[12, 11] = np.nan
    assert P._patch_depth(d, (10, 10), 7, 0.25, 10.0) in (6.0, 2.0, 4.0)  # three at distance 3


def test_to_base_rigidity_tolerance():
    """T_base_cam is accepted with a rotation off SO(3) by 5e-6 (a calibration's rounding) and
    refused at 1e-3."""
    hit = PoseEstimate(True, make_transform(np.eye(3), [0.0, 0.0, 0.5]))
    T = make_transform(matrix_from_rpy([0.1, -0.2, 0.3]), [0.5, 0.0, 1.0])
    for eps, ok in ((5e-6, True), (1e-3, False)):
        Tb = T.copy()
        Tb[0, 0] += eps
        if ok:
            np.testing.assert_allclose(to_base(hit, Tb).T_base_obj[:3, 3], (Tb @ hit.T_cam_obj)[:3, 3], atol=1e-5)
        else:
            with pytest.raises(InputError, match="^T_base_cam: not a rigid transform"):
                to_base(hit, Tb)


def test_klt_refine_second_round_starts_from_the_first(template):
    """refine_iters = 2: the second round re-warps the template with the first round's H, so its
    result differs from one round's (a second round from the coarse H would repeat the first)."""
    rng = np.random.default_rng(5)
    T = look_at_pose([0.0, 0.0, 0.5], math.radians(30), 0.3, 0.2)
    H, gray = _warped(template, T)
    H0 = _rough(H, rng, 1.5)
    one = PlanarPoseEstimator(template, SIZE, K, refine_iters=1)._klt_refine(H0, gray)
    two = PlanarPoseEstimator(template, SIZE, K, refine_iters=2)._klt_refine(H0, gray)
    assert not np.array_equal(one[0], two[0])
    assert corner_error_px(two[0], H, 360, 240) < 0.3


def test_paper_pose_fallback_plane_with_distortion_on_a_tilted_face(template):
    """The fallback (holes at the reference points) on a face tilted 35° seen through k1 = −0.25:
    the inliers' depth pixels are back-projected through the distortion into an exact plane, and
    the reference rays are undistorted before meeting it; the pose is eq. v4–v5 on those points."""
    from labarm.vision import pose_from_reference_points
    from labarm.vision.camera import back_project

    Kd = Intrinsics(615.0, 615.0, 319.5, 239.5, 640, 480, (-0.25, 0.08, 0.0, 0.0, 0.0))
    est = PlanarPoseEstimator(template, SIZE, Kd, pose_method="paper", affine_tilts=(), coarse_scale=0.0)
    T = look_at_pose([0.05, -0.03, 0.55], math.radians(35), 0.7, 0.2)
    H = object_homography(Kd.K, T, (360, 240), SIZE)
    n, d = T[:3, 2], float(T[:3, 2] @ T[:3, 3])
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    rays = back_project(Kd.K, np.stack([u.ravel(), v.ravel()], -1), 1.0, Kd.dist)  # z = 1
    depth = (d / (rays @ n)).reshape(480, 640).astype(np.float32)
    uv = _ref_px(est, H)
    for hu, hv in uv:
        iu, iv = int(round(hu)), int(round(hv))
        depth[iv - 4:iv + 5, iu - 4:iu + 5] = np.nan
    dst = np.array([[200.0, 150.0], [420.0, 170.0], [300.0, 330.0], [250.0, 260.0], [380.0, 290.0], [330.0, 200.0]])
    src = P.apply_homography(np.linalg.inv(H), dst)
    Tp, why = est._paper_pose(H, src, dst, depth)
    assert why == "", why
    refs = []
    for p in uv:
        r = back_project(Kd.K, p, 1.0, Kd.dist)
        refs.append(r * (d / (r @ n)))
    np.testing.assert_allclose(Tp, pose_from_reference_points(*refs), atol=2e-6)


@pytest.mark.parametrize("scale, offset", [(0.5, 0.25), (0.7, 0.107)])
def test_coarse_features_map_by_pixel_centres(template, scale, offset):
    """``coarse_features``: SIFT on the frame downscaled by ``coarse_scale``, its keypoints mapped
    to the full frame by pixel centres, (q + ½)/s − ½. OpenCV's SIFT reports keypoints 0.25 px
    off that convention in every image, so the mapped ones lie 0.25·(1/s − 1) px from where
    full-resolution SIFT reports the same structure (over the pairs that match by descriptor,
    ratio 0.7, within 3 px; measured 0.25 / 0.25 px at 0.5×, 0.12 / 0.09 at 0.7×). The KLT
    refinement absorbs it. Mapped with the offset (as ``template_scales`` is) the median is
    0.00–0.02 px, but the demo's grasp then missed (the gripper closed to 0 mm, 22 Dec): kept as
    it is until the demo's sensitivity to it is understood (docs/testing.md)."""
    est = PlanarPoseEstimator(template, SIZE, K, affine_tilts=(), template_cache=False, coarse_scale=scale)
    frame = cv2.cvtColor(cv2.resize(photo("coffee"), (640, 480), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY)
    full = est.detector.detect(frame)
    c = est.coarse_features(frame)
    assert c.xy.dtype == np.float32 and c.xy.shape == (len(c), 2)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(c.desc.astype(np.float32), full.desc.astype(np.float32), k=2)
    d, ratio = [], []
    for p in pairs:
        if len(p) < 2 or p[0].distance > 0.7 * p[1].distance:
            continue
        i, j = p[0].queryIdx, p[0].trainIdx
        off = c.xy[i] - full.xy[j]
        if np.linalg.norm(off) < 3.0 and 0.7 < c.size[i] / full.size[j] < 1.4:
            d.append(off)
            ratio.append(c.size[i] / full.size[j])
    assert len(d) >= 100, len(d)
    med = np.median(np.array(d), 0)
    assert np.all(np.abs(med - offset) <= 0.04), med
    assert abs(float(np.median(ratio)) - 1.0) < 0.05


# -- the small numerical helpers -------------------------------------------------------------------
def test_quad_area_and_foreshortening_written_out():
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0], [0.0, 3.0]])
    assert P._quad_area(sq) == 6.0 and P._quad_area(sq[::-1]) == 6.0  # either orientation
    kite = np.array([[0.0, 0.0], [4.0, 1.0], [5.0, 5.0], [1.0, 4.0]])
    assert P._quad_area(kite) == pytest.approx(0.5 * abs((0 * 1 - 4 * 0) + (4 * 5 - 5 * 1) + (5 * 4 - 1 * 5) + (1 * 0 - 0 * 4)), abs=1e-12)
    assert P._foreshortening(np.diag([3.0, 1.5, 1.0]), (360, 240)) == pytest.approx(2.0, abs=1e-12)
    assert P._foreshortening(np.diag([0.5, 2.0, 1.0]), (360, 240)) == pytest.approx(4.0, abs=1e-12)
    c, s = math.cos(0.7), math.sin(0.7)
    assert P._foreshortening(np.array([[c, -s, 10.0], [s, c, -5.0], [0, 0, 1.0]]), (360, 240)) == pytest.approx(1.0, abs=1e-12)
    # a plane tilted θ about an axis through its centre, seen from 0.6 m: ≈ 1/cos θ at the centre
    for tilt in (30, 50, 65):
        T = look_at_pose([0.0, 0.0, 0.6], math.radians(tilt), 0.0, 0.0)
        H = object_homography(K.K, T, (360, 240), SIZE)
        assert P._foreshortening(H, (360, 240)) == pytest.approx(1 / math.cos(math.radians(tilt)), rel=0.03)
    # the local affine at the template's centre pixel ((w − 1)/2, (h − 1)/2), not at its origin
    Hp = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.004, 0, 1.0]])
    J = np.array([[1 / (1 + 0.004 * 179.5) ** 2, 0], [-0.004 * 119.5 / (1 + 0.004 * 179.5) ** 2, 1 / (1 + 0.004 * 179.5)]])
    sv = np.linalg.svd(J, compute_uv=False)
    assert P._foreshortening(Hp, (360, 240)) == pytest.approx(sv[0] / sv[1], rel=2e-3)  # a 1 px finite difference


def test_reproj_rms_against_the_pinhole_projection(rng):
    from labarm.vision import project

    T = _truth()
    obj = np.column_stack([rng.uniform(-0.09, 0.09, 40), rng.uniform(-0.06, 0.06, 40), np.zeros(40)])
    img = project(K.K, obj @ T[:3, :3].T + T[:3, 3])
    assert P._reproj_rms(T, obj, img, K.K, np.zeros(0)) < 1e-9
    noisy = img + np.tile([[0.3, -0.4]], (40, 1))  # every point 0.5 px off
    assert P._reproj_rms(T, obj, noisy, K.K, np.zeros(0)) == pytest.approx(0.5, abs=1e-9)
    e = rng.normal(0, 1.0, img.shape)
    assert P._reproj_rms(T, obj, img + e, K.K, np.zeros(0)) == pytest.approx(math.sqrt(np.mean(np.sum(e * e, 1))), abs=1e-9)
    dist = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    imgd = project(K.K, obj @ T[:3, :3].T + T[:3, 3], dist)
    assert P._reproj_rms(T, obj, imgd, K.K, dist) < 1e-9 and P._reproj_rms(T, obj, imgd, K.K, np.zeros(0)) > 0.3  # measured 0.54


def test_refit_returns_the_true_homography_and_the_outliers(rng):
    H = object_homography(K.K, _truth(), (360, 240), SIZE)
    src = rng.uniform([0, 0], [360, 240], (60, 2))
    dst = P.apply_homography(H, src)
    bad = np.zeros(60, bool)
    bad[::7] = True
    dst[bad] += rng.uniform(5, 20, (bad.sum(), 2))
    H0 = _rough(H, rng, 0.3)
    H2, inl = P._refit(src, dst, H0, 2.0)
    np.testing.assert_array_equal(inl, ~bad)
    assert corner_error_px(H2, H, 360, 240) < 1e-4 and H2[2, 2] == pytest.approx(1.0)  # OpenCV's DLT: measured 7e-6 px
    # fewer than 8 within the threshold: the start model is kept; fewer than 4: every point
    few_src, few_dst = src[:6], dst[:6].copy()
    H3, inl3 = P._refit(few_src, few_dst, H0, 2.0)
    np.testing.assert_array_equal(H3, H0)
    far = dst[:10] + 50.0
    H4, inl4 = P._refit(src[:10], far, H0, 2.0)
    assert inl4.all() and np.array_equal(H4, H0)


def test_ippe_gives_both_planar_candidates(rng):
    """IPPE's two poses of a plane, each LM-refined: the true one within 1e-6 m on exact
    projections, the other the plane's mirror tilt; both in front of the camera with their own
    reprojection errors."""
    from labarm.vision import project

    T = look_at_pose([0.02, 0.01, 0.6], math.radians(25), 0.4, 0.3)
    obj = np.column_stack([rng.uniform(-0.09, 0.09, 30), rng.uniform(-0.06, 0.06, 30), np.zeros(30)])
    img = project(K.K, obj @ T[:3, :3].T + T[:3, 3])
    cands = P._ippe(obj, img, K.K, np.zeros(0))
    assert len(cands) == 2
    best = min(cands, key=lambda c: c[1])
    assert np.linalg.norm(best[0][:3, 3] - T[:3, 3]) < 1e-6 and best[1] < 1e-6
    other = max(cands, key=lambda c: c[1])
    assert other[1] > best[1] and other[0][2, 3] > 0
    assert math.degrees(rotation_distance(other[0][:3, :3], T[:3, :3])) > 5.0
    assert P._ippe(obj[:2], img[:2], K.K, np.zeros(0)) == []  # IPPE needs ≥ 4 points: OpenCV's error is caught


def test_estimate_from_matches_reasons_and_gate(klt_est, template):
    """The homography stage's outcomes on correspondences written out: too few inliers (after
    plain RANSAC was tried too), a degenerate quad named, the gate's refusal, and a pose found
    with its timings."""
    T = look_at_pose([0.0, 0.0, 0.5], math.radians(20), 0.3, 0.2)
    H, gray = _warped(template, T)
    rng = np.random.default_rng(2)
    src = rng.uniform([10, 10], [350, 230], (80, 2))
    dst = P.apply_homography(H, src)
    r = klt_est.estimate_from_matches(src, dst, gray, None)
    assert r.found and {"homography", "pose", "total"} <= set(r.timings_s) and r.n_matches == 80
    assert corner_error_px(r.H, H, 360, 240) < 0.05
    g = klt_est.estimate_from_matches(src, dst, gray, None, gate=lambda H_, n: False)
    assert not g.found and g.reason == "homography gate" and g.inliers >= 70 and g.H is not None
    junk = rng.uniform([0, 0], [640, 480], (80, 2))
    j = klt_est.estimate_from_matches(src, junk, gray, None)
    assert not j.found and (j.reason.startswith("too few homography inliers") or "quad" in j.reason or "area" in j.reason), j.reason
    # all matches onto 5 frame points: a collapsed quad
    pts = rng.uniform([300, 200], [310, 210], (5, 2))
    col = klt_est.estimate_from_matches(src[:50], pts[np.arange(50) % 5] + rng.normal(0, 0.01, (50, 2)), gray, None)
    assert not col.found and col.reason
    w = klt_est.estimate_from_matches(src, dst, gray[:100], None)
    assert not w.found and w.reason == klt_est.frame_reason((100, 640))


def _fusion_case(rng, est):
    """A view, its exact correspondences and depth samples of the face (N(0, 0.5 mm) along the normal)."""
    T = look_at_pose([0.02, -0.01, 0.6], math.radians(30), 0.5, 0.3)
    H = object_homography(K.K, T, (360, 240), SIZE)
    src = rng.uniform([10, 10], [350, 230], (120, 2))
    dst = P.apply_homography(H, src)
    obj = est.template_to_object(src)
    face = np.column_stack([rng.uniform(-0.08, 0.08, 200), rng.uniform(-0.05, 0.05, 200), np.zeros(200)])
    samples = face @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 0.0005, (200, 1)) * T[:3, 2]
    return T, H, src, dst, obj, samples


def test_fuse_depth_outcomes(klt_est, rng):
    """The true face's depth: the fused pose within 0.3 mm / 0.3° of the truth from an RGB pose 3 mm
    / 1° off, the plane's RMS ≈ the noise; depth 5 cm behind the RGB pose's plane: no samples near
    it (the occluder's reason); a depth plane tilted 25° the image cannot follow: the disagreement
    reason with both reprojection errors."""
    T, H, src, dst, obj, samples = _fusion_case(rng, klt_est)
    T_rgb = T.copy()
    T_rgb[:3, :3] = T[:3, :3] @ matrix_from_rpy([0.012, -0.01, 0.005])
    T_rgb[:3, 3] += [0.002, -0.001, 0.002]
    err = P._reproj_rms(T_rgb, obj, dst, K.K, np.zeros(0))
    Tf, err_f, rms, why = klt_est._fuse_depth(T_rgb, err, samples, H, obj, dst)
    assert why == "" and np.linalg.norm(Tf[:3, 3] - T[:3, 3]) < 3e-4
    assert math.degrees(rotation_distance(Tf[:3, :3], T[:3, :3])) < 0.3 and err_f < 0.2
    assert rms == pytest.approx(0.0005, rel=0.3)
    behind = samples + 0.05 * -T[:3, 2]
    out = klt_est._fuse_depth(T_rgb, err, behind, H, obj, dst)
    assert out[0] is None and math.isnan(out[1]) and math.isnan(out[2])
    assert out[3] == "depth on the object does not fit the image's plane (occluded, wrong size_m or a false match)"
    R = so3_exp(T[:3, 0] / np.linalg.norm(T[:3, 0]) * math.radians(25))
    tilted = (samples - T[:3, 3]) @ R.T + T[:3, 3]
    out = klt_est._fuse_depth(T, 0.0, tilted, H, obj, dst)
    assert out[0] is None and out[3].startswith("image and depth disagree (reprojection ") and out[3].endswith(" px without)"), out[3]


def test_pose_stage_depth_sample_count_and_fallback(klt_est, template):
    """The depth grid (16 × 16 inside the quad, 10 % from its border): with depth valid only around
    the face's centre, the count is named against ``min_depth_points``; with the RGB-only fallback
    the pose is the image's."""
    T = look_at_pose([0.0, 0.0, 0.5], math.radians(20), 0.3, 0.2)
    H, gray = _warped(template, T)
    src = np.random.default_rng(3).uniform([10, 10], [350, 230], (80, 2))
    dst = P.apply_homography(H, src)
    full = _plane_depth(T, H, (360, 240))
    c = np.rint(P.apply_homography(H, np.array([[179.5, 119.5]]))[0]).astype(int)
    patch = np.full_like(full, np.nan)
    patch[c[1] - 12:c[1] + 13, c[0] - 12:c[0] + 13] = full[c[1] - 12:c[1] + 13, c[0] - 12:c[0] + 13]
    r = klt_est.estimate_from_matches(src, dst, gray, patch)
    assert not r.found
    import re

    m = re.fullmatch(r"too few valid depth samples on the object \((\d+) < 20\): depth missing, NaN, zero or out of 0\.1–10\.0 m", r.reason)
    assert m and 0 < int(m.group(1)) < 20, r.reason
    ok = klt_est.estimate_from_matches(src, dst, gray, full)
    assert ok.found and ok.depth_used and np.linalg.norm(ok.T_cam_obj[:3, 3] - T[:3, 3]) < 1e-3
    fb = PlanarPoseEstimator(template, SIZE, K, rgb_only_fallback=True, affine_tilts=())
    r2 = fb.estimate_from_matches(src, dst, gray, patch)
    assert r2.found and not r2.depth_used and math.isnan(r2.depth_rms_m)
