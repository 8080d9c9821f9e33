"""DAgger: a student network learns the privileged oracle-greedy teacher's actions.

Behaviour cloning (:mod:`redsim.training.imitation`) learns only the states an
expert visits; a student that drifts off them has never been told what to do
there. DAgger (Ross, Gordon and Bagnell, AISTATS 2011) fixes that by letting the
student act and asking the teacher, at every state the student reaches, what it
would have done:

1. every ``collect_every`` gradient steps, ``num_envs`` environments take
   ``rollout_steps`` steps; each action is the teacher's with probability beta and
   the student's otherwise (greedy, or sampled with ``sample_student``); beta falls
   linearly from ``beta_start`` to 0 over ``beta_steps`` gradient steps;
2. every visited state is stored with the teacher's label, as (scene, view, target,
   action): the buffer keeps the latest ``buffer_size`` of them;
3. a gradient step of cross-entropy on ``batch_size`` states drawn from the buffer,
   each re-observed from the simulator (fresh point samples, as in imitation).

With ``labels = "set"`` a state is stored with every action the teacher counts as
optimal (for ``oracle-path``, all the moves on some shortest path; ties are common
on the grid), and the loss is the negative log of the probability the student puts
on that set: the student is free to prefer whichever optimal move its observation
predicts best, instead of fitting the teacher's random tie-break. ``one`` (the
default) is the plain cross-entropy on the action the teacher took.

The teacher (``teacher``) is privileged: it reads the true visibility, which the
student never sees. ``oracle-greedy`` (:func:`redsim.policies.baselines.greedy_actions`)
moves to the best neighbour and grasps at a local maximum of psi; ``oracle-path``
(:func:`redsim.policies.baselines.path_actions`) walks the shortest path to the
nearest view with psi > delta, so its grasp label means "psi > delta here" and its
moves are not stopped by local maxima.

A state's label does not depend on the path that led there, but what the student can
tell about the scene does: one view shows little of where the target becomes visible,
and the views before it show more (whether the last move helped). A recurrent student
(an LSTM after the pooled features, ``--lstm N``) is trained on whole episodes: each
finished collection episode is stored as the sequence of its states and labels (the
latest ``buffer_size // max_steps`` episodes), and a gradient step re-observes a batch of
them (whole episodes, about ``batch_size`` states in all) and unrolls the LSTM over each
from a zero state, as it acts (back-propagation through the whole episode). During
collection the student carries its LSTM state through each episode.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch.nn import functional as F

from redsim.envs.rewards import GRASP, NUM_ACTIONS, move
from redsim.envs.simulator import EmbodiedSimulator
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointTaskConfig
from redsim.errors import InvalidValueError, UnknownNameError
from redsim.policies.baselines import (
    greedy_actions,
    greedy_optimal,
    path_actions,
    path_optimal,
)
from redsim.policies.networks import ActorCritic, obs_to_tensors

TEACHERS = ("oracle-greedy", "oracle-path")
LABELS = ("one", "set")


@dataclasses.dataclass(frozen=True)
class DAggerConfig:
    """DAgger settings (module docstring)."""

    teacher: str = "oracle-greedy"
    labels: str = "one"
    """``one`` (the teacher's action) or ``set`` (every action it counts as optimal)."""
    num_envs: int = 64
    rollout_steps: int = 4
    collect_every: int = 1
    """Gradient steps between two collections."""
    beta_start: float = 1.0
    beta_steps: int = 1000
    """Gradient steps over which beta falls linearly from ``beta_start`` to 0."""
    sample_student: bool = False
    """The student's actions during collection: sampled (True) or greedy (False)."""
    buffer_size: int = 200_000
    batch_size: int = 256
    lr: float = 1e-3
    max_grad_norm: float = 20.0
    goal_margin: float = 0.0
    """``oracle-path`` only: the teacher walks to the nearest view with psi above delta +
    this margin (where the target has such a view; else above delta) and grasps only
    there, so the student learns to grasp well inside the success region rather than on
    its border, where one observation tells psi 0.85 from 0.95 least well."""
    aux_visibility_coef: float = 0.0
    """Weight of an auxiliary loss (0: none): a linear head on the trunk regresses the
    target's true psi at the state's view and after each of the 4 moves (as the A2C
    recipe's; training-time supervision only, the student acts on its observation)."""

    def __post_init__(self) -> None:
        if self.teacher not in TEACHERS:
            raise UnknownNameError("DAgger teacher", self.teacher, TEACHERS)
        if self.labels not in LABELS:
            raise UnknownNameError("DAgger labels", self.labels, LABELS)
        for name in (
            "num_envs",
            "rollout_steps",
            "collect_every",
            "buffer_size",
            "batch_size",
            "beta_steps",
        ):
            if getattr(self, name) < 1:
                raise InvalidValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.beta_start <= 1.0:
            raise InvalidValueError(f"beta_start must be in [0, 1], got {self.beta_start}")
        if self.lr <= 0 or self.max_grad_norm <= 0:
            raise InvalidValueError("lr and max_grad_norm must be > 0")
        if not (np.isfinite(self.goal_margin) and 0 <= self.goal_margin < 1):
            raise InvalidValueError(f"goal_margin must be in [0, 1), got {self.goal_margin}")
        if self.goal_margin and self.teacher != "oracle-path":
            raise InvalidValueError("goal_margin is for the oracle-path teacher")
        if not (np.isfinite(self.aux_visibility_coef) and self.aux_visibility_coef >= 0):
            raise InvalidValueError(
                f"aux_visibility_coef must be >= 0, got {self.aux_visibility_coef}"
            )


class DAggerLearner:
    """The student, its optimizer, the collection environments and the state buffer."""

    def __init__(
        self,
        net: ActorCritic,
        sim: EmbodiedSimulator,
        config: DAggerConfig,
        task: ViewpointTaskConfig,
        seed: int,
    ) -> None:
        self.net, self.sim, self.config = net, sim, config
        self.inputs = net.config.simulator_inputs
        task = dataclasses.replace(task, **self.inputs)
        self.delta = task.delta
        self.env = BatchedViewpointEnv(sim, task, config.num_envs, seed=seed)
        self.obs: dict[str, NDArray[Any]] = self.env.reset()
        self.rng = np.random.default_rng(seed + 7919)
        self.generator = torch.Generator().manual_seed(seed)
        params = list(net.parameters())
        self.aux_head: torch.nn.Linear | None = None
        if config.aux_visibility_coef:
            self.aux_head = torch.nn.Linear(net.trunk_dim, NUM_ACTIONS)
            params += list(self.aux_head.parameters())
        self.optimizer = torch.optim.Adam(params, lr=config.lr)
        n = config.buffer_size
        # scene, view, target, label: the teacher's action, or with labels = "set" the
        # bit mask of its optimal actions (bit a for action a)
        self.buffer = np.zeros((n, 4), dtype=np.int64)
        self.stored = 0  # rows written so far (the ring's write position is stored % n)
        # recurrent students: whole episodes (rows padded to the step cap) and the
        # collection episodes in progress
        self.recurrent = net.recurrent
        cap, t_max = max(1, n // task.episode.max_steps), task.episode.max_steps
        shape = (cap, t_max, 4) if self.recurrent else (0, t_max, 4)
        self.episodes = np.zeros(shape, dtype=np.int64)
        self.episode_length = np.zeros(len(self.episodes), dtype=np.int64)
        self.episodes_stored = 0
        self.partial = np.zeros((config.num_envs if self.recurrent else 0, t_max, 4), np.int64)
        self.partial_length = np.zeros(len(self.partial), dtype=np.int64)
        self.hidden = net.initial_state(config.num_envs)
        self.steps = 0
        self.env_steps = 0
        self._episodes = {"n": 0, "success": 0, "length": 0}

    @property
    def beta(self) -> float:
        c = self.config
        return c.beta_start * max(0.0, 1.0 - self.steps / c.beta_steps)

    def teacher_actions(self) -> NDArray[np.int64]:
        """The teacher's action in every collection environment's current state."""
        return self._teacher()[0]

    def _teacher(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The teacher's actions and the labels to store (actions, or optimal-set masks)."""
        env = self.env
        nb_psi = env.neighbour_psi()
        if self.config.teacher == "oracle-path":
            m = self.config.goal_margin
            dist = env.neighbour_goal_distance(margin=m)
            goal = env.goal_threshold(margin=m) if m else self.delta
            actions = path_actions(env.psi, nb_psi, dist, goal, self.rng)
            optimal = path_optimal(env.psi, dist, goal)
        else:
            actions = greedy_actions(env.psi, nb_psi, self.delta, self.rng)
            optimal = greedy_optimal(actions, nb_psi)
        if self.config.labels == "one":
            return actions, actions
        optimal[np.arange(len(actions)), actions] = True  # the taken action is always in it
        return actions, (optimal * (1 << np.arange(optimal.shape[1]))).sum(axis=1)

    def collect(self) -> None:
        """``rollout_steps`` steps of every environment, each state stored with its label."""
        c, env, net = self.config, self.env, self.net
        net.eval()
        for _ in range(c.rollout_steps):
            label, stored = self._teacher()
            rows = np.stack([env.scene, env.view, env.target, stored], axis=1)
            if self.recurrent:
                self.partial[np.arange(len(rows)), self.partial_length] = rows
                self.partial_length += 1
            else:
                self._store(rows)
            with torch.no_grad():
                logits, _, self.hidden = net(obs_to_tensors(self.obs, net.config), self.hidden)
            if c.sample_student:
                own = torch.multinomial(torch.softmax(logits, -1), 1, generator=self.generator)
                student = own.squeeze(1).numpy()
            else:
                student = logits.argmax(-1).numpy()
            use_teacher = self.rng.random(len(label)) < self.beta
            actions = np.where(use_teacher, label, student)
            self.obs, _, done, info = env.step(actions)
            self.env_steps += len(actions)
            if self.recurrent:
                self._store_episodes(np.flatnonzero(done))
            ep = self._episodes
            ep["n"] += int(done.sum())
            ep["success"] += int(info["success"][done].sum())
            ep["length"] += int(info["episode_length"][done].sum())

    def _store(self, rows: NDArray[np.int64]) -> None:
        n = self.config.buffer_size
        at = (self.stored + np.arange(len(rows))) % n
        self.buffer[at] = rows
        self.stored += len(rows)

    def _store_episodes(self, ended: NDArray[np.int64]) -> None:
        """Store the finished collection episodes ``ended`` and restart their LSTM state."""
        if not len(ended):
            return
        cap = len(self.episodes)
        at = (self.episodes_stored + np.arange(len(ended))) % cap
        self.episodes[at] = self.partial[ended]
        self.episode_length[at] = self.partial_length[ended]
        self.episodes_stored += len(ended)
        self.partial_length[ended] = 0
        assert self.hidden is not None
        for h in self.hidden:
            h[torch.from_numpy(ended)] = 0.0

    def _sample(self) -> tuple[NDArray[np.int64], torch.Tensor | None]:
        """Training rows: ``batch_size`` stored states, or (recurrent) whole stored
        episodes, about ``batch_size`` states in all, and their lengths."""
        c = self.config
        if not self.recurrent:
            size = min(self.stored, c.buffer_size)
            return self.buffer[self.rng.integers(0, size, size=c.batch_size)], None
        size = min(self.episodes_stored, len(self.episodes))
        assert size > 0, "update() collects until an episode has finished"
        pick = self.rng.integers(0, size, size=c.batch_size)
        lengths = self.episode_length[pick]
        keep = max(1, int(np.searchsorted(np.cumsum(lengths), c.batch_size, side="right")))
        pick, lengths = pick[:keep], lengths[:keep]
        valid = np.arange(self.episodes.shape[1])[None, :] < lengths[:, None]
        return self.episodes[pick][valid], torch.from_numpy(lengths)

    def update(self) -> dict[str, Any]:
        """Collect (every ``collect_every`` steps), then one gradient step."""
        c, net = self.config, self.net
        if self.steps % c.collect_every == 0:
            self.collect()
            while self.recurrent and self.episodes_stored == 0:
                self.collect()  # the first update waits for a finished episode
        rows, lengths = self._sample()
        obs = self.sim.observe_batch(
            rows[:, 0], rows[:, 1], rows[:, 2], self.rng, poses=False, **self.inputs
        )
        net.train()
        tensors = obs_to_tensors(obs, net.config)
        x = net.trunk(tensors)[0] if lengths is None else net.sequence_trunk(tensors, lengths)
        logits = net.policy_head(x)
        if c.labels == "set":
            bits = torch.from_numpy(rows[:, 3])[:, None] >> torch.arange(logits.shape[1])
            optimal = (bits & 1).bool()
            in_set = torch.logsumexp(logits.masked_fill(~optimal, -torch.inf), dim=-1)
            loss = (torch.logsumexp(logits, dim=-1) - in_set).mean()
            hit = optimal.gather(1, logits.argmax(-1, keepdim=True)).squeeze(1)
            accuracy = float(hit.float().mean())
        else:
            target = torch.from_numpy(rows[:, 3])
            loss = F.cross_entropy(logits, target)
            accuracy = float((logits.argmax(-1) == target).float().mean())
        extra: dict[str, float] = {}
        if self.aux_head is not None:
            aux = self._aux_loss(self.aux_head(x), rows)
            loss = loss + c.aux_visibility_coef * aux
            extra["aux_loss"] = float(aux.detach())
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(
            [p for group in self.optimizer.param_groups for p in group["params"]], c.max_grad_norm
        )
        self.optimizer.step()
        self.steps += 1
        ep, self._episodes = self._episodes, {"n": 0, "success": 0, "length": 0}
        return {
            "loss": float(loss.detach()),
            "accuracy": accuracy,
            "grad_norm": float(grad_norm),
            "beta": self.beta,
            "episodes": ep["n"],
            "successes": ep["success"],
            "sum_length": float(ep["length"]),
            **extra,
        }

    def _aux_loss(self, pred: torch.Tensor, rows: NDArray[np.int64]) -> torch.Tensor:
        """Mean squared error of the predicted psi of the stored states (their view, then
        after L R U D; moves off the grid or to a missing view are left out)."""
        sim = self.sim
        scenes, views, targets = rows[:, 0], rows[:, 1], rows[:, 2]
        cols = (sim.instance_ids[scenes] == targets[:, None]).argmax(axis=1)
        actions = np.array([GRASP, *range(NUM_ACTIONS - 1)], dtype=np.int64)
        at = np.repeat(views[:, None], NUM_ACTIONS, axis=1)
        new, valid = move(at, np.broadcast_to(actions, at.shape))
        valid &= sim.present[scenes[:, None], new]
        psi = sim.visibility[scenes[:, None], new, cols[:, None]]
        target = torch.from_numpy(psi.astype(np.float32))
        mask = torch.from_numpy(valid.astype(np.float32))
        return ((pred - target).pow(2) * mask).sum(-1).mean() / NUM_ACTIONS

    def state(self) -> dict[str, Any]:
        size = min(self.stored, self.config.buffer_size)
        return {
            "optimizer": self.optimizer.state_dict(),
            "aux_head": None if self.aux_head is None else self.aux_head.state_dict(),
            "rng": self.rng.bit_generator.state,
            "generator": self.generator.get_state(),
            "env": self.env.get_state(),
            "obs": {
                k: torch.from_numpy(np.ascontiguousarray(v).copy()) for k, v in self.obs.items()
            },
            "buffer": torch.from_numpy(self.buffer[:size].copy()),
            **self._recurrent_state(),
            "stored": self.stored,
            "steps": self.steps,
            "env_steps": self.env_steps,
        }

    def _recurrent_state(self) -> dict[str, Any]:
        if not self.recurrent:
            return {}
        assert self.hidden is not None
        n = min(self.episodes_stored, len(self.episodes))
        return {
            "episodes": torch.from_numpy(self.episodes[:n].copy()),
            "episode_length": torch.from_numpy(self.episode_length[:n].copy()),
            "episodes_stored": self.episodes_stored,
            "partial": torch.from_numpy(self.partial.copy()),
            "partial_length": torch.from_numpy(self.partial_length.copy()),
            "hidden": (self.hidden[0].clone(), self.hidden[1].clone()),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        if self.aux_head is not None:
            self.aux_head.load_state_dict(state["aux_head"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        self.env.set_state(state["env"])
        self.obs = {k: v.numpy().copy() for k, v in state["obs"].items()}
        buf = state["buffer"].numpy()
        self.buffer[: len(buf)] = buf
        self.stored = int(state["stored"])
        if self.recurrent:
            n = min(int(state["episodes_stored"]), len(self.episodes))
            self.episodes[:n] = state["episodes"].numpy()
            self.episode_length[:n] = state["episode_length"].numpy()
            self.episodes_stored = int(state["episodes_stored"])
            self.partial[:] = state["partial"].numpy()
            self.partial_length[:] = state["partial_length"].numpy()
            self.hidden = (state["hidden"][0].clone(), state["hidden"][1].clone())
        self.steps = int(state["steps"])
        self.env_steps = int(state["env_steps"])
