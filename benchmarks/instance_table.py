"""Issue 12's instance-segmentation table: COCO mask AP of the Panoptic-DeepLab detector
against the semantic segmenter's class map read as instances, on RED's test split and
on fresh scenes that hold one class twice.

Usage:
  python benchmarks/instance_table.py --data data/red_dr240 --weights RUN/best.pt \\
      [--view-stride 3] [--pairs-scenes 8] [--resamples 200]

Rows, each scored on the same views:

* ``panoptic-deeplab`` with ``--weights`` (a ``redsim train detector --model panoptic``
  run), class-aware grouping (the default) and Panoptic-DeepLab's class-agnostic one;
* ``learned``, the shipped semantic segmenter, its class map read as instances (each
  class's pixels one object, score 1: ``class regions``).

Two sets of views: every ``--view-stride``-th view of the dataset's test scenes (RED:
each class at most once per scene, so class equals instance) and every 9th view of
``--pairs-scenes`` fresh randomised scenes from seed 9100 in which one class appears
twice (``redsim eval detector --two-of-a-kind``). AP, AP50 and AP75 with
``pycocotools``; the difference of each panoptic row from ``learned`` gets a paired 95 %
bootstrap interval over views (``--resamples``). Inference time: ms per view of the
whole call (forward pass and grouping), one torch thread. Writes the
``detectors_instance`` section of RESULTS.md and results/detectors_instance.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import git_commit, machine, write_section  # noqa: E402

KEYS = ("ap", "ap50", "ap75")


def _bootstrap_difference(
    a: list[Any], b: list[Any], resamples: int, seed: int
) -> dict[str, list[float]]:
    """95 % percentile interval of AP(a) - AP(b), resampling the same views for both."""
    from redsim.detection.instance import coco_instance_metrics

    rng = np.random.default_rng(seed)
    n = len(a)
    diffs: dict[str, list[float]] = {k: [] for k in KEYS}
    for _ in range(resamples):
        idx = rng.integers(0, n, n)
        truths = [a[i][0] for i in idx]
        ma = coco_instance_metrics(truths, [a[i][1] for i in idx])
        mb = coco_instance_metrics(truths, [b[i][1] for i in idx])
        for k in KEYS:
            diffs[k].append(ma[k] - mb[k])
    return {
        k: [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] for k, v in diffs.items()
    }


def main() -> None:
    import torch

    from redsim.training.detector import evaluate_detector

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--weights", type=Path, required=True, help="a panoptic run's best.pt")
    ap.add_argument("--view-stride", type=int, default=3)
    ap.add_argument("--pairs-scenes", type=int, default=8)
    ap.add_argument("--resamples", type=int, default=200)
    ap.add_argument("--out", type=Path, default=Path("runs/det/eval-instance"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = [
        ("panoptic-deeplab, class-aware grouping", "panoptic-deeplab", {"grouping": "class"}),
        ("panoptic-deeplab, class-agnostic grouping", "panoptic-deeplab", {"grouping": "agnostic"}),
        ("learned (shipped), class regions", "learned", {}),
    ]
    sets = {
        "red_test": {"data": args.data, "view_stride": args.view_stride},
        "two_of_a_kind": {
            "scenes": args.pairs_scenes,
            "seed": 9100,
            "view_stride": 9,
            "two_of_a_kind": True,
        },
    }
    results: dict[str, dict[str, Any]] = {}
    per_view: dict[str, dict[str, list[Any]]] = {}
    for set_name, where in sets.items():
        results[set_name], per_view[set_name] = {}, {}
        for label, name, options in rows:
            kept: list[Any] = []
            t0 = time.perf_counter()
            m = evaluate_detector(
                name,
                args.out
                / set_name
                / label.split(",")[0].split(" ")[0]
                / options.get("grouping", "-"),
                weights=args.weights if name == "panoptic-deeplab" else None,
                progress=False,
                detector_options=options,
                instances_out=kept,
                **where,  # type: ignore[arg-type]
            )
            m["wall_s"] = time.perf_counter() - t0
            results[set_name][label] = {k: v for k, v in m.items() if k != "class_iu"}
            per_view[set_name][label] = kept
            print(f"{set_name} / {label}: AP {m['ap']:.4f} ({m['images']} views)", flush=True)
        base = rows[-1][0]
        for label, _, _ in rows[:-1]:
            results[set_name][label]["ap_minus_learned_95"] = _bootstrap_difference(
                per_view[set_name][label], per_view[set_name][base], args.resamples, seed=0
            )
    md = _markdown(results, args)
    payload = {
        "results": results,
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    write_section("detectors_instance", md, payload)
    print(md)


def _markdown(results: dict[str, dict[str, Any]], args: argparse.Namespace) -> str:
    m = machine()
    lines = [
        "## Detectors: instance segmentation, COCO mask AP (`benchmarks/instance_table.py`)",
        "",
        f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, "
        f"{time.strftime('%Y-%m-%d')}. Weights: `{args.weights}`. RED test: every k-th view (k = "
        f"{args.view_stride}) of the test scenes of `{args.data}` (each class at most "
        f"once per scene). Two of a kind: every 9th view of {args.pairs_scenes} fresh "
        "randomised scenes (seed 9100), each holding one class twice. AP over IoU 0.50:0.95, "
        "AP50, AP75 (`pycocotools`, masks); in brackets the paired 95 % bootstrap interval "
        f"of the difference from `learned` ({args.resamples} resamples of the views). "
        "Target IoU: each visible object's mask from `detect` (the best instance of its "
        "class; `learned`: the class's pixels).",
        "",
        "| views | detector | AP | AP50 | AP75 | AP - learned | mean IU | target IoU | misses | ms / view |",
        "|---|---|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    for set_name, rows in results.items():
        for label, r in rows.items():
            diff = r.get("ap_minus_learned_95")
            dtext = f"[{100 * diff['ap'][0]:+.1f}, {100 * diff['ap'][1]:+.1f}]" if diff else "-"
            lines.append(
                f"| {set_name.replace('_', ' ')} ({r['images']}) | {label} | {100 * r['ap']:.2f} | "
                f"{100 * r['ap50']:.2f} | {100 * r['ap75']:.2f} | {dtext} | "
                f"{100 * r['metrics']['mean_iu']:.2f} | {100 * r['target_iou']:.2f} | "
                f"{100 * r['target_miss']:.1f} % | {r['ms_per_view']:.1f} |"
            )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
