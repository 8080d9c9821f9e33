"""One benchmark trial: scene -> views -> detector -> viewpoint policy -> planner -> executor.

Trial ``i`` of a task depends only on ``(task, i)`` for its scene, start viewpoint
and target, so every policy, detector and planner meets the same episodes (a
paired comparison), whatever process runs it. The record holds the whole config,
the viewpoints visited, psi at the grasp, the planner's and the executor's
outcomes, and the wall time of each stage.

Rules worth knowing:

* Views are the dataset's (``--data``) or live renders of the settled scene at
  turntable angle 0 with the robot hidden, exactly as a dataset would hold them.
* The target is drawn as in the viewpoint MDP (least visible at the start view,
  among objects some viewpoint shows with psi > delta). For live views, psi over
  all 180 viewpoints comes from a 120 x 160 pass over the grid, computed once per
  scene and cached with it.
* When the policy has not grasped after ``max_steps`` moves, the robot grasps from
  where it is; viewpoint success then counts as failed (the paper's metric needs the
  policy to choose the grasp).
* For the grasp, the turntable turns so that the chosen viewpoint's azimuth faces
  the robot (the camera arc is at world azimuth 180 deg), and the arm executes the
  planner's grasps in rank order until one is reachable.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim import io
from redsim.benchmark.tasks import TaskSpec
from redsim.benchmark.views import DatasetViewSource, LiveViewSource, ViewSource
from redsim.detection import DetectionInput, make_detector
from redsim.envs import rewards
from redsim.errors import RedsimError, SceneError
from redsim.grasping import PlanRequest, make_planner
from redsim.observation import ObservationConfig, cloud_observation, grid_images
from redsim.policies import make_policy
from redsim.scene import Scene, sample_scene

ARC_WORLD_AZIMUTH_DEG = 180.0
PLAN_STRIDE = 2  # pixel stride of the planner's cloud
TABLE_RESOLUTION = (120, 160)  # psi over the grid for target selection (live views)
MAX_GRASP_TRIES = 5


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


def trial_seed(task: TaskSpec, index: int) -> int:
    """Seed of trial ``index``'s start view and target (shared by all policies)."""
    return int(np.random.SeedSequence([task.scenes.seed, 0x7121A1, index]).generate_state(1)[0])


def scene_seed(task: TaskSpec, index: int) -> int:
    return int(
        np.random.SeedSequence([task.scenes.seed, index % task.scenes.count]).generate_state(1)[0]
    )


# --------------------------------------------------------------------------- scenes


def trial_scene(
    task: TaskSpec, index: int, cache_dir: Path | None
) -> tuple[Scene, NDArray[np.float64]]:
    """The sampled scene of trial ``index`` and its (180, N) visibility table, cached on disk."""
    slot = index % task.scenes.count
    path = cache_dir / f"{task.name}_scene_{slot:04d}.json" if cache_dir is not None else None
    if path is not None and path.is_file():
        try:
            data = json.loads(path.read_text())
            return Scene.from_dict(data["scene"]), np.asarray(data["visibility"], dtype=np.float64)
        except (ValueError, KeyError, RedsimError):
            pass  # rebuild a damaged cache entry
    names = task.object_names
    lo, hi = task.scenes.num_objects
    seed = scene_seed(task, index)
    if task.scenes.cycle_objects:
        chosen = [names[slot % len(names)]]
    else:
        rng = np.random.default_rng(seed)
        n = int(rng.integers(lo, hi + 1))
        chosen = [
            names[i] for i in sorted(rng.choice(len(names), size=min(n, len(names)), replace=False))
        ]
    scene = _sample_with_retries(seed, chosen)
    table = visibility_table(scene)
    if path is not None:
        io.atomic_write_json(
            path,
            {
                "scene": scene.to_dict(),
                "visibility": table.tolist(),
                "resolution": list(TABLE_RESOLUTION),
            },
        )
    return scene, table


SCENE_ATTEMPTS = 8
"""Placement seeds tried for a trial's scene before the trial fails."""


def _sample_with_retries(seed: int, names: list[str]) -> Scene:
    """Sample ``names`` with ``seed``, then with seeds derived from it (deterministic) while
    the drop-and-settle cannot place them (an object rolling off the platter, say)."""
    last: SceneError | None = None
    for attempt in range(SCENE_ATTEMPTS):
        s = (
            seed
            if attempt == 0
            else int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0])
        )
        try:
            return sample_scene(s, names=names)
        except SceneError as err:
            last = err
    raise SceneError(f"no placement of {names} settles after {SCENE_ATTEMPTS} seeds; last: {last}")


def visibility_table(
    scene: Scene, resolution: tuple[int, int] = TABLE_RESOLUTION
) -> NDArray[np.float64]:
    """psi of every object at every grid viewpoint, rendered at a low resolution."""
    from redsim import render
    from redsim.scene import build_model

    sm = build_model(scene, with_robot=False)
    data = sm.make_data()
    table = np.zeros((geo.NUM_VIEWPOINTS, len(scene.objects)))
    with render.SceneRenderer(sm, *resolution) as r:
        for v in range(geo.NUM_VIEWPOINTS):
            view = r.render_viewpoint(data, geo.viewpoint_from_index(v), rgb=False, depth=False)
            table[v] = view.visibility
    return table


def choose_episode(task: TaskSpec, table: NDArray[np.float64], seed: int) -> tuple[int, int]:
    """(start view, target column) by the task's rules, from the scene's visibility table."""
    ep = task.episode
    rng = np.random.default_rng(seed)
    if ep.start_rule == "fixed" and ep.start_view is not None:
        start = int(ep.start_view)
    else:
        start = int(rng.integers(0, geo.NUM_VIEWPOINTS))
    n = table.shape[1]
    best = table.max(axis=0)
    pool = best > ep.delta if ep.achievable_only else np.ones(n, dtype=bool)
    if not pool.any():
        pool = np.ones(n, dtype=bool)
    tie = rng.random(n)
    if ep.target_rule == "uniform":
        key = np.where(pool, tie, np.inf)
    else:
        psi0 = table[start]
        visible = pool & (psi0 > 0)
        use = visible if visible.any() else pool
        key = np.where(use, psi0 + 1e-9 * tie, np.inf)
    return start, int(np.argmin(key))


# --------------------------------------------------------------------------- the trial


class _Context:
    """PolicyContext over a view source (privileged baselines read the true psi)."""

    def __init__(self, source: ViewSource, target: int) -> None:
        self.source, self.target, self.view = source, target, 0

    @property
    def viewpoint(self) -> geo.Viewpoint:
        return geo.viewpoint_from_index(self.view)

    @property
    def psi(self) -> float:
        return self.source.psi(self.view, self.target)

    def neighbour_psi(self) -> dict[int, float]:
        out = {}
        for a in range(rewards.NUM_ACTIONS):
            new, valid = rewards.move(np.array([self.view]), np.array([a]))
            out[a] = self.source.psi(int(new[0]), self.target) if valid[0] else float("nan")
        return out


def grasp_turntable_angles(index: int, limit_rad: float) -> list[float]:
    """Turntable angles [rad] to try for the grasp: first the one that brings the
    viewpoint's azimuth onto the robot's arc (the robot grasps from the side it looked
    from), then a quarter and a half turn away."""
    from redsim.control.camera_motion import turntable_angle_for

    az = geo.viewpoint_from_index(index).azimuth_deg
    return [turntable_angle_for(az + d, 0.0, limit_rad) for d in (0.0, 90.0, -90.0, 180.0)]


@dataclasses.dataclass
class GraspAttempt:
    """The grasp stage of a trial: what the planner returned and what the robot did."""

    planner: dict[str, Any]
    execution: dict[str, Any]
    success: bool
    failure: str | None
    timing: dict[str, float]


def plan_and_execute(
    physics: Any,
    *,
    depth_m: NDArray[np.float32],
    mask: NDArray[np.bool_],
    intrinsics: geo.Intrinsics,
    world_T_cam: NDArray[np.float64],
    view_index: int,
    target: int,
    planner_name: str,
    task: TaskSpec,
    seed: int,
) -> GraspAttempt:
    """Plan on one view's cloud (target ROI from ``mask``) and execute the ranked grasps.

    The grasps are in the physics' current world frame (``world_T_cam`` is the view's
    pose now). For each grasp in rank order (at most ``MAX_GRASP_TRIES``) the turntable
    angles of :func:`grasp_turntable_angles` are tried; the first reachable plan runs.
    """
    from redsim.control.executor import ExecutionSettings, FailureReason, GraspPlan, execute, plan
    from redsim.control.ik import IKSolver

    timing: dict[str, float] = {}
    pts, rc = geo.unproject_depth(depth_m, intrinsics, stride=PLAN_STRIDE)
    roi = mask[rc[:, 0], rc[:, 1]]
    t0 = time.perf_counter()
    planner = make_planner(planner_name)
    result = planner.plan(
        PlanRequest(
            points_cam=pts,
            world_T_cam=world_T_cam,
            roi=roi,
            scene_model=physics.scene_model,
            data=physics.data,
            target_instance=target,
            seed=seed,
        )
    )
    timing["plan"] = time.perf_counter() - t0
    planner_out = {
        "grasps": len(result.grasps),
        "reason": result.reason,
        "top_score": float(result.grasps[0].score) if result.grasps else None,
        "roi_points": int(roi.sum()),
    }
    t0 = time.perf_counter()
    settings = ExecutionSettings(
        success_height_m=task.success.lift_height_m, hold_s=task.success.hold_s
    )
    angles = grasp_turntable_angles(view_index, float(physics.turntable_ctrl_range[1]))
    outcome = None
    executed: dict[str, Any] = {}
    reasons: list[str] = []
    if result.grasps:
        ik = IKSolver()
        for i, grasp in enumerate(result.grasps[:MAX_GRASP_TRIES]):
            for angle in angles:
                gp = plan(physics, grasp, turntable_angle_rad=angle, settings=settings, ik=ik)
                if isinstance(gp, GraspPlan):
                    outcome = execute(
                        physics,
                        grasp,
                        target=target,
                        turntable_angle_rad=angle,
                        settings=settings,
                        ik=ik,
                        grasp_plan=gp,
                    )
                    executed = {"rank": i, "turntable_angle_rad": angle}
                    break
                reasons.append(gp)
            if outcome is not None:
                break
    timing["execute"] = time.perf_counter() - t0
    if outcome is not None:
        execution = {k: v for k, v in outcome.to_dict().items() if k != "info"}
        execution.update(executed)
        return GraspAttempt(planner_out, execution, bool(outcome.success), outcome.reason, timing)
    failure = "no_grasp" if not result.grasps else FailureReason.IK_UNREACHABLE.value
    detail = (reasons[0] if reasons else result.reason) or ""
    return GraspAttempt(planner_out, {"reason": failure, "detail": detail}, False, failure, timing)


def run_trial(
    spec: TrialSpec, task: TaskSpec, *, scene_cache: Path | None = None
) -> dict[str, Any]:
    """Run one trial end to end and return its record (JSON-serialisable)."""
    timing: dict[str, float] = {}
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    seed = trial_seed(task, spec.index)
    if spec.data is not None:
        from redsim.dataset.readers import open_dataset

        reader = open_dataset(spec.data)
        ids = reader.split(task.scenes.split)
        if not ids:
            raise RedsimError(f"{spec.data}: split {task.scenes.split!r} is empty")
        sid = ids[spec.index % len(ids)]
        table = reader.visibility_table(sid)
    detector = make_detector(spec.detector)
    needs_rgb = not detector.uses_ground_truth
    if spec.data is not None:
        source: ViewSource = DatasetViewSource(reader, sid, rgb=needs_rgb)
        scene = source.scene
    else:
        scene, table = trial_scene(task, spec.index, scene_cache)
        source = LiveViewSource(scene, spec.height, spec.width, rgb=needs_rgb)
    timing["scene"] = time.perf_counter() - t0

    start, col = choose_episode(task, table, seed)
    target = scene.objects[col].instance_id
    target_name = scene.objects[col].name
    policy = make_policy(spec.policy, seed=seed)
    obs_cfg = getattr(policy, "observation_config", None) or ObservationConfig(
        num_points=spec.num_points
    )
    rng = np.random.default_rng([seed, 1])
    ctx = _Context(source, target)
    view = start
    visited = [start]
    grasped = False
    invalid_moves = 0
    t_policy = 0.0
    masks: dict[int, NDArray[np.bool_]] = {}
    t_detect = 0.0

    def target_mask(index: int) -> NDArray[np.bool_]:
        nonlocal t_detect
        if index not in masks:
            vd = source.view(index)
            td = time.perf_counter()
            masks[index] = detector.detect(
                DetectionInput(
                    vd.rgb, vd.depth_m, target_name, modal=vd.modal, target_instance=target
                )
            )
            t_detect += time.perf_counter() - td
        return masks[index]

    for step in range(task.episode.max_steps):
        vd = source.view(view)
        mask = target_mask(view)
        obs = {
            "points": cloud_observation(vd.need("depth_m"), mask, vd.intrinsics, rng, obs_cfg),
            **grid_images(vd.need("depth_m"), mask, obs_cfg.stride),
        }
        ctx.view = view
        tp = time.perf_counter()
        if step == 0:
            policy.reset(obs, ctx)
        action = int(policy.act(obs))
        t_policy += time.perf_counter() - tp
        if action == rewards.GRASP:
            grasped = True
            break
        new, valid = rewards.move(np.array([view]), np.array([action]))
        invalid_moves += int(not valid[0])
        view = int(new[0])
        visited.append(view)
    psi_start = source.psi(start, target)
    psi_grasp = source.psi(view, target)
    viewpoint_success = bool(grasped and psi_grasp > task.episode.delta)
    timing["views"] = source.seconds
    timing["detect"] = t_detect
    timing["policy"] = t_policy

    # ---- planning on the grasp view, then execution
    from redsim.control.physics import ScenePhysics

    t0 = time.perf_counter()
    physics = ScenePhysics.from_scene(scene)
    timing["physics_build"] = time.perf_counter() - t0
    vd = source.view(view)
    attempt = plan_and_execute(
        physics,
        depth_m=vd.need("depth_m"),
        mask=target_mask(view),
        intrinsics=vd.intrinsics,
        world_T_cam=vd.world_T_cam,
        view_index=view,
        target=target,
        planner_name=spec.planner,
        task=task,
        seed=seed,
    )
    timing.update(attempt.timing)
    planner_out, execution = attempt.planner, attempt.execution
    physical_success, failure = attempt.success, attempt.failure
    source.close()
    timing["total"] = time.perf_counter() - t_all
    return {
        "key": spec.key,
        "spec": spec.to_dict(),
        "scene": {
            "seed": scene.seed,
            "objects": list(scene.names),
            "num_objects": len(scene.objects),
        },
        "target": {"instance": target, "name": target_name},
        "start_view": start,
        "visited": visited,
        "viewpoints": [
            [geo.viewpoint_from_index(v).elevation_deg, geo.viewpoint_from_index(v).azimuth_deg]
            for v in visited
        ],
        "views": len(visited),
        "observation": dataclasses.asdict(obs_cfg),
        "policy_grasped": grasped,
        "invalid_moves": invalid_moves,
        "psi_start": psi_start,
        "psi_grasp": psi_grasp,
        "viewpoint_success": viewpoint_success,
        "planner": planner_out,
        "execution": execution,
        "physical_success": physical_success,
        "failure": None if physical_success else failure,
        "timing": timing,
    }
