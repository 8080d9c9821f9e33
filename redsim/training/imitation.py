"""Imitation learning: behaviour cloning on successful trajectories of a trained RL policy.

As in the paper, demonstrations are ``trajectories`` (1,000) successful episodes
collected from RL episodes: the expert checkpoint acts (sampling its policy, as
during RL, or greedily with ``deterministic_expert``, as the released imitation
script's expert does) on the training split and every episode that ends in a
successful grasp is kept. A greedy expert acts as it does in evaluation: with the
grasp threshold and the grasp at the step cap its checkpoint was shipped with
(``act`` in the payload), so the demonstrations are the episodes that policy plays. A demonstration step is stored as its
(scene, viewpoint, target, expert action), not as pixels: the learner re-observes
each step from the simulator when it is drawn, so each epoch sees fresh point
samples as the environment would give them (and a CNN's images cost no memory).

The student has its own architecture (PointNet or CNN, any size) and is trained
by cross-entropy on the expert's actions, a minibatch of whole trajectories per
gradient step (a recurrent student is unrolled along them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch.nn import functional as F

from redsim import io, provenance
from redsim.envs import rewards
from redsim.envs.simulator import EmbodiedSimulator
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointTaskConfig
from redsim.errors import InvalidValueError
from redsim.policies.networks import ActorCritic, obs_to_tensors

DEMO_FILE = "demos.npz"


@dataclasses.dataclass(frozen=True)
class ILConfig:
    """Behaviour-cloning settings."""

    expert: str = ""
    """Checkpoint of the RL expert (e.g. a ``pointnet-a2c`` run's ``best.pt``)."""
    trajectories: int = 1000
    """Successful expert trajectories to collect (paper: 1,000)."""
    deterministic_expert: bool = False
    """Greedy expert actions instead of sampled ones (with the expert's own ``act``
    settings: grasp threshold, grasp at the step cap)."""
    collect_envs: int = 64
    batch_trajectories: int = 64
    """Trajectories per gradient step."""
    lr: float = 3e-4
    """Adam learning rate."""
    max_grad_norm: float = 20.0

    def __post_init__(self) -> None:
        if self.trajectories < 1 or self.collect_envs < 1 or self.batch_trajectories < 1:
            raise InvalidValueError(
                "trajectories, collect_envs and batch_trajectories must be >= 1"
            )
        if self.lr <= 0:
            raise InvalidValueError("lr must be > 0")


@dataclasses.dataclass(frozen=True)
class Demonstrations:
    """Successful trajectories, flattened: trajectory ``k`` is rows ``offsets[k]:offsets[k+1]``."""

    scene: NDArray[np.int64]
    view: NDArray[np.int64]
    target: NDArray[np.int64]
    action: NDArray[np.int64]
    offsets: NDArray[np.int64]
    info: dict[str, Any]

    @property
    def num_trajectories(self) -> int:
        return len(self.offsets) - 1

    def save(self, path: Path) -> Path:
        import io as _io
        import json

        buf = _io.BytesIO()
        np.savez(
            buf,
            scene=self.scene,
            view=self.view,
            target=self.target,
            action=self.action,
            offsets=self.offsets,
            info=np.frombuffer(json.dumps(self.info).encode(), dtype=np.uint8),
        )
        return io.atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: Path) -> Demonstrations:
        import json

        with np.load(path) as z:
            return cls(
                scene=z["scene"],
                view=z["view"],
                target=z["target"],
                action=z["action"],
                offsets=z["offsets"],
                info=json.loads(z["info"].tobytes().decode()),
            )


def collect(
    expert: ActorCritic,
    sim: EmbodiedSimulator,
    task: ViewpointTaskConfig,
    trajectories: int,
    *,
    num_envs: int = 64,
    seed: int = 0,
    deterministic: bool = False,
    max_episodes: int | None = None,
    grasp_at_cap: bool = False,
    grasp_threshold: float | None = None,
) -> Demonstrations:
    """Run ``expert`` until ``trajectories`` successful episodes are collected.

    ``deterministic``: greedy actions (:func:`~redsim.policies.networks.greedy_actions`
    with ``grasp_threshold``) instead of sampled ones; ``grasp_at_cap``: the action that
    would reach the step cap is a grasp (as in evaluation)."""
    from redsim.policies.networks import check_grasp_threshold, greedy_actions

    grasp_threshold = check_grasp_threshold(grasp_threshold)
    task = dataclasses.replace(task, **expert.config.simulator_inputs)
    env = BatchedViewpointEnv(sim, task, batch_size=num_envs, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    limit = max_episodes if max_episodes is not None else 200 * trajectories
    obs = env.reset()
    state = expert.initial_state(num_envs)
    current: list[list[tuple[int, int, int, int]]] = [[] for _ in range(num_envs)]
    kept: list[list[tuple[int, int, int, int]]] = []
    episodes = 0
    expert.eval()
    while len(kept) < trajectories:
        with torch.no_grad():
            logits, _, state = expert(obs_to_tensors(obs, expert.config), state)
        if deterministic:
            actions = greedy_actions(logits, grasp_threshold).numpy()
        else:
            actions = (
                torch.multinomial(torch.softmax(logits, -1), 1, generator=gen).squeeze(1).numpy()
            )
        if grasp_at_cap:
            actions = np.where(env.steps >= task.max_steps - 1, rewards.GRASP, actions)
        for i in range(num_envs):
            current[i].append(
                (int(env.scene[i]), int(env.view[i]), int(env.target[i]), int(actions[i]))
            )
        obs, _, done, step_info = env.step(actions)
        for i in np.flatnonzero(done).tolist():
            episodes += 1
            if step_info["success"][i] and len(kept) < trajectories:
                kept.append(current[i])
            current[i] = []
        if state is not None and done.any():
            keep = torch.from_numpy((~done).astype(np.float32))[:, None]
            state = (state[0] * keep, state[1] * keep)
        if episodes >= limit and len(kept) < trajectories:
            raise InvalidValueError(
                f"the expert succeeded in only {len(kept)} of {episodes} episodes; "
                f"cannot collect {trajectories} successful trajectories"
            )
    rows = np.array([step for traj in kept for step in traj], dtype=np.int64).reshape(-1, 4)
    offsets = np.concatenate([[0], np.cumsum([len(t) for t in kept])]).astype(np.int64)
    info: dict[str, Any] = {
        "episodes_run": episodes,
        "expert_success_rate": len(kept) / max(episodes, 1),
        "trajectories": len(kept),
        "steps": len(rows),
        "mean_length": float(len(rows) / len(kept)),
        "deterministic": deterministic,
        "grasp_at_cap": grasp_at_cap,
        "grasp_threshold": grasp_threshold,
        "seed": seed,
        "split": task.split,
    }
    return Demonstrations(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], offsets, info)


class BCLearner:
    """Behaviour cloning of a network on demonstrations (collected on first use)."""

    def __init__(
        self,
        net: ActorCritic,
        sim: EmbodiedSimulator,
        config: ILConfig,
        task: ViewpointTaskConfig,
        out: Path,
        seed: int,
        say: Callable[[str], None] | None = None,
    ) -> None:
        from redsim.training import checkpoint as ckpt

        self.net, self.sim, self.config = net, sim, config
        self.inputs = net.config.simulator_inputs
        path = out / DEMO_FILE
        if path.is_file():
            self.demos = Demonstrations.load(path)
        else:
            if not config.expert:
                raise InvalidValueError(
                    "imitation needs an expert: pass --expert CHECKPOINT (a trained *-a2c run's best.pt)"
                )
            payload = ckpt.load(config.expert)
            expert = ckpt.network_from_payload(payload, source=f"expert {config.expert}")
            act = dict(payload.get("act") or {}) if config.deterministic_expert else {}
            if say:
                say(
                    f"collecting {config.trajectories} successful trajectories from {config.expert}"
                )
            self.demos = collect(
                expert,
                sim,
                task,
                config.trajectories,
                num_envs=config.collect_envs,
                seed=seed + 10_007,
                deterministic=config.deterministic_expert,
                grasp_at_cap=bool(act.get("grasp_at_cap", False)),
                grasp_threshold=act.get("grasp_threshold"),
            )
            self.demos.info.update(
                expert=str(Path(config.expert).resolve()),
                expert_method=payload.get("method"),
                git_commit=provenance.git_commit(),
            )
            self.demos.save(path)
            if say:
                say(
                    f"kept {self.demos.num_trajectories} trajectories ({len(self.demos.action)} steps) "
                    f"of {self.demos.info['episodes_run']} episodes"
                )
        self.optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
        self.rng = np.random.default_rng(seed)
        self.steps = 0

    def update(self) -> dict[str, Any]:
        """One gradient step of cross-entropy on a minibatch of trajectories."""
        d, net = self.demos, self.net
        net.train()
        k = self.rng.integers(0, d.num_trajectories, size=self.config.batch_trajectories)
        starts, ends = d.offsets[k], d.offsets[k + 1]
        lengths = ends - starts
        if not net.recurrent:
            rows = np.concatenate([np.arange(s, e) for s, e in zip(starts, ends, strict=True)])
            obs = self.sim.observe_batch(
                d.scene[rows], d.view[rows], d.target[rows], self.rng, **self.inputs
            )
            logits, _, _ = net(obs_to_tensors(obs, net.config))
            target = torch.from_numpy(d.action[rows])
            loss = F.cross_entropy(logits, target)
            correct = float((logits.argmax(-1) == target).float().mean())
        else:
            t_max = int(lengths.max())
            state = net.initial_state(len(k))
            total = torch.zeros(())
            hits, count = 0.0, 0
            for t in range(t_max):
                alive = lengths > t
                rows = np.where(alive, starts + t, ends - 1)  # finished: repeat the last step
                obs = self.sim.observe_batch(
                    d.scene[rows], d.view[rows], d.target[rows], self.rng, **self.inputs
                )
                logits, _, state = net(obs_to_tensors(obs, net.config), state)
                target = torch.from_numpy(d.action[rows])
                m = torch.from_numpy(alive.astype(np.float32))
                total = total + (F.cross_entropy(logits, target, reduction="none") * m).sum()
                hits += float(((logits.argmax(-1) == target).float() * m).sum())
                count += int(alive.sum())
            loss = total / count
            correct = hits / count
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), self.config.max_grad_norm)
        self.optimizer.step()
        self.steps += 1
        return {"loss": float(loss.detach()), "accuracy": correct}

    def state(self) -> dict[str, Any]:
        return {
            "optimizer": self.optimizer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "steps": self.steps,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.rng.bit_generator.state = state["rng"]
        self.steps = int(state["steps"])
