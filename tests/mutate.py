"""Mutation testing of labarm's core with mutmut, one module at a time: ``make mutate``.

    .venv/bin/python tests/mutate.py [MODULE ...] [--max-children N] [--survivors] [--only PATTERN] [--list]
    make mutate MODULES="lie metrics" ARGS="--max-children 2"

Not part of the test suite (pytest collects ``test_*.py`` only). For each module a working
directory ``build/mutate/<module>/`` gets a copy of ``labarm/`` and ``tests/`` and a
``pyproject.toml`` whose ``[tool.mutmut]`` mutates only that module's files and runs only
that module's test files (``MODULES`` below), so a module's mutants are judged by its own
tests and the run is bounded. mutmut's results (``mutants/`` and its cache) stay in that
directory: a second run re-tests only what changed.

numba: mutmut leaves decorated functions alone, so the ``@njit`` kernels of kinematics,
collision and ik/_kernels would not be mutated at all. For those modules the copy has its
``@njit(...)`` lines removed and the tests run with ``NUMBA_DISABLE_JIT=1`` (the kernels run
as plain Python, which is what the mutants change); slower, hence the per-module test lists.

Survivors are listed at the end of each module with ``mutmut show <name>``; the triage
(killed by a new test, or equivalent with its reason) is in docs/testing.md.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "build" / "mutate"

# module: (files to mutate, test files that judge them, strip @njit and disable the JIT)
MODULES: dict[str, tuple[list[str], list[str], bool]] = {
    "lie": (["labarm/lie.py"], ["tests/test_lie.py"], False),
    "metrics": (["labarm/metrics.py"], ["tests/test_metrics.py", "tests/test_metrics_contract.py"], False),
    "trajectory": (["labarm/trajectory.py"], ["tests/test_trajectory.py"], False),
    "kinematics": (["labarm/kinematics.py"], ["tests/test_kinematics.py"], True),
    # differential() lives in _kernels too; the solve loop is judged by test_solve_loop.py (a few
    # dozen iterations against a numpy/pinocchio reference), not by the slow tests/ik/test_solve*.py
    "ik_kernels": (["labarm/ik/_kernels.py"],
                   ["tests/ik/test_kernels.py", "tests/ik/test_differential.py", "tests/ik/test_solve_loop.py"], True),
    "collision": (["labarm/collision.py"], ["tests/test_collision.py", "tests/test_collision_parts.py"], True),
    "vision_homography": (["labarm/vision/homography.py"], ["tests/vision/test_homography.py"], False),
    # new code of the later issues (issue 18: the same bar)
    "campaign_spec": (["labarm/campaign/spec.py"], ["tests/campaign/test_spec.py"], False),
    "campaign_results": (["labarm/campaign/results.py"], ["tests/campaign/test_results.py"], False),
    "vision_filters": (["labarm/vision/filters.py"], ["tests/vision/test_filters.py"], False),
    "outcome": (["labarm/outcome.py"], ["tests/test_outcome.py"], False),
    "events": (["labarm/events.py"], ["tests/test_events.py"], False),
    # the coarse-to-fine path (KLT refinement, its fallback) is judged by test_speed_paths.py
    "vision_pose": (["labarm/vision/pose.py"],
                    ["tests/vision/test_pose.py", "tests/vision/test_speed_paths.py", "tests/vision/test_pose_parts.py"], False),
}
NJIT = re.compile(r"^\s*@njit(\(.*\))?\s*$")


def prepare(name: str, tests_override: list[str] | None = None) -> Path:
    files, tests, strip = MODULES[name]
    tests = tests_override or tests
    d = WORK / name
    d.mkdir(parents=True, exist_ok=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc", ".hypothesis")
    for sub in ("labarm", "tests"):
        if (d / sub).exists():
            shutil.rmtree(d / sub)
        shutil.copytree(ROOT / sub, d / sub, ignore=ignore)
    if strip:
        for f in files:
            p = d / f
            p.write_text("".join(line for line in p.read_text().splitlines(keepends=True) if not NJIT.match(line)))
    toml = ["[tool.mutmut]", 'source_paths = ["labarm/"]', f"only_mutate = {files!r}".replace("'", '"'),
            f"pytest_add_cli_args_test_selection = {tests!r}".replace("'", '"'),
            'pytest_add_cli_args = ["-q", "-p", "no:cacheprovider"]',
            "timeout_multiplier = 5.0", ""]
    # pytest's own settings (testpaths, markers) and the hypothesis profile come from these
    text = (ROOT / "pyproject.toml").read_text()
    keep = text[text.index("[tool.pytest.ini_options]"):text.index("[tool.ruff]")]
    (d / "pyproject.toml").write_text("\n".join(toml) + "\n" + keep)
    return d


def run(name: str, max_children: int, survivors: bool = False, only: list[str] | None = None,
        tests: list[str] | None = None) -> int:
    # no template-feature cache: mutmut forks its test runs from one process, which would share
    # one cache folder (tests/conftest.py makes it per process), and a template built once by the
    # unmutated code is then loaded by every mutant: the mutants of the extraction never ran
    # (vision_pose's _extract: 80 of 83 "survived" that way)
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), LABARM_CACHE_DIR="off")
    if MODULES[name][2]:
        env["NUMBA_DISABLE_JIT"] = "1"
    mutmut = str(Path(sys.executable).with_name("mutmut"))
    names: list[str] = []
    if survivors and (WORK / name / "mutants").is_dir():
        old = subprocess.run([mutmut, "results"], cwd=WORK / name, env=env, capture_output=True, text=True).stdout
        names = [line.split(":")[0].strip() for line in old.splitlines() if line.strip().endswith(": survived")]
    names += only or []
    d = prepare(name, tests)
    print(f"[mutate] {name}: {', '.join(MODULES[name][0])} judged by {', '.join(tests or MODULES[name][1])} (in {d})"
          + (f"; re-testing the {len(names)} survivors of the last run" if survivors else "")
          + (f"; only the mutants matching {only}" if only else ""), flush=True)
    if (survivors or only) and not names:
        rc = 0
    else:
        rc = subprocess.call([mutmut, "run", "--max-children", str(max_children), *names], cwd=d, env=env)
    out = subprocess.run([mutmut, "results", "--all", "true"], cwd=d, env=env, capture_output=True, text=True).stdout
    counts: dict[str, int] = {}
    for line in out.splitlines():
        if ":" in line:
            status = line.rsplit(":", 1)[1].strip()
            counts[status] = counts.get(status, 0) + 1
    total = sum(counts.values())
    killed = counts.get("killed", 0) + counts.get("timeout", 0) + counts.get("caught by type check", 0)
    print(f"[mutate] {name}: {total} mutants: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    if total:
        print(f"[mutate] {name}: killed {killed}/{total} = {100 * killed / total:.1f} % before triage")
    for line in out.splitlines():
        if line.strip().endswith(": survived"):
            print("   survived:", line.split(":")[0].strip())
    return rc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("modules", nargs="*", default=["lie", "metrics", "trajectory"], help=f"any of {', '.join(MODULES)}")
    p.add_argument("--max-children", type=int, default=1, help="parallel mutant workers (default 1: a shared machine)")
    p.add_argument("--list", action="store_true", help="print the modules and their test files")
    p.add_argument("--survivors", action="store_true", help="re-test only the survivors of the last run (after adding tests)")
    p.add_argument("--only", action="append", metavar="PATTERN",
                   help="run only the mutants whose names match (fnmatch, e.g. 'labarm.vision.pose.x_fit_plane*'); repeatable")
    p.add_argument("--tests", nargs="+", metavar="FILE",
                   help="judge by these test files instead of the module's list (with --survivors: the new tests alone, "
                        "which is sound: a mutant failing any file of the suite is killed by the suite); "
                        "mutmut then shows the mutants not re-run as 'not checked'")
    args = p.parse_args(argv)
    if args.list:
        for k, (files, tests, strip) in MODULES.items():
            print(f"{k:18} {' '.join(files):32} <- {' '.join(tests)}{'  (JIT off)' if strip else ''}")
        return 0
    bad = [m for m in args.modules if m not in MODULES]
    if bad:
        p.error(f"unknown module(s) {bad}; known: {', '.join(MODULES)}")
    return max(run(m, args.max_children, args.survivors, args.only, args.tests) for m in args.modules)


if __name__ == "__main__":
    sys.exit(main())
