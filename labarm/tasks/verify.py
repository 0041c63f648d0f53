"""The ``verify`` checks of a task: ground truth of a simulated cell (``cell.truth``, which
the skills never read) and the command stream every cell keeps.

* ``placed`` — the object rests within ``within_mm`` / ``within_deg`` (default: the
  station's tolerance — a rack slot's or nest's 3 mm / 2°, a bench station's 5 mm / 3°) of
  its resting pose at ``station`` (:meth:`labarm.cell.WorldModel.station_goal`), by the
  simulator's pose (and reports ``tilt_deg``: how far its up axis leans from the station's z);
  a round object (shape "cylinder": bottle, vial) is judged by its axis: the position of its
  centre on the axis and the axis' direction (``axis_error_deg``), its turn about the axis
  reported (``spin_deg``; ``origin_error_mm``: how far that swings its frame's origin on the
  label) but not judged — its pose has no such angle;
* ``released`` — the gripper does not hold the object (not both finger pads on it);
* ``no_contact`` — no contact of the arm with the scene during the steps in ``during``
  (contacts with the objects in ``ignore`` and with the object held when the step began
  do not count: the carried object is between the fingers);
* ``command_limits`` — every command the task sent within the position, velocity,
  acceleration and jerk limits (:func:`labarm.metrics.command_limits`);
* ``at_goal`` — the tool (simulator) within ``within_mm`` / ``within_deg`` of the tool goal
  of the move ``step`` at its end (after its settling);
* ``tracked`` — during ``step``, the tool's position RMSE vs the object's viewing pose
  (``T_base_obj @ T_obj_view``, both from the simulator, after every command) at most
  ``within_mm``, from ``skip_s`` after the step's start (default: when the step's motion
  starts), and the share of camera frames with a pose estimate within 1 cm of the truth
  (the paper's tracking accuracy) at least ``min_accuracy_pct``;
* ``held`` — the object rose at least ``min_lift_m`` from the start of ``lift_step`` and
  stayed that high and between the fingers for ``min_hold_s`` of ``hold_step``, its height
  varying at most ``max_slip_m`` meanwhile;
* ``smooth`` — the per-joint jerk and snap of the commands of ``step`` below the paper's table
  (the paper's definition: max differences of successive samples, :func:`labarm.metrics.motion_report`);
* ``wall_time`` — the task so far took at most ``within_s`` of wall-clock time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labarm import kinematics, lie, metrics
from labarm.outcome import Outcome, Status
from labarm.skills.verify_place import placement_error
from labarm.tasks.spec import Check

__all__ = ["CheckResult", "run_check", "pose_error"]


def pose_error(T_a, T_b) -> tuple[float, float]:
    """(position [m], rotation [rad]) distance between two poses (4, 4) (``lie.pose_error``)."""
    e = lie.pose_error(np.asarray(T_a, float), np.asarray(T_b, float))
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))


@dataclass(frozen=True, eq=False)
class CheckResult(Outcome):
    """One verification: ``label``, ``check`` kind, ``figures`` (measured values and limits)."""

    label: str = ""
    check: str = ""
    figures: Mapping[str, Any] = field(default_factory=dict)


def run_check(cell, check: Check, rec, since: int):
    """The :class:`CheckResult` of ``check`` on ``cell``, or None when it needs
    ground truth the cell has not. ``rec``: what the runner observed per step
    (:class:`labarm.tasks.runner.RunRecord`); ``since``: index of the task's first command."""
    a = check.args
    contacts = rec.contacts
    truth = getattr(cell, "truth", None)
    if check.check == "command_limits":
        lim = cell.robot.limit_check(since=since)
        keys = ("ok", "samples", "max_position_fraction", "max_velocity_fraction", "max_acceleration_fraction", "max_jerk_fraction")
        fig = {k: lim.get(k) for k in keys}
        if lim.get("ok") is None:
            return CheckResult(Status.FAILED, f"cannot check: {lim.get('reason')}", check.label, check.check, fig)
        parts = ", ".join(f"{n} {lim[f'max_{k}_fraction']:.2f}" for n, k in (("q", "position"), ("v", "velocity"), ("a", "acceleration"), ("j", "jerk")))
        return CheckResult(Status.SUCCEEDED if lim["ok"] else Status.FAILED, f"{'within' if lim['ok'] else 'BEYOND'} the limits (max {parts} of the limits; {lim['samples']} commands)", check.label, check.check, fig)
    if check.check == "wall_time":
        wall = time.perf_counter() - rec.wall0
        ok = wall <= a["within_s"]
        return CheckResult(Status.SUCCEEDED if ok else Status.FAILED, f"{wall:.1f} s wall clock so far (limit {a['within_s']:g} s)", check.label, check.check, dict(wall_s=wall, within_s=a["within_s"]))
    if check.check == "smooth":
        return _smooth(cell, check, rec, CheckResult)
    if truth is None:
        return None
    if check.check in ("at_goal", "tracked", "held"):
        missing = [a[k] for k in ("step", "lift_step", "hold_step") if k in a and a[k] not in rec.spans]
        if missing:
            return CheckResult(Status.FAILED, f"cannot check: step(s) {', '.join(missing)} did not run", check.label, check.check, dict(not_run=missing))
    if check.check == "at_goal":
        return _at_goal(cell, check, rec, CheckResult)
    if check.check == "tracked":
        return _tracked(cell, check, rec, CheckResult)
    if check.check == "held":
        return _held(cell, check, rec, CheckResult)
    if check.check == "placed":
        obj, st = a["object"], a["station"]
        station = cell.world.station(st)
        within_mm = a["within_mm"] if a["within_mm"] is not None else station.tolerance_m * 1e3
        within_deg = a["within_deg"] if a["within_deg"] is not None else math.degrees(station.tolerance_rad)
        T_true = truth.T_base_obj(obj)
        T_station = _true_station(cell, truth, st)
        T_goal = T_station @ lie.inverse(station.T_base_station) @ cell.world.station_goal(st, obj)
        spec = cell.world.object(obj)
        e = placement_error(spec, T_true, T_goal, T_station[:3, 2])
        round_, judged_deg = e["round"], e["judged_deg"]
        pos_mm, origin_mm, rot_deg, tilt_deg, axis_deg, spin_deg = (e[k] for k in ("position_error_mm", "origin_error_mm", "rotation_error_deg", "tilt_deg", "axis_error_deg", "spin_deg"))
        ok = pos_mm <= within_mm and judged_deg <= within_deg
        fig = dict(object=obj, station=st, station_kind=station.kind, position_error_mm=pos_mm, origin_error_mm=origin_mm, rotation_error_deg=rot_deg, tilt_deg=tilt_deg, axis_error_deg=axis_deg,
                   spin_deg=spin_deg, within_mm=within_mm, within_deg=within_deg, T_base_obj_true=T_true, T_base_obj_goal=T_goal)
        what = (f"its axis {axis_deg:.3f}° off (turned {spin_deg:.2f}° about it, not judged: round; its label's centre {origin_mm:.2f} mm off)" if round_ else f"{rot_deg:.3f}°")
        return CheckResult(Status.SUCCEEDED if ok else Status.FAILED, f"{obj!r} {pos_mm:.2f} mm / {what} from its pose at {st!r}, tilted {tilt_deg:.2f}° (limit {within_mm:g} mm / {within_deg:g}°)",
                           check.label, check.check, fig)
    if check.check == "released":
        obj = a["object"]
        grasped = bool(truth.is_grasped(obj))
        fig = dict(object=obj, grasped=grasped, believed_held=cell.world.held == obj)
        return CheckResult(Status.FAILED if grasped else Status.SUCCEEDED, f"{obj!r} {'still between the fingers' if grasped else 'released'}", check.label, check.check, fig)
    if check.check == "no_contact":
        found, missing = [], []
        for lab in a["during"]:
            if lab not in contacts:
                missing.append(lab)
                continue
            held, log = contacts[lab]
            skip = tuple(f"obj_{n}_" for n in set(a["ignore"]) | ({held} if held else set()))
            found += [(lab, t, g1, g2) for t, g1, g2, _ in log if not (g1.startswith(skip) or g2.startswith(skip))]
        fig = dict(during=list(a["during"]), ignore=list(a["ignore"]), contacts=len(found), first=[list(x) for x in found[:5]], not_run=missing)
        if found:
            lab, t, g1, g2 = found[0]
            return CheckResult(Status.FAILED, f"{len(found)} arm contacts with the scene during {', '.join(a['during'])}; first at t = {t:.2f} s in {lab}: {g1} / {g2}", check.label, check.check, fig)
        if missing:
            return CheckResult(Status.FAILED, f"cannot check: step(s) {', '.join(missing)} did not run", check.label, check.check, fig)
        return CheckResult(Status.SUCCEEDED, f"no arm contact with the scene during {', '.join(a['during'])}", check.label, check.check, fig)
    raise AssertionError(check.check)  # pragma: no cover - the loader knows every kind


def _true_station(cell, truth, name: str) -> np.ndarray:
    """T_base_station of ``name`` where it really is: the simulator's scenario (a rack moved
    from the layout takes its slots along; the world model may still believe the layout),
    else the world model's."""
    scn = getattr(getattr(truth, "sim", None), "scenario", None)
    if scn is not None and any(s.name == name for s in scn.stations):
        return truth.T_base_world @ scn.station(name).pose.matrix
    return cell.world.station(name).T_base_station


def _at_goal(cell, check, rec, CheckResult):
    a, lab = check.args, check.args["step"]
    res = rec.results.get(lab)
    T_goal = getattr(res, "T_base_tcp_goal", None)
    if T_goal is None and getattr(res, "q_goal", None) is not None:
        T_goal = kinematics.fk(cell.model, res.q_goal)
    if T_goal is None:
        return CheckResult(Status.FAILED, f"cannot check: step {lab!r} has no tool goal ({getattr(res, 'reason', 'no result')})", check.label, check.check, {})
    T_true = rec.T_base_tcp_end[lab]
    dp, dr = pose_error(T_true, T_goal)
    mm, deg = dp * 1e3, math.degrees(dr)
    fig = dict(step=lab, position_error_mm=mm, rotation_error_deg=deg, within_mm=a["within_mm"], within_deg=a["within_deg"], T_base_tcp_true=T_true, T_base_tcp_goal=T_goal)
    if getattr(res, "q_goal", None) is not None:
        dk = pose_error(kinematics.fk(cell.model, res.q_goal), T_goal)
        fig.update(ik_position_error_mm=dk[0] * 1e3, ik_rotation_error_deg=math.degrees(dk[1]))
    ok = mm <= a["within_mm"] and deg <= a["within_deg"]
    return CheckResult(Status.SUCCEEDED if ok else Status.FAILED, f"tool {mm:.2e} mm / {deg:.2e}° from the goal of {lab!r} (limit {a['within_mm']:g} mm / {a['within_deg']:g}°)", check.label, check.check, fig)


def _nearest(ts: np.ndarray, t: float) -> int:
    i = int(np.clip(np.searchsorted(ts, t), 0, len(ts) - 1))
    return i - 1 if i > 0 and abs(ts[i - 1] - t) < abs(ts[i] - t) else i


def _tracked(cell, check, rec, CheckResult):
    a, lab, obj = check.args, check.args["step"], check.args["object"]
    smp = rec.samples.get(lab, [])
    if len(smp) < 5:
        return CheckResult(Status.FAILED, f"cannot check: {len(smp)} ground-truth samples during {lab!r}", check.label, check.check, {})
    t = np.array([x[0] for x in smp])
    T_tcp = np.array([x[1] for x in smp])
    T_obj = np.array([x[2][obj] for x in smp])
    T_des = T_obj @ np.asarray(cell.world.object(obj).T_obj_view, float)
    step = rec.steps[lab]
    skip = a["skip_s"] if a["skip_s"] is not None else (float(getattr(step.motion[1], "start_s", 0.0)) if step.motion is not None and step.motion[0] == obj else 0.0)
    win = t >= rec.spans[lab][0] + skip
    err = np.linalg.norm(T_tcp[:, :3, 3] - T_des[:, :3, 3], axis=1)
    rmse = float(np.sqrt(np.mean(err[win] ** 2))) if win.any() else math.nan
    frames = [f for f in rec.frames.get(lab, []) if not f.get("dropped")]
    good = found = 0
    for f in frames:
        if f.get("found") and f.get("T_base_obj_meas") is not None:
            found += 1
            T_true = T_obj[_nearest(t, float(f["t_capture"]))]
            good += float(np.linalg.norm(np.asarray(f["T_base_obj_meas"], float)[:3, 3] - T_true[:3, 3])) <= 0.01
    acc = 100.0 * good / len(frames) if frames else math.nan
    travel = float(np.ptp(T_obj[:, :3, 3], axis=0).max())
    fig = dict(step=lab, object=obj, position_rmse_mm=rmse * 1e3, position_max_mm=float(err[win].max()) * 1e3 if win.any() else None, window_s=[float(t[win][0]), float(t[win][-1])] if win.any() else None,
               accuracy_pct=acc, precision_pct=100.0 * good / found if found else math.nan, recall_pct=acc, frames_with_estimate=found, frames=len(frames), object_travel_m=travel, within_mm=a["within_mm"], min_accuracy_pct=a["min_accuracy_pct"])
    ok = bool(rmse * 1e3 <= a["within_mm"] and acc >= a["min_accuracy_pct"])
    return CheckResult(Status.SUCCEEDED if ok else Status.FAILED, f"tool RMSE {rmse * 1e3:.2f} mm vs the viewing pose (limit {a['within_mm']:g} mm), {acc:.1f} % of {len(frames)} frames within 1 cm (limit {a['min_accuracy_pct']:g} %), the {obj} travelled {travel * 100:.1f} cm",
                       check.label, check.check, fig)


def _held(cell, check, rec, CheckResult):
    a, obj = check.args, check.args["object"]
    lift, hold = rec.samples.get(a["lift_step"], []), rec.samples.get(a["hold_step"], [])
    if not lift or len(hold) < 2:
        return CheckResult(Status.FAILED, "cannot check: no ground-truth samples of the lift or the hold", check.label, check.check, {})
    z0 = float(lift[0][2][obj][2, 3])
    zs = np.array([x[2][obj][2, 3] for x in hold])
    grasped = np.array([x[3][obj] for x in hold])
    dt = float(np.median(np.diff([x[0] for x in hold])))
    lift_m = float(zs.min() - z0)
    held_s = round(float(np.count_nonzero((zs - z0 >= a["min_lift_m"]) & grasped)) * dt, 6)
    slip = float(np.ptp(zs))
    fig = dict(object=obj, lift_m=lift_m, held_s=held_s, slip_m=slip, grasped_all_along=bool(grasped.all()), min_lift_m=a["min_lift_m"], min_hold_s=a["min_hold_s"], max_slip_m=a["max_slip_m"])
    ok = lift_m >= a["min_lift_m"] and held_s >= a["min_hold_s"] - 0.5 * dt and slip <= a["max_slip_m"]
    return CheckResult(Status.SUCCEEDED if ok else Status.FAILED, f"{obj!r} lifted {lift_m * 100:.1f} cm, held {held_s:.1f} s between the fingers, height varied {slip * 1e3:.1f} mm (limits ≥ {a['min_lift_m'] * 100:g} cm, ≥ {a['min_hold_s']:g} s, ≤ {a['max_slip_m'] * 1e3:g} mm)",
                       check.label, check.check, fig)


def _smooth(cell, check, rec, CheckResult):
    lab = check.args["step"]
    if lab not in rec.commands:
        return CheckResult(Status.FAILED, f"cannot check: step {lab!r} did not run", check.label, check.check, {})
    n0, n1 = rec.commands[lab]
    t, q = np.array(cell.robot.t[n0:n1]), np.array(cell.robot.q[n0:n1])
    if len(t) < 8:
        return CheckResult(Status.FAILED, f"cannot check: {len(t)} commands in {lab!r}", check.label, check.check, {})
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    rep = metrics.motion_report(t[keep], q[keep])
    pv = metrics.PAPER_VALUES["joint_motion"]
    jerk, snap = rep["paper_deg"]["jerk"], rep["paper_deg"]["snap"]
    ok_j = all(x < p for x, p in zip(jerk, pv["jerk"]))
    ok_s = all(x < p for x, p in zip(snap, pv["snap"]))
    fig = dict(step=lab, jerk_deg_s3=jerk, snap_deg_s4=snap, paper_jerk_deg_s3=pv["jerk"], paper_snap_deg_s4=pv["snap"], jerk_below_paper=ok_j, snap_below_paper=ok_s, samples=rep["samples"])
    worst_j = max(x / p for x, p in zip(jerk, pv["jerk"]))
    worst_s = max(x / p for x, p in zip(snap, pv["snap"]))
    return CheckResult(Status.SUCCEEDED if ok_j and ok_s else Status.FAILED, f"per-joint jerk ≤ {worst_j:.2f} and snap ≤ {worst_s:.2f} of the paper's table in {lab!r} (paper definition, {rep['samples']} commands)",
                       check.label, check.check, fig)
