"""Pictures of grasps for people: hands drawn as U shapes on a rendered view."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.grasping.base import Grasp
from redsim.grasping.hand import HandModel, hand_model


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
