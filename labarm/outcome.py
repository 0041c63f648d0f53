"""One outcome convention for every result: a :class:`Status`, a reason in words, and ``ok``.

Expected failures are results, never exceptions (ARCHITECTURE.md): a skill that cannot find
its object returns ``FAILED`` with the reason; a safety rule that refuses to act returns
``REFUSED``; Ctrl-C is ``INTERRUPTED``; a robot or hardware fault is ``ERROR``. Only caller
mistakes raise (:mod:`labarm.errors`). Every skill result derives from :class:`Outcome`::

    r = skills.grasp(cell, "book")
    if not r.ok:
        print(r.status.name, r.reason)
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from labarm.errors import InputError

__all__ = ["Status", "Outcome"]


class Status(enum.Enum):
    """What happened. ``value`` is the lower-case name (as written in logs)."""

    SUCCEEDED = "succeeded"  # did what was asked
    FAILED = "failed"  # an expected failure: not found, unreachable, planner timeout
    REFUSED = "refused"  # a safety rule refused to act: stale/unconfirmed pose, singularity, limits
    INTERRUPTED = "interrupted"  # stopped from outside (Ctrl-C, a stop request)
    ERROR = "error"  # the robot or other hardware reported an error

    @classmethod
    def from_loop(cls, status: str) -> Status:
        """The status of a control loop's string status ("completed", "interrupted",
        "robot_error", anything else → ERROR)."""
        return {"completed": cls.SUCCEEDED, "interrupted": cls.INTERRUPTED}.get(status, cls.ERROR)


@dataclass(frozen=True)
class Outcome:
    """Base of every result: ``status``, ``reason`` (one sentence), ``ok``.

    Subclasses add their figures as fields with defaults, so a failed result can be built
    from ``status`` and ``reason`` alone."""

    status: Status
    reason: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.status, Status):
            raise InputError(f"{type(self).__name__}.status: expected a labarm.outcome.Status, got {self.status!r}")
        if not isinstance(self.reason, str):
            raise InputError(f"{type(self).__name__}.reason: expected a str, got {type(self.reason).__name__}")

    @property
    def ok(self) -> bool:
        """True exactly when ``status`` is SUCCEEDED."""
        return self.status is Status.SUCCEEDED
