"""Observations of a view for the viewpoint policies: the flagged point cloud and grid images.

The released code's observation of a view: the depth image unprojected with the
intrinsics at a pixel stride (every 3rd pixel), invalid depth dropped, ``N`` points
sampled (1024 by default on a CPU, 3000 in the paper), each with its camera-frame
xyz (optionally normalised) and the target flag, +1 for the target and -1 for
everything else. The CNN policies see the depth and the target mask on the same
stride grid instead.

The dataset simulator (:mod:`redsim.envs.simulator`) serves these observations
from its cache; the benchmark and the dm_control suite compute them from live
renders and detector masks with :func:`cloud_observation` and :func:`grid_images`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.errors import InvalidValueError

SAMPLINGS = ("window", "fresh")


@dataclasses.dataclass(frozen=True)
class ObservationConfig:
    """How a view becomes a point-cloud observation."""

    num_points: int = 1024
    """Points per observation (paper and released code: 3000)."""
    stride: int = 3
    """Pixel stride of the unprojection (released code: 3)."""
    normalize: bool = False
    """Centre the xyz on their mean and scale them by the largest norm (PointNet style)."""
    cache_points: int | None = None
    """Valid pixels kept per view in the cache's random permutation (>= num_points); default
    the larger of 2048 and the power of two at or above num_points."""
    sampling: str = "window"
    """How the dataset simulator draws a view's points: ``window`` (N consecutive entries
    of the cached random permutation of ``cache_points`` valid pixels: the fastest) or
    ``fresh`` (N pixels drawn anew on every step from all of the view's valid stride-grid
    pixels, as the released code does). Live observations are always fresh."""
    focus_points: int = 0
    """How many of the ``num_points`` are drawn from the target's neighbourhood (0: none,
    the released observation): uniformly from the valid stride-grid pixels of the target
    mask's bounding box grown by ``focus_margin`` of its size on each side (at least
    :data:`FOCUS_MIN_PX` grid pixels), so the target and what occludes it are seen densely
    whatever its size. They are the last ``focus_points`` rows; when the view shows no
    target pixel they stay uniform draws of the view; the simulator draws them by
    rejection (4 rounds), so in a box where few pixels have depth some stay uniform
    draws too, where the live observation draws them all from the box's valid pixels."""
    focus_margin: float = 0.5
    """Growth of the target's box on each side for the focus points, as a fraction of its
    height and width."""

    def __post_init__(self) -> None:
        if self.num_points < 1 or self.stride < 1:
            raise InvalidValueError("num_points and stride must be >= 1")
        if not 0 <= self.focus_points <= self.num_points:
            raise InvalidValueError(
                f"focus_points must be in [0, num_points={self.num_points}], "
                f"got {self.focus_points}"
            )
        if not (np.isfinite(self.focus_margin) and self.focus_margin >= 0):
            raise InvalidValueError(f"focus_margin must be >= 0, got {self.focus_margin}")
        if self.sampling not in SAMPLINGS:
            from redsim.errors import UnknownNameError

            raise UnknownNameError("point sampling", self.sampling, SAMPLINGS)
        if self.cache_points is None:
            object.__setattr__(
                self, "cache_points", max(2048, 1 << (self.num_points - 1).bit_length())
            )
        assert self.cache_points is not None
        if self.cache_points < self.num_points:
            raise InvalidValueError(
                f"cache_points ({self.cache_points}) must be >= num_points ({self.num_points})"
            )


FOCUS_MIN_PX = 4
"""The least growth of the target's box on each side for focus points [grid pixels]."""


def grid_shape(height: int, width: int, stride: int) -> tuple[int, int]:
    return (height + stride - 1) // stride, (width + stride - 1) // stride


def mask_boxes(masks: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(..., 4) half-open boxes ``(r0, r1, c0, c1)`` of (..., h, w) masks; ``(0, 0, 0, 0)``
    for an empty mask."""
    h, w = masks.shape[-2:]
    rows: NDArray[np.bool_] = np.asarray(masks.any(axis=-1))
    cols: NDArray[np.bool_] = np.asarray(masks.any(axis=-2))
    has = rows.any(axis=-1)
    box = np.stack(
        [
            rows.argmax(axis=-1),
            h - rows[..., ::-1].argmax(axis=-1),
            cols.argmax(axis=-1),
            w - cols[..., ::-1].argmax(axis=-1),
        ],
        axis=-1,
    ).astype(np.int64)
    box[~has] = 0
    return box


def focus_boxes(
    boxes: NDArray[np.integer], height: int, width: int, margin: float
) -> NDArray[np.int64]:
    """Target boxes (..., 4) grown by ``margin`` of their size on each side (at least
    :data:`FOCUS_MIN_PX`) and clipped to an (height, width) grid; empty boxes stay empty."""
    b = np.asarray(boxes, dtype=np.int64)
    r0, r1, c0, c1 = (b[..., i] for i in range(4))
    gr = np.maximum(np.ceil(margin * (r1 - r0)).astype(np.int64), FOCUS_MIN_PX)
    gc = np.maximum(np.ceil(margin * (c1 - c0)).astype(np.int64), FOCUS_MIN_PX)
    out = np.stack(
        [
            np.maximum(r0 - gr, 0),
            np.minimum(r1 + gr, height),
            np.maximum(c0 - gc, 0),
            np.minimum(c1 + gc, width),
        ],
        axis=-1,
    )
    out[(r1 <= r0) | (c1 <= c0)] = 0
    return out


def cloud_observation(
    depth_m: NDArray[np.floating],
    target_mask: NDArray[np.bool_],
    intrinsics: geo.Intrinsics,
    rng: np.random.Generator,
    observation: ObservationConfig | None = None,
) -> NDArray[np.float32]:
    """The released code's observation computed directly from one view's images.

    Unproject every ``stride``-th pixel with valid depth, flag the target's pixels
    +1 (others -1), and sample ``num_points`` of them uniformly without replacement
    (with replacement when the view has fewer valid pixels); with ``focus_points`` the
    last of them are drawn instead from the target's box (:class:`ObservationConfig`).
    This is what
    the dataset simulator (:class:`redsim.envs.simulator.EmbodiedSimulator`) serves
    from its cache; live renders and detector masks (the benchmark, the dm_control
    suite) use this function.
    """
    cfg = observation or ObservationConfig()
    s = cfg.stride
    if depth_m.shape != target_mask.shape:
        raise InvalidValueError(
            f"depth {depth_m.shape} and mask {target_mask.shape} differ in shape"
        )
    pts, rc = geo.unproject_depth(depth_m, intrinsics, stride=s)
    n = cfg.num_points
    out = np.zeros((n, 4), dtype=np.float32)
    out[:, 3] = -1.0
    if len(pts) == 0:
        return out
    pick = rng.choice(len(pts), size=n, replace=len(pts) < n)
    if cfg.focus_points:
        f = cfg.focus_points
        grid = target_mask[::s, ::s]
        gh, gw = grid.shape
        r0, r1, c0, c1 = focus_boxes(mask_boxes(grid), gh, gw, cfg.focus_margin)
        gr, gc = rc[:, 0] // s, rc[:, 1] // s
        near = np.flatnonzero((gr >= r0) & (gr < r1) & (gc >= c0) & (gc < c1))
        if len(near):  # uniform over the box's valid pixels, as the simulator draws them
            pick[n - f :] = near[rng.integers(0, len(near), size=f)]
    out[:, :3] = pts[pick]
    out[:, 3] = np.where(target_mask[rc[pick, 0], rc[pick, 1]], 1.0, -1.0)
    if cfg.normalize:
        xyz = out[:, :3]
        xyz -= xyz.mean(axis=0)
        xyz /= max(float(np.linalg.norm(xyz, axis=1).max()), 1e-6)
    return out


def grid_images(
    depth_m: NDArray[np.floating],
    target_mask: NDArray[np.bool_],
    stride: int = 3,
    rgb: NDArray[np.uint8] | None = None,
) -> dict[str, NDArray[Any]]:
    """The image observations on the stride grid (as the viewpoint envs give with
    ``images``, and with ``rgb`` its colour image, (h, w, 3) uint8, as with ``rgb``)."""
    out: dict[str, NDArray[Any]] = {
        "depth": np.asarray(depth_m[::stride, ::stride], dtype=np.float32),
        "mask": np.asarray(target_mask[::stride, ::stride], dtype=np.float32),
    }
    if rgb is not None:
        out["rgb"] = np.ascontiguousarray(rgb[::stride, ::stride, :3], dtype=np.uint8)
    return out
