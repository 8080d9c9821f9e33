"""GPD grasp descriptors: images of the points inside the hand's closing region.

The described volume is GPD's (10 x 6 x 2 cm there; here read from the hand):
``|x| <= hand_height / 2``, ``|y| <= outer_diameter / 2``, finger root <= z <= fingertip,
in the tcp frame. Its points are projected along each of the three hand axes
(along x: the closing plane; along y: the closing axis; along z: the approach),
and each projection gives five channels, 15 in all, as in GPD:

* the mean surface normal of the pixel's points, hand frame (3 channels, in [-1, 1]);
* the mean depth of those points along the projection axis, ``1 - 0.75 t`` for the
  normalised depth ``t`` in [0, 1] (so an occupied pixel is in [0.25, 1], empty is 0);
* occlusion: 1 where the volume is hidden from the camera behind an observed point
  (the point's shadow, sampled along the viewing ray), else 0.

Images are ``image_size`` pixels square. GPD renders 60 x 60; the default here is
20 x 20 (see docs/gpd.md for why: the 4 mm voxel cloud fills about one pixel in
four at 60 x 60, and the LeNet on 20 x 20 costs a ninth of the time).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim.errors import InvalidValueError
from redsim.grasping.cloud import Cloud
from redsim.grasping.hand import HandModel

FloatArray = NDArray[np.float64]
CHANNELS_PER_PROJECTION = 5


@dataclasses.dataclass(frozen=True)
class DescriptorConfig:
    """The grasp image."""

    image_size: int = 20
    """Pixels per side of each image (GPD: 60)."""
    occlusion: bool = True
    """Include the occlusion channel of each projection (15 channels; 12 without)."""
    shadow_length_m: float = 0.04
    """How far behind an observed point the hidden volume is sampled [m]."""
    shadow_samples: int = 8
    """Samples along each point's shadow."""

    def __post_init__(self) -> None:
        if self.image_size < 16:
            raise InvalidValueError(
                f"DescriptorConfig.image_size {self.image_size} must be >= 16 (the LeNet needs it)"
            )
        if self.shadow_length_m <= 0 or self.shadow_samples < 1:
            raise InvalidValueError("DescriptorConfig: shadow_length_m > 0, shadow_samples >= 1")

    @property
    def channels(self) -> int:
        return 3 * (CHANNELS_PER_PROJECTION if self.occlusion else CHANNELS_PER_PROJECTION - 1)


@dataclasses.dataclass
class VolumePoints:
    """Cloud points inside each hand's descriptor volume, in that hand's tcp frame."""

    hand: NDArray[np.intp]
    """(n,) hand index of each entry."""
    xyz: NDArray[np.float32]
    """(n, 3) tcp-frame coordinates [m]."""
    normals: NDArray[np.float32]
    """(n, 3) tcp-frame unit normals."""


def volume_points(cloud: Cloud, world_T_tcp: NDArray[np.float64], hand: HandModel) -> VolumePoints:
    """The cloud points in each hand's descriptor volume (see module doc).

    The volume is split in two halves along the closing axis and each half's
    bounding ball is queried (less than half the points of one ball), then every
    candidate point is moved into the hand frame and tested against its half.
    """
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    hx = hand.hand_height_m / 2.0
    half_w = hand.outer_diameter_m / 2.0
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    rot = poses[:, :3, :3]
    radius = float(np.linalg.norm([hx, half_w / 2.0, (z1 - z0) / 2.0]))
    tree = cKDTree(cloud.points)
    points = cloud.points.astype(np.float32)
    parts_h, parts_xyz, parts_n = [], [], []
    for side in (-1.0, 1.0):
        centre = np.array([0.0, side * half_w / 2.0, (z0 + z1) / 2.0])
        centres = np.einsum("mij,j->mi", rot, centre) + poses[:, :3, 3]
        pairs = cKDTree(centres).sparse_distance_matrix(tree, radius, output_type="ndarray")
        h = pairs["i"].astype(np.intp)
        q = pairs["j"].astype(np.intp)
        r32 = rot.astype(np.float32)
        local = np.einsum("nji,nj->ni", r32[h], points[q] - poses[h, :3, 3].astype(np.float32))
        x, y, z = local.T
        half = (y >= 0.0) if side > 0 else (y < 0.0)
        keep = half & (np.abs(x) <= hx) & (np.abs(y) <= half_w) & (z >= z0) & (z <= z1)
        h, q = h[keep], q[keep]
        parts_h.append(h)
        parts_xyz.append(local[keep])
        parts_n.append(np.einsum("nji,nj->ni", r32[h], cloud.normals[q].astype(np.float32)))
    return VolumePoints(np.concatenate(parts_h), np.concatenate(parts_xyz), np.concatenate(parts_n))


def grasp_images(
    cloud: Cloud,
    world_T_tcp: NDArray[np.float64],
    hand: HandModel,
    config: DescriptorConfig | None = None,
) -> NDArray[np.float32]:
    """(M, C, S, S) grasp images of hands ``world_T_tcp`` on ``cloud``."""
    cfg = config or DescriptorConfig()
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    m, s = len(poses), cfg.image_size
    cpp = cfg.channels // 3
    images = np.zeros((m, cfg.channels, s, s), dtype=np.float32)
    if m == 0 or len(cloud) == 0:
        return images
    vp = volume_points(cloud, poses, hand)
    hand_idx = vp.hand
    x, y, z = vp.xyz.T
    hx = hand.hand_height_m / 2.0
    half_w = hand.outer_diameter_m / 2.0
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    # normalised coordinates in [0, 1]
    u = (x + hx) / (2.0 * hx)
    v = (y + half_w) / (2.0 * half_w)
    w = (z - z0) / (z1 - z0)
    views = ((w, v, u), (w, u, v), (u, v, w))  # (row, column, depth) of each projection
    for p, (row, col, depth) in enumerate(views):
        flat = hand_idx * (s * s) + _pixel(row, s) * s + _pixel(col, s)
        count = np.bincount(flat, minlength=m * s * s)
        occupied = count > 0
        denom = np.where(occupied, count, 1).astype(np.float64)
        base = p * cpp
        for c in range(3):
            total = np.bincount(flat, weights=vp.normals[:, c], minlength=m * s * s)
            images[:, base + c] = (total / denom).reshape(m, s, s)
        mean_t = np.bincount(flat, weights=depth, minlength=m * s * s) / denom
        images[:, base + 3] = np.where(occupied, 1.0 - 0.75 * mean_t, 0.0).reshape(m, s, s)
    if cfg.occlusion:
        _shadow_channels(images, cloud, poses, hand_idx, x, y, z, hand, cfg, cpp)
    return images


def _pixel(coord: NDArray[np.floating], size: int) -> NDArray[np.intp]:
    return np.clip((coord * size).astype(np.intp), 0, size - 1)


def _shadow_channels(
    images: NDArray[np.float32],
    cloud: Cloud,
    poses: NDArray[np.float64],
    hand_idx: NDArray[np.intp],
    x: NDArray[np.float32],
    y: NDArray[np.float32],
    z: NDArray[np.float32],
    hand: HandModel,
    cfg: DescriptorConfig,
    cpp: int,
) -> None:
    """Fill the occlusion channels: the shadows of the volume's points, seen from the camera."""
    m, s = len(poses), cfg.image_size
    hx = hand.hand_height_m / 2.0
    half_w = hand.outer_diameter_m / 2.0
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    # viewing direction in each hand's frame (constant over the small volume)
    ray = poses[:, :3, 3] - cloud.camera_position[None, :]
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    ray_h = np.einsum("mji,mj->mi", poses[:, :3, :3], ray).astype(np.float32)
    steps = (
        np.arange(1, cfg.shadow_samples + 1) * (cfg.shadow_length_m / cfg.shadow_samples)
    ).astype(np.float32)
    d = ray_h[hand_idx]  # (n, 3)
    sx = (x[:, None] + steps[None, :] * d[:, 0:1]).ravel()
    sy = (y[:, None] + steps[None, :] * d[:, 1:2]).ravel()
    sz = (z[:, None] + steps[None, :] * d[:, 2:3]).ravel()
    sh = np.repeat(hand_idx, len(steps))
    ok = (np.abs(sx) <= hx) & (np.abs(sy) <= half_w) & (sz >= z0) & (sz <= z1)
    sh, sx, sy, sz = sh[ok], sx[ok], sy[ok], sz[ok]
    u = (sx + hx) / (2.0 * hx)
    v = (sy + half_w) / (2.0 * half_w)
    w = (sz - z0) / (z1 - z0)
    for p, (row, col) in enumerate(((w, v), (w, u), (u, v))):
        flat = sh * (s * s) + _pixel(row, s) * s + _pixel(col, s)
        hit = np.bincount(flat, minlength=m * s * s) > 0
        images[:, p * cpp + 4] = hit.reshape(m, s, s)
