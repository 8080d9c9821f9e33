"""The motion corridor of a grasp: is the path the executor takes to it free in the cloud?

A grasp is reached the way :func:`redsim.control.executor.execute` moves
(``ExecutionSettings``): down from above to the pre-grasp, ``pregrasp_distance_m``
back along the approach axis, then straight along the approach to the grasp. A
hand whose fingers are clear at the grasp can still sweep through a neighbour on
the way in, and the wrist camera and housing, which GPD's own collision test does
not model, can hit one at the grasp itself. Those were most of the
``collision_before_grasp`` failures of the benchmark's clutter trials.

:func:`corridor_collides` checks, against the observed cloud of the whole view
(not only the target's neighbourhood: the corridor reaches 30 cm and more):

1. the **approach**: the fingers and every collision box of the gripper body,
   swept exactly along the approach axis from the pre-grasp to the grasp (in the
   tcp frame a sweep along ``z`` is a box grown along ``-z``);
2. the **descent**: the whole hand at the pre-grasp raised by ``step_m`` steps along
   the world ``+z`` up to the executor's hover height, ``hover_height_m`` above the
   support (``rise_m`` above the pre-grasp when no support is seen), sampled: a side
   grasp's pre-grasp is reached by coming straight down beside the clutter;
3. the **support**: no corner of the hand, at the grasp or anywhere on the
   approach, may go below the supporting surface. Its height is the densest
   ``support_bin_m`` slab of the view's non-target points at or below the target's
   lowest point (the turntable top; the world's support is horizontal). This one
   also covers what the camera did not see: a finger placed in the shadow of a
   neighbour, where the cloud has no point of the table to collide with.

4. optionally the **shadows** (``shadow_m`` > 0): the space just behind another
   object's seen surface, along the camera ray, is taken as solid; ``shadow =
   "prefer"`` ranks grasps whose way in crosses it after the others, ``"block"``
   drops them. Off by default: on validation clutter it did not pay (benchmarks/
   RESULTS.md, ``gpd_shadow``).

Only what the camera saw can be checked (and the support below it, and the shadows
when asked); the rest of the arm is left to the executor's IK and contact monitor.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim import geometry as geo
from redsim.errors import InvalidValueError
from redsim.grasping.base import PlanRequest
from redsim.grasping.cloud import check_origins, check_request, finite_rows, voxelize
from redsim.grasping.hand import Box, HandModel

FloatArray = NDArray[np.float64]
SHADOW_MODES = ("prefer", "block")


@dataclasses.dataclass(frozen=True)
class CorridorConfig:
    """The corridor checked in front of each grasp (0 lengths switch parts off)."""

    approach_m: float = 0.10
    """Approach length: the executor's ``ExecutionSettings.pregrasp_distance_m`` [m]."""
    rise_m: float = 0.10
    """How far above the pre-grasp the descent is checked when no support is seen [m]."""
    hover_height_m: float = 0.30
    """With a support, the descent is checked up to this height above it: the executor's
    ``ExecutionSettings.hover_height_m`` [m]."""
    step_m: float = 0.01
    """Sampling step of the descent [m]."""
    margin_m: float = 0.35
    """The view's points within this distance of the target's box are checked [m]."""
    voxel_size_m: float = 0.008
    """Voxel size of the corridor cloud [m]."""
    pad_m: float = 0.005
    """Clearance kept from other objects' points [m]: a voxel centroid lies up to half a
    voxel off the surface, and the objects' convex collision pieces stand out of their
    visual surface in concave places. The target's own points are checked exactly.
    (4 mm voxels with a 1 cm pad blocked more collisions but left so few grasps that
    fewer trials succeeded in a 25-trial comparison.)"""
    support: bool = True
    """Keep the hand above the estimated supporting surface."""
    support_bin_m: float = 0.004
    """Slab thickness of the support-height histogram [m]."""
    support_min_points: int = 30
    """Voxels the densest slab needs to count as the support (else: no support test)."""
    support_radius_m: float = 0.06
    """The support is looked for within this distance of the target's footprint (box in
    world x, y) [m]."""
    shadow_m: float = 0.0
    """What the camera could not see just behind another object's surface is taken as
    solid to this depth along the camera ray [m] (0: only seen points are solid). A
    neighbour's seen face is the front of a body that goes on behind it, and a hand that
    sweeps through the unseen part hits that body."""
    shadow: str = "prefer"
    """What a way in through such a shadow costs: ``prefer`` ranks those grasps after the
    ones whose way in is seen to be free (:meth:`Corridor.shadowed`), ``block`` drops
    them like a seen collision."""

    def __post_init__(self) -> None:
        if self.shadow not in SHADOW_MODES:
            raise InvalidValueError(
                f"CorridorConfig.shadow {self.shadow!r}: allowed {', '.join(SHADOW_MODES)}"
            )
        if self.support_bin_m <= 0 or self.support_min_points < 1:
            raise InvalidValueError("CorridorConfig: support_bin_m > 0, support_min_points >= 1")
        if min(self.approach_m, self.rise_m, self.margin_m, self.pad_m, self.shadow_m) < 0:
            raise InvalidValueError("CorridorConfig: lengths and margin must be >= 0")
        if self.step_m <= 0 or self.voxel_size_m <= 0:
            raise InvalidValueError("CorridorConfig: step_m and voxel_size_m must be > 0")

    @property
    def enabled(self) -> bool:
        return self.approach_m > 0 or self.rise_m > 0 or self.support


def corridor_cloud(
    points_cam: NDArray[np.floating],
    world_T_cam: NDArray[np.floating],
    roi: NDArray[np.bool_] | None,
    config: CorridorConfig,
    origins_cam: NDArray[np.floating] | None = None,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """World voxel centroids (n, 3) of the view within ``margin_m`` of the ROI's box (in
    the camera frame), which of them are the target's, and the world camera centre each
    was seen from (``origins_cam``, in the camera frame; None: the camera's own)."""
    pts, mask = check_request(points_cam, roi)
    origins = check_origins(origins_cam, len(pts))
    roi_pts = pts[mask]
    roi_pts = roi_pts[finite_rows(roi_pts)]
    if len(roi_pts) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool), np.zeros((0, 3))
    lo = roi_pts.min(axis=0) - config.margin_m
    hi = roi_pts.max(axis=0) + config.margin_m
    # the crop also drops NaN and inf rows: comparisons with them are False
    idx = np.flatnonzero((pts[:, 2] >= lo[2]) & (pts[:, 2] <= hi[2]))
    for k in (0, 1):
        col = pts[idx, k]
        idx = idx[(col >= lo[k]) & (col <= hi[k])]
    grid = voxelize(
        pts[idx], mask[idx], config.voxel_size_m, None if origins is None else origins[idx]
    )
    pose = np.asarray(world_T_cam, dtype=np.float64)
    world = geo.transform_points(pose, grid.centroids)
    if grid.origins is None:
        eyes = np.broadcast_to(pose[:3, 3], world.shape).copy()
    else:
        eyes = geo.transform_points(pose, grid.origins)
    return world, grid.roi, eyes


def shadow_points(
    points: FloatArray, eyes: FloatArray, depth_m: float, step_m: float
) -> FloatArray:
    """Points that fill the space up to ``depth_m`` behind each of ``points`` as seen from
    its camera centre ``eyes`` (same frame): sampled every half ``step_m`` along the ray,
    then one per ``step_m`` voxel. Each seen surface point is the front of a solid: the
    hand must not pass just behind it, where the camera could not tell whether it was
    free."""
    steps = math.floor(2.0 * depth_m / step_m + 1e-9)
    if steps < 1 or len(points) == 0:
        return np.zeros((0, 3))
    ray = points - eyes
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
    offsets = 0.5 * step_m * np.arange(1, steps + 1)
    behind = (points[None] + offsets[:, None, None] * ray[None]).reshape(-1, 3)
    return voxelize(behind, np.zeros(len(behind), dtype=bool), step_m).centroids


def support_height(
    points: FloatArray, roi: NDArray[np.bool_], config: CorridorConfig
) -> float | None:
    """Height [m] of the surface the target stands on, or None when none is seen.

    The densest ``support_bin_m`` slab (then the mean height of its points) of the
    non-target points around the target's footprint (``support_radius_m``) no higher
    than one slab above the target's lowest point.
    """
    if not roi.any():
        return None
    target = points[roi]
    floor = float(target[:, 2].min()) + config.support_bin_m
    lo = target[:, :2].min(axis=0) - config.support_radius_m
    hi = target[:, :2].max(axis=0) + config.support_radius_m
    near = ~roi & np.all((points[:, :2] >= lo) & (points[:, :2] <= hi), axis=1)
    z = points[near, 2]
    z = z[z <= floor]
    if len(z) < config.support_min_points:
        return None
    bins = np.floor((z - z.min()) / config.support_bin_m).astype(np.int64)
    counts = np.bincount(bins)
    best = int(np.argmax(counts))
    if counts[best] < config.support_min_points:
        return None
    return float(z[bins == best].mean())


def lowest_point(world_T_tcp: FloatArray, boxes: tuple[Box, ...]) -> FloatArray:
    """(M,) world height of the lowest corner of the tcp-frame ``boxes`` at each pose (a
    box is above a horizontal plane when all its corners are)."""
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    corners = np.array(
        [
            [x, y, z]
            for b in boxes
            for x in (b.lo[0], b.hi[0])
            for y in (b.lo[1], b.hi[1])
            for z in (b.lo[2], b.hi[2])
        ]
    )
    heights = np.einsum("kj,mj->mk", corners, poses[:, 2, :3]) + poses[:, 2, 3:4]
    return np.asarray(heights.min(axis=1), dtype=np.float64)


def below_support(
    world_T_tcp: FloatArray,
    boxes: tuple[Box, ...],
    support_z: float,
) -> NDArray[np.bool_]:
    """(M,) whether a corner of one of the tcp-frame ``boxes`` at each pose is below
    ``support_z``."""
    return np.asarray(lowest_point(world_T_tcp, boxes) < support_z, dtype=bool)


TILE_ASPECT = 3.0
""":func:`box_pairs` cuts a box into tiles about this many times its thinnest side long
(by default: only boxes with a side 3 times the thinnest are cut; each tile costs a
search of its own)."""
MAX_TILES_PER_SIDE = 8
"""Tiles along one side at most (a flat box would otherwise become a grid of thousands)."""


def box_pairs(
    poses: FloatArray,
    box: Box,
    tree: cKDTree,
    local: Callable[[NDArray[np.intp], NDArray[np.intp]], tuple[FloatArray, ...]],
    aspect: float | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """(pose, point) index pairs with the point inside the tcp-frame ``box`` at the pose,
    and the point's (n, 3) tcp-frame coordinates.

    ``tree`` holds the points; ``local(h, j)`` returns the tcp-frame x, y and z of points
    ``j`` at poses ``h``. The box is cut into tiles about ``aspect`` times its thinnest
    side long (``TILE_ASPECT``); the points within each tile's circumscribed ball are
    transformed and tested. A long, thin box (a finger, a swept approach) so fetches
    several times fewer points than its own ball holds. A point inside the box is kept
    once, by the tile whose half-open cell its coordinates fall in, so the result is the
    same set of pairs whatever the tiling (its order is not specified), provided
    ``local`` gives a pair the same coordinates whichever other pairs it is asked with
    (elementwise arithmetic, as both users here). The balls are a hair larger than the
    tiles, so points on a corner are not lost to rounding.
    """
    lo, hi = np.asarray(box.lo, dtype=np.float64), np.asarray(box.hi, dtype=np.float64)
    extent = hi - lo
    if len(poses) == 0 or np.any(extent < 0):
        return np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, 3))
    side = max(
        float(extent.min()) * (TILE_ASPECT if aspect is None else aspect),
        float(extent.max()) / MAX_TILES_PER_SIDE,
        1e-9,
    )
    cells = [max(round(float(e) / side), 1) for e in extent]
    step = extent / np.asarray(cells)
    radius = float(np.linalg.norm(step) / 2.0) * (1.0 + 1e-9) + 1e-12
    # cell k of axis a: [edges[a][k], edges[a][k + 1]), the last one closed at hi
    edges = [[*(lo[a] + k * step[a] for k in range(cells[a])), hi[a]] for a in range(3)]
    rot = poses[:, :3, :3]
    parts_h, parts_j, parts_l = [], [], []
    for cell in np.ndindex(*cells):
        centre = lo + (np.asarray(cell) + 0.5) * step
        centres = np.einsum("mij,j->mi", rot, centre) + poses[:, :3, 3]
        pairs = cKDTree(centres).sparse_distance_matrix(tree, radius, output_type="ndarray")
        h = pairs["i"].astype(np.intp)
        j = pairs["j"].astype(np.intp)
        xyz = local(h, j)
        keep = np.ones(len(h), dtype=bool)
        for a, k in enumerate(cell):
            c = xyz[a]
            keep &= c >= edges[a][k]
            keep &= (c <= hi[a]) if k == cells[a] - 1 else (c < edges[a][k + 1])
        parts_h.append(h[keep])
        parts_j.append(j[keep])
        parts_l.append(np.stack([c[keep] for c in xyz], axis=1))
    return np.concatenate(parts_h), np.concatenate(parts_j), np.concatenate(parts_l)


def tcp_coordinates(
    poses: FloatArray, points: FloatArray
) -> Callable[[NDArray[np.intp], NDArray[np.intp]], tuple[FloatArray, ...]]:
    """``local(h, j)``: the x, y and z of ``points[j]`` in the frames ``poses[h]``.

    The arithmetic of every box test (the products sum in the order of
    ``einsum("nji,nj->ni", rot, diff)``), so two box tests of one pair always agree.
    :func:`~redsim.grasping.descriptors.volume_points` rounds differently (by at most a
    few 1e-17 m) and re-tests the entries near a face with this one."""
    # row m: hand m's x, y and z axes in world coordinates, one after the other
    axes = np.ascontiguousarray(poses[:, :3, :3].transpose(0, 2, 1).reshape(-1, 9))
    origin = np.ascontiguousarray(poses[:, :3, 3])

    def local(h: NDArray[np.intp], j: NDArray[np.intp]) -> tuple[FloatArray, ...]:
        d = (points[j] - origin[h]).T.copy()
        a = axes[h].T.copy()
        return tuple(d[0] * a[3 * k] + d[1] * a[3 * k + 1] + d[2] * a[3 * k + 2] for k in range(3))

    return local


def _box_hits(
    poses: FloatArray, points: FloatArray, box: Box, tree: cKDTree
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(pose, point) index pairs with the point inside the tcp-frame ``box`` at the pose."""
    h, j, _ = box_pairs(poses, box, tree, tcp_coordinates(poses, points))
    return h, j


def poses_hit_boxes(
    world_T_tcp: FloatArray,
    points: FloatArray,
    boxes: tuple[Box, ...],
    tree: cKDTree | None = None,
) -> NDArray[np.bool_]:
    """(M,) whether any of ``points`` (world) lies inside one of the tcp-frame ``boxes``
    placed at each pose."""
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    out = np.zeros(len(poses), dtype=bool)
    if len(poses) == 0 or len(points) == 0:
        return out
    tree = tree if tree is not None else cKDTree(points)
    for box in boxes:
        todo = np.flatnonzero(~out)
        if len(todo) == 0:
            break
        h, _ = _box_hits(poses[todo], points, box, tree)
        out[todo[h]] = True
    return out


def points_in_box(
    world_T_tcp: FloatArray, points: FloatArray, box: Box, tree: cKDTree | None = None
) -> NDArray[np.int64]:
    """(M,) how many of ``points`` lie inside the tcp-frame ``box`` at each pose."""
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    if len(poses) == 0 or len(points) == 0:
        return np.zeros(len(poses), dtype=np.int64)
    h, _ = _box_hits(poses, points, box, tree if tree is not None else cKDTree(points))
    return np.bincount(h, minlength=len(poses)).astype(np.int64)


def lift_above_support(
    world_T_tcp: FloatArray,
    hand: HandModel,
    support_z: float,
    clearance_m: float,
    min_down: float = 0.3,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Back each hand out along its approach until no corner of it is within
    ``clearance_m`` of the support; (moved poses, which could be moved).

    A hand that reaches below the support (a finger placed where the view saw no
    table, in a neighbour's shadow) is retracted along its approach axis; one whose
    approach points down less than ``min_down`` (cosine with world -z) cannot be.
    """
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    lowest = lowest_point(poses, (*hand.finger_boxes(), *hand.body_boxes))
    need = support_z + clearance_m - lowest
    down = -poses[:, 2, 2]
    ok = (need <= 0) | (down >= min_down)
    back = np.where((need > 0) & ok, need / np.maximum(down, min_down), 0.0)
    moved = poses.copy()
    moved[:, :3, 3] -= back[:, None] * poses[:, :3, 2]
    return moved, np.asarray(ok, dtype=bool)


def _grow(box: Box, pad_m: float, back_m: float = 0.0) -> Box:
    """``box`` grown by ``pad_m`` sideways and behind, and by ``back_m`` more along ``-z``.

    Not ahead (``+z``): the hand never moves past the grasp, and what lies just ahead of
    the fingertips is the support (tested on its own) or, ahead of the palm, the closing
    region (the neighbour rule)."""
    return Box(
        (box.lo[0] - pad_m, box.lo[1] - pad_m, box.lo[2] - back_m - pad_m),
        (box.hi[0] + pad_m, box.hi[1] + pad_m, box.hi[2]),
    )


def corridor_collides(
    world_T_tcp: FloatArray,
    points: FloatArray,
    hand: HandModel,
    config: CorridorConfig,
    target: NDArray[np.bool_] | None = None,
    support_z: float | None = None,
    trees: tuple[cKDTree | None, cKDTree | None] | None = None,
) -> NDArray[np.bool_]:
    """(M,) whether the approach or the descent of each grasp meets a point of ``points``
    (the ``target`` ones exactly, the others with ``pad_m`` to spare), or the hand goes
    below ``support_z`` (None: no support test). ``trees``: KD-trees of the other and
    the target points, if already built."""
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    out = np.zeros(len(poses), dtype=bool)
    if len(poses) == 0 or not config.enabled:
        return out
    solid = (*hand.finger_boxes(), *hand.body_boxes)
    swept = tuple(_grow(b, 0.0, config.approach_m) for b in solid)
    if config.support and support_z is not None:
        out |= below_support(poses, swept, support_z)
    is_target = np.zeros(len(points), bool) if target is None else np.asarray(target, bool)
    groups = []
    for k, (sel, pad) in enumerate(((~is_target, config.pad_m), (is_target, 0.0))):
        pts = points[sel]
        if len(pts):
            tree = trees[k] if trees is not None and trees[k] is not None else cKDTree(pts)
            groups.append((pts, tree, pad))

    if config.approach_m > 0:
        todo = np.flatnonzero(~out)
        for pts, tree, pad in groups:
            grown = tuple(_grow(b, pad, config.approach_m) for b in solid)
            out[todo[poses_hit_boxes(poses[todo], pts, grown, tree)]] = True
    if config.rise_m > 0:
        pre = poses.copy()
        pre[:, :3, 3] -= config.approach_m * poses[:, :3, 2]
        if support_z is not None and config.support:
            rise = np.maximum(support_z + config.hover_height_m - pre[:, 2, 3], 0.0)
        else:
            rise = np.full(len(poses), config.rise_m)
        todo = np.flatnonzero(~out & (rise > 0))
        for pts, _, pad in groups:
            if len(todo) == 0:
                break
            flat = cKDTree(pts[:, :2])
            for box in solid:
                hit_now = _descent_hits(
                    pre[todo], rise[todo], config.step_m, pts, _grow(box, pad), flat
                )
                out[todo[hit_now]] = True
                todo = todo[~hit_now]
                if len(todo) == 0:
                    break
    return out


def _descent_hits(
    pre: FloatArray,
    rise: FloatArray,
    step_m: float,
    points: FloatArray,
    box: Box,
    flat_tree: cKDTree,
) -> NDArray[np.bool_]:
    """(M,) whether a point lies in the tcp-frame ``box`` of a hand raised from each
    pre-grasp ``pre`` along world +z by ``step_m``, ``2 step_m``, ... and last by the
    pose's ``rise`` (the executor's descent, sampled as in :func:`corridor_collides`).

    The points near each vertical column are found at once (``flat_tree``: a KD-tree of
    the points' world x, y); for each, the offsets at which it is in the box form one
    interval (the box moves along a fixed direction in its own frame), which is then
    checked for a sampled offset."""
    n = len(pre)
    out = np.zeros(n, dtype=bool)
    if n == 0 or len(points) == 0:
        return out
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    rot = pre[:, :3, :3]
    centres = np.einsum("mij,j->mi", rot, (lo + hi) / 2.0) + pre[:, :3, 3]
    radius = float(np.linalg.norm(hi - lo) / 2.0)
    pairs = cKDTree(centres[:, :2]).sparse_distance_matrix(flat_tree, radius, output_type="ndarray")
    h = pairs["i"].astype(np.intp)
    j = pairs["j"].astype(np.intp)
    z = points[j, 2]
    near = (z >= centres[h, 2] - radius) & (z <= centres[h, 2] + rise[h] + radius)
    h, j = h[near], j[near]
    local = np.einsum("nji,nj->ni", rot[h], points[j] - pre[h, :3, 3])
    up = rot[h, 2, :]  # world +z in the hand frame: local(offset) = local - offset * up
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (local - hi) / up
        tb = (local - lo) / up
    inside_now = (local >= lo) & (local <= hi)
    moving = up != 0
    o_min = np.max(np.where(moving, np.minimum(ta, tb), np.where(inside_now, -np.inf, np.inf)), 1)
    o_max = np.min(np.where(moving, np.maximum(ta, tb), np.where(inside_now, np.inf, -np.inf)), 1)
    # the offsets sampled for pose m: k step_m for k = 1 .. K_m - 1, then rise_m
    k_max = math.ceil(float(rise.max(initial=0.0)) / step_m - 1e-9)
    ks = np.arange(1, k_max + 1)
    count = ((ks[None, :] - 1) * step_m < rise[:, None]).sum(axis=1)
    last = np.minimum(count * step_m, rise)
    k_lo = np.maximum(np.ceil(o_min / step_m), 1.0)
    k_hi = np.minimum(np.floor(o_max / step_m), count[h] - 1.0)
    hit = (k_lo <= k_hi) | ((o_min <= last[h]) & (last[h] <= o_max))
    out[h[hit & (count[h] > 0)]] = True
    return out


@dataclasses.dataclass
class Corridor:
    """The corridor test of one request: its cloud, support height and settings.

    ``points`` are the seen voxels (``roi``: the target's), ``shadow`` the points assumed
    solid behind the other objects' seen surfaces (``shadow_m``; empty when off)."""

    points: FloatArray
    roi: NDArray[np.bool_]
    support_z: float | None
    hand: HandModel
    config: CorridorConfig
    trees: tuple[cKDTree | None, cKDTree | None] = (None, None)
    shadow: FloatArray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    shadow_tree: cKDTree | None = None

    @classmethod
    def from_request(
        cls, request: PlanRequest, hand: HandModel, config: CorridorConfig
    ) -> Corridor:
        points, roi, eyes = corridor_cloud(
            request.points_cam, request.world_T_cam, request.roi, config, request.origins_cam
        )
        support_z = support_height(points, roi, config) if config.support else None
        trees = tuple(cKDTree(points[m]) if m.any() else None for m in (~roi, roi))
        shadow = np.zeros((0, 3))
        if config.shadow_m > 0:
            # The support's own shadow is under it, where the support test already keeps
            # the hand out.
            casts = ~roi
            if support_z is not None:
                casts &= points[:, 2] > support_z + config.support_bin_m
            shadow = shadow_points(points[casts], eyes[casts], config.shadow_m, config.voxel_size_m)
        shadow_tree = cKDTree(shadow) if len(shadow) else None
        return cls(points, roi, support_z, hand, config, trees, shadow, shadow_tree)  # type: ignore[arg-type]

    def _crosses_shadow(self, poses: FloatArray) -> NDArray[np.bool_]:
        """:func:`corridor_collides` against the shadow points alone."""
        return corridor_collides(
            poses,
            self.shadow,
            self.hand,
            self.config,
            None,
            self.support_z,
            (self.shadow_tree, None),
        )

    def blocked(self, poses: FloatArray) -> NDArray[np.bool_]:
        """(M,) grasps whose way in is not free (see :func:`corridor_collides`); with
        ``shadow = "block"``, also those whose way in crosses a shadow."""
        out = corridor_collides(
            poses, self.points, self.hand, self.config, self.roi, self.support_z, self.trees
        )
        if self.config.shadow == "block" and len(self.shadow) and not out.all():
            todo = np.flatnonzero(~out)
            out[todo] = self._crosses_shadow(np.asarray(poses).reshape(-1, 4, 4)[todo])
        return out

    def shadowed(self, poses: FloatArray) -> NDArray[np.bool_]:
        """(M,) grasps whose way in crosses the unseen space behind another object (all
        False when ``shadow_m`` is 0)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(self.shadow) == 0 or len(poses) == 0:
            return np.zeros(len(poses), dtype=bool)
        return self._crosses_shadow(poses)

    def lift(self, poses: FloatArray, clearance_m: float) -> tuple[FloatArray, NDArray[np.bool_]]:
        """:func:`lift_above_support` (unchanged poses when no support was found)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if self.support_z is None or not self.config.support:
            return poses, np.ones(len(poses), dtype=bool)
        return lift_above_support(poses, self.hand, self.support_z, clearance_m)


def corridor_check(
    request: PlanRequest, hand: HandModel, config: CorridorConfig
) -> Corridor | None:
    """The request's :class:`Corridor` (None: the corridor test is off)."""
    return Corridor.from_request(request, hand, config) if config.enabled else None
