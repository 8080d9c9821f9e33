"""Actor-critic networks for the viewpoint MDP: PointNet on the view cloud, CNN on images.

Both map an observation batch to action logits (redsim encoding, 5 actions) and a
state value, optionally through an LSTM cell (the released code's 1024-unit cell
after the global feature). Each comes in a CPU-friendly default size and the
paper's size (docs/paper.md, "Policies"):

* PointNet: a shared per-point MLP, symmetric pooling over the points, then two MLP
  heads (policy and value). Paper: point MLP 64-64-64-128-1024, max-pool, heads of
  512 and 256 units. Released (``size="released"``): the input transform net
  (T-Net), point MLP 64-128-1024, max-pool, heads 512-256 (with ``lstm_hidden=1024``
  the released code's LSTM cell; ``redsim train viewpoint --size released --lstm 1024``). Default: point MLP 32-64-128 on the xyz, the target flag and
  the xyz relative to the visible target's centroid, max+mean pooling, heads 128-64.
* CNN on depth + target-mask images (the stride-3 grid, resized to a fixed size):
  paper conv 64@10x10, 64@5x5, 32@3x3, 16@3x3 then fc 4096, 2048, 1024 (strides 4, 2,
  1, 1: the paper gives none); default conv 32, 32, 16, 8 with the same kernels on a
  96 x 128 input, fc 256, 128. Released (``size="released"``): the paper's layers with
  the released code's strides 3, 2, 2, 2 on RGB + target mask at the full 160 x 214
  grid. Any CNN can read either input pair (:attr:`CNNConfig.inputs`).

A network's settings are a frozen dataclass (:class:`PointNetConfig`,
:class:`CNNConfig`) that serialises to a dict; checkpoints store it and
:func:`build_network` rebuilds the module from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypedDict

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn
from torch.nn import functional as F

from redsim.envs.rewards import GRASP, NUM_ACTIONS
from redsim.errors import InvalidValueError, UnknownNameError

POOLINGS = ("max", "max+mean")
KINDS = ("pointnet", "cnn")
SIZES = ("default", "paper", "released")

Hidden = tuple[torch.Tensor, torch.Tensor]

# Fixed input scaling of camera-frame coordinates (the camera is 0.5 m from the turntable).
_CLOUD_CENTRE_M = torch.tensor([0.0, 0.0, 0.5])
_CLOUD_SCALE_M = 0.1
_TARGET_SCALE_M = 0.05


class SimulatorInputs(TypedDict):
    """What a network asks of the simulator's observations (keyword arguments of
    :meth:`redsim.envs.simulator.EmbodiedSimulator.observe_batch` and fields of
    :class:`redsim.envs.ViewpointTaskConfig`)."""

    images: bool
    """The depth and target-mask grid images."""
    target_stats: bool
    """The target mask's statistics (:func:`target_statistics`)."""
    rgb: bool
    """The RGB grid image."""


@dataclasses.dataclass(frozen=True)
class PointNetConfig:
    """A PointNet actor-critic."""

    point_channels: tuple[int, ...] = (32, 64, 128)
    """Widths of the shared per-point MLP (paper: 64, 64, 64, 128, 1024)."""
    pooling: str = "max+mean"
    """``max`` (PointNet, the paper) or ``max+mean`` (also counts: the mean sees how much
    of the cloud is target)."""
    target_centred: bool = True
    """Also feed each point's xyz relative to the centroid of the visible target points
    [m] (paper: False, the 4 raw channels only)."""
    head_hidden: tuple[int, ...] = (128, 64)
    """Hidden widths of the policy MLP and of the value MLP (paper: 512, 256)."""
    lstm_hidden: int = 0
    """Units of an LSTM cell after the global feature; 0: none (released code: 1024)."""
    input_transform: bool = False
    """PointNet's input transform net (T-Net, "STN3d" in the released code): a small
    PointNet predicts a 3 x 3 matrix, initialised to the identity, that multiplies the
    xyz before the point MLP."""
    crop_size: int = 0
    """Side of a target crop seen by a small CNN beside the PointNet (0: none): the depth
    and target-mask images sampled at ``crop_size`` x ``crop_size`` over the target mask's
    box grown by half its size on each side (:func:`target_crops`). A network with a crop
    reads the grid images as well as the points."""
    crop_channels: tuple[int, ...] = (16, 32, 64)
    """Widths of the crop CNN's 3 x 3 convolutions (each but the last followed by a 2 x 2
    max-pool; the last is max-pooled over the crop)."""
    target_stats: bool = False
    """Also feed :data:`NUM_TARGET_STATS` statistics of the target mask in the depth and
    target-mask grid images (:func:`target_statistics`: its area, and which share of its
    outline borders the image edge, pixels without depth, or a surface in front of it), a
    direct cue of occlusion that a few hundred sampled points carry only faintly. Such a
    network reads the grid images as well as the points."""

    kind = "pointnet"

    def __post_init__(self) -> None:
        _check_widths("point_channels", self.point_channels)
        _check_widths("crop_channels", self.crop_channels)
        if self.crop_size < 0 or 0 < self.crop_size < 1 << len(self.crop_channels):
            raise InvalidValueError(
                f"crop_size must be 0 (no crop) or >= {1 << len(self.crop_channels)} for "
                f"{len(self.crop_channels)} convolutions, got {self.crop_size}"
            )
        _check_widths("head_hidden", self.head_hidden, allow_empty=True)
        if self.pooling not in POOLINGS:
            raise UnknownNameError("pooling", self.pooling, POOLINGS)
        if self.lstm_hidden < 0:
            raise InvalidValueError(f"lstm_hidden must be >= 0, got {self.lstm_hidden}")

    @property
    def uses_images(self) -> bool:
        """Whether a live observation must hold the depth and target-mask grid images."""
        return self.crop_size > 0 or self.target_stats

    @property
    def uses_rgb(self) -> bool:
        """Whether a live observation must hold the RGB grid image (never, for PointNet)."""
        return False

    @property
    def simulator_inputs(self) -> SimulatorInputs:
        """The ``images`` and ``target_stats`` switches of the simulator observations this
        network reads: the statistics come from the simulator's table, so the images
        are asked for only for a crop."""
        return SimulatorInputs(images=self.crop_size > 0, target_stats=self.target_stats, rgb=False)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **_fields(self)}


CNN_INPUTS = ("depth+mask", "rgb+mask")
"""The image pairs a CNN can read: depth [m] or RGB, each with the target mask."""


@dataclasses.dataclass(frozen=True)
class CNNConfig:
    """A CNN actor-critic on the target-mask image and the depth or the RGB image."""

    input_hw: tuple[int, int] = (96, 128)
    """Images are area-resized to this (rows, columns) first (paper: the 160 x 214 grid
    of a 480 x 640 view at stride 3)."""
    conv_channels: tuple[int, ...] = (32, 32, 16, 8)
    """Filters per convolution (paper: 64, 64, 32, 16)."""
    conv_kernels: tuple[int, ...] = (10, 5, 3, 3)
    conv_strides: tuple[int, ...] = (4, 2, 1, 1)
    fc_hidden: tuple[int, ...] = (256, 128)
    """Shared fully connected layers after the convolutions (paper: 4096, 2048, 1024)."""
    head_hidden: tuple[int, ...] = ()
    """Hidden widths of the policy and value heads after the shared layers."""
    lstm_hidden: int = 0
    """Units of an LSTM cell after the shared layers; 0: none."""
    inputs: str = "depth+mask"
    """The images it reads (:data:`CNN_INPUTS`): ``depth+mask`` (2 channels: depth,
    target mask) or ``rgb+mask`` (4 channels: R, G, B, target mask; the released
    code's CNN input)."""

    kind = "cnn"

    def __post_init__(self) -> None:
        _check_widths("conv_channels", self.conv_channels)
        _check_widths("conv_kernels", self.conv_kernels)
        _check_widths("conv_strides", self.conv_strides)
        _check_widths("fc_hidden", self.fc_hidden, allow_empty=True)
        _check_widths("head_hidden", self.head_hidden, allow_empty=True)
        _check_widths("input_hw", self.input_hw)
        if not len(self.conv_channels) == len(self.conv_kernels) == len(self.conv_strides):
            raise InvalidValueError("conv_channels, conv_kernels and conv_strides differ in length")
        if len(self.input_hw) != 2:
            raise InvalidValueError(f"input_hw must be (rows, columns), got {self.input_hw}")
        h, w = self.conv_output_hw()
        if h < 1 or w < 1:
            raise InvalidValueError(f"input_hw {self.input_hw} is too small for the convolutions")
        if self.lstm_hidden < 0:
            raise InvalidValueError(f"lstm_hidden must be >= 0, got {self.lstm_hidden}")
        if self.inputs not in CNN_INPUTS:
            raise UnknownNameError("CNN inputs", self.inputs, CNN_INPUTS)

    @property
    def uses_images(self) -> bool:
        """Whether a live observation must hold the depth and target-mask grid images."""
        return True

    @property
    def uses_rgb(self) -> bool:
        """Whether a live observation must hold the RGB grid image (``rgb``)."""
        return self.inputs == "rgb+mask"

    @property
    def in_channels(self) -> int:
        return 4 if self.uses_rgb else 2

    @property
    def simulator_inputs(self) -> SimulatorInputs:
        """The ``images``, ``target_stats`` and ``rgb`` switches of the simulator
        observations this network reads (the images give the target mask)."""
        return SimulatorInputs(images=True, target_stats=False, rgb=self.uses_rgb)

    def conv_output_hw(self) -> tuple[int, int]:
        h, w = self.input_hw
        for k, s in zip(self.conv_kernels, self.conv_strides, strict=True):
            h, w = (h - k) // s + 1, (w - k) // s + 1
        return h, w

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **_fields(self)}


NetworkConfig = PointNetConfig | CNNConfig


def _fields(cfg: Any) -> dict[str, Any]:
    return {
        f.name: list(v) if isinstance(v := getattr(cfg, f.name), tuple) else v
        for f in dataclasses.fields(cfg)
    }


def _check_widths(name: str, values: tuple[int, ...], allow_empty: bool = False) -> None:
    if (not values and not allow_empty) or any(int(v) < 1 for v in values):
        raise InvalidValueError(f"{name} must be positive integers, got {values}")


def network_config(
    kind: str,
    size: str = "default",
    lstm_hidden: int | None = None,
    crop_size: int = 0,
    target_stats: bool = False,
    cnn_inputs: str = "",
) -> NetworkConfig:
    """The preset of ``kind`` (``pointnet``, ``cnn``) and ``size`` (``default``, ``paper``,
    ``released``), with a target crop of ``crop_size`` (PointNet only; 0: none), the
    target-mask statistics (``target_stats``, PointNet only) and the CNN's images
    (``cnn_inputs``, one of :data:`CNN_INPUTS`; empty: the size's, ``rgb+mask`` for the
    released CNN and ``depth+mask`` otherwise)."""
    if kind not in KINDS:
        raise UnknownNameError("network kind", kind, KINDS)
    if size not in SIZES:
        raise UnknownNameError("network size", size, SIZES)
    if cnn_inputs and kind != "cnn":
        raise InvalidValueError(
            f"cnn_inputs={cnn_inputs!r} is for CNN networks; a PointNet reads the points"
        )
    if cnn_inputs and cnn_inputs not in CNN_INPUTS:
        raise UnknownNameError("CNN inputs", cnn_inputs, CNN_INPUTS)
    cfg: NetworkConfig
    if kind == "pointnet":
        if size == "paper":
            cfg = PointNetConfig(
                point_channels=(64, 64, 64, 128, 1024),
                pooling="max",
                target_centred=False,
                head_hidden=(512, 256),
            )
        elif size == "released":  # the released code: STN3d, 64-128-1024 (+ its LSTM 1024)
            cfg = PointNetConfig(
                point_channels=(64, 128, 1024),
                pooling="max",
                target_centred=False,
                head_hidden=(512, 256),
                input_transform=True,
            )
        else:
            cfg = PointNetConfig()
    elif size == "released":  # the paper's layers, the released strides, RGB + mask
        cfg = CNNConfig(
            input_hw=(160, 214),
            conv_channels=(64, 64, 32, 16),
            conv_strides=(3, 2, 2, 2),
            fc_hidden=(4096, 2048, 1024),
            inputs=cnn_inputs or "rgb+mask",
        )
    else:
        cfg = (
            CNNConfig(
                input_hw=(160, 214),
                conv_channels=(64, 64, 32, 16),
                fc_hidden=(4096, 2048, 1024),
            )
            if size == "paper"
            else CNNConfig()
        )
        if cnn_inputs:
            cfg = dataclasses.replace(cfg, inputs=cnn_inputs)
    if lstm_hidden is not None:
        cfg = dataclasses.replace(cfg, lstm_hidden=lstm_hidden)
    if crop_size:
        if not isinstance(cfg, PointNetConfig):
            raise InvalidValueError(
                "a target crop is for PointNet networks (the CNN sees the images)"
            )
        cfg = dataclasses.replace(cfg, crop_size=crop_size)
    if target_stats:
        if not isinstance(cfg, PointNetConfig):
            raise InvalidValueError(
                "target statistics are for PointNet networks (the CNN sees the images)"
            )
        cfg = dataclasses.replace(cfg, target_stats=True)
    return cfg


def config_from_dict(data: Mapping[str, Any]) -> NetworkConfig:
    """Rebuild a network config from :meth:`to_dict` output."""
    data = dict(data)
    kind = data.pop("kind", None)
    cls: type[PointNetConfig] | type[CNNConfig]
    if kind == "pointnet":
        cls = PointNetConfig
    elif kind == "cnn":
        cls = CNNConfig
    else:
        raise UnknownNameError("network kind", kind, KINDS)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise InvalidValueError(
            f"unknown {kind} network settings {unknown}; valid: {sorted(names)}"
        )
    kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**kwargs)


def _mlp(sizes: list[int], final_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if final_activation or i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Common tail: optional LSTM, then a policy head (logits) and a value head."""

    config: NetworkConfig

    def __init__(self, feature_dim: int, head_hidden: tuple[int, ...], lstm_hidden: int) -> None:
        super().__init__()
        self.lstm = nn.LSTMCell(feature_dim, lstm_hidden) if lstm_hidden else None
        d = lstm_hidden or feature_dim
        self.policy_head = _mlp([d, *head_hidden, NUM_ACTIONS], final_activation=False)
        self.value_head = _mlp([d, *head_hidden, 1], final_activation=False)
        # small policy outputs: a near-uniform start (as in most A2C implementations)
        last = self.policy_head[-1]
        assert isinstance(last, nn.Linear)
        nn.init.normal_(last.weight, std=0.01)
        nn.init.zeros_(last.bias)

    @property
    def recurrent(self) -> bool:
        return self.lstm is not None

    def initial_state(self, batch: int) -> Hidden | None:
        """Zero LSTM state for ``batch`` episodes (``None`` without an LSTM)."""
        if self.lstm is None:
            return None
        z = torch.zeros(batch, self.lstm.hidden_size)
        return z, z.clone()

    def features(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        raise NotImplementedError

    @property
    def trunk_dim(self) -> int:
        """Width of the trunk's output (what the heads read)."""
        first = self.value_head[0]
        assert isinstance(first, nn.Linear)
        return first.in_features

    def trunk(
        self, obs: Mapping[str, torch.Tensor], state: Hidden | None = None
    ) -> tuple[torch.Tensor, Hidden | None]:
        """The features the heads read (after the LSTM, if any) and the next LSTM state."""
        x = self.features(obs)
        if self.lstm is not None:
            if state is None:
                state = self.initial_state(x.shape[0])
            h, c = self.lstm(x, state)
            state, x = (h, c), h
        return x, state

    def sequence_trunk(
        self, obs: Mapping[str, torch.Tensor], lengths: torch.Tensor
    ) -> torch.Tensor:
        """The trunk over whole episodes from a zero state, for training on sequences.

        ``obs`` holds the observations of ``len(lengths)`` episodes back to back (episode
        0's steps in order, then episode 1's, ...; ``lengths.sum()`` rows); returns the
        trunk's output at each of those rows, as stepping :meth:`trunk` through each
        episode would give it. A feed-forward network reads each row alone."""
        x = self.features(obs)
        if self.lstm is None:
            return x
        k, longest = len(lengths), int(lengths.max())
        valid = torch.arange(longest)[None, :] < lengths[:, None]  # (k, T), episode-major
        steps = x.new_zeros(k, longest, x.shape[-1])
        steps[valid] = x
        state = self.initial_state(k)
        out = []
        for t in range(longest):  # rows past an episode's end are computed and dropped
            state = self.lstm(steps[:, t], state)
            out.append(state[0])
        return torch.stack(out, dim=1)[valid]

    def forward(
        self, obs: Mapping[str, torch.Tensor], state: Hidden | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, Hidden | None]:
        """Logits (B, 5), values (B,) and the next LSTM state."""
        x, state = self.trunk(obs, state)
        return self.policy_head(x), self.value_head(x).squeeze(-1), state


class PointNetActorCritic(ActorCritic):
    """PointNet backbone (shared point MLP + symmetric pooling) with policy and value MLPs."""

    config: PointNetConfig

    def __init__(self, config: PointNetConfig) -> None:
        in_ch = 7 if config.target_centred else 4
        pooled = config.point_channels[-1] * (2 if config.pooling == "max+mean" else 1)
        crop_dim = config.crop_channels[-1] + 4 if config.crop_size else 0
        stats_dim = NUM_TARGET_STATS if config.target_stats else 0
        super().__init__(pooled + crop_dim + stats_dim, config.head_hidden, config.lstm_hidden)
        self.config = config
        self.point_mlp = _mlp([in_ch, *config.point_channels], final_activation=True)
        self.crop_cnn: nn.Sequential | None = None
        if config.crop_size:
            layers: list[nn.Module] = []
            c_in = len(CROP_CHANNELS)
            for i, c in enumerate(config.crop_channels):
                layers += [nn.Conv2d(c_in, c, 3, padding=1), nn.ReLU()]
                layers.append(
                    nn.MaxPool2d(2)
                    if i < len(config.crop_channels) - 1
                    else nn.AdaptiveMaxPool2d(1)
                )
                c_in = c
            self.crop_cnn = nn.Sequential(*layers, nn.Flatten())
        self.tnet: nn.ModuleDict | None = None
        if config.input_transform:  # T-Net: 64-128-256 point MLP, max-pool, fc 128 -> 3 x 3
            last = nn.Linear(128, 9)
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)  # starts as the identity transform
            self.tnet = nn.ModuleDict(
                {
                    "points": _mlp([4, 64, 128, 256], final_activation=True),
                    "head": nn.Sequential(nn.Linear(256, 128), nn.ReLU(), last),
                }
            )

    def features(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        pts = obs["points"]  # (B, N, 4): camera-frame xyz [m] and the flag +1 / -1
        xyz, flag = pts[..., :3], pts[..., 3:4]
        # fixed input scaling: the clouds sit ~0.5 m ahead and span ~0.3 m; unit-scale
        # inputs let the first layer learn at RL learning rates
        scaled = (xyz - _CLOUD_CENTRE_M) / _CLOUD_SCALE_M
        if self.tnet is not None:
            g = self.tnet["points"](torch.cat([scaled, flag], dim=-1)).max(dim=1).values
            m = self.tnet["head"](g).view(-1, 3, 3) + torch.eye(3, dtype=pts.dtype)
            scaled = scaled @ m
        parts = [scaled, flag]
        if self.config.target_centred:
            on = (flag > 0).to(pts.dtype)
            count = on.sum(dim=1, keepdim=True)
            centroid = (xyz * on).sum(dim=1, keepdim=True) / count.clamp(min=1.0)
            # no visible target: centre on the cloud's mean instead
            centroid = torch.where(count > 0, centroid, xyz.mean(dim=1, keepdim=True))
            parts.append((xyz - centroid) / _TARGET_SCALE_M)
        f = self.point_mlp(torch.cat(parts, dim=-1))  # (B, N, C)
        pooled = f.max(dim=1).values
        if self.config.pooling == "max+mean":
            pooled = torch.cat([pooled, f.mean(dim=1)], dim=-1)
        _check_inputs(self.config, obs)
        if self.crop_cnn is not None:
            crops, box = target_crops(obs["depth"], obs["mask"], self.config.crop_size)
            pooled = torch.cat([pooled, self.crop_cnn(crops), box], dim=-1)
        if self.config.target_stats:
            stats = obs.get("target_stats")  # the simulator's lookup table, where it serves one
            if stats is None:
                stats = target_statistics(obs["depth"], obs["mask"])
            pooled = torch.cat([pooled, stats], dim=-1)
        return pooled


OCCLUSION_GAPS_M = (0.01, 0.03)
"""Depth gaps [m] at which a neighbour across the target's outline counts as in front of
it (one statistic per gap)."""
NUM_TARGET_STATS = 5 + len(OCCLUSION_GAPS_M)
"""Statistics per view of :func:`target_statistics`."""


def target_statistics(depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, :data:`NUM_TARGET_STATS`) statistics of the target in (B, h, w) depth [m] and
    target-mask grid images, each of order 1.

    The outline is counted in pixel edges: an edge between a target pixel and a pixel that
    is not the target (4-neighbours). Per view: ``log(1 + area) / 8`` (area in grid pixels),
    whether any target pixel is seen, ``edges / sqrt(area) / 8`` (a compactness: a target cut
    by occluders has a longer outline for its area), and the share of edges whose outer
    pixel lies beyond the image, has no depth, or is nearer than the target's pixel by more
    than each gap of :data:`OCCLUSION_GAPS_M` (an occluder). All zero without a target pixel.
    Visibility psi is the share of the target's full (amodal) silhouette that is seen; the
    outline tells where that silhouette is cut, which the sampled points show only faintly.
    """
    b, h, w = mask.shape
    on = (mask > 0.5).reshape(-1)
    flat_depth = depth.reshape(-1)
    pix = on.nonzero().squeeze(1)  # the target pixels (few: no other whole-image pass)
    img, rest = pix // (h * w), pix % (h * w)
    r, c = rest // w, rest % w
    own = flat_depth[pix]
    area = torch.bincount(img, minlength=b).to(depth.dtype)
    # each (target pixel, neighbour) pair: 0 not an edge, 1 beyond the image, 2 no depth,
    # 3 farther or level, then 4, 5, ...: nearer by more than each gap (the largest exceeded)
    n_codes = 4 + len(OCCLUSION_GAPS_M)
    codes = []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):  # the pixel above, below, left, right
        rr, cc = r + dr, c + dc
        beyond = (rr < 0) | (rr >= h) | (cc < 0) | (cc >= w)
        q = pix + dr * w + dc
        q = torch.where(beyond, pix, q)  # any index inside; its values are not used
        out_depth = flat_depth[q]
        code = torch.full_like(pix, 3)
        for i, gap in enumerate(OCCLUSION_GAPS_M):
            code = torch.where(out_depth < own - gap, 4 + i, code)
        code = torch.where(out_depth <= 0, 2, code)
        code = torch.where(beyond, 1, torch.where(on[q], 0, code))
        codes.append(img * n_codes + code)
    counts = (
        torch.bincount(torch.cat(codes), minlength=b * n_codes).reshape(b, n_codes).to(depth.dtype)
    )
    edges = counts[:, 1:].sum(dim=1)
    nearer = counts[:, 4:].flip(1).cumsum(1).flip(1)  # nearer by more than gap i
    shares = torch.cat([counts[:, 1:3], nearer], dim=1) / edges.clamp(min=1.0)[:, None]
    seen = (area > 0).to(depth.dtype)
    compact = edges / area.clamp(min=1.0).sqrt() / 8.0
    return torch.cat(
        [(torch.log1p(area) / 8.0)[:, None], seen[:, None], compact[:, None], shares], dim=1
    )


CROP_CHANNELS = ("target", "depth", "valid")
"""The channels of a target crop: the target mask, the depth relative to the target's
mean depth (in units of :data:`_CROP_DEPTH_SCALE_M`, clipped to +-3; 0 without depth) and
the valid-depth mask."""
_CROP_DEPTH_SCALE_M = 0.05
CROP_MARGIN = 0.5
"""Growth of the target's box on each side for the crop, a fraction of its size (at least
:data:`redsim.observation.FOCUS_MIN_PX` grid pixels), as for focus points."""


def target_crops(
    depth: torch.Tensor, mask: torch.Tensor, size: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 3, size, size) crops of (B, h, w) depth [m] and target-mask grid images over the
    target's box grown by :data:`CROP_MARGIN` (the whole image when the view shows no
    target pixel), sampled at the centres of a size x size grid of cells (nearest pixel),
    and the (B, 4) grown box ``(r0, r1, c0, c1)`` as fractions of the image's height and
    width (where the target is, and how large)."""
    from redsim.observation import focus_boxes, mask_boxes

    b, h, w = mask.shape
    on = mask > 0.5
    grown = focus_boxes(mask_boxes(on.numpy()), h, w, CROP_MARGIN)
    grown[grown[:, 1] <= grown[:, 0]] = (0, h, 0, w)  # no target pixel: the whole image
    r0, r1, c0, c1 = torch.from_numpy(grown).unbind(dim=1)
    t = (torch.arange(size, dtype=torch.float32) + 0.5) / size
    rr = (r0[:, None] + t[None] * (r1 - r0)[:, None]).long().clamp(max=h - 1)
    cc = (c0[:, None] + t[None] * (c1 - c0)[:, None]).long().clamp(max=w - 1)
    index = (rr[:, :, None] * w + cc[:, None, :]).reshape(b, -1)
    d = depth.reshape(b, -1).gather(1, index).reshape(b, size, size)
    m = on.reshape(b, -1).gather(1, index).reshape(b, size, size).to(depth.dtype)
    valid = (d > 0).to(depth.dtype)
    on_t = m * valid
    mean = (d * on_t).sum(dim=(1, 2)) / on_t.sum(dim=(1, 2)).clamp(min=1.0)
    rel = ((d - mean[:, None, None]) / _CROP_DEPTH_SCALE_M).clamp(-3.0, 3.0) * valid
    crops = torch.stack([m, rel, valid], dim=1)
    box = torch.stack([r0 / h, r1 / h, c0 / w, c1 / w], dim=1).to(depth.dtype)
    return crops, box


class CNNActorCritic(ActorCritic):
    """Convolutions on (depth, target mask) images, fc layers, policy and value heads."""

    config: CNNConfig

    def __init__(self, config: CNNConfig) -> None:
        h, w = config.conv_output_hw()
        flat = config.conv_channels[-1] * h * w
        feat = config.fc_hidden[-1] if config.fc_hidden else flat
        super().__init__(feat, config.head_hidden, config.lstm_hidden)
        self.config = config
        convs: list[nn.Module] = []
        c_in = config.in_channels
        for c, k, s in zip(
            config.conv_channels, config.conv_kernels, config.conv_strides, strict=True
        ):
            convs += [nn.Conv2d(c_in, c, k, stride=s), nn.ReLU()]
            c_in = c
        self.conv = nn.Sequential(*convs)
        self.fc = _mlp([flat, *config.fc_hidden], final_activation=True)

    def features(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        _check_inputs(self.config, obs)
        mask = obs["mask"]  # (B, h, w) in {0, 1}
        if self.config.uses_rgb:  # (B, h, w, 3) uint8 -> 3 channels centred on 0
            rgb = obs["rgb"].permute(0, 3, 1, 2).to(torch.float32) / 255.0 - 0.5
            x = torch.cat([rgb, mask.to(torch.float32)[:, None]], dim=1)
        else:
            depth = obs["depth"]  # (B, h, w) [m]
            valid = (depth > 0).to(depth.dtype)  # 0 = no return: keep it at 0 after scaling
            scaled = (depth - _CLOUD_CENTRE_M[2]) / _CLOUD_SCALE_M * valid
            x = torch.stack([scaled, mask.to(depth.dtype)], dim=1)
        if tuple(x.shape[-2:]) != tuple(self.config.input_hw):
            x = F.adaptive_avg_pool2d(x, self.config.input_hw)
        x = self.conv(x).flatten(1)
        return self.fc(x)


def build_network(config: NetworkConfig) -> ActorCritic:
    """The module of a network config."""
    if isinstance(config, PointNetConfig):
        return PointNetActorCritic(config)
    if isinstance(config, CNNConfig):
        return CNNActorCritic(config)
    raise InvalidValueError(f"not a network config: {config!r}")


def num_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def greedy_actions(logits: torch.Tensor, grasp_threshold: float | None = None) -> torch.Tensor:
    """The greedy actions of a batch of policy logits (B, 5).

    ``grasp_threshold`` None: the most probable action. A number in (0, 1): grasp only
    where the policy's grasp probability exceeds it, else the most probable move, so a
    policy unsure whether the view is good enough walks on (a higher threshold trades
    premature grasps for longer episodes; with grasping at the cap, the episode still
    ends in a grasp)."""
    if grasp_threshold is None:
        return logits.argmax(dim=-1)
    probs = torch.softmax(logits, dim=-1)
    move = probs[:, :GRASP].argmax(dim=-1)
    return torch.where(probs[:, GRASP] > grasp_threshold, GRASP, move)


def check_grasp_threshold(value: float | None) -> float | None:
    """``value`` if it is None or in (0, 1), else an :class:`InvalidValueError`."""
    if value is not None and not (np.isfinite(value) and 0.0 < value < 1.0):
        raise InvalidValueError(f"grasp_threshold must be in (0, 1) or None, got {value}")
    return None if value is None else float(value)


def obs_to_tensors(
    obs: Mapping[str, NDArray[Any]], config: NetworkConfig
) -> dict[str, torch.Tensor]:
    """Batched env observations (numpy) as the tensors a network of ``config`` reads.

    Accepts the batched env's keys (``points``, ``depth``, ``target_mask``,
    ``target_stats``, ``rgb``) and the dm_env ones (``mask``). A network that reads the
    images needs them, except that target statistics served by the simulator
    (``target_stats``) stand in for the images they are computed from; a CNN on RGB +
    mask also needs ``rgb`` (h, w, 3) uint8.
    """
    out = {"points": torch.from_numpy(np.ascontiguousarray(obs["points"], dtype=np.float32))}
    if not config.uses_images:
        return out
    if "depth" in obs and ("mask" in obs or "target_mask" in obs):
        mask = obs["mask"] if "mask" in obs else obs["target_mask"]
        out["depth"] = torch.from_numpy(np.ascontiguousarray(obs["depth"], dtype=np.float32))
        out["mask"] = torch.from_numpy(np.ascontiguousarray(mask, dtype=np.float32))
    if config.uses_rgb and "rgb" in obs:
        out["rgb"] = torch.from_numpy(np.ascontiguousarray(obs["rgb"], dtype=np.uint8))
    if getattr(config, "target_stats", False) and "target_stats" in obs:
        out["target_stats"] = torch.from_numpy(
            np.ascontiguousarray(obs["target_stats"], dtype=np.float32)
        )
    _check_inputs(config, out)
    return out


def _check_inputs(config: NetworkConfig, obs: Mapping[str, Any]) -> None:
    """One clear error where an observation lacks what a network of ``config`` reads."""
    if config.uses_rgb and "rgb" not in obs:
        raise InvalidValueError(
            "this CNN reads RGB + target mask: build the environment with "
            "ViewpointTaskConfig(images=True, rgb=True) (the simulator serves the RGB grid "
            "image as `rgb`, (h, w, 3) uint8), or give a live observation an `rgb` image"
        )
    images = "depth" in obs and "mask" in obs
    if images or not config.uses_images:
        return
    if isinstance(config, PointNetConfig) and not config.crop_size and "target_stats" in obs:
        return  # statistics-only: the simulator's table stands in for the images
    raise InvalidValueError(
        "this network (a CNN, or a PointNet with a target crop or target statistics) "
        "reads the depth and target-mask images: build the environment with "
        "ViewpointTaskConfig(images=True), or, for target statistics only, "
        "ViewpointTaskConfig(target_stats=True)"
    )
