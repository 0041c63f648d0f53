"""Watchdog over the pose stream: hold when estimates go stale, re-acquire smoothly.

States:
    searching — no pose accepted yet (servo weight 0, arm at rest);
    tracking  — fresh poses arrive; the servo weight ramps 0 → 1 with a smoothstep over
                ``ramp_s`` after each (re-)acquisition, so the twist never jumps;
    holding   — no accepted pose for ``timeout_s`` (occlusion, dropped frames, detector
                failures): weight 0, the servo decelerates within its acceleration limits
                and holds; ``reacquire_frames`` consecutive accepted poses bring it back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labarm.errors import InputError

__all__ = ["WatchdogConfig", "Watchdog", "SEARCHING", "TRACKING", "HOLDING"]

SEARCHING = "searching"
TRACKING = "tracking"
HOLDING = "holding"


@dataclass(frozen=True)
class WatchdogConfig:
    """timeout_s: age of the last accepted pose beyond which the arm holds [s];
    reacquire_frames: consecutive accepted poses needed to resume; ramp_s: blend-in time [s]."""

    timeout_s: float = 0.3
    reacquire_frames: int = 2
    ramp_s: float = 0.6

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise InputError(f"WatchdogConfig.timeout_s: expected > 0, got {self.timeout_s}")
        if not (isinstance(self.reacquire_frames, int) and self.reacquire_frames >= 1):
            raise InputError(f"WatchdogConfig.reacquire_frames: expected an int >= 1, got {self.reacquire_frames}")
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0):
            raise InputError(f"WatchdogConfig.ramp_s: expected >= 0, got {self.ramp_s}")


def smoothstep(x: float) -> float:
    """C¹ ramp 3x² − 2x³ on [0, 1], clamped outside."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class Watchdog:
    """Decides, every control period, whether the servo tracks (and with what weight) or holds."""

    def __init__(self, config: WatchdogConfig | None = None) -> None:
        self.config = config or WatchdogConfig()
        self.state = SEARCHING
        self.last_fresh_t: float | None = None
        self._consecutive = 0
        self._ramp_start: float | None = None
        self.transitions: list[tuple[float, str, str]] = []  # (t_s, new state, reason)

    def on_pose(self, t_s: float, accepted: bool) -> None:
        """Report one frame's outcome: an accepted pose (fresh) or not (lost, gated, dropped)."""
        if accepted:
            self.last_fresh_t = float(t_s)
            self._consecutive += 1
        else:
            self._consecutive = 0

    def _go(self, t_s: float, state: str, reason: str) -> None:
        if state != self.state:
            self.state = state
            self.transitions.append((float(t_s), state, reason))

    def tick(self, t_s: float) -> float:
        """Update the state at time ``t_s``; return the servo weight in [0, 1]."""
        c = self.config
        stale = self.last_fresh_t is None or t_s - self.last_fresh_t > c.timeout_s
        if self.state == TRACKING:
            if stale:
                self._consecutive = 0
                self._go(t_s, HOLDING, f"no fresh pose for {c.timeout_s:.2f} s")
                return 0.0
            return 1.0 if c.ramp_s == 0 else smoothstep((t_s - self._ramp_start) / c.ramp_s)
        if not stale and self._consecutive >= c.reacquire_frames:
            self._ramp_start = float(t_s)
            self._go(t_s, TRACKING, "acquired" if self.state == SEARCHING else "re-acquired")
            return 0.0
        return 0.0
