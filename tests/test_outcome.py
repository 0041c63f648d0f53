"""labarm.outcome: one status convention for every result."""

import dataclasses

import pytest

from labarm.errors import InputError
from labarm.outcome import Outcome, Status
from labarm.skills import GraspResult, LiftResult, LocateResult, MoveResult, PlaceResult, TrackResult


def test_ok_only_when_succeeded():
    assert Outcome(Status.SUCCEEDED).ok
    for s in Status:
        assert Outcome(s, "why").ok is (s is Status.SUCCEEDED)


def test_status_values_and_loop_mapping():
    assert [s.value for s in Status] == ["succeeded", "failed", "refused", "interrupted", "error"]
    assert Status.from_loop("completed") is Status.SUCCEEDED
    assert Status.from_loop("interrupted") is Status.INTERRUPTED
    assert Status.from_loop("robot_error") is Status.ERROR


def test_outcome_is_frozen_and_checked():
    o = Outcome(Status.FAILED, "not found")
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.status = Status.SUCCEEDED
    with pytest.raises(InputError, match="status: expected a labarm.outcome.Status"):
        Outcome("succeeded")
    with pytest.raises(InputError, match="reason: expected a str"):
        Outcome(Status.FAILED, 3)


@pytest.mark.parametrize("cls", [LocateResult, MoveResult, TrackResult, GraspResult, LiftResult, PlaceResult])
def test_every_skill_result_is_an_outcome_buildable_from_status_and_reason(cls):
    r = cls(Status.REFUSED, "stale pose")
    assert isinstance(r, Outcome) and not r.ok and r.reason == "stale pose"
    assert cls(Status.SUCCEEDED).ok
