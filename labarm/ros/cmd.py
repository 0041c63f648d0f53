"""``labarm ros sim``: the ROS 2 nodes (docs/ros.md). Needs the ``ros`` extra.

    labarm ros sim [--config YAML] [--scenario S] [--quick] [--rate R] [--fps F] [--depth 16UC1|32FC1] [--truth JSONL] [--duration S]

Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_LOCALHOST_ONLY=1)
unless LABARM_ROS_WIDE_DISCOVERY=1 is set.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="node", metavar="NODE", required=True)
    s = sub.add_parser("sim", help="LabSim behind joint states, images, camera info, commands and /clock")
    for q in (s,):
        q.add_argument("--config", type=Path, default=None, help="topics/QoS YAML (default: the ros2_control / realsense2_camera names)")
        q.add_argument("--scenario", type=Path, default=None, help="scenario file (default: the shipped lab scene)")
    s.add_argument("--quick", action="store_true", help="half-resolution cameras")
    s.add_argument("--rate", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    s.add_argument("--fps", type=float, default=15.0, help="camera frame rate [Hz] (default 15)")
    s.add_argument("--color", choices=("rgb8", "bgr8"), default="rgb8")
    s.add_argument("--depth", choices=("16UC1", "32FC1"), default="16UC1", help="aligned depth encoding (default 16UC1 mm, as realsense2_camera)")
    s.add_argument("--truth", type=Path, default=None, help="write ground truth as JSON lines here (tests, figures)")
    s.add_argument("--duration", type=float, default=None, help="stop after this much simulated time [s]")


def run(args: argparse.Namespace) -> int:
    from labarm.errors import InputError

    try:
        import rclpy  # noqa: F401
    except ImportError as exc:
        raise InputError(f"labarm ros needs the ros extra (pip install 'labarm[ros]'; docs/ros.md): {exc}") from None
    from labarm.ros.config import load_config

    cfg = load_config(args.config)

    def say(msg: str) -> None:
        print(f"[labarm ros {args.node}] {msg}", file=sys.stderr, flush=True)

    from labarm.ros.sim_node import run_sim_node

    if not (args.rate > 0 and args.fps > 0):
        raise InputError(f"--rate and --fps: expected > 0, got {args.rate}, {args.fps}")
    return run_sim_node(cfg, args.scenario, quick=args.quick, rate=args.rate, fps=args.fps, color_encoding=args.color, depth_encoding=args.depth,
                        truth_path=args.truth, duration_s=args.duration, say=say)
