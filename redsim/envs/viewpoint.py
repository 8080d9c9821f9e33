"""The viewpoint MDP on the Real Embodied Simulator: batched for training, dm_env for users.

:class:`BatchedViewpointEnv` steps B environments at once with numpy (no Python
loop per environment) and resets finished ones automatically.
:class:`ViewpointEnv` is a :class:`dm_env.Environment` over one of them.

An episode: a scene drawn from the split, then a start viewpoint and a target
drawn by the episode rules (:class:`~redsim.episode.rules.EpisodeRules`, the same
rules and chooser as the live benchmark), then moves until ``grasp`` or the step
cap (20). Success is a grasp at a viewpoint where the target's psi > delta. See
:mod:`redsim.envs.rewards` for actions and rewards.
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
from redsim.episode.rules import EpisodeRules, choose_episodes
from redsim.errors import DatasetError, InvalidValueError, UnknownNameError
from redsim.observation import ObservationConfig

ACTION_ENCODINGS = ("redsim", "released")


@dataclasses.dataclass(frozen=True)
class ViewpointTaskConfig:
    """Settings of the viewpoint MDP."""

    split: str = "train"
    """Scenes to draw from: ``train``, ``val``, ``test`` or ``all`` (ignored if ``scene_ids``)."""
    scene_ids: tuple[str, ...] | None = None
    """Explicit scenes instead of a split."""
    episode: EpisodeRules = dataclasses.field(default_factory=EpisodeRules)
    """Start view, target, delta and step cap."""
    invalid_move_penalty: float = rewards.INVALID_MOVE_PENALTY
    action_encoding: str = "redsim"
    """``redsim`` (L R U D grasp = 0..4) or ``released`` (grasp U D L R = 0..4)."""
    images: bool = False
    """Also observe the depth and target-mask images on the stride grid."""
    target_stats: bool = False
    """Also observe the target mask's statistics (``target_stats``, the k numbers of
    :func:`redsim.policies.networks.target_statistics`), served from the simulator's table:
    what a statistics-reading network needs, without the images."""
    rgb: bool = False
    """Also observe the RGB image on the stride grid (``rgb``, (h, w, 3) uint8): what a
    CNN on RGB + mask reads (with ``images`` for the mask)."""

    def __post_init__(self) -> None:
        if not isinstance(self.episode, EpisodeRules):
            raise InvalidValueError(
                f"episode must be an EpisodeRules, got {type(self.episode).__name__}"
            )
        if self.action_encoding not in ACTION_ENCODINGS:
            raise UnknownNameError("action encoding", self.action_encoding, ACTION_ENCODINGS)

    @property
    def delta(self) -> float:
        return self.episode.delta

    @property
    def max_steps(self) -> int:
        return self.episode.max_steps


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
        empty = [
            s for s, r in zip(ids, self.scene_rows, strict=True) if not simulator.present[r].any()
        ]
        if empty:
            raise DatasetError(
                f"{simulator.reader.root}: scenes {empty} have no usable view (an interrupted "
                "generation? run `redsim dataset generate` again, or `redsim dataset verify`)"
            )
        self.rng = np.random.default_rng(seed)
        self._present = simulator.present
        self._vis = simulator.visibility  # (S, 180, I)
        self._goal_dist: dict[float, NDArray[np.int32]] = {}  # per margin, on first use
        self._inst = simulator.instance_ids  # (S, I)
        self._candidates = cfg.episode.candidates(self._vis, self._inst > 0)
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
        n = len(idx)
        if n == 0:
            return
        scenes = self.scene_rows[self.rng.integers(0, len(self.scene_rows), size=n)]
        views, cols = choose_episodes(
            self.config.episode,
            self._vis[scenes],
            self._inst[scenes],
            self.rng,
            present=self._present[scenes],
            candidates=self._candidates[scenes],
        )
        self.scene[idx] = scenes
        self.view[idx] = views
        self.start_view[idx] = views
        self.target_col[idx] = cols
        self.target[idx] = self._inst[scenes, cols]
        self.steps[idx] = 0
        self.returns[idx] = 0.0
        self.psi[idx] = self._vis[scenes, views, cols]

    def _observe(self) -> dict[str, NDArray[Any]]:
        out = self.sim.observe_batch(
            self.scene,
            self.view,
            self.target,
            self.rng,
            images=self.config.images,
            target_stats=self.config.target_stats,
            rgb=self.config.rgb,
            poses=False,
        )
        out.pop("world_T_cam", None)
        return out

    def reset(self) -> dict[str, NDArray[Any]]:
        self._begin(self._all)
        return self._observe()

    _STATE = ("scene", "view", "target", "target_col", "steps", "returns", "psi", "start_view")

    def get_state(self) -> dict[str, Any]:
        """The episodes in progress and the random stream, as tensors (a checkpoint's
        ``weights_only`` load reads them); :meth:`set_state` continues exactly."""
        import torch

        return {
            "rng": self.rng.bit_generator.state,
            **{k: torch.from_numpy(getattr(self, k).copy()) for k in self._STATE},
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        for k in self._STATE:
            getattr(self, k)[...] = state[k].numpy()

    def neighbour_psi(self, idx: NDArray[np.integer] | None = None) -> NDArray[np.float64]:
        """(n, 5) true psi after each action from the current views of environments
        ``idx`` (all by default): NaN for an invalid move, the current psi for the grasp.
        Privileged: for reference policies and teachers, never for a learned policy."""
        rows = self._all if idx is None else np.asarray(idx, dtype=np.int64)
        scene = self.scene[rows][:, None]
        actions = np.arange(rewards.NUM_ACTIONS)[None, :]
        new, valid = rewards.move(self.view[rows][:, None], actions)
        valid = valid & self._present[scene, new]
        psi = self._vis[scene, new, self.target_col[rows][:, None]].astype(np.float64)
        return np.where(valid, psi, np.nan)

    def psi_map(self, idx: NDArray[np.integer] | None = None) -> NDArray[np.float64]:
        """(n, 180) the target's true psi at every grid view of environments ``idx`` (all
        by default), NaN at views the scene does not have. Privileged, like
        :meth:`neighbour_psi`."""
        rows = self._all if idx is None else np.asarray(idx, dtype=np.int64)
        scene = self.scene[rows]
        psi = self._vis[scene, :, self.target_col[rows]].astype(np.float64)
        return np.where(self._present[scene], psi, np.nan)

    def neighbour_goal_distance(
        self, idx: NDArray[np.integer] | None = None, margin: float = 0.0
    ) -> NDArray[np.int64]:
        """(n, 5) moves to the nearest goal view after each action
        (:func:`redsim.policies.baselines.goal_distances`; UNREACHABLE for an invalid
        move or no such view, the current view's for the grasp). A goal view has true psi
        above :meth:`goal_threshold` (delta with ``margin`` 0). Privileged: for the
        ``oracle-path`` teacher. The distances of every (scene, target) are computed once
        per margin."""
        from redsim.policies.baselines import UNREACHABLE, goal_distances

        if margin not in self._goal_dist:  # (S, 180, I)
            psi = np.where(self._present[:, :, None], self._vis, np.nan)
            threshold = self._thresholds(margin)[:, None, :]  # (S, 1, I)
            self._goal_dist[margin] = np.moveaxis(
                goal_distances(np.moveaxis(psi, 1, 2), np.moveaxis(threshold, 1, 2)), 2, 1
            )
        rows = self._all if idx is None else np.asarray(idx, dtype=np.int64)
        scene = self.scene[rows][:, None]
        new, valid = rewards.move(self.view[rows][:, None], np.arange(rewards.NUM_ACTIONS)[None, :])
        dist = self._goal_dist[margin][scene, new, self.target_col[rows][:, None]]
        return np.where(valid, dist, UNREACHABLE).astype(np.int64)

    def goal_threshold(
        self, idx: NDArray[np.integer] | None = None, margin: float = 0.0
    ) -> NDArray[np.float64]:
        """(n,) the psi a goal view must exceed for each environment's target: delta +
        ``margin`` where some view of the scene shows the target that well, else delta
        (privileged, like the goal distances)."""
        rows = self._all if idx is None else np.asarray(idx, dtype=np.int64)
        return self._thresholds(margin)[self.scene[rows], self.target_col[rows]]

    def _thresholds(self, margin: float) -> NDArray[np.float64]:
        """(S, I) goal thresholds of every scene's targets."""
        delta = float(self.config.delta)
        if margin == 0.0:
            return np.full(self._vis.shape[::2], delta)
        best = np.where(self._present[:, :, None], self._vis, -np.inf).max(axis=1)
        return np.where(best > delta + margin, delta + margin, delta)

    def decode_actions(self, actions: NDArray[np.integer]) -> NDArray[np.int64]:
        """Checked actions in the redsim encoding (see :func:`rewards.validate_actions`)."""
        a = rewards.validate_actions(actions, (self.batch_size,))
        return rewards.RELEASED_TO_REDSIM[a] if self.config.action_encoding == "released" else a

    def step(
        self, actions: NDArray[np.integer]
    ) -> tuple[
        dict[str, NDArray[Any]], NDArray[np.float64], NDArray[np.bool_], dict[str, NDArray[Any]]
    ]:
        return self._advance(self.decode_actions(actions))

    def _advance(
        self, a: NDArray[np.int64]
    ) -> tuple[
        dict[str, NDArray[Any]], NDArray[np.float64], NDArray[np.bool_], dict[str, NDArray[Any]]
    ]:
        """:meth:`step` with checked actions in the redsim encoding."""
        cfg = self.config
        before = self.psi
        new_view, valid = rewards.move(self.view, a)
        valid &= self._present[self.scene, new_view]  # a missing view is not a move
        new_view = np.where(valid, new_view, self.view)
        after = self._vis[self.scene, new_view, self.target_col].astype(np.float64)
        r = rewards.reward(
            before,
            after,
            a,
            valid,
            cfg.delta,
            cfg.invalid_move_penalty,
            scheme=cfg.episode.reward,
            steps_before=self.steps,
            max_steps=cfg.max_steps,
        )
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

    def _advance_one(
        self, a: int
    ) -> tuple[
        dict[str, NDArray[Any]], NDArray[np.float64], NDArray[np.bool_], dict[str, NDArray[Any]]
    ]:
        """:meth:`_advance` for one environment in Python scalars (the dm_env's step):
        the same arithmetic in the same float64 order, so the same results, at about
        half the cost of the array path for B = 1."""
        cfg = self.config
        scene, view, col = int(self.scene[0]), int(self.view[0]), int(self.target_col[0])
        before = float(self.psi[0])
        new_view = int(rewards._NEXT_VIEW[view, a])
        valid = bool(rewards._VALID_MOVE[view, a]) and bool(self._present[scene, new_view])
        if not valid:
            new_view = view
        after = float(self._vis[scene, new_view, col])
        grasp = a == rewards.GRASP
        released = cfg.episode.reward == "released"
        t = int(self.steps[0])
        if not valid:
            r = float(cfg.invalid_move_penalty)
        elif not grasp:
            r = after - before
        elif released:
            r = (after - before) + (
                rewards.GRASP_SUCCESS_REWARD * before
                if before > cfg.delta
                else rewards.RELEASED_FAILURE_BASE
                - (1.0 - before)
                + rewards.RELEASED_FAILURE_PER_STEP * (cfg.max_steps - t)
            )
        else:
            r = (after - before) + (
                rewards.GRASP_SUCCESS_REWARD
                if before > cfg.delta
                else before + rewards.GRASP_FAILURE_OFFSET
            )
        if released and not grasp and t + 1 >= cfg.max_steps:
            r = rewards.RELEASED_CAP_PENALTY
        self.view = np.array([new_view], dtype=np.int64)
        self.psi = np.array([after])
        self.steps += 1
        self.returns += r
        truncated = bool(self.steps[0] >= cfg.max_steps) and not grasp
        done = grasp or truncated
        info = {
            "psi": np.array([after]),
            "success": np.array([grasp and after > cfg.delta]),
            "grasped": np.array([grasp]),
            "truncated": np.array([truncated]),
            "valid_move": np.array([valid]),
            "view": np.array([new_view], dtype=np.int64),
            "episode_return": self.returns.copy(),
            "episode_length": self.steps.copy(),
        }
        if done:
            self._begin(self._all)
        return self._observe(), np.array([r]), np.array([done]), info


class ViewpointEnv(dm_env.Environment):
    """The viewpoint MDP as a :class:`dm_env.Environment` (one environment).

    Observation: ``points`` (N, 4) float32 — camera-frame xyz and the target flag
    (+1 / -1); with ``images`` also ``depth`` (h, w) float32 [m] and ``mask`` (h, w)
    float32 (1 on the target); with ``target_stats`` also ``target_stats`` (7,) float32;
    with ``rgb`` also ``rgb`` (h, w, 3) uint8. Actions: a discrete index (see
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
        detector: str = "oracle",
    ) -> ViewpointEnv:
        """``detector``: whose target flags the points carry (:class:`EmbodiedSimulator`)."""
        return cls(EmbodiedSimulator(dataset, observation, noise, detector=detector), config, seed)

    # ---- dm_env

    def reset(self) -> dm_env.TimeStep:
        obs = self._env.reset()
        self._needs_reset = False
        self._success = False
        return dm_env.restart(self._one(obs))

    def step(self, action: Any) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        a = rewards.validate_action(action)
        if self._config.action_encoding == "released":
            a = int(rewards.RELEASED_TO_REDSIM[a])
        env = self._env
        # keep the finished episode's last observation: the batched env restarts at once
        scene, target = env.scene.copy(), env.target.copy()
        obs, r, done, info = env._advance_one(a)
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
                scene,
                info["view"],
                target,
                env.rng,
                images=self._config.images,
                target_stats=self._config.target_stats,
                rgb=self._config.rgb,
                poses=False,
            )
            last.pop("world_T_cam", None)
            if info["truncated"][0]:
                return dm_env.truncation(reward, self._one(last))
            return dm_env.termination(reward, self._one(last))
        return dm_env.transition(reward, self._one(obs))

    def _one(self, batch: dict[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
        out = {"points": batch["points"][0]}
        if self._config.images:
            out["depth"] = batch["depth"][0]
            out["mask"] = batch["target_mask"][0].astype(np.float32)
        if self._config.target_stats:
            out["target_stats"] = batch["target_stats"][0]
        if self._config.rgb:
            out["rgb"] = batch["rgb"][0]
        return out

    def observation_spec(self) -> dict[str, specs.Array]:
        n = self._env.sim.obs_config.num_points
        spec = {"points": specs.Array((n, 4), np.float32, name="points")}
        if self._config.images:
            h, w = self._env.sim.grid_hw
            spec["depth"] = specs.Array((h, w), np.float32, name="depth")
            spec["mask"] = specs.BoundedArray((h, w), np.float32, 0.0, 1.0, name="mask")
        if self._config.target_stats:
            from redsim.policies.networks import NUM_TARGET_STATS

            spec["target_stats"] = specs.Array((NUM_TARGET_STATS,), np.float32, name="target_stats")
        if self._config.rgb:
            h, w = self._env.sim.grid_hw
            spec["rgb"] = specs.BoundedArray((h, w, 3), np.uint8, 0, 255, name="rgb")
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
        vis = self._env.sim.visibility
        return rewards.neighbour_psi(view, lambda v: float(vis[scene, v, col]))

    def psi_map(self) -> NDArray[np.float64]:
        """The target's true psi at every grid view (privileged: for baselines)."""
        scene, _, target, _ = self._current()
        col = self._env.sim.instance_column(scene, target)
        psi = self._env.sim.visibility[scene, :, col].astype(np.float64)
        return np.where(self._env.sim.present[scene], psi, np.nan)
