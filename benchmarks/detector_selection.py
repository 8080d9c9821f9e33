"""Choose among trained semantic detectors on a selection set fixed in advance.

Usage:
  python benchmarks/detector_selection.py --shipped x2-s0 \\
      --candidate x2-s0=runs/det4/x2-s0/best.pt --candidate x3-rcs=runs/det4/x3-rcs/best.pt \\
      [--set data/red_dr240:val:3 --set data/red_dr240_v3:val:6] [--cache runs/selection]

Each run of ``redsim train detector`` picks its own ``best.pt`` on its validation views
(every 9th view of the validation scenes). Between runs, the winner of those 520 views
is a noisy choice: the maximum of one run's 56 validations against another's. This
script scores every candidate's ``best.pt`` on one larger set of views, the same for
all, and names the one with the highest mean IU (the summed confusion matrix over all
the set's views, :func:`~redsim.training.detector.segmentation_metrics`). That is the
rule by which shipped weights are replaced (docs/detection.md, *Choosing between runs*).

The default set: every 3rd view of the 26 validation scenes of ``data/red_dr240`` and
every 6th view of the 52 validation-only scenes of ``data/red_dr240_v3`` (``redsim
dataset generate --out data/red_dr240_v3 --scenes 52 --seed 3 --resolution 240x320
--randomize --split 0,1,0``), 3,120 views of 78 scenes. No training run sees them, and
none of them is a test view.

Reported per candidate: pixel acc, mean IU with a 95 % bootstrap interval over scenes
(views of one scene are alike, so the scene is the unit that is resampled), per-class
IU, and the paired difference from ``--shipped``: the same resampled scenes for both,
its 95 % interval, and the share of resamples where the candidate is not ahead.
Views are decoded once into ``--cache``; each candidate's per-view confusion matrices
are kept there too (``<name>-<key>.npz``, the key hashing the set, its scenes and its
labels; checked against the weights' checksum), so a rerun
with one more candidate scores only that one. Writes the ``detector_selection`` section
of RESULTS.md and results/detector_selection.json; with ``--report`` (e.g. the test
split: the same paired table for views that choose nothing) ``detector_selection_report``.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import git_commit, machine, write_section  # noqa: E402

DEFAULT_SETS = ("data/red_dr240:val:3", "data/red_dr240_v3:val:6")


def _parse_set(text: str) -> tuple[Path, str, int]:
    parts = text.rsplit(":", 2)
    if len(parts) != 3 or not parts[2].isdigit() or int(parts[2]) < 1:
        raise SystemExit(f"--set {text!r}: expected DIR:SPLIT:STRIDE, e.g. data/red_dr240:val:3")
    return Path(parts[0]), parts[1], int(parts[2])


def _parse_candidate(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise SystemExit(f"--candidate {text!r}: expected NAME=WEIGHTS, e.g. x2-s0=runs/x/best.pt")
    if not Path(path).is_file():
        raise SystemExit(f"--candidate {name}: no weights file {path}")
    return name, Path(path)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _describe(path: Path) -> str:
    """A candidate's recipe, from its weights file and, beside it, its run's metrics.json:
    the training settings that differ from the defaults, and the number of datasets."""
    import json

    import torch

    from redsim.training.detector import DetectorTrainConfig

    payload = torch.load(path, map_location="cpu", weights_only=True)
    # through from_dict: weights trained before a setting existed read its default
    train = DetectorTrainConfig.from_dict(payload.get("train", {})).to_dict()
    default = DetectorTrainConfig().to_dict()
    keys = ("steps", "lr", "fine", "rare_crops", "ema", "loss")
    parts = [f"seed {train['seed']}"]
    parts += [f"{k.replace('_', '-')} {train[k]}" for k in keys if train[k] != default[k]]
    run = path.parent / "metrics.json"
    if run.is_file():
        data = json.loads(run.read_text()).get("data")
        if isinstance(data, str):
            data = [data]
        if isinstance(data, list):
            parts.append(f"{len(data)} dataset{'s' if len(data) != 1 else ''}")
    return ", ".join(parts)


def main() -> None:
    import torch

    from redsim.dataset.readers import open_dataset
    from redsim.detection.checkpoint import load_weights
    from redsim.errors import RedsimError
    from redsim.training.detector import (
        build_data,
        class_ious,
        confusion_per_image,
        paired_bootstrap,
        segmentation_metrics,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidate", action="append", required=True, help="NAME=WEIGHTS")
    ap.add_argument("--shipped", required=True, help="the candidate that ships now")
    ap.add_argument("--set", action="append", help=f"DIR:SPLIT:STRIDE (default {DEFAULT_SETS})")
    ap.add_argument("--cache", type=Path, default=Path("runs/selection"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--resamples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    ap.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md")
    ap.add_argument(
        "--report",
        action="store_true",
        help="score a set that does not choose (e.g. --set data/red_dr240:test:3): the same "
        "paired table, written to the detector_selection_report section, naming no winner",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.report and not args.set:
        raise SystemExit(
            "--report needs --set (the views to report on, e.g. data/red_dr240:test:3)"
        )
    sets = [_parse_set(s) for s in (args.set or DEFAULT_SETS)]
    if not args.report and any(split == "test" for _, split, _ in sets):
        raise SystemExit("test views choose nothing: score them with --report")
    pairs = [_parse_candidate(c) for c in args.candidate]
    candidates = dict(pairs)
    if len(candidates) != len(pairs):
        names = [n for n, _ in pairs]
        twice = sorted({n for n in names if names.count(n) > 1})
        raise SystemExit(f"--candidate names must differ; given more than once: {', '.join(twice)}")
    if args.shipped not in candidates:
        raise SystemExit(f"--shipped {args.shipped!r} is not a candidate: {', '.join(candidates)}")

    # the views, decoded once, and the scene of each view (the bootstrap's unit)
    parts, scene_of, n_scenes, sources = [], [], 0, []
    for root, split, stride in sets:
        folder = args.cache / f"{root.name}-{split}-{stride}"
        try:
            reader = open_dataset(root)
            data = build_data(reader, split, stride, (240, 320), folder, True)
        except RedsimError as exc:
            raise SystemExit(f"--set {root}:{split}:{stride}: {exc}") from exc
        # the decoded views' record (their datasets and scenes) and a checksum of their
        # labels key the cache: a dataset regenerated in the same folder is scored anew
        sources.append((folder / "done.json").read_text() + _sha(folder / "label.npy"))
        per_scene = len(range(0, 180, stride))
        scenes = len(reader.split(split))
        if scenes * per_scene != len(data):
            raise SystemExit(f"{root}: {len(data)} views decoded, not {per_scene} per scene")
        parts.append(data)
        scene_of.append(n_scenes + np.arange(len(data)) // per_scene)
        n_scenes += scenes
    scene = np.concatenate(scene_of)
    views = len(scene)
    print(f"selection set: {views} views of {n_scenes} scenes")

    per_view: dict[str, np.ndarray] = {}
    shas = {name: _sha(path) for name, path in candidates.items()}
    key = hashlib.sha256((repr(sets) + "".join(sources)).encode()).hexdigest()[:8]
    for name, path in candidates.items():
        sha = shas[name]
        file = args.cache / f"{name}-{key}.npz"
        if file.is_file():
            z = np.load(file)
            if str(z["sha"]) == sha and z["confusion"].shape[0] == views:
                per_view[name] = z["confusion"]
                continue
        net, _ = load_weights(path)
        conf = np.concatenate([confusion_per_image(net, d, progress=True) for d in parts])
        tmp = file.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, confusion=conf, sha=np.array(sha))
        tmp.replace(file)
        per_view[name] = conf

    stats = paired_bootstrap(
        per_view, scene, args.shipped, resamples=args.resamples, seed=args.seed
    )
    from redsim.assets import catalog

    class_names = {e.class_id: k for k, e in catalog.load_catalog().items()}
    class_names[0] = "background"
    rows: list[dict[str, Any]] = []
    for name, path in candidates.items():
        total = per_view[name].sum(axis=0)
        m = segmentation_metrics(total)
        iu = class_ious(total)
        st = stats[name]
        rows.append(
            {
                "name": name,
                "weights": str(path),
                "recipe": _describe(path),
                "sha256_16": shas[name],
                **m,
                "mean_iu_95": st["value_95"],
                "diff_from_shipped": st["diff"],
                "diff_95": st["diff_95"],
                "not_ahead": st["not_ahead"],
                "class_iu": {class_names[c]: float(iu[c]) for c in range(len(iu))},
            }
        )
    # the highest mean IU first; on a tie the shipped weights stay
    rows.sort(key=lambda r: (-r["mean_iu"], r["name"] != args.shipped))
    winner = rows[0]["name"]
    rule = (
        "Reported only: these views choose nothing."
        if args.report
        else f"Rule: the highest mean IU ships. Shipped before: `{args.shipped}`. "
        f"Winner: **`{winner}`**."
    )
    title = "on the test split, reported only" if args.report else "between runs"
    lines = [
        f"## Choosing the detector {title} (`benchmarks/detector_selection.py`)",
        "",
        f"Commit `{git_commit()}`, {machine()['cpu']}, {machine()['date']}; "
        f"{args.threads} torch threads.",
        "",
        f"{'Report' if args.report else 'Selection'} set: "
        f"{' + '.join(f'`{r}` {s} every {k}' for r, s, k in sets)}; "
        f"{views} views of {n_scenes} scenes. 95 % intervals: {args.resamples} bootstrap "
        f"resamples of scenes, paired (the same scenes for every candidate). {rule}",
        "",
        "| candidate | recipe | pixel acc | mean IU (95 %) | vs shipped (95 %) | resamples not ahead | "
        "knife | spoon | notebook | laundry_liquid |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lo, hi = r["mean_iu_95"]
        dlo, dhi = r["diff_95"]
        ci = r["class_iu"]
        vs = (
            "-"
            if r["name"] == args.shipped
            else f"{100 * r['diff_from_shipped']:+.2f} ({100 * dlo:+.2f} to {100 * dhi:+.2f})"
        )
        ahead = "-" if r["name"] == args.shipped else f"{r['not_ahead']:.3f}"
        lines.append(
            f"| `{r['name']}` | {r['recipe']} | {100 * r['pixel_acc']:.2f} | {100 * r['mean_iu']:.2f} "
            f"({100 * lo:.2f}-{100 * hi:.2f}) | {vs} | "
            f"{ahead} | "
            f"{100 * ci['knife']:.1f} | {100 * ci['spoon']:.1f} | {100 * ci['notebook']:.1f} | "
            f"{100 * ci['laundry_liquid']:.1f} |"
        )
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        payload = {
            "sets": [{"data": str(r), "split": s, "stride": k} for r, s, k in sets],
            "views": views,
            "scenes": n_scenes,
            "resamples": args.resamples,
            "seed": args.seed,
            "shipped": args.shipped,
            "winner": None if args.report else winner,
            "rows": rows,
            "git_commit": git_commit(),
            "machine": machine(),
        }
        section = "detector_selection_report" if args.report else "detector_selection"
        write_section(section, text, payload)


if __name__ == "__main__":
    main()
