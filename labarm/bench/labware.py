"""``labarm bench labware``: per object kind (fiducial board, microplate, labelled bottle and vial), the
detector of ``labarm.vision`` on MuJoCo renders of the lab scene (LabSim, EGL/OSMesa) with exact
ground truth, beside the planar benchmark (``labarm bench vision``).

Views: per batch one scene (the default scenario's bench with the kind's object at a random
position and yaw on the bench, the other labware around it, lights scaled by a random gain)
and ``--views-per-scene`` cameras at random distances (``--dist``, default 0.3–0.8 m from the
object), azimuths (not from the arm's side, where its links would occlude the view) and
elevations looking at it, with a RealSense-like depth model (σ = 0.0015 z²
m, 1 mm units). A share ``--negatives`` of the scenes leave the object out (the cameras look at
where it would be): frames for precision. A detection is correct within 1 cm and 5°;
precision = correct / detections, recall = correct / frames with ≥ 90 % of the object's face in
the image and unoccluded (other labware stands around it); errors
(mean, p95, max) over the correct ones. The goals of issue 13: precision ≥ 99.5 %, recall ≥ 99 %,
position ≤ 2 mm, rotation ≤ 1°. For the fiducial board the plain choice (IPPE's lower
reprojection error, no depth) runs on the same frames.
"""

from __future__ import annotations

import json
import math
import sys
import time
import tomllib

import numpy as np

from labarm.tasks.log import to_jsonable

KINDS = ("fiducial", "microplate", "bottle", "vial")
DISTRACTORS = ("fiducial", "microplate", "bottle")  # the other labware placed around the target
CORRECT_POS_M = 0.01
CORRECT_ROT_DEG = 5.0
GOALS = {"precision": 0.995, "recall": 0.99, "pos_mm": 2.0, "rot_deg": 1.0}
BOARD_SIDE_M = 0.12
PLATE = (0.12776, 0.08548, 0.0144)
BOTTLE_R, BOTTLE_H = 0.0225, 0.12
BOTTLE_LABEL = (0.075, 0.07)
VIAL_R, VIAL_H = 0.0125, 0.08  # labarm/scenarios/labware.toml's vial
VIAL_LABEL = (0.032, 0.03)
CYLINDERS = {"bottle": ("reagent_bottle", BOTTLE_R, BOTTLE_H, BOTTLE_LABEL, [0.55, 0.33, 0.16, 1.0]),
             "vial": ("vial", VIAL_R, VIAL_H, VIAL_LABEL, [0.80, 0.86, 0.90, 1.0])}
BENCH_TOP_Z = 0.80
MIN_VISIBLE = 0.9  # recall counts views with ≥ 90 % of the face in the image and unoccluded


def add_arguments(p) -> None:
    p.add_argument("--kinds", default=",".join(KINDS), help=f"comma-separated kinds (default {','.join(KINDS)})")
    p.add_argument("--scenes", type=int, default=12, help="scenes per kind (default 12)")
    p.add_argument("--views-per-scene", type=int, default=10, help="camera views per scene (default 10)")
    p.add_argument("--negatives", type=float, default=0.25, help="share of scenes without the object (default 0.25)")
    p.add_argument("--dist", type=float, nargs=2, default=(0.3, 0.8), help="camera distance range in m (default 0.3 0.8)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    p.add_argument("--rows", metavar="FILE", help="write one JSON line per frame and method (scene, view, truth, result) to FILE")
    p.add_argument("--against", metavar="REV", help="bottle, vial: also run labarm/vision/cylinder.py as of git revision REV on the same "
                                                    "frames, interleaved with this code (a before/after on one set of frames, latency in one process)")


# -- scenes ---------------------------------------------------------------------------------------
def _base_dict() -> dict:
    from labarm.scenario import _scenarios_dir

    with open(_scenarios_dir() / "default.toml", "rb") as fh:
        return tomllib.load(fh)


def _object_entries(rng, kind: str, present: bool):
    """Scenario object entries: the target at a random bench pose (None when absent) + the others.
    → (entries, target name, target point (3,) world, target facing (3,) world or None)."""
    # target area: bench x 0.85–1.05, y −0.45–0.05 (clear of the shelf and of the arm at home)
    tx, ty = rng.uniform(0.88, 1.02), rng.uniform(-0.40, 0.0)
    yaw = rng.uniform(-math.pi, math.pi)
    if kind in CYLINDERS:  # the label faces away from the arm (cameras on the arm's side would look through it)
        yaw = rng.uniform(-math.pi / 3, math.pi / 3) + math.pi / 2
    entries = []
    facing = None
    if kind == "fiducial":
        name, target = "tag_board", np.array([tx, ty, BENCH_TOP_Z + 0.005])
        e = dict(name=name, kind="fiducial", shape="box", size=[BOARD_SIDE_M, BOARD_SIDE_M, 0.005],
                 xyz=target.tolist(), rpy_deg=[0.0, 0.0, math.degrees(yaw)], texture="builtin:apriltag_board_36h11",
                 rgba=[0.9, 0.9, 0.9, 1.0])
    elif kind == "microplate":
        name, target = "microplate", np.array([tx, ty, BENCH_TOP_Z + PLATE[2]])
        e = dict(name=name, kind="microplate", shape="box", size=list(PLATE), xyz=target.tolist(),
                 rpy_deg=[0.0, 0.0, math.degrees(yaw)], texture="builtin:microplate", rgba=[0.92, 0.92, 0.94, 1.0])
    else:
        name, radius, height, label, rgba = CYLINDERS[kind]
        n = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # label normal for rpy (90, 0, yaw)
        axis = np.array([tx, ty, BENCH_TOP_Z + height / 2])
        target = axis + radius * n
        facing = n
        e = dict(name=name, kind=kind, shape="cylinder", size=[radius, height], label_size=list(label),
                 xyz=target.tolist(), rpy_deg=[90.0, 0.0, math.degrees(yaw)], texture="builtin:reagent_label", rgba=rgba)
    if present:
        entries.append(e)
    # the other labware, 18–30 cm away in a random direction (distractors and negatives' content)
    others = [k for k in DISTRACTORS if k != kind]
    for k in others:
        a = rng.uniform(0, 2 * math.pi)
        r = rng.uniform(0.18, 0.3)
        p = np.array([np.clip(tx + r * math.cos(a), 0.68, 1.25), np.clip(ty + r * math.sin(a), -0.75, 0.2)])
        yw = math.degrees(rng.uniform(-math.pi, math.pi))
        if k == "fiducial":
            entries.append(dict(name="tag_board", kind="fiducial", shape="box", size=[BOARD_SIDE_M, BOARD_SIDE_M, 0.005],
                                xyz=[p[0], p[1], BENCH_TOP_Z + 0.005], rpy_deg=[0.0, 0.0, yw], texture="builtin:apriltag_board_36h11"))
        elif k == "microplate":
            entries.append(dict(name="microplate", kind="microplate", shape="box", size=list(PLATE),
                                xyz=[p[0], p[1], BENCH_TOP_Z + PLATE[2]], rpy_deg=[0.0, 0.0, yw], texture="builtin:microplate"))
        else:
            entries.append(dict(name="reagent_bottle", kind="bottle", shape="cylinder", size=[BOTTLE_R, BOTTLE_H],
                                label_size=list(BOTTLE_LABEL), xyz=[p[0], p[1], BENCH_TOP_Z + BOTTLE_H / 2],
                                rpy_deg=[90.0, 0.0, yw], texture="builtin:reagent_label"))
    return entries, name, target, facing


def _cameras(rng, kind, target, facing, n, dist):
    cams = []
    for i in range(n):
        d = rng.uniform(*dist)
        if kind in CYLINDERS:
            # around the label's normal: ±45° azimuth, 5–45° elevation (the label must face the camera)
            az0 = math.atan2(facing[1], facing[0])
            az, el = az0 + rng.uniform(-0.8, 0.8), math.radians(rng.uniform(5, 45))
        else:
            # azimuth within ±110° of +x: cameras not on the arm's side of the object (it would occlude)
            az, el = rng.uniform(-1.9, 1.9), math.radians(rng.uniform(35, 80))
        eye = target + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        look = target + rng.normal(0, 0.01, 3)
        cams.append(dict(name=f"v{i}", mount="world", xyz=eye.tolist(), look_at=look.tolist(), width=640, height=480,
                         fx=615.0, fy=615.0, cx=319.5, cy=239.5, depth_min_m=0.1, depth_max_m=4.0,
                         depth_noise_k=0.0015, depth_unit_m=0.001,
                         body_size=[0.002, 0.002, 0.002]))  # the other views' housings must not occlude
    return cams


def _visible_fraction(kind, T, depth, K) -> float:
    """Share of a grid on the object's face (the central ±30° of a label) inside the image whose
    rendered depth is the face's (within 1 cm): 1 = fully in view and unoccluded."""
    g = np.linspace(-0.45, 0.45, 9)
    if kind in CYLINDERS:
        _, radius, _, label, _ = CYLINDERS[kind]
        ph = np.radians(np.linspace(-30, 30, 9))
        a, b = np.meshgrid(ph, g * label[1])
        X = np.stack([radius * np.sin(a), b, radius * (np.cos(a) - 1.0)], -1).reshape(-1, 3)
    else:
        w, h = (BOARD_SIDE_M, BOARD_SIDE_M) if kind == "fiducial" else PLATE[:2]
        a, b = np.meshgrid(g * w, g * h)
        X = np.stack([a, b, np.zeros_like(a)], -1).reshape(-1, 3)
    P = X @ T[:3, :3].T + T[:3, 3]
    u = K.fx * P[:, 0] / P[:, 2] + K.cx
    v = K.fy * P[:, 1] / P[:, 2] + K.cy
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (ui >= 0) & (ui < K.width) & (vi >= 0) & (vi < K.height) & (P[:, 2] > 0)
    ok = np.zeros(len(P), bool)
    ok[inside] = np.abs(depth[vi[inside], ui[inside]] - P[inside, 2]) < 0.01
    return float(ok.mean())


def render_views(kind: str, n_scenes: int, views: int, negatives: float, dist, rng, progress=None):
    """Yield dicts (rgb, depth, K (Intrinsics), T_cam_obj or None, texture, scene, view) of
    LabSim renders for ``kind`` (see the module doc)."""
    from labarm.lie import inverse
    from labarm.scenario import _scenarios_dir, scenario_from_dict
    from labarm.sim import LabSim
    from labarm.vision import Intrinsics

    n_neg = int(round(negatives * n_scenes))
    present_flags = [True] * (n_scenes - n_neg) + [False] * n_neg
    for s, present in enumerate(present_flags):
        data = _base_dict()
        entries, name, target, facing = _object_entries(rng, kind, present)
        data["objects"] = entries
        data["stations"] = []
        data["cameras"] = _cameras(rng, kind, target, facing, views, dist)
        g = rng.uniform(0.6, 1.3)
        for light in data.get("lights", []):
            light["diffuse"] = [min(1.0, g * v) for v in light["diffuse"]]
        sc = scenario_from_dict(data, base_dir=_scenarios_dir())
        sim = LabSim(sc)
        try:
            tex = sim.object_texture(name) if present else None
            for c in sc.cameras:
                rgb, depth = sim.render(c.name)
                K = Intrinsics(c.fx, c.fy, c.cx, c.cy, c.width, c.height)
                T = inverse(sim.T_world_cam(c.name)) @ sim.T_world_obj(name) if present else None
                vis = _visible_fraction(kind, T, depth, K) if present else 0.0
                yield dict(rgb=rgb, depth=depth, K=K, T_cam_obj=T, texture=tex, scene=s, view=c.name, kind=kind, visible=vis)
        finally:
            sim.close()
        if progress:
            progress(f"{kind}: scene {s + 1}/{n_scenes} rendered")


# -- detectors ------------------------------------------------------------------------------------
def board_markers():
    """The declared markers of the ``apriltag_board_36h11`` texture on a BOARD_SIDE_M face."""
    from labarm.data import APRILTAG_BOARD_LAYOUT
    from labarm.lie import make_transform
    from labarm.vision.fiducials import Marker

    return [Marker(i, BOARD_SIDE_M / 3, make_transform(None, np.array([x * BOARD_SIDE_M, y * BOARD_SIDE_M, 0.0])))
            for i, x, y in APRILTAG_BOARD_LAYOUT]


def cylinder_module_at(rev: str):
    """``labarm/vision/cylinder.py`` as of git revision ``rev`` of the checkout this package runs
    from, imported as a module of its own (it imports the rest of labarm as it is now)."""
    import importlib.util
    import subprocess
    import tempfile
    from pathlib import Path

    from labarm.errors import InputError

    root = Path(__file__).resolve().parents[2]
    try:
        src = subprocess.run(["git", "show", f"{rev}:labarm/vision/cylinder.py"], cwd=root, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        why = getattr(exc, "stderr", "") or str(exc)
        raise InputError(f"--against {rev!r}: no labarm/vision/cylinder.py at that revision of {root} ({why.strip()})") from None
    name = f"_labarm_cylinder_at_{''.join(c if c.isalnum() else '_' for c in rev)}"
    with tempfile.TemporaryDirectory(prefix="labarm-against-") as tmp:  # removed once imported
        path = Path(tmp) / f"{name}.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses look their module up
        spec.loader.exec_module(mod)
    return mod


def make_detectors(kind: str, K, against: str | None = None):
    """{method name: object with .estimate(rgb, depth)} for ``kind`` on camera ``K``."""
    from labarm.data import builtin_texture
    from labarm.vision.cylinder import CylinderDetector
    from labarm.vision.fiducials import FiducialDetector
    from labarm.vision.microplate import MicroplateDetector

    if kind == "fiducial":
        return {"labarm": FiducialDetector(board_markers(), K, name="tag_board"),
                "single tag, depth": FiducialDetector(board_markers()[:1], K, name="tag0"),
                "plain IPPE (single tag)": FiducialDetector(board_markers()[:1], K, disambiguation="reprojection", refine="none")}
    if kind == "microplate":
        return {"labarm": MicroplateDetector(K, template_rgb=builtin_texture("microplate"), name="microplate"),
                "well grid template": MicroplateDetector(K, name="microplate")}
    name, radius, _, label, _ = CYLINDERS[kind]
    dets = {"labarm": CylinderDetector(builtin_texture("reagent_label"), label, K, radius_m=radius, name=name)}
    if against:
        dets[f"labarm @ {against}"] = cylinder_module_at(against).CylinderDetector(builtin_texture("reagent_label"), label, K, radius_m=radius, name=name)
    return dets


def cylinder_error_parts(T_est, T_true, radius_m: float) -> dict:
    """A cylinder pose's error in the parts that have different causes (frames of
    :mod:`labarm.vision.cylinder`: y along the axis, z radial out of the label's centre, the origin
    on the body's radius), all signed, about the true axis and its direction to the camera:
    tilt_deg (axis direction), axis_offset_mm (the estimated axis' offset sideways to the camera,
    + toward the label's right), axis_depth_mm (toward the camera), height_mm (the label's
    centre along the axis), spin_deg (the label's radial direction about the axis, + toward the
    right as seen), spin_true_axis_deg (the estimated label centre's angle about the *true* axis:
    the label's own part of the spin, without the axis offset's), psi_deg (the label's true angle
    from the direction to the camera) and elev_deg (the camera's elevation over the axis' normal
    plane). The camera is at the origin of both poses' frame."""
    a, z = T_true[:3, 1], T_true[:3, 2]
    c = T_true[:3, 3] - radius_m * z
    tocam = -c - (-c @ a) * a
    e1 = tocam / np.linalg.norm(tocam)
    e2 = np.cross(a, e1)
    ae, ze = T_est[:3, 1], T_est[:3, 2]
    ce = T_est[:3, 3] - radius_m * ze
    d = ce - c
    d = d - (d @ a) * a

    def about_axis(u):
        u = u - (u @ a) * a
        n = np.linalg.norm(u)
        return math.degrees(math.atan2(float(np.cross(z, u / n) @ a), float(z @ (u / n)))) if n > 0 else float("nan")

    return dict(tilt_deg=math.degrees(math.acos(float(np.clip(ae @ a, -1.0, 1.0)))), axis_offset_mm=1000 * float(d @ e2),
                axis_depth_mm=1000 * float(d @ e1), height_mm=1000 * float((T_est[:3, 3] - T_true[:3, 3]) @ a),
                spin_deg=about_axis(ze), spin_true_axis_deg=about_axis(T_est[:3, 3] - c),
                psi_deg=math.degrees(math.atan2(float(z @ e2), float(z @ e1))),
                elev_deg=math.degrees(math.asin(float(np.clip(-(c / np.linalg.norm(c)) @ a, -1.0, 1.0)))))


def _summarize(rows):
    det = [r for r in rows if r["found"]]
    tp = [r for r in det if r["correct"]]
    pos = [r for r in rows if r["present"] and r["in_view"]]
    out = dict(frames=len(rows), positives=len(pos), negatives=sum(1 for r in rows if not r["present"]), detections=len(det),
               false_positives=sum(1 for r in det if not r["present"]),
               occluded_or_cut=sum(1 for r in rows if r["present"] and not r["in_view"]),
               precision=len(tp) / len(det) if det else float("nan"),
               recall=sum(1 for r in pos if r["correct"]) / len(pos) if pos else float("nan"))
    for key, scale in (("pos", 1000.0), ("rot", 1.0)):
        v = np.array([r[f"{key}_err"] * scale for r in tp])
        out[f"{key}_mean"] = float(v.mean()) if len(v) else float("nan")
        out[f"{key}_p95"] = float(np.percentile(v, 95)) if len(v) else float("nan")
        out[f"{key}_max"] = float(v.max()) if len(v) else float("nan")
    lat = [r["latency_s"] for r in rows]
    out["latency_ms_median"] = 1000 * float(np.median(lat)) if lat else float("nan")
    return out


def run_kind(kind: str, args, rng, progress, rows_out=None) -> dict:
    from labarm.lie import rotation_distance

    rows: dict[str, list] = {}
    dets = None
    for i, v in enumerate(render_views(kind, args.scenes, args.views_per_scene, args.negatives, tuple(args.dist), rng, progress)):
        if dets is None:
            dets = make_detectors(kind, v["K"], getattr(args, "against", None) if kind in CYLINDERS else None)
        order = list(dets.items())
        for meth, det in (order if i % 2 == 0 else order[::-1]):  # interleaved: neither code always runs first
            t = time.perf_counter()
            r = det.estimate(v["rgb"], v["depth"])
            lat = time.perf_counter() - t
            T_true = v["T_cam_obj"]  # every method reports the object's frame (a single tag via its T_obj_marker)
            row = dict(present=T_true is not None, in_view=v["visible"] >= MIN_VISIBLE, found=bool(r.found), latency_s=lat, correct=False,
                       pos_err=float("nan"), rot_err=float("nan"), reason=r.reason,
                       z=float(T_true[2, 3]) if T_true is not None else float("nan"),
                       scene=v["scene"], view=v["view"], visible=v["visible"], confidence=float(r.confidence))
            for key in ("score", "label_matches", "radius_m", "inliers", "fit_rms_m"):  # the detector's own figures
                if hasattr(r, key):
                    row[key] = getattr(r, key)
            if r.found and T_true is not None:
                pe = float(np.linalg.norm(r.T_cam_obj[:3, 3] - T_true[:3, 3]))
                re = math.degrees(float(rotation_distance(r.T_cam_obj[:3, :3], T_true[:3, :3])))
                row.update(pos_err=pe, rot_err=re, correct=pe < CORRECT_POS_M and re < CORRECT_ROT_DEG)
                if kind in CYLINDERS:
                    row.update(cylinder_error_parts(r.T_cam_obj, T_true, CYLINDERS[kind][1]))
            elif T_true is not None and kind in CYLINDERS:
                row.update({k: v for k, v in cylinder_error_parts(T_true, T_true, CYLINDERS[kind][1]).items() if k in ("psi_deg", "elev_deg")})
            rows.setdefault(meth, []).append(row)
    if rows_out is not None:
        for m, rs in rows.items():
            for r in rs:
                rows_out.write(json.dumps(to_jsonable(dict(kind=kind, method=m, **r))) + "\n")
    out = {m: _summarize(rs) for m, rs in rows.items()}
    for m, rs in rows.items():
        misses = [r["reason"] or "wrong pose" for r in rs if r["present"] and r["in_view"] and not r["correct"]]
        out[m]["miss_reasons"] = sorted(set(misses))[:6]
    return out


def _fmt(x, nd=2):
    return "—" if not (isinstance(x, float) and math.isfinite(x)) else f"{x:.{nd}f}"


def run(args) -> int:
    def progress(msg):
        print(f"[bench labware] {msg}", file=sys.stderr, flush=True)

    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        print(f"--kinds: unknown {bad}; known: {list(KINDS)}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    result = {"args": {k: v for k, v in vars(args).items() if not k.startswith("_")}, "goals": GOALS}
    rows_out = open(args.rows, "w") if getattr(args, "rows", None) else None
    try:
        for k in kinds:
            result[k] = run_kind(k, args, rng, progress, rows_out)
    finally:
        if rows_out is not None:
            rows_out.close()
    if args.json:
        print(json.dumps(to_jsonable(result), indent=2, allow_nan=False))
        return 0
    print(f"\nLabSim renders 640×480, camera {args.dist[0]}–{args.dist[1]} m, depth σ = 0.0015 z² m + 1 mm units; "
          f"correct: < {CORRECT_POS_M * 1000:.0f} mm and < {CORRECT_ROT_DEG:.0f}°; goals: precision ≥ 99.5 %, recall ≥ 99 %, "
          "≤ 2 mm, ≤ 1°")
    print(f"{'kind':<11}{'method':<26}{'frames':>7}{'neg':>5}{'prec %':>8}{'rec %':>7}{'pos mm':>8}{'p95':>6}{'max':>6}"
          f"{'rot °':>7}{'p95':>6}{'max':>6}{'ms':>6}")
    for k in kinds:
        for m, s in result[k].items():
            print(f"{k:<11}{m:<26}{s['frames']:>7}{s['negatives']:>5}{_fmt(100 * s['precision'], 1):>8}{_fmt(100 * s['recall'], 1):>7}"
                  f"{_fmt(s['pos_mean']):>8}{_fmt(s['pos_p95']):>6}{_fmt(s['pos_max']):>6}{_fmt(s['rot_mean']):>7}"
                  f"{_fmt(s['rot_p95']):>6}{_fmt(s['rot_max']):>6}{_fmt(s['latency_ms_median'], 0):>6}")
            if s["miss_reasons"]:
                print(f"{'':<11}  misses: " + "; ".join(s["miss_reasons"]))
        ref = f"labarm @ {args.against}" if getattr(args, "against", None) else None
        if ref in result[k]:
            print(f"{'':<11}  latency median, this code / {args.against}: {result[k]['labarm']['latency_ms_median'] / result[k][ref]['latency_ms_median']:.2f}×")
    return 0
