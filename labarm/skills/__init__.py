"""Skills: plain functions of a :class:`labarm.cell.Cell` returning typed results.

Each skill returns a frozen result derived from :class:`labarm.outcome.Outcome` (``status``,
``reason``, ``ok`` and its figures), emits typed events (:mod:`labarm.events`) through the
cell's recorder, never raises for expected failures (caller mistakes raise
:class:`labarm.errors.InputError` naming the argument), and touches hardware only through
the cell's Protocols::

    from labarm.cell import SimCell
    from labarm import skills

    cell = SimCell.from_scenario(quick=True)
    seen = skills.locate(cell, "book")
    skills.approach(cell, "book", seen)
    skills.track(cell, "book", until_settled=True)
    skills.grasp(cell, "book")
    skills.lift(cell, 0.08)
    skills.place(cell, "drop_zone")
    skills.verify_place(cell, "book", "drop_zone")   # re-located by the wrist camera
    skills.home(cell)
"""

from labarm.skills.fixture import locate_fixture
from labarm.skills.grasp import grasp, hold, lift
from labarm.skills.locate import locate
from labarm.skills.motion import approach, home, move_to
from labarm.skills.place import place
from labarm.skills.results import (
    FixtureResult,
    GraspResult,
    HoldResult,
    LiftResult,
    LocateResult,
    MoveResult,
    PlaceResult,
    TrackResult,
    VerifyPlaceResult,
)
from labarm.skills.track import track
from labarm.skills.verify_place import verify_place

__all__ = [
    "locate",
    "locate_fixture",
    "move_to",
    "approach",
    "track",
    "grasp",
    "lift",
    "place",
    "verify_place",
    "home",
    "hold",
    "LocateResult",
    "FixtureResult",
    "MoveResult",
    "TrackResult",
    "GraspResult",
    "LiftResult",
    "PlaceResult",
    "VerifyPlaceResult",
    "HoldResult",
]
