"""The ``gpd`` planner: GPD's candidates, descriptors and LeNet on one view's cloud.

Pipeline (ten Pas et al., IJRR 2017; docs/paper.md): voxelise the cloud and
estimate normals (:mod:`~redsim.grasping.cloud`), sample points in the region of
interest and grow collision-free, deepened hands around them
(:mod:`~redsim.grasping.candidates`), describe each hand by images of its closing
region (:mod:`~redsim.grasping.descriptors`) and score them with the LeNet
(:mod:`~redsim.grasping.classifier`). Grasps come back sorted by score, as the
world pose of the gripper's ``tcp`` with the full opening as width.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim.errors import InvalidValueError
from redsim.grasping.base import PLANNERS, Grasp, PlanRequest, PlanResult
from redsim.grasping.candidates import (
    CandidateConfig,
    Candidates,
    biting,
    closing_region_box,
    generate_candidates,
    grasp_filter,
    hands_collide,
    orient,
    prefer_seen_free,
)
from redsim.grasping.classifier import PRECISIONS, GraspClassifier, load_classifier
from redsim.grasping.cloud import Cloud, CloudConfig, preprocess
from redsim.grasping.corridor import Corridor, CorridorConfig, corridor_check, tcp_coordinates
from redsim.grasping.descriptors import VolumePoints, grasp_images, volume_points
from redsim.grasping.hand import HandModel, hand_model


@dataclasses.dataclass(frozen=True)
class GPDConfig:
    """Settings of the GPD planner (the descriptor comes with the weights)."""

    cloud: CloudConfig = dataclasses.field(default_factory=CloudConfig)
    candidates: CandidateConfig = dataclasses.field(default_factory=CandidateConfig)
    max_grasps: int = 100
    """Grasps returned at most, best first."""
    max_other_points: int | None = 3
    """Hands with more than this many voxels of other objects (or the table) between
    their open fingers are dropped: they would close on a neighbour too and lift it
    with the target (``wrong_object``). None: keep them (GPD)."""
    corridor: CorridorConfig = dataclasses.field(default_factory=CorridorConfig)
    """The executor's way in (descent and approach) must be free in the view's cloud
    (:mod:`~redsim.grasping.corridor`); ``CorridorConfig(approach_m=0, rise_m=0)``: GPD's
    hand-only test."""
    precision: str = "float32"
    """The LeNet's arithmetic: ``float32`` or ``bfloat16`` (see
    :meth:`~redsim.grasping.classifier.GraspClassifier.score`)."""

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise InvalidValueError(
                f"GPDConfig.precision {self.precision!r}: allowed {', '.join(PRECISIONS)}"
            )
        if self.max_grasps < 1:
            raise InvalidValueError("GPDConfig.max_grasps must be >= 1")
        if self.max_other_points is not None and self.max_other_points < 0:
            raise InvalidValueError("GPDConfig.max_other_points must be >= 0 or None")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def view_candidates(
    points_cam: NDArray[np.floating],
    world_T_cam: NDArray[np.floating],
    roi: NDArray[np.bool_] | None,
    rng: np.random.Generator,
    cloud_config: CloudConfig | None = None,
    candidate_config: CandidateConfig | None = None,
    hand: HandModel | None = None,
    origins_cam: NDArray[np.floating] | None = None,
) -> tuple[Cloud, Candidates]:
    """Preprocess a view's cloud and generate its candidates (planner and training share it)."""
    cloud = preprocess(points_cam, world_T_cam, roi, cloud_config, origins_cam)
    cands = generate_candidates(cloud, hand or hand_model(), rng, candidate_config)
    return cloud, cands


@dataclasses.dataclass(frozen=True)
class Ranked:
    """The planner's pick: candidate indices in rank order, each hand's pose (turned when
    only the turned hand is free) and whether both turns were checked free."""

    order: NDArray[np.intp]
    poses: NDArray[np.float64]
    flip_checked: NDArray[np.bool_]


def rank_candidates(
    cloud: Cloud,
    cands: Candidates,
    scores: NDArray[np.float64],
    hand: HandModel,
    limit: int,
    palm_depth_m: float,
    blocked: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None,
) -> Ranked:
    """The ``limit`` best-scoring candidates that are collision-free on the full cloud.

    Candidates were grown on the coarse collision grid; here they are checked in rank
    order (stable for ties), in blocks, against every voxel of the planner's cloud, so
    no returned hand has a point of it in a finger or the palm. ``blocked`` (poses ->
    mask) drops more, e.g. grasps whose motion corridor is not free; it is asked of each
    hand and of its 180-degree turn (:func:`~redsim.grasping.candidates.orient`).
    """
    order = np.argsort(-scores, kind="stable")
    raw = cloud.points
    if len(raw) == 0:
        idx = order[:limit]
        poses, _, both = orient(cands.world_T_tcp[idx], None)
        return Ranked(idx, poses, both)
    tree = cKDTree(raw)
    keep: list[NDArray[np.intp]] = []
    poses_kept: list[NDArray[np.float64]] = []
    both_kept: list[NDArray[np.bool_]] = []
    found, block = 0, max(2 * limit, 32)
    for start in range(0, len(order), block):
        idx = order[start : start + block]
        ok = idx[~hands_collide(cands.world_T_tcp[idx], raw, hand, palm_depth_m, tree)]
        poses, free, both = orient(cands.world_T_tcp[ok], blocked)
        keep.append(ok[free])
        poses_kept.append(poses[free])
        both_kept.append(both[free])
        found += int(free.sum())
        if found >= limit:
            break
    if not keep:
        return Ranked(order[:0], np.zeros((0, 4, 4)), np.zeros(0, dtype=bool))
    return Ranked(
        np.concatenate(keep)[:limit],
        np.concatenate(poses_kept)[:limit],
        np.concatenate(both_kept)[:limit],
    )


def to_grasps(
    cands: Candidates,
    scores: NDArray[np.float64],
    hand: HandModel,
    ranked: Ranked,
    source: str,
) -> list[Grasp]:
    """The ranked candidates as :class:`Grasp` objects (at the full opening)."""
    return [
        Grasp(
            pose,
            hand.max_aperture_m,
            float(scores[i]),
            {
                "planner": source,
                "sample_index": int(cands.sample_index[i]),
                "orientation": int(cands.orientation[i]),
                "points_inside": int(cands.points_inside[i]),
            },
            flip_checked=bool(both),
        )
        for i, pose, both in zip(ranked.order, ranked.poses, ranked.flip_checked, strict=True)
    ]


def lift_candidates(
    cloud: Cloud,
    cands: Candidates,
    corridor: Corridor | None,
    hand: HandModel,
    config: CandidateConfig,
) -> tuple[Candidates, VolumePoints]:
    """Back hands that reach below the support out along their approach
    (:meth:`Corridor.lift`, ``deepen_clearance_m`` above it); keep those that still hold
    ``min_points`` cloud points between the fingers. Returns them with their
    :func:`~redsim.grasping.descriptors.volume_points` (the closing region lies inside
    that volume, so the moved hands are counted from it). ``corridor`` None: no lift."""
    if corridor is None:
        return cands, volume_points(cloud, cands.world_T_tcp, hand)
    poses, ok = corridor.lift(cands.world_T_tcp, config.deepen_clearance_m)
    idx = np.flatnonzero(ok)
    poses = poses[idx]
    volume = volume_points(cloud, poses, hand)
    inside = cands.points_inside[idx].copy()
    moved = np.any(poses[:, :3, 3] != cands.world_T_tcp[idx, :3, 3], axis=1)
    if moved.any():
        exact = tcp_coordinates(poses, cloud.points)
        hit = volume.in_box(closing_region_box(hand), exact, moved[volume.hand])
        counts = np.bincount(volume.hand[hit], minlength=len(poses))
        inside[moved] = counts[moved]
    keep = ~moved | (inside >= config.min_points)
    out = cands.subset(idx[keep])
    out.world_T_tcp = poses[keep]
    out.points_inside = inside[keep]
    return out, volume if keep.all() else volume.subset(np.flatnonzero(keep))


@PLANNERS.register
class GPDPlanner:
    """GPD on the request's cloud and ROI (uses no privileged simulator state)."""

    name = "gpd"

    def __init__(
        self,
        config: GPDConfig | None = None,
        weights: str | Path | None = None,
        classifier: GraspClassifier | None = None,
    ) -> None:
        self.config = config or GPDConfig()
        self.classifier = classifier if classifier is not None else load_classifier(weights)
        self.hand = hand_model()

    def plan(self, request: PlanRequest) -> PlanResult:
        t0 = time.perf_counter()
        rng = np.random.default_rng(request.seed)
        cloud, cands = view_candidates(
            request.points_cam,
            request.world_T_cam,
            request.roi,
            rng,
            self.config.cloud,
            self.config.candidates,
            self.hand,
            request.origins_cam,
        )
        info: dict[str, Any] = {
            "cloud_points": len(cloud),
            "roi_points": int(cloud.roi.sum()),
            "samples": cands.num_samples,
            "candidates": len(cands),
        }
        if int(cloud.roi.sum()) == 0:
            return PlanResult(
                [], "the region of interest has no valid points", time.perf_counter() - t0, info
            )
        if len(cands) == 0:
            return PlanResult(
                [], "no collision-free hand encloses the target", time.perf_counter() - t0, info
            )
        corridor = corridor_check(request, self.hand, self.config.corridor)
        cands, volume = lift_candidates(cloud, cands, corridor, self.hand, self.config.candidates)
        if corridor is not None:
            info["lifted_candidates"] = len(cands)
            if len(cands) == 0:
                return PlanResult(
                    [],
                    "no hand encloses the target above its support",
                    time.perf_counter() - t0,
                    info,
                )
        deep = biting(cands.world_T_tcp, cloud, self.hand, self.config.candidates, volume)
        if not deep.all():
            cands = cands.subset(np.flatnonzero(deep))
            volume = volume.subset(np.flatnonzero(deep))
            info["biting_candidates"] = len(cands)
            if len(cands) == 0:
                return PlanResult(
                    [],
                    f"no hand bites {self.config.candidates.min_bite_m * 1000:.0f} mm into the target",
                    time.perf_counter() - t0,
                    info,
                )
        images = grasp_images(
            cloud, cands.world_T_tcp, self.hand, self.classifier.descriptor, volume
        )
        scores = self.classifier.score(images, self.config.precision)
        ranked = rank_candidates(
            cloud,
            cands,
            scores,
            self.hand,
            self.config.max_grasps,
            self.config.candidates.palm_depth_m,
            grasp_filter(cloud, self.hand, corridor, self.config.max_other_points),
        )
        if len(ranked.order) == 0:
            return PlanResult(
                [],
                "every candidate touches the full-resolution cloud or has no free way in",
                time.perf_counter() - t0,
                info,
            )
        order, poses, flip, shadowed = prefer_seen_free(ranked.poses, ranked.flip_checked, corridor)
        ranked = Ranked(ranked.order[order], poses, flip)
        grasps = to_grasps(cands, scores, self.hand, ranked, self.name)
        for g, sh in zip(grasps, shadowed, strict=True):
            g.info["shadowed"] = bool(sh)
        info["shadowed_grasps"] = int(shadowed.sum())
        return PlanResult(grasps, None, time.perf_counter() - t0, info)
