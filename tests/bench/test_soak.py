"""The soak run (``labarm bench soak``, labarm/bench/soak.py) for ~20 simulated seconds at half
resolution: the same checks as the 30-minute run — no limit violation, a valid log, the loop
survives every drop and occlusion, a finite tracking error while tracking."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from labarm import metrics  # noqa: E402
from labarm.bench import soak  # noqa: E402


def test_chunked_limit_check_equals_the_whole_stream():
    """Chunks overlapping by 3 commands give the whole-stream check (maxima, worst jerk)."""
    from labarm.control import KinematicRobot
    from labarm.robots import iiwa14

    model = iiwa14()
    rng = np.random.default_rng(3)
    robot = soak.ChunkedLimitCheck(KinematicRobot(model, model.q_mid), chunk=37)
    dt = 0.01
    q0 = model.q_mid.copy()
    ts, qs = [], []
    for k in range(1, 400):  # a smooth stream with a few rough spots
        q = q0 + 0.3 * np.sin(0.02 * k + np.arange(model.dof)) + (rng.normal(0, 1e-4, model.dof) if k % 50 == 0 else 0.0)
        robot.command(q, np.zeros(model.dof), dt)
        ts.append(robot.read().t_s)
        qs.append(q)
    got = robot.result()
    ref = metrics.command_limits(np.array(ts), np.array(qs), model.q_lower, model.q_upper, model.qd_max, model.qdd_max, model.qddd_max)
    assert got["samples"] == ref["samples"] == 399
    for k in ("max_velocity_fraction", "max_acceleration_fraction", "max_jerk_fraction", "min_margin_to_position_limit_rad", "max_jerk_rad_s3", "max_jerk_at_s"):
        assert got[k] == pytest.approx(ref[k], rel=1e-12), k
    assert got["max_jerk_joint"] == ref["max_jerk_joint"]
    np.testing.assert_allclose(got["max_jerk_fraction_per_joint"], ref["max_jerk_fraction_per_joint"], rtol=1e-12)
    assert got["ok"] == ref["ok"] and got["monotonic"]
    lo, hi = model.q_lower, model.q_upper
    pos = np.abs(np.array(qs) - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    assert got["max_position_fraction"] == pytest.approx(pos.max(), rel=1e-12)


def test_occlusion_schedule_and_lookup():
    rng = np.random.default_rng(0)
    occ = soak.occlusion_schedule(rng, 3.0, 600.0, 4.0, (0.5, 2.5), gap_s=4.0)
    assert occ and all(3.0 <= a < b <= 600.0 and 0.5 <= b - a <= 2.5 for a, b in occ)
    assert all(b2 >= b1 + 4.0 for (_, b1), (b2, _) in zip(occ, occ[1:]))  # free view after each
    f = soak.Occluder(occ)
    a, b = occ[0]
    assert f(a) and f(0.5 * (a + b)) and not f(b) and not f(a - 1e-6) and not f(0.0)


def test_soak_20_simulated_seconds(tmp_path):
    cfg = soak.SoakConfig(minutes=20 / 60, seed=1, drop_rate=0.1, occlusions_per_min=10.0, render_scale=0.5, chunk=500)
    s = soak.run_soak(cfg, tmp_path)
    assert s["checks"] == {k: True for k in s["checks"]}, (s["checks"], s["command_limits"], s["occlusions"], s["loop"])
    assert s["ok"] and s["status"] == "completed" and s["sim_s"] == pytest.approx(20.0, abs=0.02)
    # no limit violation over every command sent (at 100 Hz), by finite differences
    c = s["command_limits"]
    assert c["samples"] == pytest.approx(2000, abs=2) and c["monotonic"]
    assert max(c["max_velocity_fraction"], c["max_acceleration_fraction"], c["max_jerk_fraction"]) <= 1.0 + 1e-6
    # the log: every line parses, control events at ~10 Hz, one frame event per capture
    lines = (tmp_path / "log.jsonl").read_text().splitlines()
    events = [json.loads(x) for x in lines]
    assert s["log"]["lines"] == len(events) and s["log"]["bad_lines"] == 0
    kinds = [e["kind"] for e in events]
    assert kinds[0] == "meta" and kinds[-1] == "phase"
    assert kinds.count("control") == pytest.approx(200, abs=2)
    assert kinds.count("frame") == s["frames"]["captures"] >= 290
    # drops and occlusions happened, and the loop got through every one of them
    f, o = s["frames"], s["occlusions"]
    assert f["dropped"] > 0 and f["occluded"] > 0 and o["scheduled"] >= 1
    assert o["recovered"] == o["checked"] >= 1 and o["held"] >= 1
    assert s["loop"]["n_errors"] == 0 and s["loop"]["n_dropped"] == f["dropped"]
    assert s["watchdog"]["control_periods"]["tracking"] > 0.8 * 2000
    assert s["watchdog"]["transitions_to"]["holding"] >= o["held"] + s["watchdog"]["holds_outside_occlusions"]
    # tracking error while tracking: finite and small on average (ground truth)
    e = s["tracking_error"]
    assert e["nonfinite"] == 0 and e["samples"] > 1500
    assert math.isfinite(e["max_m"]) and e["mean_m"] < 0.005 and e["max_m"] < 0.1
    logged = [x["track_err_m"] for x in events if x["kind"] == "control" and x["state"] == "tracking"]
    assert logged and all(v is not None and math.isfinite(v) for v in logged)
    # RSS sampled every simulated second
    assert len(s["series"]["rss_mib"]) >= 20 and all(math.isfinite(v) for v in s["series"]["rss_mib"])
