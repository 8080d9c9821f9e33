"""The detector interface and the ground-truth ``oracle`` detector."""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from redsim.errors import InvalidValueError
from redsim.registry import Registry


@dataclasses.dataclass
class DetectionInput:
    """What a detector sees of a view, and which object it must find."""

    rgb: NDArray[np.uint8] | None
    """(H, W, 3) colour image, if rendered."""
    depth_m: NDArray[np.float32] | None
    """(H, W) z-depth [m]."""
    target_class: str
    """The class to find (an object name of the catalog)."""
    modal: NDArray[np.uint8] | None = None
    """Ground-truth instance mask: only the ``oracle`` detector may read it."""
    target_instance: int | None = None
    """Ground-truth instance id of the target: only for the ``oracle`` detector."""


class Detector(abc.ABC):
    """Returns a boolean (H, W) mask of the target's visible pixels."""

    name: ClassVar[str] = "detector"
    uses_ground_truth: ClassVar[bool] = False

    @abc.abstractmethod
    def detect(self, view: DetectionInput) -> NDArray[np.bool_]: ...


DETECTORS: Registry[Detector] = Registry(
    "detector", builtins=("redsim.detection.learned", "redsim.detection.instance")
)


@DETECTORS.register
class OracleDetector(Detector):
    """The ground-truth modal mask of the target instance."""

    name = "oracle"
    uses_ground_truth = True

    def detect(self, view: DetectionInput) -> NDArray[np.bool_]:
        if view.modal is None or view.target_instance is None:
            raise InvalidValueError(
                "the oracle detector needs the view's modal mask and the target instance"
            )
        return np.asarray(view.modal) == view.target_instance


def make_detector(name: str, **kwargs: Any) -> Detector:
    """Build a registered detector by name."""
    return DETECTORS.make(name, **kwargs)
