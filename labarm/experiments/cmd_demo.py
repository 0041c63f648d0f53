"""``labarm demo``: the whole pipeline in simulation, then a report.

    labarm demo [--scenario FILE] [--out DIR] [--seed N] [--quick] [--no-video] [--json]

Progress goes to stderr while it runs; a summary table of the goals (ours beside the
paper's) ends the run; ``--json`` prints the metrics as JSON on stdout instead. The output
folder (default ``./labarm-demo/``) gets log.jsonl (written as the run goes), metrics.json,
tables.md, plots, demo.mp4 and report.html — also when the run is interrupted.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

__all__ = ["add_arguments", "run", "print_summary"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=None, help="scenario file (TOML or YAML); default: the shipped lab scene")
    p.add_argument("--out", type=Path, default=Path("labarm-demo"), help="output folder (default: ./labarm-demo/)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the planner (default 0)")
    p.add_argument("--speed", type=float, default=0.05, help="speed of the book while tracking, m/s (default 0.05)")
    p.add_argument("--quick", action="store_true", help="half-resolution cameras and a shorter motion (a fast check)")
    p.add_argument("--no-video", action="store_true", help="do not record the camera video")
    p.add_argument("--no-grasp", action="store_true", help="stop after tracking")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")


def _progress(t_start: float):
    def say(phase: str, msg: str) -> None:
        print(f"[{time.perf_counter() - t_start:6.1f} s] {phase:9s} {msg}", file=sys.stderr, flush=True)

    return say


def print_summary(m: dict, out: Path, file=sys.stdout) -> None:
    from labarm.experiments.report import goal_rows

    rows = goal_rows(m)
    head = ("goal", "ours", "target", "paper", "")
    w = [max(len(str(r[i])) for r in rows + [head]) for i in range(5)]
    line = "  ".join("-" * x for x in w)
    print(line, file=file)
    print("  ".join(str(h).ljust(x) for h, x in zip(head, w)), file=file)
    print(line, file=file)
    for r in rows:
        print("  ".join(str(c).ljust(x) for c, x in zip(r, w)), file=file)
    print(line, file=file)
    run = m["run"]
    print(f"run: {run['status']} ({run.get('reason') or ''}); report: {out / 'report.html'}", file=file)


def run(args: argparse.Namespace) -> int:
    from labarm.experiments.report import write_report
    from labarm.experiments.runner import DemoConfig, run_demo

    t0 = time.perf_counter()
    say = _progress(t0)
    # Ctrl-C: a KeyboardInterrupt can be swallowed when it lands inside a finalizer
    # (Python prints "Exception ignored in ..."), so the request is also kept in a flag and
    # raised again at the next progress report (at least once per simulated second).
    interrupted = [False]

    def on_sigint(signum, frame):
        interrupted[0] = True
        raise KeyboardInterrupt

    def progress(phase: str, msg: str) -> None:
        say(phase, msg)
        if interrupted[0]:
            raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
    kw = dict(seed=args.seed, speed_m_s=args.speed, video=not args.no_video, grasp=not args.no_grasp)
    if args.quick:
        kw.update(render_scale=0.5, travel_m=0.04)
    cfg = DemoConfig(**kw)
    out = Path(args.out)
    res = None
    try:
        res = run_demo(args.scenario, out, cfg, progress=progress)
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)
        # the report is written for whatever ran — also after Ctrl-C
        if (out / "log.jsonl").is_file():
            say("report", f"writing the report into {out}/")
            m = write_report(out, video=not args.no_video)
        else:
            m = None
    if m is None:
        return 1
    if args.json:
        json.dump(m, sys.stdout, indent=1)
        print()
    else:
        print_summary(m, out)
    if res.status == "interrupted" or interrupted[0]:
        return 130
    ok = res.status == "completed"
    return 0 if ok else 1
