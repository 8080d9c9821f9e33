"""The grasp type shared by planners and the executor, and the planner interface.

Frames: a grasp is the world pose of the gripper's ``tcp`` site (gripper.xml):
+z is the approach direction (from the hand towards the object), +y the closing
axis (fingers move along +-y), +x completes the frame. ``width_m`` is the opening
between the finger pads to use before closing.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.errors import InvalidValueError
from redsim.registry import Registry

TURN_ABOUT_APPROACH = np.diag([-1.0, -1.0, 1.0, 1.0])
"""A tcp-frame transform: 180 deg about the approach axis z."""


@dataclasses.dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp: the ``tcp`` pose in the world frame, an opening and a score."""

    world_T_tcp: NDArray[np.float64]
    """4x4 pose of the tcp site [m]; z = approach, y = closing axis."""
    width_m: float
    """Opening between the pads before closing [m], at most the gripper's 0.085."""
    score: float = 1.0
    """Planner confidence in [0, 1] (higher is better)."""
    info: dict[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    """Planner-specific details (e.g. the object it targets); JSON-serialisable."""
    flip_checked: bool = False
    """The planner checked this grasp turned 180 deg about its approach axis too (the
    wrist camera on the other side); only then may the executor run it turned."""

    def __post_init__(self) -> None:
        pose = geo.check_transform(self.world_T_tcp, "Grasp.world_T_tcp", rigid=True)
        if not (np.isfinite(self.width_m) and 0.0 <= self.width_m <= 0.2):
            raise InvalidValueError(f"Grasp.width_m {self.width_m!r} must be in [0, 0.2] m")
        if not np.isfinite(self.score):
            raise InvalidValueError("Grasp.score must be finite")
        object.__setattr__(self, "world_T_tcp", pose)

    def turned(self) -> NDArray[np.float64]:
        """``world_T_tcp`` turned 180 deg about the approach axis (fingers swap sides)."""
        return self.world_T_tcp @ TURN_ABOUT_APPROACH

    @property
    def approach(self) -> NDArray[np.float64]:
        """Unit approach direction in the world frame."""
        return self.world_T_tcp[:3, 2]

    def to_dict(self) -> dict[str, Any]:
        return {
            "world_T_tcp": self.world_T_tcp.tolist(),
            "width_m": float(self.width_m),
            "score": float(self.score),
            "info": self.info,
            "flip_checked": bool(self.flip_checked),
        }


@dataclasses.dataclass
class PlanRequest:
    """What a planner sees: a cloud in a camera's frame, its pose and the target's points
    (one view's cloud, or the views seen so far fused into this one's frame).

    ``scene_model``/``data``/``target_instance`` give privileged access to the
    simulation for reference planners such as ``oracle``; learned planners must
    not use them.
    """

    points_cam: NDArray[np.float64]
    """(N, 3) points in the camera's optical frame [m]; rows with NaN are dropped."""
    world_T_cam: NDArray[np.float64]
    """4x4 camera pose (optical frame)."""
    roi: NDArray[np.bool_]
    """(N,) True for points of the target."""
    scene_model: Any = None
    data: Any = None
    target_instance: int | None = None
    seed: int = 0
    """Seed of any randomness in the planner (candidate sampling, ...)."""
    origins_cam: NDArray[np.float64] | None = None
    """(N, 3) the camera centre each point was seen from, in this camera's frame, for a
    cloud fused from several views (:func:`redsim.episode.grasp.fused_cloud`); None: every
    point was seen from ``world_T_cam`` (one view). Planners orient normals with it."""

    @classmethod
    def without_view(
        cls, scene_model: Any, data: Any, target_instance: int | None, seed: int = 0
    ) -> PlanRequest:
        """A request with no cloud, for a privileged planner that reads the simulation."""
        return cls(
            points_cam=np.zeros((0, 3)),
            world_T_cam=np.eye(4),
            roi=np.zeros(0, dtype=bool),
            scene_model=scene_model,
            data=data,
            target_instance=target_instance,
            seed=seed,
        )


@dataclasses.dataclass
class PlanResult:
    """Grasps sorted by score, best first; ``reason`` says why there are none."""

    grasps: list[Grasp]
    reason: str | None = None
    seconds: float = 0.0
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


@runtime_checkable
class GraspPlanner(Protocol):
    """The planner interface. A planner that reads the simulation (``oracle``) sets the
    class attribute ``uses_privileged_information = True``."""

    name: str

    def plan(self, request: PlanRequest) -> PlanResult: ...


PLANNERS: Registry[GraspPlanner] = Registry(
    "planner",
    builtins=(
        "redsim.grasping.oracle",  # reference grasps from known object pose and geometry
        "redsim.grasping.gpd",  # GPD: candidates, descriptors, LeNet
        "redsim.grasping.baseline",  # geometric baseline, no learning
    ),
)


def make_planner(name: str, **kwargs: Any) -> GraspPlanner:
    """Build a registered planner (``oracle``, ``gpd``, ...) by name."""
    return PLANNERS.make(name, **kwargs)
