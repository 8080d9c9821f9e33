"""Regenerate docs/img/randomization.png: one scene, plain and with domain randomisation.

Rows: the plain render (RGB, depth) and three randomised looks of the same scene and
viewpoint (scene seeds 0-2 of the appearance draw), each RGB beside its D435-like depth
(black = no return). Usage: .venv/bin/python scripts/make_randomization_figure.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from redsim import geometry, render, scene, viz
from redsim.randomization import ON, scene_rng, view_rng

OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "randomization.png"
VIEW = 40  # elevation 40 deg, azimuth 40 deg


def _panel(view, caption: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    depth = viz.colorize_depth(view.depth_m, max_m=0.9)
    depth[view.depth_m <= 0] = 0
    row = np.concatenate([view.rgb, depth], axis=1)
    cv2.putText(
        row, caption, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 3, cv2.LINE_AA
    )
    cv2.putText(row, caption, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (20, 20, 20), 1, cv2.LINE_AA)
    return row


def main() -> None:
    sc = scene.sample_scene(0)
    vp = geometry.viewpoint_from_index(VIEW)
    rows = []
    sm = scene.build_model(sc, with_robot=False)
    with render.SceneRenderer(sm, 240, 320) as r:
        rows.append(_panel(r.render_viewpoint(sm.make_data(), vp, amodal=False), "plain"))
    sm = scene.build_model(sc, with_robot=False, textured=True)
    data = sm.make_data()
    with render.SceneRenderer(sm, 240, 320, randomization=ON) as r:
        for k in range(3):
            r.randomize_scene(scene_rng(k, 0))
            view = r.render_viewpoint(data, vp, amodal=False, rng=view_rng(k, 0, VIEW))
            rows.append(_panel(view, f"randomised, draw {k}"))
    grid = np.concatenate(
        [np.concatenate(rows[:2], axis=1), np.concatenate(rows[2:], axis=1)], axis=0
    )
    viz.save_png(OUT, grid)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
