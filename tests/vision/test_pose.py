"""PlanarPoseEstimator on synthetic RGB-D frames with exact ground truth, the paper's eq.
v3–v5 construction, depth plane fitting, bad input, several templates, strong tilt."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labarm.errors import InputError
from labarm.lie import make_transform, matrix_from_rpy, rotation_distance, transform_points
from labarm.vision import (
    Intrinsics,
    PlanarPoseEstimator,
    apply_homography,
    corner_error_px,
    detect_all,
    fit_plane,
    pose_from_reference_points,
    project,
    to_base,
)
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


@pytest.fixture(scope="module")
def label():
    return procedural_texture(np.random.default_rng(3), 300, 300)


@pytest.fixture(scope="module")
def gen(template, label):
    opts = SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 1))
    return SceneGenerator({"cat": (template, SIZE), "label": (label, (0.12, 0.12))}, np.random.default_rng(7),
                          backgrounds=[photo("coffee"), photo("hubble_deep_field")], options=opts)


@pytest.fixture(scope="module")
def est(template, gen):
    return PlanarPoseEstimator(template, SIZE, gen.K, name="cat")


def _errors(T, T_true):
    return np.linalg.norm(T[:3, 3] - T_true[:3, 3]), math.degrees(rotation_distance(T[:3, :3], T_true[:3, :3]))


def _own_generator(template, label, seed):
    """A generator of its own for a test whose figures are tolerances: the module's shared ``gen``
    hands out frames in test order (and pytest-xdist changes that order)."""
    opts = SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 1))
    return SceneGenerator({"cat": (template, SIZE), "label": (label, (0.12, 0.12))}, np.random.default_rng(seed),
                          backgrounds=[photo("coffee"), photo("hubble_deep_field")], options=opts)


def test_fused_pose_accuracy_on_random_frames(est, template, label):
    """Goal of issue 4: ≤ 1 mm and ≤ 0.3° mean within 0.8 m; here on 12 seeded frames (with
    noise) against the figures measured on them, and no systematic error per object axis."""
    gen = _own_generator(template, label, 7)
    pe, re, d_obj = [], [], []
    for _ in range(12):
        f = gen.frame("cat", T_cam_obj=None, present=True)
        while f.T_cam_obj[2, 3] > 0.8 or f.visible_fraction < 0.6:
            f = gen.frame("cat", present=True)
        r = est.estimate(f.rgb, f.depth_m)
        assert r.found, r.reason
        assert r.reason == "" and r.name == "cat" and r.depth_used
        p, a = _errors(r.T_cam_obj, f.T_cam_obj)
        pe.append(p)
        re.append(a)
        # the origin's error in the true object frame (x right, y up, z out of the face)
        d_obj.append(f.T_cam_obj[:3, :3].T @ (r.T_cam_obj[:3, 3] - f.T_cam_obj[:3, 3]))
        np.testing.assert_allclose(r.corners_px, f.corners_px, atol=3.0)
        assert 0.5 < r.confidence <= 1.0
        assert r.reprojection_error_px < 1.5
        assert set(r.timings_s) >= {"features", "matching", "homography", "pose", "total"}
        R = r.T_cam_obj[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
    # measured on these 12 frames (OpenCV of requirements.lock): position mean 0.344 mm, max
    # 0.761 mm; rotation mean 0.091°, max 0.175°. Tolerances ≈ 1.3× the measured figures.
    assert np.mean(pe) < 0.45e-3 and max(pe) < 1.0e-3
    assert np.mean(re) < 0.12 and max(re) < 0.25
    # bias: mean signed error per object axis, measured (−0.036, −0.005, −0.006) mm (standard
    # error ≈ 0.07 mm); half a template pixel is 0.25 mm on x and y (the x bias of a
    # template_to_object without its +0.5 px: 0.21 mm here). Tolerance 0.12 mm per axis.
    bias = np.mean(d_obj, axis=0)
    assert np.all(np.abs(bias) < 0.12e-3), bias


def test_template_to_object_pixel_centres(est, gen):
    """Pixel (u, v) covers [u − ½, u + ½]: the template's corners (−½, −½) and (w − ½, h − ½) are
    the face's top-left and bottom-right corners; its centre pixel ((w − 1)/2, (h − 1)/2) is the
    origin. Checked against values written out and against the renderer's homography
    (synthetic.object_homography, which draws the frames the pose tests use)."""
    w, h = est.template_size_px
    sw, sh = SIZE
    uv = np.array([[-0.5, -0.5], [w - 0.5, h - 0.5], [(w - 1) / 2, (h - 1) / 2], [0.0, 0.0]])
    want = np.array([[-sw / 2, sh / 2, 0], [sw / 2, -sh / 2, 0], [0, 0, 0], [-sw / 2 + sw / (2 * w), sh / 2 - sh / (2 * h), 0]])
    np.testing.assert_allclose(est.template_to_object(uv), want, atol=1e-15)
    np.testing.assert_allclose(est.object_to_template(want[:, :2]), uv, atol=1e-9)
    T = look_at_pose([0.03, -0.02, 0.55], math.radians(30), 0.4, 0.7)
    H = object_homography(gen.K.K, T, (w, h), SIZE)
    grid = np.stack(np.meshgrid(np.linspace(-0.5, w - 0.5, 7), np.linspace(-0.5, h - 0.5, 5)), -1).reshape(-1, 2)
    np.testing.assert_allclose(project(gen.K, transform_points(T, est.template_to_object(grid))), apply_homography(H, grid),
                               atol=1e-9)


def test_object_frame_convention(est, gen):
    """x toward the template's right edge, y toward its top edge, z out of the face (toward the camera)."""
    T = look_at_pose([0.02, -0.01, 0.5], 0.0, 0.0, 0.0)  # face-on
    f = gen.frame("cat", T_cam_obj=T, present=True)
    r = est.estimate(f.rgb, f.depth_m)
    assert r.found, r.reason
    c = r.corners_px  # TL, TR, BR, BL of the template image
    proj = project(gen.K, transform_points(r.T_cam_obj, np.array([[SIZE[0] / 2, 0, 0], [0, SIZE[1] / 2, 0], [0, 0, 0]])))
    right_mid, top_mid, centre = proj
    np.testing.assert_allclose(right_mid, 0.5 * (c[1] + c[2]), atol=2.0)
    np.testing.assert_allclose(top_mid, 0.5 * (c[0] + c[1]), atol=2.0)
    assert r.T_cam_obj[:3, 2] @ r.T_cam_obj[:3, 3] < 0  # z points back toward the camera


def test_rgb_only_and_paper_methods(template, gen):
    f = gen.frame("cat", T_cam_obj=look_at_pose([0.03, 0.02, 0.55], math.radians(30), 0.4, 0.7), present=True)
    pnp = PlanarPoseEstimator(template, SIZE, gen.K.K, pose_method="pnp", affine_tilts=())
    r = pnp.estimate(f.rgb, None)
    assert r.found and not r.depth_used
    p, a = _errors(r.T_cam_obj, f.T_cam_obj)
    assert p < 5e-3 and a < 1.0
    paper = PlanarPoseEstimator(template, SIZE, gen.K, pose_method="paper", homography_method="ransac", affine_tilts=())
    r = paper.estimate(f.rgb, f.depth_m)
    assert r.found, r.reason
    p, a = _errors(r.T_cam_obj, f.T_cam_obj)
    assert p < 5e-3 and a < 3.0
    assert "needs a depth" in paper.estimate(f.rgb, None).reason


def test_paper_border_points_read_background_and_are_recovered(template, label):
    """With the paper's P_x = (w, h/2), P_y = (w/2, 0) (inset 0) the depth patch straddles the
    border; the patch median/nearest-valid fallbacks must still give a usable pose."""
    gen = _own_generator(template, label, 7)
    T = look_at_pose([0.0, 0.0, 0.6], math.radians(35), 1.0, 0.3)
    f = gen.frame("cat", T_cam_obj=T, present=True)
    border = PlanarPoseEstimator(template, SIZE, gen.K, pose_method="paper", reference_inset=0.0, affine_tilts=())
    inner = PlanarPoseEstimator(template, SIZE, gen.K, pose_method="paper", reference_inset=0.5, affine_tilts=())
    rb, ri = border.estimate(f.rgb, f.depth_m), inner.estimate(f.rgb, f.depth_m)
    assert ri.found and rb.found
    # measured on this frame: border (inset 0) 1.0 mm / 1.62°, inset ½ 1.0 mm / 1.51°;
    # tolerances 2× on position, ≈ 1.5× on rotation
    pb, ab = _errors(rb.T_cam_obj, T)
    pi, ai = _errors(ri.T_cam_obj, T)
    assert pb < 2e-3 and ab < 2.5, (pb, ab)
    assert pi < 2e-3 and ai < 2.5, (pi, ai)


def test_absent_object_is_not_found(est, gen):
    for _ in range(3):
        f = gen.frame("cat", present=False)
        r = est.estimate(f.rgb, f.depth_m)
        assert not r.found and r.reason and r.T_cam_obj is None


@given(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(0.3, 2.0)),
       st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.4, 1.4), st.floats(-math.pi, math.pi)),
       st.floats(0.02, 0.5), st.floats(0.02, 0.5))
def test_pose_from_reference_points_recovers_pose(p, rpy, hw, hh):
    T = make_transform(matrix_from_rpy(rpy), p)
    P = transform_points(T, np.array([[0, 0, 0], [hw, 0, 0], [0, hh, 0]]))
    np.testing.assert_allclose(pose_from_reference_points(*P), T, atol=1e-9)


def test_pose_from_reference_points_rejects_collinear():
    with pytest.raises(InputError, match="collinear"):
        pose_from_reference_points([0, 0, 1], [1, 0, 1], [2, 0, 1])


def test_fit_plane_with_outliers(rng):
    n = np.array([0.2, -0.3, -1.0])
    n /= np.linalg.norm(n)
    d = -0.7
    a, b = np.linalg.svd(n[None])[2][1:]
    P = rng.uniform(-0.1, 0.1, (400, 1)) * a + rng.uniform(-0.1, 0.1, (400, 1)) * b + d * n
    P += rng.normal(0, 0.001, (400, 1)) * n
    P[:80] -= 0.1 * n  # occluder 10 cm in front
    n_est, d_est, keep, rms = fit_plane(P, init=(n, d))
    s = np.sign(n_est @ n)
    assert math.degrees(math.acos(min(1.0, s * n_est @ n))) < 0.5
    assert abs(s * d_est - d) < 0.5e-3
    assert keep[:80].sum() == 0 and keep[80:].mean() > 0.95
    assert rms == pytest.approx(0.001, rel=0.2)


@pytest.mark.parametrize("make, why", [
    (lambda f: np.zeros_like(f.rgb), "keypoints"),
    (lambda f: np.full_like(f.rgb, 128), "keypoints"),
    (lambda f: f.rgb[:10, :10], "small"),
    (lambda f: f.rgb.astype(np.float32), "uint8"),
    (lambda f: f.rgb[..., :2], "shape"),
    (lambda f: "not an image", "numpy"),
    (lambda f: np.zeros((9000, 20, 3), np.uint8), "large"),
])
def test_bad_rgb_gives_reason(est, gen, make, why):
    f = gen.frame("cat", present=True)
    r = est.estimate(make(f), None)
    assert not r.found and why in r.reason


@pytest.mark.parametrize("make, why", [
    (lambda d: np.full_like(d, np.nan), "depth"),
    (lambda d: np.zeros_like(d), "depth"),
    (lambda d: d[:100], "differs"),
    (lambda d: (d * 1000).astype(np.uint16), "float"),
    (lambda d: d + 50.0, "depth"),  # out of range
])
def test_bad_depth_gives_reason(est, gen, make, why):
    f = gen.frame("cat", T_cam_obj=look_at_pose([0, 0, 0.5], 0.2, 0.0, 0.0), present=True)
    r = est.estimate(f.rgb, make(f.depth_m))
    assert not r.found and why in r.reason


def test_rgb_only_fallback_option(template, gen):
    f = gen.frame("cat", T_cam_obj=look_at_pose([0, 0, 0.5], 0.2, 0.0, 0.0), present=True)
    e = PlanarPoseEstimator(template, SIZE, gen.K, rgb_only_fallback=True, affine_tilts=())
    r = e.estimate(f.rgb, np.zeros_like(f.depth_m))
    assert r.found and not r.depth_used


def test_useless_templates_raise(gen):
    with pytest.raises(InputError, match="uniform"):
        PlanarPoseEstimator(np.full((200, 200, 3), 90, np.uint8), SIZE, gen.K)
    plain = np.full((200, 200, 3), 255, np.uint8)
    cv2.rectangle(plain, (60, 60), (140, 140), (0, 0, 0), -1)  # one square: a handful of features
    with pytest.raises(InputError, match="SIFT features"):
        PlanarPoseEstimator(plain, SIZE, gen.K)
    with pytest.raises(InputError, match="small"):
        PlanarPoseEstimator(photo("chelsea")[:8, :8], SIZE, gen.K)
    with pytest.raises(InputError, match="size_m"):
        PlanarPoseEstimator(photo("chelsea"), (0.1, -1), gen.K)
    with pytest.raises(InputError, match="K"):
        PlanarPoseEstimator(photo("chelsea"), SIZE, np.eye(4))
    with pytest.raises(InputError, match="pose_method"):
        PlanarPoseEstimator(photo("chelsea"), SIZE, gen.K, pose_method="magic")
    with pytest.raises(InputError, match="unknown 'no_such_option'; known: ratio"):
        PlanarPoseEstimator(photo("chelsea"), SIZE, gen.K, no_such_option=1)


def test_several_templates_one_sift_pass(est, label, gen):
    est_label = PlanarPoseEstimator(label, (0.12, 0.12), gen.K, name="label")
    T_cat = look_at_pose([-0.08, 0.0, 0.6], math.radians(20), 0.0, 0.2)
    T_lab = look_at_pose([0.1, 0.02, 0.65], math.radians(25), 1.0, 2.0)
    bg = gen._background()
    f = gen.frame("cat", T_cam_obj=T_cat, present=True, static=(bg[0], bg[1], [(label, (0.12, 0.12), T_lab)]))
    r_cat, r_lab = detect_all([est, est_label], f.rgb, f.depth_m)
    assert r_cat.found and r_lab.found and (r_cat.name, r_lab.name) == ("cat", "label")
    assert _errors(r_cat.T_cam_obj, T_cat)[0] < 3e-3
    assert _errors(r_lab.T_cam_obj, T_lab)[0] < 3e-3


def test_extrinsic_to_base(est, gen):
    T_base_cam = make_transform(matrix_from_rpy([0.1, -2.0, 0.5]), [0.5, 0.1, 1.2])
    f = gen.frame("cat", T_cam_obj=look_at_pose([0, 0, 0.6], 0.3, 0.0, 0.0), present=True)
    r = to_base(est.estimate(f.rgb, f.depth_m), T_base_cam)
    np.testing.assert_allclose(r.T_base_obj, T_base_cam @ r.T_cam_obj)
    with pytest.raises(InputError):
        to_base(r, np.ones((4, 4)))


def test_strong_tilt_needs_affine_views(template):
    """A 70° view of the template (a pure homography, exact truth): the affine-simulated views
    plus rectified re-matching recover it within 1 px; plain SIFT matching finds no homography."""
    K = Intrinsics(800, 800, 399.5, 299.5, 800, 600)
    T = look_at_pose([0.0, 0.0, 0.35], math.radians(70), 0.0, 0.3)
    H = object_homography(K.K, T, (360, 240), SIZE)
    rng = np.random.default_rng(1)
    bg = cv2.resize(photo("hubble_deep_field"), (800, 600))
    img = cv2.warpPerspective(template, H, (800, 600))
    mask = cv2.warpPerspective(np.ones(template.shape[:2], np.uint8), H, (800, 600)) > 0
    img = np.where(mask[..., None], img, bg)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    e = PlanarPoseEstimator(template, SIZE, K, pose_method="pnp")
    r = e.estimate(img, None)
    assert r.found, r.reason
    assert "frontal" in r.timings_s  # the frontal first pass was tried and not kept at 70°
    assert corner_error_px(r.H, H, 360, 240) < 1.0
    assert _errors(r.T_cam_obj, T)[1] < 1.0
    plain = PlanarPoseEstimator(template, SIZE, K, pose_method="pnp", affine_tilts=(), rectify="never")
    assert not plain.estimate(img, None).found


def test_frontal_first_pass_matches_full_set_accuracy(template, gen):
    """The cheap frontal first pass (template's own features, k = 2) is kept only for
    well-supported, mildly tilted views; its poses are as accurate as the full affine-view match.
    Both on the full-resolution path (``coarse_scale=0``; the default coarse-to-fine pass falls back
    to it), whose stages the test inspects."""
    est = PlanarPoseEstimator(template, SIZE, gen.K, name="cat", coarse_scale=0.0)
    full = PlanarPoseEstimator(template, SIZE, gen.K, name="cat", frontal_first=False, coarse_scale=0.0)
    kept = 0
    for _ in range(6):
        f = gen.frame("cat")
        a, b = est.estimate(f.rgb, f.depth_m), full.estimate(f.rgb, f.depth_m)
        assert a.found and b.found, (a.reason, b.reason)
        frontal = "rectify" not in a.timings_s and "frontal" not in a.timings_s
        kept += frontal
        if frontal:
            assert a.inliers >= est.options.rectify_min_inliers
        assert "frontal" not in b.timings_s and "rectify" in b.timings_s
        for r in (a, b):
            pe, re = _errors(r.T_cam_obj, f.T_cam_obj)
            assert pe < 0.003 and re < 1.0, (frontal, pe, re)
        assert _errors(a.T_cam_obj, b.T_cam_obj)[0] < 0.002
    assert kept >= 1


def test_as_dict_is_json_serializable(est, gen):
    import json

    f = gen.frame("cat", T_cam_obj=look_at_pose([0, 0, 0.5], 0.2, 0.0, 0.0), present=True)
    d = est.estimate(f.rgb, f.depth_m).as_dict()
    json.dumps(d)
    assert d["found"] and len(d["T_cam_obj"]) == 4


def test_degenerate_dominant_model_does_not_hide_the_right_one(est, gen, rng):
    """60 matches follow a mirrored homography (the face seen from behind: rejected), 25 follow
    the truth: the retry without the rejected model's inliers must find the truth."""
    T = look_at_pose([0.0, 0.02, 0.6], math.radians(25), 0.3, 0.5)
    w, h = est.template_size_px
    H_true = object_homography(gen.K.K, T, (w, h), SIZE)
    flip = np.array([[-1.0, 0, w - 1], [0, 1, 0], [0, 0, 1]])  # mirror the template left-right
    H_bad = H_true @ flip
    src_bad = rng.uniform([0, 0], [w, h], (60, 2))
    src_ok = rng.uniform([0, 0], [w, h], (25, 2))
    src = np.vstack([src_bad, src_ok])
    dst = np.vstack([apply_homography(H_bad, src_bad), apply_homography(H_true, src_ok)]) + rng.normal(0, 0.2, (85, 2))
    gray = np.zeros((gen.K.height, gen.K.width), np.uint8)
    r = est.estimate_from_matches(src, dst, gray, None, rectify="never")
    assert r.found, r.reason
    assert corner_error_px(r.H, H_true, w, h) < 1.0
    assert r.inliers <= 30  # (a few mirrored points near the mirror axis fit both models)
    # plain RANSAC takes the mirrored majority (USAC's own orientation test already skips it):
    # rejected alone, recovered with retries
    kw = dict(affine_tilts=(), homography_method="ransac", template_max_side_px=360)
    single = PlanarPoseEstimator(photo("chelsea"), SIZE, gen.K, homography_attempts=1, **kw)
    assert "mirrored" in single.estimate_from_matches(src, dst, gray, None, rectify="never").reason
    retry = PlanarPoseEstimator(photo("chelsea"), SIZE, gen.K, **kw)
    r = retry.estimate_from_matches(src, dst, gray, None, rectify="never")
    assert r.found and corner_error_px(r.H, H_true, w, h) < 1.0


@pytest.fixture(scope="module")
def half_size_frame(template):
    """A frame rendered by a 320×240 camera (the 640×480 camera scaled by 0.5) with its truth."""
    K_half = Intrinsics(615.0, 615.0, 319.5, 239.5, 640, 480).scaled(0.5)
    g = SceneGenerator({"cat": (template, SIZE)}, np.random.default_rng(2), K=K_half, backgrounds=[photo("coffee")],
                       options=SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 0)))
    T = look_at_pose([0.05, -0.02, 0.5], math.radians(20), 0.5, 1.0)
    return g.frame("cat", T_cam_obj=T, present=True, occluder=False), K_half


def test_frame_of_another_size_than_the_intrinsics_is_not_found(est, gen, template, half_size_frame):
    """Issue 11: a 320×240 frame with 640×480 intrinsics gave found=True tens of cm off."""
    f, K_half = half_size_frame
    assert (gen.K.width, gen.K.height) == (640, 480) and f.rgb.shape == (240, 320, 3)
    want = ("rgb: frame is 320×240 px but the intrinsics are for 640×480 px; pass intrinsics of the frame's size "
            "(Intrinsics.scaled) or frames of the intrinsics' size")
    for depth in (None, f.depth_m):
        r = est.estimate(f.rgb, depth)
        assert not r.found and r.T_cam_obj is None and r.confidence == 0.0
        assert r.reason == want
    assert [r.reason for r in detect_all([est], f.rgb, f.depth_m)] == [want]
    # a bare 640×480 matrix has no size: its principal point lands on the frame's corner
    bare = PlanarPoseEstimator(template, SIZE, gen.K.K, affine_tilts=())
    r = bare.estimate(f.rgb, f.depth_m)
    assert not r.found and r.reason.startswith("rgb: frame is 320×240 px but the camera matrix's principal point "
                                               "(319.5, 239.5) is not inside it")
    # the same frame with its own intrinsics is found where it is
    right = PlanarPoseEstimator(template, SIZE, K_half, affine_tilts=())
    r = right.estimate(f.rgb, f.depth_m)
    assert r.found and np.linalg.norm(r.T_cam_obj[:3, 3] - f.T_cam_obj[:3, 3]) < 5e-3


@pytest.mark.parametrize("shape", [(0, 0, 3), (0, 5, 3), (1, 1, 3), (0, 0), (15, 300, 3)])
def test_empty_or_tiny_images_never_raise_cv2_error(est, gen, shape):
    """Issue 11: a 0×0 RGB array reached cv2.cvtColor and raised cv2.error."""
    img = np.zeros(shape, np.uint8)
    want = f"image {shape[1]}×{shape[0]} px is too small (need at least 16×16)"
    r = est.estimate(img, None)
    assert not r.found and r.reason == "rgb: " + want
    with pytest.raises(InputError) as e:
        PlanarPoseEstimator(img, SIZE, gen.K)
    assert str(e.value) == "template_rgb: " + want


def test_bad_template_dtype_or_channels_raise_input_error(gen, template):
    with pytest.raises(InputError, match=r"^template_rgb: expected dtype uint8 .* got dtype float32$"):
        PlanarPoseEstimator(template.astype(np.float32), SIZE, gen.K)
    with pytest.raises(InputError, match=r"^template_rgb: expected shape .* got \(240, 360, 2\)$"):
        PlanarPoseEstimator(template[..., :2], SIZE, gen.K)


def test_singular_camera_matrix_is_refused_by_the_estimator(template, gen):
    """Issue 11: a singular K was accepted and gave a pose 11 cm off."""
    K = gen.K.K.copy()
    K[2] = (0.0, 0.0, 0.0)
    with pytest.raises(InputError, match=r"K: expected the last row \[0, 0, 1\], got \[0.0, 0.0, 0.0\]"):
        PlanarPoseEstimator(template, SIZE, K)
    K[2] = (1e-3, 0.0, 1.0)  # fx, fy > 0 and K[2, 2] = 1, but not a pinhole matrix
    with pytest.raises(InputError, match="last row"):
        PlanarPoseEstimator(template, SIZE, K)
    with pytest.raises(InputError, match="pixel aspect"):
        PlanarPoseEstimator(template, SIZE, np.diag([615.0, 6.0, 1.0]))


def test_estimate_carries_the_outcome_convention(est, gen):
    """``status`` / ``reason`` / ``ok`` as :class:`labarm.outcome.Outcome` (``found`` kept)."""
    from labarm.outcome import Status

    f = gen.frame("cat", T_cam_obj=look_at_pose([0, 0, 0.5], 0.2, 0.0, 0.0), present=True)
    r = est.estimate(f.rgb, f.depth_m)
    assert r.found and r.ok and r.status is Status.SUCCEEDED and r.reason == ""
    assert r.as_dict()["status"] == "succeeded"
    bad = est.estimate(np.zeros((480, 640, 3), np.float64), None)
    assert not bad.found and not bad.ok and bad.status is Status.FAILED and "uint8" in bad.reason
    assert bad.as_dict()["status"] == "failed"


def test_pose_from_reference_points_names_the_bad_argument():
    """Every argument's error names it; coincident and collinear points are refused with a
    scale-free test (|x × y| < 1e-12 |x| |y|: at 1 km the same relative collinearity)."""
    from labarm.vision.pose import pose_from_reference_points

    good = [np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])]
    for i, name in enumerate(("P_c", "P_x", "P_y")):
        for bad, msg in (([np.nan, 0, 0], r"contains 1 NaN/inf value\(s\); all entries must be finite$"),
                         (["a", 0, 0], r"expected a numeric array, got list"),
                         ([1.0, 0], r"expected a \(3,\) point in the camera frame, got shape \(2,\)$")):
            args = list(good)
            args[i] = bad
            with pytest.raises(InputError, match=rf"^{name}: {msg}"):
                pose_from_reference_points(*args)
    refused = "^reference points: collinear or coincident; cannot build a frame$"
    for P_x, P_y in (([1e-10, 0, 0], [0, 1, 0]), ([1, 0, 0], [0, 1e-10, 0]), ([1, 0, 0], [2, 0, 0]),
                     ([1000, 0, 0], [1000, 1e-10, 0])):
        with pytest.raises(InputError, match=refused):
            pose_from_reference_points([0, 0, 0], P_x, P_y)
    # the same nearly collinear shape (|x × y| = 1e-6 |x| |y|) at 1 m and at 1 km: accepted at
    # both scales, with the same frame
    R1, R1000 = (pose_from_reference_points([0, 0, 0], [s, 0, 0], [s, s * 1e-6, 0])[:3, :3] for s in (1.0, 1000.0))
    np.testing.assert_allclose(R1000, R1, atol=1e-9)


@pytest.mark.parametrize("tilt_deg, distance_m", [(55.0, 0.35), (30.0, 0.9)])
def test_rectified_rematch_corrects_a_rough_homography(template, tilt_deg, distance_m):
    """The re-match in template pixels (``_rectified_rematch``) from a prior homography 6 px off
    at the corners: the frame warped back with the prior, SIFT on it, matched against the
    template's own features and composed — the result within a fraction of a pixel of the true
    homography, every returned pair on it, the template side in template pixels. A near view
    (rectified near full size) and a far one (the 0.25–1 resampling scale below 1); a blank
    frame gives None."""
    K = Intrinsics(800, 800, 399.5, 299.5, 800, 600)
    T = look_at_pose([0.0, 0.0, distance_m], math.radians(tilt_deg), math.radians(20.0), 0.2)
    H = object_homography(K.K, T, (360, 240), SIZE)
    img = cv2.warpPerspective(template, H, (800, 600), borderValue=(40, 40, 40))
    img = np.clip(img + np.random.default_rng(5).normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    e = PlanarPoseEstimator(template, SIZE, K, pose_method="pnp")
    shift = np.array([[1.0, 0.0, 6.0], [0.0, 1.0, -4.0], [0.0, 0.0, 1.0]])  # the prior 4–6 px off in the frame
    H_prior = shift @ H
    assert corner_error_px(H_prior, H, 360, 240) > 4.0
    shapes = []
    detect = e.detector.detect
    e.detector.detect = lambda img: shapes.append(img.shape) or detect(img)
    got = e._rectified_rematch(H_prior, gray)
    e.detector.detect = detect
    assert got is not None
    # resampled no finer than the frame sees the object (its projected area, 1.25× margin), never
    # above the template's size: a near view at 360 × 240, the far one (0.9 m) about half that
    quad = apply_homography(H_prior, np.array([[-0.5, -0.5], [359.5, -0.5], [359.5, 239.5], [-0.5, 239.5]]))
    s = min(1.0, max(0.25, 1.25 * math.sqrt(cv2.contourArea(quad.astype(np.float32)) / (360 * 240))))
    assert shapes and abs(shapes[0][1] - 360 * s) <= 1 and abs(shapes[0][0] - 240 * s) <= 1, (shapes, s)
    assert (s == 1.0) == (distance_m < 0.5)
    H2, src, dst = got
    # measured: corner error 0.15 / 0.12 px (near / far), pairs ≤ 1.17 / 1.04 px off the true H,
    # 198 / 106 pairs; asserted: 0.5 px, 2 px (the refit's 1.5 px bound plus noise), ≥ min_inliers
    err = corner_error_px(H2, H, 360, 240)
    assert err < 0.5, err
    assert len(src) == len(dst) >= e.options.min_inliers
    off = np.linalg.norm(apply_homography(H, src) - dst, axis=1)
    assert off.max() < 2.0, off.max()
    assert np.all((src >= -0.5) & (src <= [359.5, 239.5]))  # template pixels, not rectified-image pixels
    assert e._rectified_rematch(H_prior, np.full_like(gray, 40)) is None


@pytest.mark.parametrize("scale", [0.5, 0.7])
def test_template_scale_copies_land_on_the_full_size_features(template, scale):
    """``template_scales``: SIFT on a downscaled copy of the template, its keypoints mapped back to
    the full-size template's pixels. A structure SIFT finds in both must come back where the
    full-size template's own keypoint is, at its size: over the pairs that match by descriptor
    (ratio 0.7, within 3 px), the median offset ≤ 0.06 px in x and y and the size ratio within
    5 % (measured: 0.00–0.02 px, 1.00–1.01; mapped by pixel centres alone, without OpenCV's SIFT
    offset, 0.25 px at 0.5×, 0.11 px at 0.7×)."""
    est = PlanarPoseEstimator(template, SIZE, default_intrinsics(), template_scales=(scale,), affine_tilts=(), template_cache=False)
    base, feats = est.base_features, est.features
    xy, desc, size = feats.xy[len(base):], feats.desc[len(base):], feats.size[len(base):]
    assert len(xy) > 50
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(desc.astype(np.float32), base.desc.astype(np.float32), k=2)
    d, ratio = [], []
    for p in pairs:
        if len(p) < 2 or p[0].distance > 0.7 * p[1].distance:
            continue
        i, j = p[0].queryIdx, p[0].trainIdx
        off = xy[i] - base.xy[j]
        if np.linalg.norm(off) < 3.0 and 0.7 < size[i] / base.size[j] < 1.4:
            d.append(off)
            ratio.append(size[i] / base.size[j])
    assert len(d) >= 100, len(d)
    med = np.median(np.array(d), 0)
    assert np.all(np.abs(med) <= 0.06), med
    assert abs(float(np.median(ratio)) - 1.0) < 0.05


@given(n=st.integers(0, 400), extra=st.integers(0, 2000), err=st.floats(0, 20), rms=st.floats(0, 0.05), amb=st.floats(0, 1))
def test_confidence_is_a_bounded_product_of_its_factors(n, extra, err, rms, amb):
    """The pose confidence (its docstring): in [0, 1]; each factor checked on its own against the
    formula's meaning — more inliers at the same share never lower it, a larger reprojection error
    or depth RMS never raises it, a non-finite error gives 0, no depth equals a perfect plane, and
    an ambiguous IPPE (ratio > 0.8) costs exactly a quarter."""
    from labarm.vision.pose import _confidence

    m = n + extra
    c = _confidence(n, m, err, 3.0, rms, amb)
    assert 0.0 <= c <= 1.0
    # the share is full from 30 %: n of ⌊n/0.3⌋ matches (a share ≥ 30 %) and n of n the same
    if n:
        assert math.isclose(_confidence(n, n, err, 3.0, rms, 0.5), _confidence(n, int(n / 0.3), err, 3.0, rms, 0.5), rel_tol=1e-12, abs_tol=1e-15)
    assert _confidence(n + 5, m + 5, err, 3.0, rms, amb) >= c - 1e-12
    assert _confidence(n, m, err + 1.0, 3.0, rms, amb) <= c + 1e-12
    assert _confidence(n, m, err, 3.0, rms + 0.002, amb) <= c + 1e-12
    assert _confidence(n, m, float("nan"), 3.0, rms, amb) == 0.0
    assert _confidence(n, m, err, 3.0, None, amb) == _confidence(n, m, err, 3.0, 0.0, amb)
    assert _confidence(n, m, err, 3.0, float("nan"), amb) == _confidence(n, m, err, 3.0, None, amb)
    plain = _confidence(n, m, err, 3.0, rms, 0.5)
    assert math.isclose(_confidence(n, m, err, 3.0, rms, 0.9), 0.75 * plain, rel_tol=1e-12, abs_tol=1e-15)
    assert _confidence(n, m, err, 3.0, rms, 0.8) == plain  # 0.8 itself is not ambiguous


def test_confidence_anchor_values():
    """Values the docstring names: 15 inliers of 15 matches, no error, no depth → 1 − e⁻¹; a tenth
    of the matches inliers → √(0.1/0.3) of that; the error at twice the threshold → e⁻¹ of it; a
    1 cm depth RMS → e⁻¹ of it; zero inliers → 0."""
    from labarm.vision.pose import _confidence

    full = 1.0 - math.exp(-1.0)
    assert math.isclose(_confidence(15, 15, 0.0, 3.0, None, 0.0), full, rel_tol=1e-12)
    assert math.isclose(_confidence(15, 150, 0.0, 3.0, None, 0.0), full * math.sqrt(0.1 / 0.3), rel_tol=1e-12)
    assert math.isclose(_confidence(15, 15, 6.0, 3.0, None, 0.0), full * math.exp(-1.0), rel_tol=1e-12)
    assert math.isclose(_confidence(15, 15, 0.0, 3.0, 0.01, 0.0), full * math.exp(-1.0), rel_tol=1e-12)
    assert _confidence(0, 0, 0.0, 3.0, None, 0.0) == 0.0
