"""Issue 12's detector table: the three DeepLabV3+ depth fusions and pointnet-seg, beside
the paper's Table I, on the test split of a randomised dataset.

Usage:
  python benchmarks/detector_table.py --data data/red_dr240 --runs runs/det \\
      [--view-stride 3] [--fresh-scenes 6] [--models pointnet-seg --section detectors_pointseg]

``--runs`` holds one ``redsim train detector`` run folder per model: ``dl-none``,
``dl-pixel``, ``dl-feature`` (``--model deeplabv3 --depth ...``) and ``pointnet-seg``;
missing ones are skipped (``--models`` picks some; ``--section`` names the RESULTS.md
section, so a model trained later gets its own without redoing the others).
``--variant LABEL=DETECTOR:FOLDER`` (repeatable) adds a row for another run of a
registered detector's network (another recipe, say), labelled ``LABEL``; ``--models ''``
scores the variants alone. Every row also gets its per-class IU. Each best-validation checkpoint is scored on every
``--view-stride``-th view of the test scenes (semantic metrics with 95 % bootstrap
intervals over views, and the target-mask IoU every detector gets), and on fresh
randomised scenes the dataset never held (``--fresh-scenes``, seed 9000). Inference
time is the median over 40 test views at 240 x 320, one torch thread, all models timed
in this process. The table goes to the ``detectors`` section of RESULTS.md and
results/detectors.json (with the commit, the machine and every run's config).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import git_commit, machine, write_section  # noqa: E402

PAPER = {  # Table I of the paper (test split): pixel acc, mean acc, mean IU, f.w. IU [%]
    "none": (98.52, 95.02, 90.89, 97.16),
    "pixel": (98.45, 94.56, 90.48, 97.07),
    "feature": (98.41, 93.75, 90.18, 96.94),
}
MODELS = (
    ("deeplab-none", "dl-none"),
    ("deeplab-pixel", "dl-pixel"),
    ("deeplab-feature", "dl-feature"),
    ("pointnet-seg", "pointnet-seg"),
)


def _time_inference(name: str, weights: Path, data: Path, views: int = 40) -> float:
    """Median ms per 240 x 320 view (the target's mask), one thread."""
    import numpy as np
    import torch

    from redsim.dataset.readers import open_dataset
    from redsim.detection import DetectionInput, make_detector

    torch.set_num_threads(1)
    det = make_detector(name, weights=weights)
    reader = open_dataset(data)
    sid = reader.split("test")[0]
    info = reader.scene_info(sid)
    times = []
    for k in range(views + 3):
        v = reader.view(sid, (k * 7) % 180, rgb=True)
        inp = DetectionInput(v.rgb, v.depth_m, info.names[k % len(info.names)])
        t0 = time.perf_counter()
        det.detect(inp)
        if k >= 3:
            times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def main() -> None:
    import torch

    from redsim.training.detector import evaluate_detector

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--view-stride", type=int, default=3)
    ap.add_argument("--fresh-scenes", type=int, default=6)
    ap.add_argument("--out", type=Path, default=Path("runs/det/eval"))
    ap.add_argument("--models", default=",".join(n for n, _ in MODELS))
    ap.add_argument("--section", default="detectors")
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="LABEL=DETECTOR:FOLDER",
        help="another run folder (under --runs) of a registered detector, as its own row",
    )
    args = ap.parse_args()
    wanted = [w for w in args.models.split(",") if w]
    unknown = sorted(set(wanted) - {n for n, _ in MODELS})
    if unknown:
        ap.error(f"unknown --models {unknown}; allowed: {', '.join(n for n, _ in MODELS)}")
    jobs = [(name, name, folder) for name, folder in MODELS if name in wanted]
    for v in args.variant:
        label, sep, rest = v.partition("=")
        det, sep2, folder = rest.partition(":")
        if not (sep and sep2 and label and folder) or det not in {n for n, _ in MODELS}:
            ap.error(
                f"--variant {v!r}: expected LABEL=DETECTOR:FOLDER with DETECTOR one of "
                f"{', '.join(n for n, _ in MODELS)}"
            )
        jobs.append((label, det, folder))
    torch.set_num_threads(1)
    rows: list[dict[str, Any]] = []
    for label, name, folder in jobs:
        run = args.runs / folder
        weights = run / "best.pt"
        if not weights.is_file():
            print(f"skip {name}: no {weights}")
            continue
        log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
        test = evaluate_detector(
            name,
            args.out / label / "test",
            data=args.data,
            weights=weights,
            view_stride=args.view_stride,
            progress=False,
        )
        fresh = evaluate_detector(
            name,
            args.out / label / "fresh",
            scenes=args.fresh_scenes,
            seed=9000,
            weights=weights,
            view_stride=9,
            progress=False,
        )
        ckpt = torch.load(weights, weights_only=True, map_location="cpu")
        rows.append(
            {
                "detector": label,
                "network": name,
                "run": str(run),
                "config": ckpt["train"],
                "best_step": ckpt["step"],
                "val": ckpt["val"],
                "train_seconds": log[-1]["seconds"],
                "test": {k: v for k, v in test.items() if k != "class_iu"},
                "test_class_iu": test.get("class_iu"),
                "fresh": {k: v for k, v in fresh.items() if k != "class_iu"},
                "ms_per_view_1thread": _time_inference(name, weights, args.data),
            }
        )
        print(f"{label}: done", flush=True)
    md = _markdown(rows, args)
    payload = {"rows": rows, "git_commit": git_commit(), "machine": machine(), "args": vars(args)}
    write_section(args.section, md, json.loads(json.dumps(payload, default=str)))
    print(md)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f}"


def _markdown(rows: list[dict[str, Any]], args: argparse.Namespace) -> str:
    m = machine()
    lines = [
        "## Detectors: semantic segmentation and target masks (`benchmarks/detector_table.py`)",
        "",
        f"Commit {git_commit()}, {m['cpu']}, {m['date']}. Test split of `{args.data}` "
        f"(randomised renders, 240 x 320), every {args.view_stride}rd view; intervals are 95 % "
        "bootstrap over views. Trained from scratch on the train split, best validation "
        "checkpoint. Target IoU: each visible object's mask against its true visible pixels; "
        "miss = IoU < 0.5. Fresh: scenes the dataset never held, rendered with randomisation "
        "(seed 9000, every 9th view).",
        "",
        "| detector | pixel acc | mean acc | mean IU | f.w. IU | paper (pixel / mean acc / mean IU / f.w. IU) "
        "| target IoU | misses | fresh: mean IU / target IoU | ms / view (1 core) | train min |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t, f = r["test"], r["fresh"]
        met, ci = t.get("metrics"), t.get("intervals_95", {})
        fusion = r["config"].get("fusion") if r["network"].startswith("deeplab") else None
        paper = " / ".join(f"{x:.2f}" for x in PAPER[fusion]) if fusion else "-"

        def cell(k: str, met: Any = met, ci: Any = ci) -> str:
            if not met:
                return "-"
            lo, hi = ci[k]
            return f"{100 * met[k]:.2f} ({100 * lo:.2f}-{100 * hi:.2f})"

        fresh_iu = _pct(f["metrics"]["mean_iu"]) if f.get("metrics") else "-"
        lo, hi = t["target_iou_95"]
        lines.append(
            f"| {r['detector']} | {cell('pixel_acc')} | {cell('mean_acc')} | {cell('mean_iu')} | "
            f"{cell('fw_iu')} | {paper} | {_pct(t['target_iou'])} ({_pct(lo)}-{_pct(hi)}) | "
            f"{_pct(t['target_miss'])} % | {fresh_iu} / {_pct(f['target_iou'])} | "
            f"{r['ms_per_view_1thread']:.1f} | {r['train_seconds'] / 60:.0f} |"
        )
    per_class = [r for r in rows if r.get("test_class_iu")]
    if per_class:
        from redsim.assets import catalog

        names = {e.class_id: k for k, e in catalog.load_catalog().items()}
        k = len(per_class[0]["test_class_iu"])
        lines += [
            "",
            "Per-class IU on the test split [%]:",
            "",
            "| detector | " + " | ".join(names.get(c, "background") for c in range(k)) + " |",
            "|---|" + "---:|" * k,
        ]
        for r in per_class:
            ius = " | ".join(_pct(x) for x in r["test_class_iu"])
            lines.append(f"| {r['detector']} | {ius} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
