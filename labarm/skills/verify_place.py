"""``verify_place``: a place checked by the cell's own eyes — the placed object re-located with
a camera and compared with the station's pose as the world model knows it (no ground truth:
a real cell can run it). :func:`placement_error` is the measure it shares with the
ground-truth check ``placed`` (:mod:`labarm.tasks.verify`)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from labarm import events as ev
from labarm import lie
from labarm.cell.cell import make_estimator
from labarm.errors import InputError
from labarm.outcome import Status
from labarm.planning import PlanStatus
from labarm.skills._common import positive, run_skill
from labarm.skills.locate import confirm_pose
from labarm.skills.motion import PLAN_GUARD_S, move_to
from labarm.skills.results import VerifyPlaceResult

__all__ = ["verify_place", "placement_error"]


def placement_error(spec, T_obj, T_goal, up) -> dict:
    """How far ``T_obj`` (4, 4) stands from ``T_goal`` (4, 4), for the object ``spec``
    (:class:`labarm.cell.world.ObjectSpec`) on a station whose up is ``up`` (3,):

    ``position_error_mm`` (a round object — shape "cylinder": bottle, vial — at its centre on
    the axis, not at its frame's origin on the label, which a turn about the axis swings by
    radius × angle; else the frame's origin), ``origin_error_mm`` (the frame's origin),
    ``rotation_error_deg`` (the full rotation), ``tilt_deg`` (how far the axis that is up at
    the goal leans from ``up``), for a round object ``axis_error_deg`` (its axis' direction:
    the angle judged) and ``spin_deg`` (its turn about the axis: a round object has no such
    angle; reported, not judged), else None; ``judged_deg`` the angle to judge and ``round``."""
    T_obj, T_goal, up = np.asarray(T_obj, float), np.asarray(T_goal, float), np.asarray(up, float)
    round_ = spec.shape == "cylinder"  # a round object has no pose about its own axis (object y)
    e = lie.pose_error(T_obj, T_goal)
    origin_mm, rot_deg = float(np.linalg.norm(e[:3])) * 1e3, math.degrees(float(np.linalg.norm(e[3:])))
    C = np.asarray(spec.T_obj_center, float)
    pos_mm = float(np.linalg.norm((T_obj @ C)[:3, 3] - (T_goal @ C)[:3, 3])) * 1e3 if round_ else origin_mm
    up_obj = T_goal[:3, :3].T @ up
    tilt_deg = math.degrees(math.acos(float(np.clip((T_obj[:3, :3] @ up_obj) @ up, -1.0, 1.0))))
    R_err = T_goal[:3, :3].T @ T_obj[:3, :3]
    spin_deg = math.degrees(abs(math.atan2(R_err[0, 2] - R_err[2, 0], R_err[0, 0] + R_err[2, 2]))) if round_ else None
    axis_deg = math.degrees(math.acos(float(np.clip(R_err[1, 1], -1.0, 1.0)))) if round_ else None
    return dict(position_error_mm=pos_mm, origin_error_mm=origin_mm, rotation_error_deg=rot_deg, tilt_deg=tilt_deg, axis_error_deg=axis_deg, spin_deg=spin_deg,
                judged_deg=axis_deg if round_ else rot_deg, round=round_)


def verify_place(cell, obj: str, station: str, camera: str | None = None, *, view: bool = True, standoff_m: float | None = None, within_m: float | None = None,
                 within_rad: float | None = None, max_age_s: float = 0.5, min_confidence: float = 0.4, confirm_frames: int = 3, consistency_m: float = 0.002,
                 consistency_rad: float = 0.03, timeout_s: float = 3.0, plan_budget_s: float = PLAN_GUARD_S, rng: np.random.Generator | None = None) -> VerifyPlaceResult:
    """Is ``obj`` where it was put? Re-locate it at ``station`` with ``camera`` (default the
    wrist camera) and compare the located pose with the station's (``world.station_goal``:
    the station as the world model knows it — after :func:`labarm.skills.locate_fixture`,
    the located rack) within ``within_m`` / ``within_rad`` (default: the station's tolerance).

    With a camera on the arm and ``view``, the arm first moves (RRT*) to the object's viewing
    pose at the station (``ObjectSpec.T_obj_view``; ``standoff_m`` overrides its distance, as
    in ``approach``); for a round object, when that pose has no IK solution, the view turned
    about its axis by :data:`VIEW_TURNS_DEG` in turn. The detector is the object's (``Cell.estimator``, by its kind); the pose
    is confirmed as :func:`labarm.skills.locate` confirms one (``confirm_frames`` consecutive
    detections, confidence ≥ ``min_confidence``, agreeing within ``consistency_m`` /
    ``consistency_rad``, the newest ≤ ``max_age_s`` old). A round object (bottle, vial) is
    judged by its axis — the centre's position and the axis' direction —, its turn about the
    axis reported, not judged (:func:`placement_error`); anything else by its full pose.

    SUCCEEDED with the figures when within; FAILED "placed 7.2 mm from 'rack_A1' (tolerance
    3 mm)" when not; FAILED "not found at …" when the object is not confirmed within
    ``timeout_s``; the move's status when the viewing pose is not reached. A located pose
    becomes the world model's belief (source: the camera), as ``locate``'s does."""
    spec = cell.world.object(obj)
    st = cell.world.station(station)
    if spec.T_obj_view is None and view:
        raise InputError(f"obj: {obj!r} has no viewing pose (no perception spec); objects with one: {sorted(k for k, o in cell.world.objects.items() if o.T_obj_view is not None)}")
    cam_name = camera if camera is not None else cell.camera_with_mount("flange")
    cam = cell.camera(cam_name)
    est = _estimator(cell, spec, st, cam_name, cam)
    for name, v in (("max_age_s", max_age_s), ("timeout_s", timeout_s), ("consistency_m", consistency_m), ("consistency_rad", consistency_rad)):
        positive(name, v)
    for name, v in (("standoff_m", standoff_m), ("within_m", within_m), ("within_rad", within_rad)):
        if v is not None:
            positive(name, v)
    positive("min_confidence", min_confidence, allow_zero=True, hi=1.0)
    if isinstance(confirm_frames, bool) or not isinstance(confirm_frames, int) or confirm_frames < 1:
        raise InputError(f"confirm_frames: expected an int >= 1, got {confirm_frames!r}")
    if not isinstance(view, bool):
        raise InputError(f"view: expected True or False, got {view!r}")
    tol_m = float(within_m) if within_m is not None else st.tolerance_m
    tol_rad = float(within_rad) if within_rad is not None else st.tolerance_rad
    args = dict(obj=obj, station=st.name, camera=cam_name, view=view, standoff_m=standoff_m, within_m=tol_m, within_rad=tol_rad, min_confidence=min_confidence, confirm_frames=confirm_frames)
    return run_skill(cell, "verify_place", args, VerifyPlaceResult,
                     lambda: _verify(cell, spec, st, cam_name, cam, est, view, standoff_m, tol_m, tol_rad, max_age_s, min_confidence, confirm_frames, consistency_m, consistency_rad,
                                     timeout_s, plan_budget_s, rng))


# the views of a round object tried in turn when the one before has no IK solution [deg about its axis]
VIEW_TURNS_DEG = (15.0, -15.0, 30.0, -30.0)


def _estimator(cell, spec, st, cam_name, cam):
    """The object's detector (``Cell.estimator``); a plate's told how high it now rests: its
    detector segments the bench and looks for the plate's top ``height_m`` above it, and a
    nest's seat raises the top by the station's height above the fixture's base."""
    p = spec.perception
    if p is not None and p.kind == "microplate" and st.parent and st.parent in cell.world.fixtures:
        T_f = cell.world.fixture(st.parent).T_base_fixture
        seat_m = float((st.T_base_station[:3, 3] - T_f[:3, 3]) @ T_f[:3, 2])
        if abs(seat_m) > 1e-4:
            return make_estimator(dataclasses.replace(p, height_m=p.height_m + seat_m), cam.intrinsics, spec.name)
    return cell.estimator(spec.name, cam_name)


def _verify(cell, spec, st, cam_name, cam, est, view, standoff_m, tol_m, tol_rad, max_age_s, min_conf, n_conf, c_m, c_rad, timeout_s, budget_s, rng) -> VerifyPlaceResult:
    obj = spec.name
    if cell.world.held == obj:
        return VerifyPlaceResult(Status.FAILED, f"{obj!r} is still held: place it first", obj=obj, station=st.name, camera=cam_name)
    T_goal = cell.world.station_goal(st.name, obj)
    base = dict(obj=obj, station=st.name, camera=cam_name, T_base_obj_goal=T_goal, within_mm=tol_m * 1e3, within_deg=math.degrees(tol_rad))
    mv = None
    if view and cam.mount.kind == "flange":
        T_view = np.array(spec.T_obj_view, float)
        if standoff_m is not None:
            T_view[:3, 3] = T_view[:3, :3] @ np.array([0.0, 0.0, -float(standoff_m)])
        # a round object shows the same from any side: when its viewing pose has no IK solution
        # (a rack moved toward the robot and turned), the view turned about its axis
        C = np.asarray(spec.T_obj_center, float)
        for turn_deg in (0.0, *VIEW_TURNS_DEG) if spec.shape == "cylinder" else (0.0,):
            T_turn = C @ lie.make_transform(lie.rot_z(math.radians(turn_deg)), np.zeros(3)) @ lie.inverse(C)
            mv = move_to(cell, T_goal @ T_turn @ T_view, plan_budget_s=budget_s, rng=rng)
            if mv.ok or mv.plan_status != PlanStatus.INVALID_GOAL.value:  # only "no IK goal" tries the next view
                break
            cell.say(f"no configuration views {obj!r} at {st.name!r} {'face to face' if not turn_deg else f'turned {turn_deg:+g}° about its axis'}: the next view")
        if not mv.ok:
            return VerifyPlaceResult(mv.status, f"to the viewing pose of {obj!r} at {st.name!r}: {mv.reason}", view=mv, **base)
    hit, frames, found, why = confirm_pose(cell, cam, est, max_age_s, min_conf, n_conf, c_m, c_rad, timeout_s)
    if hit is None:
        return VerifyPlaceResult(Status.FAILED, f"not found at {st.name!r}: {obj!r} not confirmed by camera {cam_name!r} within {timeout_s:.1f} s ({found} of {frames} frames found; last: {why})",
                                 frames=frames, detections=found, view=mv, **base)
    T_seen, r, t_c, age, conf = hit
    cell.world.believe(obj, T_seen, t_c, cam_name, conf)
    cell.emit(ev.Located(cell.time_s, obj, cam_name, T_seen, conf, age))
    err = placement_error(spec, T_seen, T_goal, st.T_base_station[:3, 2])
    round_ = err.pop("round")
    judged = err.pop("judged_deg")
    fig = dict(T_base_obj_seen=T_seen, confidence=conf, frames=frames, detections=found, view=mv, judged_deg=judged, **err, **base)
    pos_mm, lim_mm, lim_deg = err["position_error_mm"], tol_m * 1e3, math.degrees(tol_rad)
    what = "its axis" if round_ else "turned"
    seen = f"{pos_mm:.1f} mm / {what} {judged:.2f}° from {st.name!r}" + (f" (turned {err['spin_deg']:.1f}° about its axis, not judged: round)" if round_ else "")
    if pos_mm > lim_mm:
        return VerifyPlaceResult(Status.FAILED, f"placed {pos_mm:.1f} mm from {st.name!r} (tolerance {lim_mm:g} mm; seen by camera {cam_name!r}, {n_conf} consistent detections)", **fig)
    if judged > lim_deg:
        return VerifyPlaceResult(Status.FAILED, f"placed {what} {judged:.2f}° from {st.name!r} (tolerance {lim_deg:g}°; {pos_mm:.1f} mm; seen by camera {cam_name!r})", **fig)
    return VerifyPlaceResult(Status.SUCCEEDED, f"{obj!r} seen {seen}, within {lim_mm:g} mm / {lim_deg:g}° ({n_conf} consistent detections by camera {cam_name!r})", **fig)
