"""Approach planning in the lab scene: labarm's RRT* vs OMPL 2.x, same checker, same run.

    .venv/bin/python benchmarks/bench_plan.py [--seeds 10] [--budgets 1,5] [--problems ...] [--json]

The same as ``labarm bench plan`` (see labarm/experiments/bench_plan.py for the protocol):
success rate, time to first solution and path length after each budget, medians over the
seeds, for labarm.plan_rrt_star and OMPL's RRTstar, RRTConnect (+ simplifySolution) and
AORRTC calling the same CollisionChecker; every returned path re-checked densely. The goals
of issue 6 are printed as ratios at the end.
"""

from __future__ import annotations

import argparse
import sys

from labarm.experiments import bench_plan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    bench_plan.add_arguments(ap)
    return bench_plan.run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
