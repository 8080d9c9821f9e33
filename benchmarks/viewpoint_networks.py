"""Networks compared under one training recipe: per seed, paired on the same test episodes.

Usage:
  python benchmarks/viewpoint_networks.py --data data/red --seeds 0 1 2 \\
      --arm pointnet=runs/vpnet/pointnet-dagger-path-set-b2000-m0.05-paper-s{seed} \\
      --arm cnn-depth=runs/vpnet/cnn-dagger-path-set-b2000-m0.05-paper-s{seed} \\
      --arm cnn-rgb=runs/vpnet/cnn-dagger-path-set-b2000-m0.05-rgb-paper-s{seed} \\
      [--grasp-at-cap] [--section viewpoint_networks] [--cache runs/vpnet/eval]

Each ``--arm LABEL=FOLDER`` names the run folders of one network (``{seed}`` stands for
the seed; the runs come from ``benchmarks/viewpoint_table.py run``, the same recipe but
for the network). Every arm's best-validation checkpoint of every seed plays the same
1,000 seeded test episodes (protocol ``paper``, achievable filter), argmax (grasping at
the step cap with ``--grasp-at-cap``). Reported, for each arm: the success per seed,
its mean over seeds with a 95 % t interval, mean steps and training wall time; for each
arm against the first (the reference): McNemar's exact test seed with seed (the same
seed of the recipe, so the same teacher draws where the networks act alike) and the
mean paired difference over seeds with its 95 % t interval. Per-episode outcomes are
cached in ``--cache``. Writes the RESULTS.md section ``--section`` and
results/<section>.json (commit, machine, arguments, per-seed numbers).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _t_interval(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of the 95 % t interval (NaN width for one value)."""
    import numpy as np
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    if len(x) < 2:
        return float(x.mean()), float("nan")
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return float(x.mean()), float(half)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--arm", action="append", default=[], help="LABEL=FOLDER with {seed}")
    ap.add_argument("--grasp-at-cap", action="store_true")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=2020)
    ap.add_argument("--section", default="viewpoint_networks")
    ap.add_argument("--cache", type=Path, default=ROOT / "runs" / "vpnet" / "eval")
    ap.add_argument("--note", default="", help="a sentence for the section (what the arms are)")
    args = ap.parse_args()
    arms: list[tuple[str, str]] = []
    for spec in args.arm:
        label, sep, folder = spec.partition("=")
        if not sep or not label or "{seed}" not in folder:
            raise SystemExit(f"--arm {spec!r}: expected LABEL=FOLDER with {{seed}} in FOLDER")
        arms.append((label, folder))
    if len(arms) < 2:
        raise SystemExit("give at least two --arm (the first is the reference)")

    sys.path.insert(0, str(HERE))
    import numpy as np
    import torch
    from _common import cached_eval, git_commit, machine, write_section

    from redsim.benchmark.report import mcnemar_exact
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.episode.rules import protocol_rules
    from redsim.observation import ObservationConfig
    from redsim.training import checkpoint as ckpt
    from redsim.training.evaluate import EvalConfig, EvalResult, evaluate_network

    torch.set_num_threads(1)
    cfg = EvalConfig(split="test", episodes=args.episodes, seed=args.eval_seed,
                     episode=protocol_rules("paper", achievable_only=True))  # fmt: skip
    sims: dict[int, EmbodiedSimulator] = {}
    args.cache.mkdir(parents=True, exist_ok=True)
    sfx = "-gac" if args.grasp_at_cap else ""

    def evaluate(best: Path) -> EvalResult:
        payload = ckpt.load(best)
        net = ckpt.network_from_payload(payload)
        n = int(payload["observation"]["num_points"])
        if n not in sims:
            sims[n] = EmbodiedSimulator(args.data, ObservationConfig(num_points=n))
        return evaluate_network(net, sims[n], cfg, grasp_at_cap=args.grasp_at_cap)

    res: dict[str, dict[int, EvalResult]] = {}
    runs: dict[str, dict[int, dict[str, Any]]] = {}
    for label, folder in arms:
        res[label], runs[label] = {}, {}
        for s in args.seeds:
            d = (
                ROOT / folder.format(seed=s)
                if not Path(folder).is_absolute()
                else Path(folder.format(seed=s))
            )
            if not (d / "summary.json").is_file():
                raise SystemExit(f"{d}: no finished run (summary.json); train it first")
            best = d / "best.pt"
            path = args.cache / f"paper_{d.name}{sfx}_{args.episodes}_{args.eval_seed}.npz"
            t0 = time.perf_counter()
            r: EvalResult = cached_eval(path, lambda b=best: evaluate(b), best.stat().st_mtime)
            summary = json.loads((d / "summary.json").read_text())
            runs[label][s] = {"dir": str(d.relative_to(ROOT) if d.is_relative_to(ROOT) else d),
                              "wall_s": summary.get("wall_s"),
                              "best_step": (summary.get("best_val") or {}).get("step"),
                              "best_val": (summary.get("best_val") or {}).get("val_success"),
                              "parameters": summary.get("parameters")}  # fmt: skip
            res[label][s] = r
            print(f"{label} s{s}: {r.success_rate:.3f} in {r.steps.mean():.2f} steps "
                  f"({time.perf_counter() - t0:.1f} s)", flush=True)  # fmt: skip

    ref = arms[0][0]
    m = machine()
    lines = [
        "## Networks under one recipe (`benchmarks/viewpoint_networks.py`)",
        "",
        f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}. "
        f"`{args.data}`, the same {args.episodes} seeded test episodes (seed {args.eval_seed}), "
        "protocol `paper` with the achievable filter; each seed's best-validation checkpoint, "
        f"argmax{', grasping at the step cap' if args.grasp_at_cap else ''}. "
        + (args.note + " " if args.note else "")
        + f"Paired rows: McNemar's exact p against `{ref}` of the same seed "
        "(episodes only this arm / only the reference solves).",
        "",
        "| arm | test success per seed | mean (95 % t) | mean steps | training wall time | "
        f"vs `{ref}`, per seed | paired difference (95 % t) |",
        "|---|---|---:|---:|---:|---|---:|",
    ]
    payload: dict[str, Any] = {"commit": git_commit(), "machine": m, "args": vars(args)}
    payload["args"] = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    payload["arms"] = {}
    for label, _ in arms:
        rates = [res[label][s].success_rate for s in args.seeds]
        mean, half = _t_interval(rates)
        steps = float(np.mean([res[label][s].steps.mean() for s in args.seeds]))
        walls = [runs[label][s]["wall_s"] for s in args.seeds]
        wall = f"{np.mean(walls) / 60:.1f} min" if all(w is not None for w in walls) else "-"
        paired, diffs, pvals = "-", "-", []
        if label != ref:
            cells, d = [], []
            for s in args.seeds:
                a, b = res[label][s].success, res[ref][s].success
                a_only, b_only = int((a & ~b).sum()), int((b & ~a).sum())
                p = mcnemar_exact(a_only, b_only)
                pvals.append({"seed": s, "p": p, "only_this": a_only, "only_reference": b_only})
                cells.append(f"s{s}: {p:.2g} ({a_only} / {b_only})")
                d.append(float(a.mean() - b.mean()))
            dm, dh = _t_interval(d)
            paired, diffs = "; ".join(cells), f"{dm:+.3f} +- {dh:.3f}"
        lines.append(
            f"| `{label}` | {' / '.join(f'{r:.3f}' for r in rates)} | **{mean:.3f}** +- "
            f"{half:.3f} | {steps:.2f} | {wall} | {paired} | {diffs} |"
        )
        payload["arms"][label] = {
            "success_per_seed": dict(zip(map(str, args.seeds), rates, strict=True)),
            "mean": mean,
            "ci95_halfwidth": half,
            "mean_steps": steps,
            "runs": {str(s): runs[label][s] for s in args.seeds},
            "paired_vs_reference": pvals,
        }
    print("\n".join(lines))
    write_section(args.section, "\n".join(lines), payload)


if __name__ == "__main__":
    main()
