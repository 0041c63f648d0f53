"""labarm.control.watchdog: states and the timeout counted from the pose's capture time."""

from __future__ import annotations

import math

import pytest

from labarm.control import (
    HOLDING,
    SEARCHING,
    TRACKING,
    Watchdog,
    WatchdogConfig,
)
from labarm.errors import InputError


def test_watchdog_states():
    wd = Watchdog(WatchdogConfig(timeout_s=0.3, reacquire_frames=2, ramp_s=0.2))
    assert wd.tick(0.0) == 0.0 and wd.state == SEARCHING
    wd.on_pose(0.0, True)
    assert wd.tick(0.01) == 0.0 and wd.state == SEARCHING  # one frame is not enough
    wd.on_pose(0.07, True)
    assert wd.tick(0.07) == 0.0 and wd.state == TRACKING
    assert wd.tick(0.17) == pytest.approx(0.5)  # smoothstep midway through the ramp
    assert wd.tick(0.27) == 1.0
    wd.on_pose(0.30, False)
    assert wd.tick(0.37) == 1.0 and wd.state == TRACKING  # 0.30 s since the last pose: not yet
    assert wd.tick(0.38) == 0.0 and wd.state == HOLDING
    wd.on_pose(0.80, True)
    wd.on_pose(0.87, True)
    assert wd.tick(0.87) == 0.0 and wd.state == TRACKING
    assert [s for _, s, _ in wd.transitions] == [TRACKING, HOLDING, TRACKING]
    with pytest.raises(InputError, match="timeout_s"):
        WatchdogConfig(timeout_s=0)


@pytest.mark.parametrize("latency_s, rides_out", [(0.0, 3), (0.075, 2), (0.15, 1)])
def test_watchdog_rides_out_floor_of_timeout_minus_latency_lost_frames(latency_s, rides_out):
    """docs/control.md: at 15 frames/s the 0.3 s timeout, counted from the capture time, rides out
    ⌊(0.3 s − L)·15⌋ − 1 lost frames in a row — the pose's true age decides, latency included."""
    fps, dt = 15.0, 0.01

    def holds_after(lost: int) -> bool:
        wd = Watchdog(WatchdogConfig(timeout_s=0.3, reacquire_frames=2, ramp_s=0.0))
        captures = [k / fps for k in range(40)]
        dropped = set(range(20, 20 + lost))
        arrivals = sorted((tc + latency_s, tc) for k, tc in enumerate(captures) if k not in dropped)
        held = False
        for i in range(int(captures[-1] / dt)):
            t = i * dt
            while arrivals and arrivals[0][0] <= t + 1e-9:
                wd.on_pose(arrivals.pop(0)[1], True)
            wd.tick(t)
            held |= t > 1.0 and wd.state == HOLDING
        return held

    assert rides_out == math.floor((0.3 - latency_s) * fps + 1e-9) - 1
    assert not holds_after(rides_out)
    assert holds_after(rides_out + 1)
