"""The hand model GPD plans with, measured from ``assets/gripper_2f85/gripper.xml``.

Everything is expressed in the frame of the gripper's ``tcp`` site (base.py):
+z approach, +y closing axis, +x = y cross z. The fingers, at the full opening,
are boxes ``|x| <= hand_height / 2``, ``fingertip_z - hand_depth <= z <= fingertip_z``,
``opening / 2 <= |y| <= opening / 2 + finger_width``; the body behind the finger
roots is a list of axis-aligned boxes: every collision geom that moves rigidly with
the tcp (the gripper housing, the wrist camera on its -x side, and the arm's last
wrist link with the tool flange), read from the composed arm and gripper. No
dimension is typed in by hand: :func:`hand_model` reads them all from the compiled
MJCF (:func:`redsim.assets.robot.gripper_geometry` and the collision geoms).

This one hand model is what every planner checks (``gpd`` and ``baseline`` against the
view's cloud, ``oracle`` against the true meshes). The camera makes it asymmetric:
a grasp turned 180 degrees about its approach is another grasp, and the executor
turns one only when its planner checked that side too (:attr:`Grasp.flip_checked`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim.assets import robot
from redsim.errors import AssetError


@dataclasses.dataclass(frozen=True)
class Box:
    """An axis-aligned box in the tcp frame [m]."""

    lo: tuple[float, float, float]
    """Minimum corner (x, y, z) [m]."""
    hi: tuple[float, float, float]
    """Maximum corner (x, y, z) [m]."""

    def contains(self, points: NDArray[np.floating], pad_m: float = 0.0) -> NDArray[np.bool_]:
        """Which of the (N, 3) tcp-frame points lie inside the box grown by ``pad_m``."""
        lo = np.asarray(self.lo) - pad_m
        hi = np.asarray(self.hi) + pad_m
        return np.all((points >= lo) & (points <= hi), axis=-1)


@dataclasses.dataclass(frozen=True)
class HandModel:
    """GPD's hand geometry plus the gripper body, all in the tcp frame [m]."""

    finger_width_m: float
    """Thickness of a finger along the closing axis [m]."""
    hand_depth_m: float
    """Finger length along the approach axis, root to tip [m]."""
    hand_height_m: float
    """Finger extent along x (normal to the closing plane) [m]."""
    max_aperture_m: float
    """Largest opening between the pads [m]."""
    fingertip_z_m: float
    """z of the fingertips in the tcp frame (tcp_to_fingertip) [m]."""
    body_boxes: tuple[Box, ...]
    """Collision boxes of the gripper body (housing, camera) in the tcp frame."""

    @property
    def outer_diameter_m(self) -> float:
        """Opening plus both fingers [m]."""
        return self.max_aperture_m + 2.0 * self.finger_width_m

    @property
    def finger_root_z_m(self) -> float:
        """z of the finger roots (the palm face) in the tcp frame [m]."""
        return self.fingertip_z_m - self.hand_depth_m

    def finger_boxes(self, opening_m: float | None = None) -> tuple[Box, Box]:
        """(left, right) finger boxes at ``opening_m`` (default: fully open)."""
        w = self.max_aperture_m if opening_m is None else float(opening_m)
        hx, z0, z1 = self.hand_height_m / 2.0, self.finger_root_z_m, self.fingertip_z_m
        left = Box((-hx, w / 2.0, z0), (hx, w / 2.0 + self.finger_width_m, z1))
        right = Box((-hx, -w / 2.0 - self.finger_width_m, z0), (hx, -w / 2.0, z1))
        return left, right

    def palm_box(self, depth_m: float) -> Box:
        """The part of the body within ``depth_m`` behind the finger roots, as one box.

        Its cross-section (x, y) is the union of the body boxes that reach the
        finger roots (the housing): the region the planner checks for collisions.
        """
        z1 = self.finger_root_z_m
        front = [b for b in self.body_boxes if b.hi[2] >= z1 - 1e-6]
        if not front:
            raise AssetError("gripper.xml has no body collision box at the finger roots")
        lo_x = min(b.lo[0] for b in front)
        hi_x = max(b.hi[0] for b in front)
        lo_y = min(b.lo[1] for b in front)
        hi_y = max(b.hi[1] for b in front)
        return Box((lo_x, lo_y, z1 - depth_m), (hi_x, hi_y, z1))

    def collides(
        self, points_tcp: NDArray[np.floating], opening_m: float | None = None, pad_m: float = 0.0
    ) -> bool:
        """True if any tcp-frame point is inside a finger or a body box."""
        boxes = (*self.finger_boxes(opening_m), *self.body_boxes)
        return any(bool(b.contains(points_tcp, pad_m).any()) for b in boxes)


def _rigid_bodies(model: mujoco.MjModel, body: int) -> list[int]:
    """``body`` and its ancestors up to the first one with a joint (all move with it)."""
    out = [body]
    while model.body_jntnum[body] == 0 and model.body_parentid[body] > 0:
        body = int(model.body_parentid[body])
        out.append(body)
    return out


def _geom_box(model: mujoco.MjModel, data: mujoco.MjData, gid: int, tcp: Any) -> Box:
    """The tcp-frame box of a collision box or cylinder aligned with the tcp axes."""
    tcp_R, tcp_p = tcp.xmat.reshape(3, 3), tcp.xpos
    rot = tcp_R.T @ data.geom_xmat[gid].reshape(3, 3)
    name = model.geom(gid).name
    if np.abs(np.abs(rot) - np.eye(3)).max() > 1e-6:
        raise AssetError(f"collision geom {name!r} is not aligned with tcp")
    size = model.geom_size[gid]
    if model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX:
        local = np.array(size[:3])
    elif model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        local = np.array([size[0], size[0], size[1]])  # the box around the cylinder
    else:
        raise AssetError(
            f"collision geom {name!r} is neither a box nor a cylinder; the hand model reads "
            "the parts that move with the tcp as boxes"
        )
    centre = tcp_R.T @ (data.geom_xpos[gid] - tcp_p)
    half = np.abs(rot) @ local
    return Box(
        tuple(float(v) for v in np.round(centre - half, 6)),  # type: ignore[arg-type]
        tuple(float(v) for v in np.round(centre + half, 6)),  # type: ignore[arg-type]
    )


@functools.lru_cache(maxsize=1)
def hand_model() -> HandModel:
    """Measure the hand from the composed arm and gripper (cached)."""
    g = robot.gripper_geometry()
    model = robot.compile_spec(robot.robot_spec())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    tcp = data.site(robot.TCP_SITE)
    rigid = set(_rigid_bodies(model, model.body("gripper_base").id))
    boxes = [
        _geom_box(model, data, gid, tcp)
        for gid in range(model.ngeom)
        if model.geom_bodyid[gid] in rigid and model.geom_contype[gid] != 0
    ]
    if not boxes:
        raise AssetError("the gripper has no collision geoms")
    return HandModel(
        finger_width_m=g.finger_width_m,
        hand_depth_m=g.hand_depth_m,
        hand_height_m=g.hand_height_m,
        max_aperture_m=g.max_aperture_m,
        fingertip_z_m=g.tcp_to_fingertip_m,
        body_boxes=tuple(boxes),
    )
