"""The README's API tour runs as written."""

from __future__ import annotations

import runpy
from pathlib import Path


def test_tour_runs(capsys):
    runpy.run_path(str(Path(__file__).parents[1] / "examples" / "tour.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "IK: success=True" in out
    assert "unreachable: success=False" in out
    assert "RRT*: EXACT" in out
    assert "vision: found=True" in out
