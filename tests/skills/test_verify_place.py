"""``verify_place`` on a SimCell: the placed object re-located by the wrist camera (the detector of
its kind, no ground truth inside the skill) and judged against the station's pose as the world
model knows it. The scene's invisible hand sets the bottle into its rack slot, holds it 8 mm
above its seat, puts it back on the bench and takes it away; the ground truth (``cell.truth``) is read here only, to compare.

Margins from the measured figures (docs/labware.md, "Verified by re-locating"): over the four
labware tasks' seed-0 runs and their 20-seed campaigns the perceived position error was within
0.2–0.6 mm of the ground truth's (bottle +0.24 mm at seed 0); the test allows 1.0 mm."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from labarm import lie, skills  # noqa: E402
from labarm.cell import SimCell  # noqa: E402
from labarm.errors import InputError  # noqa: E402
from labarm.outcome import Status  # noqa: E402
from labarm.scenario import DEFAULT_SCENARIO_PATH, load_scenario  # noqa: E402
from labarm.skills.verify_place import placement_error  # noqa: E402

LABWARE = DEFAULT_SCENARIO_PATH.parent / "labware.toml"
OBJ, SLOT = "reagent_bottle", "bottle_rack_A1"
PERCEIVED_VS_TRUE_MM = 1.0  # measured ≤ 0.6 mm (see the module's docstring)


@pytest.fixture(scope="module")
def cell():
    return SimCell.from_scenario(load_scenario(LABWARE), quick=True)


def _set(cell, T_base_obj, hold: bool) -> None:
    """The scene's hand puts the bottle at T_base_obj (and keeps it there when ``hold``)."""
    T_world = lie.inverse(cell.truth.T_base_world) @ T_base_obj
    cell.sim.hold_object(OBJ, T_world)
    if not hold:
        cell.sim.release_object(OBJ)
    cell.hold(0.5)


def _true_error(cell) -> dict:
    return placement_error(cell.world.object(OBJ), cell.truth.T_base_obj(OBJ), cell.world.station_goal(SLOT, OBJ), cell.world.station(SLOT).T_base_station[:3, 2])


def test_a_place_is_verified_by_re_locating_the_object_and_a_moved_or_missing_one_fails(cell):
    rng = np.random.default_rng(0)
    T_goal = cell.world.station_goal(SLOT, OBJ)
    # seated in its slot (dropped from 1 mm), as place leaves it: the world model believes the goal
    _set(cell, lie.make_transform(None, np.array([0.0, 0.0, 0.001])) @ T_goal, hold=False)
    cell.world.believe(OBJ, T_goal, cell.time_s, "placed")
    r = skills.verify_place(cell, OBJ, SLOT, rng=rng)
    true = _true_error(cell)
    assert r.status is Status.SUCCEEDED, r.reason
    assert r.camera == "wrist" and r.frames >= 3 and r.view is not None and r.view.ok
    assert r.position_error_mm <= 3.0 and r.judged_deg == r.axis_error_deg <= 2.0  # round: judged at its axis
    assert abs(r.position_error_mm - true["position_error_mm"]) <= PERCEIVED_VS_TRUE_MM
    # the located pose became the belief (source: the camera), as locate's does
    assert cell.world.belief(OBJ).source == "wrist"
    assert np.allclose(cell.world.belief(OBJ).T_base_obj, r.T_base_obj_seen)

    # held 8 mm above its seat (not seated: on a wall's edge, on debris): FAILED with the figure
    _set(cell, lie.make_transform(None, np.array([0.0, 0.0, 0.008])) @ T_goal, hold=True)
    r = skills.verify_place(cell, OBJ, SLOT, rng=rng)
    true = _true_error(cell)
    assert true["position_error_mm"] == pytest.approx(8.0, abs=0.5)
    assert r.status is Status.FAILED and r.reason.startswith(f"placed {r.position_error_mm:.1f} mm from '{SLOT}' (tolerance 3 mm"), r.reason
    assert abs(r.position_error_mm - true["position_error_mm"]) <= PERCEIVED_VS_TRUE_MM

    # put back on the bench where it started, 13 cm away (the camera sees it there): FAILED by that distance
    cell.sim.release_object(OBJ)
    _set(cell, _bench_pose(cell), hold=False)
    r = skills.verify_place(cell, OBJ, SLOT, rng=rng, timeout_s=1.5)
    true = _true_error(cell)
    assert r.status is Status.FAILED and r.reason.startswith(f"placed {r.position_error_mm:.1f} mm from '{SLOT}'"), r.reason
    assert abs(r.position_error_mm - true["position_error_mm"]) <= 5.0  # 13 cm off the view's centre: a coarser pose

    # taken away (held out of every camera's view, behind the robot): FAILED "not found at …"
    _set(cell, cell.truth.T_base_world @ lie.make_transform(None, np.array([-0.6, 0.0, 1.6])), hold=True)
    r = skills.verify_place(cell, OBJ, SLOT, rng=rng, timeout_s=1.5)
    assert r.status is Status.FAILED and r.reason.startswith(f"not found at '{SLOT}': '{OBJ}' not confirmed by camera 'wrist'"), r.reason
    assert r.T_base_obj_seen is None and r.frames > 0

    with pytest.raises(InputError, match="min_confidence"):
        skills.verify_place(cell, OBJ, SLOT, min_confidence=2.0)


def _bench_pose(cell) -> np.ndarray:
    scn = cell.truth.sim.scenario
    return cell.truth.T_base_world @ next(o for o in scn.objects if o.name == OBJ).pose.matrix
