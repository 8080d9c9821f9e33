"""One benchmark trial: scene -> views -> detector -> viewpoint policy -> planner -> executor.

Trial ``i`` of a task depends only on ``(task, i)`` for its scene, start viewpoint
and target, so every policy, detector and planner meets the same episodes (a
paired comparison), whatever process runs it. The :class:`TrialRecord` holds the
whole config, the viewpoints visited, psi at the grasp, the planner's and the
executor's outcomes, and the wall time of each stage.

Rules worth knowing:

* Views are the dataset's (``--data``) or live renders of the settled scene at
  turntable angle 0 with the robot hidden, exactly as a dataset would hold them.
* The start view and the target are drawn by the task's episode rules with the one
  episode chooser (:mod:`redsim.episode.rules`) from the scene's visibility table;
  for live views the table comes from a 120 x 160 pass over the grid, computed once
  per scene and cached with it (:mod:`redsim.episode.scenes`).
* The target is *achievable* when some viewpoint shows it with psi > delta and the
  privileged ``oracle`` planner finds a grasp of it that the robot can carry out
  (:func:`redsim.episode.grasp.oracle_can_grasp`, cached per scene and target); the
  summary reports physical success over all targets and over the achievable ones.
* When the policy has not grasped after ``max_steps`` moves, the robot grasps from
  where it is; viewpoint success then counts as failed (the paper's metric needs the
  policy to choose the grasp).
* The grasp (:func:`redsim.episode.grasp.plan_and_execute`): the turntable turns so
  that the chosen viewpoint's azimuth faces the robot, and the arm executes the
  planner's grasps in rank order until one is reachable. The planner sees the grasp
  view's cloud, or with the task's ``[grasp] cloud = "fused"`` every view visited.
* Planner ``none`` (:data:`NO_PLANNER`): a viewpoint-only trial. The policy moves on
  the live views until it grasps or reaches the cap, and nothing is executed: no
  oracle feasibility check, no physics; the record's ``physical_success`` is False
  with failure ``not_executed``, and the summary reports viewpoint success only.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.benchmark.video import TrialRecorder, grid_psi
from redsim.benchmark.views import DatasetViewSource, LiveViewSource, ViewSource
from redsim.detection import DetectionInput, Detector, make_detector
from redsim.envs import rewards
from redsim.episode.grasp import SeenView, plan_and_execute
from redsim.episode.rules import choose_episode
from redsim.episode.scenes import target_feasible, trial_scene, trial_seed
from redsim.episode.tasks import TaskSpec
from redsim.errors import RedsimError
from redsim.observation import ObservationConfig, cloud_observation, grid_images
from redsim.policies import ViewpointPolicy, make_policy
from redsim.policies.learned import LearnedPolicy

NO_PLANNER = "none"
"""The planner name of viewpoint-only trials (no grasp is planned or executed)."""


@dataclasses.dataclass(frozen=True)
class TrialSpec:
    """Everything that defines one trial."""

    task: str
    index: int
    policy: str
    detector: str
    planner: str
    height: int = 480
    width: int = 640
    data: str | None = None
    """A dataset folder for the views; live rendering when None."""
    num_points: int = 1024
    """Points of the policy's observation (a learned policy gets the observation it was
    trained with instead: its ``observation_config``)."""

    @property
    def key(self) -> str:
        return f"{self.task}/{self.policy}/{self.detector}/{self.planner}/{self.index:05d}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class TrialRecord:
    """The record of one trial, finished or failed with an error (one JSONL line).

    A trial that raised carries ``error`` and ``failure = "trial_error"``; the fields it
    never reached are None and left out of :meth:`to_dict`.
    """

    key: str
    spec: dict[str, Any]
    views: int
    """Viewpoints visited, the start included."""
    psi_start: float
    psi_grasp: float
    """The target's visibility at the start and where the robot grasped."""
    viewpoint_success: bool
    """The policy grasped at psi > delta (the paper's simulation metric)."""
    physical_success: bool
    """The target was lifted and held."""
    failure: str | None
    """Why it failed (an executor reason, ``no_grasp``, ``trial_error``); None on success."""
    timing: dict[str, float]
    """Wall seconds per stage; ``<stage>_cpu``: this process's CPU seconds of the stages
    that cost the most (``scene``, ``feasibility``, ``plan``, ``execute``, ``total``)."""
    scene: dict[str, Any] | None = None
    target: dict[str, Any] | None = None
    start_view: int | None = None
    visited: list[int] | None = None
    viewpoints: list[list[float]] | None = None
    """(elevation, azimuth) [deg] of each visited viewpoint."""
    observation: dict[str, Any] | None = None
    """The policy's observation config."""
    policy_grasped: bool | None = None
    invalid_moves: int | None = None
    planner: dict[str, Any] | None = None
    execution: dict[str, Any] | None = None
    detection: dict[str, Any] | None = None
    """The detector's target mask at the grasp view against the truth: ``iou``,
    ``detected_pixels``, ``true_pixels``, ``miss`` (empty or IoU below
    :data:`DETECTOR_MISS_IOU`); with ``failure = "detector_miss"`` the executor's own
    reason is ``planner_failure``."""
    error: str | None = None

    @classmethod
    def failed(cls, spec: TrialSpec, message: str) -> TrialRecord:
        """The record of a trial that raised ``message``."""
        return cls(
            key=spec.key,
            spec=spec.to_dict(),
            views=0,
            psi_start=0.0,
            psi_grasp=0.0,
            viewpoint_success=False,
            physical_success=False,
            failure="trial_error",
            timing={},
            error=message,
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON-serialisable record (error records without the fields never reached)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if self.error is None:
            out.pop("error")
            return out
        return {k: v for k, v in out.items() if v is not None or k == "failure"}


class _Context:
    """PolicyContext over a view source (privileged baselines read the true psi)."""

    def __init__(
        self, source: ViewSource, target: int, psi_map: NDArray[np.float64] | None = None
    ) -> None:
        self.source, self.target, self.view = source, target, 0
        self._psi_map = psi_map

    @property
    def viewpoint(self) -> geo.Viewpoint:
        return geo.viewpoint_from_index(self.view)

    @property
    def psi(self) -> float:
        return self.source.psi(self.view, self.target)

    def neighbour_psi(self) -> dict[int, float]:
        return rewards.neighbour_psi(self.view, lambda v: self.source.psi(v, self.target))

    def psi_map(self) -> NDArray[np.float64]:
        """The target's column of the scene's visibility table (for live views computed
        at the table's lower resolution, so it can differ slightly from :attr:`psi`)."""
        if self._psi_map is None:
            raise RedsimError("this trial's context has no visibility table")
        return self._psi_map


DETECTOR_MISS_IOU = 0.5
"""A learned detector's mask at the grasp view with IoU below this against the target's
true visible pixels (or empty) is a miss; a failed trial with a miss is ``detector_miss``."""


def detection_quality(mask: NDArray[np.bool_], truth: NDArray[np.bool_]) -> dict[str, Any]:
    """How well a detector's target mask matches the target's true visible pixels."""
    inter = int(np.count_nonzero(mask & truth))
    union = int(np.count_nonzero(mask | truth))
    detected = int(np.count_nonzero(mask))
    iou = inter / union if union else 1.0
    return {
        "iou": iou,
        "detected_pixels": detected,
        "true_pixels": int(np.count_nonzero(truth)),
        "miss": bool(detected == 0 or iou < DETECTOR_MISS_IOU),
    }


class _Detections:
    """The detector's target mask of each view, computed once per view."""

    def __init__(self, detector: Detector, source: ViewSource, name: str, target: int) -> None:
        self.detector, self.source, self.name, self.target = detector, source, name, target
        self._masks: dict[int, NDArray[np.bool_]] = {}
        self.seconds = 0.0

    def mask(self, index: int) -> NDArray[np.bool_]:
        if index not in self._masks:
            v = self.source.view(index)
            t0 = time.perf_counter()
            self._masks[index] = self.detector.detect(
                DetectionInput(
                    v.rgb, v.depth_m, self.name, modal=v.modal, target_instance=self.target
                )
            )
            self.seconds += time.perf_counter() - t0
        return self._masks[index]


@dataclasses.dataclass
class _Look:
    """What the policy did: the views it visited and whether it chose to grasp."""

    visited: list[int]
    grasped: bool
    invalid_moves: int
    policy_seconds: float

    @property
    def view(self) -> int:
        return self.visited[-1]


def _look(
    policy: ViewpointPolicy,
    source: ViewSource,
    detections: _Detections,
    start: int,
    obs_cfg: ObservationConfig,
    max_steps: int,
    rng: np.random.Generator,
    on_view: Callable[[int, Any, NDArray[np.bool_], list[int]], None] | None = None,
    psi_map: NDArray[np.float64] | None = None,
    rgb: bool = False,
) -> _Look:
    """Run the policy from ``start`` until it grasps or ``max_steps`` actions are spent
    (``psi_map``: the target's psi at every view, for privileged baselines; ``rgb``: the
    observations carry the view's RGB grid image, for a policy that reads it)."""
    ctx = _Context(source, detections.target, psi_map)
    look = _Look([start], False, 0, 0.0)
    for step in range(max_steps):
        view = look.view
        v = source.view(view)
        mask = detections.mask(view)
        if on_view is not None:
            on_view(step, v, mask, look.visited)
        obs = {
            "points": cloud_observation(v.need("depth_m"), mask, v.intrinsics, rng, obs_cfg),
            **grid_images(
                v.need("depth_m"), mask, obs_cfg.stride, rgb=v.need("rgb") if rgb else None
            ),
        }
        ctx.view = view
        t0 = time.perf_counter()
        if step == 0:
            policy.reset(obs, ctx)
        action = int(policy.act(obs))
        look.policy_seconds += time.perf_counter() - t0
        if action == rewards.GRASP:
            look.grasped = True
            break
        new, valid = rewards.move(np.array([view]), np.array([action]))
        look.invalid_moves += int(not valid[0])
        look.visited.append(int(new[0]))
    return look


def _seen_views(
    task: TaskSpec, look: _Look, source: ViewSource, detections: _Detections
) -> list[SeenView]:
    """The views fused into the planner's cloud besides the grasp view: with the task's
    ``[grasp] cloud = "fused"``, every other distinct view the policy visited (all are
    renders of the scene at the turntable's home angle, one world frame)."""
    if task.grasp.cloud != "fused":
        return []
    others = [i for i in dict.fromkeys(look.visited) if i != look.view]
    return [(source.view(i), detections.mask(i)) for i in others]


def _open_views(
    spec: TrialSpec, task: TaskSpec, rgb: bool, scene_cache: Path | None
) -> tuple[ViewSource, NDArray[np.float64]]:
    """The trial's view source and its scene's (180, N) visibility table."""
    if spec.data is None:
        scene, table = trial_scene(task, spec.index, scene_cache)
        randomize = (task.scenes.seed, spec.index) if task.scenes.randomize else None
        source = LiveViewSource(scene, spec.height, spec.width, rgb=rgb, randomize=randomize)
        return source, table
    from redsim.dataset.readers import open_dataset

    reader = open_dataset(spec.data)
    ids = reader.split(task.scenes.split)
    if not ids:
        raise RedsimError(f"{spec.data}: split {task.scenes.split!r} is empty")
    sid = ids[spec.index % len(ids)]
    return DatasetViewSource(reader, sid, rgb=rgb), reader.visibility_table(sid)


def run_trial(
    spec: TrialSpec,
    task: TaskSpec,
    *,
    scene_cache: Path | None = None,
    recorder: TrialRecorder | None = None,
) -> TrialRecord:
    """Run one trial end to end (``recorder``: collect its video frames; the record is the
    same with and without)."""
    from redsim.control.physics import ScenePhysics

    timing: dict[str, float] = {}
    t_all, c_all = time.perf_counter(), time.process_time()
    seed = trial_seed(task, spec.index)
    detector = make_detector(spec.detector)
    policy = make_policy(spec.policy, seed=seed)
    reads_rgb = bool(getattr(policy, "uses_rgb", False))  # a CNN on RGB + mask
    source, table = _open_views(
        spec, task, reads_rgb or not detector.uses_ground_truth, scene_cache
    )
    with source:
        scene = source.scene
        timing["scene"] = time.perf_counter() - t_all
        timing["scene_cpu"] = time.process_time() - c_all
        instance_ids = [o.instance_id for o in scene.objects]
        start, col = choose_episode(task.episode, table, instance_ids, np.random.default_rng(seed))
        target, target_name = instance_ids[col], scene.objects[col].name
        t0, c0 = time.perf_counter(), time.process_time()
        psi_best = float(np.max(table[:, col]))
        executes = spec.planner != NO_PLANNER
        oracle_grasp = (
            target_feasible(task, spec.index, scene, target, scene_cache) if executes else None
        )
        timing["feasibility"] = time.perf_counter() - t0
        timing["feasibility_cpu"] = time.process_time() - c0
        if isinstance(policy, LearnedPolicy):  # it may grasp with its last allowed action
            policy.max_steps = task.episode.max_steps
        obs_cfg = getattr(policy, "observation_config", None) or ObservationConfig(
            num_points=spec.num_points
        )
        detections = _Detections(detector, source, target_name, target)
        on_view = None
        psi_map = grid_psi(table, col)
        if recorder is not None:

            def on_view(step: int, v: Any, mask: NDArray[np.bool_], visited: list[int]) -> None:
                vp = geo.viewpoint_from_index(visited[-1])
                recorder.add_view(
                    v, mask, list(visited), psi_map,
                    f"{spec.policy} step {step}: ({vp.elevation_deg:.0f}, {vp.azimuth_deg:.0f}) "
                    f"psi {psi_map[visited[-1]]:.2f}",
                )  # fmt: skip

        look = _look(
            policy,
            source,
            detections,
            start,
            obs_cfg,
            task.episode.max_steps,
            np.random.default_rng([seed, 1]),
            on_view,
            psi_map,
            reads_rgb,
        )
        psi_start, psi_grasp = source.psi(start, target), source.psi(look.view, target)
        timing.update(views=source.seconds, detect=detections.seconds, policy=look.policy_seconds)
        attempt = None
        if executes:
            t0 = time.perf_counter()
            physics = ScenePhysics.from_scene(scene)
            timing["physics_build"] = time.perf_counter() - t0
            if recorder is not None:
                recorder.attach(physics)
            try:
                attempt = plan_and_execute(
                    physics,
                    source.view(look.view),
                    detections.mask(look.view),
                    view_index=look.view,
                    target=target,
                    planner_name=spec.planner,
                    success=task.success,
                    seed=seed,
                    seen=_seen_views(task, look, source, detections),
                )
            finally:
                if recorder is not None:
                    recorder.detach()
        if recorder is not None:
            outcome = (
                "not executed"
                if attempt is None
                else ("success" if attempt.success else f"{attempt.failure}")
            )
            recorder.add_caption_frames(f"{spec.key}: {outcome}")
        detection = None
        if not detector.uses_ground_truth:  # the mask at the grasp view against the truth
            truth = source.view(look.view).need("modal") == target
            detection = detection_quality(detections.mask(look.view), truth)
    if attempt is not None:
        timing.update(attempt.timing)
    failure = "not_executed" if attempt is None else (None if attempt.success else attempt.failure)
    if detection is not None:
        if failure is not None and failure != "not_executed" and detection["miss"]:
            detection["planner_failure"] = failure
            failure = "detector_miss"
    timing["total"] = time.perf_counter() - t_all
    timing["total_cpu"] = time.process_time() - c_all
    return TrialRecord(
        key=spec.key,
        spec=spec.to_dict(),
        scene={
            "seed": scene.seed,
            "objects": list(scene.names),
            "num_objects": len(scene.objects),
            "placement_attempt": int(scene.info.get("placement_attempt", 0)),
        },
        target={
            "instance": target,
            "name": target_name,
            "best_psi": psi_best,
            "oracle_grasp": oracle_grasp,
            # without execution, achievable = some view shows it with psi > delta
            "achievable": bool(
                psi_best > task.episode.delta and (oracle_grasp or oracle_grasp is None)
            ),
        },
        start_view=start,
        visited=look.visited,
        viewpoints=[
            [geo.viewpoint_from_index(v).elevation_deg, geo.viewpoint_from_index(v).azimuth_deg]
            for v in look.visited
        ],
        views=len(look.visited),
        observation=dataclasses.asdict(obs_cfg),
        policy_grasped=look.grasped,
        invalid_moves=look.invalid_moves,
        psi_start=psi_start,
        psi_grasp=psi_grasp,
        viewpoint_success=bool(look.grasped and psi_grasp > task.episode.delta),
        planner=None if attempt is None else attempt.planner,
        execution=None if attempt is None else attempt.execution,
        physical_success=bool(attempt is not None and attempt.success),
        failure=failure,
        detection=detection,
        timing=timing,
    )
