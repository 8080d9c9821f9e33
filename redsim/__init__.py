"""redsim: a MuJoCo benchmark for active grasping in clutter.

Reproduces and extends *Transferable Active Grasping and Real Embodied Dataset*
(Chen et al., ICRA 2020). See docs/architecture.md for the architecture.
"""

from redsim._gl import select_backend as _select_backend

# Headless rendering: must run before anything imports mujoco.
GL_BACKEND = _select_backend()

from redsim.errors import RedsimError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["GL_BACKEND", "RedsimError", "__version__"]
