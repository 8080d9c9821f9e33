"""Writing viewpoint-policy checkpoints: one torch file, written atomically.

A training checkpoint holds what rebuilds the policy (the method name, the network
config, the observation settings it was trained with, the weights) and what resumes
the run exactly (optimizer, random states, environment state, logs).
:func:`export_policy` strips the training state for shipping. Reading lives with the
policies that load them (:mod:`redsim.policies.checkpoint`).
"""

from __future__ import annotations

import io as _io
import os
from pathlib import Path
from typing import Any

import torch

from redsim import io, provenance
from redsim.policies.checkpoint import (
    FORMAT,
    FORMAT_VERSION,
    CheckpointError,
    load,
    network_from_payload,
)
from redsim.policies.networks import ActorCritic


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


def export_policy(src: str | os.PathLike[str], dst: str | os.PathLike[str], **extra: Any) -> Path:
    """Write a training checkpoint without its training state (weights and metadata only)."""
    payload = load(src)
    payload["train_state"] = None
    payload["run"] = {**payload.get("run", {}), **extra}
    return save(dst, payload)


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "CheckpointError",
    "export_policy",
    "load",
    "make_payload",
    "network_from_payload",
    "save",
]
