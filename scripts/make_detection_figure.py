"""Regenerate docs/img/detection.png: the shipped ``learned`` detector on a fresh scene.

A scene the dataset never held (scene seed 9001), rendered with domain randomisation at
240 x 320 from three viewpoints. Each row: the RGB view, the true class of every pixel,
the detector's class map, and the target mask of the least visible object (green:
found, red: missed, blue: labelled target but not it). Usage:
.venv/bin/python scripts/make_detection_figure.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from redsim import geometry, render, scene, viz
from redsim.assets import catalog
from redsim.benchmark.trial import detection_quality
from redsim.detection import make_detector
from redsim.randomization import ON, scene_rng, view_rng
from redsim.training.detector import view_labels

OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "detection.png"
SEED = 9001
VIEWS = (40, 100, 160)


def main() -> None:
    entries = catalog.load_catalog()
    palette = np.random.default_rng(5).integers(40, 255, (256, 3)).astype(np.uint8)
    palette[0] = 0
    sc = scene.sample_scene(SEED)
    instance_ids = tuple(o.instance_id for o in sc.objects)
    class_ids = tuple(entries[o.name].class_id for o in sc.objects)
    det = make_detector("learned")
    sm = scene.build_model(sc, with_robot=False, textured=True)
    data = sm.make_data()
    rows = []
    with render.SceneRenderer(sm, 240, 320, randomization=ON) as r:
        r.randomize_scene(scene_rng(SEED, 0))
        for v in VIEWS:
            view = r.render_viewpoint(
                data, geometry.viewpoint_from_index(v), amodal=False, rng=view_rng(SEED, 0, v)
            )
            modal = view.need("modal")
            ids, counts = np.unique(modal[modal > 0], return_counts=True)
            target = int(ids[np.argmin(counts)])
            name = next(o.name for o in sc.objects if o.instance_id == target)
            truth = view_labels(modal, instance_ids, class_ids)
            pred = det.segment(view.need("rgb"), view.need("depth_m"))
            mask = pred == entries[name].class_id
            true_mask = modal == target
            overlay = np.zeros((*mask.shape, 3), np.uint8)
            overlay[mask & true_mask] = (60, 200, 60)
            overlay[~mask & true_mask] = (220, 50, 50)
            overlay[mask & ~true_mask] = (60, 90, 230)
            iou = detection_quality(mask, true_mask)["iou"]
            rows.append(
                np.concatenate(
                    [
                        viz.caption(view.need("rgb").copy(), f"view {v}"),
                        viz.caption(palette[truth], "true classes"),
                        viz.caption(palette[pred], "learned"),
                        viz.caption(overlay, f"{name}: IoU {iou:.2f}"),
                    ],
                    axis=1,
                )
            )
    viz.save_png(OUT, np.concatenate(rows, axis=0))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
