"""Target detection: a binary mask of the target's pixels in a view.

Detectors register in :data:`DETECTORS` (``oracle`` = the ground-truth modal mask);
learned segmenters implement the same :class:`Detector` interface.
"""

from redsim.detection.base import DETECTORS, DetectionInput, Detector, make_detector

__all__ = ["DETECTORS", "DetectionInput", "Detector", "make_detector"]
