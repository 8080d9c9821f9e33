"""The viewpoint MDP on the Real Embodied Simulator: batched for training, dm_env for users.

:class:`BatchedViewpointEnv` steps B environments at once with numpy (no Python
loop per environment) and resets finished ones automatically.
:class:`ViewpointEnv` is a :class:`dm_env.Environment` over one of them.

An episode: a scene drawn from the split, a start viewpoint (uniform over the 180
or fixed), a target (the least visible object at the start view, as released; or
uniform; or fixed), then moves until ``grasp`` or the step cap (20). Success is a
grasp at a viewpoint where the target's psi > delta. See :mod:`redsim.envs.rewards`
for actions and rewards.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import dm_env
import numpy as np
from dm_env import specs
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.envs import rewards
from redsim.envs.simulator import EmbodiedSimulator, NoiseConfig
from redsim.errors import InvalidValueError, UnknownNameError
from redsim.observation import ObservationConfig

TARGET_RULES = ("least_visible", "uniform", "fixed")
START_RULES = ("uniform", "fixed")
ACTION_ENCODINGS = ("redsim", "released")


@dataclasses.dataclass(frozen=True)
class ViewpointTaskConfig:
    """Settings of the viewpoint MDP."""

    split: str = "train"
    """Scenes to draw from: ``train``, ``val``, ``test`` or ``all`` (ignored if ``scene_ids``)."""
    scene_ids: tuple[str, ...] | None = None
    """Explicit scenes instead of a split."""
    delta: float = rewards.DEFAULT_DELTA
    """Visibility above which a grasp succeeds (paper 0.9, released code 0.85)."""
    max_steps: int = 20
    """Step cap; the episode is truncated after this many actions."""
    invalid_move_penalty: float = rewards.INVALID_MOVE_PENALTY
    target_rule: str = "least_visible"
    """``least_visible`` (at the start view, among visible candidates, as released),
    ``uniform`` (among the candidates) or ``fixed`` (``target_instance``)."""
    target_instance: int | None = None
    achievable_only: bool = True
    """Draw targets only among objects that some viewpoint shows with psi > delta (a target
    no viewpoint reveals cannot be grasped successfully by any policy). The released code
    has no such filter; set False to reproduce it exactly."""
    start_rule: str = "uniform"
    """``uniform`` over the 180 viewpoints or ``fixed`` (``start_view``)."""
    start_view: int | None = None
    action_encoding: str = "redsim"
    """``redsim`` (L R U D grasp = 0..4) or ``released`` (grasp U D L R = 0..4)."""
    images: bool = False
    """Also observe the depth and target-mask images on the stride grid."""

    def __post_init__(self) -> None:
        if self.target_rule not in TARGET_RULES:
            raise UnknownNameError("target rule", self.target_rule, TARGET_RULES)
        if self.start_rule not in START_RULES:
            raise UnknownNameError("start rule", self.start_rule, START_RULES)
        if self.action_encoding not in ACTION_ENCODINGS:
            raise UnknownNameError("action encoding", self.action_encoding, ACTION_ENCODINGS)
        if self.target_rule == "fixed" and self.target_instance is None:
            raise InvalidValueError("target_rule 'fixed' needs target_instance")
        if self.start_rule == "fixed" and (
            self.start_view is None or not 0 <= self.start_view < geo.NUM_VIEWPOINTS
        ):
            raise InvalidValueError(
                f"start_rule 'fixed' needs start_view in 0..{geo.NUM_VIEWPOINTS - 1}"
            )
        if not 0.0 <= self.delta <= 1.0:
            raise InvalidValueError(f"delta {self.delta} must be in [0, 1]")
        if self.max_steps < 1:
            raise InvalidValueError("max_steps must be >= 1")


class BatchedViewpointEnv:
    """B viewpoint MDPs stepped together.

    ``reset()`` returns the first observations; ``step(actions)`` returns
    ``(observations, rewards, dones, info)``. Finished environments restart at
    once: the observation returned for them is their next episode's first one, and
    ``info`` holds what their episode ended with (``psi``, ``success``,
    ``truncated``, ``episode_return``, ``episode_length``).
    """

    def __init__(
        self,
        simulator: EmbodiedSimulator,
        config: ViewpointTaskConfig | None = None,
        batch_size: int = 1,
        seed: int = 0,
    ) -> None:
        if batch_size < 1:
            raise InvalidValueError(f"batch_size must be >= 1, got {batch_size}")
        self.sim = simulator
        self.config = config or ViewpointTaskConfig()
        self.batch_size = batch_size
        cfg = self.config
        ids = cfg.scene_ids if cfg.scene_ids is not None else simulator.reader.split(cfg.split)
        if not ids:
            raise InvalidValueError(f"split {cfg.split!r} of {simulator.reader.root} has no scenes")
        self.scene_rows = np.array([simulator.scene_index(s) for s in ids], dtype=np.int64)
        self.rng = np.random.default_rng(seed)
        self._present = simulator.present
        self._vis = simulator.visibility  # (S, 180, I)
        self._inst = simulator.instance_ids  # (S, I)
        exists = self._inst > 0
        best = self._vis.max(axis=1)  # (S, I) best psi over the views
        achievable = exists & (best > self.config.delta)
        if self.config.achievable_only:
            # scenes without any achievable object keep all their objects as candidates
            self._candidates = np.where(achievable.any(axis=1, keepdims=True), achievable, exists)
        else:
            self._candidates = exists
        b = batch_size
        self.scene = np.zeros(b, dtype=np.int64)
        self.view = np.zeros(b, dtype=np.int64)
        self.target = np.zeros(b, dtype=np.int64)  # instance id
        self.target_col = np.zeros(b, dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.returns = np.zeros(b, dtype=np.float64)
        self.psi = np.zeros(b, dtype=np.float64)
        self.start_view = np.zeros(b, dtype=np.int64)
        self._all = np.arange(b)

    # ------------------------------------------------------------------ episodes

    def _begin(self, idx: NDArray[np.int64]) -> None:
        """Start new episodes in environments ``idx``."""
        cfg, rng, n = self.config, self.rng, len(idx)
        if n == 0:
            return
        scenes = self.scene_rows[rng.integers(0, len(self.scene_rows), size=n)]
        if cfg.start_rule == "fixed":
            views = np.full(n, cfg.start_view, dtype=np.int64)
        else:
            views = self._draw_present_views(scenes)
        inst = self._inst[scenes]  # (n, I)
        candidates = self._candidates[scenes]
        if cfg.target_rule == "fixed":
            cols = np.argmax(inst == cfg.target_instance, axis=1)
            if not np.all(inst[np.arange(n), cols] == cfg.target_instance):
                raise InvalidValueError(
                    f"target instance {cfg.target_instance} is not in every scene"
                )
        else:
            psi0 = self._vis[scenes, views]  # (n, I)
            tie = rng.random(psi0.shape)
            if cfg.target_rule == "uniform":
                key = np.where(candidates, tie, np.inf)
            else:  # least visible among the visible; if none is visible, among all
                visible = candidates & (psi0 > 0)
                pool = np.where(visible.any(axis=1, keepdims=True), visible, candidates)
                key = np.where(pool, psi0 + 1e-9 * tie, np.inf)
            cols = np.argmin(key, axis=1)
        self.scene[idx] = scenes
        self.view[idx] = views
        self.start_view[idx] = views
        self.target_col[idx] = cols
        self.target[idx] = inst[np.arange(n), cols]
        self.steps[idx] = 0
        self.returns[idx] = 0.0
        self.psi[idx] = self._vis[scenes, views, cols]

    def _draw_present_views(self, scenes: NDArray[np.int64]) -> NDArray[np.int64]:
        views = self.rng.integers(0, geo.NUM_VIEWPOINTS, size=len(scenes))
        bad = ~self._present[scenes, views]
        while bad.any():  # incomplete scenes only
            views[bad] = self.rng.integers(0, geo.NUM_VIEWPOINTS, size=int(bad.sum()))
            bad = ~self._present[scenes, views]
        return views

    def _observe(self) -> dict[str, NDArray[Any]]:
        out = self.sim.observe_batch(
            self.scene, self.view, self.target, self.rng, images=self.config.images
        )
        out.pop("world_T_cam")
        return out

    def reset(self) -> dict[str, NDArray[Any]]:
        self._begin(self._all)
        return self._observe()

    def decode_actions(self, actions: NDArray[np.integer]) -> NDArray[np.int64]:
        actions = np.asarray(actions)
        if actions.shape != (self.batch_size,):
            raise InvalidValueError(
                f"actions must have shape ({self.batch_size},), got {actions.shape}"
            )
        if not np.issubdtype(actions.dtype, np.integer):
            if not np.all(np.isfinite(actions)) or not np.all(actions == np.round(actions)):
                raise InvalidValueError(
                    f"actions must be integers 0..{rewards.NUM_ACTIONS - 1}, got {actions}"
                )
            actions = actions.astype(np.int64)
        if actions.min() < 0 or actions.max() >= rewards.NUM_ACTIONS:
            raise InvalidValueError(
                f"actions must be in 0..{rewards.NUM_ACTIONS - 1} ({self.config.action_encoding} encoding), got {actions}"
            )
        a = actions.astype(np.int64)
        return rewards.RELEASED_TO_REDSIM[a] if self.config.action_encoding == "released" else a

    def step(
        self, actions: NDArray[np.integer]
    ) -> tuple[
        dict[str, NDArray[Any]], NDArray[np.float64], NDArray[np.bool_], dict[str, NDArray[Any]]
    ]:
        cfg = self.config
        a = self.decode_actions(actions)
        before = self.psi
        new_view, valid = rewards.move(self.view, a)
        valid &= self._present[self.scene, new_view]  # a missing view is not a move
        new_view = np.where(valid, new_view, self.view)
        after = self._vis[self.scene, new_view, self.target_col].astype(np.float64)
        r = rewards.reward(before, after, a, valid, cfg.delta, cfg.invalid_move_penalty)
        grasp = a == rewards.GRASP
        self.view = new_view
        self.psi = after
        self.steps += 1
        self.returns += r
        truncated = (self.steps >= cfg.max_steps) & ~grasp
        done = grasp | truncated
        info = {
            "psi": after.copy(),
            "success": grasp & (after > cfg.delta),
            "grasped": grasp.copy(),
            "truncated": truncated,
            "valid_move": valid,
            "view": new_view.copy(),
            "episode_return": self.returns.copy(),
            "episode_length": self.steps.copy(),
        }
        self._begin(np.flatnonzero(done))
        return self._observe(), r, done, info


class ViewpointEnv(dm_env.Environment):
    """The viewpoint MDP as a :class:`dm_env.Environment` (one environment).

    Observation: ``points`` (N, 4) float32 — camera-frame xyz and the target flag
    (+1 / -1); with ``images`` also ``depth`` (h, w) float32 [m] and ``mask`` (h, w)
    float32 (1 on the target). Actions: a discrete index (see
    :mod:`redsim.envs.rewards` for both encodings). Properties expose ``psi``,
    ``success``, ``viewpoint``, ``scene_id`` and ``target`` of the current episode.
    """

    def __init__(
        self,
        simulator: EmbodiedSimulator,
        config: ViewpointTaskConfig | None = None,
        seed: int = 0,
    ) -> None:
        self._env = BatchedViewpointEnv(simulator, config, batch_size=1, seed=seed)
        self._config = self._env.config
        self._needs_reset = True
        self._success = False

    @classmethod
    def from_dataset(
        cls,
        dataset: str,
        config: ViewpointTaskConfig | None = None,
        seed: int = 0,
        observation: ObservationConfig | None = None,
        noise: NoiseConfig | None = None,
    ) -> ViewpointEnv:
        return cls(EmbodiedSimulator(dataset, observation, noise), config, seed)

    # ---- dm_env

    def reset(self) -> dm_env.TimeStep:
        obs = self._env.reset()
        self._needs_reset = False
        self._success = False
        return dm_env.restart(self._one(obs))

    def step(self, action: Any) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        try:
            a = np.asarray([action]).reshape(1)
        except (TypeError, ValueError):
            raise InvalidValueError(
                f"action {action!r} is not an integer 0..{rewards.NUM_ACTIONS - 1}"
            ) from None
        env = self._env
        # keep the finished episode's last observation: the batched env restarts at once
        scene, target = env.scene.copy(), env.target.copy()
        obs, r, done, info = env.step(a)
        reward = float(r[0])
        if done[0]:
            self._needs_reset = True
            self._success = bool(info["success"][0])
            self._final = (
                int(scene[0]),
                int(info["view"][0]),
                int(target[0]),
                float(info["psi"][0]),
            )
            last = env.sim.observe_batch(
                scene, info["view"], target, env.rng, images=self._config.images
            )
            last.pop("world_T_cam")
            if info["truncated"][0]:
                return dm_env.truncation(reward, self._one(last))
            return dm_env.termination(reward, self._one(last))
        return dm_env.transition(reward, self._one(obs))

    def _one(self, batch: dict[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
        out = {"points": batch["points"][0]}
        if self._config.images:
            out["depth"] = batch["depth"][0]
            out["mask"] = batch["target_mask"][0].astype(np.float32)
        return out

    def observation_spec(self) -> dict[str, specs.Array]:
        n = self._env.sim.obs_config.num_points
        spec = {"points": specs.Array((n, 4), np.float32, name="points")}
        if self._config.images:
            h, w = self._env.sim.grid_hw
            spec["depth"] = specs.Array((h, w), np.float32, name="depth")
            spec["mask"] = specs.BoundedArray((h, w), np.float32, 0.0, 1.0, name="mask")
        return spec

    def action_spec(self) -> specs.DiscreteArray:
        return specs.DiscreteArray(rewards.NUM_ACTIONS, dtype=np.int64, name="action")

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, name="reward")

    # ---- state

    @property
    def batched(self) -> BatchedViewpointEnv:
        return self._env

    def _current(self) -> tuple[int, int, int, float]:
        if self._needs_reset and hasattr(self, "_final"):
            return self._final
        e = self._env
        return int(e.scene[0]), int(e.view[0]), int(e.target[0]), float(e.psi[0])

    @property
    def psi(self) -> float:
        """The target's visibility at the current viewpoint."""
        return self._current()[3]

    @property
    def success(self) -> bool:
        """Whether the last finished episode ended in a successful grasp."""
        return self._success

    @property
    def viewpoint(self) -> geo.Viewpoint:
        return geo.viewpoint_from_index(self._current()[1])

    @property
    def view_index(self) -> int:
        return self._current()[1]

    @property
    def scene_id(self) -> str:
        return self._env.sim.scene_ids[self._current()[0]]

    @property
    def target(self) -> int:
        """Instance id of the target."""
        return self._current()[2]

    @property
    def steps(self) -> int:
        return int(self._env.steps[0])

    def neighbour_psi(self) -> dict[int, float]:
        """True psi after each action from the current viewpoint (privileged: for baselines)."""
        scene, view, target, _ = self._current()
        col = self._env.sim.instance_column(scene, target)
        actions = np.arange(rewards.NUM_ACTIONS)
        new, valid = rewards.move(np.full(rewards.NUM_ACTIONS, view), actions)
        psi = self._env.sim.visibility[scene, new, col]
        return {
            int(a): (float(p) if ok else float("nan"))
            for a, p, ok in zip(actions, psi, valid, strict=True)
        }
