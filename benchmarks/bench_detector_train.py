"""Training-step time of the semantic detector: channels-last weights against the
contiguous layout that ``redsim train detector`` used before (``--compare layout``), or
a step with the weight average of ``--ema`` against one without (``--compare ema``).

Usage:
  python benchmarks/bench_detector_train.py --data data/red_dr240 [--steps 60] [--threads 1,2]
  python benchmarks/bench_detector_train.py --data data/red_dr240 --compare ema --threads 2

Two copies of the shipped recipe's network (``deeplab-feature``, ``fine`` 16, the same
initial weights) train side by side in one process, alternating step by step on the same
batches (8 random 120 x 160 crops of the training views, the loss and optimiser of
``redsim train detector``), so that a shared, drifting machine slows both alike. One is
contiguous (the layout before), the other channels-last (what the training uses now).
Each step is timed from the batch on the network's input to the end of the optimiser's
update; the batch itself is cut once for both. The two copies compute the same functions
with the sums in another order, and the ASPP's dropout draws its random mask in memory
order, so the two layouts drop other units: their runs are statistically alike, not
bitwise equal. Recorded: the relative difference of the first step's losses (same
weights, same batch, same seed) and the mean loss of the last 20 steps of each. Writes
the ``detector_train_step`` section of RESULTS.md and results/detector_train_step.json.

``--compare ema``: both copies are channels-last; one also folds its weights into a
:class:`~redsim.training.detector.WeightAverage` (decay 0.999) after each step, inside
its timed span. The two train the same weights, so their losses agree. Writes the
``detector_train_step_ema`` section.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import git_commit, machine, write_section  # noqa: E402


def main() -> None:
    import torch

    from redsim.dataset.readers import open_dataset
    from redsim.training.detector import build_data

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a RED-format dataset")
    ap.add_argument("--steps", type=int, default=60, help="timed steps per layout")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--threads", default="1,2", help="torch thread counts, comma-separated")
    ap.add_argument("--view-stride", type=int, default=15, help="decode every k-th view")
    ap.add_argument(
        "--compare",
        choices=("layout", "ema"),
        default="layout",
        help="layout: contiguous against channels-last; ema: channels-last without and "
        "with the weight average",
    )
    args = ap.parse_args()
    names = VARIANTS[args.compare]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        train = build_data(
            open_dataset(args.data), "train", args.view_stride, (240, 320), Path(tmp) / "train"
        )
        for threads in (int(t) for t in args.threads.split(",")):
            torch.set_num_threads(threads)
            rows.append({"threads": threads, **_pair(train, args.steps, args.warmup, names)})
            print(rows[-1], flush=True)
    payload = {
        "rows": rows,
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    md = _markdown(rows, args, names)
    write_section("detector_train_step" + ("" if args.compare == "layout" else "_ema"), md, payload)
    print(md)


VARIANTS = {"layout": ("contiguous", "channels_last"), "ema": ("channels_last", "ema")}
"""(baseline, variant) of each comparison."""
LABELS = {"contiguous": "contiguous", "channels_last": "channels-last", "ema": "with the average"}


def _pair(train: Any, steps: int, warmup: int, names: tuple[str, str]) -> dict[str, Any]:
    """Both variants trained side by side for ``warmup + steps`` steps; their timings."""
    import torch

    from redsim.detection.segnet import DeepLabV3Plus, SegNetConfig
    from redsim.training.detector import WeightAverage, _batch, segmentation_loss

    torch.manual_seed(0)
    first = DeepLabV3Plus(SegNetConfig(fusion="feature", fine=16))
    nets = {}
    for k in names:
        nets[k] = copy.deepcopy(first)
        if k != "contiguous":
            nets[k] = nets[k].to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    average = WeightAverage(nets["ema"], 0.999) if "ema" in nets else None
    opts = {
        k: torch.optim.AdamW(n.parameters(), lr=5e-3, weight_decay=1e-4) for k, n in nets.items()
    }
    ms: dict[str, list[float]] = {k: [] for k in nets}
    losses: dict[str, list[float]] = {k: [] for k in nets}
    rng = np.random.default_rng(0)
    for step in range(warmup + steps):
        x, d, y, _ = _batch(train, rng, 8, (120, 160))
        order = list(nets) if step % 2 == 0 else list(reversed(nets))
        for k in order:
            net, opt = nets[k], opts[k]
            net.train()
            torch.manual_seed(step)  # the same random stream for both
            t0 = time.perf_counter()
            loss = segmentation_loss(net(x, d), y, "ce")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if k == "ema" and average is not None:
                average.update(net, step)
            dt = time.perf_counter() - t0
            losses[k].append(float(loss.detach()))
            if step >= warmup:
                ms[k].append(1000.0 * dt)
    base, variant = names
    a, b = np.asarray(ms[base]), np.asarray(ms[variant])
    la, lb = np.asarray(losses[base]), np.asarray(losses[variant])
    return {
        "baseline": base,
        "variant": variant,
        "baseline_ms_median": float(np.median(a)),
        "variant_ms_median": float(np.median(b)),
        "ratio_median": float(np.median(a / b)),
        "ratio_p10_p90": [float(np.percentile(a / b, 10)), float(np.percentile(a / b, 90))],
        "first_loss_rel_diff": float(abs(la[0] - lb[0]) / abs(la[0])),
        "last20_loss": [float(la[-20:].mean()), float(lb[-20:].mean())],
        "timed_steps": steps,
    }


def _markdown(rows: list[dict[str, Any]], args: argparse.Namespace, names: tuple[str, str]) -> str:
    m = machine()
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    a, b = (LABELS[n] for n in names)
    if args.compare == "layout":
        title = "channels-last against contiguous"
        what = "the two layouts"
        tail = (
            "`redsim train detector` trains channels-last since this benchmark was added; the "
            "weight files it writes are contiguous, as before."
        )
    else:
        title = "the weight average (`--ema`) against none"
        what = "two channels-last copies, one also updating a weight average (decay 0.999),"
        tail = (
            "The update folds 366,058 weights and the batch-norm statistics into the average; "
            "`redsim train detector --ema` does this after every step."
        )
    return "\n".join(
        [
            f"## Detector training step: {title} (`benchmarks/bench_detector_train.py"
            f"{'' if args.compare == 'layout' else ' --compare ema'}`)",
            "",
            f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}; "
            f"torch threads {args.threads}; load average {load} (1 / 5 / 15 min) at the end. "
            "`deeplab-feature` with `fine` 16, 8 random 120 x 160 crops of the training views "
            f"of `{args.data}` per step, {what} alternating step by step on the same "
            f"batches, {args.steps} timed steps each after {args.warmup} warm-up steps.",
            "",
            f"| threads | {a}, median [ms / step] | {b}, median [ms / step] | "
            f"{a} / {b} (median of pairs; p10-p90) | first step's loss, relative "
            f"difference | mean loss of the last 20 steps, {a} / {b} |",
            "|---:|---:|---:|---:|---:|---:|",
            *(
                f"| {r['threads']} | {r['baseline_ms_median']:.1f} | "
                f"{r['variant_ms_median']:.1f} | {r['ratio_median']:.3f} "
                f"({r['ratio_p10_p90'][0]:.3f}-{r['ratio_p10_p90'][1]:.3f}) | "
                f"{r['first_loss_rel_diff']:.1e} | {r['last20_loss'][0]:.3f} / "
                f"{r['last20_loss'][1]:.3f} |"
                for r in rows
            ),
            "",
            tail,
            "",
        ]
    )


if __name__ == "__main__":
    main()
