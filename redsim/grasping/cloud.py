"""Point-cloud preprocessing for GPD: clean, crop, voxelise, estimate normals.

The planner works in the world frame. :func:`preprocess` takes a camera-frame
cloud, its ``world_T_cam`` and a region of interest (one boolean per point) and
returns a :class:`Cloud`: voxel centroids with unit normals oriented towards the
camera and a flag for the target's voxels, plus a coarser copy of the same
surface used only for collision checks. Rows with NaN or inf are dropped before
anything else, so they never reach the normals or the descriptors.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from redsim import geometry as geo
from redsim.errors import InvalidValueError

FloatArray = NDArray[np.float64]
_DENSE_GRID_MAX_CELLS = 20_000_000  # beyond this, voxelise by sorting instead


@dataclasses.dataclass(frozen=True)
class CloudConfig:
    """How a view cloud is cleaned before sampling."""

    voxel_size_m: float = 0.004
    """Edge of the voxel grid of the cloud that is sampled and described [m]."""
    collision_voxel_size_m: float = 0.008
    """Edge of the coarser grid whose centroids the hand is checked against [m];
    smaller than a finger's 10 mm width, so a finger cannot pass between them."""
    workspace_margin_m: float = 0.13
    """The cloud is cropped to the ROI's bounding box grown by this much (a hand
    around a sample reaches about 0.128 m from it) [m]."""

    def __post_init__(self) -> None:
        if not (self.voxel_size_m > 0 and self.collision_voxel_size_m > 0):
            raise InvalidValueError("CloudConfig: voxel sizes must be positive")
        if self.workspace_margin_m < 0:
            raise InvalidValueError("CloudConfig.workspace_margin_m must be >= 0")


@dataclasses.dataclass
class Cloud:
    """A preprocessed view cloud in the world frame."""

    points: FloatArray
    """(N, 3) voxel centroids [m]."""
    normals: FloatArray
    """(N, 3) unit normals, oriented towards the camera."""
    roi: NDArray[np.bool_]
    """(N,) True for voxels of the target (half or more of their points)."""
    camera_position: FloatArray
    """(3,) camera centre in the world [m]."""
    collision_points: FloatArray
    """(Nc, 3) centroids of the coarse collision grid [m]."""

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def empty(cls, camera_position: FloatArray) -> Cloud:
        z = np.zeros((0, 3))
        return cls(z, z.copy(), np.zeros(0, dtype=bool), camera_position, z.copy())


def check_request(
    points_cam: NDArray[np.floating], roi: NDArray[np.bool_] | None
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Validate the shapes of a cloud and its ROI (one boolean per point)."""
    pts = np.asarray(points_cam, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidValueError(f"points must be an (N, 3) array, got shape {pts.shape}")
    mask = np.ones(len(pts), dtype=bool) if roi is None else np.asarray(roi)
    if mask.dtype != np.bool_ or mask.shape != (len(pts),):
        raise InvalidValueError(
            f"roi must be a boolean array with one entry per point ({len(pts)}), got "
            f"{mask.dtype} of shape {mask.shape}"
        )
    return pts, mask


def check_origins(origins_cam: NDArray[np.floating] | None, n: int) -> FloatArray | None:
    """Validate the per-point camera centres of a fused cloud ((n, 3), finite) or None."""
    if origins_cam is None:
        return None
    origins = np.asarray(origins_cam, dtype=np.float64)
    if origins.shape != (n, 3) or not np.isfinite(origins).all():
        raise InvalidValueError(
            f"origins_cam must be a finite (N, 3) array with one camera centre per point "
            f"({n}), got shape {origins.shape}"
        )
    return origins


def finite_rows(points: FloatArray) -> NDArray[np.bool_]:
    """Rows whose three coordinates are finite."""
    return np.asarray(np.isfinite(points).all(axis=1), dtype=bool)


@dataclasses.dataclass
class VoxelGrid:
    """Occupied voxels of a cloud: centroids, ROI flags and integer cell coordinates."""

    centroids: FloatArray
    """(n, 3) mean of the points in each voxel [m]."""
    roi: NDArray[np.bool_]
    """(n,) half or more of the voxel's points are in the ROI."""
    cells: NDArray[np.int64]
    """(n, 3) cell coordinates (from 0), in increasing order of their linear index."""
    origins: FloatArray | None = None
    """(n, 3) mean of the points' camera centres, when :func:`voxelize` was given them."""


def voxelize(
    points: FloatArray,
    roi: NDArray[np.bool_],
    voxel_size_m: float,
    origins: FloatArray | None = None,
) -> VoxelGrid:
    """Voxel centroids of ``points``, ordered by cell, so the input order does not matter.

    ``origins`` (one camera centre per point, for a cloud fused from several views) are
    averaged per voxel too."""
    if len(points) == 0:
        empty = None if origins is None else np.zeros((0, 3))
        return VoxelGrid(
            np.zeros((0, 3)), np.zeros(0, dtype=bool), np.zeros((0, 3), np.int64), empty
        )
    lo = points.min(axis=0)
    cells = ((points - lo) * (1.0 / voxel_size_m)).astype(np.int64)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    total = int(dims[0] * dims[1] * dims[2])
    if total <= _DENSE_GRID_MAX_CELLS:
        counts_all = np.bincount(keys, minlength=total)
        occupied = np.flatnonzero(counts_all)
        lut = np.empty(total, dtype=np.int64)
        lut[occupied] = np.arange(len(occupied))
        inverse = lut[keys]
        counts = counts_all[occupied]
    else:
        occupied, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    n = len(counts)

    def mean_per_voxel(values: FloatArray) -> FloatArray:
        sums = [np.bincount(inverse, weights=values[:, k], minlength=n) for k in range(3)]
        return np.stack(sums, axis=1) / counts[:, None]

    centroids = mean_per_voxel(points)
    mean_origins = None if origins is None else mean_per_voxel(origins)
    in_roi = np.bincount(inverse, weights=roi.astype(np.float64), minlength=n) * 2 >= counts
    cz = occupied % dims[2]
    cy = (occupied // dims[2]) % dims[1]
    cx = occupied // (dims[1] * dims[2])
    return VoxelGrid(centroids, in_roi, np.stack([cx, cy, cz], axis=1), mean_origins)


def smallest_eigenvectors(moments: FloatArray) -> FloatArray:
    """Unit eigenvectors of the smallest eigenvalue of symmetric 3x3 matrices.

    ``moments`` is (n, 6): xx, xy, xz, yy, yz, zz. Closed form (trigonometric roots of
    the characteristic polynomial, then the largest cross product of two rows of
    ``A - lambda I``); rows where that is degenerate fall back to ``numpy.linalg.eigh``.
    """
    xx, xy, xz, yy, yz, zz = moments.T
    mean = (xx + yy + zz) / 3.0
    a, b, d = xx - mean, yy - mean, zz - mean
    p2 = (a * a + b * b + d * d + 2.0 * (xy * xy + xz * xz + yz * yz)) / 6.0
    p = np.sqrt(p2)
    det = a * (b * d - yz * yz) - xy * (xy * d - yz * xz) + xz * (xy * yz - b * xz)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.arccos(np.clip(det / (2.0 * p**3), -1.0, 1.0)) / 3.0
    lam = mean + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    r0 = np.stack([xx - lam, xy, xz], axis=1)
    r1 = np.stack([xy, yy - lam, yz], axis=1)
    r2 = np.stack([xz, yz, zz - lam], axis=1)
    crosses = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)
    sq = np.einsum("nki,nki->nk", crosses, crosses)
    pick = sq.argmax(axis=1)
    vec = crosses[np.arange(len(moments)), pick]
    norm = np.sqrt(sq[np.arange(len(moments)), pick])
    bad = ~(norm > 1e-9 * p2)  # also catches NaN from an isotropic or empty neighbourhood
    vec[~bad] /= norm[~bad, None]
    if bad.any():
        m = moments[bad]
        full = np.stack(
            [
                np.stack([m[:, 0], m[:, 1], m[:, 2]], 1),
                np.stack([m[:, 1], m[:, 3], m[:, 4]], 1),
                np.stack([m[:, 2], m[:, 4], m[:, 5]], 1),
            ],
            axis=1,
        )
        vec[bad] = np.linalg.eigh(full)[1][:, :, 0]
    return vec


def grid_normals(grid: VoxelGrid, viewpoint: FloatArray) -> FloatArray:
    """Unit normals from the covariance of each voxel's occupied 3 x 3 x 3 neighbourhood.

    The neighbourhood sums are one sparse matrix product; normals point towards
    ``viewpoint`` (same frame as the centroids): one point (3,), or one per voxel (n, 3).
    A voxel seen from several cameras gets the mean of their centres: a normal on the
    side every one of them sees is on that side of their mean too.
    """
    n = len(grid.centroids)
    if n == 0:
        return np.zeros((0, 3))
    cells = grid.cells + 1  # a border of empty cells around the grid
    dims = cells.max(axis=0) + 2
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    lut = np.full(int(dims[0] * dims[1] * dims[2]), -1, dtype=np.int64)
    lut[keys] = np.arange(n)
    steps = np.array(
        [
            (i * dims[1] + j) * dims[2] + k
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
        ]
    )
    nb = lut[keys[:, None] + steps[None, :]].ravel()  # (n * 27,), -1 where empty
    rows = np.repeat(np.arange(n), len(steps))
    ok = nb >= 0
    adjacency = sparse.csr_matrix((np.ones(int(ok.sum())), (rows[ok], nb[ok])), shape=(n, n))
    p = grid.centroids - grid.centroids.mean(axis=0)
    x, y, z = p.T
    sums = adjacency @ np.stack([np.ones(n), x, y, z, x * x, x * y, x * z, y * y, y * z, z * z], 1)
    mean = sums[:, 1:4] / sums[:, :1]
    moments = sums[:, 4:] / sums[:, :1]
    for col, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        moments[:, col] -= mean[:, i] * mean[:, j]
    normals = smallest_eigenvectors(moments)
    flip = np.einsum("ni,ni->n", normals, np.asarray(viewpoint) - grid.centroids) < 0
    normals[flip] *= -1.0
    return normals


def preprocess(
    points_cam: NDArray[np.floating],
    world_T_cam: NDArray[np.floating],
    roi: NDArray[np.bool_] | None,
    config: CloudConfig | None = None,
    origins_cam: NDArray[np.floating] | None = None,
) -> Cloud:
    """Drop non-finite rows, crop to the ROI's reach, voxelise, move to the world, add normals.

    ``origins_cam`` (N, 3): the camera centre each point was seen from, in the camera
    frame of ``world_T_cam`` (a cloud fused from several views); None: every point was
    seen from this camera. Normals are oriented towards them."""
    cfg = config or CloudConfig()
    pose = geo.check_transform(world_T_cam, "world_T_cam")
    pts, mask = check_request(points_cam, roi)
    origins = check_origins(origins_cam, len(pts))
    cam_pos = pose[:3, 3].copy()
    roi_pts = pts[mask]
    roi_pts = roi_pts[finite_rows(roi_pts)]
    if len(roi_pts) == 0:
        return Cloud.empty(cam_pos)
    lo = roi_pts.min(axis=0) - cfg.workspace_margin_m
    hi = roi_pts.max(axis=0) + cfg.workspace_margin_m
    # the crop also drops NaN and inf rows: comparisons with them are False
    idx = np.flatnonzero((pts[:, 2] >= lo[2]) & (pts[:, 2] <= hi[2]))
    for k in (0, 1):
        col = pts[idx, k]
        idx = idx[(col >= lo[k]) & (col <= hi[k])]
    grid = voxelize(
        pts[idx], mask[idx], cfg.voxel_size_m, None if origins is None else origins[idx]
    )
    coarse = voxelize(grid.centroids, grid.roi, cfg.collision_voxel_size_m)
    # a single view's camera is the origin
    normals_cam = grid_normals(grid, np.zeros(3) if grid.origins is None else grid.origins)
    return Cloud(
        geo.transform_points(pose, grid.centroids),
        normals_cam @ pose[:3, :3].T,
        grid.roi,
        cam_pos,
        geo.transform_points(pose, coarse.centroids),
    )
