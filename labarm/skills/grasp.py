"""``grasp`` and ``lift``: act only on a fresh, confirmed pose; every Cartesian line checked
against the wrist-singularity guard before the arm moves (issue 11's safety rules)."""

from __future__ import annotations

import numpy as np

from labarm import events as ev
from labarm import kinematics, lie
from labarm.outcome import Status
from labarm.skills._common import guarded_line, positive, run_skill, translated
from labarm.skills.locate import locate
from labarm.skills.motion import PLAN_GUARD_S, move_to
from labarm.skills.results import GraspResult, HoldResult, LiftResult

__all__ = ["grasp", "lift", "hold"]


def grasp(cell, obj: str, pose=None, *, max_age_s: float = 0.5, min_confidence: float = 0.8, redetect_s: float = 2.0, camera: str | None = None,
          plan_budget_s: float = PLAN_GUARD_S, rng: np.random.Generator | None = None) -> GraspResult:
    """Take ``obj`` with the gripper, by its grasp spec.

    The pose acted on is ``pose`` (a LocateResult/TrackResult) or the world model's belief; it
    must come from a camera, be at most ``max_age_s`` old and have confidence ≥
    ``min_confidence`` — else the arm holds and re-detects with the wrist camera (``camera``)
    for at most ``redetect_s``, and the grasp is REFUSED with the reason when that fails.
    REFUSED before anything moves when the gripper's stroke is smaller than the opening the
    grasp needs (``GraspSpec.impossible``: a Hand-E cannot span a microplate). Then: open,
    joint-space move (RRT*) to the pre-grasp pose, the Cartesian descent (REFUSED
    when the guard finds a wrist singularity on the line, FAILED when unreachable or in
    collision), close, and confirm by the measured width (FAILED: missed). On success the
    world model holds the object in the gripper."""
    spec = cell.world.object(obj)
    if spec.grasp is None:
        return GraspResult(Status.FAILED, f"{obj!r} has no grasp spec (objects with one: {sorted(k for k, o in cell.world.objects.items() if o.grasp is not None)})", obj=obj)
    cam_name = camera if camera is not None else cell.camera_with_mount("flange")
    cell.camera(cam_name)
    for name, v in (("max_age_s", max_age_s), ("redetect_s", redetect_s), ("plan_budget_s", plan_budget_s)):
        positive(name, v, allow_zero=name == "redetect_s")
    args = dict(obj=obj, max_age_s=max_age_s, min_confidence=min_confidence, redetect_s=redetect_s, camera=cam_name)
    return run_skill(cell, "grasp", args, GraspResult, lambda: _grasp(cell, obj, spec, pose, max_age_s, min_confidence, redetect_s, cam_name, plan_budget_s, rng))


def _fresh(cell, obj, pose, max_age_s, min_conf):
    """(T_base_obj, age_s, source, why-not or "")."""
    if pose is not None and getattr(pose, "T_base_obj", None) is not None:
        T, t_c, conf, src = np.asarray(pose.T_base_obj, float), float(pose.t_capture_s), float(pose.confidence), getattr(pose, "camera", "") or "track"
    else:
        b = cell.world.belief(obj)
        if b is None or b.T_base_obj is None:
            return None, float("inf"), "", "no pose"
        T, t_c, conf, src = b.T_base_obj, b.t_s, b.confidence, b.source
    age = cell.time_s - t_c
    if src not in cell.cameras:
        return T, age, src, f"the pose comes from {src!r}, not from a camera"
    if age > max_age_s:
        return T, age, src, f"the pose is {age:.2f} s old (limit {max_age_s:.2f} s)"
    if conf < min_conf:
        return T, age, src, f"confidence {conf:.2f} < {min_conf:.2f}"
    return T, age, src, ""


def _grasp(cell, obj, spec, pose, max_age_s, min_conf, redetect_s, cam_name, budget_s, rng) -> GraspResult:
    g = spec.grasp
    impossible = g.impossible(float(cell.model.tool_stroke_m or 0.0), f"the {cell.model.tool_name or 'gripper'}")
    if impossible:  # before anything moves: this gripper cannot physically take it
        return GraspResult(Status.REFUSED, f"refused: {impossible}", obj=obj)
    cell.brake_to_rest()
    T, age, src, why = _fresh(cell, obj, pose, max_age_s, min_conf)
    redetect = 0.0
    if why:
        t0 = cell.time_s
        cell.say(f"pose not fresh ({why}): re-detecting for up to {redetect_s:.1f} s")
        r = locate(cell, obj, cam_name, max_age_s=max_age_s, min_confidence=min_conf, timeout_s=redetect_s) if redetect_s > 0 else None
        redetect = cell.time_s - t0
        if r is None or not r.ok:
            return GraspResult(Status.REFUSED, f"refused: no fresh, confirmed pose of {obj!r} after {redetect:.1f} s of re-detection ({why}; {r.reason if r else 'no re-detection'})", obj=obj, pose_age_s=age, pose_source=src, redetect_s=redetect)
        T, age, src = r.T_base_obj, r.age_s, cam_name
    figures = dict(obj=obj, T_base_obj=T, pose_age_s=age, pose_source=src, redetect_s=redetect)
    cell.set_gripper(g.width_open_m)
    T_grasp = T @ g.T_obj_tcp
    mv = move_to(cell, T @ g.T_obj_pregrasp(), plan_budget_s=budget_s, rng=rng)
    if not mv.ok:
        return GraspResult(mv.status, f"to the pre-grasp pose: {mv.reason}", **figures)
    chk, why = guarded_line(cell, T_grasp, speed_m_s=0.05, checker=cell.world.checker(object_pad_m=0.0, static_pad_m=0.0))  # the object and the scene as they are: only the fingers may straddle it
    if why:
        status = Status.REFUSED if chk.status == "singular" else Status.FAILED
        return GraspResult(status, f"{'refused' if status is Status.REFUSED else 'failed'}: the Cartesian descent: {why}", max_wrist_condition=chk.max_condition, **figures)
    width = cell.set_gripper(0.0)
    if abs(width - g.width_closed_m) > g.width_tol_m:
        cell.set_gripper(g.width_open_m)
        return GraspResult(Status.FAILED, f"missed: the gripper closed to {width * 1e3:.1f} mm (expected {g.width_closed_m * 1e3:.1f} ± {g.width_tol_m * 1e3:.1f} mm)", width_m=width, max_wrist_condition=chk.max_condition, **figures)
    # the fingers centre the object along their closing axis (tool y): that offset is known
    T_tcp_obj = lie.inverse(kinematics.fk(cell.model, cell.command_state.q)) @ T
    T_tcp_obj[1, 3] = lie.inverse(g.T_obj_tcp)[1, 3]
    cell.world.attach(obj, T_tcp_obj, cell.time_s)
    cell.emit(ev.WorldUpdated(cell.time_s, obj, True, None))
    return GraspResult(Status.SUCCEEDED, f"holding {obj!r} ({width * 1e3:.1f} mm)", width_m=width, max_wrist_condition=chk.max_condition, **figures)


def lift(cell, height_m: float = 0.08, *, speed_m_s: float = 0.05) -> LiftResult:
    """Raise the tool ``height_m`` straight up (base z), after the singularity guard accepted
    the line (REFUSED otherwise); FAILED when the gripper no longer holds what it held."""
    positive("height_m", height_m, hi=1.0)
    positive("speed_m_s", speed_m_s, hi=0.5)
    return run_skill(cell, "lift", dict(height_m=height_m), LiftResult, lambda: _lift(cell, height_m, speed_m_s))


def _lift(cell, height_m, speed_m_s) -> LiftResult:
    q = cell.brake_to_rest()
    held = cell.world.held
    chk, why = guarded_line(cell, translated(kinematics.fk(cell.model, q), [0.0, 0.0, height_m]), speed_m_s=speed_m_s)
    width = float(cell.robot.gripper_width_m)
    if why:
        return LiftResult(Status.REFUSED if chk.status == "singular" else Status.FAILED, f"the Cartesian lift: {why}", 0.0, width)
    if held is not None:
        g = cell.world.object(held).grasp
        if abs(width - g.width_closed_m) > g.width_tol_m:
            return LiftResult(Status.FAILED, f"{held!r} slipped: the gripper width is {width * 1e3:.1f} mm", height_m, width)
    return LiftResult(Status.SUCCEEDED, f"lifted {height_m * 100:.1f} cm", height_m, width)


def hold(cell, duration_s: float = 1.0) -> HoldResult:
    """Keep the arm still (braked to rest first) for ``duration_s`` [s] of robot time; FAILED
    when the gripper held an object and its width says it slipped meanwhile."""
    positive("duration_s", duration_s, hi=3600.0)
    return run_skill(cell, "hold", dict(duration_s=duration_s), HoldResult, lambda: _hold(cell, duration_s))


def _hold(cell, duration_s) -> HoldResult:
    held = cell.world.held
    w0 = float(cell.robot.gripper_width_m)
    t0 = cell.time_s
    cell.hold(duration_s)
    w1 = float(cell.robot.gripper_width_m)
    dur = cell.time_s - t0
    if held is not None:
        g = cell.world.object(held).grasp
        if abs(w1 - g.width_closed_m) > g.width_tol_m:
            return HoldResult(Status.FAILED, f"{held!r} slipped: the gripper width is {w1 * 1e3:.1f} mm", dur, w0, w1)
    return HoldResult(Status.SUCCEEDED, f"held still {dur:.1f} s" + (f" holding {held!r}" if held else ""), dur, w0, w1)
