"""``labarm bench demo``: the demo's goals (issue 7, item 4) over several seeds.

    labarm bench demo [--seeds 3] [--out DIR] [--quick] [--video] [--json]

Each seed is a full run (its own folder DIR/seed-K with log, metrics and report). Seed 0 is
the default scene; every other seed moves the book on the bench (uniform ±3 cm along the
bench edge and ±2 cm in depth, standing turned by ±10° about the vertical) and seeds the
planner, so the RRT* path, the stand-off posture and everything after them change. Printed:
every goal per seed, the median, and how many seeds pass.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=3, help="number of runs (seeds 0..N-1, default 3)")
    p.add_argument("--out", type=Path, default=Path("labarm-bench-demo"), help="output folder (default ./labarm-bench-demo/)")
    p.add_argument("--quick", action="store_true", help="half-resolution cameras and a shorter motion")
    p.add_argument("--video", action="store_true", help="also record the video of every run")
    p.add_argument("--json", action="store_true", help="print the per-seed goals as JSON on stdout")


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


def run(args: argparse.Namespace) -> int:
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
