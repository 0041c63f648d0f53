"""IK benchmark: ``python benchmarks/bench_ik.py [--n N] [--seed-mode mid|random] [--singular K] [--json]``.

Same as ``labarm bench ik`` (labarm.experiments.bench_ik): the TRAC-IK paper's protocol on
random iiwa targets, labarm's five methods vs TRAC-IK and a pinocchio CLIK loop in the same
run, one thread. The figures in docs/ik.md come from ``--n 10000 --singular 50``.
"""

from __future__ import annotations

import argparse
import sys

from labarm.experiments import bench_ik


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bench_ik.add_arguments(p)
    return bench_ik.run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
