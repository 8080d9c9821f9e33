"""The ``active_grasp`` domain: the whole pipeline live in MuJoCo, as a dm_control task.

Each episode samples a clutter scene (from the task spec's seeds, or a dataset's
split), moves the wrist camera physically to a start viewpoint (turntable for the
azimuth, arm along the 0.5 m arc for the elevation) and names a target. Actions
are {L, R, U, D, grasp} (redsim encoding 0..4): a move sends the camera to the
neighbouring viewpoint with the real robot; ``grasp`` runs the planner on the
current view's cloud (or, with the task's ``[grasp] cloud = "fused"``, on every view
of the episode, carried along with the turntable) and executes the best reachable
grasp with the arm.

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
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco.wrapper import core as mjcore
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from redsim import geometry as geo
from redsim.cache import scene_cache_dir
from redsim.detection import DetectionInput, make_detector
from redsim.envs import rewards
from redsim.episode.grasp import GraspAttempt, SeenView, plan_and_execute
from redsim.episode.rules import choose_episode
from redsim.episode.scenes import trial_scene
from redsim.episode.tasks import TaskSpec, load_task
from redsim.errors import InvalidValueError
from redsim.observation import ObservationConfig, cloud_observation, grid_images, grid_shape
from redsim.randomization import ON, scene_rng, view_rng
from redsim.scene import Scene, build_model
from redsim.view import View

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

    def load_scene(self, scene: Scene, *, textured: bool = False) -> None:
        """Swap in another scene's model (between episodes); ``textured``: with the blank
        textures that domain randomisation draws into."""
        from redsim.control.physics import ScenePhysics

        sm = build_model(scene, with_robot=True, textured=textured)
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


@dataclasses.dataclass(frozen=True)
class EpisodeState:
    """The current episode of an :class:`ActiveGrasp` task (replaced, never mutated)."""

    scene: Scene
    slot: int
    """Scene slot of the task spec (or index into the dataset split)."""
    seed: int
    """Seed of the start view, the target, the observations and the planner."""
    start: int
    """Grid index of the start viewpoint."""
    target: int
    """Instance id of the target."""
    target_name: str
    view: int
    """Grid index of the viewpoint the camera was last sent to."""
    psi: float = 0.0
    """The target's visibility in the current observation."""
    steps: int = 0
    reward: float = 0.0
    """The last step's reward."""
    done: bool = False
    physical_success: bool | None = None
    """Whether the grasp lifted and held the target (None before the grasp)."""
    camera_reached: bool = True
    """Whether the last camera move reached its viewpoint."""
    attempt: GraspAttempt | None = None
    """The grasp stage's planner and executor outcome."""


@dataclasses.dataclass(frozen=True)
class _Observed:
    """The current view as rendered, its detector mask and the target's psi in it."""

    view: View
    mask: np.ndarray
    psi: float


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
        self._episode: EpisodeState | None = None
        self._observed: _Observed | None = None
        self._seen: list[SeenView] = []
        """With ``[grasp] cloud = "fused"``: the episode's views and masks, each pose in
        the turntable's frame (the table turns between views)."""
        self._rng = np.random.default_rng(0)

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
                self._scenes[slot] = trial_scene(self.spec, slot, scene_cache_dir())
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
        ids = [o.instance_id for o in scene.objects]
        start, col = choose_episode(self.spec.episode, table, ids, np.random.default_rng(seed))
        randomize = self.spec.scenes.randomize
        physics.load_scene(scene, textured=randomize)
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = render.SceneRenderer(
            physics.scene_physics.scene_model,
            self.settings.height,
            self.settings.width,
            hide_robot=True,
            randomization=ON if randomize else None,
        )
        if randomize:
            self._renderer.randomize_scene(scene_rng(seed, 0))
        vp = geo.viewpoint_from_index(start)
        move = move_camera_to(physics.scene_physics, vp.elevation_deg, vp.azimuth_deg)
        self._rng = np.random.default_rng([seed, 2])
        self._seen = []
        ep = EpisodeState(
            scene=scene,
            slot=slot,
            seed=seed,
            start=start,
            target=ids[col],
            target_name=scene.objects[col].name,
            view=start,
            camera_reached=bool(move.reached),
        )
        self._episode = dataclasses.replace(ep, psi=self._observe(physics, ep).psi)

    def _observe(self, physics: Physics, ep: EpisodeState) -> _Observed:
        """Render the current view once; keep it for the observation and the reward."""
        ctrl = physics.scene_physics
        rng = view_rng(ep.seed, 1 + ep.steps, ep.view) if self.spec.scenes.randomize else None
        if self.settings.observe_from == "grid":
            view = self._renderer.render_viewpoint(
                ctrl.data, geo.viewpoint_from_index(ep.view), rgb=self.settings.rgb, rng=rng
            )
        else:
            view = self._renderer.render_view(
                ctrl.data, ctrl.wrist_camera_pose(), rgb=self.settings.rgb, rng=rng
            )
        psi = view.psi(ep.target) if ep.target in view.instance_ids else 0.0
        mask = self._detector.detect(
            DetectionInput(
                view.rgb, view.depth_m, ep.target_name, modal=view.modal, target_instance=ep.target
            )
        )
        self._observed = _Observed(view, mask, psi)
        if self.spec.grasp.cloud == "fused":
            table_T_world = geo.invert_transform(ctrl.turntable_pose())
            self._seen.append(
                (dataclasses.replace(view, world_T_cam=table_T_world @ view.world_T_cam), mask)
            )
        return self._observed

    @property
    def _current(self) -> tuple[EpisodeState, _Observed]:
        if self._episode is None or self._observed is None:
            raise InvalidValueError("the episode has not started: call reset() first")
        return self._episode, self._observed

    # ------------------------------------------------------------------ steps

    def action_spec(self, physics: Physics) -> specs.DiscreteArray:  # type: ignore[override]
        return specs.DiscreteArray(rewards.NUM_ACTIONS, dtype=np.int64, name="action")

    def before_step(self, action: Any, physics: Physics) -> None:  # type: ignore[override]
        act = rewards.validate_action(action)
        ep, observed = self._current
        ep = dataclasses.replace(ep, steps=ep.steps + 1)
        delta = self.spec.episode.delta
        if act == rewards.GRASP:
            self._episode = self._grasp(physics, ep, observed)
            return
        new, valid = rewards.move(np.array([ep.view]), np.array([act]))
        if not valid[0]:
            self._episode = dataclasses.replace(ep, reward=float(rewards.INVALID_MOVE_PENALTY))
            return
        from redsim.control.camera_motion import move_camera_to

        ep = dataclasses.replace(ep, view=int(new[0]))
        vp = geo.viewpoint_from_index(ep.view)
        move = move_camera_to(physics.scene_physics, vp.elevation_deg, vp.azimuth_deg)
        after = self._observe(physics, ep).psi
        reward = float(
            rewards.reward(
                ep.psi,
                after,
                act,
                True,
                delta,
                scheme=self.spec.episode.reward,
                steps_before=ep.steps - 1,
                max_steps=self.spec.episode.max_steps,
            )
        )
        self._episode = dataclasses.replace(
            ep, psi=after, reward=reward, camera_reached=bool(move.reached)
        )

    def seen_views(self, physics: Physics) -> list[SeenView]:
        """The episode's earlier views with their poses in the world frame of now (the
        objects turned with the table since); empty unless the task fuses its views."""
        table = physics.scene_physics.turntable_pose()
        return [
            (dataclasses.replace(v, world_T_cam=table @ v.world_T_cam), m)
            for v, m in self._seen[:-1]  # the last one is the current view
        ]

    def _grasp(self, physics: Physics, ep: EpisodeState, observed: _Observed) -> EpisodeState:
        """Plan on the current view (with the task's ``[grasp] cloud = "fused"``, on every
        view of the episode) and execute; the episode ends."""
        attempt = plan_and_execute(
            physics.scene_physics,
            observed.view,
            observed.mask,
            view_index=ep.view,
            target=ep.target,
            planner_name=self.settings.planner,
            success=self.spec.success,
            seed=ep.seed,
            seen=self.seen_views(physics),
        )
        rules = self.spec.episode
        r = float(
            rewards.reward(
                ep.psi,
                ep.psi,
                rewards.GRASP,
                True,
                rules.delta,
                scheme=rules.reward,
                steps_before=ep.steps - 1,
                max_steps=rules.max_steps,
            )
        )
        bonus = self.settings.success_bonus if attempt.success else 0.0
        return dataclasses.replace(
            ep, attempt=attempt, physical_success=attempt.success, done=True, reward=r + bonus
        )

    def get_observation(self, physics: Physics) -> dict[str, np.ndarray]:  # type: ignore[override]
        _, observed = self._current
        view, mask = observed.view, observed.mask
        depth = view.need("depth_m")
        obs = {"points": cloud_observation(depth, mask, view.intrinsics, self._rng, self._obs_cfg)}
        if self.settings.images:
            obs.update(grid_images(depth, mask, self._obs_cfg.stride))
        if self.settings.rgb:
            obs["rgb"] = view.need("rgb")
        return obs

    def observation_spec(self, physics: Physics) -> dict[str, specs.Array]:  # type: ignore[override]
        s = self.settings
        out = {"points": specs.Array((s.num_points, 4), np.float32, name="points")}
        h, w = grid_shape(s.height, s.width, self._obs_cfg.stride)
        if s.images:
            out["depth"] = specs.Array((h, w), np.float32, name="depth")
            out["mask"] = specs.BoundedArray((h, w), np.float32, 0.0, 1.0, name="mask")
        if s.rgb:
            out["rgb"] = specs.Array((s.height, s.width, 3), np.uint8, name="rgb")
        return out

    def get_reward(self, physics: Physics) -> float:  # type: ignore[override]
        return float(self._current[0].reward)

    def get_termination(self, physics: Physics) -> float | None:  # type: ignore[override]
        ep = self._current[0]
        if ep.done:
            return 0.0
        if ep.steps >= self.spec.episode.max_steps:
            return 1.0  # truncation at the step cap
        return None

    def reward_range(self) -> tuple[float, float]:
        """Bounds of one step's reward."""
        released_fail = (
            rewards.RELEASED_FAILURE_BASE
            - 1.0
            + rewards.RELEASED_FAILURE_PER_STEP * self.spec.episode.max_steps
        )
        low = min(rewards.INVALID_MOVE_PENALTY, -1.0, rewards.GRASP_FAILURE_OFFSET, released_fail)
        return (low, 1.0 + rewards.GRASP_SUCCESS_REWARD + self.settings.success_bonus)

    # ------------------------------------------------------------------ state

    @property
    def episode(self) -> EpisodeState:
        """The current episode: scene, target, view, psi, steps, physical outcome."""
        return self._current[0]

    @property
    def current_view(self) -> View:
        """The view the current observation was computed from (robot hidden)."""
        return self._current[1].view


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


__all__ = ["SUITE", "ActiveGrasp", "ActiveGraspSettings", "EpisodeState", "Physics"]
