"""Networks (or training methods) compared under one recipe: per seed, paired on the same test episodes.

Usage:
  python benchmarks/viewpoint_networks.py --data data/red --seeds 0 1 2 \\
      --arm pointnet=runs/vpnet/pointnet-dagger-path-set-b2000-m0.05-paper-s{seed} \\
      --arm cnn-depth=runs/vpnet/cnn-dagger-path-set-b2000-m0.05-paper-s{seed} \\
      --arm cnn-rgb=runs/vpnet/cnn-dagger-path-set-b2000-m0.05-rgb-paper-s{seed} \\
      [--grasp-at-cap] [--section viewpoint_networks] [--cache runs/vpnet/eval] \\
      [--curves docs/img/viewpoint_networks.png]

Each ``--arm LABEL=PATH`` names the run folders of one arm (``{seed}`` stands for
the seed; the runs come from ``benchmarks/viewpoint_table.py run``, the same recipe but
for the network or method), or one policy for every seed: a run folder or a checkpoint
file without ``{seed}`` (e.g. the expert that imitation runs copy,
``redsim/policies/weights/pointnet_dagger_a2c.pt``). Every arm's best-validation
checkpoint of every seed plays the same 1,000 seeded test episodes (``--protocol``,
``paper`` by default, with the achievable filter unless ``--all-targets``), argmax (grasping at the step cap with ``--grasp-at-cap``). Reported,
for each arm: the success per seed, its mean over seeds with a 95 % t interval, mean
steps and training wall time; for each arm against the first (the reference): McNemar's
exact test seed with seed (the same seed of the recipe, so the same teacher draws where
the networks act alike; a one-policy reference is the same policy for every seed) and the
mean paired difference over seeds with its 95 % t interval. Per-episode outcomes are
cached in ``--cache``. ``--curves PNG`` draws every checkpoint's validation success
(each run's ``eval.csv``: the training's own validation episodes) per seed and the mean
over seeds, with one-policy arms as lines at their success on those same episodes.
Writes the RESULTS.md section ``--section`` and results/<section>.json (commit,
machine, arguments, per-seed numbers).
"""

from __future__ import annotations

import argparse
import json
import os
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
    ap.add_argument("--protocol", default="paper", choices=("paper", "released"))
    ap.add_argument("--all-targets", action="store_true", help="no achievable filter")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=2020)
    ap.add_argument("--section", default="viewpoint_networks")
    ap.add_argument("--cache", type=Path, default=ROOT / "runs" / "vpnet" / "eval")
    ap.add_argument("--note", default="", help="a sentence for the section (what the arms are)")
    ap.add_argument("--curves", type=Path, default=None, help="PNG of the validation curves")
    args = ap.parse_args()
    arms: list[tuple[str, str]] = []
    for spec in args.arm:
        label, sep, folder = spec.partition("=")
        if not sep or not label or not folder:
            raise SystemExit(
                f"--arm {spec!r}: expected LABEL=FOLDER (with {{seed}} for one run per seed) "
                "or LABEL=CHECKPOINT.pt"
            )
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
                     episode=protocol_rules(args.protocol, achievable_only=not args.all_targets))  # fmt: skip
    tag = args.protocol + ("-all" if args.all_targets else "")
    sims: dict[int, EmbodiedSimulator] = {}
    args.cache.mkdir(parents=True, exist_ok=True)
    sfx = "-gac" if args.grasp_at_cap else ""

    def evaluate(
        best: Path, config: EvalConfig = cfg, at_cap: bool = args.grasp_at_cap
    ) -> EvalResult:
        payload = ckpt.load(best)
        net = ckpt.network_from_payload(payload)
        n = int(payload["observation"]["num_points"])
        if n not in sims:
            sims[n] = EmbodiedSimulator(args.data, ObservationConfig(num_points=n))
        return evaluate_network(net, sims[n], config, grasp_at_cap=at_cap)

    def resolve(folder: str, s: int) -> Path:
        p = Path(folder.format(seed=s))
        return p if p.is_absolute() else ROOT / p

    def checkpoint(d: Path) -> tuple[Path, dict[str, Any]]:
        """The checkpoint an arm's path names, and its run summary ({} for a file)."""
        if d.is_file():
            return d, {}
        if not (d / "summary.json").is_file():
            raise SystemExit(f"{d}: no finished run (summary.json) and not a checkpoint file")
        return d / "best.pt", json.loads((d / "summary.json").read_text())

    res: dict[str, dict[int, EvalResult]] = {}
    runs: dict[str, dict[int, dict[str, Any]]] = {}
    for label, folder in arms:
        res[label], runs[label] = {}, {}
        for s in args.seeds:
            d = resolve(folder, s)
            best, summary = checkpoint(d)
            key = d.name if d.is_dir() else f"{d.parent.name}_{d.name}"  # files: two best.pt differ
            path = args.cache / f"{tag}_{key}{sfx}_{args.episodes}_{args.eval_seed}.npz"
            t0 = time.perf_counter()
            r: EvalResult = cached_eval(path, lambda b=best: evaluate(b), best.stat().st_mtime)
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
        "## Networks or methods under one recipe (`benchmarks/viewpoint_networks.py`)",
        "",
        f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}. "
        f"`{args.data}`, the same {args.episodes} seeded test episodes (seed {args.eval_seed}), "
        f"protocol `{args.protocol}` "
        + ("without the achievable filter" if args.all_targets else "with the achievable filter")
        + "; each seed's best-validation checkpoint, "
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
        one = "{seed}" not in dict(arms)[label]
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
            diffs = f"{dm:+.3f}" if len(d) == 1 else f"{dm:+.3f} +- {dh:.3f}"
            paired = "; ".join(cells)
        per_seed = f"{rates[0]:.3f} (one policy)" if one else " / ".join(f"{r:.3f}" for r in rates)
        single = one or len(rates) == 1  # no interval from one value
        interval = f"**{mean:.3f}**" if single else f"**{mean:.3f}** +- {half:.3f}"
        lines.append(
            f"| `{label}` | {per_seed} | {interval} | {steps:.2f} | {wall} | {paired} | {diffs} |"
        )
        payload["arms"][label] = {
            "success_per_seed": dict(zip(map(str, args.seeds), rates, strict=True)),
            "mean": mean,
            "ci95_halfwidth": half,
            "mean_steps": steps,
            "runs": {str(s): runs[label][s] for s in args.seeds},
            "paired_vs_reference": pvals,
        }
    demo_lines = []
    for label, folder in arms:
        stats = [_demo_stats(resolve(folder, s)) for s in args.seeds if "{seed}" in folder]
        stats = [d for d in stats if d]
        if stats:
            payload["arms"][label]["demonstrations"] = stats
            demo_lines.append(
                f"`{label}` imitated {stats[0]['trajectories']} successful trajectories per seed "
                f"(mean length {np.mean([d['mean_length'] for d in stats]):.2f} steps; the expert "
                f"succeeded in {np.mean([d['expert_success_rate'] for d in stats]):.3f} of its "
                "collection episodes); of the states (scene, view, target) the demonstrations "
                f"visit more than once, {np.mean([d['conflicting'] for d in stats]):.3f} carry "
                "more than one expert action."
            )
    if demo_lines:
        lines += ["", *demo_lines]
    if args.curves is not None:
        # the validation episodes of the curves: those of the first per-seed arm's runs
        seeded = [f for _, f in arms if "{seed}" in f]
        conf = (
            (checkpoint(resolve(seeded[0], args.seeds[0]))[1].get("config") or {}) if seeded else {}
        )
        val = EvalConfig(split="val", episodes=int(conf.get("eval_episodes", 200)),
                         seed=int(conf.get("eval_seed", 2020)), episode=cfg.episode)  # fmt: skip
        fixed: dict[str, float] = {}
        for label, folder in arms:
            if "{seed}" not in folder:
                best, _ = checkpoint(resolve(folder, args.seeds[0]))
                path = (
                    args.cache
                    / f"{tag}-val_{best.parent.name}_{best.name}_{val.episodes}_{val.seed}.npz"
                )
                fixed[label] = cached_eval(
                    path, lambda b=best, v=val: evaluate(b, v, False), best.stat().st_mtime
                ).success_rate
        _plot_curves(arms, args, fixed, resolve, args.curves)
        lines += ["", f"![validation curves]({os.path.relpath(args.curves, HERE)})"]
        payload["curves_val_fixed"] = fixed
    print("\n".join(lines))
    write_section(args.section, "\n".join(lines), payload)


def _demo_stats(run: Path) -> dict[str, Any]:
    """An imitation run's demonstrations: their size, and how often a state that recurs
    carries different expert actions (the paper's explanation of imitation's weakness)."""
    import numpy as np

    from redsim.training.imitation import DEMO_FILE, Demonstrations

    if not (run / DEMO_FILE).is_file():
        return {}
    d = Demonstrations.load(run / DEMO_FILE)
    state = (d.scene * 1_000 + d.target) * 1_000 + d.view
    _, inverse, counts = np.unique(state, return_inverse=True, return_counts=True)
    pairs = np.unique(np.stack([inverse, d.action]), axis=1)
    actions_per_state = np.bincount(pairs[0], minlength=len(counts))
    recurring = counts > 1
    return {
        "trajectories": d.num_trajectories,
        "steps": len(d.action),
        "mean_length": float(len(d.action) / d.num_trajectories),
        "expert_success_rate": float(d.info.get("expert_success_rate", float("nan"))),
        "deterministic": bool(d.info.get("deterministic", False)),
        "recurring_states": int(recurring.sum()),
        "conflicting": float((actions_per_state[recurring] > 1).mean()) if recurring.any() else 0.0,
    }


def _plot_curves(
    arms: list[tuple[str, str]],
    args: argparse.Namespace,
    fixed: dict[str, float],
    resolve: Any,
    out: Path,
) -> None:
    """Every checkpoint's validation success (each run's eval.csv), per seed and mean."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, folder) in enumerate(arms):
        color = colors[i % len(colors)]
        if label in fixed:
            ax.axhline(fixed[label], color=color, linestyle="--", linewidth=1.5,
                       label=f"{label} (one policy)")  # fmt: skip
            continue
        curves = []
        for s in args.seeds:
            with open(resolve(folder, s) / "eval.csv") as f:
                rows = list(csv.DictReader(f))
            x = np.array([float(r["step"]) for r in rows])
            y = np.array([float(r["val_success"]) for r in rows])
            ax.plot(x, y, color=color, alpha=0.3, linewidth=0.8)
            curves.append((x, y))
        n = min(len(x) for x, _ in curves)
        mean = np.mean([y[:n] for _, y in curves], axis=0)
        ax.plot(curves[0][0][:n], mean, color=color, linewidth=2,
                label=f"{label} (mean of {len(curves)} seeds)")  # fmt: skip
    ax.set_xlabel("gradient steps (environment steps for A2C)")
    ax.set_ylabel("validation success (psi > delta at grasp)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Validation success of every checkpoint (thin: one seed)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
