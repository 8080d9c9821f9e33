"""The GPD LeNet: grasp images in, probability of a good grasp out.

Layers as in GPD (docs/paper.md): conv 20 @ 5 x 5, max-pool 2, conv 50 @ 5 x 5,
max-pool 2, fully connected 500, fully connected 2 (ReLU after each hidden layer);
the score is the softmax probability of class 1 ("good").

A checkpoint is one ``torch.save`` file holding the weights and the settings that
made its inputs (descriptor and candidate configs, hand geometry), so a planner
rebuilt from it describes hands exactly as in training. The shipped weights live in
``redsim/grasping/weights/`` next to their model card.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from redsim.errors import AssetError, InvalidValueError
from redsim.grasping.descriptors import DescriptorConfig
from redsim.io import load_torch_payload

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "gpd_lenet.pt"
CHECKPOINT_FORMAT = 1
PRECISIONS = ("float32", "bfloat16")


class LeNet(nn.Module):
    """LeNet for ``channels`` x ``size`` x ``size`` grasp images (two logits)."""

    def __init__(self, channels: int = 12, size: int = 20) -> None:
        super().__init__()
        if size < 16:
            raise InvalidValueError(f"LeNet input size {size} must be >= 16")
        side = ((size - 4) // 2 - 4) // 2
        self.channels, self.size = channels, size
        self.features = nn.Sequential(
            nn.Conv2d(channels, 20, 5),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(20, 50, 5),
            nn.ReLU(),
            nn.MaxPool2d(2),
        )
        self.head = nn.Sequential(
            nn.Flatten(), nn.Linear(50 * side * side, 500), nn.ReLU(), nn.Linear(500, 2)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            return self.head(self.features(x))
        # inference: the same numbers, faster. Max-pooling before the ReLU equals pooling
        # after it (both are monotone), and a 2 x 2 max of strided slices is exact and
        # several times faster than max_pool2d on a CPU.
        conv1, _, _, conv2, _, _ = self.features
        x = torch.relu(_max_pool_2x2(conv1(x)))
        x = torch.relu(_max_pool_2x2(conv2(x)))
        return self.head(x)


def _max_pool_2x2(x: torch.Tensor) -> torch.Tensor:
    """``max_pool2d(x, 2)``: a trailing odd row or column is dropped, as there."""
    h, w = x.shape[-2] // 2 * 2, x.shape[-1] // 2 * 2
    rows = torch.maximum(x[..., 0:h:2, :w], x[..., 1:h:2, :w])
    return torch.maximum(rows[..., 0::2], rows[..., 1::2])


@dataclasses.dataclass
class GraspClassifier:
    """A trained LeNet with the descriptor settings of its training data."""

    net: LeNet
    descriptor: DescriptorConfig
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Training record: data, seed, command, metrics (JSON-serialisable)."""
    batch_size: int = 1024
    """Images scored per forward pass."""

    def __post_init__(self) -> None:
        self.net.eval()
        clean_subnormal_weights(self.net)

    def score(self, images: NDArray[np.float32], precision: str = "float32") -> NDArray[np.float64]:
        """Probability of a good grasp for each (C, S, S) image; deterministic.

        ``precision``: ``float32``, or ``bfloat16`` (autocast: scores move by up to about
        1e-2, and it is only faster on CPUs with native bf16 arithmetic).
        """
        if precision not in PRECISIONS:
            raise InvalidValueError(
                f"classifier precision {precision!r}: allowed {', '.join(PRECISIONS)}"
            )
        x = np.ascontiguousarray(images, dtype=np.float32)
        expected = (
            self.descriptor.channels,
            self.descriptor.image_size,
            self.descriptor.image_size,
        )
        if x.ndim != 4 or x.shape[1:] != expected:
            raise InvalidValueError(f"images must be (M, {expected}), got {x.shape}")
        out = np.empty(len(x), dtype=np.float64)
        autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bfloat16")
        with torch.inference_mode(), autocast:
            for i in range(0, len(x), self.batch_size):
                logits = self.net(torch.from_numpy(x[i : i + self.batch_size]))
                out[i : i + len(logits)] = torch.softmax(logits.double(), dim=1)[:, 1].numpy()
        return out

    def save(self, path: str | Path) -> Path:
        """Write a checkpoint (atomically) and return its path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "format": CHECKPOINT_FORMAT,
            "state_dict": self.net.state_dict(),
            "channels": self.net.channels,
            "size": self.net.size,
            "descriptor": dataclasses.asdict(self.descriptor),
            "meta_json": json.dumps(self.meta, sort_keys=True),
        }
        buf = io.BytesIO()
        torch.save(payload, buf)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(buf.getvalue())
        tmp.replace(path)
        return path


def clean_subnormal_weights(net: nn.Module) -> int:
    """Set the parameters below float32's smallest normal number to zero; returns how many.

    Training leaves thousands of weights in the subnormal range (the shipped LeNet had
    22,062, most of them in the first fully connected layer). They change no score
    (each contributes less than 1e-38), but on CPUs without fast subnormal arithmetic
    (measured on an Intel Xeon) they put every multiply with them on the slow path:
    the LeNet ran 2.8 times slower.
    """
    tiny = torch.finfo(torch.float32).tiny
    cleaned = 0
    with torch.no_grad():
        for param in net.parameters():
            sub = (param.abs() < tiny) & (param != 0)
            cleaned += int(sub.sum())
            param[sub] = 0.0
    return cleaned


def load_classifier(path: str | Path | None = None) -> GraspClassifier:
    """Load a checkpoint (default: the shipped weights); raises :class:`AssetError`.

    Files are read once per process (keyed by path, size and modification time).
    """
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not path.is_file():
        raise AssetError(
            f"GPD weights {path} are missing; train them with `redsim train gpd --out {path}`"
        )
    stat = path.stat()
    return _load_cached(str(path.resolve()), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _load_cached(name: str, size: int, mtime_ns: int) -> GraspClassifier:
    path = Path(name)
    payload = load_torch_payload(
        path,
        CHECKPOINT_FORMAT,
        AssetError,
        "GPD checkpoint",
        missing=f"GPD weights {path} are missing; train them with `redsim train gpd --out {path}`",
    )
    try:
        descriptor = DescriptorConfig(**payload["descriptor"])
        net = LeNet(int(payload["channels"]), int(payload["size"]))
        net.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError, InvalidValueError) as exc:
        raise AssetError(f"GPD checkpoint {path} is malformed: {exc}") from exc
    if net.channels != descriptor.channels or net.size != descriptor.image_size:
        raise AssetError(f"GPD checkpoint {path}: network and descriptor sizes disagree")
    try:
        meta = json.loads(payload.get("meta_json", "{}"))
    except (TypeError, json.JSONDecodeError) as exc:
        raise AssetError(f"GPD checkpoint {path} has a malformed record: {exc}") from exc
    return GraspClassifier(net, descriptor, meta)
