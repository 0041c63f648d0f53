"""labarm.tasks: the task file format (errors name the field), the runner on a SimCell
(ground truth, which the skills never read), the report, and ``labarm run`` as a user meets it."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from labarm.errors import LabarmError, TaskError
from labarm.tasks import check_names, find_task, load_task, shipped_tasks, task_from_dict

ENV = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
CLI = [sys.executable, "-m", "labarm.cli"]
DEFAULT_NAMES = dict(objects=["book", "microplate", "reagent_bottle"], stations=["drop_zone"], cameras=["scene", "wrist"], poses=["home"])


def _task(*steps, **top):
    return task_from_dict({"name": "t", "steps": list(steps), **top})


# ------------------------------------------------------------------------------------------
# the file format
# ------------------------------------------------------------------------------------------


def test_place_book_is_shipped_and_reads_as_written():
    assert "place_book" in shipped_tasks()
    t = find_task("place_book")
    assert t.name == "place_book" and t.seed == 0 and t.scenario.name == "default.toml"
    assert [(s.label, s.skill) for s in t.steps] == [("locate", "locate"), ("approach", "approach"), ("track", "track"), ("grasp", "grasp"), ("lift", "lift"), ("transfer", "place"), ("verify_place", "verify_place")]
    assert [s.skill for s in t.finally_steps] == ["home"]
    assert t.steps[0].args == {"obj": "book", "camera": "scene"}
    assert t.steps[2].args == {"obj": "book", "until_settled": True, "max_s": 4.0}
    assert t.steps[5].args == {"target": "drop_zone"} and t.steps[6].args == {"obj": "book", "station": "drop_zone"}
    placed = t.verify[0]
    assert placed.check == "placed" and placed.args == {"object": "book", "station": "drop_zone", "within_mm": 5.0, "within_deg": 3.0}
    assert [c.check for c in t.verify] == ["placed", "released", "no_contact", "command_limits"]
    assert t.verify[2].args["during"] == ("transfer",)
    check_names(t, **DEFAULT_NAMES)  # every name it uses exists in the default scene


def test_values_are_typed_and_degrees_become_radians():
    t = _task({"skill": "locate", "object": "book", "consistency_deg": 2.0, "confirm_frames": 4},
              {"skill": "move_to", "q_deg": [0, 90, 0, -90, 0, 45, 0], "speed_scale": 1},
              {"skill": "move_to", "tcp_xyz": [0.5, 0.0, 0.4], "tcp_rpy_deg": [180, 0, 90]},
              {"skill": "place", "xyz": [0.7, -0.1, -0.1], "rpy_deg": [0, 0, 90]})
    loc, mq, mt, pl = t.steps
    assert loc.args["consistency_rad"] == pytest.approx(math.radians(2.0)) and loc.args["confirm_frames"] == 4 and isinstance(loc.args["confirm_frames"], int)
    assert np.allclose(mq.args["target"], np.radians([0, 90, 0, -90, 0, 45, 0])) and isinstance(mq.args["speed_scale"], float)
    T = mt.args["target"]
    assert T.shape == (4, 4) and np.allclose(T[:3, 3], [0.5, 0.0, 0.4])
    assert np.allclose(T[:3, 2], [0, 0, -1], atol=1e-12) and np.allclose(T[:3, 0], [0, 1, 0], atol=1e-12)  # Rz(90) Rx(180): tool z down, x along base y
    assert np.allclose(pl.args["target"][:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert [s.label for s in t.steps] == ["locate", "move_to", "move_to_2", "place"]


@pytest.mark.parametrize("data, message", [
    ({"name": "t", "steps": [{"skill": "fly"}]}, r"^steps\[0\]\.skill: unknown skill 'fly'; known: approach, grasp, hold, home, lift, locate, locate_fixture, move_to, place, track, verify_place$"),
    ({"name": "t", "steps": [{"object": "book"}]}, r"^steps\[0\]\.skill: required; known: approach"),
    ({"name": "t", "steps": [{"skill": "locate", "object": "book", "speed": 1}]}, r"^steps\[0\]\.speed: unknown argument of skill 'locate'; known: camera, confirm_frames, consistency_deg, consistency_m, max_age_s, min_confidence, motion, name, object, timeout_s$"),
    ({"name": "t", "steps": [{"skill": "locate"}]}, r"^steps\[0\]\.object: required by skill 'locate'$"),
    ({"name": "t", "steps": [{"skill": "home"}, {"skill": "track", "object": "book", "max_s": "long"}]}, r"^steps\[1\]\.max_s: expected a finite number, got 'long'$"),
    ({"name": "t", "steps": [{"skill": "track", "object": "book", "until_settled": 1}]}, r"^steps\[0\]\.until_settled: expected true or false, got 1$"),
    ({"name": "t", "steps": [{"skill": "move_to"}]}, r"^steps\[0\]: move_to needs exactly one target: pose"),
    ({"name": "t", "steps": [{"skill": "move_to", "q_deg": [0, "a"]}]}, r"^steps\[0\]\.q_deg\[1\]: expected a finite number"),
    ({"name": "t", "steps": [{"skill": "place"}]}, r"^steps\[0\]: place needs exactly one target: station"),
    ({"name": "t", "steps": [{"skill": "home"}], "finally": [{"skill": "home", "name": "home"}]}, r"^finally\[0\]\.name: duplicate step name 'home'"),
    ({"name": "t", "steps": [{"skill": "home"}], "verify": [{"check": "gone"}]}, r"^verify\[0\]\.check: unknown check 'gone'; known: at_goal, command_limits, held, no_contact, placed, released, smooth, tracked, wall_time$"),
    ({"name": "t", "steps": [{"skill": "home"}], "verify": [{"check": "no_contact", "during": ["transfer"]}]}, r"^verify\[0\]\.during\[0\]: unknown step 'transfer'; known: home$"),
    ({"name": "t", "steps": [{"skill": "home"}], "verify": [{"check": "placed", "object": "book", "station": "s", "within_mm": -1}]}, r"^verify\[0\]\.within_mm: must be > 0"),
    ({"name": "t", "steps": [{"skill": "home"}], "verify": [{"check": "placed", "object": "book"}]}, r"^verify\[0\]\.station: required by check 'placed'$"),
    ({"name": "t", "steps": []}, r"^steps: required"),
    ({"steps": [{"skill": "home"}]}, r"^name: required"),
    ({"name": "t", "steps": [{"skill": "home"}], "stepz": []}, r"^stepz: unknown key; allowed at the top: description, finally, name, scenario, seed, steps, verify$"),
    ({"name": "t", "steps": [{"skill": "home"}], "seed": -1}, r"^seed: expected an integer >= 0"),
    ({"name": "t", "steps": [{"skill": "home"}], "scenario": "nowhere"}, r"^scenario: no shipped scenario or file 'nowhere'.*shipped: default, labware, labware_wide, tracking$"),
])
def test_malformed_tasks_name_the_field(data, message):
    with pytest.raises(TaskError, match=message):
        task_from_dict(data)


@pytest.mark.parametrize("step, message", [
    ({"skill": "place", "station": "x"}, r"^steps\[1\]\.station: unknown station 'x'; known: drop_zone$"),
    ({"skill": "locate", "object": "flask"}, r"^steps\[1\]\.object: unknown object 'flask'; known: book, microplate, reagent_bottle$"),
    ({"skill": "locate", "object": "book", "camera": "top"}, r"^steps\[1\]\.camera: unknown camera 'top'; known: scene, wrist$"),
    ({"skill": "move_to", "pose": "ready"}, r"^steps\[1\]\.pose: unknown pose 'ready'; known: home$"),
])
def test_unknown_names_list_the_known_ones(step, message):
    t = _task({"skill": "home"}, step)
    with pytest.raises(TaskError, match=message):
        check_names(t, **DEFAULT_NAMES)


def test_the_demo_task_reads_its_motion_and_goals():
    from labarm.scenario import Linear

    t = find_task("demo")
    assert [s.label for s in t.steps] == ["locate", "approach", "track", "settle", "grasp", "lift", "hold"] and t.finally_steps == ()
    obj, motion = t.steps[2].motion
    assert obj == "book" and motion == Linear((0.0, 0.05, 0.0), duration_s=2.1, start_s=1.0, back_and_forth=True, ramp_s=0.5)
    assert np.linalg.norm(motion.velocity_mps) == pytest.approx(0.05)  # 5 cm/s, legs of 8 cm with 0.5 s ramps
    assert motion.offset(1.0 + 2.1)[0][1] == pytest.approx(0.08) and motion.offset(1.0 + 4 * 2.1)[0][1] == pytest.approx(0.0, abs=1e-12)
    assert t.steps[2].args == {"obj": "book", "duration_s": 9.4} and t.steps[3].motion is None
    assert {c.check: c.args for c in t.verify}["tracked"] == {"step": "track", "object": "book", "within_mm": 5.0, "min_accuracy_pct": 99.0, "skip_s": None}
    assert [c.check for c in t.verify] == ["at_goal", "smooth", "tracked", "held", "command_limits", "wall_time"]
    check_names(t, **DEFAULT_NAMES)


@pytest.mark.parametrize("motion, message", [
    ({"type": "linear", "velocity_mps": [0, 0.05, 0]}, r"^steps\[0\]\.motion\.object: required"),
    ({"object": "book", "type": "spiral"}, r"^steps\[0\]\.motion\.type: unknown motion 'spiral'; known: circular, linear$"),
    ({"object": "book", "type": "linear"}, r"^steps\[0\]\.motion\.velocity_mps: required by a linear motion$"),
    ({"object": "book", "type": "linear", "velocity_mps": [0, 1]}, r"^steps\[0\]\.motion\.velocity_mps: expected a list of 3 finite numbers"),
    ({"object": "book", "type": "circular", "radius_m": 0.05, "period_s": 0}, r"^steps\[0\]\.motion\.period_s: must be > 0"),
    ({"object": "book", "type": "circular", "radius_m": 0.05, "period_s": 6, "speed": 1}, r"^steps\[0\]\.motion\.speed: unknown key of a circular motion; known: axis, object, period_s, radius_m, rotate, start_s, type$"),
])
def test_malformed_step_motions_name_the_field(motion, message):
    with pytest.raises(TaskError, match=message):
        _task({"skill": "track", "object": "book", "duration_s": 2.0, "motion": motion})


def test_a_moving_object_must_exist_and_checks_name_their_steps():
    t = _task({"skill": "track", "object": "book", "duration_s": 2.0, "motion": {"object": "flask", "type": "linear", "velocity_mps": [0, 0.05, 0]}})
    with pytest.raises(TaskError, match=r"^steps\[0\]\.motion\.object: unknown object 'flask'; known: book, microplate, reagent_bottle$"):
        check_names(t, **DEFAULT_NAMES)
    with pytest.raises(TaskError, match=r"^verify\[0\]\.step: unknown step 'approach'; known: home$"):
        _task({"skill": "home"}, verify=[{"check": "at_goal", "step": "approach"}])
    with pytest.raises(TaskError, match=r"^verify\[0\]\.within_s: required by check 'wall_time'$"):
        _task({"skill": "home"}, verify=[{"check": "wall_time"}])


def test_files_toml_and_yaml_and_their_errors(tmp_path):
    y = tmp_path / "t.yaml"
    y.write_text("name: y\nscenario: default\nsteps:\n  - skill: locate\n    object: book\n  - {skill: lift, height_m: 0.05}\n")
    t = load_task(y)
    assert t.name == "y" and t.steps[1].args == {"height_m": 0.05} and t.source == y.resolve()
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[[steps]]\nskill = "place"\nstation = 3\n')
    with pytest.raises(TaskError, match=r"^task bad\.toml: steps\[0\]\.station: expected a string, got 3$"):
        load_task(bad)
    (tmp_path / "syn.toml").write_text("name = ")
    with pytest.raises(TaskError, match=r"^task syn\.toml: TOML syntax error"):
        load_task(tmp_path / "syn.toml")
    with pytest.raises(TaskError, match=r"^task: 'nope' is neither a file nor a shipped task; shipped: .*place_book"):
        find_task("nope")
    assert issubclass(TaskError, LabarmError) and issubclass(TaskError, ValueError)


# ------------------------------------------------------------------------------------------
# the runner on a simulated cell
# ------------------------------------------------------------------------------------------

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def place_book(tmp_path_factory):
    """place_book run once in-process into a RunLog, then its report."""
    from labarm import lie
    from labarm.cell import SimCell
    from labarm.tasks import run_task
    from labarm.tasks.log import RunLog, read_log
    from labarm.tasks.report import save_snapshot, write_task_report

    out = tmp_path_factory.mktemp("place_book")
    task = find_task("place_book")
    cell = SimCell.from_scenario(task.scenario, quick=True)
    cell.record_commands()
    said = []
    with RunLog(out / "log.jsonl") as log:
        res = run_task(task, cell, recorder=log, progress=lambda label, msg: said.append((label, msg)), snapshot=lambda n, f: save_snapshot(out, n, f))
    T_true = cell.truth.T_base_obj("book")
    T_goal = cell.world.station_goal("drop_zone", "book")
    e = lie.pose_error(T_true, T_goal)
    m = write_task_report(out)
    return dict(res=res, cell=cell, out=out, said=said, events=read_log(out / "log.jsonl"), m=m, err=(float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))))


def test_place_book_passes_its_ground_truth_verification(place_book):
    r, cell = place_book["res"], place_book["cell"]
    assert r.ok, r.reason
    assert [s.label for s in r.steps] == ["locate", "approach", "track", "grasp", "lift", "transfer", "verify_place"] and [s.label for s in r.finally_steps] == ["home"]
    assert all(s.ok for s in r.steps + r.finally_steps) and r.unverified == ()
    dp, dr = place_book["err"]  # recomputed here from the simulator
    assert dp < 0.005 and dr < math.radians(3.0), (dp * 1e3, math.degrees(dr))
    placed = r.check("placed")
    assert placed.ok and placed.figures["position_error_mm"] == pytest.approx(dp * 1e3, abs=0.05)
    vp = r.step("verify_place").result  # the book re-located by the wrist camera (no ground truth): 1.47 vs 1.47 mm at seed 0
    assert vp.ok and vp.position_error_mm == pytest.approx(dp * 1e3, abs=0.5) and vp.judged_deg == pytest.approx(math.degrees(dr), abs=0.5)  # the book rests: the hold after the check moved it < 0.05 mm
    assert placed.figures["rotation_error_deg"] == pytest.approx(math.degrees(dr), abs=0.01)
    assert r.check("released").ok and not cell.truth.is_grasped("book")
    nc = r.check("no_contact")
    assert nc.ok and nc.figures["contacts"] == 0 and nc.figures["during"] == ["transfer"]
    cl = r.check("command_limits")
    assert cl.ok and r.command_limits["ok"] and 0 < r.command_limits["max_jerk_fraction"] <= 1.0
    assert r.command_limits["samples"] == len(cell.robot.t)  # every command of the task
    # the world model knows where the book is and that nothing is held; the arm is home
    assert cell.world.held is None and cell.world.belief("book").source == "wrist"  # re-located by verify_place
    assert np.max(np.abs(cell.robot.read().q - cell.world.pose("home"))) < 1e-3


def test_results_flow_between_steps(place_book):
    r = place_book["res"]
    track, grasp = r.step("track"), r.step("grasp")
    assert track.result.camera == "wrist" and track.result.settled
    # the grasp acted on the tracked pose (fresh, from the wrist camera): no re-detection
    assert grasp.result.pose_source == "wrist" and grasp.result.redetect_s == 0.0
    assert np.allclose(grasp.result.T_base_obj, track.result.T_base_obj)
    assert r.step("transfer").result.station == "drop_zone" and r.step("transfer").result.obj == "book"
    assert r.sim_s > sum(s.duration_s for s in r.steps + r.finally_steps) - 1e-6 and r.wall_s > 0


def test_the_log_holds_typed_step_events_in_order(place_book):
    evs = place_book["events"]
    kinds = [e["kind"] for e in evs]
    assert kinds[0] == "task_started" and kinds[-1] == "task_ended"
    steps = [(e["kind"], e["label"]) for e in evs if e["kind"] in ("step_started", "step_ended")]
    labels = ["locate", "approach", "track", "grasp", "lift", "transfer", "verify_place", "home"]
    assert steps == [(k, lab) for lab in labels for k in ("step_started", "step_ended")]
    # the skills' own events sit inside their step
    i0 = next(i for i, e in enumerate(evs) if e["kind"] == "step_started" and e["label"] == "grasp")
    i1 = next(i for i, e in enumerate(evs) if e["kind"] == "step_ended" and e["label"] == "grasp")
    inner = [e["skill"] for e in evs[i0:i1] if e["kind"] == "skill_started"]
    assert inner == ["grasp", "move_to"]
    assert sum(e["kind"] == "commanded" for e in evs) == len(place_book["cell"].robot.t)
    assert [e["label"] for e in evs if e["kind"] == "check_ended"] == ["placed", "released", "no_contact", "command_limits"]
    assert evs[-1]["status"] == "succeeded"
    assert ("transfer", "step 6/7: place") in place_book["said"] and ("home", "finally 1/1: home") in place_book["said"]


def test_report_from_the_log(place_book):
    m, out = place_book["m"], place_book["out"]
    assert m["run"]["ok"] and m["run"]["status"] == "succeeded" and m["task"]["task"] == "place_book"
    assert [(s["label"], s["status"]) for s in m["steps"]] == [(lab, "succeeded") for lab in ["locate", "approach", "track", "grasp", "lift", "transfer", "verify_place", "home"]]
    assert m["not_run"] == [] and m["unverified"] == []
    placed = next(c for c in m["verification"] if c["label"] == "placed")
    assert placed["figures"]["position_error_mm"] == pytest.approx(place_book["res"].check("placed").figures["position_error_mm"])
    assert json.loads((out / "metrics.json").read_text()) == m
    page = (out / "report.html").read_text()
    for text in ("labarm task: place_book", "transfer", "scene camera at the start", "scene camera at the end", "commanded joints", "no arm contact with the scene during transfer"):
        assert text in page
    assert (out / "joints.png").stat().st_size > 10_000 and (out / "scene_start.png").is_file()
    assert not list(out.glob(".*.tmp"))


def test_a_killed_run_still_gets_a_report(tmp_path, place_book):
    """The log of a run killed in its fourth step: steps not finished and not run are named."""
    from labarm.tasks.report import write_task_report

    evs = place_book["events"]
    i = next(k for k, e in enumerate(evs) if e["kind"] == "step_started" and e["label"] == "grasp")
    (tmp_path / "log.jsonl").write_text("".join(json.dumps(e) + "\n" for e in evs[: i + 3]) + '{"kind": "contr')
    m = write_task_report(tmp_path)
    assert m["run"]["status"].startswith("incomplete") and not m["run"]["ok"]
    assert [(s["label"], s["status"]) for s in m["steps"]][-2:] == [("track", "succeeded"), ("grasp", "not finished")]
    assert [s["label"] for s in m["not_run"]] == ["lift", "transfer", "verify_place", "home"]
    assert "not finished" in (tmp_path / "report.html").read_text()


FAILING = """\
name = "fails"
scenario = "default"
[[steps]]
skill = "locate"
object = "book"
[[steps]]
skill = "grasp"
object = "microplate"
[[steps]]
skill = "lift"
[[finally]]
skill = "hold"
duration_s = 0.3
[[verify]]
check = "released"
object = "book"
"""


def test_a_failing_step_stops_the_task_and_finally_runs():
    from labarm.cell import SimCell
    from labarm.outcome import Status
    from labarm.tasks import run_task

    task = task_from_dict(__import__("tomllib").loads(FAILING))
    cell = SimCell.from_scenario(quick=True)
    r = run_task(task, cell)
    assert r.status is Status.REFUSED and not r.ok  # the Hand-E cannot span the plate (docs/labware.md)
    assert [(s.label, s.status) for s in r.steps] == [("locate", Status.SUCCEEDED), ("grasp", Status.REFUSED)]  # lift never ran
    assert "grasp impossible" in r.reason and r.reason.startswith("grasp: ")
    assert [(s.label, s.ok) for s in r.finally_steps] == [("hold", True)] and r.finally_steps[0].duration_s == pytest.approx(0.3, abs=0.02)
    assert r.check("released").ok  # verification still reports the state of the cell
    assert cell.truth.contact_log == []


def test_run_exits_1_on_a_failed_step_and_writes_the_report(tmp_path):
    f = tmp_path / "fails.toml"
    f.write_text(FAILING)
    out = tmp_path / "out"
    p = subprocess.run(CLI + ["run", str(f), "--quick", "--out", str(out)], capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 1, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and "labarm run: fails: refused (grasp: refused: grasp impossible" in p.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert [(s["label"], s["status"]) for s in m["steps"]] == [("locate", "succeeded"), ("grasp", "refused"), ("hold", "succeeded")]
    assert m["not_run"] == [{"label": "lift", "skill": "lift", "section": "steps"}]
    assert "refused" in (out / "report.html").read_text()
    assert "task fails: refused" in p.stdout


@pytest.mark.parametrize("args, message", [
    (["nope"], "labarm: error: task: 'nope' is neither a file nor a shipped task; shipped: "),
    (["BAD"], "labarm: error: task bad.toml: steps[0].station: unknown station 'shelf'; known: drop_zone"),
    (["place_book", "--seed", "-1"], "labarm: error: --seed: expected an integer >= 0, got -1"),
])
def test_run_usage_errors_are_one_line_exit_2_and_write_nothing(tmp_path, args, message):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[[steps]]\nskill = "place"\nstation = "shelf"\n')
    out = tmp_path / "out"
    p = subprocess.run(CLI + ["run", *[str(bad) if a == "BAD" else a for a in args], "--out", str(out)], capture_output=True, text=True, env=ENV, timeout=60)
    assert p.returncode == 2 and p.stderr.startswith(message) and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()


def test_sigterm_mid_run_writes_the_report_and_exits_143(tmp_path):
    from labarm.cli.outdir import prepare_out_dir
    from labarm.tasks.log import read_log

    out = tmp_path / "run"
    proc = subprocess.Popen(CLI + ["run", "place_book", "--quick", "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        for line in proc.stderr:
            if "step 3/7: track" in line:
                break
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 143, stderr[-3000:]
    assert "Traceback" not in stderr
    ev = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert ev == read_log(out / "log.jsonl") and ev[-1]["kind"] == "signal" and ev[-1]["signal"] == "SIGTERM"
    assert ev[-2]["kind"] == "task_ended" and ev[-2]["status"] == "interrupted"
    m = json.loads((out / "metrics.json").read_text())
    assert m["run"]["interrupted"] and m["run"]["signal"] == "SIGTERM" and not m["run"]["ok"]
    last = m["steps"][-1]
    assert last["status"] == "interrupted" and "SIGTERM" in last["reason"] and last["label"] in ("track", "grasp")
    assert "home" in [s["label"] for s in m["not_run"]]  # finally does not run after a stop request
    assert m["command_limits"]["ok"] is True
    assert "INTERRUPTED by SIGTERM" in (out / "report.html").read_text() and "INTERRUPTED by SIGTERM" in stdout
    prepare_out_dir(out, force=True).release()  # the lock ended with the run


@pytest.fixture(scope="module")
def demo():
    """The shipped demo task once on a quick SimCell."""
    from labarm.cell import SimCell
    from labarm.tasks import run_task

    task = find_task("demo")
    cell = SimCell.from_scenario(task.scenario, quick=True)
    T_book0 = cell.truth.T_base_obj("book")
    evs = []
    res = run_task(task, cell, recorder=evs.append)
    return dict(res=res, cell=cell, T_book0=T_book0, events=evs)


def test_the_demo_task_meets_the_demo_goals(demo):
    r, cell = demo["res"], demo["cell"]
    assert r.ok, r.reason
    g = r.check("at_goal").figures
    assert g["position_error_mm"] < 0.1 and g["rotation_error_deg"] < 0.05 and g["ik_position_error_mm"] < 1e-3
    tr = r.check("tracked").figures
    assert 0 < tr["position_rmse_mm"] <= 5.0 and tr["accuracy_pct"] >= 99.0 and tr["frames"] >= 100
    assert tr["object_travel_m"] == pytest.approx(0.08, abs=0.003)  # the book went 8 cm out and back, twice (truth)
    assert tr["window_s"][0] == pytest.approx(r.step("track").t_start_s + 1.0, abs=0.011)  # from the motion's start
    h = r.check("held").figures
    assert h["lift_m"] == pytest.approx(0.08, abs=0.005) and h["held_s"] == pytest.approx(2.0, abs=0.011) and h["grasped_all_along"] and h["slip_m"] < 0.002
    assert cell.truth.is_grasped("book") and cell.truth.T_base_obj("book")[2, 3] - demo["T_book0"][2, 3] == pytest.approx(0.08, abs=0.005)
    sm = r.check("smooth").figures
    assert len(sm["jerk_deg_s3"]) == 7 and all(x < p for x, p in zip(sm["jerk_deg_s3"], sm["paper_jerk_deg_s3"])) and sm["jerk_below_paper"] and sm["snap_below_paper"]
    assert r.check("command_limits").ok and r.check("wall_time").figures["wall_s"] < 180


def test_the_scene_moves_the_object_only_during_its_step(demo):
    r, cell = demo["res"], demo["cell"]
    # the hand let go after the tracking step: the book rests on the bench, back where it started
    T_settle = r.step("settle").result.T_base_obj
    assert np.linalg.norm(T_settle[:3, 3] - demo["T_book0"][:3, 3]) < 0.005
    assert not cell.sim.is_held("book")
    frames = [e for e in demo["events"] if e["kind"] == "frame" and e.get("phase") == "track"]
    assert len(frames) >= 100  # the loop's frame records still reach the recorder


# -- the demo's options as task/cell parts (labarm.tasks.demo) -----------------------------------


def test_demo_task_options_change_the_line_and_the_steps():
    from labarm.errors import InputError
    from labarm.scenario import Linear
    from labarm.tasks.demo import demo_task

    t = demo_task()  # the shipped task as written: 8 cm legs at 5 cm/s with 0.5 s ramps, 4 legs from 1 s
    tr = next(s for s in t.steps if s.label == "track")
    obj, mo = tr.motion
    assert obj == "book" and isinstance(mo, Linear) and mo.back_and_forth
    assert mo.duration_s == pytest.approx(0.08 / 0.05 + 0.5) and tr.args["duration_s"] == pytest.approx(1.0 + 4 * 2.1)
    assert [s.label for s in t.steps] == [s.label for s in find_task("demo").steps]
    # a leg covers v·(duration − ramp): the offset at the end of the first leg is the leg length
    q = demo_task(speed_m_s=0.1, leg_m=0.04, grasp=False, track_s=6.0)
    obj, mo = next(s for s in q.steps if s.label == "track").motion
    assert mo.offset(mo.start_s + mo.duration_s)[0] == pytest.approx([0.0, 0.04, 0.0], abs=1e-12)
    assert mo.offset(mo.start_s + 2 * mo.duration_s)[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert next(s for s in q.steps if s.label == "track").args["duration_s"] == 6.0
    assert not {"grasp", "lift", "hold"} & {s.skill for s in q.steps} and "held" not in {c.check for c in q.verify}
    for kw, name in ((dict(speed_m_s=-0.1), "speed_m_s"), (dict(leg_m=float("nan")), "leg_m"), (dict(track_s=0), "track_s"), (dict(grasp=1), "grasp")):
        with pytest.raises(InputError, match=rf"^{name}: expected"):
            demo_task(**kw)


def _fd_limits_ok(cmd, model):
    """Every command in the log within the model's v/a/j limits, recomputed by divided differences."""
    t = np.array([e["t"] for e in cmd])
    q = np.array([e["q_cmd"] for e in cmd])
    assert np.all(np.diff(t) > 0)  # one monotonic timestamp per command
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    a = np.diff(v, axis=0) / np.diff(t)[1:, None]
    j = np.diff(a, axis=0) / np.diff(t)[2:, None]
    assert np.all(q >= model.q_lower) and np.all(q <= model.q_upper)
    assert np.all(np.abs(v) <= model.qd_max * (1 + 1e-6))
    assert np.all(np.abs(a) <= model.qdd_max * (1 + 1e-6))
    assert np.all(np.abs(j) <= model.qddd_max * (1 + 1e-6)), np.abs(j).max(axis=0)
    return np.abs(j).max()


def test_demo_occlusion_from_the_start_of_tracking_progress_and_every_command_logged(tmp_path):
    from labarm.cell import SimCell
    from labarm.tasks import run_task
    from labarm.tasks.demo import demo_metrics, demo_task, occlusion_recorder
    from labarm.tasks.log import RunLog, read_log

    task = demo_task(leg_m=0.03, grasp=False, track_s=6.0)
    cell = SimCell.from_scenario(task.scenario, quick=True)
    cell.record_commands()
    said = []
    with RunLog(tmp_path / "log.jsonl") as log:
        res = run_task(task, cell, recorder=occlusion_recorder(cell, [(1.5, 2.5)], downstream=log), progress=lambda lab, msg: said.append((lab, msg, cell.time_s)))
    tr = res.step("track")
    assert [s for _, s, _ in tr.result.transitions] == ["tracking", "holding", "tracking"]
    t_hold, t_back = tr.result.transitions[1][0] - tr.t_start_s, tr.result.transitions[2][0] - tr.t_start_s
    assert 1.5 < t_hold <= 1.5 + 0.3 + 0.1 and 2.5 <= t_back < 2.5 + 0.4  # watchdog: 0.3 s + a frame; re-acquired within 0.4 s
    ev = read_log(tmp_path / "log.jsonl")
    cmd = [e for e in ev if e["kind"] == "commanded"]
    assert len(cmd) == res.command_limits["samples"]  # every command recorded once (lines, holds, servo)
    assert {"approach", "track", "hold"} <= {e["skill"] for e in cmd} or {"approach", "track"} <= {e["skill"] for e in cmd}
    jmax = _fd_limits_ok(cmd, cell.model)
    assert jmax == pytest.approx(res.command_limits["max_jerk_rad_s3"], rel=1e-6)
    ct = np.array([e["t"] for e in cmd]) - tr.t_start_s
    qd = np.array([e["qd_cmd"] for e in cmd])
    assert np.abs(qd[(ct > t_hold + 0.6) & (ct < 2.5)]).max() < 1e-9  # came to rest and held while covered
    # progress once per simulated second of the step, at the first command at or after each mark
    ticks = [(msg, t - tr.t_start_s) for lab, msg, t in said if lab == "track" and msg.startswith("t =")]
    assert [round(x) for _, x in ticks] == list(range(1, int(tr.duration_s + 1e-6) + 1)) == [1, 2, 3, 4, 5, 6] and all(-1e-6 <= x - round(x) < 0.011 for _, x in ticks), ticks
    m = demo_metrics(ev)
    assert m["goals"]["lift_cm"]["verdict"] == "n/a" and m["goals"]["approach_position_mm"]["verdict"] == "PASS"
    # accuracy counts the covered frames as misses (ground truth: 1 s of 6 s covered)
    assert 75 < m["tracking"]["accuracy_pct"] < 95 and m["tracking"]["precision_pct"] == 100.0


def test_an_interrupt_stops_the_demo_grasp_at_its_next_progress_report(tmp_path):
    from labarm.cell import SimCell
    from labarm.outcome import Status
    from labarm.tasks import run_task
    from labarm.tasks.demo import demo_task, write_demo_report
    from labarm.tasks.log import RunLog, read_log

    def progress(label, msg):
        if label == "grasp" and msg.startswith("t ="):
            raise KeyboardInterrupt("SIGTERM")

    task = demo_task(leg_m=0.02)
    cell = SimCell.from_scenario(task.scenario, quick=True)
    cell.record_commands()
    with RunLog(tmp_path / "log.jsonl") as log:
        res = run_task(task, cell, recorder=log, progress=progress)
    g = res.step("grasp")
    assert res.status is Status.INTERRUPTED and g.status is Status.INTERRUPTED and "SIGTERM" in g.reason, g.reason
    assert "lift" not in {s.label for s in res.steps}  # a stop request means stop: only the checks that need no motion
    assert {c.check for c in res.checks} == {"at_goal", "smooth", "command_limits"}
    ev = read_log(tmp_path / "log.jsonl")
    t_last = max(e["t"] for e in ev if e["kind"] == "commanded")
    assert 1.0 - 1e-9 <= t_last - g.t_start_s <= 1.0 + 0.02  # the first report, one simulated second in
    m = write_demo_report(tmp_path)
    assert m["run"]["interrupted"] and m["goals"]["lift_cm"]["verdict"] == "NOT REACHED" and m["goals"]["wall_min"]["pass"] is False
    assert m["goals"]["command_limits_ok"]["verdict"] == "PASS"  # judged on the commands that were sent
    assert "NaN" not in (tmp_path / "metrics.json").read_text() and (tmp_path / "tables.md").is_file()
