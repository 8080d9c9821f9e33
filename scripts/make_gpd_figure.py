"""Regenerate docs/img/gpd_grasps.png: the top grasps of gpd and baseline on one clutter view.

Each hand is drawn as a U (fingers and wrist) coloured by its score (red 0 .. green 1).

Usage: .venv/bin/python scripts/make_gpd_figure.py
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.grasping.base import Grasp
from redsim.grasping.hand import HandModel, hand_model

OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "gpd_grasps.png"


def hand_outline(hand: HandModel, width_m: float | None = None) -> NDArray[np.float64]:
    """(5, 3) polyline in the tcp frame: left tip, left root, right root, right tip; and the wrist."""
    w = (hand.max_aperture_m if width_m is None else width_m) / 2.0 + hand.finger_width_m / 2.0
    tip, root = hand.fingertip_z_m, hand.finger_root_z_m
    return np.array(
        [[0.0, w, tip], [0.0, w, root], [0.0, -w, root], [0.0, -w, tip], [0.0, 0.0, root - 0.04]]
    )


def draw_grasps(
    rgb: NDArray[np.uint8],
    intrinsics: geo.Intrinsics,
    world_T_cam: NDArray[np.float64],
    grasps: Sequence[Grasp],
    hand: HandModel | None = None,
    thickness: int = 2,
) -> NDArray[np.uint8]:
    """Draw each grasp (worst first, so the best is on top) coloured by score (red 0 .. green 1)."""
    hand = hand or hand_model()
    img = np.ascontiguousarray(rgb.copy())
    cam_T_world = geo.invert_transform(world_T_cam)
    for g in sorted(grasps, key=lambda g: g.score):
        pts = geo.transform_points(cam_T_world @ g.world_T_tcp, hand_outline(hand, g.width_m))
        if np.any(pts[:, 2] <= 1e-3):
            continue
        uv = np.round(intrinsics.project(pts)).astype(np.int32)
        s = float(np.clip(g.score, 0.0, 1.0))
        colour = (int(255 * (1 - s)), int(255 * s), 40)
        cv2.polylines(img, [uv[:4].reshape(-1, 1, 2)], False, colour, thickness, cv2.LINE_AA)
        mid = (uv[1] + uv[2]) // 2
        cv2.line(img, tuple(int(v) for v in mid), tuple(int(v) for v in uv[4]), colour, thickness)
    return img


def top_grasps_figure(
    scene_seed: int = 11,
    names: Sequence[str] = ("cola", "box", "cup", "orange"),
    elevation_deg: float = 50.0,
    azimuth_deg: float = 60.0,
    planners: Sequence[str] = ("gpd", "baseline"),
    top: int = 5,
    size: tuple[int, int] = (480, 640),
) -> NDArray[np.uint8]:
    """One rendered clutter view per planner with its ``top`` grasps on object 1 drawn on it."""
    from redsim import render, scene
    from redsim.grasping.base import PlanRequest, make_planner

    sc = scene.sample_scene(scene_seed, names=list(names))
    sm = scene.build_model(sc, with_robot=False)
    data = sm.make_data()
    with render.SceneRenderer(sm, *size) as r:
        view = r.render_viewpoint(data, geo.Viewpoint(elevation_deg, azimuth_deg), amodal=False)
    assert view.rgb is not None and view.depth_m is not None and view.modal is not None
    pts, rc = geo.unproject_depth(view.depth_m, view.intrinsics)
    roi = view.modal[rc[:, 0], rc[:, 1]] == 1
    panels = []
    for name in planners:
        result = make_planner(name).plan(PlanRequest(pts, view.world_T_cam, roi, seed=scene_seed))
        img = draw_grasps(view.rgb, view.intrinsics, view.world_T_cam, result.grasps[:top])
        label = f"{name}: top {min(top, len(result.grasps))} of {len(result.grasps)} on {sc.objects[0].name}"
        cv2.putText(img, label, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
        panels.append(img)
    return np.concatenate(panels, axis=1)


def main() -> None:
    from redsim import viz

    viz.save_png(OUT, top_grasps_figure())
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
