"""Reading viewpoint-policy checkpoints: one torch file, checked before use.

A checkpoint holds what rebuilds the policy (the method name, the network config,
the observation settings it was trained with, the weights) and, while a run is
going, what resumes it exactly (written by :mod:`redsim.training.checkpoint`).
Loading checks the format and that the weights fit the declared network; asking
for another architecture than the file holds is a :class:`CheckpointError`. Files
are read with ``torch.load(weights_only=True)``: no pickled code runs.
"""

from __future__ import annotations

import os
from typing import Any

from redsim import io
from redsim.errors import RedsimError
from redsim.policies.networks import ActorCritic, NetworkConfig, build_network, config_from_dict

FORMAT = "redsim-viewpoint-policy"
FORMAT_VERSION = 1


class CheckpointError(RedsimError):
    """A checkpoint that is missing, corrupt, or of another architecture than asked for."""


def load(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a checkpoint file."""
    payload = io.load_torch_payload(path, FORMAT, CheckpointError, "viewpoint-policy checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format_version {payload.get('format_version')!r} is not "
            f"supported; valid: {FORMAT_VERSION}"
        )
    return payload


def network_from_payload(
    payload: dict[str, Any],
    *,
    source: str = "checkpoint",
    expect_kind: str | None = None,
    expect_config: NetworkConfig | None = None,
) -> ActorCritic:
    """The network of a checkpoint, its weights loaded; checks the architecture."""
    try:
        config = config_from_dict(payload["network"])
    except (KeyError, TypeError, RedsimError) as exc:
        raise CheckpointError(f"{source} has no valid network description: {exc}") from exc
    if expect_kind is not None and config.kind != expect_kind:
        raise CheckpointError(
            f"{source} holds a {config.kind} network ({payload.get('method', '?')}), "
            f"but a {expect_kind} one was asked for"
        )
    if expect_config is not None and config != expect_config:
        raise CheckpointError(
            f"{source} holds the network {config.to_dict()}, "
            f"which differs from the one asked for: {expect_config.to_dict()}"
        )
    net = build_network(config)
    try:
        net.load_state_dict(payload["state_dict"], strict=True)
    except (KeyError, RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()
        raise CheckpointError(
            f"{source}: the weights do not fit its {config.kind} network: "
            f"{first[1].strip() if len(first) > 1 else first[0] if first else exc}"
        ) from exc
    bad = [name for name, t in net.state_dict().items() if not bool(t.isfinite().all())]
    if bad:
        raise CheckpointError(f"{source}: non-finite weights in {', '.join(bad[:3])}")
    return net
