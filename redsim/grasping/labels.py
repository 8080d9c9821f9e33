"""Ground-truth grasp labels: frictionless antipodal grasps on the full object meshes.

A hand (a tcp pose at the full opening) is labelled good when, with every object's
complete visual mesh in the world frame:

* no mesh point lies inside a finger or the gripper housing (the hand is collision-free;
  the wrist camera on one side is left out, as a grasp may be run turned 180 deg);
* closing the fingers along the closing axis, each finger first meets the surface
  of the **target** (the points of the closing region within ``contact_band`` of the
  innermost reach of each finger, facing that finger): contact on both fingers;
* at least ``min_cone_share`` of each contact patch has its surface normal within
  the friction cone (half-angle ``cone_deg``, 20 deg as in GPD) of that finger's
  closing direction, and the line joining the centres of those in-cone points lies
  within both cones: the contacts are antipodal without relying on friction beyond
  the cone (a patch on an edge or a corner, where the faces meet at an angle,
  fails).

This is GPD's labelling rule applied to our objects instead of BigBIRD scans; the
surface is a dense, seeded sample of each mesh with its face normals.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim import geometry as geo
from redsim import paths
from redsim.assets import catalog
from redsim.errors import AssetError, InvalidValueError
from redsim.grasping.hand import Box, HandModel

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """The antipodal test."""

    cone_deg: float = 20.0
    """Half-angle of the friction cone [deg] (GPD: 20)."""
    contact_band_m: float = 0.001
    """Surface points within this distance of a finger's first contact form its patch [m]."""
    min_cone_share: float = 0.5
    """Share of a patch whose normals must lie inside the cone."""
    surface_spacing_m: float = 0.0025
    """Mean spacing of the surface samples of each mesh [m]."""
    surface_seed: int = 0
    """Seed of the surface sampling (same seed, same samples)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.cone_deg < 90.0:
            raise InvalidValueError(f"LabelConfig.cone_deg {self.cone_deg} must be in (0, 90)")
        if not 0.0 < self.min_cone_share <= 1.0:
            raise InvalidValueError("LabelConfig.min_cone_share must be in (0, 1]")
        if self.contact_band_m <= 0 or self.surface_spacing_m <= 0:
            raise InvalidValueError("LabelConfig: contact_band_m and surface_spacing_m must be > 0")


@dataclasses.dataclass(frozen=True)
class SurfaceSample:
    """Points and outward unit normals on an object's visual mesh, body frame."""

    points: FloatArray
    normals: FloatArray


@functools.lru_cache(maxsize=64)
def surface_sample(name: str, spacing_m: float = 0.0025, seed: int = 0) -> SurfaceSample:
    """Seeded uniform surface sample of object ``name``'s visual mesh (cached)."""
    entry = catalog.load_catalog().get(name)
    if entry is None:
        raise AssetError(f"object {name!r} is not in the catalog")
    path = paths.objects_dir() / entry.visual_mesh_path
    mesh = trimesh.load(path, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise AssetError(f"{path} is not a triangle mesh")
    return _sample_mesh(mesh, spacing_m, seed)


def _sample_mesh(mesh: trimesh.Trimesh, spacing_m: float, seed: int) -> SurfaceSample:
    """Seeded uniform surface sample with outward face normals."""
    count = int(np.clip(mesh.area / spacing_m**2, 1000, 200_000))
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    normals = np.asarray(mesh.face_normals)[faces]
    if mesh.volume < 0:  # inward winding: flip to outward
        normals = -normals
    return SurfaceSample(np.asarray(points, dtype=np.float64), normals.astype(np.float64))


@dataclasses.dataclass
class SceneSurface:
    """Every object's surface sample in the world frame, with a KD-tree."""

    points: FloatArray
    normals: FloatArray
    instance: NDArray[np.int64]
    """(N,) instance id (1..) of each point."""
    tree: cKDTree

    @classmethod
    def from_poses(
        cls,
        names: Sequence[str],
        world_T_objects: NDArray[np.float64],
        config: LabelConfig | None = None,
    ) -> SceneSurface:
        """Surfaces of objects ``names`` (instance ids 1..N) at their world poses."""
        cfg = config or LabelConfig()
        if len(names) != len(world_T_objects):
            raise InvalidValueError("one world pose per object name is needed")
        pts, nrm, inst = [], [], []
        for i, (name, pose) in enumerate(zip(names, world_T_objects, strict=True), start=1):
            s = surface_sample(name, cfg.surface_spacing_m, cfg.surface_seed)
            pts.append(geo.transform_points(pose, s.points))
            nrm.append(s.normals @ np.asarray(pose)[:3, :3].T)
            inst.append(np.full(len(s.points), i, dtype=np.int64))
        points = np.concatenate(pts)
        return cls(points, np.concatenate(nrm), np.concatenate(inst), cKDTree(points))

    @classmethod
    def from_meshes(
        cls, meshes: Sequence[trimesh.Trimesh], config: LabelConfig | None = None
    ) -> SceneSurface:
        """Surfaces of world-frame meshes (instance ids 1..N), sampled like the catalog's."""
        cfg = config or LabelConfig()
        pts, nrm, inst = [], [], []
        for i, mesh in enumerate(meshes, start=1):
            s = _sample_mesh(mesh, cfg.surface_spacing_m, cfg.surface_seed)
            pts.append(s.points)
            nrm.append(s.normals)
            inst.append(np.full(len(s.points), i, dtype=np.int64))
        points = np.concatenate(pts)
        return cls(points, np.concatenate(nrm), np.concatenate(inst), cKDTree(points))


@dataclasses.dataclass
class Labels:
    """Per-hand outcome of the antipodal test."""

    good: NDArray[np.bool_]
    """(M,) collision-free and antipodal on the target."""
    collides: NDArray[np.bool_]
    """(M,) a mesh point is inside a finger or the gripper body."""
    contacts_both: NDArray[np.bool_]
    """(M,) both fingers first meet the target."""
    width_m: FloatArray
    """(M,) distance between the two contact patches along the closing axis (NaN if none) [m]."""


def symmetric_body_boxes(hand: HandModel) -> tuple[Box, ...]:
    """The body boxes symmetric about the approach axis (the housing, not the side camera).

    The executor may run a grasp turned 180 deg about its approach (the same grasp for
    the symmetric fingers), so labels do not depend on which side the camera is on.
    """
    return tuple(
        b
        for b in hand.body_boxes
        if abs(b.lo[0] + b.hi[0]) < 1e-9 and abs(b.lo[1] + b.hi[1]) < 1e-9
    )


def _points_near_box(
    poses: NDArray[np.float64], surface: SceneSurface, box: Box
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """(hand, surface point, tcp-frame coordinates) of surface points near ``box`` of each hand.

    A ball query around the box centre, then only the points inside the box grown by
    the contact band are kept.
    """
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    centre = (lo + hi) / 2.0
    radius = float(np.linalg.norm(hi - lo) / 2.0)
    rot = poses[:, :3, :3]
    centres = np.einsum("mij,j->mi", rot, centre) + poses[:, :3, 3]
    pairs = cKDTree(centres).sparse_distance_matrix(surface.tree, radius, output_type="ndarray")
    h = pairs["i"].astype(np.intp)
    q = pairs["j"].astype(np.intp)
    local = np.einsum("nji,nj->ni", rot[h], surface.points[q] - poses[h, :3, 3])
    keep = box.contains(local)
    return h[keep], q[keep], local[keep]


def _hand_collides(
    poses: NDArray[np.float64],
    surface: SceneSurface,
    hand: HandModel,
    h: NDArray[np.intp],
    local: FloatArray,
) -> NDArray[np.bool_]:
    """Which hands touch a mesh with a finger (``local``: the points near the closing region
    in hand ``h``'s frame) or with the gripper body, or sit with a box inside an object."""
    rot = poses[:, :3, :3]
    fingers = hand.finger_boxes()
    collides = np.zeros(len(poses), dtype=bool)
    for b in fingers:
        collides[h[b.contains(local)]] = True
    # the gripper body, box by box (the symmetric part: see symmetric_body_boxes)
    body = symmetric_body_boxes(hand)
    for b in body:
        hb, _, lb = _points_near_box(poses, surface, b)
        collides[hb[b.contains(lb)]] = True
    # boxes entirely inside an object contain no surface point: test their centres
    for b in (*fingers, *body):
        centre = (np.asarray(b.lo) + np.asarray(b.hi)) / 2.0
        world = np.einsum("mij,j->mi", rot, centre) + poses[:, :3, 3]
        _, nearest = surface.tree.query(world)
        inward = np.einsum("mi,mi->m", world - surface.points[nearest], surface.normals[nearest])
        collides |= inward < 0
    return collides


def antipodal_labels(
    world_T_tcp: NDArray[np.float64],
    surface: SceneSurface,
    target: int,
    hand: HandModel,
    config: LabelConfig | None = None,
) -> Labels:
    """Label hands (at the full opening) against the full meshes (see module doc)."""
    cfg = config or LabelConfig()
    poses = np.asarray(world_T_tcp, dtype=np.float64).reshape(-1, 4, 4)
    m = len(poses)
    nan = np.full(m, np.nan)
    if m == 0:
        z = np.zeros(0, dtype=bool)
        return Labels(z, z.copy(), z.copy(), nan)
    rot = poses[:, :3, :3]
    fingers = hand.finger_boxes()
    left, right = fingers
    # the closing region and both fingers: one box, one ball query per hand
    region = Box(right.lo, left.hi)
    h, q, local = _points_near_box(poses, surface, region)
    normal = np.einsum("nji,nj->ni", rot[h], surface.normals[q])
    inst = surface.instance[q]
    collides = _hand_collides(poses, surface, hand, h, local)

    ap, hx = hand.max_aperture_m, hand.hand_height_m / 2.0
    x, y, z = local.T
    closing = (
        (np.abs(x) <= hx)
        & (z >= hand.finger_root_z_m)
        & (z <= hand.fingertip_z_m)
        & (np.abs(y) < ap / 2.0)
    )
    cos_cone = math.cos(math.radians(cfg.cone_deg))
    hc, yc, nc, ic, pc = h[closing], y[closing], normal[closing], inst[closing], local[closing]
    y_left = np.full(m, -np.inf)
    np.maximum.at(y_left, hc, yc)
    y_right = np.full(m, np.inf)
    np.minimum.at(y_right, hc, yc)

    def patch(side: float, extreme: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """(share of the patch inside the cone, centre of those points, on target) per hand."""
        facing = nc[:, 1] * side > 0
        in_band = facing & (side * (yc - extreme[hc]) >= -cfg.contact_band_m)
        hp = hc[in_band]
        count = np.bincount(hp, minlength=m).astype(np.float64)
        on_target = np.bincount(hp, weights=(ic[in_band] == target), minlength=m)
        in_cone = nc[in_band, 1] * side >= cos_cone
        share = np.bincount(hp, weights=in_cone, minlength=m).astype(np.float64)
        centre = np.stack(
            [np.bincount(hp, weights=pc[in_band, k] * in_cone, minlength=m) for k in range(3)], 1
        ).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            centre /= share[:, None]
            share /= count
        return share, centre, (count > 0) & (on_target * 2 > count)

    s_left, c_left, t_left = patch(1.0, y_left)
    s_right, c_right, t_right = patch(-1.0, y_right)
    both = t_left & t_right
    with np.errstate(invalid="ignore", divide="ignore"):
        line = c_left - c_right
        span = np.linalg.norm(line, axis=1)
        line_ok = line[:, 1] >= cos_cone * span
        good = (
            both
            & ~collides
            & (s_left >= cfg.min_cone_share)
            & (s_right >= cfg.min_cone_share)
            & line_ok
            & (span > 0)
        )
    width = np.where(both, line[:, 1], np.nan)
    return Labels(np.nan_to_num(good).astype(bool), collides, both, width)
