"""Training-step time of the semantic detector: channels-last weights against the
contiguous layout that ``redsim train detector`` used before.

Usage:
  python benchmarks/bench_detector_train.py --data data/red_dr240 [--steps 60] [--threads 1,2]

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
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        train = build_data(
            open_dataset(args.data), "train", args.view_stride, (240, 320), Path(tmp) / "train"
        )
        for threads in (int(t) for t in args.threads.split(",")):
            torch.set_num_threads(threads)
            rows.append({"threads": threads, **_pair(train, args.steps, args.warmup)})
            print(rows[-1], flush=True)
    payload = {
        "rows": rows,
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    md = _markdown(rows, args)
    write_section("detector_train_step", md, payload)
    print(md)


def _pair(train: Any, steps: int, warmup: int) -> dict[str, Any]:
    """Both layouts trained side by side for ``warmup + steps`` steps; their timings."""
    import torch

    from redsim.detection.segnet import DeepLabV3Plus, SegNetConfig
    from redsim.training.detector import _batch, segmentation_loss

    torch.manual_seed(0)
    nets = {"contiguous": DeepLabV3Plus(SegNetConfig(fusion="feature", fine=16))}
    nets["channels_last"] = copy.deepcopy(nets["contiguous"]).to(memory_format=torch.channels_last)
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
            dt = time.perf_counter() - t0
            losses[k].append(float(loss.detach()))
            if step >= warmup:
                ms[k].append(1000.0 * dt)
    a, b = np.asarray(ms["contiguous"]), np.asarray(ms["channels_last"])
    la, lb = np.asarray(losses["contiguous"]), np.asarray(losses["channels_last"])
    return {
        "contiguous_ms_median": float(np.median(a)),
        "channels_last_ms_median": float(np.median(b)),
        "ratio_median": float(np.median(a / b)),
        "ratio_p10_p90": [float(np.percentile(a / b, 10)), float(np.percentile(a / b, 90))],
        "first_loss_rel_diff": float(abs(la[0] - lb[0]) / abs(la[0])),
        "last20_loss": [float(la[-20:].mean()), float(lb[-20:].mean())],
        "timed_steps": steps,
    }


def _markdown(rows: list[dict[str, Any]], args: argparse.Namespace) -> str:
    m = machine()
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    return "\n".join(
        [
            "## Detector training step: channels-last against contiguous (`benchmarks/bench_detector_train.py`)",
            "",
            f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}; "
            f"torch threads {args.threads}; load average {load} (1 / 5 / 15 min) at the end. "
            "`deeplab-feature` with `fine` 16, 8 random 120 x 160 crops of the training views "
            f"of `{args.data}` per step, the two layouts alternating step by step on the same "
            f"batches, {args.steps} timed steps each after {args.warmup} warm-up steps.",
            "",
            "| threads | contiguous, median [ms / step] | channels-last, median [ms / step] | "
            "contiguous / channels-last (median of pairs; p10-p90) | first step's loss, relative "
            "difference | mean loss of the last 20 steps, contiguous / channels-last |",
            "|---:|---:|---:|---:|---:|---:|",
            *(
                f"| {r['threads']} | {r['contiguous_ms_median']:.1f} | "
                f"{r['channels_last_ms_median']:.1f} | {r['ratio_median']:.3f} "
                f"({r['ratio_p10_p90'][0]:.3f}-{r['ratio_p10_p90'][1]:.3f}) | "
                f"{r['first_loss_rel_diff']:.1e} | {r['last20_loss'][0]:.3f} / "
                f"{r['last20_loss'][1]:.3f} |"
                for r in rows
            ),
            "",
            "`redsim train detector` trains channels-last since this benchmark was added; the "
            "weight files it writes are contiguous, as before.",
            "",
        ]
    )


if __name__ == "__main__":
    main()
