"""Viewpoint-policy evaluation on a fixed, seeded set of episodes.

Every policy evaluated with the same :class:`EvalConfig` faces the same episodes:
a :class:`~redsim.envs.BatchedViewpointEnv` of ``episodes`` environments draws all
of them (scene, start viewpoint, target) at its first ``reset`` from ``seed``,
before any observation is sampled; each environment's first episode is played to
its end and what it restarts into afterwards is ignored. Success is a grasp at a
viewpoint where the target's psi > delta (docs/paper.md).

Learned networks are stepped batched (:func:`evaluate_network`); any registered
policy, privileged baselines included, through the :class:`ViewpointPolicy`
interface with one instance per episode (:func:`evaluate_policy`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.envs import rewards
from redsim.envs.simulator import EmbodiedSimulator
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointTaskConfig
from redsim.episode.rules import EpisodeRules
from redsim.errors import InvalidValueError
from redsim.policies.base import ViewpointPolicy

# (observations of the active episodes, their env indices, the env) -> their actions
BatchActor = Callable[
    [dict[str, NDArray[Any]], NDArray[np.int64], BatchedViewpointEnv], NDArray[Any]
]


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Which episodes an evaluation plays."""

    split: str = "val"
    """Scenes: ``train``, ``val``, ``test`` or ``all``."""
    episodes: int = 500
    """Number of episodes (all drawn at once from ``seed``)."""
    seed: int = 2020
    """Seed of the episode draw and of the observation sampling."""
    episode: EpisodeRules = dataclasses.field(default_factory=EpisodeRules)
    """Start view, target, delta (success threshold) and step cap."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise InvalidValueError(f"episodes must be >= 1, got {self.episodes}")

    def task(
        self, images: bool, target_stats: bool = False, rgb: bool = False
    ) -> ViewpointTaskConfig:
        return ViewpointTaskConfig(
            split=self.split,
            episode=self.episode,
            images=images,
            target_stats=target_stats,
            rgb=rgb,
        )


@dataclasses.dataclass(frozen=True)
class EvalResult:
    """Per-episode outcomes of an evaluation and their summary."""

    success: NDArray[np.bool_]
    steps: NDArray[np.int64]
    returns: NDArray[np.float64]
    final_psi: NDArray[np.float64]
    grasped: NDArray[np.bool_]

    @property
    def success_rate(self) -> float:
        return float(self.success.mean())

    def summary(self) -> dict[str, float | int]:
        s = self.success
        return {
            "episodes": len(s),
            "success_rate": self.success_rate,
            "success_ci95": _wilson_halfwidth(int(s.sum()), len(s)),
            "mean_steps": float(self.steps.mean()),
            "mean_steps_success": float(self.steps[s].mean()) if s.any() else float("nan"),
            "grasp_rate": float(self.grasped.mean()),
            "mean_return": float(self.returns.mean()),
            "mean_final_psi": float(self.final_psi.mean()),
        }


def _wilson_halfwidth(k: int, n: int, z: float = 1.96) -> float:
    """Half-width of the Wilson 95 % interval of a proportion k / n."""
    p = k / n
    denom = 1 + z * z / n
    return float(z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom)


def run_episodes(
    sim: EmbodiedSimulator,
    config: EvalConfig,
    actor: BatchActor,
    images: bool,
    on_start: Callable[[dict[str, NDArray[Any]], BatchedViewpointEnv], None] | None = None,
    *,
    target_stats: bool = False,
    rgb: bool = False,
) -> EvalResult:
    """Play each environment's first episode to its end with ``actor`` (the observations
    hold the grid images with ``images``, the target statistics with ``target_stats``,
    the RGB grid image with ``rgb``)."""
    n = config.episodes
    task = config.task(images, target_stats, rgb)
    env = BatchedViewpointEnv(sim, task, batch_size=n, seed=config.seed)
    obs = env.reset()
    if on_start is not None:
        on_start(obs, env)
    active = np.ones(n, dtype=bool)
    success = np.zeros(n, dtype=bool)
    grasped = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    returns = np.zeros(n, dtype=np.float64)
    final_psi = np.zeros(n, dtype=np.float64)
    actions = np.full(n, rewards.GRASP, dtype=np.int64)  # finished envs: anything valid
    while active.any():
        idx = np.flatnonzero(active)
        sub = {k: v[idx] for k, v in obs.items()}
        actions[:] = rewards.GRASP
        actions[idx] = np.asarray(actor(sub, idx, env), dtype=np.int64)
        obs, _, done, info = env.step(actions)
        ended = active & done
        success[ended] = info["success"][ended]
        grasped[ended] = info["grasped"][ended]
        steps[ended] = info["episode_length"][ended]
        returns[ended] = info["episode_return"][ended]
        final_psi[ended] = info["psi"][ended]
        active &= ~done
    return EvalResult(success, steps, returns, final_psi, grasped)


def evaluate_network(
    net: torch.nn.Module,
    sim: EmbodiedSimulator,
    config: EvalConfig,
    deterministic: bool = True,
    generator: torch.Generator | None = None,
    grasp_at_cap: bool = False,
    grasp_threshold: float | None = None,
) -> EvalResult:
    """Evaluate an actor-critic batched: greedy actions (or sampled with ``generator``).

    ``grasp_at_cap``: the policy grasps with its last allowed action (the one that would
    reach the step cap) instead of moving, as :class:`~redsim.policies.learned.LearnedPolicy`
    does with ``grasp_at_cap``. ``grasp_threshold``: greedy actions grasp only above this
    grasp probability (:func:`redsim.policies.networks.greedy_actions`)."""
    from redsim.policies.networks import ActorCritic, check_grasp_threshold, greedy_actions

    grasp_threshold = check_grasp_threshold(grasp_threshold)

    if not isinstance(net, ActorCritic):
        raise InvalidValueError(f"not an actor-critic network: {type(net).__name__}")
    was_training = net.training
    net.eval()

    def choose(
        logits: torch.Tensor, idx: NDArray[np.int64], env: BatchedViewpointEnv
    ) -> NDArray[Any]:
        if deterministic:
            actions = greedy_actions(logits, grasp_threshold).numpy()
        else:
            probs = torch.softmax(logits, dim=-1)
            actions = torch.multinomial(probs, 1, generator=generator).squeeze(-1).numpy()
        if grasp_at_cap:
            last = env.steps[idx] >= config.episode.max_steps - 1
            actions = np.where(last, rewards.GRASP, actions)
        return actions

    try:
        actor = network_actor(net, config.episodes, choose)
        return run_episodes(sim, config, actor, **net.config.simulator_inputs)
    finally:
        net.train(was_training)


def network_actor(
    net: torch.nn.Module,
    episodes: int,
    choose: Callable[[torch.Tensor, NDArray[np.int64], BatchedViewpointEnv], NDArray[Any]],
) -> BatchActor:
    """A :data:`BatchActor` that steps ``net`` on the active episodes' observations (each of
    the ``episodes`` carrying its own LSTM state, for a recurrent network) and acts with
    ``choose(logits, idx, env)``."""
    from redsim.policies.networks import ActorCritic, obs_to_tensors

    if not isinstance(net, ActorCritic):
        raise InvalidValueError(f"not an actor-critic network: {type(net).__name__}")
    state = net.initial_state(episodes)

    def actor(
        obs: dict[str, NDArray[Any]], idx: NDArray[np.int64], env: BatchedViewpointEnv
    ) -> NDArray[Any]:
        nonlocal state
        sub = None if state is None else (state[0][idx], state[1][idx])
        with torch.no_grad():
            logits, _, new = net(obs_to_tensors(obs, net.config), sub)
        if state is not None and new is not None:
            state[0][idx], state[1][idx] = new
        return choose(logits, idx, env)

    return actor


class BatchSlotContext:
    """The :class:`~redsim.policies.PolicyContext` of one environment of a batched env."""

    def __init__(self, env: BatchedViewpointEnv, index: int) -> None:
        self._env, self._i = env, index

    @property
    def viewpoint(self) -> geo.Viewpoint:
        return geo.viewpoint_from_index(int(self._env.view[self._i]))

    @property
    def psi(self) -> float:
        return float(self._env.psi[self._i])

    def neighbour_psi(self) -> dict[int, float]:
        row = self._env.neighbour_psi(np.array([self._i]))[0]
        return {a: float(p) for a, p in enumerate(row)}

    def psi_map(self) -> NDArray[np.float64]:
        return self._env.psi_map(np.array([self._i]))[0]


def _one(obs: dict[str, NDArray[Any]], j: int) -> dict[str, NDArray[Any]]:
    """Row j of a batched observation, keyed as :class:`~redsim.envs.ViewpointEnv` keys it."""
    out = {"points": obs["points"][j]}
    if "depth" in obs:
        out["depth"] = obs["depth"][j]
        out["mask"] = obs["target_mask"][j].astype(np.float32)
    if "rgb" in obs:
        out["rgb"] = obs["rgb"][j]
    return out


def evaluate_policy(
    make: Callable[[int], ViewpointPolicy],
    sim: EmbodiedSimulator,
    config: EvalConfig,
    images: bool = False,
) -> EvalResult:
    """Evaluate any policy; ``make(i)`` builds the instance that plays episode ``i``."""
    policies: list[ViewpointPolicy] = []

    def on_start(obs: dict[str, NDArray[Any]], env: BatchedViewpointEnv) -> None:
        for i in range(config.episodes):
            p = make(i)
            p.reset(_one(obs, i), BatchSlotContext(env, i))
            policies.append(p)

    def actor(
        obs: dict[str, NDArray[Any]], idx: NDArray[np.int64], env: BatchedViewpointEnv
    ) -> NDArray[Any]:
        return np.array([policies[i].act(_one(obs, j)) for j, i in enumerate(idx)], dtype=np.int64)

    return run_episodes(sim, config, actor, images=images, on_start=on_start)
