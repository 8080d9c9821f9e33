"""Gymnasium environments: the viewpoint MDP and the live active-grasp task.

Importing this module registers two environments (``pip install "redsim[gym]"``)::

    import gymnasium as gym
    import redsim.gym  # noqa: F401  (registers the ids)

    env = gym.make("redsim/Viewpoint-v0", data="data/red")      # the dataset-backed MDP
    obs, info = env.reset(seed=0)                                # obs: (1024, 4) float32
    obs, reward, terminated, truncated, info = env.step(4)       # L R U D grasp = 0..4

    live = gym.make("redsim/ActiveGrasp-v0", task="red_clutter")  # physics and rendering

* ``redsim/Viewpoint-v0`` (:class:`ViewpointGymEnv`): the viewpoint MDP on the Real
  Embodied Simulator (:class:`~redsim.envs.BatchedViewpointEnv` with one environment).
  ``Discrete(5)`` actions; the observation is the ``points`` box (N, 4): camera-frame
  xyz and the target flag (+1 / -1), or a ``Dict`` that adds, with ``images=True``, the
  stride-grid ``depth`` [m] and target ``mask``; with ``rgb=True`` the stride-grid colour
  image ``rgb`` (h, w, 3) uint8; with ``target_stats=True`` the seven ``target_stats`` of
  the target mask's outline (what the released CNN and the shipped PointNet read). A grasp *terminates* the episode; the
  step cap (20) *truncates* it. ``info`` holds ``psi``, ``success`` (a grasp at psi >
  delta), ``view``, ``valid_move``, ``scene_id`` and ``target``.
* ``redsim/ActiveGrasp-v0`` (:class:`ActiveGraspGymEnv`): the dm_control task of
  :mod:`redsim.suite` (the wrist camera moved by the arm, the grasp planned and executed
  on the UR5e), with the same action and observation layout; ``info`` adds the
  physical outcome after a grasp.
* :class:`ViewpointVectorEnv`: B viewpoint MDPs stepped together in NumPy, a
  ``gymnasium.vector.VectorEnv`` (``gym.make_vec("redsim/Viewpoint-v0", num_envs=64,
  vectorization_mode="vector_entrypoint", data=...)``). Finished environments restart
  in the same step (``AutoresetMode.SAME_STEP``): their final observation and info are
  in ``info["final_obs"]`` and ``info["final_info"]``, masked by ``info["_final_obs"]``.

Seeding: ``reset(seed=s)`` makes the episodes that follow a function of ``s``; without
a seed the first ``reset`` uses the constructor's ``seed`` (0), so runs repeat.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim.envs import rewards
from redsim.envs.simulator import EmbodiedSimulator, NoiseConfig
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointTaskConfig
from redsim.episode.rules import protocol_rules
from redsim.errors import InvalidValueError, RedsimError
from redsim.observation import ObservationConfig

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as exc:  # pragma: no cover - exercised without the extra
    raise RedsimError(
        'redsim.gym needs Gymnasium: pip install "redsim[gym]" (or pip install gymnasium)'
    ) from exc

VIEWPOINT_ID = "redsim/Viewpoint-v0"
ACTIVE_GRASP_ID = "redsim/ActiveGrasp-v0"
FINAL_STREAM = 0xF1
"""Final observations are drawn from their own generator (the seed and this), so the
episodes' stream is exactly :class:`BatchedViewpointEnv`'s with the same seed."""


MAX_DEPTH_M = 65.535
"""Largest depth a dataset can hold (uint16 millimetres): the bound of every coordinate."""


def points_space(num_points: int) -> spaces.Box:
    """(N, 4) camera-frame xyz [m] (z >= 0) and the target flag in [-1, 1]."""
    low = np.tile(np.array([-MAX_DEPTH_M, -MAX_DEPTH_M, 0.0, -1.0], np.float32), (num_points, 1))
    high = np.tile(
        np.array([MAX_DEPTH_M, MAX_DEPTH_M, MAX_DEPTH_M, 1.0], np.float32), (num_points, 1)
    )
    return spaces.Box(low, high, dtype=np.float32)


_Inputs = dict[str, bool]
"""Which observations beside the points (``images``, ``rgb``, ``target_stats``): the
switches of :meth:`EmbodiedSimulator.observe_batch`, passed to it as they are."""


def _inputs(cfg: ViewpointTaskConfig) -> _Inputs:
    return {"images": cfg.images, "rgb": cfg.rgb, "target_stats": cfg.target_stats}


def _viewpoint_space(sim: EmbodiedSimulator, inputs: _Inputs) -> spaces.Space[Any]:
    points = points_space(sim.obs_config.num_points)
    if not any(inputs.values()):
        return points
    h, w = sim.grid_hw
    boxes: dict[str, spaces.Space[Any]] = {"points": points}
    if inputs["images"]:
        boxes["depth"] = spaces.Box(0.0, MAX_DEPTH_M, (h, w), np.float32)
        boxes["mask"] = spaces.Box(0.0, 1.0, (h, w), np.float32)
    if inputs["rgb"]:
        boxes["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
    if inputs["target_stats"]:
        from redsim.policies.networks import NUM_TARGET_STATS

        # all >= 0; the outline's compactness (edges / sqrt(area) / 8) is the largest, at
        # most sqrt(area) / 2 <= sqrt(h w) / 2
        high = float(np.sqrt(h * w))
        boxes["target_stats"] = spaces.Box(0.0, high, (NUM_TARGET_STATS,), np.float32)
    return spaces.Dict(boxes)


def _viewpoint_obs(
    batch: dict[str, NDArray[Any]], inputs: _Inputs, index: Any = slice(None)
) -> Any:
    """The Gymnasium observation of ``batch[index]``: the points, or a dict that adds the
    grid depth and the target mask as float32 (``images``), the grid colour image
    (``rgb``) and the target statistics (``target_stats``)."""
    if not any(inputs.values()):
        return batch["points"][index]
    out = {"points": batch["points"][index]}
    if inputs["images"]:
        out["depth"] = batch["depth"][index]
        out["mask"] = batch["target_mask"][index].astype(np.float32)
    if inputs["rgb"]:
        out["rgb"] = batch["rgb"][index]
    if inputs["target_stats"]:
        out["target_stats"] = batch["target_stats"][index]
    return out


def _simulator(
    data: str | Path | None,
    simulator: EmbodiedSimulator | None,
    num_points: int,
    noise: NoiseConfig | None,
    detector: str = "oracle",
) -> EmbodiedSimulator:
    if simulator is not None:
        return simulator
    if data is None:
        raise InvalidValueError(
            f"{VIEWPOINT_ID} needs a dataset: gym.make({VIEWPOINT_ID!r}, data='DIR') "
            "(`redsim dataset generate --out DIR` makes one)"
        )
    return EmbodiedSimulator(
        data, ObservationConfig(num_points=num_points), noise, detector=detector
    )


def _task_config(
    task: ViewpointTaskConfig | None,
    *,
    split: str,
    delta: float | None,
    max_steps: int | None,
    images: bool,
    rgb: bool,
    target_stats: bool,
    action_encoding: str,
    protocol: str,
    achievable_only: bool,
    target_rule: str | None,
) -> ViewpointTaskConfig:
    """``task`` itself, or the task of the envs' keyword arguments."""
    if task is not None:
        return task
    import dataclasses

    rules = protocol_rules(protocol, achievable_only=achievable_only, target_rule=target_rule)
    if delta is not None:
        rules = dataclasses.replace(rules, delta=float(delta))
    if max_steps is not None:
        rules = dataclasses.replace(rules, max_steps=int(max_steps))
    return ViewpointTaskConfig(
        split=split,
        episode=rules,
        images=images,
        rgb=rgb,
        target_stats=target_stats,
        action_encoding=action_encoding,
    )


def _check_action(action: Any) -> int:
    try:
        return rewards.validate_action(np.asarray(action).item())
    except (ValueError, TypeError) as exc:
        raise InvalidValueError(
            f"action {action!r} is not one of 0..{rewards.NUM_ACTIONS - 1}"
        ) from exc


class ViewpointGymEnv(gym.Env[Any, np.int64]):
    """``redsim/Viewpoint-v0``: the dataset-backed viewpoint MDP (see the module doc).

    Args:
      data: a RED-format dataset folder (ours or the original layout).
      simulator: an :class:`EmbodiedSimulator` to share instead of ``data``.
      split: ``train``, ``val``, ``test`` or ``all``.
      num_points: points per observation (the paper: 3000).
      protocol: ``paper`` (its reward, delta 0.9, the least visible target) or
        ``released`` (the released code's reward with its cap penalty, delta 0.85, the
        1st or 2nd least visible target); see :mod:`redsim.episode.rules`.
      achievable_only: draw targets only among objects some view shows with psi > delta.
      target_rule: replace the protocol's target rule (``least``, ``released`` or
        ``random``), keeping its reward and delta.
      delta, max_steps: override the protocol's delta and the step cap (20).
      images: also observe the stride-grid depth and target mask.
      rgb: also observe the stride-grid colour image (the released CNN's input).
      target_stats: also observe the target mask's outline statistics (the shipped
        PointNet policies read them).
      action_encoding: ``redsim`` (L R U D grasp) or ``released`` (grasp U D L R).
      task: a full :class:`ViewpointTaskConfig` instead of the eleven above.
      noise: observation noise of the simulator.
      detector: whose target flags the points carry: ``oracle`` (ground truth) or a
        learned segmenter (``learned``, ``deeplab-*``), run once per view of the dataset.
      seed: the episodes' seed until ``reset(seed=...)`` gives another.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's convention)

    def __init__(
        self,
        data: str | Path | None = None,
        *,
        simulator: EmbodiedSimulator | None = None,
        split: str = "train",
        num_points: int = 1024,
        delta: float | None = None,
        max_steps: int | None = None,
        images: bool = False,
        rgb: bool = False,
        target_stats: bool = False,
        action_encoding: str = "redsim",
        protocol: str = "paper",
        achievable_only: bool = True,
        target_rule: str | None = None,
        task: ViewpointTaskConfig | None = None,
        noise: NoiseConfig | None = None,
        detector: str = "oracle",
        seed: int = 0,
    ) -> None:
        sim = _simulator(data, simulator, num_points, noise, detector)
        cfg = _task_config(
            task,
            split=split,
            delta=delta,
            max_steps=max_steps,
            images=images,
            rgb=rgb,
            target_stats=target_stats,
            action_encoding=action_encoding,
            protocol=protocol,
            achievable_only=achievable_only,
            target_rule=target_rule,
        )
        self._env = BatchedViewpointEnv(sim, cfg, batch_size=1, seed=seed)
        self._inputs = _inputs(cfg)
        self.observation_space = _viewpoint_space(sim, self._inputs)
        self.action_space = spaces.Discrete(rewards.NUM_ACTIONS)
        self._seeded = False
        self._default_seed = int(seed)
        self._done = True

    def _obs(self, batch: dict[str, NDArray[Any]]) -> Any:
        return _viewpoint_obs(batch, self._inputs, 0)

    def _info(self) -> dict[str, Any]:
        e = self._env
        return {
            "psi": float(e.psi[0]),
            "view": int(e.view[0]),
            "scene_id": e.sim.scene_ids[int(e.scene[0])],
            "target": int(e.target[0]),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            s = self._default_seed if seed is None else seed
            self._env.rng = np.random.default_rng(s)
            self._final_rng = np.random.default_rng([s, FINAL_STREAM])
            self._seeded = True
        obs = self._env.reset()
        self._done = False
        return self._obs(obs), self._info()

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise InvalidValueError("the episode is over: call reset() first")
        a = _check_action(action)
        e = self._env
        scene, target = e.scene.copy(), e.target.copy()
        obs, r, done, info = e.step(np.array([a]))
        out = {
            "psi": float(info["psi"][0]),
            "view": int(info["view"][0]),
            "valid_move": bool(info["valid_move"][0]),
            "success": bool(info["success"][0]),
            "scene_id": e.sim.scene_ids[int(scene[0])],
            "target": int(target[0]),
        }
        if not done[0]:
            return self._obs(obs), float(r[0]), False, False, out
        self._done = True
        last = e.sim.observe_batch(scene, info["view"], target, self._final_rng, **self._inputs)
        truncated = bool(info["truncated"][0])
        return self._obs(last), float(r[0]), not truncated, truncated, out


class ViewpointVectorEnv(VectorEnv[Any, Any, Any]):
    """B viewpoint MDPs stepped together (:class:`BatchedViewpointEnv`), same-step autoreset.

    Takes the arguments of :class:`ViewpointGymEnv` plus ``num_envs``.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium's convention)
        "render_modes": [],
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 16,
        data: str | Path | None = None,
        *,
        simulator: EmbodiedSimulator | None = None,
        split: str = "train",
        num_points: int = 1024,
        delta: float | None = None,
        max_steps: int | None = None,
        images: bool = False,
        rgb: bool = False,
        target_stats: bool = False,
        action_encoding: str = "redsim",
        protocol: str = "paper",
        achievable_only: bool = True,
        target_rule: str | None = None,
        task: ViewpointTaskConfig | None = None,
        noise: NoiseConfig | None = None,
        detector: str = "oracle",
        seed: int = 0,
    ) -> None:
        sim = _simulator(data, simulator, num_points, noise, detector)
        cfg = _task_config(
            task,
            split=split,
            delta=delta,
            max_steps=max_steps,
            images=images,
            rgb=rgb,
            target_stats=target_stats,
            action_encoding=action_encoding,
            protocol=protocol,
            achievable_only=achievable_only,
            target_rule=target_rule,
        )
        self._env = BatchedViewpointEnv(sim, cfg, batch_size=num_envs, seed=seed)
        self._inputs = _inputs(cfg)
        self.num_envs = num_envs
        self.single_observation_space = _viewpoint_space(sim, self._inputs)
        self.single_action_space = spaces.Discrete(rewards.NUM_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._default_seed = int(seed)
        self._seeded = False

    def _obs(self, batch: dict[str, NDArray[Any]]) -> Any:
        return _viewpoint_obs(batch, self._inputs)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if isinstance(seed, list):
            raise InvalidValueError(
                "ViewpointVectorEnv steps its environments with one generator: pass one int seed"
            )
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            s = self._default_seed if seed is None else seed
            self._env.rng = np.random.default_rng(s)
            self._final_rng = np.random.default_rng([s, FINAL_STREAM])
            self._seeded = True
        obs = self._env.reset()
        return self._obs(obs), {"psi": self._env.psi.copy(), "view": self._env.view.copy()}

    def step(self, actions: Any) -> tuple[Any, NDArray[Any], NDArray[Any], NDArray[Any], Any]:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise InvalidValueError(f"actions must have shape ({self.num_envs},), got {a.shape}")
        e = self._env
        scene, target = e.scene.copy(), e.target.copy()
        obs, r, done, info = e.step(a)
        truncated = info["truncated"]
        terminated = done & ~truncated
        infos: dict[str, Any] = {
            k: info[k] for k in ("psi", "success", "view", "valid_move", "grasped")
        }
        if done.any():
            idx = np.flatnonzero(done)
            last = e.sim.observe_batch(
                scene[idx],
                info["view"][idx],
                target[idx],
                self._final_rng,
                **self._inputs,
            )
            final_obs = np.empty(self.num_envs, dtype=object)
            final_info = np.empty(self.num_envs, dtype=object)
            for j, i in enumerate(idx):
                final_obs[i] = _viewpoint_obs(last, self._inputs, j)
                final_info[i] = {
                    "psi": float(info["psi"][i]),
                    "success": bool(info["success"][i]),
                    "episode_return": float(info["episode_return"][i]),
                    "episode_length": int(info["episode_length"][i]),
                }
            infos.update(
                final_obs=final_obs,
                _final_obs=done.copy(),
                final_info=final_info,
                _final_info=done.copy(),
            )
        return self._obs(obs), r.astype(np.float64), terminated, truncated, infos


class ActiveGraspGymEnv(gym.Env[Any, np.int64]):
    """``redsim/ActiveGrasp-v0``: the live task of :mod:`redsim.suite` (see the module doc).

    Args:
      task: a task name (``red_clutter``, ``single_object``, ...) or spec file.
      seed: the episodes' seed until ``reset(seed=...)`` gives another.
      **settings: :class:`redsim.suite.active_grasp.ActiveGraspSettings` fields
        (``planner``, ``detector``, ``height``, ``width``, ``num_points``, ``images``, ...).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}  # noqa: RUF012

    def __init__(
        self,
        task: str = "red_clutter",
        *,
        seed: int = 0,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        from redsim import suite

        if render_mode not in (None, "rgb_array"):
            raise InvalidValueError(f"render_mode {render_mode!r}: allowed None, 'rgb_array'")
        self.render_mode = render_mode
        self._default_seed = int(seed)
        self._env = suite.load("active_grasp", task, task_kwargs={"random": int(seed), **settings})
        obs_spec = self._env.observation_spec()
        self._keys = tuple(obs_spec)
        boxes: dict[str, spaces.Space[Any]] = {}
        for name, spec in obs_spec.items():
            if name == "points":
                boxes[name] = points_space(spec.shape[0])
            elif name == "rgb":
                boxes[name] = spaces.Box(0, 255, spec.shape, np.uint8)
            elif name == "mask":
                boxes[name] = spaces.Box(0.0, 1.0, spec.shape, np.float32)
            else:  # depth [m]
                boxes[name] = spaces.Box(0.0, MAX_DEPTH_M, spec.shape, np.float32)
        self.observation_space = (
            boxes["points"] if self._keys == ("points",) else spaces.Dict(boxes)
        )
        self.action_space = spaces.Discrete(rewards.NUM_ACTIONS)
        self._seeded = False
        self._done = True

    @property
    def task(self) -> Any:
        """The :class:`~redsim.suite.active_grasp.ActiveGrasp` task (episode state)."""
        return self._env.task

    def _obs(self, observation: dict[str, NDArray[Any]]) -> Any:
        if self._keys == ("points",):
            return np.asarray(observation["points"], dtype=np.float32)
        return {
            k: np.asarray(v, dtype=np.uint8 if k == "rgb" else np.float32)
            for k, v in observation.items()
        }

    def _info(self) -> dict[str, Any]:
        ep = self.task.episode
        info: dict[str, Any] = {
            "psi": float(ep.psi),
            "view": int(ep.view),
            "target": int(ep.target),
            "target_name": ep.target_name,
            "camera_reached": bool(ep.camera_reached),
        }
        if ep.done:
            info["physical_success"] = bool(ep.physical_success)
            attempt = ep.attempt
            info["failure"] = None if attempt is None or attempt.success else attempt.failure
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self._env.task._random = np.random.RandomState(
                self._default_seed if seed is None else seed
            )
            self._seeded = True
        ts = self._env.reset()
        self._done = False
        return self._obs(ts.observation), self._info()

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise InvalidValueError("the episode is over: call reset() first")
        ts = self._env.step(_check_action(action))
        last = ts.last()
        terminated = bool(last and ts.discount == 0.0)
        truncated = bool(last and not terminated)
        self._done = last
        info = self._info()
        info["success"] = bool(
            self.task.episode.done and info["psi"] > self.task.spec.episode.delta
        )
        return self._obs(ts.observation), float(ts.reward), terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        """The current wrist view's RGB image (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        view = self.task.current_view
        if view.rgb is not None:
            return view.rgb
        return np.repeat(
            (np.clip(view.need("depth_m") / 1.0, 0, 1) * 255).astype(np.uint8)[..., None], 3, axis=2
        )


def register() -> None:
    """Register the ids with Gymnasium (done on import; repeated calls do nothing)."""
    if VIEWPOINT_ID not in gym.registry:
        gym.register(
            id=VIEWPOINT_ID,
            entry_point="redsim.gym:ViewpointGymEnv",
            vector_entry_point="redsim.gym:ViewpointVectorEnv",
            max_episode_steps=None,
        )
    if ACTIVE_GRASP_ID not in gym.registry:
        gym.register(id=ACTIVE_GRASP_ID, entry_point="redsim.gym:ActiveGraspGymEnv")


register()

__all__ = [
    "ACTIVE_GRASP_ID",
    "VIEWPOINT_ID",
    "ActiveGraspGymEnv",
    "ViewpointGymEnv",
    "ViewpointVectorEnv",
    "register",
]
