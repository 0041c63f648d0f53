"""Homography stage against OpenCV and exact synthetic correspondences; degeneracy checks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labarm.errors import InputError
from labarm.vision import HOMOGRAPHY_METHODS, apply_homography, corner_error_px, find_homography, quad_reason
from labarm.vision.synthetic import default_intrinsics, look_at_pose, object_homography

K = default_intrinsics()


def _H(z, tilt, tdir, spin, u=320.0, v=240.0):
    p = np.array([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z])
    return object_homography(K.K, look_at_pose(p, tilt, tdir, spin), (300, 200), (0.15, 0.1))


poses = st.tuples(st.floats(0.3, 1.5), st.floats(0.0, math.radians(70)), st.floats(0, 2 * math.pi), st.floats(0, 2 * math.pi))


@given(poses, st.lists(st.tuples(st.floats(-50, 350), st.floats(-50, 250)), min_size=1, max_size=20))
def test_apply_homography_matches_perspective_transform(pose, pts):
    H = _H(*pose)
    P = np.array(pts)
    ref = cv2.perspectiveTransform(P.reshape(-1, 1, 2), H).reshape(-1, 2)
    np.testing.assert_allclose(apply_homography(H, P), ref, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("method", sorted(HOMOGRAPHY_METHODS))
def test_find_homography_recovers_truth_with_outliers(method, rng):
    H = _H(0.6, math.radians(40), 0.7, 1.1)
    src = rng.uniform([0, 0], [300, 200], (200, 2))
    dst = apply_homography(H, src) + rng.normal(0, 0.3, (200, 2))
    n_out = 20 if method == "lmeds" else 60  # LMedS breaks down above 50 % and is weak near it
    # outliers last: RHO and PROSAC assume correspondences sorted best first (as the estimator sorts them)
    dst[-n_out:] = rng.uniform([0, 0], [640, 480], (n_out, 2))
    Hest, mask = find_homography(src, dst, method, 3.0)
    assert Hest is not None
    assert mask[:-n_out].mean() > 0.9 and mask[-n_out:].mean() < 0.1
    assert corner_error_px(Hest, H, 300, 200) < 1.0


def test_find_homography_degenerate_inputs():
    H, mask = find_homography(np.zeros((3, 2)), np.zeros((3, 2)))
    assert H is None and not mask.any()
    for method in sorted(HOMOGRAPHY_METHODS):  # all coincident: no homography, no inliers (measured for every method)
        H, mask = find_homography(np.zeros((10, 2)), np.zeros((10, 2)), method)
        assert H is None and mask.shape == (10,) and mask.dtype == bool and not mask.any(), method
    with pytest.raises(InputError, match="shape"):
        find_homography(np.zeros((5, 2)), np.zeros((6, 2)))
    with pytest.raises(InputError, match="unknown"):
        find_homography(np.zeros((5, 2)), np.zeros((5, 2)), "magic")


@given(poses)
def test_quad_of_a_visible_plane_is_accepted(pose):
    H = _H(*pose)
    c = apply_homography(H, np.array([[-0.5, -0.5], [299.5, -0.5], [299.5, 199.5], [-0.5, 199.5]]))
    assert quad_reason(c, 1.5) == ""


def test_quad_rejections():
    ok = np.array([[0, 0], [100, 0], [100, 60], [0, 60]], float)
    assert quad_reason(ok, 100 / 60) == ""
    assert "self-intersecting" in quad_reason(ok[[0, 1, 3, 2]], 1.0)
    assert "not convex" in quad_reason(np.array([[0, 0], [100, 0], [30, 20], [0, 60]], float), 1.0)
    assert "mirrored" in quad_reason(ok[::-1], 1.0)
    assert "area" in quad_reason(ok / 20, 1.0)
    assert "collinear" in quad_reason(np.array([[0, 0], [100, 0], [200, 3], [0, 60]], float), 1.0)
    assert "acute" in quad_reason(np.array([[0, 0], [100, 0], [400, 60], [300, 60]], float), 2.0)
    assert "aspect" in quad_reason(np.array([[0, 0], [400, 0], [400, 60], [0, 60]], float), 1.0)
    assert "infinity" in quad_reason(np.array([[0, 0], [np.nan, 0], [1, 1], [0, 1]]), 1.0)
    assert "outside" in quad_reason(ok + [2000, 0], 100 / 60, image_size=(640, 480))


def test_corner_error_px():
    H = _H(0.5, 0.3, 0.2, 0.1)
    assert corner_error_px(H, H, 300, 200) == pytest.approx(0.0, abs=1e-9)
    T = np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]])
    assert corner_error_px(T @ H, H, 300, 200) == pytest.approx(2.0, abs=1e-9)
    assert corner_error_px(None, H, 300, 200) == float("inf")


def test_corner_error_px_is_projective():
    """Issue 11: a reference stored with a negative overall scale (leuven H1to5p has H[2, 2] < 0)
    scored a correct estimate as a failure (inf)."""
    H = _H(0.5, 0.3, 0.2, 0.1)
    T = np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]])
    for s in (-1.0, -3.7, 0.02, 250.0):
        assert corner_error_px(H, s * H, 300, 200) == pytest.approx(0.0, abs=1e-9)
        assert corner_error_px(s * H, H, 300, 200) == pytest.approx(0.0, abs=1e-9)
        assert corner_error_px(s * (T @ H), H, 300, 200) == pytest.approx(2.0, abs=1e-9)
        assert corner_error_px(T @ H, s * H, 300, 200) == pytest.approx(2.0, abs=1e-9)
    # Oxford graf H1to5p (800×640 images), stored negated the way leuven's H1to5p is
    graf5 = np.array([[6.2544644e-01, 5.7759174e-02, 2.2201217e+02], [2.2240536e-01, 1.1652147e+00, -2.5605611e+01],
                      [4.9212545e-04, -3.6542424e-05, 1.0000000e+00]])
    assert corner_error_px(graf5, -graf5, 800, 640) == pytest.approx(0.0, abs=1e-9)
    shifted = np.array([[1, 0, 0], [0, 1, 3.0], [0, 0, 1]]) @ graf5
    assert corner_error_px(shifted, -graf5, 800, 640) == pytest.approx(3.0, abs=1e-9)


def test_corner_error_px_corner_at_infinity_is_an_error_not_a_crash():
    H = _H(0.5, 0.3, 0.2, 0.1)
    # the line at infinity of H_bad passes through the template: w = 1 − x/150 is 0 at x = 150
    H_bad = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1 / 150, 0, 1.0]])
    assert corner_error_px(H_bad, H, 300, 200) == float("inf")
    H_inf = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1 / 299.5, 0, 1.0]])  # a right corner exactly at infinity
    assert corner_error_px(H_inf, H, 300, 200) == float("inf")
    assert corner_error_px(np.full((3, 3), np.nan), H, 300, 200) == float("inf")
    with pytest.raises(InputError, match="H_true: not finite, or maps a template corner to infinity"):
        corner_error_px(H, H_bad, 300, 200)
    with pytest.raises(InputError, match=r"H_est: expected a \(3, 3\) homography or None, got shape \(2, 3\)"):
        corner_error_px(H[:2], H, 300, 200)
