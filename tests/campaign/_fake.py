"""Cheap trial functions for the executor tests (module level: picklable by reference)."""

from __future__ import annotations

import os
import sys
import time


def quick_trial(spec) -> dict:
    time.sleep(0.2)
    return {"seed": spec.seed, "status": "SUCCEEDED" if spec.seed % 3 else "FAILED", "reason": "fake", "ok": bool(spec.seed % 3), "steps": [], "checks": [],
            "wall_s": 0.2, "pad": "x" * 3000}


def crashing_trial(spec) -> dict:
    if spec.seed == 2:
        os._exit(3)  # the worker dies: no exception, no row
    if spec.seed == 4:
        raise RuntimeError("boom")
    return quick_trial(spec)


def main(out: str, n: int, workers: int) -> None:
    """A campaign of slow fake trials (for the SIGKILL test)."""
    from labarm.campaign import LocalPoolExecutor, TrialSpec, run_campaign

    specs = [TrialSpec(seed=i, task="fake") for i in range(n)]
    from tests.campaign._fake import slow_trial as fn  # by its importable name, not __main__

    run_campaign(specs, LocalPoolExecutor(workers), out, trial_fn=fn)


def slow_trial(spec) -> dict:
    time.sleep(0.4)
    return quick_trial(spec)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
