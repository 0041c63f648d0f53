"""labarm.sim._backend: the OpenGL backend choice from the environment."""

from __future__ import annotations

import pytest

mujoco = pytest.importorskip("mujoco")

from labarm.sim import choose_gl_backend  # noqa: E402


def test_backend_choice():
    assert choose_gl_backend({"MUJOCO_GL": "osmesa"}) == "osmesa"
    assert choose_gl_backend({"DISPLAY": ":0"}) is None
    assert choose_gl_backend({}) in ("egl", "osmesa", None)
