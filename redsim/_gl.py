"""Choose MuJoCo's headless OpenGL backend before ``mujoco`` is imported.

EGL (Mesa's llvmpipe on a CPU-only machine) is the default; OSMesa is the fallback
when EGL's libraries are absent. ``MUJOCO_GL`` set by the user always wins.
:mod:`redsim.render` raises a :class:`~redsim.errors.RenderError` naming the
packages to install when neither works.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

EGL_PACKAGES = ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libgles2")
OSMESA_PACKAGES = ("libosmesa6",)


def _has_library(name: str) -> bool:
    return ctypes.util.find_library(name) is not None


def select_backend() -> str:
    """Set ``MUJOCO_GL`` (egl, else osmesa) unless already set; return the choice."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen
    if "mujoco" in sys.modules:
        # Too late to steer mujoco's choice; report what it will use.
        return "glfw"
    if sys.platform.startswith("linux") and not _has_library("EGL") and _has_library("OSMesa"):
        chosen = "osmesa"
    else:
        chosen = "egl" if sys.platform.startswith("linux") else "glfw"
    os.environ["MUJOCO_GL"] = chosen
    if chosen in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen


def missing_packages_hint() -> str:
    """What to install for headless rendering, as one sentence."""
    return (
        "headless rendering needs EGL (Debian/Ubuntu: apt-get install "
        + " ".join(EGL_PACKAGES)
        + ") or OSMesa (apt-get install "
        + " ".join(OSMESA_PACKAGES)
        + ", then MUJOCO_GL=osmesa)"
    )
