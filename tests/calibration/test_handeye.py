"""Hand-eye calibration against ground truth: rendered ChArUco views, noisy robot poses."""

from __future__ import annotations

import numpy as np
import pytest

from labarm import lie
from labarm.bench.calibration import X_SCENE, X_WRIST, Z_BENCH_BOARD, Z_FLANGE_BOARD
from labarm.calibration import DEFAULT_BOARD, BoardDetection, HandEyeView, calibrate_hand_eye, pose_difference, pose_diversity
from labarm.calibration.synthetic import hand_eye_views
from labarm.outcome import Status
from labarm.vision import Intrinsics, project

WRIST = Intrinsics(340.0, 340.0, 319.5, 239.5, 640, 480)
SCENE = Intrinsics(615.0, 615.0, 319.5, 239.5, 640, 480)


def _projected_view(F_true, X, Z, K, rng, name):
    """A view whose detection is the exact projection + 0.1 px noise (no rendering)."""
    C = lie.inverse(F_true @ X) @ Z
    pts = DEFAULT_BOARD.corners_board
    uv = project(K, lie.transform_points(C, pts)) + rng.normal(0, 0.1, (len(pts), 2))
    det = BoardDetection(Status.SUCCEEDED, "", np.arange(len(pts)), uv, pts, 17, (640, 480), name)
    return HandEyeView(F_true, det, name)


@pytest.mark.parametrize("seed", [0, 1])
def test_eye_in_hand_refined_beats_opencv(seed):
    rng = np.random.default_rng(seed)
    views, _ = hand_eye_views(DEFAULT_BOARD, WRIST, "eye_in_hand", X_WRIST, Z_BENCH_BOARD, 18, rng, distance_m=(0.2, 0.45))
    r = calibrate_hand_eye(views, WRIST, "eye_in_hand")
    assert r.ok, r.reason
    mm, deg = pose_difference(r.T, X_WRIST)
    # measured over 6 seeds (labarm bench calibration): mean 0.22 mm / 0.030°, worst 0.28 mm / 0.046°
    assert mm < 0.45 and deg < 0.06
    assert set(r.methods) >= {"tsai", "park", "horaud", "andreff", "daniilidis"}
    # per trial the refined position beats every OpenCV method (seeds 0-3); the rotation only on
    # average (bench: 0.030° vs Park's 0.044°; seed 1: 0.041° vs 0.018°), so it is not asserted per seed
    best_mm = min(pose_difference(T, X_WRIST)[0] for k, T in r.methods.items() if not k.startswith("rwhe"))
    assert mm < best_mm
    assert r.diversity.verdict == "good" and r.rms_px < 1.0 and r.std_mm > 0


def test_eye_to_hand_scene_camera():
    rng = np.random.default_rng(2)
    views, _ = hand_eye_views(DEFAULT_BOARD, SCENE, "eye_to_hand", X_SCENE, Z_FLANGE_BOARD, 18, rng, distance_m=(0.6, 1.0))
    r = calibrate_hand_eye(views, SCENE, "eye_to_hand")
    assert r.ok, r.reason
    mm, deg = pose_difference(r.T, X_SCENE)
    # measured over 6 seeds: mean 0.44 mm / 0.032°, worst 0.73 mm / 0.044°; OpenCV's best mean 3.5 mm / 0.14°
    assert mm < 1.0 and deg < 0.07
    best_mm = min(pose_difference(T, X_SCENE)[0] for k, T in r.methods.items() if not k.startswith("rwhe"))
    assert mm < best_mm
    assert pose_difference(r.T_target, Z_FLANGE_BOARD)[0] < 2.0


def test_wrong_robot_poses_are_dropped_with_the_reason():
    rng = np.random.default_rng(4)
    wrong = {3: (0.008, np.radians(0.5)), 11: (0.003, np.radians(2.0))}
    views, _ = hand_eye_views(DEFAULT_BOARD, WRIST, "eye_in_hand", X_WRIST, Z_BENCH_BOARD, 16, rng, wrong=wrong, occluded=(5, 9), distance_m=(0.2, 0.45))
    r = calibrate_hand_eye(views, WRIST, "eye_in_hand")
    assert r.ok, r.reason
    disagree = {n for n, why in r.dropped if "robot pose disagrees" in why}
    assert disagree == {"view_03", "view_11"}
    # view 9: the occluder hides all but 2 markers (dropped as not found); view 5: 8 corners, used
    assert dict(r.dropped).get("view_09", "").startswith("board not found")
    assert "view_05" in r.views and len(r.views) == 13
    mm, deg = pose_difference(r.T, X_WRIST)
    assert mm < 0.6 and deg < 0.07


def _ring_views(rng, n, axis_only=False, spread_deg=25.0):
    """Views around the board; ``axis_only``: rotations about the flange z only."""
    F0 = Z_BENCH_BOARD @ lie.make_transform(None, [0.105, 0.075, -0.35]) @ lie.inverse(X_WRIST)  # camera 35 cm in front of the board
    out = []
    for i in range(n):
        if axis_only:
            dR = lie.rot_z(np.radians(spread_deg) * (i / max(1, n - 1) - 0.5) * 2)
        else:
            dR = lie.so3_exp(rng.normal(0, np.radians(spread_deg), 3))
        F = lie.make_transform(F0[:3, :3] @ dR, F0[:3, 3] + rng.normal(0, 0.005, 3))
        out.append(_projected_view(F, X_WRIST, Z_BENCH_BOARD, WRIST, rng, f"r{i}"))
    return out


def test_degenerate_sets_are_refused_with_the_reason():
    rng = np.random.default_rng(5)
    few = calibrate_hand_eye(_ring_views(rng, 4), WRIST)
    assert few.status is Status.REFUSED and "too few views: 4" in few.reason
    similar = calibrate_hand_eye(_ring_views(rng, 10, spread_deg=1.0), WRIST)
    assert similar.status is Status.REFUSED and "views too similar" in similar.reason
    one_axis = calibrate_hand_eye(_ring_views(rng, 10, axis_only=True, spread_deg=40.0), WRIST)
    assert one_axis.status is Status.REFUSED and "one axis only" in one_axis.reason
    assert abs(abs(one_axis.diversity.main_axis[2]) - 1) < 1e-6
    good = calibrate_hand_eye(_ring_views(rng, 10, spread_deg=15.0), WRIST)
    assert good.ok, good.reason
    assert pose_difference(good.T, X_WRIST)[0] < 0.3  # exact robot poses, 0.1 px corners


def test_diversity_verdicts():
    rng = np.random.default_rng(6)
    F = [v.T_base_flange for v in _ring_views(rng, 12, spread_deg=20.0)]
    d = pose_diversity(F)
    assert d.verdict == "good" and d.axis_spread > 0.3 and d.max_angle_deg > 40
