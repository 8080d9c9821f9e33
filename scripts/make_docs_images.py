"""Regenerate docs/img/scene_views.png: one scene (seed 0) from three viewpoints.

Usage: .venv/bin/python scripts/make_docs_images.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from redsim import geometry, render, scene, viz
from redsim.cli import DEMO_VIEWPOINTS

OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "scene_views.png"


def main() -> None:
    sc = scene.sample_scene(0)
    sm = scene.build_model(sc, with_robot=True)
    data = sm.make_data()
    labels = {o.instance_id: o.name for o in sc.objects}
    rows = []
    with render.SceneRenderer(sm, 480, 640) as r:
        for el, az in DEMO_VIEWPOINTS:
            view = r.render_viewpoint(data, geometry.Viewpoint(el, az))
            panel = viz.view_panels(view, labels)
            cv2.putText(
                panel,
                f"elevation {el:g}, azimuth {az:g}",
                (12, 28),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.8,
                (20, 20, 20),
                2,
                cv2.LINE_AA,
            )
            rows.append(
                cv2.resize(
                    panel, (panel.shape[1] // 2, panel.shape[0] // 2), interpolation=cv2.INTER_AREA
                )
            )
    viz.save_png(OUT, np.concatenate(rows, axis=0))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
