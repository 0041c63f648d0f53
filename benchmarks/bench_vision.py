"""Vision benchmark: ``python benchmarks/bench_vision.py [--frames N] [--graf PATH] [--json]``.

Same as ``labarm bench vision`` (labarm.experiments.bench_vision): labarm's planar pose vs the
plain OpenCV SIFT + FLANN + RANSAC pipeline on synthetic RGB-D frames and the Oxford graf
sequence, in the same run, one thread.
"""

from __future__ import annotations

import argparse
import sys

from labarm.experiments import bench_vision


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bench_vision.add_arguments(p)
    return bench_vision.run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
