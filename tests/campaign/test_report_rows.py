"""Wilson interval (hand-computed), atomic rows, torn tails, the executors with fake trials."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from labarm.campaign import LocalPoolExecutor, ResultsFile, SerialExecutor, TrialSpec, read_rows, run_campaign, summarize, wilson
from labarm.errors import InputError
from tests.campaign import _fake

ROOT = Path(__file__).resolve().parents[2]


def test_wilson_against_hand_computed_values():
    # 7 of 20, z = 1.96: p = 0.35; centre (0.35 + 1.96²/40) / (1 + 1.96²/20) = 0.374170,
    # half-width 1.96·sqrt(0.35·0.65/20 + 1.96²/1600) / 1.19208 = 0.192980
    lo, hi = wilson(7, 20, z=1.96)
    assert lo == pytest.approx(0.18119, abs=1e-5) and hi == pytest.approx(0.56715, abs=1e-5)
    # 0 of 10: (0, z²/(n + z²)) = 3.8416 / 13.8416
    assert wilson(0, 10, z=1.96) == pytest.approx((0.0, 3.8416 / 13.8416))
    assert wilson(20, 20, z=1.96) == pytest.approx((20 / 23.8416, 1.0))
    assert wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(InputError):
        wilson(3, 2)


def test_summary_rates_failures_and_rerun_command():
    rows = [{"seed": s, "status": "SUCCEEDED" if s % 4 else "FAILED", "ok": bool(s % 4), "wall_s": 1.0 + s, "sim_s": 10.0,
             "steps": [{"label": "locate", "status": "SUCCEEDED"}, {"label": "grasp", "status": "SUCCEEDED" if s % 4 else "FAILED", "reason": "missed"}],
             "checks": [{"label": "placed", "check": "placed", "status": "SUCCEEDED", "figures": {"position_error_mm": 0.1 * s}}] if s % 4 else []}
            for s in range(20)]
    s = summarize(rows, {"task": "place_book", "scenario": None, "randomize": "place_book", "quick": True})
    assert (s["overall"]["k"], s["overall"]["n"]) == (15, 20)
    assert s["overall"]["wilson95"] == pytest.approx(wilson(15, 20))
    assert (s["steps"]["locate"]["k"], s["steps"]["grasp"]["k"], s["checks"]["placed"]["n"]) == (20, 15, 15)
    (f,) = s["failures"]
    assert f["seeds"] == [0, 4, 8, 12, 16] and f["reason"] == "step grasp FAILED: missed"
    assert f["rerun"] == "labarm campaign place_book --seeds 0 --workers 1 --randomize place_book --out labarm-campaign-place_book-seed0"
    assert s["distributions"]["place_error_mm"]["max"] == pytest.approx(1.9)
    assert s["distributions"]["wall_s"]["median"] == pytest.approx(10.5)


def test_rows_are_whole_or_absent(tmp_path):
    p = tmp_path / "results.jsonl"
    with ResultsFile(p) as f:
        f.append({"seed": 0, "ok": True})
        f.append({"seed": 1, "ok": False})
    with open(p, "ab") as fh:  # a write cut in the middle (power cut)
        fh.write(b'{"seed": 2, "ok": tr')
    assert [r["seed"] for r in read_rows(p)] == [0, 1]
    with ResultsFile(p) as f:  # reopening cuts the torn tail before appending
        f.append({"seed": 2, "ok": True})
    lines = p.read_bytes().split(b"\n")
    assert lines[-1] == b"" and [json.loads(x)["seed"] for x in lines[:-1]] == [0, 1, 2]


def test_serial_resume_skips_finished_seeds(tmp_path):
    p = tmp_path / "results.jsonl"
    specs = [TrialSpec(seed=i, task="fake") for i in range(5)]
    calls = []

    def trial(s):
        calls.append(s.seed)
        return _fake.quick_trial(s)

    run_campaign(specs[:3], SerialExecutor(), p, trial_fn=trial)
    rows = run_campaign(specs, SerialExecutor(), p, trial_fn=trial)
    assert calls == [0, 1, 2, 3, 4]
    assert sorted(r["seed"] for r in rows) == [0, 1, 2, 3, 4]


def test_pool_turns_a_dead_worker_and_an_exception_into_rows(tmp_path):
    specs = [TrialSpec(seed=i, task="fake") for i in range(6)]
    rows = run_campaign(specs, LocalPoolExecutor(2), tmp_path / "r.jsonl", trial_fn=_fake.crashing_trial)
    by = {r["seed"]: r for r in rows}
    assert sorted(by) == [0, 1, 2, 3, 4, 5] and len(rows) == 6
    assert by[2]["status"] == "ERROR" and by[2]["reason"].startswith("worker process died")
    assert by[4]["status"] == "ERROR" and by[4]["reason"] == "RuntimeError: boom"
    assert [by[s]["status"] for s in (0, 1, 3, 5)] == ["FAILED", "SUCCEEDED", "FAILED", "SUCCEEDED"]


def _children_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.append(int(d.name))
    return out


def test_sigkill_then_resume_loses_only_trials_in_flight(tmp_path):
    p = tmp_path / "results.jsonl"
    cmd = [sys.executable, "-m", "tests.campaign._fake", str(p), "12", "2"]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(read_rows(p)) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        workers = _children_of(proc.pid)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    before = read_rows(p)
    assert 3 <= len(before) < 12
    assert len({r["seed"] for r in before}) == len(before)  # no duplicates
    def gone(w: int) -> bool:
        try:
            return "Z" in Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            return True

    for w in workers:  # the pool's workers died with the group (SIGKILL is delivered, not instant: wait ≤ 5 s)
        limit = time.monotonic() + 5.0
        while not gone(w) and time.monotonic() < limit:
            time.sleep(0.05)
        assert gone(w), f"worker {w} still running after the campaign's process group was killed"
    subprocess.run(cmd, cwd=ROOT, check=True, timeout=60)
    after = read_rows(p)
    seeds = [r["seed"] for r in after]
    assert sorted(seeds) == list(range(12))  # same final set, each once
    assert after[: len(before)] == before  # earlier rows untouched
    assert all(len(r["pad"]) == 3000 for r in after)  # whole rows
