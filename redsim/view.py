"""One view of a scene: what a live render, a dataset record and a benchmark trial share.

A :class:`View` is the camera pose and intrinsics of one image and whichever of its
images were produced: RGB, z-depth, the modal instance mask (the visible object per
pixel) and the amodal masks (each object's full silhouette, as if it were alone),
with every object's visibility psi = |modal_i| / |amodal_i|. The renderer
(:mod:`redsim.render`) makes them, the dataset readers (:mod:`redsim.dataset`)
load them, and the benchmark's view sources hand them to detectors, policies and
planners. Arrays are (rows, columns) = (height, width).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.errors import InvalidValueError
from redsim.occlusion import Occlusion

_ARRAYS = ("rgb", "depth_m", "modal", "amodal", "visibility")


@dataclasses.dataclass
class View:
    """One view; the images that were not asked for are None."""

    world_T_cam: NDArray[np.float64]
    """Camera pose, optical frame (x right, y down, z forward) [m]."""
    intrinsics: geo.Intrinsics
    rgb: NDArray[np.uint8] | None = None
    """(H, W, 3) colour image."""
    depth_m: NDArray[np.float32] | None = None
    """(H, W) z-depth along the optical axis [m]; 0 where nothing was hit."""
    modal: NDArray[np.uint8] | None = None
    """(H, W) instance id of the visible object per pixel, 0 = background."""
    amodal: NDArray[np.bool_] | None = None
    """(N, H, W) full mask of each instance of ``instance_ids`` rendered alone."""
    instance_ids: tuple[int, ...] = ()
    """Instance id of each row of ``amodal`` / entry of ``visibility``."""
    visibility: NDArray[np.float64] | None = None
    """psi of each instance (``instance_ids`` order); computed from the masks when both
    are given, stored for dataset records."""
    occlusion: Occlusion | None = None
    """Pairwise occlusions and the back-to-front order, when known."""
    index: int | None = None
    """Grid index of the view (0..179) when it is a viewpoint of the RED grid."""
    scene_id: str | None = None
    """The dataset scene the view belongs to, for dataset records."""
    amodal_fixup_pixels: int = 0
    """Visible pixels added to amodal masks that a cropped render pass rounded away."""

    def __post_init__(self) -> None:
        if self.visibility is None and self.modal is not None and self.amodal is not None:
            self.visibility = visibility(self.modal, self.amodal, self.instance_ids)

    def need(self, name: str) -> NDArray[Any]:
        """The array field ``name`` (``rgb``, ``depth_m``, ``modal``, ``amodal`` or
        ``visibility``); an :class:`InvalidValueError` when this view lacks it."""
        if name not in _ARRAYS:
            raise InvalidValueError(f"View has no array {name!r}; valid: {', '.join(_ARRAYS)}")
        value = getattr(self, name)
        if value is None:
            raise InvalidValueError(f"this view was produced without {name!r}")
        return np.asarray(value)

    @property
    def viewpoint(self) -> geo.Viewpoint | None:
        """The grid viewpoint (elevation, azimuth) of ``index``, if any."""
        return None if self.index is None else geo.viewpoint_from_index(self.index)

    def psi(self, instance_id: int) -> float:
        """Visibility of one instance in this view."""
        if self.visibility is None:
            raise InvalidValueError("this view has no visibility (render it with both masks)")
        if instance_id not in self.instance_ids:
            raise InvalidValueError(
                f"instance {instance_id} is not in this view; valid: {list(self.instance_ids)}"
            )
        return float(self.visibility[self.instance_ids.index(instance_id)])

    @property
    def modal_counts(self) -> NDArray[np.int64]:
        """Visible pixels of each instance (``instance_ids`` order)."""
        if self.modal is None:
            raise InvalidValueError("this view was rendered without the modal mask")
        counts = np.bincount(self.modal.ravel(), minlength=max(self.instance_ids, default=0) + 1)
        return counts[list(self.instance_ids)]


def visibility(
    modal: NDArray[np.integer], amodal: NDArray[np.bool_], instance_ids: tuple[int, ...]
) -> NDArray[np.float64]:
    """psi for each instance from a modal id mask and the stacked amodal masks."""
    counts = np.bincount(modal.ravel(), minlength=max(instance_ids, default=0) + 1)
    visible = counts[list(instance_ids)].astype(np.float64)
    full = amodal.reshape(len(instance_ids), -1).sum(axis=1).astype(np.float64)
    return np.divide(visible, full, out=np.zeros_like(visible), where=full > 0)
