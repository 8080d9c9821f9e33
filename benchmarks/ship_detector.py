"""Ship trained detectors: copy each run's best.pt into redsim/detection/weights and
write the model card from benchmarks/results/detectors.json (run detector_table.py first).

Usage: python benchmarks/ship_detector.py --runs runs/det

The ``learned`` detector stands for the DeepLabV3+ model with the best validation mean
IU; the script prints which one that is (``LEARNED`` in redsim/detection/learned.py
must name it).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
WEIGHTS = ROOT / "redsim" / "detection" / "weights"
RUN_FOLDERS = {
    "deeplab-none": "dl-none",
    "deeplab-pixel": "dl-pixel",
    "deeplab-feature": "dl-feature",
    "pointnet-seg": "pointnet-seg",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, required=True)
    args = ap.parse_args()
    table = json.loads((HERE / "results" / "detectors.json").read_text())
    rows = {r["detector"]: r for r in table["rows"]}
    WEIGHTS.mkdir(parents=True, exist_ok=True)
    shipped = []
    from redsim.detection.learned import SHIPPED

    for name, folder in RUN_FOLDERS.items():
        file = SHIPPED[name]
        src = args.runs / folder / "best.pt"
        if not src.is_file() or name not in rows:
            print(f"skip {name}: no {src} or no table row")
            continue
        shutil.copyfile(src, WEIGHTS / file)
        shipped.append(name)
    deeplabs = [n for n in shipped if n.startswith("deeplab")]
    best = max(deeplabs, key=lambda n: rows[n]["val"]["mean_iu"]) if deeplabs else None
    lines = [
        "# Model card: redsim's detectors",
        "",
        "Trained from scratch by `redsim train detector` (no pretrained weights) on the train "
        "split of a RED-format dataset generated with domain randomisation "
        "(`redsim dataset generate --scenes 173 --seed 0 --resolution 240x320 --randomize`: "
        "121 / 26 / 26 scenes). Chosen on the validation split (every 9th view), scored "
        "on the test split (see benchmarks/RESULTS.md, `detectors`). Input: 240 x 320 RGB "
        "(and depth); other sizes are resized. Classes: background + the 17 RED objects.",
        "",
        f"Table commit {table['git_commit']}, {table['machine']['cpu']}.",
        "",
        "| file | detector | steps (best) | val mean IU / target IoU | test pixel acc | test mean IU | test target IoU | ms / view, 1 core | train min |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in shipped:
        r = rows[name]
        t = r["test"]
        m = t.get("metrics") or {}
        val = r["val"].get("mean_iu", r["val"].get("target_iou"))
        pixel = f"{100 * m['pixel_acc']:.2f}" if m else "-"
        miou = f"{100 * m['mean_iu']:.2f}" if m else "-"
        lines.append(
            f"| `{SHIPPED[name]}` | `{name}` | {r['config']['steps']} ({r['best_step']}) | "
            f"{100 * val:.2f} | {pixel} | {miou} | {100 * t['target_iou']:.2f} | "
            f"{r['ms_per_view_1thread']:.1f} | {r['train_seconds'] / 60:.0f} |"
        )
    lines += [
        "",
        f"`learned` = `{best}` (the best validation mean IU of the DeepLabV3+ models).",
        "",
        "Limits: trained on simulated, randomised renders of the 17 RED objects only; a "
        "custom object is unknown to these weights (the detector says so). Train your own "
        "with `redsim train detector` on a dataset of your objects.",
    ]
    (WEIGHTS / "MODEL_CARD.md").write_text("\n".join(lines) + "\n")
    print(f"shipped {shipped}; learned should be {best}")


if __name__ == "__main__":
    main()
