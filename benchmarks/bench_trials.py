"""End-to-end benchmark throughput (cold and warm scene cache) and the full ``red_clutter`` table.

Usage: python benchmarks/bench_trials.py [--rate-trials 20] [--workers 2] [--planner gpd]
           [--policies initial,oracle-greedy] [--baseline-src DIR] [--table --trials 100]

1. Throughput: for each policy alone, ``--rate-trials`` trials (each a distinct scene)
   with live rendering at 480 x 640 on ``--workers`` processes, in trials per minute of
   wall time:

   * cold: an empty scene cache, so every trial samples and settles its scene, renders
     the 180-view visibility table and asks the oracle whether its target can be
     grasped;
   * warm: the same trials again, into a new output folder, with the cache filled by
     the cold run (what every later run on the machine meets).

   Each measurement runs ``redsim.benchmark.run_benchmark`` in a fresh process. With
   ``--baseline-src DIR`` (a checkout of an earlier commit) the same measurements run
   on that code too, interleaved with this one's, and the records of the two are
   compared field by field (wall times aside): an optimisation must not change them.
   The CPU seconds per stage are the means of the records' ``*_cpu`` timings (this
   code only; older records have wall times).
2. With ``--table``: ``--trials`` trials per policy on ``red_clutter`` (scenes shared by
   the policies, a paired comparison), written to results/ and to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
DRIVER = r"""
import inspect, json, shutil, sys, time
from pathlib import Path
from redsim.benchmark.runner import BenchConfig, run_benchmark, read_records
task, policy, planner, detector, trials, workers, out, cache = sys.argv[1:9]
cfg = BenchConfig(task, (policy,), (detector,), (planner,), int(trials))
out, cache = Path(out), Path(cache)
has_cache = "cache" in inspect.signature(run_benchmark).parameters
rates = {}
for run in ("cold", "warm"):
    folder = out / run
    if not has_cache and run == "warm":  # older code: the cache is the output's scenes/
        shutil.copytree(out / "cold" / "scenes", folder / "scenes")
    kwargs = {"cache": cache} if has_cache else {}
    t0 = time.perf_counter()
    run_benchmark(cfg, folder, workers=int(workers), progress=False, **kwargs)
    rates[run] = {"seconds": time.perf_counter() - t0,
                  "records": read_records(folder / "trials.jsonl")}
print("RESULT " + json.dumps(rates))
"""
WALL = {"timing", "wall_seconds"}


def _stable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items() if k not in WALL}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


def measure(src: Path, args: argparse.Namespace, policy: str) -> dict[str, Any]:
    """Cold and warm runs of one policy on the code in ``src`` (a fresh process)."""
    tmp = Path(tempfile.mkdtemp(prefix="redsim-rate-"))
    env = {**os.environ, "PYTHONPATH": str(src), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, "-c", DRIVER, args.task, policy, args.planner, args.detector,
           str(args.rate_trials), str(args.workers), str(tmp / "out"), str(tmp / "cache")]  # fmt: skip
    try:
        proc = subprocess.run(cmd, env=env, cwd=src, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"measurement failed on {src}:\n{proc.stderr[-3000:]}")
        line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
        runs = json.loads(line[len("RESULT ") :])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out: dict[str, Any] = {}
    for run, r in runs.items():
        recs = sorted(r["records"], key=lambda x: x["key"])
        stages: dict[str, float] = {}
        for key in sorted({k for x in recs for k in x["timing"]}):
            vals = [x["timing"][key] for x in recs if key in x["timing"]]
            stages[key] = sum(vals) / len(vals)
        out[run] = {
            "trials_per_min": len(recs) * 60.0 / r["seconds"],
            "seconds": r["seconds"],
            "stage_seconds": stages,
            "errors": sum(x.get("failure") == "trial_error" for x in recs),
            "stable": [_stable(x) for x in recs],
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="red_clutter")
    parser.add_argument("--policies", default="initial,oracle-greedy")
    parser.add_argument("--planner", default="gpd")
    parser.add_argument("--detector", default="oracle")
    parser.add_argument("--rate-trials", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline-src", type=Path, default=None)
    parser.add_argument("--table", action="store_true", help="also run the --trials table")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("results/red_clutter_table"))
    parser.add_argument("--skip-rate", action="store_true")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(HERE))
    from _common import git_commit, machine, write_section

    policies = tuple(p for p in args.policies.split(",") if p)
    info, commit = machine(), git_commit()
    if not args.skip_rate:
        rate_section(args, policies, info, commit, write_section)
    if args.table:
        table_section(args, policies, info, commit, write_section)


def rate_section(args: Any, policies: tuple[str, ...], info: dict[str, Any], commit: str,
                 write_section: Any) -> None:  # fmt: skip
    this = HERE.parent
    trees = {"this": this} | (
        {"baseline": args.baseline_src.resolve()} if args.baseline_src else {}
    )
    results: dict[str, dict[str, Any]] = {name: {} for name in trees}
    for policy in policies:
        for name, src in trees.items():  # interleaved: the same load for both
            results[name][policy] = measure(src, args, policy)
            r = results[name][policy]
            print(f"{name} {policy}: cold {r['cold']['trials_per_min']:.1f}, warm "
                  f"{r['warm']['trials_per_min']:.1f} trials/min")  # fmt: skip
    base_commit = ""
    if args.baseline_src:
        proc = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=args.baseline_src,
                              capture_output=True, text=True)  # fmt: skip
        base_commit = proc.stdout.strip()
    lines = [
        f"## Trial throughput, cold and warm scene cache (`benchmarks/bench_trials.py --rate-trials {args.rate_trials}`)",
        "",
        f"Machine: {info['cpu']}, {args.workers} worker processes on {info['cores']} cores; commit "
        f"`{commit}`{f', baseline `{base_commit}` measured in the same run, interleaved' if base_commit else ''}; "
        f"{info['date']}. Task `{args.task}`, live rendering at 480 x 640, detector `{args.detector}`, "
        f"planner `{args.planner}`; each policy alone on {args.rate_trials} trials (distinct scenes). "
        "Cold: an empty scene cache; warm: the same trials again with the cache filled.",
        "",
        "| code | policy | cold [trials/min] | warm [trials/min] | warm / cold |",
        "|---|---|---:|---:|---:|",
    ]
    for name in trees:
        label = f"baseline `{base_commit}`" if name == "baseline" else f"this `{commit}`"
        for policy, r in results[name].items():
            c, w = r["cold"]["trials_per_min"], r["warm"]["trials_per_min"]
            lines.append(f"| {label} | {policy} | {c:.1f} | {w:.1f} | {w / c:.2f} |")
    if "baseline" in results:
        lines += ["", "| policy | cold: this / baseline | warm: this / baseline | records identical to the baseline's |",
                  "|---|---:|---:|---:|"]  # fmt: skip
        for policy in policies:
            a, b = results["this"][policy], results["baseline"][policy]
            same = sum(x == y for run in ("cold", "warm")
                       for x, y in zip(a[run]["stable"], b[run]["stable"], strict=True))  # fmt: skip
            total = len(a["cold"]["stable"]) + len(a["warm"]["stable"])
            lines.append(
                f"| {policy} | {a['cold']['trials_per_min'] / b['cold']['trials_per_min']:.2f}x | "
                f"{a['warm']['trials_per_min'] / b['warm']['trials_per_min']:.2f}x | {same} of {total} |"
            )
    keys = ("scene", "feasibility", "views", "plan", "execute", "total")
    lines += ["", "CPU seconds per trial and stage (means over the trials; the same work in both trees "
              "varies with the machine's speed, which drifts during a run):", "",
              "| code | policy | run | " + " | ".join(keys) + " |", "|---|---|---|" + "---:|" * len(keys)]  # fmt: skip
    for name in trees:
        label = f"baseline `{base_commit}`" if name == "baseline" else f"this `{commit}`"
        for policy, r in results[name].items():
            for run in ("cold", "warm"):
                st = r[run]["stage_seconds"]
                cells = [f"{st.get(f'{k}_cpu', st.get(k, float('nan'))):.2f}" for k in keys]
                lines.append(f"| {label} | {policy} | {run} | " + " | ".join(cells) + " |")
    goal_cold = min(r["cold"]["trials_per_min"] for r in results["this"].values())
    goal_warm = min(r["warm"]["trials_per_min"] for r in results["this"].values())
    lines += ["", f"Goals (issue 15): cold >= 50 trials/min: {'**reached**' if goal_cold >= 50 else f'**not reached**, slowest {goal_cold:.1f}'}; "
              f"warm >= 100 trials/min: {'**reached**' if goal_warm >= 100 else f'**not reached**, slowest {goal_warm:.1f}'}."]  # fmt: skip
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        payload = {"machine": info, "commit": commit, "baseline_commit": base_commit,
                   "config": {k: str(v) for k, v in vars(args).items()},
                   "results": {n: {p: {run: {k: v for k, v in rr.items() if k != "stable"}
                                          for run, rr in r.items()} for p, r in res.items()}
                               for n, res in results.items()}}  # fmt: skip
        write_section("trial_throughput", markdown, payload)


def table_section(args: Any, policies: tuple[str, ...], info: dict[str, Any], commit: str,
                  write_section: Any) -> None:  # fmt: skip
    from redsim.benchmark import report
    from redsim.benchmark.runner import BenchConfig, run_benchmark

    cfg = BenchConfig(args.task, policies, (args.detector,), (args.planner,), args.trials)
    t0 = time.perf_counter()
    summary = run_benchmark(cfg, args.out, workers=args.workers, progress=True)
    table_s = time.perf_counter() - t0
    lines = [
        f"## End-to-end benchmark (`benchmarks/bench_trials.py --table --trials {args.trials} --planner {args.planner}`)",
        "",
        f"Machine: {info['cpu']}, {args.workers} worker processes on {info['cores']} cores; commit `{commit}`, "
        f"{info['date']}. Live rendering at 480 x 640, detector `{args.detector}`, planner `{args.planner}`.",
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
                "summary": summary,
            },
        )


if __name__ == "__main__":
    main()
