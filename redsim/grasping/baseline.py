"""The ``baseline`` planner: a top-down grasp across the target's narrow side, no learning.

The classic geometric heuristic the learned planner is compared with: from the
target's points (the ROI of one view),

1. the principal axes of their footprint on the table plane (PCA of x, y) give
   the closing direction: across the minor axis, then rotated by ``yaw_steps_deg``;
2. the hand approaches straight down (``-z``), centred on the middle of the
   target's extent along the closing axis; a yaw is kept only if that extent fits
   the opening with ``fit_margin`` to spare;
3. the hand descends from above the highest point under it until a finger or the
   palm would touch the cloud (as in GPD's deepening), at most until the palm meets
   the target's top, and must then enclose ``min_points`` collision points;
4. hands with a voxel of the full cloud inside a finger or the palm are dropped.

Scores favour the minor axis and a snug fit: ``cos(yaw)^2 * (1 - extent / opening)``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim.errors import InvalidValueError
from redsim.grasping.base import PLANNERS, Grasp, PlanRequest, PlanResult
from redsim.grasping.candidates import grasp_filter, hands_collide, orient, prefer_seen_free
from redsim.grasping.cloud import Cloud, CloudConfig, preprocess
from redsim.grasping.corridor import CorridorConfig, corridor_check
from redsim.grasping.hand import HandModel, hand_model

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """Settings of the geometric baseline."""

    cloud: CloudConfig = dataclasses.field(default_factory=CloudConfig)
    yaw_steps_deg: tuple[float, ...] = (0.0, 15.0, -15.0, 30.0, -30.0, 45.0, -45.0, 90.0)
    """Closing directions tried, relative to the footprint's minor axis [deg]."""
    fit_margin_m: float = 0.006
    """The target's extent along the closing axis must be this much below the opening [m]."""
    clearance_m: float = 0.003
    """Distance kept above the first point the descending hand would touch [m]."""
    palm_depth_m: float = 0.03
    """Depth of the gripper body behind the finger roots checked for collision [m]."""
    min_points: int = 3
    """Collision points the closing region must hold."""
    max_other_points: int | None = 3
    """Hands with more voxels of other objects between the fingers are dropped, as for
    ``gpd`` (None: keep them)."""
    corridor: CorridorConfig = dataclasses.field(default_factory=CorridorConfig)
    """The executor's way in must be free in the view's cloud, as for ``gpd``."""

    def __post_init__(self) -> None:
        if not self.yaw_steps_deg:
            raise InvalidValueError("BaselineConfig.yaw_steps_deg must not be empty")
        if min(self.fit_margin_m, self.clearance_m, self.palm_depth_m) < 0 or self.min_points < 1:
            raise InvalidValueError("BaselineConfig: margins >= 0 and min_points >= 1")


def top_down_grasps(
    cloud: Cloud, hand: HandModel, config: BaselineConfig | None = None
) -> tuple[FloatArray, FloatArray, list[dict[str, Any]]]:
    """(world_T_tcp (G, 4, 4), scores (G,), info per grasp) of the baseline, best first."""
    cfg = config or BaselineConfig()
    target = cloud.points[cloud.roi]
    if len(target) < 3:
        return np.zeros((0, 4, 4)), np.zeros(0), []
    xy = target[:, :2]
    centre_xy = xy.mean(axis=0)
    cov = np.cov((xy - centre_xy).T)
    _, vecs = np.linalg.eigh(cov)
    minor = vecs[:, 0]
    base_yaw = math.atan2(minor[1], minor[0])
    ap, fw, hd = hand.max_aperture_m, hand.finger_width_m, hand.hand_depth_m
    hx = hand.hand_height_m / 2.0
    palm = hand.palm_box(cfg.palm_depth_m)
    coll = cloud.collision_points
    top_z = float(target[:, 2].max())

    poses, scores, infos = [], [], []
    for step in cfg.yaw_steps_deg:
        yaw = base_yaw + math.radians(step)
        closing = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        approach = np.array([0.0, 0.0, -1.0])
        x_axis = np.cross(closing, approach)
        along = target @ closing
        extent = float(along.max() - along.min())
        if extent > ap - cfg.fit_margin_m:
            continue
        mid = 0.5 * (along.max() + along.min())
        centre = np.array([*centre_xy, 0.0])
        centre += (mid - centre @ closing) * closing  # centre the opening on the target
        # collision points in the hand's lateral frame (x, y); height along -approach
        rel = coll - centre
        px, py, height = rel @ x_axis, rel @ closing, rel[:, 2]
        in_fingers = (np.abs(px) <= hx) & (np.abs(py) >= ap / 2.0) & (np.abs(py) <= ap / 2.0 + fw)
        in_palm = (px >= palm.lo[0]) & (px <= palm.hi[0]) & (py >= palm.lo[1]) & (py <= palm.hi[1])
        # descend from just above the target until a finger or the palm meets a point
        start = top_z + 0.01
        finger_stop = float(height[in_fingers & (height < start)].max(initial=-np.inf))
        palm_stop = float(height[in_palm & (height < start + hd)].max(initial=-np.inf)) - hd
        tip_height = max(finger_stop, palm_stop, top_z - hd) + cfg.clearance_m
        finger_hit = in_fingers & (height >= tip_height) & (height <= tip_height + hd)
        palm_hit = (
            in_palm & (height >= tip_height + hd) & (height <= tip_height + hd + cfg.palm_depth_m)
        )
        if finger_hit.any() or palm_hit.any():
            continue  # something taller than the target stands in the hand's way
        inside = (
            (np.abs(px) <= hx)
            & (np.abs(py) < ap / 2.0)
            & (height >= tip_height)
            & (height <= tip_height + hd)
        )
        if int(inside.sum()) < cfg.min_points:
            continue
        pose = np.eye(4)
        pose[:3, :3] = np.stack([x_axis, closing, approach], axis=1)
        pose[:3, 3] = centre + np.array([0.0, 0.0, tip_height + hand.fingertip_z_m])
        poses.append(pose)
        scores.append(math.cos(math.radians(step)) ** 2 * (1.0 - extent / ap))
        infos.append({"planner": "baseline", "yaw_step_deg": step, "extent_m": extent})
    if not poses:
        return np.zeros((0, 4, 4)), np.zeros(0), []
    # the descent used the coarse grid: drop hands that touch a voxel of the full cloud
    free = ~hands_collide(np.asarray(poses), cloud.points, hand, cfg.palm_depth_m)
    poses = [p for p, f in zip(poses, free, strict=True) if f]
    scores = [s for s, f in zip(scores, free, strict=True) if f]
    infos = [i for i, f in zip(infos, free, strict=True) if f]
    if not poses:
        return np.zeros((0, 4, 4)), np.zeros(0), []
    order = np.argsort(-np.asarray(scores), kind="stable")
    return (
        np.asarray(poses)[order],
        np.asarray(scores)[order],
        [infos[i] for i in order],
    )


@PLANNERS.register
class BaselinePlanner:
    """Top-down grasp across the target's minor axis (see module doc)."""

    name = "baseline"
    one_object_roi = True
    """Its region of interest must be one object (it fits the hand to the ROI's extent);
    declutter rounds give it each object's pixels in turn."""

    def __init__(self, config: BaselineConfig | None = None) -> None:
        self.config = config or BaselineConfig()
        self.hand = hand_model()

    def plan(self, request: PlanRequest) -> PlanResult:
        t0 = time.perf_counter()
        cloud = preprocess(
            request.points_cam,
            request.world_T_cam,
            request.roi,
            self.config.cloud,
            request.origins_cam,
        )
        info: dict[str, Any] = {"cloud_points": len(cloud), "roi_points": int(cloud.roi.sum())}
        if int(cloud.roi.sum()) < 3:
            return PlanResult(
                [],
                "the region of interest has fewer than 3 valid points",
                time.perf_counter() - t0,
                info,
            )
        poses, scores, infos = top_down_grasps(cloud, self.hand, self.config)
        if len(poses) == 0:
            return PlanResult(
                [],
                "no top-down grasp fits the target's footprint without collision",
                time.perf_counter() - t0,
                info,
            )
        corridor = corridor_check(request, self.hand, self.config.corridor)
        blocked = grasp_filter(cloud, self.hand, corridor, self.config.max_other_points)
        poses, free, both = orient(poses, blocked)
        if not free.any():
            return PlanResult(
                [],
                "no top-down grasp of the target has a free way in",
                time.perf_counter() - t0,
                info,
            )
        kept = np.flatnonzero(free)
        order, poses, both, shadowed = prefer_seen_free(poses[kept], both[kept], corridor)
        grasps = [
            Grasp(
                p,
                self.hand.max_aperture_m,
                float(scores[k]),
                {**infos[k], "shadowed": bool(sh)},
                flip_checked=bool(b),
            )
            for p, k, b, sh in zip(poses, kept[order], both, shadowed, strict=True)
        ]
        return PlanResult(grasps, None, time.perf_counter() - t0, info)
