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
  class's pixels one object, scored by the mean probability of its class there:
  ``class regions``).

First the grouping's three settings, the scoring, the centre threshold and the NMS
window, are chosen on validation views only: every 9th view of the dataset's validation
scenes and every 9th view of 6 fresh two-of-a-kind scenes from seed 9200, by the mean of
the two APs (``--thresholds``, ``--kernels``; both scorings). Then two sets of test views: every ``--view-stride``-th view of the dataset's test scenes (RED:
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
SCORINGS = ("heat", "class")  # redsim.detection.instance.SCORINGS
VAL_PAIRS_SEED = 9200
TEST_PAIRS_SEED = 9100


def _outputs(net: Any, views: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    """The network's outputs (logits in float16 to save memory) for (rgb, depth_m) views."""
    import torch

    from redsim.detection.segnet import to_tensors

    out = []
    with torch.inference_mode():
        for rgb, depth in views:
            mm = np.rint(np.asarray(depth) * 1000.0).clip(0, 65535).astype(np.uint16)
            x, d = to_tensors(np.asarray(rgb)[None], mm[None])
            logits, centre, offset = net.forward_all(x, d)
            out.append((logits[0].half(), centre[0].clone(), offset[0].clone()))
    return out


def choose_grouping(
    weights: Path,
    data: Path,
    thresholds: list[float],
    kernels: list[int],
    scorings: tuple[str, ...] = SCORINGS,
) -> dict[str, Any]:
    """AP of each (scoring, threshold, kernel) on the validation views; the best by the
    mean AP."""
    from redsim.dataset.readers import open_dataset
    from redsim.detection.checkpoint import load_weights
    from redsim.detection.instance import (
        class_region_instances,
        coco_instance_metrics,
        group_instances,
    )
    from redsim.detection.segnet import class_map, fold_batch_norms
    from redsim.training.detector import _fresh_views

    net, _ = load_weights(weights)
    fold_batch_norms(net)
    reader = open_dataset(data)
    sets: dict[str, tuple[list[Any], list[Any]]] = {}
    red_views, red_truth = [], []
    for sid in reader.split("val"):
        info = reader.scene_info(sid)
        for v in range(0, 180, 9):
            view = reader.view(sid, v, rgb=True, depth=True, modal=True)
            modal = view.need("modal")
            red_views.append((view.rgb, view.need("depth_m")))
            red_truth.append(
                [(modal == i, c) for i, c in zip(info.instance_ids, info.class_ids, strict=True)
                 if np.any(modal == i)]
            )  # fmt: skip
    sets["red_val"] = (_outputs(net, red_views), red_truth)
    pair_views, pair_truth = [], []
    for ev in _fresh_views(6, VAL_PAIRS_SEED, (240, 320), 9, two_of_a_kind=True):
        pair_views.append((ev.rgb, ev.depth_m))
        pair_truth.append([(ev.modal == i, c) for i, c, _ in ev.objects if np.any(ev.modal == i)])
    sets["two_of_a_kind_val"] = (_outputs(net, pair_views), pair_truth)
    table: list[dict[str, Any]] = []
    for name, (outs, truths) in sets.items():
        regions = [
            class_region_instances(class_map(o[0].float()).numpy(), o[0].float()) for o in outs
        ]
        table.append({"set": name, "class_regions": coco_instance_metrics(truths, regions)})
    rows = []
    for scoring in scorings:
        for thr in thresholds:
            for kernel in kernels:
                row: dict[str, Any] = {"scoring": scoring, "threshold": thr, "nms_kernel": kernel}
                for name, (outs, truths) in sets.items():
                    preds = [
                        group_instances(
                            o[0].float(), o[1], o[2], threshold=thr, nms_kernel=kernel,
                            scoring=scoring,
                        )
                        for o in outs
                    ]  # fmt: skip
                    row[name] = coco_instance_metrics(truths, preds)
                row["mean_ap"] = float(np.mean([row[n]["ap"] for n in sets]))
                rows.append(row)
                print(
                    f"scoring {scoring}, threshold {thr}, kernel {kernel}: "
                    f"mean AP {row['mean_ap']:.4f}",
                    flush=True,
                )
    best = max(rows, key=lambda r: r["mean_ap"])
    return {
        "rows": rows,
        "class_regions": table,
        "views": {n: len(v[1]) for n, v in sets.items()},
        "best": {k: best[k] for k in ("scoring", "threshold", "nms_kernel")},
    }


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
    ap.add_argument("--thresholds", default="0.1,0.2,0.3,0.4")
    ap.add_argument("--kernels", default="7,15,25,35")
    args = ap.parse_args()
    torch.set_num_threads(1)
    chosen = choose_grouping(
        args.weights,
        args.data,
        [float(x) for x in args.thresholds.split(",")],
        [int(x) for x in args.kernels.split(",")],
    )
    best = chosen["best"]
    print(f"chosen on validation: {best}", flush=True)
    rows = [
        (
            "panoptic-deeplab, class-aware grouping",
            "panoptic-deeplab",
            {"grouping": "class", **best},
        ),
        (
            "panoptic-deeplab, class-agnostic grouping",
            "panoptic-deeplab",
            {"grouping": "agnostic", **best},
        ),
        ("learned (shipped), class regions", "learned", {}),
    ]
    sets = {
        "red_test": {"data": args.data, "view_stride": args.view_stride},
        "two_of_a_kind": {
            "scenes": args.pairs_scenes,
            "seed": TEST_PAIRS_SEED,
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
    md = _markdown(results, chosen, args)
    payload = {
        "grouping_choice": chosen,
        "results": results,
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    write_section("detectors_instance", md, payload)
    print(md)


def _markdown(
    results: dict[str, dict[str, Any]], chosen: dict[str, Any], args: argparse.Namespace
) -> str:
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
        "Class regions: each class's pixels of the class map as one object, scored by the "
        "mean softmax probability of the class over them. "
        "Target IoU: each visible object's mask from `detect` (the best instance of its "
        "class; `learned`: the class's pixels). ms / view: the evaluation's own timing of "
        "each call, with whatever else ran on the machine (`bench_detector.py` times "
        "inference alone).",
        "",
        "Grouping chosen on validation (mean of the two validation APs; views: "
        + ", ".join(f"{k} {v}" for k, v in chosen["views"].items())
        + f"): scoring `{chosen['best']['scoring']}`, threshold {chosen['best']['threshold']}, "
        f"NMS window {chosen['best']['nms_kernel']}. "
        "Class regions on the same validation views: "
        + ", ".join(
            f"{t['set']} AP {100 * t['class_regions']['ap']:.2f}" for t in chosen["class_regions"]
        )
        + ".",
        "",
        "Scoring `class`: an instance's score is the mean probability of its class over its "
        "pixels; `heat`: that times its centre's heat.",
        "",
        "| scoring | threshold | NMS window | red val AP | two of a kind val AP | mean |",
        "|---|---:|---:|---:|---:|---:|",
        *(
            f"| {r['scoring']} | {r['threshold']} | {r['nms_kernel']} | "
            f"{100 * r['red_val']['ap']:.2f} | "
            f"{100 * r['two_of_a_kind_val']['ap']:.2f} | {100 * r['mean_ap']:.2f} |"
            for r in chosen["rows"]
        ),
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
