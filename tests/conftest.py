"""Shared test configuration: a bounded hypothesis profile and common fixtures."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

os.environ.setdefault("MUJOCO_GL", "egl")

# the template-feature cache of labarm.vision lives in a folder of this run, not in the user's
# ~/.cache (a test run writes nothing outside its temporary folder); workers of one run share it
if "LABARM_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="labarm-test-cache-")
    os.environ["LABARM_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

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
