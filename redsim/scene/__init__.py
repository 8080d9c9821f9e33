"""Clutter scenes: the scene data and its JSON, the MJCF composition, sampling and settling.

* :mod:`~redsim.scene.data`: :class:`Scene` and :class:`PlacedObject` (``scene.json``);
* :mod:`~redsim.scene.compose`: :func:`build_model` composes the world, the robot and
  the objects with :class:`mujoco.MjSpec` into a :class:`SceneModel`;
* :mod:`~redsim.scene.sampling`: :func:`sample_scene` drops seeded objects onto the
  turntable and settles them with physics.
"""

from redsim.scene.compose import (
    PLATTER_RADIUS_M,
    SUPPORT_FREE_GEOMS,
    TURNTABLE_GEOM,
    TURNTABLE_JOINT,
    TURNTABLE_SITE,
    SceneModel,
    build_model,
    build_spec,
    turntable_top_pose,
)
from redsim.scene.data import MAX_OBJECTS, MIN_OBJECTS, SCENE_FORMAT_VERSION, PlacedObject, Scene
from redsim.scene.sampling import SettleConfig, sample_scene, sample_scene_with_retries, settle

__all__ = [
    "MAX_OBJECTS",
    "MIN_OBJECTS",
    "PLATTER_RADIUS_M",
    "SCENE_FORMAT_VERSION",
    "SUPPORT_FREE_GEOMS",
    "TURNTABLE_GEOM",
    "TURNTABLE_JOINT",
    "TURNTABLE_SITE",
    "PlacedObject",
    "Scene",
    "SceneModel",
    "SettleConfig",
    "build_model",
    "build_spec",
    "sample_scene",
    "sample_scene_with_retries",
    "settle",
    "turntable_top_pose",
]
