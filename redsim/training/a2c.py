"""Synchronous advantage actor-critic (A2C) with GAE over the batched viewpoint env.

One update: every environment of a :class:`~redsim.envs.BatchedViewpointEnv` takes
``rollout_steps`` actions sampled from the policy (finished episodes restart at
once), advantages come from generalised advantage estimation bootstrapped with
the value of the last observation, and one Adam step follows on

    loss = policy_loss + value_coef * 0.5 * (R - V)^2 - entropy_coef * H,

each term summed over the rollout's steps and averaged over the environments (as
the released code's A3C workers sum over their 20 steps). The defaults are the
released code's: Adam lr 1e-4, gamma 0.99, GAE tau 1.0, entropy 0.01, value loss
0.5, gradient norm 20, 20-step rollouts. An episode ended by the step cap is
treated as terminal (the observation carries no clock).

:meth:`A2CLearner.state` / :meth:`A2CLearner.load_state` capture everything a
resumed run needs to continue exactly as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from redsim.envs.rewards import GRASP, GRASP_FAILURE_OFFSET, NUM_ACTIONS, move
from redsim.envs.viewpoint import BatchedViewpointEnv
from redsim.errors import InvalidValueError
from redsim.policies.networks import ActorCritic, Hidden, obs_to_tensors


@dataclasses.dataclass(frozen=True)
class A2CConfig:
    """A2C hyper-parameters (defaults: the released code)."""

    num_envs: int = 32
    """Environments stepped together (one batched env)."""
    rollout_steps: int = 20
    """Steps per environment between updates."""
    lr: float = 1e-4
    """Adam learning rate."""
    gamma: float = 0.99
    gae_lambda: float = 1.0
    """GAE's tau (1.0: n-step returns)."""
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    max_grad_norm: float = 20.0
    timeout_as_failed_grasp: bool = False
    """Score an episode that hits the step cap as a failed grasp at its last view (reward
    psi - 1.5 added at the cap); False: the paper's reward, where never grasping costs
    nothing and A2C tends to collapse onto it (see docs/viewpoint.md)."""
    timeout_penalty: float = 0.0
    """A constant reward added when an episode hits the step cap (0: none)."""
    move_cost: float = 0.0
    """Subtracted from the reward of every move (not of the grasp) the learner sees: a
    training-only push toward fewer views (0: none, the paper). The episodes' logged
    returns stay the task's."""
    policy_warmup_steps: int = 0
    """Environment steps during which only the critic (and the auxiliary head) learn while
    the policy keeps acting uniformly at random (0: none, the paper)."""
    aux_visibility_coef: float = 0.0
    """Weight of an auxiliary loss (0: none, the paper): a linear head on the trunk
    predicts the target's psi at the current view and after each move, regressed on the
    simulator's true values. Training-time supervision only; the policy acts on
    observations alone."""

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.rollout_steps < 1:
            raise InvalidValueError("num_envs and rollout_steps must be >= 1")
        if not (self.lr > 0 and 0 <= self.gamma <= 1 and 0 <= self.gae_lambda <= 1):
            raise InvalidValueError("need lr > 0 and gamma, gae_lambda in [0, 1]")
        if self.max_grad_norm <= 0:
            raise InvalidValueError("max_grad_norm must be > 0")
        if not (np.isfinite(self.move_cost) and self.move_cost >= 0):
            raise InvalidValueError(f"move_cost must be >= 0, got {self.move_cost}")


CPU_RECIPE = A2CConfig(
    lr=3e-4,
    gae_lambda=0.9,
    entropy_coef=0.1,
    timeout_as_failed_grasp=True,
    aux_visibility_coef=10.0,
)
"""The default recipe for a CPU budget (see docs/viewpoint.md for why each change):
a larger learning rate, GAE 0.9, more entropy, a timeout scored as a failed grasp,
and the auxiliary visibility loss. ``A2CConfig()`` is the released code's."""

FINETUNE = A2CConfig(
    lr=1e-4,
    gae_lambda=0.9,
    entropy_coef=0.01,
    timeout_as_failed_grasp=True,
    aux_visibility_coef=10.0,
    policy_warmup_steps=50_000,
)
"""RL fine-tuning of a trained policy (``redsim train viewpoint --init CHECKPOINT``): the
CPU recipe with a smaller learning rate and the released entropy bonus, so the start
policy is refined rather than pushed back toward uniform, and 50,000 steps in which
only the critic (untrained by imitation) learns while the start policy acts."""

HPARAMS = {"default": CPU_RECIPE, "paper": A2CConfig(), "finetune": FINETUNE}


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
    lam: float,
) -> torch.Tensor:
    """Advantages (T, B) by generalised advantage estimation; ``dones[t]`` ends step t's episode."""
    steps = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(steps)):
        alive = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * alive - values[t]
        running = delta + gamma * lam * alive * running
        adv[t] = running
        next_value = values[t]
    return adv


def learner_reward(
    config: A2CConfig,
    reward: NDArray[np.float64],
    actions: NDArray[np.int64],
    info: dict[str, NDArray[Any]],
) -> NDArray[np.float64]:
    """The reward the learner is trained on: the task's ``reward`` for ``actions``, with
    the config's shaping (a timeout scored as a failed grasp, the timeout penalty, the
    move cost); ``info`` is the batched env's step info."""
    r = np.asarray(reward, dtype=np.float64)
    if config.move_cost:
        r = r - config.move_cost * (np.asarray(actions) != GRASP)
    if config.timeout_as_failed_grasp:
        r = r + np.where(info["truncated"], info["psi"] + GRASP_FAILURE_OFFSET, 0.0)
    if config.timeout_penalty:
        r = r + config.timeout_penalty * info["truncated"]
    return r


class A2CLearner:
    """The network, its optimizer, the training environments and the rollout state."""

    def __init__(
        self,
        net: ActorCritic,
        env: BatchedViewpointEnv,
        config: A2CConfig,
        seed: int,
    ) -> None:
        if env.batch_size != config.num_envs:
            raise InvalidValueError(
                f"the env has {env.batch_size} environments, the config {config.num_envs}"
            )
        self.net, self.env, self.config = net, env, config
        self.aux_head: torch.nn.Linear | None = None
        params = list(net.parameters())
        if config.aux_visibility_coef:
            self.aux_head = torch.nn.Linear(net.trunk_dim, NUM_ACTIONS)
            params += list(self.aux_head.parameters())
        self.params = params
        self.optimizer = torch.optim.Adam(params, lr=config.lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.obs: dict[str, NDArray[Any]] = env.reset()
        self.hidden: Hidden | None = net.initial_state(config.num_envs)
        self.env_steps = 0
        self.updates = 0
        self.episodes = 0

    def update(self) -> dict[str, Any]:
        """One rollout and one gradient step; returns its statistics and finished episodes."""
        cfg, env, net = self.config, self.env, self.net
        net.train()
        state = None if self.hidden is None else (self.hidden[0].detach(), self.hidden[1].detach())
        logps, values, entropies, rewards, dones, aux = [], [], [], [], [], []
        ended: dict[str, list[NDArray[Any]]] = {"success": [], "length": [], "return": []}
        for _ in range(cfg.rollout_steps):
            x, state = net.trunk(obs_to_tensors(self.obs, net.config), state)
            logits, value = net.policy_head(x), net.value_head(x).squeeze(-1)
            if self.aux_head is not None:
                aux.append(self._aux_loss(self.aux_head(x)))
            logp_all = torch.log_softmax(logits, dim=-1)
            action = torch.multinomial(logp_all.exp().detach(), 1, generator=self.generator)
            logps.append(logp_all.gather(1, action).squeeze(1))
            entropies.append(-(logp_all.exp() * logp_all).sum(-1))
            values.append(value)
            taken = action.squeeze(1).numpy()
            self.obs, r, done, info = env.step(taken)
            r = learner_reward(cfg, r, taken, info)
            rewards.append(torch.from_numpy(r.astype(np.float32)))
            dones.append(torch.from_numpy(done.astype(np.float32)))
            if done.any():
                ended["success"].append(info["success"][done])
                ended["length"].append(info["episode_length"][done])
                ended["return"].append(info["episode_return"][done])
                if state is not None:
                    keep = torch.from_numpy((~done).astype(np.float32))[:, None]
                    state = (state[0] * keep, state[1] * keep)
        with torch.no_grad():
            _, last_value, _ = net(obs_to_tensors(self.obs, net.config), state)
        v = torch.stack(values)
        adv = gae(
            torch.stack(rewards),
            v.detach(),
            torch.stack(dones),
            last_value,
            cfg.gamma,
            cfg.gae_lambda,
        )
        returns = adv + v.detach()
        policy_loss = -(torch.stack(logps) * adv).sum(0).mean()
        value_loss = (0.5 * (returns - v).pow(2)).sum(0).mean()
        entropy = torch.stack(entropies).sum(0).mean()
        warm = self.env_steps < cfg.policy_warmup_steps
        loss = cfg.value_coef * value_loss
        if not warm:
            loss = loss + policy_loss - cfg.entropy_coef * entropy
        aux_loss = torch.stack(aux).sum(0) if aux else torch.zeros(())
        loss = loss + cfg.aux_visibility_coef * aux_loss
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
        self.optimizer.step()
        self.hidden = None if state is None else (state[0].detach(), state[1].detach())
        self.env_steps += cfg.rollout_steps * cfg.num_envs
        self.updates += 1
        out = {k: np.concatenate(v) if v else np.zeros(0) for k, v in ended.items()}
        self.episodes += len(out["success"])
        steps = cfg.rollout_steps
        return {
            "policy_loss": float(policy_loss.detach()) / steps,
            "value_loss": float(value_loss.detach()) / steps,
            "entropy": float(entropy.detach()) / steps,
            "grad_norm": float(grad_norm),
            **({"aux_loss": float(aux_loss.detach()) / steps} if aux else {}),
            "episodes": out,
        }

    def _aux_loss(self, pred: torch.Tensor) -> torch.Tensor:
        """Mean squared error of predicted psi (current view, then after L R U D)."""
        env = self.env
        actions = np.array([GRASP, *range(NUM_ACTIONS - 1)], dtype=np.int64)
        views = np.repeat(env.view[:, None], NUM_ACTIONS, axis=1)
        new, valid = move(views, np.broadcast_to(actions, views.shape))
        valid &= env.sim.present[env.scene[:, None], new]
        psi = env.sim.visibility[env.scene[:, None], new, env.target_col[:, None]]
        target = torch.from_numpy(psi.astype(np.float32))
        mask = torch.from_numpy(valid.astype(np.float32))
        return ((pred - target).pow(2) * mask).sum(-1).mean() / NUM_ACTIONS

    # ------------------------------------------------------------------ resume

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (tensors and plain Python values only)."""
        env = self.env
        return {
            "aux_head": None if self.aux_head is None else self.aux_head.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "env": env.get_state(),
            "obs": {
                k: torch.from_numpy(np.ascontiguousarray(v).copy()) for k, v in self.obs.items()
            },
            "hidden": None if self.hidden is None else [t.clone() for t in self.hidden],
            "counters": {
                "env_steps": self.env_steps,
                "updates": self.updates,
                "episodes": self.episodes,
            },
        }

    def load_state(self, state: dict[str, Any]) -> None:
        env = self.env
        if self.aux_head is not None:
            self.aux_head.load_state_dict(state["aux_head"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        env.set_state(
            {"rng": state["env_rng"], **state["env"]} if "env_rng" in state else state["env"]
        )
        self.obs = {k: v.numpy().copy() for k, v in state["obs"].items()}
        h = state["hidden"]
        self.hidden = None if h is None else (h[0].clone(), h[1].clone())
        c = state["counters"]
        self.env_steps, self.updates, self.episodes = c["env_steps"], c["updates"], c["episodes"]
