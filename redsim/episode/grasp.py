"""The grasp stage of an episode: plan on the grasp view, then execute the ranked grasps.

The benchmark's trials and the dm_control suite's ``grasp`` action both run
:func:`plan_and_execute`: the planner gets the view's cloud (every
``PLAN_STRIDE``-th pixel) with the target region from the detector's mask, and
:func:`execute_ranked` tries its grasps in rank order until one is reachable.
With the task's ``[grasp] cloud = "fused"`` the planner's cloud is instead every
view the policy saw, fused into the grasp view's frame (:func:`fused_cloud`).
For each grasp the turntable angles of :func:`grasp_turntable_angles` are tried
in turn; the first reachable plan is executed, and only that one: a grasp that
fails physically is not followed by another.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.control.camera_motion import turntable_angle_for
from redsim.control.collision import plan_cloud_collision, plan_collision
from redsim.control.executor import (
    ExecutionSettings,
    FailureReason,
    GraspOutcome,
    execute,
    plan,
)
from redsim.control.ik import IKSolver
from redsim.control.physics import ScenePhysics
from redsim.episode.tasks import SuccessSpec
from redsim.errors import IKUnreachable
from redsim.grasping import Grasp, PlanRequest, make_planner
from redsim.view import View

PLAN_STRIDE = 2
"""Pixel stride of the planner's cloud."""
MAX_GRASP_TRIES = 5
"""Grasps of the planner's ranking tried for reachability."""
SeenView = tuple[View, NDArray[np.bool_]]
"""A view and the detector's target mask in it."""


def view_cloud(
    view: View, mask: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """One view's planner cloud (camera frame, every ``PLAN_STRIDE``-th pixel with a depth)
    and which of its points are in the target mask."""
    pts, rc = geo.unproject_depth(view.need("depth_m"), view.intrinsics, stride=PLAN_STRIDE)
    return pts, mask[rc[:, 0], rc[:, 1]]


def fused_cloud(
    view: View, mask: NDArray[np.bool_], seen: Sequence[SeenView] = ()
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64] | None]:
    """The grasp view's cloud with the clouds of the ``seen`` views added, all in the grasp
    view's camera frame: ``(points_cam, roi, origins_cam)``. ``origins_cam`` holds the
    camera centre each point was seen from (None when nothing was added); every pose must
    be in the same world frame (the scene not moved in between). The views' own masks
    give the target region, so a point is the target's when the view it came from says so."""
    pts, roi = view_cloud(view, mask)
    if not seen:
        return pts, roi, None
    cam_T_world = geo.invert_transform(view.world_T_cam)
    parts, rois, origins = [pts], [roi], [np.zeros_like(pts)]
    for other, other_mask in seen:
        p, r = view_cloud(other, other_mask)
        rel = cam_T_world @ other.world_T_cam
        parts.append(geo.transform_points(rel, p))
        rois.append(r)
        origins.append(np.broadcast_to(rel[:3, 3], p.shape))
    return np.concatenate(parts), np.concatenate(rois), np.concatenate(origins)


def grasp_turntable_angles(index: int, limit_rad: float) -> list[float]:
    """Turntable angles [rad] to try for the grasp: first the one that brings the
    viewpoint's azimuth onto the robot's arc (the robot grasps from the side it looked
    from), then a quarter turn either way and a half turn; then the same four from the
    table's home orientation (those :func:`oracle_can_grasp` tries), so a grasp the
    achievable-target check reached is reachable here too."""
    out: list[float] = []
    for az0 in (geo.viewpoint_from_index(index).azimuth_deg, 0.0):
        for d in (0.0, 90.0, -90.0, 180.0):
            a = turntable_angle_for(az0 + d, 0.0, limit_rad)
            if all(abs(a - b) > 1e-9 for b in out):
                out.append(a)
    return out


@dataclasses.dataclass(frozen=True)
class RankedOutcome:
    """What :func:`execute_ranked` did."""

    outcome: GraspOutcome
    """The executed grasp's outcome; ``ik_unreachable`` (nothing moved) when none was."""
    rank: int | None
    """Index of the executed grasp in the ranking, None when none was reachable."""
    turntable_angle_rad: float | None
    """The turntable angle it was executed at."""
    reasons: tuple[str, ...]
    """Why each plan tried before it was unreachable, in order."""


def execute_ranked(
    physics: ScenePhysics,
    grasps: Sequence[Grasp],
    *,
    target: int | None = None,
    turntable_angles: Sequence[float | None] = (None,),
    settings: ExecutionSettings | None = None,
    ik: IKSolver | None = None,
    max_tries: int | None = None,
    check_path: bool = False,
    path_cloud: NDArray[np.floating] | None = None,
) -> RankedOutcome:
    """Plan the grasps in rank order (each at every turntable angle) and execute the
    first reachable one; exactly one execution, or none when nothing is reachable.

    With ``check_path`` (privileged planners only), a plan whose arm meets an object on
    the way in, in the true scene, counts as unreachable too
    (:func:`redsim.control.collision.plan_collision`). Without it, ``path_cloud`` (the
    view's cloud in the world frame) checks the arm links along the path against what
    the camera saw (:func:`redsim.control.collision.plan_cloud_collision`)."""
    wall0 = time.perf_counter()
    s = settings or ExecutionSettings()
    reasons: list[str] = []
    ranked = list(grasps)[:max_tries] if max_tries is not None else list(grasps)
    if ranked and ik is None:
        ik = IKSolver()
    for rank, grasp in enumerate(ranked):
        for angle in turntable_angles:
            try:
                gp = plan(physics, grasp, turntable_angle_rad=angle, settings=s, ik=ik)
            except IKUnreachable as exc:
                reasons.append(str(exc))
                continue
            if check_path:
                hit = plan_collision(physics, gp, target)
            elif path_cloud is not None:
                hit = plan_cloud_collision(physics, gp, path_cloud)
            else:
                hit = None
            if hit is not None:
                reasons.append(f"path: {hit}")
                continue
            out = execute(physics, grasp, target=target, settings=s, ik=ik, grasp_plan=gp)
            out.info["tried"] = rank + 1
            out = dataclasses.replace(out, wall_seconds=time.perf_counter() - wall0)
            return RankedOutcome(out, rank, angle, tuple(reasons))
    if target is not None:
        physics._body(target)  # validates
    detail = f"none of {len(ranked)} grasps is reachable" + (
        f"; first: {reasons[0]}" if reasons else ""
    )
    none = GraspOutcome(
        success=False,
        reason=FailureReason.IK_UNREACHABLE.value,
        target_instance=None if target is None else int(target),
        lift_height_m=0.0,
        contacts={"left": [], "right": [], "left_at_close": [], "right_at_close": []},
        sim_seconds=0.0,
        wall_seconds=time.perf_counter() - wall0,
        detail=detail,
        info={"tried": len(ranked)},
    )
    return RankedOutcome(none, None, None, tuple(reasons))


def execution_settings(success: SuccessSpec) -> ExecutionSettings:
    """The executor's settings for a task's scoring protocol (docs/protocol.md)."""
    legacy = success.legacy_judging
    return ExecutionSettings(
        success_height_m=success.lift_height_m,
        hold_s=success.hold_s,
        shake=success.shake,
        abort_force_n=success.abort_force_n,
        abort_on_collision=success.protective_stops,
        passengers_fail=success.passengers_fail,
        abort_on_world_contact=not legacy,
        close_settle_s=0.0 if legacy else ExecutionSettings.close_settle_s,
        hold_throughout=not legacy,
        one_finger_slip=not legacy,
    )


@dataclasses.dataclass
class GraspAttempt:
    """The grasp stage of a trial: what the planner returned and what the robot did."""

    planner: dict[str, Any]
    execution: dict[str, Any]
    success: bool
    failure: str | None
    timing: dict[str, float]
    """Wall seconds of ``plan`` and ``execute``, and this process's CPU seconds of each
    (``plan_cpu``, ``execute_cpu``)."""


def plan_and_execute(
    physics: ScenePhysics,
    view: View,
    mask: NDArray[np.bool_],
    *,
    view_index: int,
    target: int,
    planner_name: str,
    success: SuccessSpec,
    seed: int,
    seen: Sequence[SeenView] = (),
) -> GraspAttempt:
    """Plan on ``view``'s cloud (target region from ``mask``) and execute the ranked grasps.

    The grasps are in the physics' current world frame (``view.world_T_cam`` is the
    view's pose now); ``view_index`` is the grid viewpoint the grasp is made from.
    ``seen``: other views (poses in the same frame) fused into the planner's cloud and
    the arm's path check (:func:`fused_cloud`).
    """
    timing: dict[str, float] = {}
    pts, roi, origins = fused_cloud(view, mask, seen)
    t0, c0 = time.perf_counter(), time.process_time()
    planner = make_planner(planner_name)
    result = planner.plan(
        PlanRequest(
            points_cam=pts,
            world_T_cam=view.world_T_cam,
            roi=roi,
            scene_model=physics.scene_model,
            data=physics.data,
            target_instance=target,
            seed=seed,
            origins_cam=origins,
        )
    )
    timing["plan"] = time.perf_counter() - t0
    timing["plan_cpu"] = time.process_time() - c0
    planner_out = {
        "grasps": len(result.grasps),
        "reason": result.reason,
        "top_score": float(result.grasps[0].score) if result.grasps else None,
        "roi_points": int(roi.sum()),
        "cloud_views": 1 + len(seen),
    }
    t0, c0 = time.perf_counter(), time.process_time()
    privileged = bool(getattr(planner, "uses_privileged_information", False))
    ranked = execute_ranked(
        physics,
        result.grasps,
        target=target,
        turntable_angles=grasp_turntable_angles(view_index, float(physics.turntable_ctrl_range[1])),
        settings=execution_settings(success),
        max_tries=MAX_GRASP_TRIES,
        check_path=privileged,
        path_cloud=None if privileged else geo.transform_points(view.world_T_cam, pts),
    )
    timing["execute"] = time.perf_counter() - t0
    timing["execute_cpu"] = time.process_time() - c0
    if ranked.rank is not None:
        out = ranked.outcome
        execution = {k: v for k, v in out.to_dict().items() if k != "info"}
        execution.update(rank=ranked.rank, turntable_angle_rad=ranked.turntable_angle_rad)
        return GraspAttempt(planner_out, execution, bool(out.success), out.reason, timing)
    failure = "no_grasp" if not result.grasps else FailureReason.IK_UNREACHABLE.value
    detail = (ranked.reasons[0] if ranked.reasons else result.reason) or ""
    return GraspAttempt(planner_out, {"reason": failure, "detail": detail}, False, failure, timing)


def oracle_can_grasp(scene: Any, target: int, *, max_tries: int = MAX_GRASP_TRIES) -> bool:
    """Whether the privileged ``oracle`` planner finds a grasp of ``target`` in ``scene``
    that the robot can carry out: one of its first ``max_tries`` grasps has an IK plan at
    one of four turntable angles (a quarter turn apart) whose whole path is free in the
    true scene. Nothing is executed; the answer does not depend on any view."""
    physics = ScenePhysics.from_scene(scene)
    result = make_planner("oracle").plan(
        PlanRequest.without_view(physics.scene_model, physics.data, target)
    )
    if not result.grasps:
        return False
    ik = IKSolver()
    settings = ExecutionSettings()
    angles = grasp_turntable_angles(0, float(physics.turntable_ctrl_range[1]))[:4]
    for grasp in result.grasps[:max_tries]:
        for angle in angles:
            try:
                gp = plan(physics, grasp, turntable_angle_rad=angle, settings=settings, ik=ik)
            except IKUnreachable:
                continue
            if plan_collision(physics, gp, target) is None:
                return True
    return False
