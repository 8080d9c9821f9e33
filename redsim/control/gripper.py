"""The parallel gripper: open to a width, close with a force limit, read the width.

The ``gripper`` actuator (``assets/gripper_2f85/gripper.xml``) is a position servo on the
tendon ``opening`` (left + right finger slide, 0 closed .. 0.085 m open) with
stiffness ``kp`` and a +-100 N force range. Commanding a width below the current
one squeezes with ``kp * (width - ctrl)``, capped at 100 N. :class:`Gripper`
closes with a chosen force limit by moving that set point along with the
fingers: each step ``ctrl = max(0, width - force / kp)``, so the squeeze is
``min(force, kp * width)`` whatever the object's width, like the 2F-85's force
setting.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from redsim.assets import robot
from redsim.errors import InvalidValueError


@dataclasses.dataclass(frozen=True)
class GripperSettings:
    """How the gripper is driven."""

    grasp_force_n: float = 60.0
    """Squeeze force limit when closing [N] (the actuator's own limit is 100 N)."""
    width_filter_s: float = 0.02
    """Time constant of the width filter the force-limited set point follows [s]."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.grasp_force_n) and self.grasp_force_n > 0):
            raise InvalidValueError(f"grasp force {self.grasp_force_n!r} N must be positive")
        if not (np.isfinite(self.width_filter_s) and self.width_filter_s > 0):
            raise InvalidValueError(f"width filter {self.width_filter_s!r} s must be positive")


class Gripper:
    """Commands and readouts of the ``gripper`` actuator of one model."""

    def __init__(self, model: mujoco.MjModel, settings: GripperSettings) -> None:
        self.settings = settings
        self.actuator = model.actuator(robot.GRIPPER_ACTUATOR).id
        self.tendon = model.tendon("opening").id
        self.kp = float(model.actuator_gainprm[self.actuator, 0])
        lo, hi = model.actuator_ctrlrange[self.actuator]
        self.min_width_m, self.max_width_m = float(lo), float(hi)
        self.force_limit_n = float(model.actuator_forcerange[self.actuator, 1])
        self._force: float | None = None
        self._width = self.max_width_m
        self._w_filt = self._width
        self._alpha = min(1.0, float(model.opt.timestep) / settings.width_filter_s)

    def width(self, data: mujoco.MjData) -> float:
        """Opening between the pads [m]."""
        return float(data.ten_length[self.tendon])

    def finger_speed(self, data: mujoco.MjData) -> float:
        """Opening rate [m/s] (negative while closing)."""
        return float(data.ten_velocity[self.tendon])

    def squeeze_force(self, data: mujoco.MjData) -> float:
        """Current actuator force along the opening [N] (positive = squeezing)."""
        return float(-data.actuator_force[self.actuator])

    def command_width(self, width_m: float) -> None:
        """Move the fingers to ``width_m`` [m] (clipped to 0 .. the maximum opening)."""
        if not np.isfinite(width_m):
            raise InvalidValueError(f"gripper width {width_m!r} m is not finite")
        self._force = None
        self._width = float(np.clip(width_m, self.min_width_m, self.max_width_m))

    def open(self, width_m: float | None = None) -> None:
        """Open to ``width_m`` [m] (fully when None)."""
        self.command_width(self.max_width_m if width_m is None else width_m)

    def close(self, force_n: float | None = None) -> None:
        """Close until the squeeze reaches ``force_n`` [N] (default: the settings')."""
        force = self.settings.grasp_force_n if force_n is None else float(force_n)
        if not (np.isfinite(force) and force > 0):
            raise InvalidValueError(f"grasp force {force_n!r} N must be positive")
        self._force = min(force, self.force_limit_n)
        self._w_filt = self._width

    def hold(self, width_m: float) -> None:
        """Keep the fingers where they are."""
        self.command_width(width_m)

    @property
    def closing(self) -> bool:
        return self._force is not None

    def apply(self, data: mujoco.MjData) -> None:
        """Write this step's actuator command."""
        if self._force is None:
            data.ctrl[self.actuator] = self._width
        else:
            # follow the fingers through a low-pass filter: a set point that tracks the
            # width step by step feeds contact chatter back into the squeeze
            w = float(data.ten_length[self.tendon])
            self._w_filt += self._alpha * (w - self._w_filt)
            data.ctrl[self.actuator] = max(self.min_width_m, self._w_filt - self._force / self.kp)
