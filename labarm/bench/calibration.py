"""``labarm bench calibration``: hand-eye on synthetic ChArUco views with exact ground truth,
labarm's refinement side by side with OpenCV's five ``calibrateHandEye`` methods and the two
``calibrateRobotWorldHandEye`` methods, on the same detections, over several seeds.

Each trial: ``--views`` views of a 7x5 ChArUco board (30 mm squares) rendered at 640×480
(labarm.calibration.synthetic: ray-cast, 2×2 supersampled, 1.5 grey-level noise), detected with
OpenCV's CharucoDetector; robot poses reported with ``--pose-noise-mm`` / ``--pose-noise-deg``
1-σ per axis. Errors are against the true mount (position mm, rotation deg); the table gives
the mean and the worst over the seeds and the ratio of each method's mean to labarm's.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from labarm import lie


def add_arguments(p) -> None:
    p.add_argument("--seeds", type=int, default=10, help="trials (default 10)")
    p.add_argument("--views", type=int, default=18, help="views per trial (default 18)")
    p.add_argument("--mode", choices=["eye_in_hand", "eye_to_hand", "both"], default="both", help="set-up (default both)")
    p.add_argument("--pose-noise-mm", type=float, default=0.2, help="robot pose noise, mm 1-σ per axis (default 0.2)")
    p.add_argument("--pose-noise-deg", type=float, default=0.02, help="robot pose noise, deg 1-σ per axis (default 0.02)")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")


# the true set-ups: the default scenario's wrist camera; a scene camera 1.1 m from the board
X_WRIST = lie.make_transform(lie.matrix_from_rpy(np.radians([0.0, -10.0, 0.0])), [0.07, 0.0, 0.115])
Z_BENCH_BOARD = lie.make_transform(lie.matrix_from_rpy(np.radians([180.0, 0.0, 90.0])), [0.6, 0.1, -0.1])
X_SCENE = lie.make_transform(lie.matrix_from_rpy(np.radians([-120.0, 0.0, -60.0])), [0.15, -0.40, 0.35])
Z_FLANGE_BOARD = lie.make_transform(lie.matrix_from_rpy(np.radians([0.0, 0.0, 90.0])), [0.0, 0.05, 0.16])


def trial(mode: str, seed: int, n_views: int, noise_m: float, noise_rad: float) -> dict:
    from labarm.calibration import DEFAULT_BOARD, calibrate_hand_eye, pose_difference
    from labarm.calibration.synthetic import hand_eye_views
    from labarm.vision import Intrinsics

    rng = np.random.default_rng(seed)
    if mode == "eye_in_hand":
        K, X, Z, dist = Intrinsics(340.0, 340.0, 319.5, 239.5, 640, 480), X_WRIST, Z_BENCH_BOARD, (0.2, 0.45)
    else:
        K, X, Z, dist = Intrinsics(615.0, 615.0, 319.5, 239.5, 640, 480), X_SCENE, Z_FLANGE_BOARD, (0.6, 1.0)
    views, _ = hand_eye_views(DEFAULT_BOARD, K, mode, X, Z, n_views, rng, pose_noise=(noise_m, noise_rad), distance_m=dist)
    r = calibrate_hand_eye(views, K, mode)
    row = {"mode": mode, "seed": seed, "status": r.status.value, "reason": r.reason}
    if r.ok:
        row["labarm"] = pose_difference(r.T, X)
        for name, T in r.methods.items():
            row[name] = pose_difference(T, X)
        row["spread"] = (r.method_spread_mm, r.method_spread_deg)
    return row


def run(args) -> int:
    from labarm.calibration.handeye import HAND_EYE_METHODS

    modes = ("eye_in_hand", "eye_to_hand") if args.mode == "both" else (args.mode,)
    rows = []
    for mode in modes:
        for s in range(args.seeds):
            print(f"[bench calibration] {mode} seed {s}", file=sys.stderr, flush=True)
            rows.append(trial(mode, s, args.views, args.pose_noise_mm / 1000, np.radians(args.pose_noise_deg)))
    names = ["labarm", *HAND_EYE_METHODS, "rwhe_shah", "rwhe_li"]
    summary = {}
    for mode in modes:
        ok = [r for r in rows if r["mode"] == mode and r["status"] == "succeeded"]
        summary[mode] = {"trials": len(ok)}
        for n in names:
            e = np.array([r[n] for r in ok if n in r])
            if len(e):
                summary[mode][n] = {"mean_mm": float(e[:, 0].mean()), "max_mm": float(e[:, 0].max()), "mean_deg": float(e[:, 1].mean()), "max_deg": float(e[:, 1].max())}
        best = min((n for n in HAND_EYE_METHODS if n in summary[mode]), key=lambda n: summary[mode][n]["mean_mm"], default=None)
        if best:
            la, b = summary[mode]["labarm"], summary[mode][best]
            best_deg = min((n for n in HAND_EYE_METHODS if n in summary[mode]), key=lambda n: summary[mode][n]["mean_deg"])
            summary[mode]["best_opencv_mm"], summary[mode]["best_opencv_deg"] = best, best_deg
            summary[mode]["beats_best"] = bool(la["mean_mm"] < b["mean_mm"] and la["mean_deg"] < summary[mode][best_deg]["mean_deg"])
    if args.json:
        print(json.dumps({"rows": rows, "summary": summary}, indent=2))
        return 0
    for mode in modes:
        s = summary[mode]
        print(f"\nhand-eye {mode}: {s['trials']} trials × {args.views} views, robot noise {args.pose_noise_mm} mm / {args.pose_noise_deg}° (1-σ per axis)")
        print(f"{'method':<12}{'mean mm':>9}{'max mm':>9}{'mean deg':>10}{'max deg':>9}{'mm / labarm':>13}{'deg / labarm':>14}")
        la = s.get("labarm")
        for n in names:
            if n not in s:
                continue
            m = s[n]
            ratio = f"{m['mean_mm'] / la['mean_mm']:13.2f}{m['mean_deg'] / la['mean_deg']:14.2f}" if la else ""
            print(f"{n:<12}{m['mean_mm']:9.3f}{m['max_mm']:9.3f}{m['mean_deg']:10.4f}{m['max_deg']:9.4f}{ratio}")
        if "beats_best" in s:
            print(f"labarm below the best OpenCV method (mm: {s['best_opencv_mm']}, deg: {s['best_opencv_deg']}): {'yes' if s['beats_best'] else 'NO'}")
    return 0 if all(summary[m].get("beats_best") for m in modes) else 1
