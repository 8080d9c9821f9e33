"""Viewpoint-policy experiment: 4 learned methods x 5 seeds, learning curves, test table.

Usage:
  python benchmarks/train_viewpoint.py run --data data/red --runs runs/viewpoint \\
      [--seeds 0 1 2 3 4] [--rl-steps N] [--il-steps N] [--parallel 2]
  python benchmarks/train_viewpoint.py report --data data/red --runs runs/viewpoint

``run`` trains PointNet-A2C and CNN-A2C for every seed with `redsim train viewpoint`
(one torch thread each, ``--parallel`` at a time), then PointNet-IL and CNN-IL by
behaviour cloning of 1,000 successful trajectories of that seed's PointNet-A2C
(its best validation checkpoint). Every run resumes where it stopped; completed
runs are skipped, so the command can be repeated after an interruption.

``report`` evaluates every run's best-validation checkpoint and the four
baselines on the same 1,000 seeded test episodes, plots the validation learning
curves (mean over seeds, shaded +- one std) to docs/img/learning_curves.png and
writes the ``train_viewpoint`` section of benchmarks/RESULTS.md with the commands,
the configs and the git commit (results/train_viewpoint.json holds the numbers).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RL_METHODS = ("pointnet-a2c", "cnn-a2c")
IL_METHODS = ("pointnet-il", "cnn-il")
BASELINES = ("initial", "random", "top-down", "oracle-greedy")
LABELS = {
    "pointnet-a2c": "PointNet-A2C",
    "cnn-a2c": "CNN-A2C",
    "pointnet-il": "PointNet-IL",
    "cnn-il": "CNN-IL",
    "initial": "initial (grasp at once)",
    "random": "random",
    "top-down": "top-down (elevation 70)",
    "oracle-greedy": "oracle-greedy (privileged)",
}


def run_dir(runs: Path, method: str, seed: int) -> Path:
    return runs / f"{method}-s{seed}"


def _command(args: argparse.Namespace, method: str, seed: int) -> list[str]:
    steps = args.rl_steps if method in RL_METHODS else args.il_steps
    cmd = [
        sys.executable, "-m", "redsim.cli", "train", "viewpoint", "--policy", method,
        "--data", str(args.data), "--seed", str(seed), "--out", str(run_dir(args.runs, method, seed)),
        "--threads", "1", "--quiet",
    ]  # fmt: skip
    if steps:
        cmd += ["--steps", str(steps)]
    if method in IL_METHODS:
        cmd += ["--expert", str(run_dir(args.runs, "pointnet-a2c", seed) / "best.pt")]
    return cmd + list(args.extra)


def cmd_run(args: argparse.Namespace) -> None:
    """Train every (method, seed), ``parallel`` processes at a time, IL after its expert."""
    args.runs.mkdir(parents=True, exist_ok=True)
    todo = [(m, s) for s in args.seeds for m in (*RL_METHODS, *IL_METHODS) if m in args.methods]
    running: dict[tuple[str, int], subprocess.Popen[bytes]] = {}
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    failed: list[tuple[str, int]] = []

    def done(m: str, s: int) -> bool:
        return (run_dir(args.runs, m, s) / "summary.json").is_file()

    while todo or running:
        for key, proc in list(running.items()):
            if proc.poll() is not None:
                del running[key]
                status = "done" if proc.returncode == 0 else f"FAILED ({proc.returncode})"
                print(f"{time.strftime('%H:%M:%S')} {key[0]} seed {key[1]}: {status}", flush=True)
                if proc.returncode != 0:
                    failed.append(key)
        for key in list(todo):
            if len(running) >= args.parallel:
                break
            m, s = key
            if done(m, s):
                todo.remove(key)
                continue
            if m in IL_METHODS and not done("pointnet-a2c", s):
                if ("pointnet-a2c", s) in failed:
                    todo.remove(key)
                continue  # its expert is not trained yet
            todo.remove(key)
            print(f"{time.strftime('%H:%M:%S')} start {m} seed {s}", flush=True)
            with open(args.runs / f"{m}-s{s}.log", "ab") as log:  # the child keeps its own copy
                running[key] = subprocess.Popen(
                    _command(args, m, s), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env
                )
        time.sleep(2.0)
    if failed:
        sys.exit(f"failed runs: {failed}")


def _eval_rows(path: Path) -> list[dict[str, float]]:
    with open(path) as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def _curves(runs: Path, seeds: list[int], method: str) -> dict[str, Any] | None:
    import numpy as np

    per_seed = []
    for s in seeds:
        p = run_dir(runs, method, s) / "eval.csv"
        if p.is_file() and p.with_name("summary.json").is_file():  # finished runs only
            per_seed.append(_eval_rows(p))
    if not per_seed:
        return None
    n = min(len(r) for r in per_seed)
    steps = np.array([r["step"] for r in per_seed[0][:n]])
    succ = np.array([[r["val_success"] for r in rows[:n]] for rows in per_seed])
    msteps = np.array([[r["val_mean_steps"] for r in rows[:n]] for rows in per_seed])
    wall = np.array([[r["wall_s"] for r in rows[:n]] for rows in per_seed])
    return {
        "steps": steps.tolist(),
        "success_mean": succ.mean(0).tolist(),
        "success_std": succ.std(0).tolist(),
        "mean_steps_mean": msteps.mean(0).tolist(),
        "wall_s_mean": wall.mean(0).tolist(),
        "seeds": len(per_seed),
    }


def _plot(
    curves: dict[str, dict[str, Any]], baselines: dict[str, dict[str, Any]], out: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    colors = {"pointnet": "tab:blue", "cnn": "tab:orange"}
    for ax, methods, xlabel, title in (
        (axes[0], RL_METHODS, "environment steps", "A2C (reinforcement learning)"),
        (axes[1], IL_METHODS, "gradient steps (behaviour cloning)", "imitation of PointNet-A2C"),
    ):
        for m in methods:
            c = curves.get(m)
            if c is None:
                continue
            x = np.array(c["steps"])
            mu, sd = np.array(c["success_mean"]), np.array(c["success_std"])
            color = colors[m.split("-")[0]]
            ax.plot(x, mu, color=color, label=f"{LABELS[m]} ({c['seeds']} seeds)")
            ax.fill_between(x, mu - sd, mu + sd, color=color, alpha=0.25, linewidth=0)
        styles = {"oracle-greedy": ":", "top-down": "--", "random": "-.", "initial": (0, (1, 3))}
        for b in BASELINES:
            if b in baselines:
                ax.axhline(baselines[b]["success_rate"], color="gray", linestyle=styles[b],
                           linewidth=1, label=LABELS[b])  # fmt: skip
        ax.set_xlabel(xlabel)
        ax.set_ylabel("validation success (psi > 0.9 at grasp)")
        ax.set_ylim(0, 1)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(
        "Viewpoint optimisation on generated RED data (173 scenes), mean +- std over seeds"
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def cmd_report(args: argparse.Namespace) -> None:
    sys.path.insert(0, str(HERE))
    import numpy as np
    from _common import git_commit, machine, write_section

    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.observation import ObservationConfig
    from redsim.policies import make_policy
    from redsim.training import checkpoint as ckpt
    from redsim.training.evaluate import EvalConfig, evaluate_network, evaluate_policy

    sims: dict[int, EmbodiedSimulator] = {}

    def sim_for(n: int) -> EmbodiedSimulator:
        if n not in sims:
            sims[n] = EmbodiedSimulator(args.data, ObservationConfig(num_points=n))
        return sims[n]

    methods = [*RL_METHODS, *IL_METHODS]
    test_cfg = EvalConfig(split="test", episodes=args.episodes, seed=args.eval_seed)
    val_cfg = EvalConfig(split="val", episodes=args.episodes, seed=args.eval_seed)
    table: dict[str, Any] = {}
    configs: dict[str, Any] = {}
    for m in methods:
        rows = []
        for s in args.seeds:
            d = run_dir(args.runs, m, s)
            if not (d / "summary.json").is_file():
                continue
            summary = json.loads((d / "summary.json").read_text())
            cache = d / f"test_eval_{args.episodes}_{args.eval_seed}.json"
            if cache.is_file() and cache.stat().st_mtime >= (d / "best.pt").stat().st_mtime:
                r = json.loads(cache.read_text())  # deterministic: same episodes, same weights
            else:
                payload = ckpt.load(d / "best.pt")
                net = ckpt.network_from_payload(payload, source=str(d / "best.pt"))
                sim = sim_for(int(payload["observation"]["num_points"]))
                r = evaluate_network(net, sim, test_cfg).summary()
                cache.write_text(json.dumps(r, indent=1) + "\n")
            rows.append({"seed": s, "test": r, "wall_s": summary["wall_s"], "steps": summary["steps"],
                         "best_val": summary["best_val"], "parameters": summary["parameters"]})  # fmt: skip
            configs[m] = summary["config"]
            print(
                f"{m} seed {s}: test success {r['success_rate']:.3f}, steps {r['mean_steps']:.2f}"
            )
        if rows:
            succ = np.array([r["test"]["success_rate"] for r in rows])
            st = np.array([r["test"]["mean_steps"] for r in rows])
            table[m] = {
                "seeds": len(rows),
                "success_mean": float(succ.mean()),
                "success_std": float(succ.std()),
                "mean_steps_mean": float(st.mean()),
                "mean_steps_std": float(st.std()),
                "wall_s_mean": float(np.mean([r["wall_s"] for r in rows])),
                "per_seed": rows,
            }
    sim = sim_for(256)
    base_test, base_val = {}, {}
    for b in BASELINES:
        base_test[b] = evaluate_policy(
            lambda i, b=b: make_policy(b, seed=i), sim, test_cfg
        ).summary()
        base_val[b] = evaluate_policy(lambda i, b=b: make_policy(b, seed=i), sim, val_cfg).summary()
    curves = {m: c for m in methods if (c := _curves(args.runs, args.seeds, m)) is not None}
    png = ROOT / "docs" / "img" / "learning_curves.png"
    _plot(curves, base_val, png)

    lines = [
        "## Viewpoint policies: learning curves and test table",
        "",
        f"Commit `{git_commit()}`, {machine()['cpu']}, {machine()['cores']} cores (shared), "
        f"{machine()['date']}. Data: `{args.data}` (generated RED format, "
        f"{len(sim.scene_ids)} scenes; train/val/test 70/15/15 %). Success = grasp at psi > 0.9; "
        "targets drawn among objects that some viewpoint shows with psi > 0.9 "
        "(`achievable_only`). Test: the same "
        f"{args.episodes} seeded episodes (seed {args.eval_seed}) for every row; learned rows are "
        "each run's best-validation checkpoint, mean +- std over seeds.",
        "",
        "| policy | seeds | test success | mean steps | train wall time / run |",
        "|---|---|---|---|---|",
    ]
    for m in methods:
        if m in table:
            t = table[m]
            lines.append(
                f"| {LABELS[m]} | {t['seeds']} | {t['success_mean']:.3f} +- {t['success_std']:.3f} "
                f"| {t['mean_steps_mean']:.2f} +- {t['mean_steps_std']:.2f} | {t['wall_s_mean'] / 60:.1f} min |"
            )
    for b in BASELINES:
        r = base_test[b]
        lines.append(
            f"| {LABELS[b]} | - | {r['success_rate']:.3f} (95 % CI +- {r['success_ci95']:.3f}) "
            f"| {r['mean_steps']:.2f} | - |"
        )
    lines += [
        "",
        "![learning curves](../docs/img/learning_curves.png)",
        "",
        "Commands:",
        "",
        "```bash",
        f"python benchmarks/train_viewpoint.py run --data {args.data} --runs {args.runs} "
        f"--seeds {' '.join(map(str, args.seeds))}"
        + (f" --rl-steps {args.rl_steps}" if args.rl_steps else "")
        + (f" --il-steps {args.il_steps}" if args.il_steps else "")
        + f" --parallel {args.parallel}",
        f"python benchmarks/train_viewpoint.py report --data {args.data} --runs {args.runs}",
        "```",
    ]
    payload_json = {
        "commit": git_commit(),
        "machine": machine(),
        "data": str(args.data),
        "test_episodes": args.episodes,
        "eval_seed": args.eval_seed,
        "table": table,
        "baselines_test": base_test,
        "baselines_val": base_val,
        "curves": curves,
        "configs": configs,
    }
    write_section("train_viewpoint", "\n".join(lines), payload_json)
    print("\n".join(lines))
    print(f"wrote {png} and the train_viewpoint section of {HERE / 'RESULTS.md'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "report"):
        p = sub.add_parser(name)
        p.add_argument("--data", type=Path, required=True)
        p.add_argument("--runs", type=Path, default=ROOT / "runs" / "viewpoint")
        p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
        p.add_argument(
            "--rl-steps", type=int, default=None, help="A2C env steps (default: the CLI's)"
        )
        p.add_argument("--il-steps", type=int, default=None, help="IL gradient steps")
        p.add_argument("--parallel", type=int, default=2)
        p.add_argument("--methods", nargs="+", default=[*RL_METHODS, *IL_METHODS])
        p.add_argument("--episodes", type=int, default=1000, help="test episodes (report)")
        p.add_argument("--eval-seed", type=int, default=2020)
        p.add_argument("--extra", nargs=argparse.REMAINDER, default=[], help="more CLI options")
    args = parser.parse_args()
    cmd_run(args) if args.command == "run" else cmd_report(args)


if __name__ == "__main__":
    main()
