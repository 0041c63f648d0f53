"""Shared test configuration: a bounded hypothesis profile and common fixtures."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

os.environ.setdefault("MUJOCO_GL", "egl")

settings.register_profile(
    "labarm", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.load_profile("labarm")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def iiwa():
    from labarm.robots import iiwa14

    return iiwa14()


@pytest.fixture(scope="session")
def iiwa_hand_e():
    from labarm.robots import iiwa14

    return iiwa14("hand_e")
