"""Reading detector weights files (writing lives with training: :mod:`redsim.training.detector`).

A weights file is one torch dict: ``format`` ``redsim-detector``, ``model``
(``deeplabv3``, ``panoptic`` or ``pointnet-seg``), ``network`` (the network config), ``state_dict``,
``train`` (the training config), ``step``, ``val`` (its validation metrics) and
``provenance`` (git commit, library versions). It is read with ``weights_only=True``.
"""

from __future__ import annotations

import os
from typing import Any

import torch

from redsim import io
from redsim.detection.pointseg import PointSegConfig, PointSegNet
from redsim.detection.segnet import DeepLabV3Plus, SegNetConfig
from redsim.errors import RedsimError

FORMAT = "redsim-detector"
FORMAT_VERSION = 1


def load_weights(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """The network of a weights file (eval mode) and the file's metadata."""
    payload = io.load_torch_payload(path, FORMAT, RedsimError, "detector weights file")
    try:
        net: torch.nn.Module
        if payload.get("model") == "pointnet-seg":
            net = PointSegNet(PointSegConfig.from_dict(payload["network"]))
        else:
            net = DeepLabV3Plus(SegNetConfig.from_dict(payload["network"]))
        net.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError) as exc:
        raise RedsimError(f"{path}: detector weights do not match their network: {exc}") from exc
    return net.eval(), payload
