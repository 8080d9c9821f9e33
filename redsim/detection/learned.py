"""Learned target detectors: a semantic segmenter's class map, cut to the target's class.

Registered names: ``deeplab-none``, ``deeplab-pixel`` and ``deeplab-feature`` (the
three depth fusions of :mod:`redsim.detection.segnet`), and ``learned``, the shipped
best of them. Each loads its shipped weights (``redsim/detection/weights``) unless
given ``weights=PATH`` (a ``best.pt`` of ``redsim train detector``). The detector sees
the RGB image and the depth image only, never the ground truth.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from redsim.detection.base import DETECTORS, DetectionInput, Detector
from redsim.detection.segnet import DeepLabV3Plus, class_map, fold_batch_norms, target_mask
from redsim.errors import InvalidValueError, RedsimError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SHIPPED = {
    "deeplab-none": "deeplab_none.pt",
    "deeplab-pixel": "deeplab_pixel.pt",
    "deeplab-feature": "deeplab_feature.pt",
    "pointnet-seg": "pointnet_seg.pt",
    "panoptic-deeplab": "panoptic_deeplab.pt",
}
LEARNED = "deeplab-feature"
"""The fusion that ``learned`` stands for (the best on the validation split)."""


class SegmentationDetector(Detector):
    """A DeepLabV3+ class map; the target's mask is the pixels of its class."""

    fusion: ClassVar[str] = "none"
    weights_name: ClassVar[str] = ""

    def __init__(self, weights: str | os.PathLike[str] | None = None, threads: int = 0) -> None:
        import torch

        from redsim.detection.checkpoint import load_weights

        path = _shipped_or(self.weights_name, self.fusion, weights)
        self.net, payload = load_weights(path)
        if not isinstance(self.net, DeepLabV3Plus) or self.net.config.fusion != self.fusion:
            held = payload.get("model", "deeplabv3")
            if isinstance(self.net, DeepLabV3Plus):
                held += f" with depth fusion {self.net.config.fusion!r}"
            raise InvalidValueError(
                f"{path} holds a {held} network; detector {self.name!r} needs a deeplabv3 "
                f"network with depth fusion {self.fusion!r}"
            )
        fold_batch_norms(self.net)  # inference only: one pass fewer per conv
        self.resolution = tuple(payload.get("train", {}).get("resolution", (240, 320)))
        self.payload_meta = {k: v for k, v in payload.items() if k != "state_dict"}
        self.threads = threads
        self._torch = torch

    def _outputs(
        self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating] | None
    ) -> tuple[Any, Any, Any]:
        """The network's outputs (``forward_all``) for one view, at its resolution."""
        import cv2

        from redsim.detection.segnet import to_tensors

        torch = self._torch
        if rgb is None:
            raise InvalidValueError(f"detector {self.name!r} needs the RGB image")
        if self.fusion != "none" and depth_m is None:
            raise InvalidValueError(f"detector {self.name!r} needs the depth image")
        h, w = rgb.shape[:2]
        rh, rw = self.resolution
        small = (
            rgb if (h, w) == (rh, rw) else cv2.resize(rgb, (rw, rh), interpolation=cv2.INTER_AREA)
        )
        if depth_m is None:
            mm = np.zeros((rh, rw), np.uint16)
        else:
            mm = np.rint(np.asarray(depth_m) * 1000.0).clip(0, 65535).astype(np.uint16)
            if mm.shape != (rh, rw):
                mm = cv2.resize(mm, (rw, rh), interpolation=cv2.INTER_NEAREST)
        x, d = to_tensors(np.asarray(small, np.uint8)[None], mm[None])
        prev = torch.get_num_threads()
        if self.threads > 0:
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                return self.net.forward_all(x, d)  # type: ignore[no-any-return]
        finally:
            if self.threads > 0:
                torch.set_num_threads(prev)

    def segment(
        self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating] | None
    ) -> NDArray[np.uint8]:
        """Class id per pixel (0 = background) at the image's own size."""
        import cv2

        logits = self._outputs(rgb, depth_m)[0]
        classes = class_map(logits[0]).numpy()
        h, w = rgb.shape[:2]
        if (h, w) != tuple(self.resolution):  # the class map, not the logit planes, is resized
            classes = cv2.resize(classes, (w, h), interpolation=cv2.INTER_NEAREST)
        return classes

    def class_regions(
        self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating] | None
    ) -> tuple[NDArray[np.uint8], list[Any]]:
        """One forward pass: the class map and its classes read as instances (each
        class's pixels one object, scored by the mean probability of its class:
        :func:`~redsim.detection.instance.class_region_instances`), both at the image's
        own size. How a semantic segmenter is scored for COCO AP."""
        import cv2

        from redsim.detection.instance import class_region_instances

        logits = self._outputs(rgb, depth_m)[0][0]
        classes = class_map(logits).numpy()
        found = class_region_instances(classes, logits)
        h, w = rgb.shape[:2]
        if (h, w) != tuple(self.resolution):
            classes = cv2.resize(classes, (w, h), interpolation=cv2.INTER_NEAREST)
            for inst in found:
                inst.mask = classes == inst.class_id
            found = [inst for inst in found if inst.mask.any()]
        return classes, found

    def detect(self, view: DetectionInput) -> NDArray[np.bool_]:
        class_id = _class_id(view.target_class, self.net.config.classes, self.name)
        if view.rgb is None:
            raise InvalidValueError(f"detector {self.name!r} needs the RGB image")
        import cv2

        # the target's pixels of the class map (segment), without building the whole map
        mask = target_mask(self._outputs(view.rgb, view.depth_m)[0][0], class_id).numpy()
        h, w = view.rgb.shape[:2]
        if (h, w) != tuple(self.resolution):  # nearest, as segment resizes the class map
            mask = cv2.resize(mask.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        return mask


def weights_path(name: str, weights: str | os.PathLike[str] | None = None) -> Path:
    """The weights file detector ``name`` loads (``weights`` if given, else the shipped)."""
    if weights is not None:
        return Path(weights)
    cls = DETECTORS.factory(name)
    return WEIGHTS_DIR / SHIPPED[getattr(cls, "weights_name", "") or name]


def _shipped_or(name: str, fusion: str, weights: str | os.PathLike[str] | None) -> Path:
    """:func:`weights_path`, with a clear error when shipped weights are missing."""
    path = weights_path(name, weights)
    if weights is None and not path.is_file():
        model = {
            "pointnet-seg": "pointnet-seg",
            "panoptic-deeplab": "panoptic --depth feature",
        }.get(name, f"deeplabv3 --depth {fusion}")
        raise RedsimError(
            f"detector {name!r} has no shipped weights ({path} is missing); train one with "
            f"`redsim train detector --model {model} --data DIR --out RUN` and pass "
            "weights=RUN/best.pt"
        )
    return path


@DETECTORS.register
class PointSegDetector(Detector):
    """PointNet point-cloud segmentation: the view cloud's target points, as pixels."""

    name = "pointnet-seg"

    def __init__(self, weights: str | os.PathLike[str] | None = None) -> None:
        from redsim.detection.checkpoint import load_weights
        from redsim.detection.pointseg import PointSegNet

        path = _shipped_or(self.name, "none", weights)
        self.net, payload = load_weights(path)
        if not isinstance(self.net, PointSegNet):
            raise InvalidValueError(
                f"{path} holds a {payload.get('model')!r} network, not pointnet-seg"
            )
        self.resolution = tuple(payload.get("train", {}).get("resolution", (240, 320)))

    def detect(self, view: DetectionInput) -> NDArray[np.bool_]:
        import cv2

        from redsim.detection.pointseg import predict_masks

        if view.rgb is None or view.depth_m is None:
            raise InvalidValueError("detector 'pointnet-seg' needs the RGB and depth images")
        class_id = _class_id(view.target_class, self.net.config.classes, self.name)
        h, w = view.depth_m.shape
        rh, rw = self.resolution
        rgb: Any = view.rgb
        depth: Any = np.asarray(view.depth_m, np.float32)
        if (h, w) != (rh, rw):
            rgb = cv2.resize(rgb, (rw, rh), interpolation=cv2.INTER_AREA)
            depth = cv2.resize(depth, (rw, rh), interpolation=cv2.INTER_NEAREST)
        mask = predict_masks(self.net, rgb, depth, [class_id])[0]
        if (h, w) != (rh, rw):
            mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        return mask


def _class_id(target_class: str, classes: int, name: str) -> int:
    from redsim.assets import catalog

    entries = catalog.load_catalog()
    entry = entries.get(target_class)
    if entry is None or entry.class_id >= classes:
        known = sorted(k for k, e in entries.items() if e.class_id < classes)
        raise InvalidValueError(
            f"detector {name!r} was trained on {classes - 1} classes and cannot find "
            f"{target_class!r}; it knows: {', '.join(known)}"
        )
    return int(entry.class_id)


def _detector_class(
    name: str, fusion: str, weights_name: str, doc: str
) -> type[SegmentationDetector]:
    cls = type(
        name.replace("-", "_").title().replace("_", "") + "Detector",
        (SegmentationDetector,),
        {"name": name, "fusion": fusion, "weights_name": weights_name, "__doc__": doc},
    )
    return DETECTORS.register(cls)


for _fusion in ("none", "pixel", "feature"):
    _detector_class(
        f"deeplab-{_fusion}",
        _fusion,
        f"deeplab-{_fusion}",
        f"DeepLabV3+ with depth fusion {_fusion!r}.",
    )
_detector_class(
    "learned", LEARNED.split("-", 1)[1], LEARNED, f"The shipped best detector ({LEARNED})."
)
