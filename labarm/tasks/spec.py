"""Task files: a named list of steps over skills, ``finally`` steps and ``verify`` checks.

A task file is TOML or YAML (see docs/tasks.md)::

    name = "place_book"
    description = "pick the book, put it on drop_zone, go home"
    scenario = "default"        # optional: a shipped scenario name or a path (relative to this file)
    seed = 0                    # optional: the planner's random seed

    [[steps]]
    skill = "locate"
    object = "book"
    camera = "scene"

    [[finally]]                 # run even when a step failed (not after an interrupt)
    skill = "home"

    [[verify]]                  # ground truth of a simulated cell
    check = "placed"
    object = "book"
    station = "drop_zone"
    within_mm = 5.0
    within_deg = 3.0

A step's keys are its skill's keyword arguments, read from the skill's signature
(:mod:`labarm.skills`): ``object`` is the skill's ``obj``; an argument in radians
(``consistency_rad``) is written in degrees with ``_deg`` (``consistency_deg``); everything
else in SI units with the unit in the name. ``name`` labels a step (default: the skill's name,
numbered when repeated: ``move_to_2``). Targets: ``move_to`` takes ``pose`` (a named pose),
``q_deg`` / ``q`` (joint values) or ``tcp_xyz`` [m] + ``tcp_rpy_deg`` (a tool pose in the base
frame); ``place`` takes ``station`` or ``xyz`` [m] + ``rpy_deg`` (the object's pose in the
base frame). Arguments that flow between steps (the pose a grasp acts on, the planner's
random generator) are not written: the runner passes them (:class:`~labarm.tasks.TaskContext`).
``motion`` (a table: ``object``, ``type = "linear"`` or ``"circular"`` and the keys of a
scenario file's motion) is a stage direction for a simulated cell: the scene's hand moves
that object while the step runs and lets go when it ends. ``hold`` (``duration_s``) keeps the
arm still. The ``verify`` kinds and their keys are :data:`CHECKS` (:mod:`labarm.tasks.verify`).

Every mistake raises :class:`labarm.errors.TaskError` naming the field (``steps[2].station``,
0-based like a list index) and what is allowed. Names of objects, stations, cameras and poses
are checked against a scenario or a cell by :func:`check_names`.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labarm import lie, skills
from labarm._validate import read_text
from labarm.errors import TaskError
from labarm.scenario import Circular, Linear

__all__ = ["Step", "Check", "Task", "SKILLS", "CHECKS", "load_task", "task_from_dict", "find_task", "shipped_tasks", "check_names", "LIBRARY"]

LIBRARY = Path(__file__).with_name("library")
_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
_SUFFIXES = (".toml", ".yaml", ".yml")


# skill → (function whose signature gives the file keys, file-only target keys)
SKILLS: dict[str, tuple[Callable, tuple[str, ...]]] = {
    "locate": (skills.locate, ()),
    "locate_fixture": (skills.locate_fixture, ()),
    "move_to": (skills.move_to, ("pose", "q_deg", "q", "tcp_xyz", "tcp_rpy_deg")),
    "approach": (skills.approach, ()),
    "track": (skills.track, ()),
    "grasp": (skills.grasp, ()),
    "lift": (skills.lift, ()),
    "place": (skills.place, ("station", "xyz", "rpy_deg")),
    "verify_place": (skills.verify_place, ()),
    "home": (skills.home, ()),
    "hold": (skills.hold, ()),
}
# arguments the runner provides (or that are not data): never written in a file
_NOT_IN_FILES = {"cell", "pose", "rng", "servo", "watchdog", "target", "obj"}

# check → {key: (type, default)}; a default of ... means required
CHECKS: dict[str, dict[str, tuple[str, Any]]] = {
    "placed": {"object": ("str", ...), "station": ("str", ...), "within_mm": ("float", None), "within_deg": ("float", None)},
    "released": {"object": ("str", ...)},
    "no_contact": {"during": ("labels", ...), "ignore": ("names", ())},
    "command_limits": {},
    "at_goal": {"step": ("label", ...), "within_mm": ("float", 0.1), "within_deg": ("float", 0.05)},
    "tracked": {"step": ("label", ...), "object": ("str", ...), "within_mm": ("float", 5.0), "min_accuracy_pct": ("float", 99.0), "skip_s": ("float", None)},
    "held": {"object": ("str", ...), "lift_step": ("label", ...), "hold_step": ("label", ...), "min_lift_m": ("float", 0.05), "min_hold_s": ("float", 2.0), "max_slip_m": ("float", 0.01)},
    "smooth": {"step": ("label", ...)},
    "wall_time": {"within_s": ("float", ...)},
}


@dataclass(frozen=True, eq=False)
class Step:
    """One step: ``label`` (unique in the task), ``skill``, ``args`` (keyword arguments of the
    skill, converted: radians, tuples, arrays), ``values`` (as written in the file),
    ``where`` (``steps[2]`` or ``finally[0]``) for messages, and ``motion``: (object, a
    :mod:`labarm.scenario` Motion) the scene plays while the step runs (simulated cells)."""

    label: str
    skill: str
    args: Mapping[str, Any]
    values: Mapping[str, Any]
    where: str
    motion: tuple[str, Any] | None = None  # (object, scenario Motion) played during the step (simulated cells)

    @property
    def obj(self) -> str | None:
        return self.args.get("obj")


@dataclass(frozen=True)
class Check:
    """One verification: ``check`` kind (a key of :data:`CHECKS`), ``label``, ``args``."""

    label: str
    check: str
    args: Mapping[str, Any]
    where: str


@dataclass(frozen=True, eq=False)
class Task:
    """A task as data: ``steps`` run in order (the run stops at the first that fails), then
    ``finally_steps`` (always, except after an interrupt), then ``verify`` checks (simulated
    cells: ground truth). ``scenario`` is the resolved scenario file or None (the caller's);
    ``seed`` the planner's seed or None; ``source`` the file it was read from."""

    name: str
    description: str = ""
    steps: tuple[Step, ...] = ()
    finally_steps: tuple[Step, ...] = ()
    verify: tuple[Check, ...] = ()
    scenario: Path | None = None
    seed: int | None = None
    source: Path | None = None

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(s.label for s in self.steps + self.finally_steps)


def _listing(names) -> str:
    return ", ".join(sorted(str(n) for n in names)) or "(none)"


# -- values -------------------------------------------------------------------------------------


def _number(where: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise TaskError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _numbers(where: str, v, n: int | None = None) -> np.ndarray:
    if not isinstance(v, (list, tuple)) or (n is not None and len(v) != n) or not v:
        raise TaskError(f"{where}: expected a list of {n if n is not None else 'one or more'} finite numbers, got {v!r}")
    return np.array([_number(f"{where}[{i}]", x) for i, x in enumerate(v)], float)


def _names(where: str, v) -> tuple[str, ...]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
        raise TaskError(f"{where}: expected a list of names, got {v!r}")
    return tuple(v)


def _convert(where: str, kind: str, v):
    if kind == "float":
        return _number(where, v)
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise TaskError(f"{where}: expected an integer, got {v!r}")
        return int(v)
    if kind == "bool":
        if not isinstance(v, bool):
            raise TaskError(f"{where}: expected true or false, got {v!r}")
        return v
    if kind == "str":
        if not isinstance(v, str):
            raise TaskError(f"{where}: expected a string, got {v!r}")
        return v
    if kind in ("names", "labels"):
        return _names(where, v)
    if kind == "label":
        return _convert(where, "str", v)
    raise AssertionError(kind)  # pragma: no cover - the tables above are fixed


def _kind(p: inspect.Parameter) -> str:
    """The file type of a skill parameter from its annotation ("float | None" → float)."""
    first = str(p.annotation).split("|")[0].strip()
    if first in ("bool", "int", "float", "str"):
        return first
    if isinstance(p.default, bool):
        return "bool"
    return "names" if isinstance(p.default, (tuple, list)) else "float"


def _file_keys(skill: str) -> dict[str, tuple[str, str, bool]]:
    """file key → (parameter name, kind, in degrees) of ``skill``."""
    fn, _ = SKILLS[skill]
    out = {}
    for name, p in inspect.signature(fn).parameters.items():
        if name in _NOT_IN_FILES:
            if name == "obj":
                out["object"] = ("obj", "str", False)
            continue
        if name.endswith("_rad"):
            out[name[:-4] + "_deg"] = (name, "float", True)
        else:
            out[name] = (name, _kind(p), False)
    return out


def _target(where: str, skill: str, raw: Mapping[str, Any]) -> tuple[dict, set[str]]:
    """The ``target`` argument of move_to / place from its file keys."""
    used: set[str] = set()
    if skill == "move_to":
        given = [k for k in ("pose", "q_deg", "q", "tcp_xyz") if k in raw]
        if "tcp_rpy_deg" in raw and "tcp_xyz" not in raw:
            raise TaskError(f"{where}.tcp_rpy_deg: only with tcp_xyz")
        if len(given) != 1:
            raise TaskError(f"{where}: move_to needs exactly one target: pose (a named pose), q_deg, q or tcp_xyz (+ tcp_rpy_deg); got {given or 'none'}")
        k = given[0]
        used = {k} | ({"tcp_rpy_deg"} if k == "tcp_xyz" and "tcp_rpy_deg" in raw else set())
        if k == "pose":
            return {"target": _convert(f"{where}.pose", "str", raw["pose"])}, used
        if k in ("q_deg", "q"):
            q = _numbers(f"{where}.{k}", raw[k])
            return {"target": np.radians(q) if k == "q_deg" else q}, used
        rpy = np.radians(_numbers(f"{where}.tcp_rpy_deg", raw["tcp_rpy_deg"], 3)) if "tcp_rpy_deg" in raw else np.zeros(3)
        return {"target": lie.make_transform(_rpy(rpy), _numbers(f"{where}.tcp_xyz", raw["tcp_xyz"], 3))}, used
    if skill == "place":
        if ("station" in raw) == ("xyz" in raw):
            raise TaskError(f"{where}: place needs exactly one target: station (a station name) or xyz (+ rpy_deg) of the object in the base frame")
        if "rpy_deg" in raw and "xyz" not in raw:
            raise TaskError(f"{where}.rpy_deg: only with xyz")
        if "station" in raw:
            return {"target": _convert(f"{where}.station", "str", raw["station"])}, {"station"}
        rpy = np.radians(_numbers(f"{where}.rpy_deg", raw["rpy_deg"], 3)) if "rpy_deg" in raw else np.zeros(3)
        return {"target": lie.make_transform(_rpy(rpy), _numbers(f"{where}.xyz", raw["xyz"], 3))}, {"xyz", "rpy_deg"} & set(raw)
    return {}, used


def _rpy(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the scenario files' fixed-axis roll-pitch-yaw."""
    return lie.matrix_from_rpy(rpy)


# motion tables: the keys of a scenario file's ``motion`` (labarm.scenario), plus ``object``
_MOTION_KEYS = {"linear": {"velocity_mps": "vec3", "duration_s": "float", "start_s": "float", "back_and_forth": "bool", "ramp_s": "float"},
                "circular": {"radius_m": "float", "period_s": "float", "axis": "vec3", "start_s": "float", "rotate": "bool"}}
_MOTION_REQUIRED = {"linear": ("velocity_mps",), "circular": ("radius_m", "period_s")}


def _motion(where: str, raw) -> tuple[str, Any]:
    """(object, Motion) from a step's ``motion`` table: ``object`` and a scenario motion
    (``type = "linear"``: velocity_mps, duration_s, start_s, back_and_forth, ramp_s; ``"circular"``:
    radius_m, period_s, axis, start_s, rotate), offsets from where the object is when the
    step starts, time from the step's start."""

    if not isinstance(raw, Mapping):
        raise TaskError(f"{where}: expected a table with object, type and the motion's keys, got {raw!r}")
    obj = _convert(f"{where}.object", "str", raw.get("object")) if "object" in raw else None
    if obj is None:
        raise TaskError(f"{where}.object: required (the object the scene moves)")
    kind = raw.get("type")
    if kind not in _MOTION_KEYS:
        raise TaskError(f"{where}.type: {'required' if kind is None else f'unknown motion {kind!r}'}; known: {_listing(_MOTION_KEYS)}")
    kw = {}
    for k, v in raw.items():
        if k in ("object", "type"):
            continue
        if k not in _MOTION_KEYS[kind]:
            raise TaskError(f"{where}.{k}: unknown key of a {kind} motion; known: {_listing(set(_MOTION_KEYS[kind]) | {'object', 'type'})}")
        t = _MOTION_KEYS[kind][k]
        kw[k] = tuple(_numbers(f"{where}.{k}", v, 3)) if t == "vec3" else _convert(f"{where}.{k}", t, v)
        zero_ok = k in ("start_s", "ramp_s")
        if t == "float" and (kw[k] < 0 or (not zero_ok and kw[k] == 0)):
            raise TaskError(f"{where}.{k}: must be {'>= 0' if zero_ok else '> 0'}, got {v!r}")
    for k in _MOTION_REQUIRED[kind]:
        if k not in kw:
            raise TaskError(f"{where}.{k}: required by a {kind} motion")
    if kw.get("ramp_s", 0.0) > 0 and not 2.0 * kw["ramp_s"] <= kw.get("duration_s", math.inf):
        raise TaskError(f"{where}.ramp_s: ramps of {kw['ramp_s']:g} s at both ends of a leg need duration_s >= {2 * kw['ramp_s']:g} s, got {kw.get('duration_s')!r}")
    return obj, (Linear(**kw) if kind == "linear" else Circular(**kw))


def _step(where: str, raw, seen: dict[str, int]) -> Step:
    if not isinstance(raw, Mapping):
        raise TaskError(f"{where}: expected a table with 'skill' and its arguments, got {type(raw).__name__}")
    if "skill" not in raw:
        raise TaskError(f"{where}.skill: required; known: {_listing(SKILLS)}")
    skill = raw["skill"]
    if not isinstance(skill, str) or skill not in SKILLS:
        raise TaskError(f"{where}.skill: unknown skill {skill!r}; known: {_listing(SKILLS)}")
    keys = _file_keys(skill)
    args, used = _target(where, skill, raw)
    motion = _motion(f"{where}.motion", raw["motion"]) if "motion" in raw else None
    for k, v in raw.items():
        if k in ("skill", "name", "motion") or k in used:
            continue
        if k not in keys:
            allowed = set(keys) | set(SKILLS[skill][1]) | {"name", "motion"}
            raise TaskError(f"{where}.{k}: unknown argument of skill {skill!r}; known: {_listing(allowed)}")
        pname, kind, deg = keys[k]
        val = _convert(f"{where}.{k}", kind, v)
        args[pname] = math.radians(val) if deg else val
    fn = SKILLS[skill][0]
    missing = [n for n, p in inspect.signature(fn).parameters.items() if n not in _NOT_IN_FILES - {"obj"} and p.default is inspect.Parameter.empty and n not in args and n != "cell"]
    if missing:
        shown = ["object" if n == "obj" else n for n in missing]
        raise TaskError(f"{where}.{shown[0]}: required by skill {skill!r}")
    label = raw.get("name")
    if label is None:
        seen[skill] = seen.get(skill, 0) + 1
        label = skill if seen[skill] == 1 else f"{skill}_{seen[skill]}"
    elif not isinstance(label, str) or not label:
        raise TaskError(f"{where}.name: expected a non-empty string, got {label!r}")
    return Step(label, skill, args, dict(raw), where, motion)


def _check(where: str, raw, labels: Sequence[str], seen: dict[str, int]) -> Check:
    if not isinstance(raw, Mapping):
        raise TaskError(f"{where}: expected a table with 'check' and its arguments, got {type(raw).__name__}")
    kind = raw.get("check")
    if kind not in CHECKS:
        raise TaskError(f"{where}.check: {'required' if kind is None else f'unknown check {kind!r}'}; known: {_listing(CHECKS)}")
    spec = CHECKS[kind]
    args = {}
    for k, v in raw.items():
        if k in ("check", "name"):
            continue
        if k not in spec:
            raise TaskError(f"{where}.{k}: unknown argument of check {kind!r}; known: {_listing(set(spec) | {'name'})}")
        args[k] = _convert(f"{where}.{k}", spec[k][0], v)
        if spec[k][0] == "labels":
            for i, lab in enumerate(args[k]):
                if lab not in labels:
                    raise TaskError(f"{where}.{k}[{i}]: unknown step {lab!r}; known: {_listing(labels)}")
        if spec[k][0] == "label" and args[k] not in labels:
            raise TaskError(f"{where}.{k}: unknown step {args[k]!r}; known: {_listing(labels)}")
        if spec[k][0] == "float" and args[k] <= 0:
            raise TaskError(f"{where}.{k}: must be > 0, got {v!r}")
    for k, (_, default) in spec.items():
        if k not in args:
            if default is ...:
                raise TaskError(f"{where}.{k}: required by check {kind!r}")
            args[k] = default
    label = raw.get("name")
    if label is None:
        seen[kind] = seen.get(kind, 0) + 1
        label = kind if seen[kind] == 1 else f"{kind}_{seen[kind]}"
    return Check(str(label), kind, args, where)


def _scenario_path(v, base_dir: Path | None) -> Path:
    if not isinstance(v, str) or not v:
        raise TaskError(f"scenario: expected a shipped scenario name or a file path, got {v!r}")
    for suf in _SUFFIXES:
        if (_SCENARIOS / f"{v}{suf}").is_file():
            return _SCENARIOS / f"{v}{suf}"
    p = Path(v)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    if not p.is_file():
        shipped = sorted(x.stem for x in _SCENARIOS.iterdir() if x.suffix in _SUFFIXES)
        raise TaskError(f"scenario: no shipped scenario or file {v!r} (paths are relative to the task file); shipped: {_listing(shipped)}")
    return p


_TOP = ("name", "description", "scenario", "seed", "steps", "finally", "verify")


def task_from_dict(data: Mapping[str, Any], *, base_dir: Path | None = None, source: Path | None = None) -> Task:
    """A :class:`Task` from parsed file contents (raises :class:`TaskError` naming the field)."""
    if not isinstance(data, Mapping):
        raise TaskError(f"task: expected a table/mapping at the top, got {type(data).__name__}")
    for k in data:
        if k not in _TOP:
            raise TaskError(f"{k}: unknown key; allowed at the top: {_listing(_TOP)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise TaskError(f"name: required (a non-empty string), got {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise TaskError(f"description: expected a string, got {desc!r}")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise TaskError(f"seed: expected an integer >= 0, got {seed!r}")
    scenario = _scenario_path(data["scenario"], base_dir) if "scenario" in data else None
    seen: dict[str, int] = {}
    lists = {}
    for key in ("steps", "finally", "verify"):
        v = data.get(key, [])
        if not isinstance(v, list):
            raise TaskError(f"{key}: expected a list of tables ([[{key}]]), got {type(v).__name__}")
        lists[key] = v
    if not lists["steps"]:
        raise TaskError("steps: required (a list of [[steps]] tables with 'skill' and its arguments)")
    steps = tuple(_step(f"steps[{i}]", s, seen) for i, s in enumerate(lists["steps"]))
    fin = tuple(_step(f"finally[{i}]", s, seen) for i, s in enumerate(lists["finally"]))
    labels = [s.label for s in steps + fin]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        where = next(s.where for s in steps + fin if s.label == dup[0] and "name" in s.values)
        raise TaskError(f"{where}.name: duplicate step name {dup[0]!r}; every step's name must be unique")
    cseen: dict[str, int] = {}
    checks = tuple(_check(f"verify[{i}]", c, labels, cseen) for i, c in enumerate(lists["verify"]))
    return Task(name, desc, steps, fin, checks, scenario, seed, source)


def load_task(path: str | Path) -> Task:
    """Read a task from a ``.toml``, ``.yaml`` or ``.yml`` file (:class:`TaskError` naming
    the file and the field when it is malformed)."""
    p = Path(path)
    if not p.is_file():
        raise TaskError(f"task: no such file {str(p)!r}")
    suffix = p.suffix.lower()
    text = read_text(p, "task", TaskError)
    if suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise TaskError(f"task {p.name}: TOML syntax error: {exc}") from None
    elif suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise TaskError(f"task {p.name}: YAML syntax error: {exc}") from None
    else:
        raise TaskError(f"task: {p.name!r} has suffix {suffix!r}; expected .toml, .yaml or .yml")
    try:
        return task_from_dict(data if data is not None else {}, base_dir=p.parent, source=p.resolve())
    except TaskError as exc:
        raise TaskError(f"task {p.name}: {exc}") from None


def shipped_tasks() -> dict[str, Path]:
    """Name → file of the tasks shipped in ``labarm/tasks/library``."""
    return {p.stem: p for p in sorted(LIBRARY.iterdir()) if p.suffix in _SUFFIXES}


def find_task(name_or_path: str | Path) -> Task:
    """A shipped task by name (``place_book``) or a task file by path."""
    p = Path(name_or_path)
    if p.is_file():
        return load_task(p)
    shipped = shipped_tasks()
    if str(name_or_path) in shipped:
        return load_task(shipped[str(name_or_path)])
    raise TaskError(f"task: {str(name_or_path)!r} is neither a file nor a shipped task; shipped: {_listing(shipped)}")


def check_names(task: Task, *, objects, stations, cameras, poses) -> None:
    """Raise :class:`TaskError` for the first object, station, camera or pose name the task
    uses that is not among the given ones (``steps[2].station: unknown station 'x'; known: drop_zone``)."""
    table = {"obj": ("object", "object", objects), "camera": ("camera", "camera", cameras), "station": ("station", "station", stations)}
    for s in task.steps + task.finally_steps:
        for arg, (key, what, names) in table.items():
            v = s.args.get(arg)
            if v is not None and v not in names:
                raise TaskError(f"{s.where}.{key}: unknown {what} {v!r}; known: {_listing(names)}")
        t = s.args.get("target")
        if isinstance(t, str):
            key, what, names = ("station", "station", stations) if s.skill == "place" else ("pose", "pose", poses)
            if t not in names:
                raise TaskError(f"{s.where}.{key}: unknown {what} {t!r}; known: {_listing(names)}")
        if s.motion is not None and s.motion[0] not in objects:
            raise TaskError(f"{s.where}.motion.object: unknown object {s.motion[0]!r}; known: {_listing(objects)}")
        for i, o in enumerate(s.args.get("exclude", ())):
            if o not in objects:
                raise TaskError(f"{s.where}.exclude[{i}]: unknown object {o!r}; known: {_listing(objects)}")
    for c in task.verify:
        if "object" in c.args and c.args["object"] not in objects:
            raise TaskError(f"{c.where}.object: unknown object {c.args['object']!r}; known: {_listing(objects)}")
        if "station" in c.args and c.args["station"] not in stations:
            raise TaskError(f"{c.where}.station: unknown station {c.args['station']!r}; known: {_listing(stations)}")
        for i, o in enumerate(c.args.get("ignore", ())):
            if o not in objects:
                raise TaskError(f"{c.where}.ignore[{i}]: unknown object {o!r}; known: {_listing(objects)}")
