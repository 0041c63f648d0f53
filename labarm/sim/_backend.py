"""Pick MuJoCo's OpenGL backend before ``mujoco`` is imported, then import it.

``MUJOCO_GL`` set by the user wins. Otherwise: with a display (``DISPLAY`` or
``WAYLAND_DISPLAY``) MuJoCo's default (GLFW) is used; without one, EGL (GPU or Mesa's
software EGL) if ``libEGL`` is found, else OSMesa if ``libOSMesa`` is found. Without any of
them physics still works, only :meth:`LabSim.render` fails (install Mesa's EGL, e.g.
``apt install libegl1 libgl1-mesa-dri``, or OSMesa ``libosmesa6``).
"""

from __future__ import annotations

import ctypes.util
import os


def choose_gl_backend(environ=os.environ) -> str | None:
    """The backend to use ("egl", "osmesa", or None for MuJoCo's default), without setting it."""
    if environ.get("MUJOCO_GL"):
        return environ["MUJOCO_GL"]
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return None
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return None


_gl = choose_gl_backend()
if _gl and not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = _gl
    if _gl in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", _gl)
GL_BACKEND: str = os.environ.get("MUJOCO_GL", "default")

import mujoco  # noqa: E402  (must come after MUJOCO_GL is set)

__all__ = ["mujoco", "GL_BACKEND", "choose_gl_backend"]
