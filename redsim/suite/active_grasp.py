"""The ``active_grasp`` domain: the whole pipeline live in MuJoCo, as a dm_control task.

Each episode samples a clutter scene (from the task spec's seeds, or a dataset's
split), moves the wrist camera physically to a start viewpoint (turntable for the
azimuth, arm along the 0.5 m arc for the elevation) and names a target. Actions
are {L, R, U, D, grasp} (redsim encoding 0..4): a move sends the camera to the
neighbouring viewpoint with the real robot; ``grasp`` runs the planner on the
current view's cloud and executes the best reachable grasp with the arm.

Observations come from the wrist camera, rendered with the robot hidden:
``points`` (N, 4) — camera-frame xyz and the detector's target flag — and
optionally ``depth`` / ``mask`` on the stride grid and ``rgb``. With
``observe_from="grid"`` the view is rendered at the exact grid viewpoint the
camera was sent to (what a dataset holds), with ``"wrist"`` (default) at the
camera's actual pose (within millimetres of it).

Reward: the mask-guided reward (tendency + grasping, invalid move -1) plus
``success_bonus`` when the target is physically lifted and held.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco.wrapper import core as mjcore
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from redsim import geometry as geo
from redsim.benchmark.tasks import TaskSpec, load_task
from redsim.benchmark.trial import choose_episode, plan_and_execute, trial_scene
from redsim.detection import DetectionInput, make_detector
from redsim.envs import rewards
from redsim.errors import InvalidValueError
from redsim.observation import ObservationConfig, cloud_observation, grid_images
from redsim.scene import Scene, build_model

SUITE = containers.TaggedTasks()
DEFAULT_TIME_LIMIT = float("inf")  # episodes end by grasp or by the step cap
SUCCESS_BONUS = 1.0
OBSERVE_FROM = ("wrist", "grid")


class Physics(dm_mujoco.Physics):
    """dm_control physics of a redsim scene, with named readouts (ids looked up once)."""

    scene_physics: Any = None
    """The redsim.control.ScenePhysics driving the same MjData."""

    @classmethod
    def from_scene(cls, scene: Scene | None) -> Physics:
        from redsim.control.physics import ScenePhysics

        sm = build_model(scene, with_robot=True)
        ctrl = ScenePhysics(sm)
        physics = cls(mjcore.MjData(ctrl.data))
        physics.scene_physics = ctrl
        return physics

    def load_scene(self, scene: Scene) -> None:
        """Swap in another scene's model (between episodes)."""
        from redsim.control.physics import ScenePhysics

        sm = build_model(scene, with_robot=True)
        ctrl = ScenePhysics(sm)
        self._reload_from_data(mjcore.MjData(ctrl.data))
        self.scene_physics = ctrl

    def tcp_height(self) -> float:
        return float(self.scene_physics.tcp_pose()[2, 3])

    def gripper_width(self) -> float:
        return float(self.scene_physics.gripper_width())

    def turntable_angle(self) -> float:
        return float(self.scene_physics.turntable_angle())

    def object_height(self, instance: int) -> float:
        return float(self.scene_physics.object_height(instance))

    def wrist_camera_pose(self) -> np.ndarray:
        return np.asarray(self.scene_physics.wrist_camera_pose())


@dataclasses.dataclass(frozen=True)
class ActiveGraspSettings:
    """Options of the active_grasp tasks."""

    detector: str = "oracle"
    planner: str = "oracle"
    """Grasp planner run on ``grasp`` (``gpd`` once trained; ``oracle`` is always available)."""
    height: int = 240
    width: int = 320
    """Wrist camera render size [px] (the D435's 480 x 640 works too, at 4x the cost)."""
    num_points: int = 1024
    images: bool = False
    """Also observe depth and target-mask images on the stride grid."""
    rgb: bool = False
    """Also observe the RGB image."""
    observe_from: str = "wrist"
    success_bonus: float = SUCCESS_BONUS
    data: str | None = None
    """A dataset folder: scenes come from its split instead of the task's seeds."""

    def __post_init__(self) -> None:
        if self.observe_from not in OBSERVE_FROM:
            raise InvalidValueError(
                f"observe_from {self.observe_from!r}; valid: {', '.join(OBSERVE_FROM)}"
            )
        geo.parse_resolution(f"{self.height}x{self.width}")


class ActiveGrasp(base.Task):
    """Look around the clutter, then grasp the target (see the module docstring)."""

    def __init__(
        self, spec: TaskSpec, settings: ActiveGraspSettings | None = None, random: Any = None
    ) -> None:
        super().__init__(random=random)
        self.spec = spec
        self.settings = settings or ActiveGraspSettings()
        s = self.settings
        self._obs_cfg = ObservationConfig(num_points=s.num_points)
        self._detector = make_detector(s.detector)
        self._scenes: dict[int, tuple[Scene, np.ndarray]] = {}
        self._reader: Any = None
        if s.data is not None:
            from redsim.dataset.readers import open_dataset

            self._reader = open_dataset(s.data)
        self._renderer: Any = None
        self._episode: dict[str, Any] = {}

    # ------------------------------------------------------------------ episodes

    def _scene(self, slot: int) -> tuple[Scene, np.ndarray]:
        if slot not in self._scenes:
            if self._reader is not None:
                ids = self._reader.split(self.spec.scenes.split)
                sid = ids[slot % len(ids)]
                info = self._reader.scene_info(sid)
                if info.scene is None:
                    raise InvalidValueError(
                        f"{self.settings.data}: scene {sid} cannot be rebuilt in MuJoCo"
                    )
                self._scenes[slot] = (info.scene, self._reader.visibility_table(sid))
            else:
                self._scenes[slot] = trial_scene(self.spec, slot, None)
        return self._scenes[slot]

    def initialize_episode(self, physics: Physics) -> None:  # type: ignore[override]
        from redsim import render
        from redsim.control.camera_motion import move_camera_to

        rs = self.random
        count = (
            len(self._reader.split(self.spec.scenes.split))
            if self._reader is not None
            else self.spec.scenes.count
        )
        slot = int(rs.randint(count))
        scene, table = self._scene(slot)
        seed = int(rs.randint(2**31 - 1))
        start, col = choose_episode(self.spec, table, seed)
        physics.load_scene(scene)
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = render.SceneRenderer(
            physics.scene_physics.scene_model,
            self.settings.height,
            self.settings.width,
            hide_robot=True,
        )
        vp = geo.viewpoint_from_index(start)
        move = move_camera_to(physics.scene_physics, vp.elevation_deg, vp.azimuth_deg)
        self._episode = {
            "scene": scene,
            "slot": slot,
            "seed": seed,
            "view": start,
            "start": start,
            "target": scene.objects[col].instance_id,
            "target_name": scene.objects[col].name,
            "steps": 0,
            "done": False,
            "reward": 0.0,
            "physical_success": None,
            "camera_reached": bool(move.reached),
            "rng": np.random.default_rng([seed, 2]),
        }
        self._observe(physics)
        self._episode["psi"] = self._episode["last_view"]["psi"]

    def _observe(self, physics: Physics) -> dict[str, Any]:
        """Render the current view once; cache it for the observation and the reward."""
        ep = self._episode
        ctrl = physics.scene_physics
        if self.settings.observe_from == "grid":
            view = self._renderer.render_viewpoint(
                ctrl.data, geo.viewpoint_from_index(ep["view"]), rgb=self.settings.rgb
            )
        else:
            view = self._renderer.render_view(
                ctrl.data, ctrl.wrist_camera_pose(), rgb=self.settings.rgb
            )
        assert view.depth_m is not None and view.modal is not None
        target = ep["target"]
        psi = (
            float(view.visibility[view.instance_ids.index(target)])
            if target in view.instance_ids
            else 0.0
        )
        mask = self._detector.detect(
            DetectionInput(
                view.rgb, view.depth_m, ep["target_name"], modal=view.modal, target_instance=target
            )
        )
        ep["last_view"] = {"view": view, "mask": mask, "psi": psi}
        return ep["last_view"]

    # ------------------------------------------------------------------ steps

    def action_spec(self, physics: Physics) -> specs.DiscreteArray:  # type: ignore[override]
        return specs.DiscreteArray(rewards.NUM_ACTIONS, dtype=np.int64, name="action")

    def before_step(self, action: Any, physics: Physics) -> None:  # type: ignore[override]
        from redsim.control.camera_motion import move_camera_to

        ep = self._episode
        try:
            a = float(np.asarray(action).reshape(()))
        except (TypeError, ValueError):
            raise InvalidValueError(
                f"action {action!r} must be an integer 0..{rewards.NUM_ACTIONS - 1}"
            ) from None
        if not math.isfinite(a) or a != round(a) or not 0 <= a < rewards.NUM_ACTIONS:
            raise InvalidValueError(
                f"action {action!r} must be an integer 0..{rewards.NUM_ACTIONS - 1}"
            )
        act = int(a)
        ep["steps"] += 1
        before = ep["psi"]
        if act == rewards.GRASP:
            last = ep["last_view"]
            view = last["view"]
            attempt = plan_and_execute(
                physics.scene_physics,
                depth_m=view.depth_m,
                mask=last["mask"],
                intrinsics=view.intrinsics,
                world_T_cam=view.world_T_cam,
                view_index=ep["view"],
                target=ep["target"],
                planner_name=self.settings.planner,
                task=self.spec,
                seed=ep["seed"],
            )
            ep["attempt"] = attempt
            ep["physical_success"] = attempt.success
            ep["done"] = True
            r = float(rewards.reward(before, before, act, True, self.spec.episode.delta))
            ep["reward"] = r + (self.settings.success_bonus if attempt.success else 0.0)
            return
        new, valid = rewards.move(np.array([ep["view"]]), np.array([act]))
        if not valid[0]:
            ep["reward"] = float(rewards.INVALID_MOVE_PENALTY)
            return
        ep["view"] = int(new[0])
        vp = geo.viewpoint_from_index(ep["view"])
        move = move_camera_to(physics.scene_physics, vp.elevation_deg, vp.azimuth_deg)
        ep["camera_reached"] = bool(move.reached)
        after = self._observe(physics)["psi"]
        ep["psi"] = after
        ep["reward"] = float(rewards.reward(before, after, act, True, self.spec.episode.delta))

    def get_observation(self, physics: Physics) -> dict[str, np.ndarray]:  # type: ignore[override]
        last = self._episode["last_view"]
        view, mask = last["view"], last["mask"]
        obs = {
            "points": cloud_observation(
                view.depth_m, mask, view.intrinsics, self._episode["rng"], self._obs_cfg
            )
        }
        if self.settings.images:
            obs.update(grid_images(view.depth_m, mask, self._obs_cfg.stride))
        if self.settings.rgb:
            obs["rgb"] = view.rgb
        return obs

    def observation_spec(self, physics: Physics) -> dict[str, specs.Array]:  # type: ignore[override]
        s = self.settings
        out = {"points": specs.Array((s.num_points, 4), np.float32, name="points")}
        h, w = (
            (s.height + self._obs_cfg.stride - 1) // self._obs_cfg.stride,
            (s.width + self._obs_cfg.stride - 1) // self._obs_cfg.stride,
        )
        if s.images:
            out["depth"] = specs.Array((h, w), np.float32, name="depth")
            out["mask"] = specs.BoundedArray((h, w), np.float32, 0.0, 1.0, name="mask")
        if s.rgb:
            out["rgb"] = specs.Array((s.height, s.width, 3), np.uint8, name="rgb")
        return out

    def get_reward(self, physics: Physics) -> float:  # type: ignore[override]
        return float(self._episode["reward"])

    def get_termination(self, physics: Physics) -> float | None:  # type: ignore[override]
        ep = self._episode
        if ep["done"]:
            return 0.0
        if ep["steps"] >= self.spec.episode.max_steps:
            return 1.0  # truncation at the step cap
        return None

    def reward_range(self) -> tuple[float, float]:
        """Bounds of one step's reward."""
        low = min(rewards.INVALID_MOVE_PENALTY, -1.0, rewards.GRASP_FAILURE_OFFSET)
        return (low, 1.0 + rewards.GRASP_SUCCESS_REWARD + self.settings.success_bonus)

    # ------------------------------------------------------------------ state

    @property
    def episode(self) -> dict[str, Any]:
        """The current episode: scene, target, view, psi, steps, physical outcome."""
        return {k: v for k, v in self._episode.items() if k not in ("rng", "last_view")}


def _make(
    task_name: str, task_kwargs: dict[str, Any] | None, environment_kwargs: dict[str, Any] | None
) -> control.Environment:
    kwargs = dict(task_kwargs or {})
    random = kwargs.pop("random", None)
    settings = ActiveGraspSettings(**kwargs)
    spec = load_task(task_name)
    task = ActiveGrasp(spec, settings, random=random)
    physics = Physics.from_scene(None)
    env_kwargs = {"time_limit": DEFAULT_TIME_LIMIT, "n_sub_steps": 1, **(environment_kwargs or {})}
    return control.Environment(physics, task, **env_kwargs)


@SUITE.add("benchmarking")
def red_clutter(
    task_kwargs: dict[str, Any] | None = None, environment_kwargs: dict[str, Any] | None = None
) -> control.Environment:
    """RED-like clutter (3-8 objects): reveal the least visible object, then grasp it."""
    return _make("red_clutter", task_kwargs, environment_kwargs)


@SUITE.add("benchmarking", "easy")
def single_object(
    task_kwargs: dict[str, Any] | None = None, environment_kwargs: dict[str, Any] | None = None
) -> control.Environment:
    """One object alone on the turntable."""
    return _make("single_object", task_kwargs, environment_kwargs)


__all__ = ["SUITE", "ActiveGrasp", "ActiveGraspSettings", "Physics"]
