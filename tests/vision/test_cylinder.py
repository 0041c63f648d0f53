"""labarm.vision.cylinder against ground truth on LabSim (MuJoCo) renders of the labelled reagent
bottle on the bench; frames without it; bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labarm.data import builtin_texture
from labarm.errors import InputError
from labarm.lie import rotation_distance
from labarm.vision.cylinder import CylinderDetector
from labarm.vision.synthetic import default_intrinsics
from tests.vision.conftest import labware_views

LABEL = (0.075, 0.07)


@pytest.fixture(scope="module")
def views():
    return labware_views("bottle", (0.3, 0.55), 3)


def _errors_on_renders(views, det, what):
    """(position m, rotation °, fitted radius m, axis · true axis) per view with the object in view
    and unoccluded; asserts nothing is found on the views without it."""
    out = []
    for v in views:
        r = det.estimate(v["rgb"], v["depth"])
        T = v["T_cam_obj"]
        if T is None:
            assert not r.found, f"a {what} found where there is none"
            continue
        if v["visible"] < 0.9:  # occluded by other labware or cut by the image border
            continue
        assert r.found, r.reason
        pe = float(np.linalg.norm(r.T_cam_obj[:3, 3] - T[:3, 3]))
        re = math.degrees(float(rotation_distance(r.T_cam_obj[:3, :3], T[:3, :3])))
        out.append((pe, re, r.radius_m, abs(float(r.axis_cam @ T[:3, 1])), T[2, 3]))
    assert len(out) >= 6
    return out


def test_bottle_pose_on_labsim_renders(views):
    det = CylinderDetector(builtin_texture("reagent_label"), LABEL, views[0]["K"], radius_m=0.0225)
    for pe, re, radius, axis_dot, z in _errors_on_renders(views, det, "bottle"):
        # measured at 0.3–0.55 m (8 views): ≤ 0.13 mm, ≤ 0.42° (the rotation about the axis: the
        # label's angle is arc offset / 22.5 mm radius); asserted ×2–3
        assert pe < 0.4e-3 and re < 1.0, (pe, re, z)
        assert abs(radius - 0.0225) < 1.5e-3  # fitted radius
        assert axis_dot > math.cos(math.radians(1.0))


def test_vial_pose_on_labsim_renders():
    """The 25 mm vial (labware.toml) on the bench among the other labware, the 45 mm bottle with the
    same label among them; frames without the vial."""
    views = labware_views("vial", (0.3, 0.55), 3)
    det = CylinderDetector(builtin_texture("reagent_label"), (0.032, 0.03), views[0]["K"], radius_m=0.0125)
    for pe, re, radius, axis_dot, z in _errors_on_renders(views, det, "vial"):
        # measured at 0.3–0.55 m (8 views): ≤ 0.13 mm, ≤ 0.72° (0.1 mm of label offset along the
        # arc is 0.45° on the label's 12.7 mm radius), radius within 0.31 mm, axis ≤ 0.62°; asserted ×1.7–3
        assert pe < 0.4e-3 and re < 1.25, (pe, re, z)
        assert abs(radius - 0.0125) < 1.0e-3
        assert axis_dot > math.cos(math.radians(1.5))


def test_a_body_larger_than_declared_is_rejected(views):
    """The 45 mm bottle seen by a detector declared for a 40 mm one (12.5 % over; in the labware
    benchmark correct fits ran 12 % under to 1.2 % over the declared radius, the two wrong vial
    detections 13 % and 21 % over): rejected with the reason; without the check it is found."""
    checked = CylinderDetector(builtin_texture("reagent_label"), LABEL, views[0]["K"], radius_m=0.020)
    unchecked = CylinderDetector(builtin_texture("reagent_label"), LABEL, views[0]["K"], radius_m=0.020, max_radius_excess=None)
    seen = 0
    for v in views:
        if v["T_cam_obj"] is None or v["visible"] < 0.9:
            continue
        r = checked.estimate(v["rgb"], v["depth"])
        assert not r.found and "larger than declared" in r.reason, r.reason
        seen += unchecked.estimate(v["rgb"], v["depth"]).found
    assert seen >= 6


def test_bad_frames_give_reasons():
    det = CylinderDetector(builtin_texture("reagent_label"), LABEL, default_intrinsics(), radius_m=0.0225)
    rgb = np.full((480, 640, 3), 128, np.uint8)
    assert "needs a depth image" in det.estimate(rgb, None).reason
    assert not det.estimate(np.zeros((0, 0, 3), np.uint8)).found
    assert "intrinsics are for 640×480" in det.estimate(np.zeros((240, 320, 3), np.uint8)).reason
    assert "differs from the RGB image" in det.estimate(rgb, np.zeros((10, 10), np.float32)).reason
    assert "too few valid depth" in det.estimate(rgb, np.zeros((480, 640), np.float32)).reason
    r = det.estimate(rgb, np.full((480, 640), 0.6, np.float32))
    assert not r.found and "no cylinder" in r.reason


def test_caller_mistakes_raise():
    K = default_intrinsics()
    lab = builtin_texture("reagent_label")
    with pytest.raises(InputError, match="label_size_m"):
        CylinderDetector(lab, (0.0, 0.07), K)
    with pytest.raises(InputError, match="radius_m"):
        CylinderDetector(lab, LABEL, K, radius_m=-1)
    with pytest.raises(InputError, match="uniform"):
        CylinderDetector(np.zeros((60, 60, 3), np.uint8), LABEL, K)
    with pytest.raises(InputError, match="radius_range_m"):
        CylinderDetector(lab, LABEL, K, radius_range_m=(0.03, 0.01))


def _visible_cylinder(rng, centre, radius, height, step=0.001, noise=0.0005):
    """Points and outward normals of the half of an upright (camera −y) cylinder facing a camera at
    the origin, on a ``step`` grid, with ``noise`` along the viewing ray."""
    c = np.asarray(centre, float)
    tocam = -c * np.array([1.0, 0.0, 1.0])
    phi0 = math.atan2(tocam[2], tocam[0])
    ph = np.arange(-80, 81, math.degrees(step / radius)) * math.pi / 180 + phi0
    ys = np.arange(-height / 2, height / 2, step)
    ph, ys = np.meshgrid(ph, ys)
    Nrm = np.stack([np.cos(ph), np.zeros_like(ph), np.sin(ph)], -1).reshape(-1, 3)
    P = c + radius * Nrm + np.stack([np.zeros_like(ys), ys, np.zeros_like(ys)], -1).reshape(-1, 3)
    P *= 1 + noise * rng.standard_normal((len(P), 1)) / np.linalg.norm(P, axis=1, keepdims=True)
    return P, Nrm


def test_fit_cylinders_finds_a_vial_beside_a_bottle():
    """A 25 mm vial beside a bigger, nearer 45 mm bottle: the bottle's surface holds a 12.5 mm
    cylinder patch within the fit tolerance (the one model of the single fit); its free-radius refit
    shows the bigger body, and the second search finds the vial."""
    from labarm.vision.cylinder import fit_cylinders

    rng = np.random.default_rng(0)
    Pb, Nb = _visible_cylinder(rng, (-0.06, 0.0, 0.35), 0.0225, 0.12, step=0.0006)  # 21200 points
    Pv, Nv = _visible_cylinder(rng, (0.05, 0.02, 0.45), 0.0125, 0.08, step=0.0025)  # 480
    P, N = np.vstack([Pb, Pv]), np.vstack([Nb, Nv])
    up = np.array([0.0, -1.0, 0.0])
    fits = fit_cylinders(P, N, rng, (0.0094, 0.0156), axis_prior=up)
    assert fits
    vial = [f for f in fits if np.linalg.norm(np.cross(f[1] - np.array([0.05, 0.02, 0.45]), f[0])) < 0.002]
    assert vial, [f[1] for f in fits]
    a, c, r, inl, rms, shell = vial[0]
    # measured: radius within 0.05 mm, no shell points; asserted 1 mm and < 5 % of the inliers
    assert abs(r - 0.0125) < 1e-3 and shell < 0.05 * inl.sum()
    # the first fit is a 15.5 mm patch of the bottle; refitted with its radius free it is the
    # bottle (measured 21.3 mm on its patch): taken out whole, no model, and listed last with that
    # radius so that a caller can say a bigger body was seen
    assert fits[0] is vial[0]
    bottle = [f for f in fits if f is not vial[0]]
    assert len(bottle) == 1 and bottle[0] is fits[-1]
    assert 0.020 < bottle[0][2] < 0.0235 and np.linalg.norm(np.cross(bottle[0][1] - np.array([-0.06, 0.0, 0.35]), up)) < 0.002


def test_upright_hypotheses_need_no_normals():
    """A 25 mm vial 0.8 m away whose normals are noise (as at 0.8 m, where the depth noise turns
    neighbouring points' normals by tens of degrees): with the bench normal as the axis prior the
    three-point hypotheses find it; the normal-pair hypotheses alone do not."""
    from labarm.vision.cylinder import _prior_hypotheses, fit_cylinders

    rng = np.random.default_rng(1)
    centre = np.array([0.05, 0.02, 0.80])
    P, _ = _visible_cylinder(rng, centre, 0.0125, 0.08, step=0.0013, noise=0.0004)
    N = rng.standard_normal(P.shape)
    N[:, 2] = -np.abs(N[:, 2]) - 0.5  # toward the camera, any direction
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    up = np.array([0.0, -1.0, 0.0])
    # the hypotheses themselves: circles through three points, along the prior, within the radius range
    from scipy.spatial import cKDTree
    A, C, R = _prior_hypotheses(P, np.arange(len(P)), cKDTree(P), rng, 400, up, 0.0094, 0.0133)
    assert len(R) > 20 and np.all((R >= 0.0094) & (R <= 0.0133)) and np.allclose(A, up)
    off = np.linalg.norm(np.cross(C - centre, up), axis=1)
    assert np.median(off) < 0.004  # most are near the axis (measured median 1.4 mm)
    fits = fit_cylinders(P, N, np.random.default_rng(2), (0.0094, 0.0133), axis_prior=up, shell=0.0)
    assert fits and np.linalg.norm(np.cross(fits[0][1] - centre, up)) < 0.0015, [f[1] for f in fits]
    # the pair hypotheses need the normals: with these, nothing near the vial
    from labarm.vision.cylinder import fit_cylinder
    pair_only = fit_cylinder(P, N, np.random.default_rng(2), (0.0094, 0.0133), axis_prior=None)
    assert pair_only is None or np.linalg.norm(np.cross(pair_only[1] - centre, pair_only[0])) > 0.003


def _shaded_label_view(label, t, pad, theta, light, body=200.0, sigma_px=2.0, up=4):
    """An unwrapped view rendered independently of the detector's model: the sharp label (uint8)
    on a bare body of level ``body``, at offset t (label px = view px + t, in steps of 1/up px),
    under Lambert light ``0.35 + 0.65·max(0, cos(θ − light))``, blurred by ``sigma_px`` view px,
    all at ``up``× resolution and then area-averaged to view pixels."""
    import cv2

    lh, lw = label.shape
    nh, nw = lh + 2 * pad, lw + 2 * pad
    big = np.full((nh * up, nw * up), body, np.float64)
    L = cv2.resize(label.astype(np.float64), (lw * up, lh * up), interpolation=cv2.INTER_NEAREST)
    x0, y0 = int(round(-t[0] * up)), int(round(-t[1] * up))  # label px 0 at view px −t
    big[y0:y0 + lh * up, x0:x0 + lw * up] = L
    th = np.interp((np.arange(nw * up) + 0.5) / up - 0.5, np.arange(nw), theta)
    big *= (0.35 + 0.65 * np.maximum(0.0, np.cos(th - light)))[None, :]
    big = cv2.GaussianBlur(big, (0, 0), sigma_px * up)
    return cv2.resize(big, (nw, nh), interpolation=cv2.INTER_AREA).astype(np.float32)


def test_edge_alignment_is_unbiased_where_ecc_is_not():
    """The label's offset on an unwrapped view with a side light and a blur that mixes the label's
    dark top band with the light body (a far vial), one light's terminator (−1.2 rad) on the
    visible side: the edge model with its shading basis finds the offset within 0.06 px, without a
    common bias; ECC alone is off by more (measured: edge ≤ 0.03 px, ECC 0.2–0.7 px; with only the
    first harmonics of θ the terminator's case was 0.20 px off). The view comes from an
    independent renderer (area sampling at 4×)."""
    det = CylinderDetector(builtin_texture("reagent_label"), (0.032, 0.03), default_intrinsics(), radius_m=0.0125)
    lw, lh = det.label_px
    pad = 20
    nw = lw + 2 * pad
    theta = ((np.arange(nw) + 0.5) / nw - 0.5) * math.radians(140.0)
    sig = 2.0
    import cv2

    errs, ecc_errs = [], []
    for t_true, light in (((1.25, -0.5), 0.9), ((-2.0, 1.75), -0.8), ((0.5, 0.25), 0.4), ((-0.75, -1.25), -1.2)):
        view = _shaded_label_view(det.label, np.array(t_true) - pad, pad, theta, light, sigma_px=sig)
        surf = np.ones(view.shape, bool)
        start = np.array(t_true) - pad + 0.6  # a start as the ECC stage leaves it (within a px)
        t_e, score = det._align_edges(cv2.GaussianBlur(view, (0, 0), 0.8), surf, start, math.hypot(0.8, sig), theta=theta)
        assert t_e is not None and score > 0.9, score
        errs.append(t_e - (np.array(t_true) - pad))
        lab_f = cv2.GaussianBlur(det.label, (0, 0), math.hypot(0.8, sig)).astype(np.float32)
        t_c, rho, _ = det._ecc(cv2.GaussianBlur(view, (0, 0), 0.8), surf, start, lab_f)
        ecc_errs.append(t_c - (np.array(t_true) - pad))
    errs, ecc_errs = np.array(errs), np.array(ecc_errs)
    assert np.abs(errs).max() < 0.06, errs
    assert np.abs(errs.mean(0)).max() < 0.03
    assert np.abs(ecc_errs).max() > 2 * np.abs(errs).max(), (ecc_errs, errs)


def test_circle_refits_match_scipy_soft_l1():
    """The centre (fixed radius) and centre + radius (free) refits are Gauss-Newton with soft-L1
    weights; scipy's ``least_squares(loss="soft_l1", f_scale=0.7 mm)`` on the same residuals is
    the oracle: the same optimum on 30 noisy half-cylinders with 5 % outliers (measured ≤ 2e-8 m)."""
    from scipy.optimize import least_squares

    from labarm.vision.cylinder import _basis, _cyl_residual, _refit_fixed_axis, _refit_fixed_radius

    rng = np.random.default_rng(3)
    for _ in range(30):
        a = np.array([0.0, -1.0, 0.0]) + rng.normal(0, 0.02, 3)
        a /= np.linalg.norm(a)
        c = np.array([rng.uniform(-0.1, 0.1), 0.0, rng.uniform(0.3, 0.8)])
        r = rng.uniform(0.01, 0.03)
        e1, e2 = _basis(a)
        ph = rng.uniform(0.5 * math.pi, 1.5 * math.pi, 600)
        P = c + r * (np.cos(ph)[:, None] * e1 + np.sin(ph)[:, None] * e2) + rng.uniform(-0.04, 0.04, (600, 1)) * a
        P += rng.normal(0, 0.0008, P.shape)
        P[:30] += rng.normal(0, 0.01, (30, 3))
        c0 = c + rng.normal(0, 0.001, 3)
        def fixed(x, P=P, a=a, c0=c0, e1=e1, e2=e2, r=r):
            return _cyl_residual(P, a, c0 + x[0] * e1 + x[1] * e2, r)

        def free(x, P=P, a=a, c0=c0, e1=e1, e2=e2):
            return _cyl_residual(P, a, c0 + x[0] * e1 + x[1] * e2, x[2])

        tight = dict(loss="soft_l1", f_scale=0.0007, xtol=1e-12, ftol=1e-12, gtol=1e-12)
        ref1 = least_squares(fixed, np.zeros(2), **tight).x
        got1, _ = _refit_fixed_radius(P, a, c0, r)
        assert np.linalg.norm(np.cross(got1 - (c0 + ref1[0] * e1 + ref1[1] * e2), a)) < 2e-8
        ref2 = least_squares(free, np.array([0.0, 0.0, r]), **tight).x
        _, got2, r2, _ = _refit_fixed_axis(P, a, c0, r)
        assert np.linalg.norm(np.cross(got2 - (c0 + ref2[0] * e1 + ref2[1] * e2), a)) < 2e-8 and abs(r2 - ref2[2]) < 2e-8
