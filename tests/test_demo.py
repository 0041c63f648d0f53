"""End-to-end demo in the MuJoCo world (short runs at half camera resolution).

Every assertion is on ground truth from the simulator (which the controller never sees) or
on the files the run leaves behind.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from labarm.errors import InputError, ScenarioError  # noqa: E402
from labarm.experiments.log import read_log  # noqa: E402
from labarm.experiments.report import write_report  # noqa: E402
from labarm.experiments.runner import DemoConfig, book_motion, run_demo  # noqa: E402

QUICK = dict(render_scale=0.5, video=False, plan_budget_s=1.0)


def _limits_ok(events):
    meta = next(e for e in events if e["kind"] == "meta")
    lo, hi, vmax = (np.array(meta[k]) for k in ("q_lower", "q_upper", "qd_max"))
    ctl = [e for e in events if e["kind"] == "control"]
    q = np.array([e["q_cmd"] for e in ctl])
    qd = np.array([e["qd_cmd"] for e in ctl])
    qm = np.array([e["q"] for e in ctl])
    assert np.all(q >= lo) and np.all(q <= hi)
    assert np.all(qm >= lo - 1e-3) and np.all(qm <= hi + 1e-3)  # measured joints too
    assert np.all(np.abs(qd) <= vmax * (1 + 1e-9))
    return q, qd, ctl


def _jerk_ok(events, res):
    """Issue 11: the whole commanded stream (every phase and hand-over) within the model's
    velocity, acceleration and jerk limits, recomputed here from the logged set-points."""
    meta = next(e for e in events if e["kind"] == "meta")
    ctl = [e for e in events if e["kind"] == "control"]
    t = np.array([e["t"] for e in ctl])
    q = np.array([e["q_cmd"] for e in ctl])
    assert np.all(np.diff(t) > 0)  # one monotonic timestamp per command
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    a = np.diff(v, axis=0) / np.diff(t)[1:, None]
    j = np.diff(a, axis=0) / np.diff(t)[2:, None]
    assert np.all(np.abs(v) <= np.array(meta["qd_max"]) * (1 + 1e-6))
    assert np.all(np.abs(a) <= np.array(meta["qdd_max"]) * (1 + 1e-6))
    assert np.all(np.abs(j) <= np.array(meta["qddd_max"]) * (1 + 1e-6)), np.abs(j).max(axis=0)
    chk = res.phases["command_limits"]  # the run's own check (every command sent)
    assert chk["ok"] and chk["monotonic"] and chk["samples"] >= len(ctl) - 1
    assert chk["max_jerk_fraction"] <= 1.0 + 1e-6
    assert chk["max_jerk_rad_s3"] == pytest.approx(np.abs(j).max(), rel=1e-6)


def test_demo_config_checks_every_field():
    bad = {"drop_rate": "0.5", "motion_axis": (0.0, 1.0), "speed_m_s": float("nan"), "seed": 1.5, "video": 1, "occlusion_s": (3.0, 2.0),
           "track_s": -1.0, "target": "", "camera_fps": 0.0, "render_scale": float("inf"), "grasp_confirm_frames": 0, "grasp_min_confidence": 1.5,
           "servo": {}, "travel_m": -0.1, "control_dt_s": "0.01"}
    for name, value in bad.items():
        with pytest.raises(InputError, match=rf"DemoConfig\.{name}: expected .+, got"):
            DemoConfig(**{name: value})
    DemoConfig(motion_axis=[1, 0, 0], occlusion_s=(0, 1), seed=np.int64(3), drop_rate=np.float64(0.2))  # numpy scalars and lists are fine


def test_printed_speed_is_the_speed_the_motion_reaches():
    from labarm.experiments.runner import motion_message, peak_speed

    # --quick --speed 0.3: 4 cm legs (8 cm the middle one) are too short for 30 cm/s with 0.5 s ramps;
    # the middle leg lasts 1 s and peaks at L/(T − ramp) = 0.08/0.5 = 0.16 m/s
    f, t_end = book_motion(np.eye(4), 1.0, (0, 1, 0), 0.3, 0.04)
    v = peak_speed(f, 1.0, t_end)
    assert v == pytest.approx(0.16, rel=2e-3)
    msg = motion_message("book", 0.3, v)
    assert "up to 16.0 cm/s" in msg and "asked for 30.0 cm/s" in msg
    f, t_end = book_motion(np.eye(4), 1.0, (0, 1, 0), 0.05, 0.08)  # the default reaches its speed
    assert motion_message("book", 0.05, peak_speed(f, 1.0, t_end)) == "the book moves at 5.0 cm/s"


def test_cartesian_line_through_the_wrist_singularity_is_refused(iiwa_hand_e):
    from labarm import kinematics
    from labarm.planning.cartesian import check_cartesian_line, wrist_condition_number

    model = iiwa_hand_e
    q_a = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.5, 0.0])
    q_b = q_a.copy()
    q_b[5] = -0.5  # the tool swings about joint 6 through q6 = 0 (joints 5 and 7 aligned)
    assert wrist_condition_number(model, q_a) == pytest.approx(1 / math.tan(0.25), rel=1e-9)  # cot(|q6|/2)
    chk = check_cartesian_line(model, q_a, kinematics.fk(model, q_b))
    assert chk.status == "singular" and not chk.ok and chk.speed_scale == 0.0
    assert chk.max_condition > 30 and "wrist singularity" in chk.reason
    q6 = np.array(chk.path)[:, 5]
    assert np.abs(q6).min() < math.atan(1 / 30) * 2 + 1e-9  # it did walk up to |q6| < 3.8°
    T_up = kinematics.fk(model, q_a)
    T_up[2, 3] += 0.05  # 5 cm straight up, far from the singularity
    ok = check_cartesian_line(model, q_a, T_up)
    assert ok.ok and ok.speed_scale == 1.0 and ok.max_condition < 17


def test_grasp_refused_on_a_stale_pose(tmp_path):
    # wrist camera covered from 2.2 s after the start of tracking until after it ends: the
    # watchdog holds; the arm holds and re-detects for grasp_redetect_s, then refuses
    cfg = DemoConfig(**QUICK, travel_m=0.03, occlusion_s=(2.2, 30.0), grasp_redetect_s=1.0)
    res = run_demo(None, tmp_path, cfg)
    assert res.status == "failed"
    g = res.phases["grasp"]
    assert g["status"] == "failed" and "no fresh, confirmed pose" in g["reason"] and "holding" in g["reason"]
    assert res.phases["confirm"]["redetect_s"] == pytest.approx(1.0, abs=0.02)
    assert res.phases["confirm"]["last_pose_age_s"] > 3.0
    ev = read_log(tmp_path / "log.jsonl")
    _jerk_ok(ev, res)
    truth = [e for e in ev if e["kind"] == "truth"]
    t_end_track = next(e["t"] for e in ev if e["kind"] == "phase" and e["phase"] == "track" and e["event"] == "end")
    book = np.array([e["T_base_obj"] for e in truth if e["t"] >= t_end_track])
    assert np.abs(book[:, :3, 3] - book[0, :3, 3]).max() < 1e-4  # the book was not touched
    tcp = np.array([e["T_base_tcp"] for e in truth if e["t"] >= t_end_track])
    assert np.linalg.norm(tcp[:, :3, 3] - tcp[0, :3, 3], axis=1).max() < 0.01  # the arm stayed where it held
    m = write_report(tmp_path, video=False)
    assert m["grasp"]["status"] == "failed" and "no fresh" in m["grasp"]["reason"]
    assert m["goals"]["lift_cm"]["pass"] is False and m["goals"]["lift_cm"]["value"] == 0.0
    # nothing was held, so there is no slip figure: NaN in the run (null in the files), "—" in the report
    assert math.isnan(g["drift_m"]) and m["grasp"]["drift_m"] is None
    assert "lifted 0.0 cm, held 0.0 s, slip — mm" in (tmp_path / "tables.md").read_text()
    assert "NaN" not in (tmp_path / "metrics.json").read_text()


def test_an_interrupt_stops_the_grasp_at_its_next_progress_report(tmp_path):
    # cmd_demo raises a pending SIGINT/SIGTERM again at each progress report; the grasp
    # reports about every simulated second, so it stops there (not at the end of the grasp)
    said = []

    def progress(phase, msg):
        said.append((phase, msg))
        if phase == "grasp" and "t =" in msg:
            raise KeyboardInterrupt("SIGTERM")

    res = run_demo(None, tmp_path, DemoConfig(**QUICK, travel_m=0.02, speed_m_s=0.05), progress=progress)
    assert res.status == "interrupted" and res.reason == "SIGTERM during grasp", res.reason
    ev = read_log(tmp_path / "log.jsonl")
    t0 = next(e["t"] for e in ev if e["kind"] == "phase" and e["phase"] == "grasp" and e["event"] == "start")
    t_last = max(e["t"] for e in ev if e["kind"] == "control")
    assert 1.0 - 1e-9 <= t_last - t0 <= 1.0 + 0.02  # the first report, one simulated second in (the grasp takes > 8 s); 1e-9: the ticker's own tolerance on summed time steps
    assert "grasp" not in {e["phase"] for e in ev if e["kind"] == "phase" and e["event"] == "end"}
    assert ev[-1]["kind"] == "result" and ev[-1]["status"] == "interrupted" and "command_limits" in ev[-1]["phases"]


def test_book_motion_profile():
    T0 = np.eye(4)
    f, t_end = book_motion(T0, 1.0, (0, 1, 0), 0.05, 0.08, ramp_s=0.5)
    assert f(0.0)[1, 3] == 0.0 and f(1.0)[1, 3] == 0.0
    t = np.linspace(0, t_end + 1, 4001)
    y = np.array([f(ti)[1, 3] for ti in t])
    v = np.gradient(y, t)
    assert y.max() == pytest.approx(0.08, abs=1e-9) and y.min() == pytest.approx(-0.08, abs=1e-9)
    assert abs(y[-1]) < 1e-12 and np.abs(v).max() == pytest.approx(0.05, rel=0.01)
    assert t_end == pytest.approx(1.0 + 4 * 0.08 / 0.05 + 3 * 0.5, abs=1e-9)


def test_demo_end_to_end_meets_the_goals(tmp_path):
    res = run_demo(None, tmp_path, DemoConfig(**QUICK, travel_m=0.05))
    assert res.status == "completed", res.reason
    m = write_report(tmp_path, video=False)
    g = m["goals"]
    for key in ("approach_position_mm", "approach_rotation_deg", "tracking_rmse_mm", "tracking_accuracy_pct", "lift_cm", "held_s", "jerk_below_paper", "snap_below_paper"):
        assert g[key]["pass"], (key, g[key])
    assert m["tracking"]["target_travel_m"] > 0.09  # the book really moved ±5 cm
    ev = read_log(tmp_path / "log.jsonl")
    _limits_ok(ev)
    _jerk_ok(ev, res)
    for f in ("log.jsonl", "metrics.json", "tables.md", "report.html", "joints.png", "path.png", "pose_error.png"):
        assert (tmp_path / f).is_file(), f
    assert "| JERK paper (deg/s³) | 0.39 |" in (tmp_path / "tables.md").read_text()


def test_occlusion_one_second_holds_then_reacquires(tmp_path):
    cfg = DemoConfig(**QUICK, travel_m=0.03, occlusion_s=(1.5, 2.5), grasp=False, track_s=6.0)
    res = run_demo(None, tmp_path, cfg)
    assert res.status == "completed", res.reason
    tr = res.phases["track"]
    states = [s for _, s, _ in tr["transitions"]]
    assert states == ["tracking", "holding", "tracking"]
    t_track0 = next(e["t"] for e in read_log(tmp_path / "log.jsonl", ("phase",)) if e["phase"] == "track" and e["event"] == "start")
    t_hold, t_back = tr["transitions"][1][0] - t_track0, tr["transitions"][2][0] - t_track0
    assert 1.5 < t_hold <= 1.5 + 0.3 + 0.1 and 2.5 <= t_back < 2.5 + 0.4
    ev = read_log(tmp_path / "log.jsonl")
    q, qd, ctl = _limits_ok(ev)
    track = [e for e in ctl if e["phase"] == "track"]
    t = np.array([e["t"] for e in track]) - t_track0
    v = np.array([e["qd_cmd"] for e in track])
    assert np.abs(v[(t > t_hold + 0.6) & (t < 2.5)]).max() < 1e-9  # came to rest and held
    m = write_report(tmp_path, video=False)
    assert m["vision"]["recall"] > 0.95 and m["vision"]["precision"] == 1.0
    # caught up after the re-acquisition (tool vs target offset, ground truth)
    truth = [e for e in ev if e["kind"] == "truth" and e["phase"] == "track"]
    tt = np.array([e["t"] for e in truth]) - t_track0
    T_des = np.array([e["T_base_obj"] for e in truth]) @ np.array(next(e for e in ev if e["kind"] == "meta")["T_obj_tcp_track"])
    err = np.linalg.norm(np.array([e["T_base_tcp"] for e in truth])[:, :3, 3] - T_des[:, :3, 3], axis=1)
    assert err[(tt > 1.5) & (tt < 2.5)].max() > 0.005  # the book moved away while hidden
    assert np.sqrt(np.mean(err[tt > t_back + 1.2] ** 2)) < 0.005


def test_dropped_frames(tmp_path):
    cfg = DemoConfig(**QUICK, travel_m=0.03, drop_rate=0.3, grasp=False, track_s=4.5)
    res = run_demo(None, tmp_path, cfg)
    assert res.status == "completed", res.reason
    tr = res.phases["track"]
    assert tr["dropped"] >= 10 and tr["accepted"] >= tr["frames"] - 1  # the last one may still be in flight (75 ms latency)
    _limits_ok(read_log(tmp_path / "log.jsonl"))
    m = write_report(tmp_path, video=False)
    assert m["tracking"]["position_rmse_moving_m"] < 0.008  # 5 frames lost in a row make it hold once
    assert m["vision"]["tracking_accuracy"] >= 0.99


def test_target_out_of_reach_stops_smoothly(tmp_path):
    # the book slides 0.6 m away at 10 cm/s (0.5 s ramps): the run ends as it reaches the far end,
    # 0.45 m beyond what the stretched arm can face from 15 cm
    cfg = DemoConfig(**QUICK, motion_axis=(1.0, 0.0, 0.0), travel_m=0.6, speed_m_s=0.1, settle_s=0.5, grasp=False, track_s=7.0)
    res = run_demo(None, tmp_path, cfg)
    assert res.status == "completed", res.reason
    ev = read_log(tmp_path / "log.jsonl")
    q, qd, ctl = _limits_ok(ev)
    meta = next(e for e in ev if e["kind"] == "meta")
    lo, hi = np.array(meta["q_lower"]), np.array(meta["q_upper"])
    track = [e for e in ctl if e["phase"] == "track"]
    qt = np.array([e["q_cmd"] for e in track])
    assert np.min(np.minimum(qt - lo, hi - qt)) > math.radians(0.9)  # never at a limit
    truth = [e for e in ev if e["kind"] == "truth" and e["phase"] == "track"]
    T_des = np.array([e["T_base_obj"] for e in truth]) @ np.array(meta["T_obj_tcp_track"])
    T_tcp = np.array([e["T_base_tcp"] for e in truth])
    err = np.linalg.norm(T_des[:, :3, 3] - T_tcp[:, :3, 3], axis=1)
    assert err[-1] > 0.2  # out of reach indeed: the tool could not follow
    v = np.array([e["qd_cmd"] for e in track])
    # at the boundary the arm only slides slowly with the boundary point nearest the target
    # (instead of straining at the singularity): an order of magnitude below its following speed
    assert np.abs(v[-200:]).max() < 0.2 < np.abs(v).max()
    qdd = np.diff(v, axis=0) / 0.01
    assert np.all(np.abs(qdd) <= np.array(meta["qdd_max"]) * (1 + 1e-6))  # and smoothly


def test_malformed_scenario_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[objects]]\nname = "book"\nshape = "box"\nsize = [0.15, -0.21, 0.03]\nxyz = [0.8, 0, 0.9]\n')
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.size"):
        run_demo(bad, tmp_path / "out", DemoConfig(**QUICK))
    ev = read_log(tmp_path / "out" / "log.jsonl")
    assert ev[-1]["kind"] == "result" and ev[-1]["status"] == "failed" and "size" in ev[-1]["reason"]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    p = subprocess.run([sys.executable, "-m", "labarm.experiments.cli", "demo", "--scenario", str(bad), "--out", str(tmp_path / "cli")], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2 and "objects[0].size" in p.stderr and "Traceback" not in p.stderr
    assert (tmp_path / "cli" / "metrics.json").is_file()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_run_keeps_its_record(tmp_path, sig):
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "labarm.experiments.cli", "demo", "--quick", "--no-video", "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    try:
        for line in proc.stderr:
            if "track" in line and "t =" in line:  # one simulated second into the tracking phase
                break
        proc.send_signal(sig)
        stdout, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    ev = read_log(out / "log.jsonl")
    kinds = {e["kind"] for e in ev}
    assert {"meta", "phase", "control", "truth", "frame"} <= kinds
    assert any(e["kind"] == "phase" and e["phase"] == "approach" and e["event"] == "end" for e in ev)
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        m = json.loads((out / "metrics.json").read_text())
        assert m["run"]["status"] == "interrupted" and m["approach"]["goal_position_error_m"] < 1e-4
        assert "goal" in stdout  # the summary table still printed
    else:
        m = write_report(out, video=False)  # a killed run: the report is made afterwards from the log
        assert m["run"]["status"].startswith("incomplete")
        assert m["approach"]["goal_position_error_m"] < 1e-4
        assert m["tracking"].get("unavailable") or m["tracking"]["samples"] > 0
