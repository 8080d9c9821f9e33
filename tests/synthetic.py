"""Synthetic views of a cylinder on a table, ray-cast analytically (tests and examples).

:func:`cylinder_view` returns what a depth camera on the RED hemisphere sees of a
cylinder standing on (or lying on) the plane z = 0: the camera-frame cloud, the
target ROI, the camera pose and the cylinder's exact mesh in the world, so grasps
planned on the cloud can be checked against the true shape.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import trimesh
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.errors import InvalidValueError

FloatArray = NDArray[np.float64]


@dataclasses.dataclass
class SyntheticView:
    """One analytic depth view."""

    points_cam: FloatArray
    """(N, 3) points in the optical camera frame [m]."""
    roi: NDArray[np.bool_]
    """(N,) True on the cylinder."""
    world_T_cam: FloatArray
    world_T_cylinder: FloatArray
    """Pose of the cylinder's centre; its axis is the local z."""
    radius_m: float
    height_m: float
    depth_m: NDArray[np.float32]
    """(H, W) z-depth image [m], 0 where the ray hits nothing."""
    intrinsics: geo.Intrinsics

    @property
    def axis(self) -> FloatArray:
        return self.world_T_cylinder[:3, 2]

    @property
    def centre(self) -> FloatArray:
        return self.world_T_cylinder[:3, 3]

    def mesh(self, sections: int = 96) -> trimesh.Trimesh:
        """The cylinder as a closed triangle mesh in the world frame."""
        m = trimesh.creation.cylinder(radius=self.radius_m, height=self.height_m, sections=sections)
        m.apply_transform(self.world_T_cylinder)
        return m


def cylinder_view(
    radius_m: float = 0.033,
    height_m: float = 0.12,
    *,
    lying: bool = False,
    yaw_deg: float = 0.0,
    elevation_deg: float = 50.0,
    azimuth_deg: float = 30.0,
    distance_m: float = 0.5,
    height: int = 240,
    width: int = 320,
) -> SyntheticView:
    """Ray-cast a cylinder on the plane z = 0, seen from a hemisphere viewpoint around it."""
    if not (radius_m > 0 and height_m > 0 and distance_m > 0):
        raise InvalidValueError("radius, height and distance must be positive")
    centre_z = radius_m if lying else height_m / 2.0
    tilt = geo.make_transform(
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) if lying else np.eye(3),
        np.zeros(3),
    )
    world_T_cyl = (
        geo.make_transform(geo.rotation_z(math.radians(yaw_deg)), [0.0, 0.0, centre_z]) @ tilt
    )
    look_at_T = geo.make_transform(np.eye(3), [0.0, 0.0, centre_z])
    world_T_cam = geo.hemisphere_pose(
        geo.Viewpoint(elevation_deg, azimuth_deg), distance_m, look_at_T
    )
    intr = geo.D435.scaled(height, width)
    vv, uu = np.meshgrid(
        np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij"
    )
    dirs_cam = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    dirs = dirs_cam.reshape(-1, 3) @ world_T_cam[:3, :3].T  # unnormalised: t is z-depth
    origin = world_T_cam[:3, 3]
    n = len(dirs)
    t_best = np.full(n, np.inf)
    on_cyl = np.zeros(n, dtype=bool)
    # table plane
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = -origin[2] / dirs[:, 2]
    hit = (dirs[:, 2] < 0) & (t_plane > 0)
    t_best[hit] = t_plane[hit]
    # cylinder in its own frame: side and both caps
    cyl_T_world = geo.invert_transform(world_T_cyl)
    o = cyl_T_world[:3, :3] @ origin + cyl_T_world[:3, 3]
    d = dirs @ cyl_T_world[:3, :3].T
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (o[0] * d[:, 0] + o[1] * d[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - radius_m**2
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    z_side = o[2] + t_side * d[:, 2]
    side = (disc >= 0) & (a > 1e-12) & (t_side > 0) & (np.abs(z_side) <= height_m / 2.0)
    for cap_z in (height_m / 2.0, -height_m / 2.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            t_cap = (cap_z - o[2]) / d[:, 2]
        px, py = o[0] + t_cap * d[:, 0], o[1] + t_cap * d[:, 1]
        cap = (t_cap > 0) & (px**2 + py**2 <= radius_m**2)
        better = cap & (t_cap < t_best)
        t_best[better], on_cyl[better] = t_cap[better], True
    better = side & (t_side < t_best)
    t_best[better], on_cyl[better] = t_side[better], True
    # the far side of a lying cylinder's base can dip below the table: the plane wins there
    depth = np.where(np.isfinite(t_best), t_best, 0.0).reshape(height, width).astype(np.float32)
    pts, rc = geo.unproject_depth(depth, intr)
    roi = on_cyl.reshape(height, width)[rc[:, 0], rc[:, 1]]
    return SyntheticView(pts, roi, world_T_cam, world_T_cyl, radius_m, height_m, depth, intr)
