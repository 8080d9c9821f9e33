"""End-to-end benchmark throughput and the full ``red_clutter`` table.

Usage: python benchmarks/bench_trials.py [--trials 100] [--workers 2] [--planner gpd]
           [--policies oracle-greedy,initial,random,top-down] [--rate-trials 10]

1. Throughput: for each policy alone, ``--rate-trials`` fresh trials (nothing cached:
   scene sampling, the 180-view visibility pass, views, planning, physics) with live
   rendering at 480 x 640 on ``--workers`` processes; trials per minute of wall time.
   Goal: >= 30 trials/min for the baseline policies on 2 cores.
2. The table: ``--trials`` trials per policy on ``red_clutter`` (scenes shared by the
   policies, a paired comparison), written to results/ and to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="red_clutter")
    parser.add_argument("--policies", default="oracle-greedy,initial,random,top-down")
    parser.add_argument("--planner", default="gpd")
    parser.add_argument("--detector", default="oracle")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--rate-trials", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/red_clutter_table"))
    parser.add_argument("--skip-rate", action="store_true")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    from redsim.benchmark import report
    from redsim.benchmark.runner import BenchConfig, run_benchmark

    policies = tuple(p for p in args.policies.split(",") if p)
    rates: dict[str, float] = {}
    if not args.skip_rate:
        for policy in policies:
            tmp = Path(tempfile.mkdtemp(prefix="redsim-rate-"))
            cfg = BenchConfig(
                args.task, (policy,), (args.detector,), (args.planner,), args.rate_trials
            )
            t0 = time.perf_counter()
            run_benchmark(cfg, tmp, workers=args.workers, progress=False)
            rates[policy] = args.rate_trials * 60.0 / (time.perf_counter() - t0)
            shutil.rmtree(tmp, ignore_errors=True)
            print(f"{policy}: {rates[policy]:.1f} trials/min")
    cfg = BenchConfig(args.task, policies, (args.detector,), (args.planner,), args.trials)
    t0 = time.perf_counter()
    summary = run_benchmark(cfg, args.out, workers=args.workers, progress=True)
    table_s = time.perf_counter() - t0
    info = machine()
    commit = git_commit()
    lines = [
        f"## End-to-end benchmark (`benchmarks/bench_trials.py --trials {args.trials} --planner {args.planner}`)",
        "",
        f"Machine: {info['cpu']}, {args.workers} worker processes on {info['cores']} cores; commit `{commit}`, "
        f"{info['date']}. Live rendering at 480 x 640, detector `{args.detector}`, planner `{args.planner}`.",
        "",
    ]
    if rates:
        lines += [
            f"Throughput, each policy alone, {args.rate_trials} fresh trials (scene sampling and the visibility "
            "pass included):",
            "",
            "| policy | trials/min |",
            "|---|---:|",
            *[f"| {p} | {r:.1f} |" for p, r in rates.items()],
            "",
            "Goal (>= 30 trials/min for the baselines with live rendering on 2 cores): "
            + (
                "**reached**"
                if min(rates.values()) >= 30
                else f"**not reached**, slowest {min(rates.values()):.1f}"
            )
            + ".",
            "",
        ]
    lines += [
        f"The `{args.task}` table, {args.trials} trials per policy (the same scenes, start views and targets "
        f"for every policy), {table_s / 60:.0f} min of wall time in this run (records resumed from "
        f"`{args.out}` are not re-run):",
        "",
        report.markdown_table(summary),
    ]
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            f"bench_{args.task}",
            markdown,
            {
                "machine": info,
                "commit": commit,
                "config": {k: str(v) for k, v in vars(args).items()},
                "trials_per_minute": rates,
                "summary": summary,
            },
        )


if __name__ == "__main__":
    main()
