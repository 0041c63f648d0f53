"""Shared set-up of the vision tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def template():
    """The pose tests' planar template: the "chelsea" photo at 360 × 240 px (INTER_AREA)."""
    import cv2

    from labarm.vision.synthetic import photo

    return cv2.resize(photo("chelsea"), (360, 240), interpolation=cv2.INTER_AREA)


def labware_views(kind: str, distances_m: tuple[float, float], seed: int) -> list:
    """Twelve LabSim renders of ``kind`` (labarm.bench.labware.render_views: 3 × 4 views,
    a third of the resolution) with ground truth; skips without MuJoCo or a GL context."""
    pytest.importorskip("mujoco")
    from labarm.bench.labware import render_views

    try:
        return list(render_views(kind, 3, 4, 1 / 3, distances_m, np.random.default_rng(seed)))
    except Exception as exc:  # no GL context on this machine
        pytest.skip(f"MuJoCo rendering unavailable: {exc}")
