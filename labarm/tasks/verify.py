"""The ``verify`` checks of a task: ground truth of a simulated cell (``cell.truth``, which
the skills never read) and the command stream every cell keeps.

* ``placed`` — the object rests within ``within_mm`` / ``within_deg`` of its resting pose
  at ``station`` (:meth:`labarm.cell.WorldModel.station_goal`), by the simulator's pose;
* ``released`` — the gripper does not hold the object (not both finger pads on it);
* ``no_contact`` — no contact of the arm with the scene during the steps in ``during``
  (contacts with the objects in ``ignore`` and with the object held when the step began
  do not count: the carried object is between the fingers);
* ``command_limits`` — every command the task sent within the position, velocity,
  acceleration and jerk limits (:func:`labarm.metrics.command_limits`).
"""

from __future__ import annotations

import math

import numpy as np

from labarm import lie
from labarm.outcome import Status
from labarm.tasks.spec import Check

__all__ = ["run_check", "pose_error"]


def pose_error(T_a, T_b) -> tuple[float, float]:
    """(position [m], rotation [rad]) distance between two poses (4, 4) (``lie.pose_error``)."""
    e = lie.pose_error(np.asarray(T_a, float), np.asarray(T_b, float))
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))


def run_check(cell, check: Check, contacts: dict[str, list], since: int):
    """The :class:`~labarm.tasks.CheckResult` of ``check`` on ``cell``, or None when it needs
    ground truth the cell has not. ``contacts``: step label → arm contacts logged during it
    (with the object held at its start as ``held``); ``since``: index of the task's first command."""
    from labarm.tasks.runner import CheckResult

    a = check.args
    truth = getattr(cell, "truth", None)
    if check.check == "command_limits":
        lim = cell.robot.limit_check(since=since)
        keys = ("ok", "samples", "max_position_fraction", "max_velocity_fraction", "max_acceleration_fraction", "max_jerk_fraction")
        fig = {k: lim.get(k) for k in keys}
        if lim.get("ok") is None:
            return CheckResult(Status.FAILED, f"cannot check: {lim.get('reason')}", check.label, check.check, fig)
        parts = ", ".join(f"{n} {lim[f'max_{k}_fraction']:.2f}" for n, k in (("q", "position"), ("v", "velocity"), ("a", "acceleration"), ("j", "jerk")))
        return CheckResult(Status.SUCCEEDED if lim["ok"] else Status.FAILED, f"{'within' if lim['ok'] else 'BEYOND'} the limits (max {parts} of the limits; {lim['samples']} commands)", check.label, check.check, fig)
    if truth is None:
        return None
    if check.check == "placed":
        obj, st = a["object"], a["station"]
        T_true = truth.T_base_obj(obj)
        T_goal = cell.world.station_goal(st, obj)
        dp, dr = pose_error(T_true, T_goal)
        pos_mm, rot_deg = dp * 1e3, math.degrees(dr)
        ok = pos_mm <= a["within_mm"] and rot_deg <= a["within_deg"]
        fig = dict(object=obj, station=st, position_error_mm=pos_mm, rotation_error_deg=rot_deg, within_mm=a["within_mm"], within_deg=a["within_deg"],
                   T_base_obj_true=T_true, T_base_obj_goal=T_goal)
        return CheckResult(Status.SUCCEEDED if ok else Status.FAILED, f"{obj!r} {pos_mm:.2f} mm / {rot_deg:.3f}° from its pose at {st!r} (limit {a['within_mm']:g} mm / {a['within_deg']:g}°)",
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
