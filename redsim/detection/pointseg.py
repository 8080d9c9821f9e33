"""Point-cloud segmentation: a PointNet that flags each point of the view cloud as the
target or not.

The cloud is the view's valid depth pixels at ``stride`` 2 of a 240 x 320 image,
unprojected with the camera intrinsics; each point carries its xyz (camera frame,
normalised) and its colour. The network (Qi et al., CVPR 2017, segmentation head) is
a shared per-point MLP 6-64-128-256, a max-pooled global feature, and a head
128-64-1 that sees each point's 128-channel feature, the global feature and an
embedding of the target's class, ending in one logit per point. The global feature is pooled
over ``num_points`` points drawn with a fixed seed, as in training, so a cloud of any
size gives the same statistics; the head then labels every point.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from redsim import geometry as geo
from redsim.detection.segnet import DEPTH_CENTRE_M, DEPTH_SCALE_M
from redsim.errors import InvalidValueError


@dataclasses.dataclass(frozen=True)
class PointSegConfig:
    classes: int = 18
    num_points: int = 2048
    """Points per training cloud, and the pooling subsample at inference."""
    stride: int = 2
    """Pixel stride of the cloud on the network's image (240 x 320 -> a 120 x 160 grid)."""
    embed: int = 32
    """Size of the target-class embedding."""

    def __post_init__(self) -> None:
        if self.classes < 2 or self.num_points < 16 or self.stride < 1:
            raise InvalidValueError(f"bad point-segmentation config {self}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PointSegConfig:
        return cls(**d)


def _mlp(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(cin, cout, 1, bias=False), nn.BatchNorm1d(cout), nn.ReLU(True))


class PointSegNet(nn.Module):
    """(B, N, 6) points and (B,) target class ids -> (B, N) target logits.

    The head's first layer acts on [local feature; global feature; class embedding];
    the last two are the same for every point of a cloud, so their part of the layer
    is computed once per cloud and added as a bias (the same function, a fraction of
    the cost). The class-independent features are computed once for any number of
    target classes (:meth:`features`, :meth:`head`).
    """

    def __init__(self, config: PointSegConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or PointSegConfig()
        self.f1, self.f2, self.f3 = _mlp(6, 64), _mlp(64, 128), _mlp(128, 256)
        self.embed = nn.Embedding(cfg.classes, cfg.embed)
        self.local_in = nn.Conv1d(128, 128, 1, bias=False)
        self.cloud_in = nn.Linear(256 + cfg.embed, 128)
        self.head_rest = nn.Sequential(
            nn.BatchNorm1d(128), nn.ReLU(True), _mlp(128, 64), nn.Conv1d(64, 1, 1)
        )

    def features(
        self, points: torch.Tensor, pool: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-point local features (B, 128, N) and the global feature (B, 256), max-pooled
        over ``pool`` (B, M) indices of the points (default: all of them)."""
        x = points.transpose(1, 2)
        local = self.f2(self.f1(x))
        if pool is not None:
            local_pool = torch.gather(local, 2, pool[:, None, :].expand(-1, local.shape[1], -1))
        else:
            local_pool = local
        return local, self.f3(local_pool).max(dim=2).values

    def head(self, local: torch.Tensor, glob: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(B, N) logits of target class ``target`` (B,) from :meth:`features`' output."""
        bias = self.cloud_in(torch.cat([glob, self.embed(target)], dim=1))
        return self.head_rest(self.local_in(local) + bias[:, :, None])[:, 0]

    def forward(
        self, points: torch.Tensor, target: torch.Tensor, pool: torch.Tensor | None = None
    ) -> torch.Tensor:
        local, glob = self.features(points, pool)
        return self.head(local, glob, target)


def view_cloud(
    rgb: NDArray[np.uint8], depth_m: NDArray[np.floating], stride: int
) -> tuple[NDArray[np.float32], NDArray[np.intp]]:
    """(N, 6) normalised point features and (N, 2) pixel (row, col) of the valid pixels."""
    h, w = depth_m.shape
    k = geo.D435.scaled(h, w)
    pts, rc = geo.unproject_depth(np.asarray(depth_m), k, stride=stride)
    feats = np.empty((len(pts), 6), np.float32)
    feats[:, 0:2] = pts[:, 0:2] / DEPTH_SCALE_M
    feats[:, 2] = (pts[:, 2] - DEPTH_CENTRE_M) / DEPTH_SCALE_M
    feats[:, 3:] = rgb[rc[:, 0], rc[:, 1]].astype(np.float32) / 255.0 - 0.5
    return feats, rc


POOL_SEED = 0x9001
"""Seed of the inference pooling subsample (fixed: the same view gives the same mask)."""


def predict_masks(
    net: PointSegNet,
    rgb: NDArray[np.uint8],
    depth_m: NDArray[np.floating],
    classes: list[int],
) -> list[NDArray[np.bool_]]:
    """The (H, W) target mask of each class in ``classes`` for one view at the network's
    resolution: each cloud point's flag fills its stride x stride pixel block."""
    cfg = net.config
    h, w = depth_m.shape
    feats, rc = view_cloud(rgb, depth_m, cfg.stride)
    if len(feats) == 0 or not classes:
        return [np.zeros((h, w), bool) for _ in classes]
    rng = np.random.default_rng(POOL_SEED)
    pool = rng.choice(len(feats), size=cfg.num_points, replace=len(feats) < cfg.num_points)
    k = len(classes)
    with torch.inference_mode():
        local, glob = net.features(torch.from_numpy(feats)[None], torch.from_numpy(pool)[None])
        logits = net.head(
            local.expand(k, -1, -1), glob.expand(k, -1), torch.tensor(classes, dtype=torch.int64)
        )
    flags = (logits > 0).numpy()
    out = []
    gh, gw = -(-h // cfg.stride), -(-w // cfg.stride)
    for k in range(len(classes)):
        grid = np.zeros((gh, gw), bool)
        grid[rc[:, 0] // cfg.stride, rc[:, 1] // cfg.stride] = flags[k]
        out.append(np.repeat(np.repeat(grid, cfg.stride, 0), cfg.stride, 1)[:h, :w])
    return out
