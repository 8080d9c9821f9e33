"""Declutter rounds, the protocol VGN and GIGA report: grasp anything, remove it, repeat.

A round (Breyer et al., CoRL 2020; Jiang et al., RSS 2021; facts only):

* ``objects_per_round`` (5) objects are placed on the turntable, ``packed`` (standing
  upright side by side) or as a ``pile`` (lying, dropped onto each other);
* the scene is seen from one fixed viewpoint; the planner gets the cloud of every
  object (no target), and the first reachable grasp of its ranking is executed;
* a grasp succeeds when the object it closed on is lifted and held (the task's
  scoring protocol); that object is then removed, and objects knocked off the
  turntable are removed too;
* the round ends when the table is clear, when the planner finds no grasp, or after
  ``max_failures`` (2) consecutive failures.

The grasp success rate is successes / attempts, the declutter rate removed-by-grasp /
objects placed. Rounds are a function of their seed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from redsim import geometry as geo
from redsim.assets import catalog
from redsim.episode.tasks import SuccessSpec
from redsim.errors import InvalidValueError, SceneError
from redsim.scene import PlacedObject, Scene
from redsim.scene.sampling import LAYOUTS, SettleConfig, sample_scene_with_retries, settle

VIEW = geo.Viewpoint(elevation_deg=60.0, azimuth_deg=0.0)
"""The one viewpoint a round is seen from (GIGA: a single view)."""


@dataclasses.dataclass(frozen=True)
class DeclutterConfig:
    layout: str = "pile"
    objects_per_round: int = 5
    objects: tuple[str, ...] = ()
    """Classes to draw from (empty: the whole catalog)."""
    seed: int = 0
    """The task's scene seed: round r of seed s is drawn from SeedSequence([seed, s, r])."""
    max_failures: int = 2
    height: int = 240
    width: int = 320
    max_attempts: int = 12
    """A safety cap on grasps per round (the round ends earlier by the rules above)."""
    success: SuccessSpec = dataclasses.field(default_factory=SuccessSpec)

    def __post_init__(self) -> None:
        if self.layout not in ("packed", "pile"):
            raise InvalidValueError(f"layout {self.layout!r}: allowed {', '.join(LAYOUTS)}")
        if not 1 <= self.objects_per_round <= len(catalog.object_names()):
            raise InvalidValueError("objects_per_round must be in 1..the catalog's size")
        if self.max_failures < 1:
            raise InvalidValueError("max_failures must be >= 1")

    @classmethod
    def from_task(cls, task: Any, **kwargs: Any) -> DeclutterConfig:
        """The config of a declutter task spec (``[scenes] layout`` packed or pile)."""
        lo, hi = task.scenes.num_objects
        if lo != hi:
            raise InvalidValueError(
                f"task {task.name}: a declutter round places a fixed number of objects "
                f"(num_objects = [{lo}, {lo}]), got [{lo}, {hi}]"
            )
        return cls(
            layout=task.scenes.layout,
            objects_per_round=lo,
            objects=tuple(task.scenes.objects),
            seed=task.scenes.seed,
            success=task.success,
            **kwargs,
        )


def round_scene(config: DeclutterConfig, seed: int, round_index: int = 0) -> Scene:
    """Round ``round_index`` of ``seed``: its objects, placed and settled."""
    names = config.objects or catalog.object_names()
    if config.objects_per_round > len(names):
        raise InvalidValueError(
            f"{config.objects_per_round} objects per round, but only {len(names)} classes"
        )
    rng = np.random.default_rng([config.seed, seed, round_index, 0xDEC1])
    pick = sorted(rng.choice(len(names), size=config.objects_per_round, replace=False))
    return sample_scene_with_retries(
        int(rng.integers(2**31 - 1)), names=[names[i] for i in pick], config=LAYOUTS[config.layout]
    )


def _placed(obj: PlacedObject, tt_T_obj: Any) -> PlacedObject:
    """``obj`` at the turntable-frame pose ``tt_T_obj``."""
    return dataclasses.replace(
        obj,
        pos=tuple(float(x) for x in tt_T_obj[:3, 3]),  # type: ignore[arg-type]
        quat=tuple(float(x) for x in geo.matrix_to_quat(tt_T_obj[:3, :3])),  # type: ignore[arg-type]
    )


def _at_rest(scene: Scene, cfg: SettleConfig) -> Scene:
    """``scene`` after letting it come to rest without the robot (its poses updated)."""
    from redsim.scene import build_model

    if not scene.objects:
        return scene
    sm = build_model(scene, with_robot=False)
    data = sm.make_data()
    settle(sm, data, cfg)  # whether it passes the sampler's checks does not matter here
    tt_T_world = geo.invert_transform(sm.turntable_pose(data))
    objects = []
    for obj, pose in zip(scene.objects, sm.object_poses_world(data), strict=True):
        objects.append(_placed(obj, tt_T_world @ pose))
    return dataclasses.replace(scene, objects=tuple(objects))


def _remaining(physics: Any, scene: Scene, removed: int | None) -> tuple[Scene, list[str]]:
    """The scene after a grasp: the grasped object out, the others at their poses now,
    those knocked off the turntable out too (their names returned)."""
    from redsim.scene.compose import PLATTER_RADIUS_M

    sm, data = physics.scene_model, physics.data
    tt_T_world = geo.invert_transform(sm.turntable_pose(data))
    keep: list[PlacedObject] = []
    fell: list[str] = []
    for obj, pose in zip(scene.objects, sm.object_poses_world(data), strict=True):
        if obj.instance_id == removed:
            continue
        p = tt_T_world @ pose
        if math.hypot(p[0, 3], p[1, 3]) > PLATTER_RADIUS_M or p[2, 3] < -0.01:
            fell.append(obj.name)
            continue
        keep.append(_placed(obj, p))
    # renumber instances 1..n (the scene format wants them dense)
    keep = [dataclasses.replace(o, instance_id=k) for k, o in enumerate(keep, start=1)]
    return dataclasses.replace(scene, objects=tuple(keep)), fell


def _plan(planner: Any, physics: Any, view: Any, seed: int, scene: Scene) -> list[Any]:
    """Grasps on every object: the view's whole object cloud (``gpd``, as GPD is run in
    declutter); for a planner that fits one object's ROI (``baseline``), each visible
    object's pixels of the view's instance mask in turn (the ground-truth segmentation
    the benchmark's ``oracle`` detector gives); for a privileged planner, each object's
    grasps from the true scene; pooled grasps are sorted by score."""
    from redsim.episode.grasp import PLAN_STRIDE
    from redsim.grasping import PlanRequest

    pts, rc = geo.unproject_depth(view.need("depth_m"), view.intrinsics, stride=PLAN_STRIDE)
    ids = view.need("modal")[rc[:, 0], rc[:, 1]]
    if getattr(planner, "one_object_roi", False):
        pooled: list[tuple[Any, int | None]] = []
        for inst in sorted(set(int(i) for i in np.unique(ids)) - {0}):
            res = planner.plan(
                PlanRequest(
                    points_cam=pts,
                    world_T_cam=view.world_T_cam,
                    roi=ids == inst,
                    scene_model=physics.scene_model,
                    data=physics.data,
                    target_instance=None,
                    seed=seed,
                )
            )
            pooled.extend((g, inst) for g in res.grasps)
        pooled.sort(key=lambda gi: -gi[0].score)
        return pooled
    if getattr(planner, "uses_privileged_information", False):
        grasps = []
        for obj in scene.objects:
            res = planner.plan(
                PlanRequest.without_view(physics.scene_model, physics.data, obj.instance_id)
            )
            for g in res.grasps:
                grasps.append((g, obj.instance_id))
        grasps.sort(key=lambda gi: -gi[0].score)
        return grasps
    res = planner.plan(
        PlanRequest(
            points_cam=pts,
            world_T_cam=view.world_T_cam,
            roi=ids > 0,
            scene_model=physics.scene_model,
            data=physics.data,
            target_instance=None,
            seed=seed,
        )
    )
    return [(g, None) for g in res.grasps]


def run_round(
    config: DeclutterConfig, planner_name: str, seed: int, round_index: int = 0
) -> dict[str, Any]:
    """Round ``round_index`` of ``seed`` (see the module doc); returns its record."""
    from redsim import render
    from redsim.control.physics import ScenePhysics
    from redsim.episode.grasp import (
        MAX_GRASP_TRIES,
        execute_ranked,
        execution_settings,
        grasp_turntable_angles,
    )
    from redsim.grasping import make_planner

    scene = round_scene(config, seed, round_index)
    placed = len(scene.objects)
    planner = make_planner(planner_name)
    privileged = bool(getattr(planner, "uses_privileged_information", False))
    attempts: list[dict[str, Any]] = []
    removed = 0
    failures_in_row = 0
    end = "max_attempts"
    view_index = geo.snap_to_grid(VIEW.elevation_deg, VIEW.azimuth_deg).index
    for k in range(config.max_attempts):
        if not scene.objects:
            end = "cleared"
            break
        if failures_in_row >= config.max_failures:
            end = "consecutive_failures"
            break
        physics = ScenePhysics.from_scene(scene)
        with render.SceneRenderer(physics.scene_model, config.height, config.width) as r:
            view = r.render_viewpoint(physics.data, VIEW, rgb=False, amodal=False)
        plan_seed = int(
            np.random.SeedSequence([config.seed, seed, round_index, k]).generate_state(1)[0]
        )
        ranked = _plan(planner, physics, view, plan_seed, scene)
        if not ranked:
            end = "no_grasp"
            break
        grasps = [g for g, _ in ranked]
        # the executor judges the object the grasp is on: the one it was planned for
        # when known, else the object nearest the grasp (redsim.control.executor)
        for g, inst in ranked:
            if inst is not None and isinstance(g.info, dict):
                g.info.setdefault("instance", int(inst))
        pts, _ = geo.unproject_depth(view.need("depth_m"), view.intrinsics, stride=4)
        out = execute_ranked(
            physics,
            grasps,
            target=None,
            turntable_angles=grasp_turntable_angles(
                view_index, float(physics.turntable_ctrl_range[1])
            ),
            settings=execution_settings(config.success),
            max_tries=MAX_GRASP_TRIES,
            check_path=privileged,
            path_cloud=None if privileged else geo.transform_points(view.world_T_cam, pts),
        )
        if out.rank is None:
            end = "no_grasp"  # nothing the arm can reach
            break
        outcome = out.outcome
        grasped = outcome.target_instance if outcome.success else None
        name = next(
            (o.name for o in scene.objects if o.instance_id == outcome.target_instance), None
        )
        scene, fell = _remaining(physics, scene, grasped)
        attempts.append(
            {
                "object": name,
                "success": bool(outcome.success),
                "reason": outcome.reason,
                "fell_off": fell,
            }
        )
        if outcome.success:
            removed += 1
            failures_in_row = 0
        else:
            failures_in_row += 1
        try:
            scene = _at_rest(scene, LAYOUTS[config.layout])
        except SceneError:
            pass
    else:
        end = "cleared" if not scene.objects else "max_attempts"
    successes = sum(a["success"] for a in attempts)
    return {
        "seed": seed,
        "round": round_index,
        "layout": config.layout,
        "planner": planner_name,
        "placed": placed,
        "attempts": attempts,
        "successes": successes,
        "removed": removed,
        "end": end,
        "grasp_success_rate": successes / len(attempts) if attempts else 0.0,
        "declutter_rate": removed / placed if placed else 0.0,
    }
