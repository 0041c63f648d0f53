"""``labarm bench demo``: the demo's goals (issue 7, item 4) over several seeds.

    labarm bench demo [--seeds 3] [--out DIR] [--quick] [--video] [--json]
    labarm bench demo --tracking [--speeds 0.05,0.15,0.30] [--leg-s 0.8] [--servo K=V,...] [--filter K=V,...] [--quick] [--json]

Each seed is a full run (its own folder DIR/seed-K with log, metrics and report). Seed 0 is
the default scene; every other seed moves the book on the bench (uniform ±3 cm along the
bench edge and ±2 cm in depth, standing turned by ±10° about the vertical) and seeds the
planner, so the RRT* path, the stand-off posture and everything after them change. Printed:
every goal per seed, the median, and how many seeds pass.

``--tracking`` runs the tracking step alone at several book speeds instead (issue 17: tracking
RMSE at 15 and 30 cm/s with the 75 ms vision latency, and the jerk of the tracking commands).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run", "tracking_run", "tracking_model"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=3, help="number of runs (seeds 0..N-1, default 3)")
    p.add_argument("--out", type=Path, default=Path("labarm-bench-demo"), help="output folder (default ./labarm-bench-demo/)")
    p.add_argument("--quick", action="store_true", help="half-resolution cameras and a shorter motion")
    p.add_argument("--video", action="store_true", help="also record the video of every run")
    p.add_argument("--json", action="store_true", help="print the per-seed goals as JSON on stdout")
    p.add_argument("--tracking", action="store_true",
                   help="instead: the tracking loop alone (no planner: deterministic) at each of --speeds on the tracking "
                        "scenario's book: tool RMSE vs the truth, accuracy and the joint jerk of the commands")
    p.add_argument("--speeds", type=str, default="0.05,0.15,0.30", help="with --tracking: book speeds, m/s (default 0.05,0.15,0.30)")
    p.add_argument("--servo", type=str, default="",
                   help="with --tracking: ServoConfig fields over the tracking preset ServoConfig.for_tracking(), as NAME=VALUE,... "
                        "(the old default: lift_accel_cap=0,reference_hz=2,smoothing_s=0.03)")
    p.add_argument("--filter", type=str, default="",
                   help="with --tracking: TargetFilterConfig fields over the tracking preset TRACKING_FILTER (the default filter: poly_window=0)")
    p.add_argument("--leg-s", type=float, default=0.8,
                   help="with --tracking: each leg of the line lasts about this long at full speed (leg = max(6 cm, speed × leg-s); default 0.8 s)")


def perturbed_scenario(seed: int, target: str = "book"):
    """The default scenario with the target moved/turned as described above (seed 0: unchanged)."""
    import numpy as np

    from labarm import lie
    from labarm.scenario import Pose, default_scenario

    scn = default_scenario()
    if seed == 0:
        return scn
    rng = np.random.default_rng(10_000 + seed)
    obj = scn.object(target)
    T = obj.pose.matrix.copy()
    yaw = rng.uniform(-np.radians(10), np.radians(10))
    T[:3, :3] = lie.rot_z(yaw) @ T[:3, :3]
    T[:3, 3] += [rng.uniform(-0.02, 0.02), rng.uniform(-0.03, 0.03), 0.0]
    return scn.with_object(target, pose=Pose.from_matrix(T))


def tracking_run(speed_m_s: float, *, quick: bool, leg_s: float = 0.8, duration_s: float | None = None, ramp_s: float = 0.5,
                 latency_s: float = 0.075, servo=None, loop=None, target_filter=None, keep_series: bool = False) -> dict:
    """Tracking alone, deterministic (no planner, no wall-clock budget): the ``tracking``
    scenario's book (held upright in front of the robot) slides along world y at ``speed_m_s``,
    out and back, on legs of max(6 cm, speed × ``leg_s``) with ``ramp_s`` minimum-jerk speed
    ramps at both ends; the arm starts at rest at the 15 cm stand-off (IK as the soak's set-up),
    and ``run_servo`` follows it with the wrist camera (half resolution with ``quick``), the
    vision latency ``latency_s``, the PlanarTracker as pose source, for ``duration_s`` (default:
    1 s + 4 legs). Ground truth from the simulator after every command.

    → dict: tool position RMSE and max vs T_base_obj · T_obj_tcp while the book moves [mm],
    accuracy (frames with a pose within 1 cm), the jerk of the command stream over the same window
    (third backward differences of the commanded positions: max and RMS over joints and samples
    [rad/s³]), the loop's status. ``servo`` / ``loop`` / ``target_filter``: configs to compare
    (default: the tracking preset, :meth:`ServoConfig.for_tracking` and ``TRACKING_FILTER``)."""
    import numpy as np

    from labarm import kinematics, lie, metrics, vision
    from labarm.cell.sim import SimCamera, SimRobot, VisionPoseSource, scaled_scenario
    from labarm.collision import CollisionChecker, scene_from_scenario
    from labarm.control import TRACKING_FILTER, CameraMount, LoopConfig, PBVSServo, ServoConfig, TargetFilter, Watchdog, run_servo
    from labarm.planning import resolve_goals
    from labarm.scenario import DEFAULT_SCENARIO_PATH, Linear, load_scenario
    from labarm.sim import LabSim
    from labarm.skills.motion import best_goal

    leg = max(0.06, speed_m_s * leg_s)
    leg_dur = max(leg / speed_m_s + ramp_s, 2.0 * ramp_s)
    v = leg / (leg_dur - ramp_s) if ramp_s > 0 else speed_m_s
    start_s = 1.0
    dur = float(duration_s) if duration_s is not None else start_s + 4 * leg_dur
    scn = load_scenario(DEFAULT_SCENARIO_PATH.with_name("tracking.yaml"))
    scn = scn.with_object("book", motion=Linear(velocity_mps=(0.0, v, 0.0), duration_s=leg_dur, start_s=start_s, back_and_forth=True, ramp_s=ramp_s))
    scn = scaled_scenario(scn, 0.5 if quick else 1.0)
    sim = LabSim(scn)
    model = sim.robot
    T_base_world = lie.inverse(np.array(sim.T_world_base, float))
    T_obj_tcp = lie.make_transform(lie.rot_x(math.pi), np.array([0.0, 0.0, 0.15]))
    T_base_obj0 = T_base_world @ np.array(sim.T_world_obj("book"), float)
    q0 = np.array(sim.q, float)
    goals = resolve_goals(model, CollisionChecker(model, scene_from_scenario(scn)), T_base_obj0 @ T_obj_tcp, np.random.default_rng(0), n_ik=24, q_seed=q0, local_seeds=23)
    if len(goals.q) == 0:
        raise RuntimeError(f"set-up: no IK solution for the stand-off pose ({goals.reason})")
    sim.reset(q=best_goal(model, goals.q, q0))
    obj = scn.object("book")
    est = vision.PlanarPoseEstimator(obj.texture.image(), obj.face_size, sim.intrinsics("wrist"), name="book")
    src = VisionPoseSource(vision.PlanarTracker(est, filter=False))
    cam = SimCamera(sim, "wrist")
    mount = CameraMount("flange", np.array(sim.T_flange_cam("wrist"), float))
    rows: list = []
    frames: list = []
    series: list = []
    truth: list = []

    def rec(e) -> None:
        if e.get("kind") == "control":
            T_tcp = T_base_world @ np.array(sim.T_world_tcp(), float)
            T_des = T_base_world @ np.array(sim.T_world_obj("book"), float) @ T_obj_tcp
            rows.append((float(e["t"]), np.asarray(e["q_cmd"], float), float(np.linalg.norm(T_tcp[:3, 3] - T_des[:3, 3]))))
            if keep_series:
                truth.append((float(e["t"]), (T_base_world @ np.array(sim.T_world_obj("book"), float))[:3, 3].copy()))
                series.append((float(e["t"]), T_des[:3, 3].copy(), T_tcp[:3, 3].copy(), np.asarray(e.get("T_base_obj_est", np.full((4, 4), np.nan)))[:3, 3] @ np.eye(3),
                               np.asarray(e["twist"], float)))
        elif e.get("kind") == "frame" and not e.get("dropped"):
            frames.append((float(e["t_capture"]), e.get("T_base_obj_meas")))

    truth_at: dict = {}
    inner_capture = cam.capture

    def capture():  # the book's true pose at each capture, for the accuracy
        f = inner_capture()
        if f is not None:
            truth_at[round(float(f.t_s), 6)] = T_base_world @ np.array(sim.T_world_obj("book"), float)
        return f

    cam.capture = capture
    cfg = loop or LoopConfig(latency_s=latency_s)
    w0 = time.perf_counter()
    lr = run_servo(SimRobot(sim), cam, mount, src, PBVSServo(model, T_obj_tcp, servo or ServoConfig.for_tracking()), dur, config=cfg,
                   target_filter=TargetFilter(target_filter or TRACKING_FILTER), watchdog=Watchdog(), recorder=rec, phase="track")
    t = np.array([r[0] for r in rows])
    q = np.array([r[1] for r in rows])
    err = np.array([r[2] for r in rows])
    win = t >= t[0] + start_s
    good = n = 0
    for tc, T_meas in frames:
        n += 1
        T_true = truth_at.get(round(tc, 6))
        good += T_meas is not None and T_true is not None and float(np.linalg.norm(np.asarray(T_meas)[:3, 3] - T_true[:3, 3])) <= 0.01
    j = np.diff(q, 3, axis=0) / float(np.median(np.diff(t))) ** 3
    jw = j[win[3:]]
    lim = metrics.command_limits(t, q, model.q_lower, model.q_upper, model.qd_max, model.qdd_max, model.qddd_max)
    # distance from a singularity: the smallest singular value of the 6 × 7 Jacobian along the commanded stream
    sig = min(float(np.linalg.svd(kinematics.jacobian_space(model, qk), compute_uv=False)[-1]) for qk in q[::10])
    return {"speed_m_s": v, "leg_m": leg, "status": lr.status.value, "reason": lr.reason, "wall_s": time.perf_counter() - w0,
            "rmse_mm": float(np.sqrt(np.mean(err[win] ** 2))) * 1e3, "max_mm": float(err[win].max()) * 1e3,
            "accuracy_pct": 100.0 * good / n if n else float("nan"), "frames": n, "accepted": lr.n_accepted,
            "jerk_max_rad_s3": float(np.abs(jw).max()), "jerk_rms_rad_s3": float(np.sqrt(np.mean(jw ** 2))), "commands": int(len(q)),
            "jerk_rms_per_joint": np.sqrt(np.mean(jw ** 2, axis=0)).round(3).tolist(), "jerk_max_per_joint": np.abs(jw).max(axis=0).round(3).tolist(),
            "limits_ok": bool(lim["ok"]), "max_velocity_fraction": lim["max_velocity_fraction"], "max_acceleration_fraction": lim["max_acceleration_fraction"],
            "max_jerk_fraction": lim["max_jerk_fraction"], "min_jacobian_sigma": sig,
            "wrist_px": [scn.camera("wrist").width, scn.camera("wrist").height], **({"series": series, "truth": truth, "frames": [(tc, np.asarray(T)[:3, 3].copy()) for tc, T in frames if T is not None],
                                                                       "latency_s": cfg.latency_s, "control_dt_s": cfg.control_dt_s} if keep_series else {})}


def tracking_model(run: dict, estimator: str = "filter", *, target_filter=None, tau_s: float = 0.1, kp_1_s: float = 3.0, lead: bool = False,
                   v_max_m_s: float = 0.25, a_max_m_s2: float = 1.0, latency_s: float | None = None, t_from_s: float = 1.0) -> dict:
    """A Cartesian model of the tracking loop on a recorded run (``tracking_run(..., keep_series=True)``),
    for locating the error (docs/control.md, "Issue 17, second pass"): a point x integrates the twist
    V = v̂ + K·(p̂ − x) (+ τ·â with ``lead``, as ``ServoConfig.accel_feedforward``), saturated at
    ``v_max_m_s``, rate-limited at ``a_max_m_s2`` and passed through the first-order velocity filter
    τ = ``tau_s``, every control period; (p̂, v̂, â) is the target predicted for the next period by
    ``estimator``, fed with the run's estimates at their capture times after ``latency_s``
    (default the run's): "filter" (a :class:`~labarm.control.TargetFilter` with ``target_filter``,
    default ``TRACKING_FILTER``), "truth" (the simulator's book at that instant), "exact_ca" /
    "exact_cj" (the book's exact position, velocity, acceleration — and jerk — at the newest
    capture, extrapolated with constant acceleration / jerk: ideal estimators).
    Only the position (the book translates); truth and its derivatives by differences on the run's grid.

    → dict: ``rmse_mm``, ``max_mm`` of x against the book from ``t_from_s`` after the start, and
    ``jerk_rms``, ``jerk_max`` of x (third differences, m/s³)."""
    import numpy as np

    from labarm.control import TRACKING_FILTER, TargetFilter

    dt = float(run["control_dt_s"])
    lat = float(run["latency_s"] if latency_s is None else latency_s)
    tt = np.array([r[0] for r in run["truth"]])
    P = np.array([r[1] for r in run["truth"]])
    V = np.gradient(P, dt, axis=0)
    A = np.gradient(V, dt, axis=0)
    J = np.gradient(A, dt, axis=0)

    def at(t):
        return int(np.clip(np.rint((t - tt[0]) / dt), 0, len(tt) - 1))

    frames = [(float(tc), np.asarray(p, float)) for tc, p in run["frames"]]
    filt = TargetFilter(target_filter or TRACKING_FILTER) if estimator == "filter" else None
    if estimator not in ("filter", "truth", "exact_ca", "exact_cj"):
        raise ValueError(f"estimator: expected filter, truth, exact_ca or exact_cj, got {estimator!r}")
    newest = None
    x = None
    u = np.zeros(3)
    Vp = np.zeros(3)
    k = 0
    xs, err = [], []
    for i, t in enumerate(tt[:-1]):
        while k < len(frames) and frames[k][0] + lat <= t + 1e-9:
            tc, pm = frames[k]
            if filt is not None:
                T = np.eye(4)
                T[:3, 3] = pm
                filt.update(T, tc, t_now=t)
            newest = tc
            k += 1
        if newest is None:
            continue
        tp = t + dt
        if estimator == "filter":
            Tp, tw = filt.predict(tp)
            p, v, a = Tp[:3, 3], tw[:3], filt.acceleration(tp)
        elif estimator == "truth":
            j = at(tp)
            p, v, a = P[j], V[j], A[j]
        else:
            j = at(newest)
            h = tp - newest
            jk = J[j] if estimator == "exact_cj" else np.zeros(3)
            p = P[j] + V[j] * h + A[j] * h * h / 2 + jk * h ** 3 / 6
            v = V[j] + A[j] * h + jk * h * h / 2
            a = A[j] + jk * h
        if x is None:
            x = np.array(p, float)
        W = v + (tau_s * a if lead else 0.0) + kp_1_s * (p - x)
        n = float(np.linalg.norm(W))
        W = W * min(1.0, v_max_m_s / n) if n > 0 else W
        d = W - Vp
        n = float(np.linalg.norm(d))
        W = Vp + (d * min(1.0, a_max_m_s2 * dt / n) if n > 0 else d)
        Vp = W
        u = u + (W - u) * (dt / tau_s) if tau_s > 0 else W
        x = x + u * dt
        if tp >= tt[0] + t_from_s:
            xs.append(x.copy())
            err.append(float(np.linalg.norm(x - P[i + 1])))
    xs = np.array(xs)
    jn = np.linalg.norm(np.diff(xs, 3, axis=0) / dt ** 3, axis=1)
    e = np.array(err) * 1e3
    return {"rmse_mm": float(np.sqrt(np.mean(e ** 2))), "max_mm": float(e.max()), "jerk_rms": float(np.sqrt(np.mean(jn ** 2))), "jerk_max": float(jn.max())}


def servo_config(text: str):
    """``ServoConfig.for_tracking()`` with the fields of "NAME=VALUE,..." replaced."""
    from labarm.control import ServoConfig

    return ServoConfig.for_tracking(**_fields(ServoConfig, text, "--servo"))


def filter_config(text: str):
    """``TRACKING_FILTER`` with the fields of "NAME=VALUE,..." replaced."""
    import dataclasses

    from labarm.control import TRACKING_FILTER, TargetFilterConfig

    return dataclasses.replace(TRACKING_FILTER, **_fields(TargetFilterConfig, text, "--filter"))


def _fields(cls, text: str, option: str) -> dict:
    """Keyword arguments of dataclass ``cls`` from "NAME=VALUE,..." (numbers; 0/1/true/false for
    booleans; integers for int fields); InputError naming the field for an unknown one or a bad value."""
    import dataclasses

    from labarm.errors import InputError

    fields = {f.name: f for f in dataclasses.fields(cls)}
    kw = {}
    for item in [x.strip() for x in str(text).split(",") if x.strip()]:
        name, _, val = item.partition("=")
        if name not in fields:
            raise InputError(f"{option}: unknown field {name!r}; known: {', '.join(fields)}")
        typ = fields[name].type
        if typ in (bool, "bool"):
            if val.lower() not in ("0", "1", "true", "false"):
                raise InputError(f"{option}: {name} expects 0/1/true/false, got {val!r}")
            kw[name] = val.lower() in ("1", "true")
        else:
            try:
                kw[name] = int(val) if typ in (int, "int") else float(val)
            except ValueError:
                raise InputError(f"{option}: {name} expects a number, got {val!r}") from None
    return kw


def run_tracking(args: argparse.Namespace) -> int:
    from labarm.errors import InputError

    try:
        speeds = [float(x) for x in str(args.speeds).split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--speeds: expected comma-separated speeds in m/s, got {args.speeds!r}") from None
    if not speeds or any(not (0 < v <= 0.5) for v in speeds):
        raise InputError(f"--speeds: expected speeds in (0, 0.5] m/s, got {args.speeds!r}")
    servo = servo_config(getattr(args, "servo", ""))
    filt = filter_config(getattr(args, "filter", ""))
    rows = []
    for v in speeds:
        print(f"[bench demo] tracking at {v * 100:.0f} cm/s", file=sys.stderr, flush=True)
        rows.append(tracking_run(v, quick=args.quick, leg_s=args.leg_s, servo=servo, target_filter=filt))
    if args.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
        return 0

    def f(x, fmt="{:.2f}"):
        return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)

    px = rows[0]["wrist_px"]
    print(f"servo: ServoConfig.for_tracking({args.servo or ''}), target filter: TRACKING_FILTER ({args.filter or 'poly_window=4'})")
    print(f"Tracking the book of the tracking scenario, wrist camera {px[0]}×{px[1]}, 75 ms vision latency, 0.5 s speed ramps (goals: ≤ 5 mm at 15 cm/s, ≤ 10 mm at 30 cm/s)")
    print(f"{'speed cm/s':>10} {'leg cm':>7} {'RMSE mm':>8} {'max mm':>8} {'acc %':>6} {'jerk max':>9} {'jerk RMS':>9} {'limits':>7} {'v/a/j of limits':>16} {'min σ(J)':>8}  status")
    for r in rows:
        fr = "/".join(f"{r[k]:.2f}" for k in ("max_velocity_fraction", "max_acceleration_fraction", "max_jerk_fraction"))
        print(f"{r['speed_m_s'] * 100:>10.0f} {r['leg_m'] * 100:>7.1f} {f(r['rmse_mm']):>8} {f(r['max_mm']):>8} {f(r['accuracy_pct'], '{:.1f}'):>6} "
              f"{f(r.get('jerk_max_rad_s3')):>9} {f(r.get('jerk_rms_rad_s3')):>9} {'ok' if r['limits_ok'] else 'EXCEEDED':>7} {fr:>16} {f(r['min_jacobian_sigma'], '{:.3f}'):>8}  {r['status']}")
    print("RMSE/max: tool vs the book's stand-off pose (simulator truth) while it moves; acc: frames within 1 cm; "
          "jerk: rad/s³ of the commanded joint positions over the same window (limits 15–25 rad/s³); limits: metrics.command_limits "
          "of the whole commanded stream (position, velocity, acceleration, jerk); min σ(J): smallest singular value of the Jacobian "
          "along it (0 at a singularity)")
    return 0


def run(args: argparse.Namespace) -> int:
    if getattr(args, "tracking", False):
        return run_tracking(args)
    from labarm.cell import SimCell
    from labarm.errors import InputError
    from labarm.tasks import run_task
    from labarm.tasks.demo import GOALS, demo_task, write_demo_report
    from labarm.tasks.log import RunLog

    if args.seeds < 1:
        raise InputError(f"--seeds: expected >= 1, got {args.seeds}")
    t0 = time.perf_counter()
    per_seed = []
    for seed in range(args.seeds):
        out = Path(args.out) / f"seed-{seed}"
        out.mkdir(parents=True, exist_ok=True)

        def say(phase, msg, seed=seed):
            print(f"[{time.perf_counter() - t0:6.1f} s] seed {seed} {phase:9s} {msg}", file=sys.stderr, flush=True)

        task = demo_task(leg_m=0.06 if args.quick else 0.08)  # --quick as `labarm demo --quick`
        cell = SimCell.from_scenario(perturbed_scenario(seed), quick=args.quick)
        cell.record_commands()
        with RunLog(out / "log.jsonl") as log:
            rec = log
            if args.video:
                from labarm.tasks.video import DemoVideo

                rec = DemoVideo(cell, out).recorder(log)
            res = run_task(task, cell, recorder=rec, progress=say, seed=seed)
        m = write_demo_report(out)
        if args.video:
            from labarm.tasks.video import assemble_video

            assemble_video(out)
        per_seed.append({"seed": seed, "status": res.status.value, "reason": res.reason, "goals": m["goals"], "wall_s": res.wall_s})
    if args.json:
        json.dump(per_seed, sys.stdout, indent=1)
        print()
        return 0
    keys = [g[0] for g in GOALS]
    head = ["goal", "target"] + [f"seed {s['seed']}" for s in per_seed] + ["median", "pass"]
    rows = []
    all_pass = True
    for key in keys:
        g0 = per_seed[0]["goals"][key]
        vals = [s["goals"][key]["value"] for s in per_seed]
        oks = [s["goals"][key]["pass"] for s in per_seed]
        fin = [v for v in vals if v is not None and math.isfinite(v)]
        med = sorted(fin)[len(fin) // 2] if fin else None
        fmt = (lambda v: "n/a" if v is None else ("yes" if v else "no")) if g0["unit"] == "bool" else (lambda v: "n/a" if v is None else f"{v:.4g}")
        npass = sum(1 for o in oks if o)
        all_pass &= npass == len(oks)
        tgt = "yes" if g0["unit"] == "bool" else f"{g0['op']} {g0['threshold']:g} {g0['unit']}"
        rows.append([g0["label"], tgt] + [fmt(v) for v in vals] + [fmt(med), f"{npass}/{len(oks)}"])
    w = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    sep = "  ".join("-" * x for x in w)
    print(sep)
    print("  ".join(h.ljust(x) for h, x in zip(head, w)))
    print(sep)
    for r in rows:
        print("  ".join(str(c).ljust(x) for c, x in zip(r, w)))
    print(sep)
    print("runs: " + ", ".join(f"seed {s['seed']}: {s['status']} ({s['wall_s']:.0f} s)" for s in per_seed))
    return 0 if all_pass else 1
