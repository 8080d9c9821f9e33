"""DeepLabV3+ for semantic segmentation of RED views, with three ways to use depth.

The network follows DeepLabV3+ (Chen et al., ECCV 2018): a residual encoder whose last
stages trade stride for dilation (output stride 8), atrous spatial pyramid pooling
(ASPP: a 1x1 branch, three dilated 3x3 branches and an image-pooling branch), and a
decoder that upsamples the ASPP features and joins the stride-4 features before the
per-pixel classifier. It is sized for a CPU (about 0.4 M parameters at the default
widths) and trained from scratch: no pretrained weights can be fetched here.

``segmentation-models-pytorch`` builds the same architecture, but it imports
``torchvision`` (through ``timm``), and PyPI's torchvision wheels are linked against a
CUDA build of torch: beside the CPU build ``torch==2.13.0`` they fail at import
(``operator torchvision::nms does not exist``). The network is therefore written
here in plain PyTorch.

Depth fusions (the paper's three variants):

* ``none``: RGB only;
* ``pixel``: RGB-D, depth as a fourth input channel;
* ``feature``: a separate, half-width depth encoder whose stride-4 and stride-8
  features are concatenated with the RGB encoder's before the decoder and ASPP.

Inputs are (B, 3, H, W) RGB in [0, 1] and (B, 1, H, W) normalised depth
(:func:`normalise_depth`); output (B, classes, H, W) logits.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn
from torch.nn import functional as F

from redsim.errors import InvalidValueError

FUSIONS = ("none", "pixel", "feature")
DEPTH_CENTRE_M = 0.55
"""Depth normalisation: (z - 0.55 m) / 0.2 m; 0 (no return) maps to 0."""
DEPTH_SCALE_M = 0.2
INSTANCE_WIDTH = 32
"""Channels of the instance branch (``SegNetConfig.instance``)."""
OFFSET_SCALE_PX = 10.0
"""The offset outputs are in units of this many pixels (keeps them near 1)."""


def normalise_depth(depth_m: torch.Tensor) -> torch.Tensor:
    """Depth [m] -> network input; missing pixels (0) read 0, as the mean would."""
    return torch.where(depth_m > 0, (depth_m - DEPTH_CENTRE_M) / DEPTH_SCALE_M, 0.0)


@dataclasses.dataclass(frozen=True)
class SegNetConfig:
    """The network's shape (stored in its weights file)."""

    fusion: str = "none"
    classes: int = 18
    """Background + the 17 RED classes."""
    widths: tuple[int, int, int, int] = (16, 32, 64, 96)
    """Channels of the encoder stages at strides 4, 8, 8 (dilation 2) and 8 (dilation 4)."""
    aspp: int = 64
    """ASPP and decoder channels."""
    rates: tuple[int, int, int] = (3, 6, 9)
    """ASPP dilation rates at output stride 8 (a 30 x 40 map at 240 x 320)."""
    fine: int = 0
    """Channels of a second skip from the stem's stride-2 features (0: none, the
    DeepLabV3+ layout). With it, the stride-4 logits are upsampled to stride 2, joined
    with these features, and a separable convolution adds a correction to them (meant
    for thin parts narrower than one cell of the stride-4 map; docs/detection.md has
    what it did)."""
    instance: bool = False
    """Add Panoptic-DeepLab's instance heads (:mod:`redsim.detection.instance`): a
    centre heatmap and, per pixel, the offset to its object's centre."""

    def __post_init__(self) -> None:
        if self.fusion not in FUSIONS:
            raise InvalidValueError(
                f"unknown depth fusion {self.fusion!r}; valid: {', '.join(FUSIONS)}"
            )
        if self.classes < 2:
            raise InvalidValueError(f"classes must be >= 2, got {self.classes}")
        if self.fine < 0:
            raise InvalidValueError(f"fine (skip channels) must be >= 0, got {self.fine}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SegNetConfig:
        kwargs: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**kwargs)


def _conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    pad = dilation * (k // 2)
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class _Residual(nn.Module):
    """A basic residual block (two 3x3 convs), optionally strided or dilated."""

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1) -> None:
        super().__init__()
        self.conv1 = _conv_bn(cin, cout, 3, stride, dilation)
        self.conv2 = nn.Sequential(
            nn.Conv2d(cout, cout, 3, 1, dilation, dilation=dilation, bias=False),
            nn.BatchNorm2d(cout),
        )
        self.skip: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.skip = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.conv2(self.conv1(x)) + self.skip(x), inplace=True)


class Encoder(nn.Module):
    """Stem to stride 4, then residual stages at strides 4, 8, 8 (d2), 8 (d4)."""

    def __init__(self, cin: int, widths: tuple[int, int, int, int]) -> None:
        super().__init__()
        w0, w1, w2, w3 = widths
        self.stem = nn.Sequential(
            _conv_bn(cin, w0 // 2, 3, 2), _conv_bn(w0 // 2, w0, 3, 1), nn.MaxPool2d(3, 2, 1)
        )
        self.stage1 = _Residual(w0, w0)
        self.stage2 = _Residual(w0, w1, stride=2)
        self.stage3 = _Residual(w1, w2, dilation=2)
        self.stage4 = _Residual(w2, w3, dilation=4)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The stride-2 (the stem's first convolution), stride-4 and stride-8 features."""
        fine = self.stem[0](x)
        stem = self.stem[1](fine)
        # inference: the same max as MaxPool2d(3, 2, 1), from strided slices (about 5x
        # faster on a CPU, where max_pool2d also computes the indices)
        pooled = self.stem[2](stem) if self.training else _max_pool_3x3_s2(stem)
        low = self.stage1(pooled)
        high = self.stage4(self.stage3(self.stage2(low)))
        return fine, low, high


def _max_pool_3x3_s2(x: torch.Tensor) -> torch.Tensor:
    """``max_pool2d(x, 3, 2, 1)`` as the maximum of strided slices (max is exact, so the
    values are equal): rows first, then columns."""
    h, w = x.shape[-2:]
    ho, wo = (h - 1) // 2 + 1, (w - 1) // 2 + 1
    p = F.pad(x, (1, 1, 1, 1), value=float("-inf"))
    r = torch.maximum(p[..., 0 : 2 * ho : 2, :], p[..., 1 : 2 * ho + 1 : 2, :])
    r = torch.maximum(r, p[..., 2 : 2 * ho + 2 : 2, :])
    c = torch.maximum(r[..., 0 : 2 * wo : 2], r[..., 1 : 2 * wo + 1 : 2])
    return torch.maximum(c, r[..., 2 : 2 * wo + 2 : 2])


def _separable(cin: int, cout: int, dilation: int = 1) -> nn.Sequential:
    """Atrous separable convolution (DeepLabV3+): depthwise 3x3, then pointwise 1x1."""
    return nn.Sequential(
        nn.Conv2d(cin, cin, 3, 1, dilation, dilation=dilation, groups=cin, bias=False),
        nn.BatchNorm2d(cin),
        nn.ReLU(inplace=True),
        _conv_bn(cin, cout, 1),
    )


class ASPP(nn.Module):
    def __init__(self, cin: int, cout: int, rates: tuple[int, int, int]) -> None:
        super().__init__()
        self.branches = nn.ModuleList(
            [_conv_bn(cin, cout, 1)] + [_separable(cin, cout, dilation=r) for r in rates]
        )
        self.pool = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, cout, 1, bias=False), nn.ReLU(inplace=True)
        )
        self.project = nn.Sequential(_conv_bn(cout * 5, cout, 1), nn.Dropout(0.1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.pool(x).expand(-1, -1, x.shape[2], x.shape[3])
        return self.project(torch.cat([b(x) for b in self.branches] + [pooled], dim=1))


class DeepLabV3Plus(nn.Module):
    """DeepLabV3+ with the depth fusion of ``config.fusion``."""

    def __init__(self, config: SegNetConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or SegNetConfig()
        w = cfg.widths
        self.encoder = Encoder(4 if cfg.fusion == "pixel" else 3, w)
        fine_c, low_c, high_c = w[0] // 2, w[0], w[3]
        self.depth_encoder: Encoder | None = None
        if cfg.fusion == "feature":
            half = (w[0] // 2, w[1] // 2, w[2] // 2, w[3] // 2)
            self.depth_encoder = Encoder(1, half)  # type: ignore[arg-type]
            fine_c, low_c, high_c = fine_c + half[0] // 2, low_c + half[0], high_c + half[3]
        self.aspp = ASPP(high_c, cfg.aspp, cfg.rates)
        self.low_proj = _conv_bn(low_c, 24, 1)
        self.decoder = nn.Sequential(
            _separable(cfg.aspp + 24, cfg.aspp), _separable(cfg.aspp, cfg.aspp)
        )
        self.classifier = nn.Conv2d(cfg.aspp, cfg.classes, 1)
        self.fine_proj: nn.Module | None = None
        self.refine: nn.Module | None = None
        if cfg.fine:
            k = cfg.classes + cfg.fine
            self.fine_proj = _conv_bn(fine_c, cfg.fine, 1)
            self.refine = nn.Sequential(
                nn.Conv2d(k, k, 3, 1, 1, groups=k, bias=False),
                nn.BatchNorm2d(k),
                nn.ReLU(inplace=True),
                nn.Conv2d(k, cfg.classes, 1),
            )
        self.instance_head: nn.Module | None = None
        if cfg.instance:
            # Panoptic-DeepLab's instance branch, light: one separable conv on the decoder
            # input, then 1 centre-heatmap and 2 offset channels (rows, columns) at stride 4
            self.instance_head = nn.Sequential(
                _separable(cfg.aspp + 24, INSTANCE_WIDTH),
                _separable(INSTANCE_WIDTH, INSTANCE_WIDTH),
                nn.Conv2d(INSTANCE_WIDTH, 3, 1),
            )

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        """(B, classes, H, W) class logits."""
        return self.forward_all(rgb, depth)[0]

    def forward_all(
        self, rgb: torch.Tensor, depth: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """Class logits, and with ``config.instance`` the (B, 1, H, W) centre heatmap and
        the (B, 2, H, W) offsets [pixels of the input] to each pixel's object centre
        (else None, None)."""
        fusion = self.config.fusion
        if fusion != "none" and depth is None:
            raise InvalidValueError(f"the {fusion!r} fusion needs a depth input")
        x = torch.cat([rgb, depth], dim=1) if fusion == "pixel" and depth is not None else rgb
        fine, low, high = self.encoder(x)
        if self.depth_encoder is not None and depth is not None:
            d_fine, d_low, d_high = self.depth_encoder(depth)
            low, high = torch.cat([low, d_low], 1), torch.cat([high, d_high], 1)
            fine = torch.cat([fine, d_fine], 1)
        y = self.aspp(high)
        y = F.interpolate(y, size=low.shape[2:], mode="bilinear", align_corners=False)
        joined = torch.cat([y, self.low_proj(low)], dim=1)
        y = self.classifier(self.decoder(joined))
        if self.fine_proj is not None and self.refine is not None:
            y = F.interpolate(y, size=fine.shape[2:], mode="bilinear", align_corners=False)
            y = y + self.refine(torch.cat([y, self.fine_proj(fine)], dim=1))
        size = rgb.shape[2:]
        logits = F.interpolate(y, size=size, mode="bilinear", align_corners=False)
        if self.instance_head is None:
            return logits, None, None
        inst = F.interpolate(
            self.instance_head(joined), size=size, mode="bilinear", align_corners=False
        )
        return logits, inst[:, :1], inst[:, 1:] * OFFSET_SCALE_PX


def to_tensors(
    rgb: NDArray[np.uint8], depth_mm: NDArray[np.uint16]
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, H, W, 3) uint8 and (B, H, W) mm -> the network's (B, 3, H, W), (B, 1, H, W)."""
    x = torch.from_numpy(np.array(rgb, dtype=np.uint8)).permute(0, 3, 1, 2).float().div_(255.0)
    d = torch.from_numpy(np.asarray(depth_mm, dtype=np.float32) / 1000.0).unsqueeze(1)
    return x, normalise_depth(d)


def class_map(logits: torch.Tensor) -> torch.Tensor:
    """(..., C, H, W) logits -> (..., H, W) uint8 class ids, equal to ``argmax`` over C.

    ``argmax`` over the channel axis of a (C, H, W) tensor walks memory with a stride of
    H x W and takes 20 ms for 18 x 240 x 320 on one core; comparing the planes one by one
    (strictly greater, so the first of tied classes wins, as in ``argmax``) takes about 3
    ms. Logits must be finite."""
    best = logits[..., 0, :, :].clone()
    ids = torch.zeros(best.shape, dtype=torch.uint8)
    for c in range(1, logits.shape[-3]):
        plane = logits[..., c, :, :]
        ids[plane > best] = c
        torch.maximum(best, plane, out=best)
    return ids


def target_mask(logits: torch.Tensor, class_id: int) -> torch.Tensor:
    """(..., C, H, W) logits -> (..., H, W) bool: where class ``class_id`` wins, equal to
    ``class_map(logits) == class_id`` (ties go to the first class, as there).

    One view's target mask needs no full class map: the pixel is the target's where its
    plane beats the maximum of the planes before it and is at least the maximum of those
    after it. Running maxima only, no per-class writes: about 0.6 ms for 18 x 240 x 320
    on one core against about 5 ms for :func:`class_map`. Logits must be finite."""
    classes = logits.shape[-3]
    if not 0 <= class_id < classes:
        raise InvalidValueError(f"class id {class_id} is not in [0, {classes})")
    plane = logits[..., class_id, :, :]
    wins = torch.ones(plane.shape, dtype=torch.bool)
    for lo, hi, strict in ((0, class_id, True), (class_id + 1, classes, False)):
        if hi <= lo:
            continue
        best = logits[..., lo, :, :].clone()
        for c in range(lo + 1, hi):
            torch.maximum(best, logits[..., c, :, :], out=best)
        wins.logical_and_(plane > best if strict else plane >= best)
    return wins


def fold_batch_norms(net: nn.Module) -> nn.Module:
    """Fold every BatchNorm that follows a convolution in a ``Sequential`` into that
    convolution, in place, for inference (eval mode only: the running statistics become
    the convolution's weights and bias; the outputs agree to float rounding). Each
    folded norm becomes an ``Identity``, one pass over the feature map fewer."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    if net.training:
        raise InvalidValueError("fold the batch norms of a network in eval mode only")

    def fold(module: nn.Module) -> None:
        for child in module.children():
            if isinstance(child, nn.Sequential):
                for i in range(len(child) - 1):
                    conv, bn = child[i], child[i + 1]
                    if isinstance(conv, nn.Conv2d | nn.Conv1d) and isinstance(
                        bn, nn.BatchNorm2d | nn.BatchNorm1d
                    ):
                        child[i] = fuse_conv_bn_eval(conv, bn)  # type: ignore[arg-type]
                        child[i + 1] = nn.Identity()
            fold(child)

    fold(net)
    return net
