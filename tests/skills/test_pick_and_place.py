"""labarm.skills (locate, motion, track, grasp, place) on a SimCell: every figure checked
against the simulator's ground truth (which the skills never read). One cell runs the whole
pick-and-place; its steps are asserted one by one (so the skills share this file rather than
one file per skill module)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from labarm import lie, skills  # noqa: E402
from labarm.cell import SimCell  # noqa: E402
from labarm.errors import InputError  # noqa: E402
from labarm.outcome import Status  # noqa: E402
from labarm.scenario import NamedPose, Pose, default_scenario  # noqa: E402

OBSERVE = np.radians([20.0, 0.0, 0.0, -90.0, 0.0, 60.0, 0.0])


def _err(T_true, T):
    e = lie.pose_error(T_true, T)
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))


@pytest.fixture(scope="module")
def run():
    """The pick-and-place of the book onto the drop_zone station, step by step."""
    scn = default_scenario().replace(poses=(NamedPose("observe", tuple(OBSERVE)),))
    events: list[dict] = []
    cell = SimCell.from_scenario(scn, quick=True, recorder=events.append)
    rng = np.random.default_rng(0)
    out = {"cell": cell, "events": events}
    out["move"] = skills.move_to(cell, "observe", rng=rng)
    out["q_after_move"] = cell.robot.read().q
    out["home0"] = skills.home(cell, rng=rng)
    out["truth_book0"] = cell.truth.T_base_obj("book")
    out["locate"] = skills.locate(cell, "book")
    out["belief_after_locate"] = cell.world.belief("book")
    out["approach"] = skills.approach(cell, "book", out["locate"], rng=rng)
    out["T_tcp_after_approach"] = cell.truth.T_base_tcp()
    out["track"] = skills.track(cell, "book", until_settled=True, max_s=4.0)
    out["grasp"] = skills.grasp(cell, "book", rng=rng)
    out["grasped"] = cell.truth.is_grasped("book")
    z0 = cell.truth.T_base_obj("book")[2, 3]
    out["lift"] = skills.lift(cell, 0.08)
    out["lifted_m"] = cell.truth.T_base_obj("book")[2, 3] - z0
    cell.truth.watch(ignore=("book",))  # the transfer: every arm contact except with the carried book
    n0 = len(cell.robot.t)
    out["place"] = skills.place(cell, "drop_zone", rng=rng)
    cell.truth.watch(None)
    out["place_limits"] = cell.robot.limit_check(since=n0)
    cell.hold(1.0)  # let it settle on the bench
    out["truth_placed"] = cell.truth.T_base_obj("book")
    out["held_after"] = cell.truth.is_grasped("book")
    out["home"] = skills.home(cell, rng=rng)
    return out


def test_move_to_a_named_pose(run):
    r = run["move"]
    assert r.ok and r.status is Status.SUCCEEDED and r.plan_status == "exact"
    assert np.max(np.abs(run["q_after_move"] - OBSERVE)) < 1e-4  # measured joints of the simulated arm
    assert r.final_error_rad < 1e-4 and np.allclose(r.q_goal, OBSERVE)
    assert run["home0"].ok


def test_locate_the_book_with_the_scene_camera(run):
    r = run["locate"]
    assert r.ok and r.camera == "scene" and r.inliers >= 8 and r.confidence >= 0.5
    dp, dr = _err(run["truth_book0"], r.T_base_obj)
    assert dp < 0.004 and dr < math.radians(1.5), (dp, dr)
    assert 0 < r.age_s <= 0.5 and r.detections >= 3
    b = run["belief_after_locate"]  # not the layout any more: a sighting
    assert b.source == "scene" and np.allclose(b.T_base_obj, r.T_base_obj)


def test_approach_faces_the_book_at_15_cm(run):
    r = run["approach"]
    assert r.ok, r.reason
    T_tcp = run["T_tcp_after_approach"]
    T_obj = run["truth_book0"]
    p_obj_tcp = (lie.inverse(T_obj) @ T_tcp)[:3, 3]
    assert p_obj_tcp[2] == pytest.approx(0.15, abs=0.005) and np.linalg.norm(p_obj_tcp[:2]) < 0.005
    assert (lie.inverse(T_obj) @ T_tcp)[2, 2] == pytest.approx(-1.0, abs=1e-3)  # tool z into the cover


def test_track_settles_on_a_fresh_pose(run):
    r = run["track"]
    assert r.ok and r.settled and r.accepted >= 3 and r.age_s < 0.5
    assert r.transitions and r.transitions[0][1] == "tracking"
    dp, dr = _err(run["truth_book0"], r.T_base_obj)
    assert dp < 0.003 and dr < math.radians(1.0)


def test_grasp_and_lift(run):
    g, lift = run["grasp"], run["lift"]
    assert g.ok, g.reason
    assert g.width_m == pytest.approx(0.03, abs=0.003) and run["grasped"]  # both pads on the book (truth)
    assert g.pose_source == "wrist" and g.pose_age_s <= 0.5
    assert lift.ok and run["lifted_m"] == pytest.approx(0.08, abs=0.003)  # the book rose with the tool: no slip


def test_pick_and_place_onto_the_station(run):
    p, cell = run["place"], run["cell"]
    assert p.ok and p.released and p.station == "drop_zone" and p.transfer.ok, p.reason
    goal = cell.world.station_goal("drop_zone", "book")
    dp, dr = _err(run["truth_placed"], goal)
    assert dp < 0.005 and dr < math.radians(3.0), (dp * 1e3, math.degrees(dr))
    assert not run["held_after"]  # released
    assert cell.truth.contact_log == []  # no contact of the arm with the scene during the transfer
    assert run["place_limits"]["ok"]
    # the world model knows where it put it
    b = cell.world.belief("book")
    assert b.source == "placed" and not b.held and _err(run["truth_placed"], b.T_base_obj)[0] < 0.005
    assert cell.world.held is None and run["home"].ok


def test_the_whole_command_stream_is_within_the_limits(run):
    cell = run["cell"]
    chk = cell.robot.limit_check()
    m = cell.model
    assert chk["ok"] and chk["monotonic"] and chk["samples"] == len(cell.robot.t) > 1000
    for k in ("max_velocity_fraction", "max_acceleration_fraction", "max_jerk_fraction"):
        assert 0 < chk[k] <= 1.0, (k, chk[k])
    # recomputed here from the tapped stream, independently of metrics.command_limits
    t, q = np.array(cell.robot.t), np.array(cell.robot.q)
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    a = np.diff(v, axis=0) / np.diff(t)[1:, None]
    j = np.diff(a, axis=0) / np.diff(t)[2:, None]
    assert np.all(np.abs(j) <= m.qddd_max * (1 + 1e-6))


def test_events_are_typed_records_in_order(run):
    evs = [e for e in run["events"] if e["kind"] != "control" and e["kind"] != "frame"]
    started = [e["skill"] for e in evs if e["kind"] == "skill_started"]
    assert started[:8] == ["move_to", "home", "locate", "approach", "track", "grasp", "move_to", "lift"]
    ended = {e["skill"]: e for e in evs if e["kind"] == "skill_ended"}
    assert ended["place"]["status"] == "succeeded" and ended["place"]["figures"]["released"] is True
    loc = next(e for e in evs if e["kind"] == "located")
    assert loc["obj"] == "book" and len(loc["T_base_obj"]) == 4
    assert any(e["kind"] == "world_updated" and e["held"] for e in evs) and any(e["kind"] == "gripper_commanded" for e in evs)
    assert all(isinstance(e["t"], float) for e in evs)


def test_results_are_consistent(run):
    for k in ("move", "locate", "approach", "track", "grasp", "lift", "place", "home"):
        r = run[k]
        assert r.ok is (r.status is Status.SUCCEEDED) and isinstance(r.reason, str) and r.reason


@pytest.fixture(scope="module")
def cell2():
    return SimCell.from_scenario(quick=True)


def test_grasp_refused_when_the_wrist_camera_is_covered(cell2):
    cell = cell2
    T0 = cell.truth.T_base_obj("book")
    loc = skills.locate(cell, "book")
    assert loc.ok
    cell.hold(1.0)  # the scene camera's pose is now 1 s old
    cell.cover("wrist")
    cell.truth.watch(ignore=())
    q0 = cell.command_state.q
    r = skills.grasp(cell, "book", redetect_s=1.0)
    cell.truth.watch(None)
    cell.cover("wrist", False)
    assert r.status is Status.REFUSED and not r.ok
    assert "refused: no fresh, confirmed pose of 'book'" in r.reason and "old" in r.reason and "not confirmed by camera 'wrist'" in r.reason
    assert r.redetect_s == pytest.approx(1.0, abs=0.2)
    assert _err(T0, cell.truth.T_base_obj("book"))[0] < 1e-3  # the book untouched (it settles 0.1 mm on the bench)
    assert cell.truth.contact_log == [] and np.allclose(cell.command_state.q, q0)  # the arm did not move
    assert cell.world.held is None


def test_unknown_names_and_bad_arguments_raise_input_errors(cell2):
    cell = cell2
    with pytest.raises(InputError, match=r"obj: unknown 'flask'; known: \['book', 'microplate', 'reagent_bottle'\]"):
        skills.locate(cell, "flask")
    with pytest.raises(InputError, match=r"pose: unknown 'ready'; known: \['home'\]"):
        skills.move_to(cell, "ready")
    with pytest.raises(InputError, match=r"station: unknown 'shelf'; known: \['drop_zone'\]"):
        skills.place(cell, "shelf")
    with pytest.raises(InputError, match=r"camera: unknown 'top'; known: \['scene', 'wrist'\]"):
        skills.locate(cell, "book", camera="top")
    with pytest.raises(InputError, match=r"target: expected a pose name"):
        skills.move_to(cell, np.zeros(3))
    with pytest.raises(InputError, match="timeout_s"):
        skills.locate(cell, "book", timeout_s=-1.0)
    with pytest.raises(InputError, match="duration_s: give a duration"):
        skills.track(cell, "book")


def test_expected_failures_are_results(cell2):
    cell = cell2
    r = skills.place(cell, "drop_zone")
    assert r.status is Status.FAILED and r.reason == "the gripper holds nothing"
    g = skills.grasp(cell, "microplate")
    assert g.status is Status.REFUSED and "grasp impossible" in g.reason and "opens 50 mm" in g.reason  # the Hand-E cannot span a plate
    far = lie.make_transform(None, np.array([2.0, 0.0, 0.5]))
    m = skills.move_to(cell, far)
    assert m.status is Status.FAILED and "no goal configuration" in m.reason
    assert m.plan_status == "invalid_goal"  # the cause as data (verify_place turns its view on it)


def _place_trial(seed: int) -> dict:
    """One pick-and-place with the planner's seed and the book's start shifted by up to ±2 cm
    along the bench: ground-truth placement error, release, contacts, command limits."""
    rng = np.random.default_rng(seed)
    scn = default_scenario()
    o = scn.object("book")
    dy = float(rng.uniform(-0.02, 0.02))
    cell = SimCell.from_scenario(scn.with_object("book", pose=Pose((o.pose.xyz[0], o.pose.xyz[1] + dy, o.pose.xyz[2]), o.pose.quat_wxyz)), quick=True)
    for step in (lambda: skills.locate(cell, "book"), lambda: skills.approach(cell, "book", rng=rng), lambda: skills.track(cell, "book", until_settled=True, max_s=4.0),
                 lambda: skills.grasp(cell, "book", rng=rng), lambda: skills.lift(cell, 0.08)):
        r = step()
        assert r.ok, r.reason
    cell.truth.watch(ignore=("book",))
    p = skills.place(cell, "drop_zone", rng=rng)
    cell.truth.watch(None)
    cell.hold(1.0)
    dp, dr = _err(cell.truth.T_base_obj("book"), cell.world.station_goal("drop_zone", "book"))
    return {"ok": p.ok, "pos_m": dp, "rot_rad": dr, "held": cell.truth.is_grasped("book"), "contacts": len(cell.truth.contact_log), "limits_ok": cell.robot.limit_check()["ok"]}


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_pick_and_place_over_seeds(seed):
    r = _place_trial(seed)
    assert r["ok"] and r["pos_m"] < 0.005 and r["rot_rad"] < math.radians(3.0) and not r["held"] and r["contacts"] == 0 and r["limits_ok"], r
