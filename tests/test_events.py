"""labarm.events: typed frozen events, serialised in one place (to_record)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from labarm import events as ev
from labarm.errors import InputError
from labarm.outcome import Status


def test_every_event_has_a_kind_and_time_and_is_frozen():
    assert set(ev.EVENT_KINDS) == {"skill_started", "skill_ended", "located", "commanded", "gripper_commanded", "world_updated"}
    e = ev.GripperCommanded(1.5, 0.05)
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.width_m = 0.0
    assert ev.to_record(e) == {"kind": "gripper_commanded", "t": 1.5, "width_m": 0.05}


def test_to_record_is_json_with_arrays_as_lists_enums_as_values_nan_as_none():
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    rec = ev.to_record(ev.SkillEnded(2.0, "locate", Status.FAILED, "not found", {"T": T, "age_s": math.inf, "n": np.int64(3), "ok": np.bool_(False)}))
    text = json.dumps(rec, allow_nan=False)  # strict JSON
    back = json.loads(text)
    assert back["kind"] == "skill_ended" and back["status"] == "failed"
    assert back["figures"]["T"][0][3] == pytest.approx(0.1) and back["figures"]["age_s"] is None
    assert back["figures"]["n"] == 3 and back["figures"]["ok"] is False
    loc = ev.to_record(ev.Located(0.5, "book", "scene", T, 0.9, 0.08))
    assert np.allclose(np.array(loc["T_base_obj"]), T) and loc["camera"] == "scene"
    cmd = ev.to_record(ev.Commanded(0.01, np.arange(7.0), np.zeros(7), "move_to"))
    assert cmd["q_cmd"] == list(np.arange(7.0)) and cmd["skill"] == "move_to"


def test_to_record_refuses_a_dict():
    with pytest.raises(InputError) as e:
        ev.to_record({"kind": "x"})
    assert str(e.value) == "event: expected a labarm.events.Event, got dict"


def test_to_jsonable_booleans_dataclasses_and_the_rest():
    assert ev.to_jsonable(True) is True and ev.to_jsonable(np.bool_(True)) is True and ev.to_jsonable(np.bool_(False)) is False

    @dataclasses.dataclass(frozen=True)
    class Inner:
        x: float
        tags: tuple

    @dataclasses.dataclass(frozen=True)
    class Outer:
        name: str
        inner: Inner
        arr: np.ndarray

    got = ev.to_jsonable(Outer("a", Inner(float("nan"), (1, np.int64(2))), np.array([1.5, 2.5])))
    assert got == {"name": "a", "inner": {"x": None, "tags": [1, 2]}, "arr": [1.5, 2.5]}
    assert ev.to_jsonable(Outer) == repr(Outer)  # a dataclass type is not an instance: its repr

    class Thing:
        def __repr__(self):
            return "<thing>"

    assert ev.to_jsonable(Thing()) == "<thing>" and ev.to_jsonable({1: Thing()}) == {"1": "<thing>"}


def test_events_pass_through_the_run_log(tmp_path):
    from labarm.tasks.log import RunLog, read_log

    log = RunLog(tmp_path / "log.jsonl", keep=())
    log(ev.to_record(ev.WorldUpdated(3.0, "book", False, np.eye(4))))
    log.close()
    (rec,) = read_log(tmp_path / "log.jsonl")
    assert rec["kind"] == "world_updated" and rec["obj"] == "book" and rec["held"] is False
