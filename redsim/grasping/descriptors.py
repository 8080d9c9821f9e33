"""GPD grasp descriptors: images of the points inside the hand's closing region.

The described volume is GPD's (10 x 6 x 2 cm there; here read from the hand):
``|x| <= hand_height / 2``, ``|y| <= outer_diameter / 2``, finger root <= z <= fingertip,
in the tcp frame. Its points are projected along each of the three hand axes
(along x: the closing plane; along y: the closing axis; along z: the approach),
and each projection gives these channels:

* the mean surface normal of the pixel's points, hand frame (3 channels, in [-1, 1]);
* the mean depth of those points along the projection axis, ``1 - 0.75 t`` for the
  normalised depth ``t`` in [0, 1] (so an occupied pixel is in [0.25, 1], empty is 0);
* with ``occlusion``: 1 where the volume is hidden from the camera behind an observed
  point (the point's shadow, sampled along the viewing ray), else 0.

With occlusion these are GPD's 15 channels; without, GPD 2.0's 12-channel variant,
the default here: on the same training data the occlusion channels changed held-out
accuracy by less than half a point and cost most of the descriptor time. Images are
``image_size`` pixels square: GPD renders 60 x 60, the default is 20 x 20 (the 4 mm
voxel cloud fills about one pixel in four at 60 x 60, and the LeNet on 20 x 20 costs
a ninth of the time). docs/gpd.md has the numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim.errors import InvalidValueError
from redsim.grasping.cloud import Cloud
from redsim.grasping.corridor import box_pairs
from redsim.grasping.hand import Box, HandModel

FloatArray = NDArray[np.float64]
CHANNELS_PER_PROJECTION = 5


@dataclasses.dataclass(frozen=True)
class DescriptorConfig:
    """The grasp image."""

    image_size: int = 20
    """Pixels per side of each image (GPD: 60)."""
    occlusion: bool = False
    """Include the occlusion channel of each projection (GPD's 15 channels; 12 without)."""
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


VOLUME_MARGIN_M = 1e-9
""":func:`volume_points` also keeps the points this close outside the volume, so that
box tests inside it (:func:`~redsim.grasping.candidates.biting`), which round their
coordinates differently in the last bits, can reuse its pairs and miss none."""


@dataclasses.dataclass
class VolumePoints:
    """Cloud points in (or within ``VOLUME_MARGIN_M`` of) each hand's descriptor volume."""

    hand: NDArray[np.intp]
    """(n,) hand index of each entry."""
    point: NDArray[np.intp]
    """(n,) index of each entry's point in the cloud."""
    xyz: FloatArray
    """(n, 3) tcp-frame coordinates [m] (einsum's rounding, not the box tests': see
    :meth:`in_box`)."""
    normals: FloatArray
    """(n, 3) tcp-frame unit normals."""
    inside: NDArray[np.bool_]
    """(n,) whether the entry is in the volume itself (the others are in the margin)."""
    num_hands: int
    """How many hands were described."""
    box: Box
    """The descriptor volume (without the margin), tcp frame."""

    def in_box(
        self,
        box: Box,
        exact: Callable[[NDArray[np.intp], NDArray[np.intp]], tuple[FloatArray, ...]],
        entries: NDArray[np.bool_] | None = None,
    ) -> NDArray[np.bool_]:
        """(n,) which entries lie in the tcp-frame ``box`` (one inside the volume), by the
        coordinates ``exact`` (``h, j -> x, y, z``) would give: only entries within
        ``1e-12`` m of a face are recomputed with it (the two ways of rounding differ by
        far less). ``entries``: test only these (the others are False)."""
        if np.any(np.asarray(box.lo) < self.box.lo) or np.any(np.asarray(box.hi) > self.box.hi):
            raise InvalidValueError(
                f"in_box: {box} is not inside the descriptor volume {self.box}, whose points "
                "are all this search holds"
            )
        lo, hi = np.asarray(box.lo), np.asarray(box.hi)
        sel = np.arange(len(self.hand)) if entries is None else np.flatnonzero(entries)
        xyz = self.xyz[sel]
        sure = np.all((xyz >= lo + 1e-12) & (xyz <= hi - 1e-12), axis=1)
        unsure = np.flatnonzero(~sure & np.all((xyz >= lo - 1e-12) & (xyz <= hi + 1e-12), axis=1))
        if len(unsure):
            idx = sel[unsure]
            sure[unsure] = box.contains(np.stack(exact(self.hand[idx], self.point[idx]), axis=1))
        out = np.zeros(len(self.hand), dtype=bool)
        out[sel] = sure
        return out

    def subset(self, hands: NDArray[np.intp]) -> VolumePoints:
        """The entries of hands ``hands`` (increasing indices), renumbered 0, 1, ..."""
        new = np.full(self.num_hands, -1, dtype=np.intp)
        new[hands] = np.arange(len(hands))
        keep = new[self.hand] >= 0
        return VolumePoints(
            new[self.hand[keep]],
            self.point[keep],
            self.xyz[keep],
            self.normals[keep],
            self.inside[keep],
            len(hands),
            self.box,
        )


def volume_box(hand: HandModel, margin_m: float = 0.0) -> Box:
    """The descriptor volume in the tcp frame (see module doc), grown by ``margin_m``."""
    hx, half_w = hand.hand_height_m / 2.0, hand.outer_diameter_m / 2.0
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    return Box(
        (-hx - margin_m, -half_w - margin_m, z0 - margin_m),
        (hx + margin_m, half_w + margin_m, z1 + margin_m),
    )


def volume_points(cloud: Cloud, world_T_tcp: NDArray[np.float64], hand: HandModel) -> VolumePoints:
    """The cloud points in each hand's descriptor volume (see module doc) and its margin.

    The volume's tiles are queried for nearby points (:func:`~redsim.grasping.corridor.box_pairs`),
    which are moved into the hand frame and tested.
    """
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    tree = cKDTree(cloud.points)
    # row m: hand m's x, y and z axes in world coordinates, one after the other
    axes = np.ascontiguousarray(poses[:, :3, :3].transpose(0, 2, 1).reshape(-1, 9))
    origin = np.ascontiguousarray(poses[:, :3, 3])

    def in_hand(vectors: FloatArray, h: NDArray[np.intp]) -> tuple[FloatArray, ...]:
        a = axes[h]
        return tuple(np.einsum("ni,ni->n", vectors, a[:, 3 * k : 3 * k + 3]) for k in range(3))

    def local(h: NDArray[np.intp], q: NDArray[np.intp]) -> tuple[FloatArray, ...]:
        return in_hand(cloud.points[q] - origin[h], h)

    h, q, xyz = box_pairs(poses, volume_box(hand, VOLUME_MARGIN_M), tree, local, aspect=1.5)
    normals = np.stack(in_hand(cloud.normals[q], h), axis=1)
    box = volume_box(hand)
    return VolumePoints(h, q, xyz, normals, box.contains(xyz), len(poses), box)


def grasp_images(
    cloud: Cloud,
    world_T_tcp: NDArray[np.float64],
    hand: HandModel,
    config: DescriptorConfig | None = None,
    volume: VolumePoints | None = None,
) -> NDArray[np.float32]:
    """(M, C, S, S) grasp images of hands ``world_T_tcp`` on ``cloud``.

    ``volume``: these hands' :func:`volume_points`, if already found."""
    cfg = config or DescriptorConfig()
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    m, s = len(poses), cfg.image_size
    cpp = cfg.channels // 3
    images = np.zeros((m, cfg.channels, s, s), dtype=np.float32)
    if m == 0 or len(cloud) == 0:
        return images
    vp = volume if volume is not None else volume_points(cloud, poses, hand)
    if vp.num_hands != m:
        raise InvalidValueError(f"volume_points of {vp.num_hands} hands given for {m} hands")
    inside = vp.inside
    hand_idx = vp.hand[inside]
    normals = vp.normals[inside]
    x, y, z = vp.xyz[inside].T
    hx = hand.hand_height_m / 2.0
    half_w = hand.outer_diameter_m / 2.0
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    # pixel of every point along each hand axis, and its normalised depth along it
    u = (x + hx) / (2.0 * hx)
    v = (y + half_w) / (2.0 * half_w)
    w = (z - z0) / (z1 - z0)
    pu, pv, pw = _pixel(u, s), _pixel(v, s), _pixel(w, s)
    flat_images = images.reshape(m, cfg.channels, s * s)
    base_h = hand_idx * (s * s)
    views = ((pw, pv, u), (pw, pu, v), (pu, pv, w))  # (row, column, depth) of each projection
    for p, (row, col, depth) in enumerate(views):
        flat = base_h + row * s + col
        count = np.bincount(flat, minlength=m * s * s)
        occupied = np.flatnonzero(count)
        slot = np.empty(m * s * s, dtype=np.intp)
        slot[occupied] = np.arange(len(occupied))
        k = slot[flat]
        n = count[occupied].astype(np.float64)
        h_o, pix_o = np.divmod(occupied, s * s)
        base = p * cpp
        for c in range(3):
            mean = np.bincount(k, weights=normals[:, c], minlength=len(occupied)) / n
            flat_images[h_o, base + c, pix_o] = mean
        mean_t = np.bincount(k, weights=depth, minlength=len(occupied)) / n
        flat_images[h_o, base + 3, pix_o] = 1.0 - 0.75 * mean_t
    if cfg.occlusion:
        _shadow_channels(flat_images, cloud, poses, hand_idx, (x, y, z), hand, cfg, cpp)
    return images


def turn_hand_images(images: NDArray[np.float32], occlusion: bool = True) -> NDArray[np.float32]:
    """Images of the same hands turned 180 deg about the approach axis (x, y -> -x, -y).

    The 2F-85 is symmetric, so this is the same grasp; training uses it to double
    the data. Along the projections: the closing-plane and closing-axis views are
    mirrored left-right and their depth (taken along x, resp. y) becomes ``1 - t``;
    the approach view is turned by 180 deg; the x and y normal components change sign.
    """
    cpp = CHANNELS_PER_PROJECTION if occlusion else CHANNELS_PER_PROJECTION - 1
    out = np.array(images, dtype=np.float32, copy=True)
    for p in range(3):
        block = out[:, p * cpp : (p + 1) * cpp]
        block[:] = block[..., ::-1] if p < 2 else block[..., ::-1, ::-1]
        block[:, 0:2] *= -1.0
        if p < 2:  # stored depth d = 1 - 0.75 t becomes 1 - 0.75 (1 - t) = 1.25 - d
            depth = block[:, 3]
            depth[:] = np.where(depth > 0, 1.25 - depth, 0.0)
    return out


def _pixel(coord: NDArray[np.floating], size: int) -> NDArray[np.intp]:
    return np.clip((coord * size).astype(np.intp), 0, size - 1)


def _shadow_channels(
    flat_images: NDArray[np.float32],
    cloud: Cloud,
    poses: NDArray[np.float64],
    hand_idx: NDArray[np.intp],
    xyz: tuple[FloatArray, FloatArray, FloatArray],
    hand: HandModel,
    cfg: DescriptorConfig,
    cpp: int,
) -> None:
    """Fill the occlusion channels: the shadows of the volume's points, seen from the camera.

    Each point's shadow is sampled at ``shadow_samples`` steps along the viewing ray;
    only the steps inside the volume (an interval, found per point) are generated.
    """
    m, s = len(poses), cfg.image_size
    lo = np.array([-hand.hand_height_m / 2.0, -hand.outer_diameter_m / 2.0, hand.finger_root_z_m])
    hi = np.array([hand.hand_height_m / 2.0, hand.outer_diameter_m / 2.0, hand.fingertip_z_m])
    # viewing direction in each hand's frame (constant over the small volume)
    ray = poses[:, :3, 3] - cloud.camera_position[None, :]
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    ray_h = np.einsum("mji,mj->mi", poses[:, :3, :3], ray)
    step = cfg.shadow_length_m / cfg.shadow_samples
    steps = np.arange(1, cfg.shadow_samples + 1) * step
    d = ray_h[hand_idx]  # (n, 3)
    pts = np.stack(xyz, axis=1)
    # steps t with lo <= p + t d <= hi on every axis: one interval [t_in, t_out] per point
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (lo - pts) / d
        tb = (hi - pts) / d
    t_in = np.max(np.where(d != 0, np.minimum(ta, tb), -np.inf), axis=1)
    t_out = np.min(np.where(d != 0, np.maximum(ta, tb), np.inf), axis=1)
    k0 = np.clip(np.floor(t_in / step).astype(np.int64) - 1, 0, cfg.shadow_samples)
    k1 = np.clip(np.ceil(t_out / step).astype(np.int64) + 1, 0, cfg.shadow_samples)
    n_k = np.maximum(k1 - k0, 0)
    point = np.repeat(np.arange(len(pts)), n_k)
    k = k0[point] + (np.arange(len(point)) - np.repeat(np.cumsum(n_k) - n_k, n_k))
    sp = pts[point] + steps[k][:, None] * d[point]
    ok = np.all((sp >= lo) & (sp <= hi), axis=1)  # the exact test at the interval's ends
    sp, sh = sp[ok], hand_idx[point[ok]]
    u = _pixel((sp[:, 0] - lo[0]) / (hi[0] - lo[0]), s)
    v = _pixel((sp[:, 1] - lo[1]) / (hi[1] - lo[1]), s)
    w = _pixel((sp[:, 2] - lo[2]) / (hi[2] - lo[2]), s)
    base_h = sh * (s * s)
    for p, (row, col) in enumerate(((w, v), (w, u), (u, v))):
        hit = np.zeros(m * s * s, dtype=bool)
        hit[base_h + row * s + col] = True
        flat_images[:, p * cpp + 4] = hit.reshape(m, s * s)
