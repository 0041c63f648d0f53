"""Labware (issue 13) on a SimCell: the detector chosen by the object's declared kind, grasps per
kind and the gripper's stroke, rack slots and the plate nest as stations, and the three shipped
tasks (bottle → rack slot, vial rack → rack, plate → instrument nest) on one seed each — every
placement checked against the simulator's ground truth, which the skills never read."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from labarm import lie, skills  # noqa: E402
from labarm.cell import SimCell  # noqa: E402
from labarm.errors import InputError  # noqa: E402
from labarm.outcome import Status  # noqa: E402
from labarm.scenario import DEFAULT_SCENARIO_PATH, load_scenario, scenario_from_dict  # noqa: E402
from labarm.tasks import find_task, run_task  # noqa: E402

LABWARE = DEFAULT_SCENARIO_PATH.parent / "labware.toml"


@pytest.fixture(scope="module")
def cell():
    return SimCell.from_scenario(load_scenario(LABWARE), quick=True)


def test_the_detector_follows_the_declared_kind(cell):
    from labarm.vision.cylinder import CylinderDetector
    from labarm.vision.microplate import MicroplateDetector

    assert isinstance(cell.estimator("reagent_bottle", "scene"), CylinderDetector)
    assert isinstance(cell.estimator("vial", "wrist"), CylinderDetector)
    assert isinstance(cell.estimator("microplate", "wrist"), MicroplateDetector)
    assert cell.estimator("vial", "wrist").radius_m == 0.0125 and cell.estimator("vial", "wrist").label_size_m == (0.032, 0.03)
    assert cell.estimator("microplate", "wrist").options.size_m == (0.12776, 0.08548)


def test_the_scene_camera_locates_the_bottle_by_its_cylinder_and_label(cell):
    r = skills.locate(cell, "reagent_bottle", "scene", min_confidence=0.3)
    assert r.ok, r.reason
    e = lie.pose_error(cell.truth.T_base_obj("reagent_bottle"), r.T_base_obj)
    assert np.linalg.norm(e[:3]) < 0.004 and math.degrees(np.linalg.norm(e[3:])) < 2.5  # half-resolution frame, 0.75 m away


def test_slots_and_the_nest_are_stations_of_the_world_model(cell):
    w = cell.world
    st = w.station("bottle_rack_A1")
    assert (st.kind, st.parent, st.tolerance_m, round(math.degrees(st.tolerance_rad), 9)) == ("slot", "bottle_rack", 0.003, 2.0)
    T_world_slot = cell.sim.T_world_base @ st.T_base_station
    assert T_world_slot[:3, 3] == pytest.approx([0.655, -0.392, 0.805], abs=1e-9)
    # the bottle stands in the slot upright, axis on the pocket's centre, its label turned to the rack's −y (the robot)
    T = cell.sim.T_world_base @ w.station_goal("bottle_rack_A1", "reagent_bottle")
    axis = T @ np.array([0.0, 0.0, -0.0225, 1.0])
    assert axis[:2] == pytest.approx([0.655, -0.392], abs=1e-9) and T[:3, 1] == pytest.approx([0, 0, 1], abs=1e-9)
    assert T[:3, 2] == pytest.approx([-1, 0, 0], abs=1e-9) and T[2, 3] == pytest.approx(0.805 + 0.06, abs=1e-9)
    nest = w.station("reader_nest")
    assert nest.kind == "nest" and (cell.sim.T_world_base @ w.station_goal("reader_nest", "microplate"))[:3, 3] == pytest.approx([0.68, 0.42, 0.806 + 0.0144], abs=1e-9)


def test_a_grasp_the_gripper_cannot_make_is_refused_with_the_reason(cell):
    n0 = len(cell.robot.t)
    g = skills.grasp(cell, "microplate")
    assert g.status is Status.REFUSED
    assert "grasp impossible: long_sides_from_above needs the fingers 89.5 mm apart (85.48 mm between them + clearance); the robotiq_hand_e opens 50 mm" in g.reason
    assert len(cell.robot.t) == n0  # nothing moved


def test_a_marker_declared_on_an_object_is_drawn_and_found():
    """A 6 cm AprilTag declared on a plate lying on the bench: the simulator prints it, the fiducial
    detector (IPPE + depth) finds it with the scene camera within a millimetre of the truth."""
    import tomllib

    from labarm.scenario import _extend

    d = _extend(tomllib.loads(LABWARE.read_text()), LABWARE, ())
    d["objects"].append(dict(name="tag_plate", kind="fiducial", shape="box", size=[0.09, 0.09, 0.004], xyz=[0.80, -0.12, 0.804], rpy_deg=[0, 0, 20],
                             rgba=[0.95, 0.95, 0.95, 1.0], markers=[dict(id=7, size_m=0.06)]))
    c = SimCell.from_scenario(scenario_from_dict(d, base_dir=LABWARE.parent), quick=False)
    r = skills.locate(c, "tag_plate", "scene")
    assert r.ok, r.reason
    e = lie.pose_error(c.truth.T_base_obj("tag_plate"), r.T_base_obj)
    assert np.linalg.norm(e[:3]) < 0.001 and math.degrees(np.linalg.norm(e[3:])) < 1.0


def _run(name: str):
    task = find_task(name)
    cell = SimCell.from_scenario(task.scenario, quick=True)
    return run_task(task, cell, seed=0), cell


@pytest.fixture(scope="module", params=["bottle_to_rack", "vial_between_racks", "plate_to_nest"])
def shipped(request):
    return request.param, *_run(request.param)


def test_each_labware_task_places_its_object_within_tolerance_by_ground_truth(shipped):
    name, res, cell = shipped
    assert res.status is Status.SUCCEEDED, res.reason
    placed = next(c for c in res.checks if c.check == "placed")
    obj, station = placed.figures["object"], placed.figures["station"]
    # ground truth, independently of the check's arithmetic: in the slot within 3 mm / 2°, upright, released
    T_true, T_goal = cell.truth.T_base_obj(obj), cell.world.station_goal(station, obj)
    spec = cell.world.object(obj)
    if spec.shape == "cylinder":  # round: no pose about its axis — its centre and its axis' direction (the centre frame's z)
        C = spec.T_obj_center
        A, B = T_true @ C, T_goal @ C
        assert np.linalg.norm(A[:3, 3] - B[:3, 3]) <= 0.003 and math.degrees(math.acos(min(1.0, float(A[:3, 2] @ B[:3, 2])))) <= 2.0
    else:
        e = lie.pose_error(T_true, T_goal)
        assert np.linalg.norm(e[:3]) <= 0.003 and math.degrees(np.linalg.norm(e[3:])) <= 2.0
    up = cell.world.station(station).T_base_station[:3, 2]
    up_obj = T_goal[:3, :3].T @ up
    assert math.degrees(math.acos(min(1.0, float((T_true[:3, :3] @ up_obj) @ up)))) < 1.0
    assert not cell.truth.is_grasped(obj) and cell.world.held is None
    # the task's own check without ground truth (the object re-located by the wrist camera) agrees
    vp = res.step("verify_place").result
    assert vp.ok and vp.station == station and abs(vp.position_error_mm - placed.figures["position_error_mm"]) <= 1.0
    assert {c.label: c.ok for c in res.checks} == {"placed": True, "released": True, "no_contact": True, "no_scene_contact": True, "grasp_contact": True, "command_limits": True}
    if name == "plate_to_nest":  # the wide gripper spanned the plate's short side
        assert cell.model.tool_name == "robotiq_2f140"
        assert res.step("grasp").result.width_m == pytest.approx(0.08548, abs=0.004)


def test_the_planner_has_the_bench_top_as_the_simulator_builds_it_and_pads_the_static_scene(cell):
    import mujoco

    # the top overhangs the cabinet by 1 cm: the planner's bench_top is the simulator's geom
    m, d = cell.sim.model, cell.sim.data
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "bench_top")
    top = next(o for o in cell.world.static_scene.obstacles if o.name == "bench_top")
    np.testing.assert_allclose(top.half_extents, m.geom_size[gid], atol=1e-9)
    np.testing.assert_allclose((cell.sim.T_world_base @ top.T_base_box)[:3, 3], d.geom_xpos[gid], atol=1e-9)
    # planning pads the static scene by STATIC_PAD_M (the pedestal too; not the floor)
    from labarm.cell.world import STATIC_PAD_M, UNPADDED

    padded = {o.name: o for o in cell.world.scene(static_pad_m=None).obstacles}
    bare = {o.name: o for o in cell.world.scene(static_pad_m=0.0).obstacles}
    for o in cell.world.static_scene.obstacles:
        if o.name in UNPADDED:
            assert padded[o.name] is o
        elif hasattr(o, "half_extents"):
            np.testing.assert_allclose(padded[o.name].half_extents, o.half_extents + STATIC_PAD_M)
            assert bare[o.name] is o
    # a finger pad 3 mm in front of the overhang's front face: free as it is, in collision padded
    x_front = (top.T_base_box @ np.array([-top.half_extents[0], 0.0, 0.0, 1.0]))[0]
    from labarm.collision import capsule_primitive_distance

    a = np.array([x_front - 0.003 - 0.0055, -0.2, top.T_base_box[2, 3] - 0.03])
    b = a + [0.0, 0.0, 0.06]
    assert capsule_primitive_distance(a, b, 0.0055, bare["bench_top"]) == pytest.approx(0.003, abs=1e-6)
    assert capsule_primitive_distance(a, b, 0.0055, padded["bench_top"]) < 0


def test_a_round_object_is_judged_where_its_axis_stands_not_by_its_label_swung_about_it(cell):
    """The vial turned 37° about its own axis in the pocket (vial_between_racks seed 6: the label's
    angle was estimated 37° off): its axis is on the pocket's, its frame's origin on the label
    12.5 mm out swings 2·r·sin(37°/2) = 7.9 mm — a turn the check reports, not a position."""
    from types import SimpleNamespace

    from labarm.tasks.spec import Check
    from labarm.tasks.verify import run_check

    T_goal = cell.world.station_goal("vial_rack_b_A2", "vial")
    C = cell.world.object("vial").T_obj_center
    spin = lie.make_transform(lie.rot_z(math.radians(37.0)), np.zeros(3))  # about the vial's axis (its centre frame's z)
    T_true = T_goal @ C @ spin @ lie.inverse(C)
    fake = SimpleNamespace(world=cell.world, truth=SimpleNamespace(T_base_obj=lambda name: T_true))
    chk = Check("placed", "placed", {"object": "vial", "station": "vial_rack_b_A2", "within_mm": None, "within_deg": None}, "")
    r = run_check(fake, chk, SimpleNamespace(contacts={}), 0)
    assert r.ok, r.reason
    f = r.figures
    assert f["position_error_mm"] == pytest.approx(0.0, abs=1e-6) and f["spin_deg"] == pytest.approx(37.0, abs=1e-6)
    assert f["origin_error_mm"] == pytest.approx(2 * 12.5 * math.sin(math.radians(18.5)), abs=1e-3)
    # moved off the axis, it fails by the axis' distance
    T_off = lie.make_transform(None, np.array([0.0035, 0.0, 0.0])) @ T_true
    r = run_check(SimpleNamespace(world=cell.world, truth=SimpleNamespace(T_base_obj=lambda name: T_off)), chk, SimpleNamespace(contacts={}), 0)
    assert not r.ok and r.figures["position_error_mm"] == pytest.approx(3.5, abs=1e-6)


def _moved_rack_cell(dx, dy, dyaw_deg):
    from labarm.campaign.spec import apply, check_spec, spec_from_dict

    scn = load_scenario(LABWARE)
    spec = spec_from_dict({"fixtures": {"vial_rack_b": {"dx_m": dx, "dy_m": dy, "dyaw_deg": dyaw_deg}}})
    check_spec(spec, scn)
    moved, _ = apply(scn, {"fixtures": {"vial_rack_b": {"dx_m": dx, "dy_m": dy, "dyaw_deg": dyaw_deg}}})
    return scn, moved, SimCell.from_scenario(moved, quick=True)


def test_a_campaign_moves_a_rack_in_the_simulator_not_in_the_world_model():
    from labarm.campaign.spec import check_spec, sample, spec_from_dict
    from labarm.errors import CampaignError

    spec = spec_from_dict({"fixtures": {"vial_rack_b": {"dx_m": [-0.03, 0.03], "dyaw_deg": [-10, 10]}}})
    p = sample(spec, 3)["fixtures"]["vial_rack_b"]
    assert set(p) == {"dx_m", "dyaw_deg"} and abs(p["dx_m"]) <= 0.03 and abs(p["dyaw_deg"]) <= 10 and sample(spec, 3) == sample(spec, 3)
    with pytest.raises(CampaignError, match=r"fixtures\.vial_rack_b\.dz_m: unknown key"):
        spec_from_dict({"fixtures": {"vial_rack_b": {"dz_m": 0.01}}})
    with pytest.raises(CampaignError, match=r"fixtures\.shelf: unknown rack or nest"):
        check_spec(spec_from_dict({"fixtures": {"shelf": {"dx_m": 0.01}}}), load_scenario(LABWARE))
    scn, moved, cell = _moved_rack_cell(0.02, -0.01, 5.0)
    T_layout = lie.inverse(scn.T_world_base) @ scn.fixture("vial_rack_b").pose.matrix
    T_real = lie.inverse(scn.T_world_base) @ moved.fixture("vial_rack_b").pose.matrix
    assert T_real[:3, 3] - T_layout[:3, 3] == pytest.approx([0.02, -0.01, 0.0], abs=1e-12)
    # the program believes the layout (rack, slots, collision geometry), the simulator has it moved
    assert cell.world.fixture("vial_rack_b").T_base_fixture == pytest.approx(T_layout, abs=1e-9)
    assert cell.world.station("vial_rack_b_A2").T_base_station == pytest.approx(lie.inverse(scn.T_world_base) @ scn.station("vial_rack_b_A2").pose.matrix, abs=1e-9)
    floor = next(o for o in cell.world.static_scene.obstacles if o.name == "vial_rack_b_floor")
    assert floor.T_base_box[:3, 3] == pytest.approx(T_layout[:3, 3] + [0, 0, 0.0025], abs=1e-9)


def test_locate_fixture_finds_a_moved_rack_by_its_markers_and_moves_its_slots():
    scn, moved, cell = _moved_rack_cell(-0.025, 0.02, -8.0)
    r = skills.locate_fixture(cell, "vial_rack_b", rng=np.random.default_rng(0))
    assert r.ok, r.reason
    T_real = lie.inverse(scn.T_world_base) @ moved.fixture("vial_rack_b").pose.matrix
    e = lie.pose_error(T_real, r.T_base_fixture)
    # measured 0.13–0.27 mm / ≤ 0.01° over five rack poses (both tags centred by the second view); margin ×3.7, 0.5°
    assert np.linalg.norm(e[:3]) < 0.001 and math.degrees(np.linalg.norm(e[3:])) < 0.5, (e, r.reason)
    assert r.moved_mm == pytest.approx(math.hypot(25, 20), abs=2.0) and r.turned_deg == pytest.approx(-8.0, abs=1.0)
    T_slot = lie.inverse(scn.T_world_base) @ moved.station("vial_rack_b_A2").pose.matrix
    assert np.linalg.norm(cell.world.station("vial_rack_b_A2").T_base_station[:3, 3] - T_slot[:3, 3]) < 0.001
    floor = next(o for o in cell.world.static_scene.obstacles if o.name == "vial_rack_b_floor")
    assert np.linalg.norm(floor.T_base_box[:3, 3] - (T_real @ np.array([0, 0, 0.0025, 1]))[:3]) < 0.001
    assert cell.world.fixture("vial_rack_b").source == "wrist"
    # the lens covered: a failure with the reason, the belief kept
    before = cell.world.fixture("vial_rack_b").T_base_fixture.copy()
    cell.cover("wrist")
    r = skills.locate_fixture(cell, "vial_rack_b", view=False, timeout_s=0.5)
    assert r.status is Status.FAILED and r.reason.startswith("not found: the markers of 'vial_rack_b'") and r.detections == 0
    assert np.array_equal(cell.world.fixture("vial_rack_b").T_base_fixture, before)
    with pytest.raises(InputError, match="carries no markers"):
        skills.locate_fixture(cell, "vial_rack_a")
