"""The Ray backend against the local process pool: throughput and identical records.

Usage: python benchmarks/bench_backends.py [--trials 20] [--workers 2] [--policy initial]

Both backends run the same ``red_clutter`` trials (gpd, live rendering at 480 x 640)
on ``--workers`` CPUs of this machine, with the scene cache filled first so that
both meet warm scenes; the order alternates local, ray, local, ray and each
backend's rate is the mean of its two runs. Ray's time includes starting its local
instance. Goal (issue 14): ray >= 0.9x the local pool, records identical.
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
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--policy", default="initial")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import ray
    from _common import git_commit, machine, write_section

    from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark
    from redsim.parallel import LocalBackend, RayBackend

    tmp = Path(tempfile.mkdtemp(prefix="redsim-backends-"))
    cache = tmp / "cache"
    cfg = BenchConfig("red_clutter", (args.policy,), ("oracle",), ("gpd",), args.trials)
    run_benchmark(cfg, tmp / "fill", workers=args.workers, progress=False, cache=cache)
    seconds: dict[str, list[float]] = {"local": [], "ray": []}
    records: dict[str, dict[str, dict]] = {}
    for rep in range(2):
        for name in ("local", "ray"):
            backend = (
                LocalBackend(args.workers) if name == "local" else RayBackend(workers=args.workers)
            )
            out = tmp / f"{name}{rep}"
            t0 = time.perf_counter()
            run_benchmark(cfg, out, backend=backend, progress=False, cache=cache)
            seconds[name].append(time.perf_counter() - t0)
            if name == "ray":
                ray.shutdown()
            recs = {r["key"]: r for r in read_records(out / "trials.jsonl")}
            for r in recs.values():
                r.pop("timing", None)
                if isinstance(r.get("execution"), dict):
                    r["execution"].pop("wall_seconds", None)
            records[f"{name}{rep}"] = recs
            print(f"{name}: {args.trials * 60 / seconds[name][-1]:.1f} trials/min", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    rate = {k: args.trials * 60 / (sum(v) / len(v)) for k, v in seconds.items()}
    ref = records["local0"]
    same = all(rec == ref for rec in records.values())
    info, commit = machine(), git_commit()
    ratio = rate["ray"] / rate["local"]
    markdown = "\n".join(
        [
            f"## Ray backend against the local pool (`benchmarks/bench_backends.py --trials {args.trials}`)",
            "",
            f"Machine: {info['cpu']}, {args.workers} workers on {info['cores']} cores; commit `{commit}`, "
            f"{info['date']}. `red_clutter`, policy `{args.policy}`, planner `gpd`, live rendering at "
            "480 x 640, warm scene cache; two runs of each backend, alternating (Ray's time includes "
            "starting its local instance).",
            "",
            "| backend | trials/min | runs [s] |",
            "|---|---:|---|",
            *[
                f"| {k} | {rate[k]:.1f} | {', '.join(f'{s:.0f}' for s in seconds[k])} |"
                for k in rate
            ],
            "",
            f"Ray / local: {ratio:.2f}x (goal >= 0.9x: **{'reached' if ratio >= 0.9 else 'not reached'}**); "
            f"records of all four runs identical: **{'yes' if same else 'no'}**.",
        ]
    )
    print(markdown)
    if not args.no_write:
        write_section(
            "backends",
            markdown,
            {"machine": info, "commit": commit, "config": vars(args), "seconds": seconds,
             "trials_per_minute": rate, "identical": same},
        )  # fmt: skip


if __name__ == "__main__":
    main()
