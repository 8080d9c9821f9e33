"""Checkpoints of viewpoint policies: one torch file, written atomically.

A checkpoint holds what rebuilds the policy (the method name, the network config,
the observation settings it was trained with, the weights) and, while a run is
going, what resumes it exactly (optimizer, random states, environment state, logs).
:func:`export_policy` strips the training state for shipping. Loading checks the
format and that the weights fit the declared network; asking for another
architecture than the file holds is a :class:`CheckpointError`.
"""

from __future__ import annotations

import io as _io
import os
from pathlib import Path
from typing import Any

import torch

from redsim import io, provenance
from redsim.errors import RedsimError
from redsim.policies.networks import ActorCritic, NetworkConfig, build_network, config_from_dict

FORMAT = "redsim-viewpoint-policy"
FORMAT_VERSION = 1


class CheckpointError(RedsimError):
    """A checkpoint that is missing, corrupt, or of another architecture than asked for."""


def save(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write ``payload`` (see :func:`make_payload`) to ``path`` atomically."""
    buf = _io.BytesIO()
    torch.save(payload, buf)
    return io.atomic_write_bytes(Path(path), buf.getvalue())


def make_payload(
    method: str,
    net: ActorCritic,
    observation: dict[str, Any],
    task: dict[str, Any],
    *,
    train_state: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
    run: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The dict a checkpoint file holds."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "method": method,
        "network": net.config.to_dict(),
        "observation": dict(observation),
        "task": dict(task),
        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        "train_state": train_state,
        "metrics": dict(metrics or {}),
        "run": dict(run or {}),
        "provenance": {"git_commit": provenance.git_commit(), **provenance.versions()},
    }


def load(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a checkpoint file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise CheckpointError(f"checkpoint {path} is not a readable torch file: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a redsim viewpoint-policy checkpoint")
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
    except (KeyError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()
        raise CheckpointError(
            f"{source}: the weights do not fit its {config.kind} network: "
            f"{first[1].strip() if len(first) > 1 else first[0] if first else exc}"
        ) from exc
    return net


def export_policy(src: str | os.PathLike[str], dst: str | os.PathLike[str], **extra: Any) -> Path:
    """Write a training checkpoint without its training state (weights and metadata only)."""
    payload = load(src)
    payload["train_state"] = None
    payload["run"] = {**payload.get("run", {}), **extra}
    return save(dst, payload)
