"""Simulation benchmark: ``python benchmarks/bench_sim.py [--camera scene] [--frames N] [--steps N] [--json]``.

Same as ``labarm bench sim`` (labarm.experiments.bench_sim): physics steps/s and RGB-D frames/s
of the MuJoCo lab world, side by side with plain ``mujoco.mj_step`` and ``mujoco.Renderer`` on
the same model, and the demo's budget (1 simulated second at 500 Hz with 15 frames).
The figures in docs/sim.md come from the defaults.
"""

from __future__ import annotations

import argparse
import sys

from labarm.experiments import bench_sim


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bench_sim.add_arguments(p)
    return bench_sim.run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
