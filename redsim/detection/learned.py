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
from redsim.errors import InvalidValueError, RedsimError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SHIPPED = {
    "deeplab-none": "deeplab_none.pt",
    "deeplab-pixel": "deeplab_pixel.pt",
    "deeplab-feature": "deeplab_feature.pt",
}
LEARNED = "deeplab-pixel"
"""The fusion that ``learned`` stands for (the best on the validation split)."""


class SegmentationDetector(Detector):
    """A DeepLabV3+ class map; the target's mask is the pixels of its class."""

    fusion: ClassVar[str] = "none"
    weights_name: ClassVar[str] = ""

    def __init__(self, weights: str | os.PathLike[str] | None = None, threads: int = 0) -> None:
        import torch

        from redsim.training.detector import load_weights

        path = Path(weights) if weights is not None else WEIGHTS_DIR / SHIPPED[self.weights_name]
        if weights is None and not path.is_file():
            raise RedsimError(
                f"detector {self.name!r} has no shipped weights ({path} is missing); train one "
                f"with `redsim train detector --depth {self.fusion} --data DIR --out RUN` and "
                "pass weights=RUN/best.pt"
            )
        self.net, payload = load_weights(path)
        if self.net.config.fusion != self.fusion:
            raise InvalidValueError(
                f"{path} holds a {self.net.config.fusion!r}-fusion network; detector "
                f"{self.name!r} needs {self.fusion!r}"
            )
        self.resolution = tuple(payload.get("train", {}).get("resolution", (240, 320)))
        self.payload_meta = {k: v for k, v in payload.items() if k != "state_dict"}
        self.threads = threads
        self._torch = torch

    def segment(
        self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating] | None
    ) -> NDArray[np.uint8]:
        """Class id per pixel (0 = background) at the image's own size."""
        import cv2

        from redsim.training.detector import to_tensors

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
        x, d = to_tensors(small[None], mm[None])
        prev = torch.get_num_threads()
        if self.threads > 0:
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                logits = self.net(x, d)
        finally:
            if self.threads > 0:
                torch.set_num_threads(prev)
        if (h, w) != (rh, rw):
            logits = torch.nn.functional.interpolate(
                logits, size=(h, w), mode="bilinear", align_corners=False
            )
        return logits[0].argmax(0).numpy().astype(np.uint8)

    def detect(self, view: DetectionInput) -> NDArray[np.bool_]:
        from redsim.assets import catalog

        entries = catalog.load_catalog()
        entry = entries.get(view.target_class)
        if entry is None or entry.class_id >= self.net.config.classes:
            known = sorted(k for k, e in entries.items() if e.class_id < self.net.config.classes)
            raise InvalidValueError(
                f"detector {self.name!r} was trained on {self.net.config.classes - 1} classes and "
                f"cannot find {view.target_class!r}; it knows: {', '.join(known)}"
            )
        assert view.rgb is not None
        return self.segment(view.rgb, view.depth_m) == entry.class_id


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


def describe(name: str) -> dict[str, Any]:
    """What a registered learned detector is (for docs and the CLI)."""
    cls = DETECTORS.factory(name)
    return {"name": name, "fusion": getattr(cls, "fusion", None)}
