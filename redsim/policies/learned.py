"""Learned viewpoint policies: PointNet / CNN actor-critics trained by A2C or imitation.

Registered names: ``pointnet-a2c``, ``cnn-a2c``, ``pointnet-il``, ``cnn-il``,
``pointnet-dagger``, ``cnn-dagger`` and ``pointnet-dagger-a2c`` (a DAgger student
fine-tuned by A2C: ``redsim train viewpoint --policy pointnet-a2c --init
STUDENT/best.pt --hparams finetune``). Each loads
a checkpoint written by ``redsim train viewpoint`` (``checkpoint=PATH``);
``pointnet-a2c`` without one loads the weights shipped in the package
(``redsim/policies/weights/pointnet_a2c.pt``, model card beside it), so
``make_policy("pointnet-a2c")`` works with no training step.

In evaluation mode (the default, ``deterministic=True``) ``act`` returns the most
probable action, so the same observations give the same actions; with
``deterministic=False`` it samples from the policy with the policy's seeded
generator. With ``grasp_at_cap`` the policy knows its step budget (``max_steps``
actions, the episode's cap) and grasps with its last action instead of moving: an
episode that reaches the cap fails, a grasp there may not. A checkpoint may set it
(``"act": {"grasp_at_cap": true}`` in its payload, as the shipped ``pointnet-dagger``
does); the argument overrides it. ``grasp_threshold`` (a checkpoint may set it too,
as the shipped ``pointnet-dagger`` does): the policy grasps only where its grasp
probability exceeds it, else takes its most probable move
(:func:`redsim.policies.networks.greedy_actions`). Observations are those of
:class:`~redsim.envs.ViewpointEnv`: ``points`` (N, 4) camera-frame xyz [m] and the
target flag (+1 / -1), and for the CNN policies ``depth`` and ``mask`` (build the env
with ``images=True``) and, for a CNN on RGB + mask, ``rgb`` (``rgb=True``). PointNet takes any N; :attr:`LearnedPolicy.observation_config` is what it was trained with.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray

from redsim.envs.rewards import DEFAULT_MAX_STEPS, GRASP
from redsim.observation import ObservationConfig
from redsim.policies import checkpoint as ckpt
from redsim.policies.base import POLICIES, Observation, PolicyContext, ViewpointPolicy
from redsim.policies.networks import (
    ActorCritic,
    Hidden,
    check_grasp_threshold,
    greedy_actions,
    obs_to_tensors,
)

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
"""Checkpoints shipped inside the package (they travel in the wheel)."""
SHIPPED = {
    "pointnet-a2c": WEIGHTS_DIR / "pointnet_a2c.pt",
    "pointnet-dagger": WEIGHTS_DIR / "pointnet_dagger.pt",
    "pointnet-dagger-a2c": WEIGHTS_DIR / "pointnet_dagger_a2c.pt",
}


class LearnedPolicy(ViewpointPolicy):
    """An actor-critic network acting greedily (or sampling) on the observations."""

    name: ClassVar[str] = "learned"
    kind: ClassVar[str] = ""
    methods: ClassVar[tuple[str, ...]] = ()
    """The training methods whose checkpoints it loads (empty: its own name)."""

    def __init__(
        self,
        checkpoint: str | os.PathLike[str] | None = None,
        seed: int = 0,
        deterministic: bool = True,
        grasp_at_cap: bool | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        grasp_threshold: float | None = None,
    ) -> None:
        from redsim.errors import InvalidValueError

        super().__init__(seed)
        if checkpoint is None:
            shipped = SHIPPED.get(self.name)
            if shipped is None:
                raise InvalidValueError(
                    f"policy {self.name!r} has no shipped weights; pass checkpoint=PATH "
                    f"(train one with `redsim train viewpoint --policy {self.name} ...`)"
                )
            if not shipped.is_file():
                raise ckpt.CheckpointError(f"the shipped weights {shipped} are missing")
            checkpoint = shipped
        self.checkpoint = Path(checkpoint)
        payload = ckpt.load(self.checkpoint)
        method = payload.get("method")
        source = f"checkpoint {self.checkpoint}"
        self.net: ActorCritic = ckpt.network_from_payload(
            payload, source=source, expect_kind=self.kind
        )
        accepted = self.methods or (self.name,)
        if method not in accepted:
            raise ckpt.CheckpointError(
                f"{source} holds a {method!r} policy, not {self.name!r}; load it as {method!r}"
            )
        self.net.eval()
        self.metadata: dict[str, Any] = {
            k: payload.get(k)
            for k in ("method", "network", "observation", "task", "metrics", "run")
        }
        obs = dict(payload.get("observation") or {})
        self.observation_config = ObservationConfig(
            **{
                k: v
                for k, v in obs.items()
                if k
                in ("num_points", "stride", "normalize", "sampling", "focus_points", "focus_margin")
            }
        )
        self.deterministic = deterministic
        act = dict(payload.get("act") or {})
        self.grasp_at_cap = bool(
            act.get("grasp_at_cap", False) if grasp_at_cap is None else grasp_at_cap
        )
        self.grasp_threshold = check_grasp_threshold(
            act.get("grasp_threshold") if grasp_threshold is None else grasp_threshold
        )
        self.max_steps = int(max_steps)
        """The episode's step cap (the live benchmark sets its task's)."""
        self._gen = torch.Generator().manual_seed(int(seed))
        self._state: Hidden | None = self.net.initial_state(1)
        self._t = 0

    @property
    def uses_images(self) -> bool:
        return self.net.config.uses_images

    @property
    def uses_rgb(self) -> bool:
        """Whether its observations must hold ``rgb``, the (h, w, 3) uint8 RGB grid image
        (a CNN on RGB + mask)."""
        return self.net.config.uses_rgb

    def reset(self, observation: Observation, context: PolicyContext | None = None) -> None:
        super().reset(observation, context)
        self._state = self.net.initial_state(1)
        self._t = 0

    def act(self, observation: Observation) -> int:
        batch = {k: np.asarray(v)[None] for k, v in observation.items()}
        action = int(self.act_batch(batch)[0])
        self._t += 1
        if self.grasp_at_cap and self._t >= self.max_steps:
            return GRASP
        return action

    def act_batch(self, observations: Observation) -> NDArray[np.int64]:
        """Actions for a batch of observations (a recurrent policy: a batch of one)."""
        x = obs_to_tensors(observations, self.net.config)
        with torch.no_grad():
            logits, _, state = self.net(x, self._state)
        if self.net.recurrent:
            self._state = state
        if self.deterministic:
            return greedy_actions(logits, self.grasp_threshold).numpy().astype(np.int64)
        probs = torch.softmax(logits, -1)
        return torch.multinomial(probs, 1, generator=self._gen).squeeze(1).numpy().astype(np.int64)

    def probabilities(self, observation: Observation) -> NDArray[np.float64]:
        """The policy's action probabilities (redsim encoding) for one observation."""
        batch = {k: np.asarray(v)[None] for k, v in observation.items()}
        with torch.no_grad():
            logits, _, _ = self.net(obs_to_tensors(batch, self.net.config), self._state)
        return torch.softmax(logits, -1)[0].double().numpy()


def _learned(name: str, kind: str, doc: str, methods: tuple[str, ...] = ()) -> type[LearnedPolicy]:
    """A registered :class:`LearnedPolicy` subclass for checkpoints of one method."""
    attrs = {"name": name, "kind": kind, "__doc__": doc, "methods": methods}
    cls = type(name, (LearnedPolicy,), attrs)
    return POLICIES.register(cls)


LEARNED_POLICIES: dict[str, type[LearnedPolicy]] = {
    name: _learned(name, kind, doc, *methods)
    for name, kind, doc, *methods in (
        ("pointnet-a2c", "pointnet", "PointNet actor-critic trained by A2C (shipped weights)."),
        (
            "cnn-a2c",
            "cnn",
            "CNN actor-critic on depth (or RGB) + target mask, trained by A2C.",
        ),
        (
            "pointnet-il",
            "pointnet",
            "PointNet policy trained by behaviour cloning of an RL expert.",
        ),
        ("cnn-il", "cnn", "CNN policy trained by behaviour cloning of an RL expert."),
        (
            "pointnet-dagger",
            "pointnet",
            "PointNet policy trained by DAgger with a privileged teacher.",
        ),
        (
            "pointnet-dagger-a2c",
            "pointnet",
            "PointNet policy trained by DAgger, then fine-tuned by A2C (shipped weights).",
            ("pointnet-a2c",),
        ),
        (
            "cnn-dagger",
            "cnn",
            "CNN policy trained by DAgger with a privileged teacher.",
        ),
    )
}
"""The learned methods by name; each loads checkpoints of its own method and network."""
