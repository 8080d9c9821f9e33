"""The one root exception of redsim and its subclasses.

Every user-facing failure raises a :class:`RedsimError` whose message says what
was wrong and what is allowed. The CLI prints it as one line and exits non-zero.
"""

from __future__ import annotations

from collections.abc import Iterable


class RedsimError(Exception):
    """Root of every error redsim raises on bad input or a broken environment."""


class UnknownNameError(RedsimError, ValueError):
    """A name (object, policy, planner, task, ...) that is not registered."""

    def __init__(self, kind: str, name: object, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}")


class InvalidValueError(RedsimError, ValueError):
    """A value out of its allowed range or of the wrong form."""


class AssetError(RedsimError):
    """A missing or corrupt asset file (mesh, MJCF, catalog)."""


class RenderError(RedsimError):
    """Headless rendering is unavailable or failed."""


class SceneError(RedsimError):
    """A scene could not be sampled, settled or rebuilt."""


class DatasetError(RedsimError):
    """A dataset folder, file or record that is missing, incomplete or corrupt."""


class IKUnreachable(RedsimError):
    """A pose the robot must reach has no collision-free IK solution (reach, joint limits,
    self-collision, the table); the message says which pose and why."""

    def __init__(self, message: str, *, solves: int = 0) -> None:
        super().__init__(message)
        self.solves = solves
        """IK solves spent before giving up."""
