"""``place``: carry the held object to a station or pose (RRT* with the object in the
collision model), descend, release, retreat; the world model learns where it now is."""

from __future__ import annotations

import numpy as np

from labarm import events as ev
from labarm import kinematics, lie
from labarm.errors import InputError
from labarm.outcome import Status
from labarm.skills._common import check_pose, guarded_line, positive, run_skill, translated
from labarm.skills.motion import PLAN_GUARD_S, move_to
from labarm.skills.results import PlaceResult

__all__ = ["place"]


def place(cell, target, *, release: bool = True, retreat_m: float = 0.08, above_m: float = 0.08, drop_m: float = 0.002, plan_budget_s: float = PLAN_GUARD_S,
          rng: np.random.Generator | None = None) -> PlaceResult:
    """Put the held object down at ``target``: a station name (the object rests there as it
    rested at its scenario pose) or T_base_obj (4, 4).

    The transfer goes by RRT* to ``above_m`` over the goal (the held object's capsules in
    the collision model), the tool descends straight down to ``drop_m`` above the resting
    pose (singularity guard first: REFUSED), opens when ``release``, and retreats
    ``retreat_m`` straight up. FAILED when nothing is held, the goal is unreachable or the
    planner does not reach it."""
    station = ""
    if isinstance(target, str):
        station = cell.world.station(target).name
    else:
        check_pose("target", target)
    positive("retreat_m", retreat_m, allow_zero=True, hi=0.5)
    positive("above_m", above_m, hi=0.5)
    positive("drop_m", drop_m, allow_zero=True, hi=0.05)
    if not isinstance(release, bool):
        raise InputError(f"release: expected True or False, got {release!r}")
    args = dict(target=target if station else np.asarray(target, float), release=release, retreat_m=retreat_m)
    return run_skill(cell, "place", args, PlaceResult, lambda: _place(cell, station, target, release, retreat_m, above_m, drop_m, plan_budget_s, rng))


def _place(cell, station, target, release, retreat_m, above_m, drop_m, budget_s, rng) -> PlaceResult:
    obj = cell.world.held
    if obj is None:
        return PlaceResult(Status.FAILED, "the gripper holds nothing", station=station)
    T_goal = cell.world.station_goal(station, obj) if station else np.asarray(target, float)
    b = cell.world.belief(obj)
    T_tcp = T_goal @ lie.inverse(b.T_tcp_obj)
    T_tcp[2, 3] += drop_m
    figures = dict(obj=obj, station=station, T_base_obj_goal=T_goal)
    mv = move_to(cell, translated(T_tcp, [0.0, 0.0, above_m]), plan_budget_s=budget_s, rng=rng)
    if not mv.ok:
        return PlaceResult(mv.status, f"transfer: {mv.reason}", transfer=mv, **figures)
    chk, why = guarded_line(cell, T_tcp, speed_m_s=0.04, checker=cell.world.checker(with_held=False, object_pad_m=0.0, static_pad_m=0.0))
    if why:
        return PlaceResult(Status.REFUSED if chk.status == "singular" else Status.FAILED, f"the Cartesian descent: {why}", transfer=mv, **figures)
    if not release:
        return PlaceResult(Status.SUCCEEDED, f"{obj!r} held at the goal (not released)", transfer=mv, **figures)
    g = cell.world.object(obj).grasp
    cell.set_gripper(g.width_open_m)
    T_placed = kinematics.fk(cell.model, cell.command_state.q) @ b.T_tcp_obj
    T_placed[2, 3] -= drop_m  # it settles onto the surface
    cell.world.believe(obj, T_placed, cell.time_s, "placed", 1.0)
    cell.emit(ev.WorldUpdated(cell.time_s, obj, False, T_placed))
    if retreat_m > 0:
        chk, why = guarded_line(cell, translated(kinematics.fk(cell.model, cell.command_state.q), [0.0, 0.0, retreat_m]), speed_m_s=0.05)
        if why:
            return PlaceResult(Status.REFUSED if chk.status == "singular" else Status.FAILED, f"released; the retreat: {why}", released=True, transfer=mv, **figures)
    return PlaceResult(Status.SUCCEEDED, f"{obj!r} placed" + (f" at {station!r}" if station else ""), released=True, retreat_m=retreat_m, transfer=mv, **figures)
