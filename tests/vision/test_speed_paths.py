"""Coarse-to-fine detection (``coarse_scale``): SIFT on the half-resolution frame, KLT refinement
at full resolution, the full-resolution pipeline as the fallback. Accuracy against the full path
on seeded synthetic frames, the fallback, determinism. Speed is the benchmark's business
(``labarm bench vision``), not asserted here."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labarm.errors import InputError
from labarm.lie import rotation_distance
from labarm.vision import PlanarPoseEstimator, corner_error_px
from labarm.vision.synthetic import SceneGenerator, SceneOptions, look_at_pose, object_homography, photo, procedural_texture

SIZE = (0.18, 0.12)


@pytest.fixture(scope="module")
def label():
    return procedural_texture(np.random.default_rng(3), 300, 300)


def _gen(template, label, seed, **opts):
    o = SceneOptions(**{"p_absent": 0.0, "p_occluder": 0.0, "n_distractors": (0, 1), **opts})
    return SceneGenerator({"cat": (template, SIZE), "label": (label, (0.12, 0.12))}, np.random.default_rng(seed),
                          backgrounds=[photo("coffee"), photo("hubble_deep_field")], options=o)


def _errors(T, T_true):
    return float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])), math.degrees(rotation_distance(T[:3, :3], T_true[:3, :3]))


def _coarse_kept(r) -> bool:
    """The estimate came from the coarse pass (refined), not from the full-resolution fallback."""
    return "refine" in r.timings_s and "coarse" not in r.timings_s


@pytest.fixture(scope="module")
def pair(template):
    gen = _gen(template, procedural_texture(np.random.default_rng(3), 300, 300), 11)
    return (PlanarPoseEstimator(template, SIZE, gen.K, name="cat", coarse_scale=0.5),
            PlanarPoseEstimator(template, SIZE, gen.K, name="cat", coarse_scale=0.0), gen.K)


def test_coarse_path_pose_matches_full_path(template, label, pair):
    """On 10 seeded frames within 0.8 m: the coarse path is taken on most of them, and its poses
    are within the full path's accuracy bounds (mean ≤ 0.45 mm / 0.12°, as the full path's test)
    and within 1 mm / 0.3° of the full path's pose."""
    coarse, full, _ = pair
    gen = _gen(template, label, 7)
    pe, re, kept = [], [], 0
    pe_full = []
    for _ in range(10):
        f = gen.frame("cat", present=True)
        while f.T_cam_obj[2, 3] > 0.8 or f.visible_fraction < 0.6:
            f = gen.frame("cat", present=True)
        a, b = coarse.estimate(f.rgb, f.depth_m), full.estimate(f.rgb, f.depth_m)
        assert a.found and b.found, (a.reason, b.reason)
        assert "refine" not in b.timings_s  # the full path never takes the coarse route
        kept += _coarse_kept(a)
        p, r = _errors(a.T_cam_obj, f.T_cam_obj)
        pe.append(p)
        re.append(r)
        pe_full.append(_errors(b.T_cam_obj, f.T_cam_obj)[0])
        d_p, d_r = _errors(a.T_cam_obj, b.T_cam_obj)
        assert d_p < 0.001 and d_r < 0.3, (d_p, d_r)
    assert kept >= 8, kept
    assert np.mean(pe) < 0.00045 and np.mean(re) < 0.12, (np.mean(pe), np.mean(re))
    assert np.mean(pe) <= np.mean(pe_full) + 0.0001, (np.mean(pe), np.mean(pe_full))


@pytest.mark.parametrize("tilt_deg", [45, 62])
def test_coarse_refinement_corner_accuracy(template, pair, tilt_deg):
    """Known views without noise: the refined homography maps the template's corners within
    0.5 px of the truth (KLT at full resolution, not the half-resolution SIFT keypoints); 62° is
    foreshortened beyond ``rectify_min_tilt`` and refined in the rectified template frame."""
    from labarm.vision.pose import _foreshortening

    coarse, _, K = pair
    T = look_at_pose([0.0, 0.0, 0.55], math.radians(tilt_deg), math.radians(20), math.radians(10))
    H = object_homography(K.K, T, (360, 240), SIZE)
    assert (_foreshortening(H, (360, 240)) > coarse.options.rectify_min_tilt) == (tilt_deg > 50)
    bg = photo("hubble_deep_field")
    bg = cv2.resize(bg, (640, 480))
    img = cv2.warpPerspective(template, H, (640, 480))
    mask = cv2.warpPerspective(np.ones(template.shape[:2], np.uint8), H, (640, 480)) > 0
    img = np.where(mask[..., None], img, bg).astype(np.uint8)
    r = coarse.estimate(img, None)
    assert r.found and _coarse_kept(r), r.reason
    assert corner_error_px(r.H, H, 360, 240) < 0.5


def test_coarse_failure_falls_back_to_full_resolution(template, label, pair):
    """A coarse pass that cannot pass its gate (coarse_min_inliers beyond any match count) falls
    back: the estimate is the full path's, bit for bit, with the coarse time recorded. And a
    naturally failing coarse pass (a small, far view in the seeded frames) still gives a correct pose."""
    _, full, K = pair
    never = PlanarPoseEstimator(template, SIZE, K, name="cat", coarse_scale=0.5, coarse_min_inliers=100_000)
    gen = _gen(template, label, 5)
    f = gen.frame("cat", present=True)
    a, b = never.estimate(f.rgb, f.depth_m), full.estimate(f.rgb, f.depth_m)
    assert a.found and "coarse" in a.timings_s and "refine" not in a.timings_s
    assert np.array_equal(a.T_cam_obj, b.T_cam_obj) and np.array_equal(a.H, b.H)
    # a small view: 8 cm wide at 0.5–0.7 m is 30–45 px at half resolution, too few coarse matches
    small = PlanarPoseEstimator(template, (0.08, 0.0533), K, name="cat", coarse_scale=0.5)
    gen2 = SceneGenerator({"cat": (template, (0.08, 0.0533))}, np.random.default_rng(2),
                          backgrounds=[photo("coffee")], options=SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 0)))
    fell_back = 0
    for z, tilt in ((0.5, 15), (0.6, 45), (0.7, 15), (0.7, 45)):
        f = gen2.frame("cat", T_cam_obj=look_at_pose([0.0, 0.0, z], math.radians(tilt), 0.0, 0.0), present=True)
        r = small.estimate(f.rgb, f.depth_m)
        if "coarse" in r.timings_s:
            fell_back += 1
            assert r.found, r.reason
            p, ang = _errors(r.T_cam_obj, f.T_cam_obj)
            assert p < 0.005 and ang < 3.0, (z, p, ang)
    assert fell_back >= 3


def test_coarse_path_is_deterministic(template, label, pair):
    """Two estimators built separately give bit-identical estimates on the same frames."""
    coarse, _, K = pair
    other = PlanarPoseEstimator(template, SIZE, K, name="cat", coarse_scale=0.5)
    gen = _gen(template, label, 9)
    for _ in range(4):
        f = gen.frame("cat", present=True)
        a, b = coarse.estimate(f.rgb, f.depth_m), other.estimate(f.rgb, f.depth_m)
        assert a.found == b.found and a.reason == b.reason
        if a.found:
            assert np.array_equal(a.T_cam_obj, b.T_cam_obj) and np.array_equal(a.H, b.H)
            assert np.array_equal(a.inlier_image_px, b.inlier_image_px)
        c = coarse.estimate(f.rgb, f.depth_m)  # and the same estimator twice
        assert (not a.found) or np.array_equal(a.T_cam_obj, c.T_cam_obj)


@pytest.mark.parametrize("bad", [dict(coarse_scale=1.0), dict(coarse_scale=0.1), dict(coarse_scale=-0.5),
                                 dict(refine_points=4), dict(coarse_min_inliers=3), dict(refine_iters=0)])
def test_coarse_options_are_checked(template, pair, bad):
    with pytest.raises(InputError):
        PlanarPoseEstimator(template, SIZE, pair[2], **bad)


# -- the on-disk template cache ----------------------------------------------------------------
def test_template_cache_second_build_skips_extraction_and_is_identical(template, label, monkeypatch, tmp_path):
    """The second estimator of a template loads its features from the cache (the affine-view
    extraction is not run: it would raise here) and gives bit-identical estimates."""
    from labarm.vision import pose as pose_mod

    monkeypatch.setenv("LABARM_CACHE_DIR", str(tmp_path))
    gen = _gen(template, label, 13)
    first = PlanarPoseEstimator(template, SIZE, gen.K, coarse_scale=0.5)
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def boom(*a, **k):
        raise AssertionError("affine views extracted although cached")

    monkeypatch.setattr(pose_mod, "detect_affine", boom)
    second = PlanarPoseEstimator(template, SIZE, gen.K, coarse_scale=0.5)
    assert np.array_equal(first.features.desc, second.features.desc)
    assert np.array_equal(first.features.xy, second.features.xy)
    f = gen.frame("cat", present=True)
    a, b = first.estimate(f.rgb, f.depth_m), second.estimate(f.rgb, f.depth_m)
    assert a.found and np.array_equal(a.T_cam_obj, b.T_cam_obj)
    # other extraction options → another key → extracted again (boom)
    with pytest.raises(AssertionError, match="extracted although cached"):
        PlanarPoseEstimator(template, SIZE, gen.K, affine_tilts=(2.0,))


def test_template_cache_survives_a_corrupt_file(template, monkeypatch, tmp_path):
    """A truncated or garbage cache entry is ignored and rewritten; the features equal a fresh
    extraction's."""
    monkeypatch.setenv("LABARM_CACHE_DIR", str(tmp_path))
    K = _gen(template, template, 1).K
    fresh = PlanarPoseEstimator(template, SIZE, K, template_cache=False)
    assert not list(tmp_path.glob("*.npz"))
    PlanarPoseEstimator(template, SIZE, K)
    (entry,) = tmp_path.glob("*.npz")
    for damage in (entry.read_bytes()[:1000], b"not a zip file"):
        entry.write_bytes(damage)
        again = PlanarPoseEstimator(template, SIZE, K)
        assert np.array_equal(again.features.desc, fresh.features.desc)
        assert entry.stat().st_size > 100_000  # rewritten whole


def test_template_cache_off(template, monkeypatch, tmp_path):
    monkeypatch.setenv("LABARM_CACHE_DIR", "off")
    from labarm.vision.features import cache_dir

    assert cache_dir() is None
    PlanarPoseEstimator(template, SIZE, _gen(template, template, 1).K)
    monkeypatch.setenv("LABARM_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"


# -- defaults, determinism across builds, cheaper affine views ---------------------------------
def test_coarse_to_fine_is_the_default(template, label):
    """A default estimator takes the coarse route on a plain frontal view (issue 17: the fast
    path is the default), with the full path's accuracy bound."""
    gen = _gen(template, label, 21)
    est = PlanarPoseEstimator(template, SIZE, gen.K, name="cat")
    assert est.options.coarse_scale == 0.5
    f = gen.frame("cat", T_cam_obj=look_at_pose([0.0, 0.0, 0.5], 0.2, 0.1, 0.3), present=True)
    r = est.estimate(f.rgb, f.depth_m)
    assert r.found and r.ok and _coarse_kept(r), r.reason
    pe, re = _errors(r.T_cam_obj, f.T_cam_obj)
    assert pe < 0.002 and re < 0.5, (pe, re)


def test_builds_without_the_cache_are_bit_identical(template, label):
    """Two estimators extracted from scratch (no cache) hold identical features and give
    bit-identical estimates: the extraction, FLANN's kd-trees (seeded) and the robust fits are
    deterministic."""
    gen = _gen(template, label, 23)
    a = PlanarPoseEstimator(template, SIZE, gen.K, name="cat", template_cache=False)
    b = PlanarPoseEstimator(template, SIZE, gen.K, name="cat", template_cache=False)
    for x, y in ((a.features, b.features), (a.base_features, b.base_features)):
        assert np.array_equal(x.xy, y.xy) and np.array_equal(x.desc, y.desc) and np.array_equal(x.size, y.size)
    n_found = 0
    for _ in range(3):
        f = gen.frame("cat", present=True)
        ra, rb = a.estimate(f.rgb, f.depth_m), b.estimate(f.rgb, f.depth_m)
        assert ra.found == rb.found and ra.reason == rb.reason
        if ra.found:
            n_found += 1
            assert np.array_equal(ra.T_cam_obj, rb.T_cam_obj) and np.array_equal(ra.H, rb.H)
    assert n_found >= 2


def test_affine_views_at_reduced_scale(template):
    """``affine_scale=0.5``: the simulated views come from the half-size template, their keypoints
    in the template's pixels (inside it, about as many per unit area as a quarter of the
    full-size views'), and a 60° view is still matched with a sub-pixel homography."""
    K = _gen(template, template, 1).K
    full = PlanarPoseEstimator(template, SIZE, K, pose_method="pnp", template_cache=False, coarse_scale=0.0)
    half = PlanarPoseEstimator(template, SIZE, K, pose_method="pnp", template_cache=False, coarse_scale=0.0,
                               affine_scale=0.5)
    n_views_full = len(full.features) - len(full.base_features)
    n_views_half = len(half.features) - len(half.base_features)
    assert 0.15 * n_views_full < n_views_half < 0.6 * n_views_full
    xy = half.features.xy
    assert xy.min() >= -0.5 and xy[:, 0].max() <= 360 - 0.5 and xy[:, 1].max() <= 240 - 0.5
    T = look_at_pose([0.0, 0.0, 0.5], math.radians(60.0), math.radians(20), math.radians(10))
    H = object_homography(K.K, T, (360, 240), SIZE)
    bg = cv2.resize(photo("hubble_deep_field"), (640, 480))
    mask = cv2.warpPerspective(np.ones(template.shape[:2], np.uint8), H, (640, 480)) > 0
    img = np.where(mask[..., None], cv2.warpPerspective(template, H, (640, 480)), bg).astype(np.uint8)
    r = half.estimate(img, None)
    assert r.found, r.reason
    assert corner_error_px(r.H, H, 360, 240) < 1.0
    with pytest.raises(InputError, match="affine_scale"):
        PlanarPoseEstimator(template, SIZE, K, affine_scale=0.05)
