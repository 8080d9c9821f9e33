"""GPD grasp candidates: sample, local frame, orientations, finger placement, deepening.

For each of ``num_samples`` points drawn from the region of interest:

1. a local (Darboux) frame from the covariance of the normals around the point:
   the surface normal (largest eigenvalue, towards the camera), the curvature axis
   (smallest eigenvalue; a cylinder's axis) and the binormal between them;
2. ``num_orientations`` hand orientations rotating the approach about the curvature
   axis over [-90, 90) deg from the inward normal, so the fingers always close in the
   plane orthogonal to that axis (across a cylinder's diameter);
3. for each orientation, the fingertips are put ``init_bite`` past the point and
   ``num_finger_placements`` lateral offsets along the closing axis are tried; a
   placement is free when no cloud point is inside either finger or the palm (the
   gripper body within ``palm_depth`` behind the finger roots); the middle of the
   widest run of free placements is kept;
4. the hand is deepened along the approach until a finger or the palm would touch
   the cloud (less ``deepen_clearance``), by at most ``max_deepen``;
5. hands whose closing region (between the fingers) holds fewer than ``min_points``
   points, or whose approach points upwards by more than ``max_approach_up_deg``, go.

Everything runs on all hands at once (NumPy): the points around each sample are
expressed once in the sample's frame, and each orientation is a 2-D rotation of
those coordinates; collision tests are interval counts per hand.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim.errors import InvalidValueError
from redsim.grasping.base import TURN_ABOUT_APPROACH
from redsim.grasping.cloud import Cloud
from redsim.grasping.corridor import Corridor, points_in_box, poses_hit_boxes, tcp_coordinates
from redsim.grasping.hand import Box, HandModel

if TYPE_CHECKING:
    from redsim.grasping.descriptors import VolumePoints

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class CandidateConfig:
    """How grasp candidates are sampled (GPD defaults where GPD has one)."""

    num_samples: int = 500
    """Points drawn from the ROI (without replacement; all of them if fewer)."""
    num_orientations: int = 8
    """Hand orientations over [-90, 90) deg about the curvature axis (GPD: 8)."""
    num_finger_placements: int = 10
    """Lateral offsets of the hand along the closing axis tried per orientation."""
    frame_neighbours: int = 20
    """Nearest points whose normals give the local frame."""
    frame_radius_m: float = 0.012
    """Only neighbours within this radius count for the local frame [m]."""
    init_bite_m: float = 0.004
    """Fingertips start this far past the sample along the approach [m]. GPD uses 1 cm;
    one voxel (4 mm) lets the fingers start above the table beside thin, flat objects
    (knife, spoon, a 9 mm handle), where a 1 cm bite would put them into the table."""
    max_deepen_m: float = 0.05
    """Largest move of the hand along the approach after placement [m]."""
    deepen_clearance_m: float = 0.003
    """Distance kept between the deepened hand and the first point it would touch [m]."""
    palm_depth_m: float = 0.03
    """Depth of the gripper body behind the finger roots checked for collision [m]."""
    min_points: int = 3
    """Collision points the closing region must hold after deepening."""
    max_approach_up_deg: float = 10.0
    """Largest upward tilt of the approach above the horizontal [deg] (no grasps from below)."""
    min_bite_m: float = 0.005
    """At the final pose, at least ``min_points`` target (ROI) points must lie this far
    behind the fingertips along the approach [m]: a hand whose fingertips only graze the
    seen surface closes past a bevelled edge or a 2 mm blade. Chosen on validation clutter
    (benchmarks/tune_gpd.py: 5 mm 48/60 vs off 42/60; 8 and 10 mm drop thin targets). 0:
    off (GPD)."""

    def __post_init__(self) -> None:
        if self.num_samples < 1 or self.num_orientations < 1:
            raise InvalidValueError(
                "CandidateConfig: num_samples and num_orientations must be >= 1"
            )
        if self.num_finger_placements < 2:
            raise InvalidValueError("CandidateConfig.num_finger_placements must be >= 2")
        if self.frame_neighbours < 3 or self.frame_radius_m <= 0:
            raise InvalidValueError("CandidateConfig: frame_neighbours >= 3, frame_radius_m > 0")
        if min(self.init_bite_m, self.max_deepen_m, self.deepen_clearance_m, self.min_bite_m) < 0:
            raise InvalidValueError("CandidateConfig: bite, deepening and clearance must be >= 0")
        if self.palm_depth_m < 0 or self.min_points < 1:
            raise InvalidValueError("CandidateConfig: palm_depth_m >= 0, min_points >= 1")


@dataclasses.dataclass
class Candidates:
    """Collision-free hands on a cloud, in the world frame."""

    world_T_tcp: NDArray[np.float64]
    """(M, 4, 4) tcp poses: z approach, y closing axis."""
    sample_index: NDArray[np.intp]
    """(M,) index into the cloud of the sample each hand came from."""
    orientation: NDArray[np.intp]
    """(M,) orientation index (0 .. num_orientations - 1)."""
    points_inside: NDArray[np.int64]
    """(M,) cloud points in the closing region."""
    num_samples: int = 0
    """Samples drawn (before any hand was rejected)."""

    def __len__(self) -> int:
        return len(self.world_T_tcp)

    def subset(self, index: NDArray[np.intp]) -> Candidates:
        return Candidates(
            self.world_T_tcp[index],
            self.sample_index[index],
            self.orientation[index],
            self.points_inside[index],
            self.num_samples,
        )

    @classmethod
    def empty(cls, num_samples: int = 0) -> Candidates:
        return cls(
            np.zeros((0, 4, 4)),
            np.zeros(0, dtype=np.intp),
            np.zeros(0, dtype=np.intp),
            np.zeros(0, dtype=np.int64),
            num_samples,
        )


def orientation_angles(num_orientations: int) -> FloatArray:
    """Approach rotations about the curvature axis [rad]: [-90, 90) deg in equal steps."""
    return -0.5 * math.pi + math.pi * np.arange(num_orientations) / num_orientations


def sample_roi(cloud: Cloud, num_samples: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """Indices of up to ``num_samples`` distinct ROI points, drawn with ``rng``, sorted."""
    roi = np.flatnonzero(cloud.roi)
    if len(roi) <= num_samples:
        return roi
    return np.sort(rng.choice(roi, size=num_samples, replace=False))


def local_frames(
    cloud: Cloud, samples: NDArray[np.intp], cfg: CandidateConfig, tree: cKDTree | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(normal, binormal, curvature axis) at each sample, each (K, 3); right-handed.

    The frame is the eigenbasis of the summed outer products of the normals within
    ``frame_radius`` (GPD's local reference frame): the normal is the dominant
    direction, oriented like the sample's own (towards the camera); the axis is the
    direction the normals vary least along; binormal = axis x normal.
    """
    tree = tree if tree is not None else cKDTree(cloud.points)
    k = min(cfg.frame_neighbours, len(cloud))
    dist, idx = tree.query(cloud.points[samples], k=k)
    dist, idx = np.asarray(dist).reshape(len(samples), k), np.asarray(idx).reshape(len(samples), k)
    weight = (dist <= cfg.frame_radius_m).astype(np.float64)
    nb = cloud.normals[idx] * weight[..., None]
    mom = np.einsum("ski,skj->sij", nb, nb)
    _, vecs = np.linalg.eigh(mom)
    normal = vecs[:, :, 2]
    axis = vecs[:, :, 0]
    flip = np.einsum("si,si->s", normal, cloud.normals[samples]) < 0
    normal[flip] *= -1.0
    binormal = np.cross(axis, normal)
    return normal, binormal, axis


def hand_rotations(
    normal: FloatArray, binormal: FloatArray, axis: FloatArray, angles: FloatArray
) -> FloatArray:
    """(K, J, 3, 3) world rotations of the tcp (columns x, y, z) for each sample and angle."""
    c, s = np.cos(angles)[None, :, None], np.sin(angles)[None, :, None]
    n, b, a = normal[:, None, :], binormal[:, None, :], axis[:, None, :]
    approach = -(c * n + s * b)
    closing = c * b - s * n
    x = np.broadcast_to(a, approach.shape)
    return np.stack([x, closing, approach], axis=-1)


def project_to_frames(
    points: FloatArray,
    origins: FloatArray,
    frames: tuple[FloatArray, FloatArray, FloatArray],
    x_range: tuple[float, float],
    max_r2: float,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.intp]]:
    """Coordinates of ``points`` in every sample frame, kept where they matter.

    ``frames`` = (normal, binormal, axis), each (K, 3); a point is kept for frame k
    when its axis coordinate is in ``x_range`` and its squared distance from the
    axis line is at most ``max_r2``. Returns (a, b, x, k): normal, binormal and
    axis coordinates and the frame index of every kept (frame, point) pair, sorted by k.
    """
    normal, binormal, axis = frames
    num_k = len(origins)
    basis = np.concatenate([normal, binormal, axis]).astype(np.float32)  # (3K, 3)
    proj = basis @ points.T.astype(np.float32)  # (3K, N): one small matrix product
    proj -= np.einsum("ki,ki->k", basis, np.tile(origins, (3, 1)).astype(np.float32))[:, None]
    a, b, x = proj[:num_k], proj[num_k : 2 * num_k], proj[2 * num_k :]
    keep = (x >= x_range[0]) & (x <= x_range[1]) & (a * a + b * b <= max_r2)
    k_idx, _ = np.nonzero(keep)
    return a[keep], b[keep], x[keep], k_idx.astype(np.intp)


@dataclasses.dataclass(frozen=True)
class _HandDims:
    """The hand's sizes as the candidate search uses them [m]."""

    ap: float
    """Aperture between the pads."""
    fw: float
    """Finger width along the closing axis."""
    hd: float
    """Hand (finger) depth along the approach."""
    hx: float
    """Half the hand height (along the curvature axis)."""
    palm_x: tuple[float, float]
    palm_y: tuple[float, float]
    """The palm box's extent across the curvature axis and the closing axis."""
    d0: float
    """Fingertip depth past the sample at placement."""
    nfp: int
    """Finger placements tried along the closing axis."""

    @property
    def step(self) -> float:
        return self.ap / self.nfp


@dataclasses.dataclass(frozen=True)
class _Slab:
    """The collision points near the hands of one orientation, in those hands' frames."""

    hand: NDArray[np.intp]
    """Hand index (sample * orientations + orientation) of each point."""
    y: NDArray[np.float32]
    """Along the closing axis."""
    z: NDArray[np.float32]
    """Along the approach axis, relative to the sample."""
    in_fingers_x: NDArray[np.bool_]
    in_palm_x: NDArray[np.bool_]


def generate_candidates(
    cloud: Cloud,
    hand: HandModel,
    rng: np.random.Generator,
    config: CandidateConfig | None = None,
    samples: NDArray[np.intp] | None = None,
) -> Candidates:
    """Collision-free, deepened hands around ROI samples of ``cloud`` (see module doc)."""
    cfg = config or CandidateConfig()
    if samples is None:
        samples = sample_roi(cloud, cfg.num_samples, rng)
    samples = np.asarray(samples, dtype=np.intp)
    if len(samples) == 0 or len(cloud) == 0:
        return Candidates.empty(len(samples))
    tree = cKDTree(cloud.points)
    normal, binormal, axis = local_frames(cloud, samples, cfg, tree)
    angles = orientation_angles(cfg.num_orientations)
    num_k, num_j = len(samples), len(angles)
    palm = hand.palm_box(cfg.palm_depth_m)
    dims = _HandDims(
        ap=hand.max_aperture_m,
        fw=hand.finger_width_m,
        hd=hand.hand_depth_m,
        hx=hand.hand_height_m / 2.0,
        palm_x=(palm.lo[0], palm.hi[0]),
        palm_y=(palm.lo[1], palm.hi[1]),  # relative to the hand centre
        d0=cfg.init_bite_m,
        nfp=cfg.num_finger_placements,
    )
    # approach directions of every hand; drop those that point upwards
    rot = hand_rotations(normal, binormal, axis, angles)  # (K, J, 3, 3)
    up_ok = rot[:, :, 2, 2] <= math.sin(math.radians(cfg.max_approach_up_deg))
    slabs = _slabs(cloud, samples, (normal, binormal, axis), angles, up_ok, dims, cfg)
    num_h = num_k * num_j
    placed, centre = _widest_free_placement(slabs, up_ok.reshape(num_h), dims, cfg)
    depth = _deepen(slabs, centre, num_h, dims, cfg)
    inside = _points_between_fingers(slabs, centre, depth, num_h, dims)
    good = np.flatnonzero(placed & (inside >= cfg.min_points))
    if len(good) == 0:
        return Candidates.empty(num_k)
    k_idx, j_idx = np.divmod(good, num_j)
    r = rot[k_idx, j_idx]  # (M, 3, 3)
    p = cloud.points[samples[k_idx]]
    tcp = (
        p + centre[good, None] * r[:, :, 1] + (depth[good, None] - hand.fingertip_z_m) * r[:, :, 2]
    )
    poses = np.zeros((len(good), 4, 4))
    poses[:, :3, :3] = r
    poses[:, :3, 3] = tcp
    poses[:, 3, 3] = 1.0
    return Candidates(poses, samples[k_idx], j_idx, inside[good], num_k)


def _slabs(
    cloud: Cloud,
    samples: NDArray[np.intp],
    frames: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    angles: NDArray[np.float64],
    up_ok: NDArray[np.bool_],
    dims: _HandDims,
    cfg: CandidateConfig,
) -> list[_Slab]:
    """The collision points a hand around each sample can reach, per orientation."""
    # in each sample's frame: x along the curvature axis (shared by all orientations),
    # (a, b) in the cutting plane
    ap, fw, hd, hx, d0 = dims.ap, dims.fw, dims.hd, dims.hx, dims.d0
    reach_y = max(ap + fw, ap / 2.0 + max(abs(dims.palm_y[0]), abs(dims.palm_y[1])))
    reach_z = max(d0 + cfg.max_deepen_m + cfg.deepen_clearance_m, hd + cfg.palm_depth_m - d0)
    x_lo, x_hi = min(dims.palm_x[0], -hx), max(dims.palm_x[1], hx)
    pa, pb, px, ps = project_to_frames(
        cloud.collision_points, cloud.points[samples], frames, (x_lo, x_hi), reach_y**2 + reach_z**2
    )
    in_fingers_x = np.abs(px) <= hx
    in_palm_x = (px >= dims.palm_x[0]) & (px <= dims.palm_x[1])
    num_j = len(angles)
    slabs = []
    for j, ang in enumerate(angles):
        keep = up_ok[ps, j]
        c, s = np.float32(math.cos(ang)), np.float32(math.sin(ang))
        a_, b_ = pa[keep], pb[keep]
        slabs.append(
            _Slab(
                hand=ps[keep] * num_j + j,
                y=c * b_ - s * a_,
                z=-(c * a_ + s * b_),
                in_fingers_x=in_fingers_x[keep],
                in_palm_x=in_palm_x[keep],
            )
        )
    return slabs


def _widest_free_placement(
    slabs: list[_Slab], up_ok: NDArray[np.bool_], dims: _HandDims, cfg: CandidateConfig
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(placed, centre): whether each hand has a collision-free placement along the closing
    axis at the initial depth, and the middle of its widest run of free placements."""
    ap, fw, hd, d0, nfp, step = dims.ap, dims.fw, dims.hd, dims.d0, dims.nfp, dims.step
    num_h = len(up_ok)
    offsets = -ap / 2.0 + (np.arange(nfp) + 0.5) * step  # hand centre along closing axis
    blocked = np.zeros(num_h * (nfp + 1), dtype=np.int64)

    def block(h: NDArray[np.intp], lo: NDArray[np.floating], hi: NDArray[np.floating]) -> None:
        """Mark offsets k with lo <= offsets[k] <= hi as blocked for hands h."""
        k0 = np.clip(np.ceil((lo + ap / 2.0) / step - 0.5), 0, nfp).astype(np.intp)
        k1 = np.clip(np.floor((hi + ap / 2.0) / step - 0.5) + 1, 0, nfp).astype(np.intp)
        ok = k1 > k0
        base = h[ok] * (nfp + 1)
        blocked[:] += np.bincount(base + k0[ok], minlength=len(blocked))
        blocked[:] -= np.bincount(base + k1[ok], minlength=len(blocked))

    palm_y0, palm_y1 = dims.palm_y
    for sl in slabs:
        h, y, z = sl.hand, sl.y, sl.z
        # placement at fingertip depth d0: fingers span [d0 - hd, d0], the palm behind
        fwin = sl.in_fingers_x & (z >= d0 - hd) & (z <= d0)
        block(h[fwin], y[fwin] - ap / 2.0 - fw, y[fwin] - ap / 2.0)  # left finger
        block(h[fwin], y[fwin] + ap / 2.0, y[fwin] + ap / 2.0 + fw)  # right finger
        pwin = sl.in_palm_x & (z >= d0 - hd - cfg.palm_depth_m) & (z < d0 - hd)
        block(h[pwin], y[pwin] - palm_y1, y[pwin] - palm_y0)
    free = np.cumsum(blocked.reshape(num_h, nfp + 1), axis=1)[:, :nfp] == 0
    free &= up_ok[:, None]
    # widest run of free placements; its middle
    run = np.zeros(num_h, dtype=np.int64)
    best_len = np.zeros(num_h, dtype=np.int64)
    best_end = np.zeros(num_h, dtype=np.int64)
    for k in range(nfp):
        run = np.where(free[:, k], run + 1, 0)
        better = run > best_len
        best_len = np.where(better, run, best_len)
        best_end = np.where(better, k, best_end)
    return best_len > 0, offsets[best_end] - (best_len - 1) * step / 2.0


def _deepen(
    slabs: list[_Slab],
    centre: NDArray[np.float64],
    num_h: int,
    dims: _HandDims,
    cfg: CandidateConfig,
) -> NDArray[np.float64]:
    """Fingertip depth past the sample of each hand: up to the first point ahead of a
    finger or the palm, less the clearance."""
    ap, fw, hd, d0 = dims.ap, dims.fw, dims.hd, dims.d0
    palm_y0, palm_y1 = dims.palm_y
    limit = np.full(num_h, d0 + cfg.max_deepen_m + cfg.deepen_clearance_m, dtype=np.float64)
    for sl in slabs:
        h, z = sl.hand, sl.z
        yc = sl.y - centre[h].astype(np.float32)
        left = (yc >= ap / 2.0) & (yc <= ap / 2.0 + fw)
        right = (yc <= -ap / 2.0) & (yc >= -ap / 2.0 - fw)
        ahead_f = sl.in_fingers_x & (left | right) & (z > d0)
        # (same dtype on both sides: numpy's fast path for ufunc.at)
        np.minimum.at(limit, h[ahead_f], z[ahead_f].astype(np.float64))
        ahead_p = sl.in_palm_x & (yc >= palm_y0) & (yc <= palm_y1) & (z + hd > d0)
        np.minimum.at(limit, h[ahead_p], (z[ahead_p] + hd).astype(np.float64))
    return np.maximum(limit - cfg.deepen_clearance_m, d0)


def _points_between_fingers(
    slabs: list[_Slab],
    centre: NDArray[np.float64],
    depth: NDArray[np.float64],
    num_h: int,
    dims: _HandDims,
) -> NDArray[np.int64]:
    """Collision points in the closing region of each deepened hand."""
    inside = np.zeros(num_h, dtype=np.int64)
    for sl in slabs:
        h, z = sl.hand, sl.z
        yc = sl.y - centre[h].astype(np.float32)
        dh = depth[h]
        m = sl.in_fingers_x & (np.abs(yc) < dims.ap / 2.0) & (z <= dh) & (z >= dh - dims.hd)
        inside += np.bincount(h[m], minlength=num_h)
    return inside


def hands_collide(
    world_T_tcp: NDArray[np.float64],
    points: FloatArray,
    hand: HandModel,
    palm_depth_m: float,
    tree: cKDTree | None = None,
) -> NDArray[np.bool_]:
    """(M,) whether any of ``points`` is inside a finger (fully open) or the palm of each hand.

    The exact test on the given points (e.g. the raw cloud), used to check the
    planner's final grasps; :func:`generate_candidates` tests the coarse cloud.
    """
    boxes = (*hand.finger_boxes(), hand.palm_box(palm_depth_m))
    return poses_hit_boxes(world_T_tcp, points, boxes, tree)


def closing_region_box(hand: HandModel) -> Box:
    """The volume between the open fingers, in the tcp frame."""
    return Box(
        (-hand.hand_height_m / 2.0, -hand.max_aperture_m / 2.0, hand.finger_root_z_m),
        (hand.hand_height_m / 2.0, hand.max_aperture_m / 2.0, hand.fingertip_z_m),
    )


def biting(
    world_T_tcp: NDArray[np.float64],
    cloud: Cloud,
    hand: HandModel,
    config: CandidateConfig,
    volume: VolumePoints | None = None,
) -> NDArray[np.bool_]:
    """(M,) hands holding ``min_points`` target voxels at least ``min_bite_m`` behind the
    fingertips (all True when the test is off).

    ``volume``: these hands' :func:`~redsim.grasping.descriptors.volume_points`; the
    tested box lies inside that volume, so its pairs are reused instead of a new search
    (the same counts: the entries near a face are re-tested in the box tests' own
    arithmetic, :meth:`~redsim.grasping.descriptors.VolumePoints.in_box`)."""
    if config.min_bite_m <= 0:
        return np.ones(len(world_T_tcp), dtype=bool)
    box = closing_region_box(hand)
    deep = Box(box.lo, (box.hi[0], box.hi[1], hand.fingertip_z_m - config.min_bite_m))
    if volume is None:
        return points_in_box(world_T_tcp, cloud.points[cloud.roi], deep) >= config.min_points
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    if volume.num_hands != len(poses):
        raise InvalidValueError(f"volume_points of {volume.num_hands} hands given for {len(poses)}")
    exact = tcp_coordinates(poses, cloud.points)
    inside = volume.in_box(deep, exact, cloud.roi[volume.point])
    return np.bincount(volume.hand[inside], minlength=len(poses)) >= config.min_points


def others_between_fingers(
    world_T_tcp: NDArray[np.float64], cloud: Cloud, hand: HandModel
) -> NDArray[np.int64]:
    """(M,) voxels of the cloud outside the ROI (other objects, the table) between the open
    fingers of each hand: what the hand would squeeze besides the target."""
    return points_in_box(world_T_tcp, cloud.points[~cloud.roi], closing_region_box(hand))


def orient(
    poses: NDArray[np.float64], blocked: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Each hand as it is, or turned 180 deg about its approach when only that way the
    body (the wrist camera is on one side) has a free way in: ``(poses, free, both)``,
    ``both`` where either turn is free (the executor may then choose)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    if blocked is None:
        ones = np.ones(len(poses), dtype=bool)
        return poses, ones, ones.copy()
    turned = poses @ TURN_ABOUT_APPROACH
    b0, b1 = blocked(poses), blocked(turned)
    out = np.where((b0 & ~b1)[:, None, None], turned, poses)
    return out, ~(b0 & b1), ~b0 & ~b1


def prefer_seen_free(
    poses: NDArray[np.float64], flip_checked: NDArray[np.bool_], corridor: Corridor | None
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Rank the grasps whose way in is seen to be free before those that cross a shadow
    (:meth:`Corridor.shadowed`, ``shadow = "prefer"``), each group in its given order.

    A grasp free both ways (``flip_checked``) whose one turn crosses a shadow is kept
    turned the other way, and the executor may no longer turn it. Returns ``(order,
    poses, flip_checked, shadowed)``, the last three already in the new order."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    flip = np.asarray(flip_checked, dtype=bool).copy()
    n = len(poses)
    if corridor is None or corridor.config.shadow != "prefer" or n == 0:
        return np.arange(n), poses, flip, np.zeros(n, dtype=bool)
    s0 = corridor.shadowed(poses)
    s1 = np.ones(n, dtype=bool)
    if flip.any():
        s1[flip] = corridor.shadowed(poses[flip] @ TURN_ABOUT_APPROACH)
    poses = poses.copy()
    turn = flip & s0 & ~s1
    poses[turn] = poses[turn] @ TURN_ABOUT_APPROACH
    flip &= ~(s0 ^ s1)
    shadowed = s0 & s1
    order = np.argsort(shadowed, kind="stable")
    return order, poses[order], flip[order], shadowed[order]


def grasp_filter(
    cloud: Cloud, hand: HandModel, corridor: Corridor | None, max_other_points: int | None
) -> Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None:
    """``blocked(poses)``: hands with too many other points between the fingers, or whose
    way in is not free (None when both tests are off)."""
    if corridor is None and max_other_points is None:
        return None

    def blocked(poses: NDArray[np.float64]) -> NDArray[np.bool_]:
        out = np.zeros(len(poses), dtype=bool)
        if max_other_points is not None:
            out |= others_between_fingers(poses, cloud, hand) > max_other_points
        if corridor is not None and not out.all():
            todo = np.flatnonzero(~out)
            out[todo] = corridor.blocked(poses[todo])
        return out

    return blocked
