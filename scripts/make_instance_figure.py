"""Regenerate docs/img/instances.png: instances on a fresh scene that holds one class twice.

Scene 0 of the instance table's two-of-a-kind set (seed 9100, never in a dataset),
rendered with domain randomisation at 240 x 320 from three viewpoints. Each row: the
RGB view, the true instances (one colour per object), the shipped ``learned`` class map
read as instances (each class one object) and the ``panoptic-deeplab`` instances,
captioned with the number of objects each finds. Usage:
.venv/bin/python scripts/make_instance_figure.py [--weights FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from redsim import geometry, render, scene, viz
from redsim.dataset.generate import scene_seed
from redsim.detection import make_detector
from redsim.detection.instance import class_region_instances
from redsim.randomization import ON, scene_rng, view_rng
from redsim.training.detector import two_of_a_kind_names

OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "instances.png"
SEED = 9100
VIEWS = (40, 100, 160)


def _paint(masks: list[np.ndarray], shape: tuple[int, int], palette: np.ndarray) -> np.ndarray:
    out = np.zeros((*shape, 3), np.uint8)
    for k, m in enumerate(masks):
        out[m] = palette[k + 1]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--weights", type=Path, default=None, help="panoptic weights (default: shipped)"
    )
    args = ap.parse_args()
    palette = np.random.default_rng(3).integers(40, 255, (64, 3)).astype(np.uint8)
    names = two_of_a_kind_names(SEED, 0)
    sc = scene.sample_scene_with_retries(scene_seed(SEED, 0), names=names, allow_repeats=True)
    semantic = make_detector("learned")
    panoptic = make_detector(
        "panoptic-deeplab", **({"weights": args.weights} if args.weights else {})
    )
    sm = scene.build_model(sc, with_robot=False, textured=True)
    data = sm.make_data()
    rows = []
    with render.SceneRenderer(sm, 240, 320, randomization=ON) as r:
        r.randomize_scene(scene_rng(SEED, 0))
        for v in VIEWS:
            view = r.render_viewpoint(
                data, geometry.viewpoint_from_index(v), amodal=False, rng=view_rng(SEED, 0, v)
            )
            rgb, depth, modal = view.need("rgb"), view.need("depth_m"), view.need("modal")
            truth = [modal == o.instance_id for o in sc.objects if np.any(modal == o.instance_id)]
            regions = class_region_instances(semantic.segment(rgb, depth))  # type: ignore[attr-defined]
            found = panoptic.instances(rgb, depth)  # type: ignore[attr-defined]
            shape = modal.shape
            rows.append(
                np.concatenate(
                    [
                        viz.caption(rgb.copy(), f"view {v}: 2 x {names[0]}"),
                        viz.caption(_paint(truth, shape, palette), f"true: {len(truth)} objects"),
                        viz.caption(
                            _paint([i.mask for i in regions], shape, palette),
                            f"learned classes: {len(regions)}",
                        ),
                        viz.caption(
                            _paint([i.mask for i in found], shape, palette),
                            f"panoptic: {len(found)}",
                        ),
                    ],
                    axis=1,
                )
            )
    viz.save_png(OUT, np.concatenate(rows, axis=0))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
