"""The task runner: the steps of a :class:`~labarm.tasks.Task` on a :class:`~labarm.cell.Cell`.

:func:`run_task` runs the steps in order and stops at the first that does not succeed, then
runs the ``finally`` steps (also after a failure; not after an interrupt: a stop request
means stop), then the ``verify`` checks (ground truth, simulated cells only). It never raises
for expected failures: everything that happened is in the returned :class:`TaskResult` and
in the typed events it records (``task_started``, ``step_started`` / ``step_ended`` around
the skills' own ``skill_started`` / ``skill_ended``, ``check_ended``, ``task_ended``), each
serialised by :func:`labarm.events.to_record` into the recorder (e.g. a crash-safe
:class:`labarm.tasks.log.RunLog`), so a report can be made from the log alone.

Results flow between steps through a :class:`TaskContext` (no globals): ``approach`` and
``grasp`` act on the pose of the newest successful ``locate`` / ``track`` of their object;
``place`` puts down what the gripper holds (the world model knows it).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from labarm import events as ev
from labarm.control import interrupt_reason
from labarm.errors import HardwareError, LabarmError
from labarm.outcome import Outcome, Status
from labarm.tasks.spec import SKILLS, Step, Task, check_names
from labarm.tasks.verify import CheckResult, run_check

__all__ = ["TaskContext", "StepResult", "CheckResult", "TaskResult", "run_task", "TaskStarted", "StepStarted", "StepEnded", "TruthSampled", "CheckEnded", "TaskEnded", "TRUTH_PERIOD_S"]

TRUTH_PERIOD_S = 0.05  # ground-truth samples in the log: one every 50 ms of robot time


# -- events ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskStarted(ev.Event):
    """A task began: its ``task`` name, ``description``, ``scenario``, ``seed`` and the
    ``steps`` / ``finally_steps`` / ``verify`` labels with their skills/checks."""

    kind: ClassVar[str] = "task_started"
    task: str = ""
    description: str = ""
    scenario: str | None = None
    seed: int = 0
    steps: tuple = ()
    finally_steps: tuple = ()
    verify: tuple = ()


@dataclass(frozen=True)
class StepStarted(ev.Event):
    """Step ``label`` (``section`` "steps" or "finally", ``index`` in it) of ``skill`` began
    with the file's ``values``."""

    kind: ClassVar[str] = "step_started"
    label: str = ""
    skill: str = ""
    section: str = "steps"
    index: int = 0
    values: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StepEnded(ev.Event):
    """Step ``label`` ended: ``status``, ``reason``, the skill result's ``figures``,
    ``duration_s`` (robot time) and ``wall_s``."""

    kind: ClassVar[str] = "step_ended"
    label: str = ""
    skill: str = ""
    section: str = "steps"
    index: int = 0
    status: Any = None
    reason: str = ""
    figures: Mapping[str, Any] = field(default_factory=dict)
    duration_s: float = 0.0
    wall_s: float = 0.0


@dataclass(frozen=True, eq=False)
class TruthSampled(ev.Event):
    """The simulator's ground truth over step ``label`` (a SimCell only, for the report's
    plots): robot times ``t_s`` (K,), the tool ``T_base_tcp`` (K, 4, 4) and per object
    ``{"T_base_obj": (K, 4, 4), "T_obj_view": (4, 4) or None, "grasped": (K,)}``, one sample
    every :data:`TRUTH_PERIOD_S`. Written when the step ends (a killed run loses the step's)."""

    kind: ClassVar[str] = "truth"
    label: str = ""
    t_s: np.ndarray | None = None
    T_base_tcp: np.ndarray | None = None
    objects: Mapping[str, Any] = field(default_factory=dict)


def _truth_event(cell, label: str, samples: list) -> TruthSampled | None:
    """The step's truth samples thinned to one per :data:`TRUTH_PERIOD_S` (the last kept)."""
    if not samples:
        return None
    keep, t_last = [], -math.inf
    for k, s in enumerate(samples):
        if s[0] - t_last >= TRUTH_PERIOD_S - 1e-9 or k == len(samples) - 1:
            keep.append(s)
            t_last = s[0]
    objects = {}
    for name in keep[0][2]:
        view = getattr(cell.world.objects.get(name), "T_obj_view", None)
        objects[name] = {"T_base_obj": np.array([s[2][name] for s in keep]), "T_obj_view": None if view is None else np.asarray(view, float),
                         "grasped": np.array([bool(s[3][name]) for s in keep])}
    return TruthSampled(float(keep[-1][0]), label, np.array([s[0] for s in keep]), np.array([s[1] for s in keep]), objects)


@dataclass(frozen=True)
class CheckEnded(ev.Event):
    """Verification ``label`` (of kind ``check``) gave ``status``, ``reason`` and ``figures``."""

    kind: ClassVar[str] = "check_ended"
    label: str = ""
    check: str = ""
    status: Any = None
    reason: str = ""
    figures: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TaskEnded(ev.Event):
    """The task ended: ``status``, ``reason``, ``wall_s``, ``sim_s`` (robot time of the
    task), ``command_limits`` (:func:`labarm.metrics.command_limits` of every command the
    task sent) and the checks left ``unverified`` (no ground truth on this cell)."""

    kind: ClassVar[str] = "task_ended"
    task: str = ""
    status: Any = None
    reason: str = ""
    wall_s: float = 0.0
    sim_s: float = 0.0
    command_limits: Mapping[str, Any] = field(default_factory=dict)
    unverified: tuple = ()


# -- results --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StepResult(Outcome):
    """One step: ``label``, ``skill``, ``section`` ("steps" / "finally"), ``index``, the
    skill's ``result`` (None when it raised), ``t_start_s`` / ``duration_s`` robot time,
    ``wall_s``."""

    label: str = ""
    skill: str = ""
    section: str = "steps"
    index: int = 0
    result: Outcome | None = None
    t_start_s: float = math.nan
    duration_s: float = 0.0
    wall_s: float = 0.0

    @property
    def figures(self) -> dict:
        """The skill result's fields (JSON-able), without status and reason."""
        return _figures(self.result)


@dataclass(frozen=True, eq=False)
class TaskResult(Outcome):
    """The task's outcome: SUCCEEDED exactly when every step, every ``finally`` step and
    every check succeeded. ``steps`` / ``finally_steps`` (:class:`StepResult`; steps after a
    failed one are not run, hence absent), ``checks`` (:class:`CheckResult`), ``unverified``
    (check labels that need ground truth this cell has not), ``command_limits`` of every
    command of the task, ``wall_s``, ``sim_s``, ``seed``."""

    task: str = ""
    steps: tuple[StepResult, ...] = ()
    finally_steps: tuple[StepResult, ...] = ()
    checks: tuple[CheckResult, ...] = ()
    unverified: tuple[str, ...] = ()
    command_limits: Mapping[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    sim_s: float = 0.0
    seed: int = 0

    def step(self, label: str) -> StepResult:
        for s in self.steps + self.finally_steps:
            if s.label == label:
                return s
        raise KeyError(f"no step {label!r} ran; ran: {[s.label for s in self.steps + self.finally_steps]}")

    def check(self, label: str) -> CheckResult:
        for c in self.checks:
            if c.label == label:
                return c
        raise KeyError(f"no check {label!r}; checks: {[c.label for c in self.checks]}")


def _figures(res) -> dict:
    if res is None:
        return {}
    return ev.to_jsonable({f.name: getattr(res, f.name) for f in dataclasses.fields(res) if f.name not in ("status", "reason")})


# -- context --------------------------------------------------------------------------------------


class TaskContext:
    """What flows between the steps of one run: ``rng`` (the planner's Generator), the
    newest successful pose of each object (``poses``: a LocateResult / TrackResult) and the
    results by step label (``results``)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.poses: dict[str, Outcome] = {}
        self.results: dict[str, Outcome] = {}

    def pose(self, obj: str | None):
        """The newest located/tracked pose of ``obj`` (None: the skill uses the world model's belief)."""
        return self.poses.get(obj) if obj is not None else None

    def note(self, step: Step, res: Outcome) -> None:
        self.results[step.label] = res
        if res.ok and step.skill in ("locate", "track") and getattr(res, "T_base_obj", None) is not None:
            self.poses[step.obj] = res


@dataclass
class RunRecord:
    """What the runner observed per step label, for the ``verify`` checks (private to the
    runner and :mod:`labarm.tasks.verify`): arm ``contacts`` (held object, log), ground-truth
    ``samples`` (t, T_base_tcp, {obj: T_base_obj}, {obj: grasped}) after every command,
    camera ``frames`` (the loops' frame records), ``commands`` (first, end) indices into the
    command tap, robot-time ``spans`` (start, end), ``T_base_tcp_end`` (truth), the step
    objects, and the task's start on the wall clock."""

    wall0: float
    steps: dict = field(default_factory=dict)
    contacts: dict = field(default_factory=dict)
    samples: dict = field(default_factory=dict)
    frames: dict = field(default_factory=dict)
    commands: dict = field(default_factory=dict)
    spans: dict = field(default_factory=dict)
    T_base_tcp_end: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)


def _call(cell, step: Step, ctx: TaskContext) -> Outcome:
    fn = SKILLS[step.skill][0]
    params = inspect.signature(fn).parameters
    kw = dict(step.args)
    pos = []
    if "obj" in params:
        pos.append(kw.pop("obj"))
    if "target" in params:
        pos.append(kw.pop("target"))
    if "pose" in params:
        kw["pose"] = ctx.pose(step.obj)
    if "rng" in params:
        kw["rng"] = ctx.rng
    return fn(cell, *pos, **kw)


# -- the runner -----------------------------------------------------------------------------------


def run_task(task: Task, cell, *, recorder: Callable[[dict], None] | None = None, progress: Callable[[str, str], None] | None = None,
             rng: np.random.Generator | None = None, seed: int | None = None, snapshot: Callable[[str, Any], None] | None = None,
             settle_s: float = 0.5) -> TaskResult:
    """Run ``task`` on ``cell``; returns its :class:`TaskResult` (never raises for failures
    or interrupts).

    Args:
        task: a :class:`~labarm.tasks.Task` (e.g. :func:`~labarm.tasks.find_task`).
        cell: a :class:`~labarm.cell.Cell`; with ``cell.truth`` (a SimCell) the ``verify``
            checks are evaluated, otherwise they are listed as unverified.
        recorder: receives every event as a dict (``labarm.events.to_record``) for the run;
            None keeps the cell's own.
        progress: ``progress(label, message)`` for a person; None keeps the cell's own.
        rng / seed: the planner's Generator, or a seed for one (default: ``task.seed`` or 0).
        snapshot: ``snapshot(name, frame)`` with a frame of the cell's fixed camera at the
            "start" and the "end" (pictures for the report); None: none taken.
        settle_s: robot time the arm is held still before the ground-truth checks (the
            placed object comes to rest).

    Raises:
        TaskError: the task names an object, station, camera or pose this cell does not have
            (before anything moves).
    """
    world = cell.world
    check_names(task, objects=world.objects, stations=world.stations, cameras=cell.cameras, poses=world.poses)
    seed_used = int(seed if seed is not None else task.seed if task.seed is not None else 0)
    ctx = TaskContext(rng if rng is not None else np.random.default_rng(seed_used))
    saved = (cell.recorder, cell.progress)
    if recorder is not None:
        cell.recorder = recorder
    user = progress if progress is not None else cell.progress
    current = [""]  # the step's label labels the skills' messages outside their own skill

    def say(label: str, msg: str) -> None:
        if user is not None:
            user(label or current[0], msg)

    cell.progress = say
    wall0, t0, n0 = time.perf_counter(), cell.time_s, len(cell.robot.t)
    interrupted: list[str] = []
    try:
        cell.emit(TaskStarted(t0, task.name, task.description, str(task.scenario) if task.scenario else None, seed_used,
                              tuple((s.label, s.skill) for s in task.steps), tuple((s.label, s.skill) for s in task.finally_steps), tuple((c.label, c.check) for c in task.verify)))
        _snapshot(cell, snapshot, "start", interrupted)
        sim = hasattr(cell, "truth")
        watch = {lab for c in task.verify if c.check == "no_contact" for lab in c.args["during"]} if sim else set()
        sample: dict[str, set] = {}  # step label → objects whose ground truth is sampled during it
        for c in task.verify if sim else ():
            for key in ("step", "lift_step", "hold_step"):
                if c.check in ("tracked", "held") and key in c.args:
                    sample.setdefault(c.args[key], set()).add(c.args["object"])
        rec = RunRecord(wall0, {s.label: s for s in task.steps + task.finally_steps}, results=ctx.results)
        downstream = cell.recorder

        def recorder_(e) -> None:  # the camera frames of the sampled steps, for the tracking check
            if e.get("kind") == "frame" and current[0] in sample:
                rec.frames.setdefault(current[0], []).append(e)
            if downstream is not None:
                downstream(e)

        if sample:
            cell.recorder = recorder_
        run_step = lambda step, section, i, n: _run_step(cell, step, section, i, n, ctx, say, watch, sample, rec, interrupted, current)  # noqa: E731
        done: list[StepResult] = []
        for i, step in enumerate(task.steps):
            r = run_step(step, "steps", i, len(task.steps))
            done.append(r)
            if not r.ok:
                break
        fin: list[StepResult] = []
        if not interrupted:
            for i, step in enumerate(task.finally_steps):
                r = run_step(step, "finally", i, len(task.finally_steps))
                fin.append(r)
                if interrupted:
                    break
        checks: list[CheckResult] = []
        unverified: list[str] = []
        if interrupted:  # stop means stop: only the checks that need no motion, of the steps that ended
            try:

                ended = {r.label for r in done + fin if r.ok}
                for c in task.verify:
                    if c.check in _NO_MOTION_CHECKS and (c.check == "command_limits" or c.args.get("step") in ended):
                        res = run_check(cell, c, rec, n0)
                        if res is not None:
                            checks.append(res)
                            cell.emit(CheckEnded(cell.time_s, c.label, c.check, res.status, res.reason, ev.to_jsonable(res.figures)))
            except KeyboardInterrupt:
                pass
        else:
            try:
                if hasattr(cell, "truth") and settle_s > 0:
                    try:
                        cell.hold(settle_s)
                    except HardwareError as exc:  # the robot is gone: the checks run on what was recorded
                        say("verify", f"could not hold the arm still before the checks: {exc}")

                for c in task.verify:
                    res = run_check(cell, c, rec, n0)
                    if res is None:
                        unverified.append(c.label)
                        continue
                    checks.append(res)
                    cell.emit(CheckEnded(cell.time_s, c.label, c.check, res.status, res.reason, ev.to_jsonable(res.figures)))
                    say("verify", f"{c.label}: {res.status.value} ({res.reason})")
            except KeyboardInterrupt as exc:
                interrupted.append(interrupt_reason(exc))
        _snapshot(cell, snapshot, "end", interrupted)
        limits = cell.robot.limit_check(since=n0)
        status, reason = _verdict(done, fin, checks, interrupted, task)
        res = TaskResult(status, reason, task.name, tuple(done), tuple(fin), tuple(checks), tuple(unverified), ev.to_jsonable(limits),
                         time.perf_counter() - wall0, cell.time_s - t0, seed_used)
        cell.emit(TaskEnded(cell.time_s, task.name, status, reason, res.wall_s, res.sim_s, res.command_limits, res.unverified))
        return res
    finally:
        cell.recorder, cell.progress = saved


# checks evaluated also after an interrupt (they read what was recorded; nothing moves)
_NO_MOTION_CHECKS = ("at_goal", "smooth", "command_limits")


def _snapshot(cell, snapshot, name: str, interrupted: list[str]) -> None:
    if snapshot is None or interrupted:
        return
    cam = next((c for c in cell.cameras.values() if c.mount.kind == "fixed"), None)
    if cam is None:
        return
    try:
        frame = cam.camera.capture()
        if frame is not None:
            snapshot(name, frame)
    except KeyboardInterrupt as exc:
        interrupted.append(interrupt_reason(exc))


def _run_step(cell, step: Step, section: str, i: int, n: int, ctx: TaskContext, say, watch: set[str], sample: dict, rec: RunRecord, interrupted: list[str], current: list[str]) -> StepResult:
    current[0] = step.label
    t_start, w_start, n_cmd = cell.time_s, time.perf_counter(), len(cell.robot.t)
    res: Outcome | None = None
    truth = getattr(cell, "truth", None)
    n_contacts = len(truth.contact_log) if truth is not None else 0
    n_samples = len(truth.samples) if truth is not None else 0
    held = cell.world.held  # the carried object's contacts with the fingers are not the scene's
    moving = step.motion is not None and hasattr(cell, "move_object")
    try:
        cell.emit(StepStarted(t_start, step.label, step.skill, section, i, ev.to_jsonable(step.values)))
        say(step.label, f"{'step' if section == 'steps' else 'finally'} {i + 1}/{n}: {step.skill}" + (f" while the {step.motion[0]} moves ({type(step.motion[1]).__name__})" if moving else ""))
        if step.label in watch:
            truth.watch(ignore=())
        if step.label in sample:
            truth.record(sorted(sample[step.label]))
        if moving:
            cell.move_object(*step.motion)
        res = _call(cell, step, ctx)
        status, reason = res.status, res.reason
        if status is Status.INTERRUPTED:
            interrupted.append(reason)
    except KeyboardInterrupt as exc:  # landed outside the skill's own handler
        status, reason = Status.INTERRUPTED, f"{interrupt_reason(exc)} during {step.label}"
        interrupted.append(reason)
    except HardwareError as exc:  # the robot or a driver stopped answering: ERROR, `finally` runs
        status, reason = Status.ERROR, f"{step.where} ({step.skill}): hardware: {exc}"
    except LabarmError as exc:  # a value the skill does not accept: the arm stops, `finally` runs
        status, reason = Status.ERROR, f"{step.where} ({step.skill}): invalid argument: {exc}"
    finally:
        if moving:
            cell.move_object(step.motion[0], None)  # the scene's hand lets go where the object is
        if step.label in watch:
            truth.watch(None)
            rec.contacts[step.label] = (held, list(truth.contact_log[n_contacts:]))
        if step.label in sample:
            truth.record(None)
            rec.samples[step.label] = truth.samples[n_samples:]
            del truth.samples[n_samples:]
            sampled = _truth_event(cell, step.label, rec.samples[step.label])
            if sampled is not None:
                cell.emit(sampled)
        rec.commands[step.label] = (n_cmd, len(cell.robot.t))
        rec.spans[step.label] = (t_start, cell.time_s)
        if truth is not None:
            rec.T_base_tcp_end[step.label] = truth.T_base_tcp()
    if res is not None:
        ctx.note(step, res)
    r = StepResult(status, reason, step.label, step.skill, section, i, res, t_start, cell.time_s - t_start, time.perf_counter() - w_start)
    cell.emit(StepEnded(cell.time_s, step.label, step.skill, section, i, status, reason, r.figures, r.duration_s, r.wall_s))
    return r


def _verdict(done, fin, checks, interrupted, task) -> tuple[Status, str]:
    for r in done + fin:
        if not r.ok:
            where = "finally " if r.section == "finally" else ""
            return r.status, f"{where}{r.label}: {r.reason}"
    if interrupted:
        return Status.INTERRUPTED, f"interrupted ({interrupted[0]})"
    bad = [c for c in checks if not c.ok]
    if bad:
        return Status.FAILED, "verification: " + "; ".join(f"{c.label}: {c.reason}" for c in bad)
    n_ok = len(done) + len(fin)
    return Status.SUCCEEDED, f"{n_ok} steps succeeded" + (f", {len(checks)} checks passed" if checks else "")

