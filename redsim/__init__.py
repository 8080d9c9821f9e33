"""redsim: a MuJoCo benchmark for active grasping in clutter.

Reproduces and extends *Transferable Active Grasping and Real Embodied Dataset*
(Chen et al., ICRA 2020). See DESIGN in the repository for the architecture.
"""

from redsim.errors import RedsimError

__version__ = "0.1.0"
__all__ = ["RedsimError", "__version__"]
