"""The scoring protocol, before and after each change, on the same trials.

Usage: python benchmarks/protocol_ablation.py [--trials 50] [--workers 2]
           [--policies oracle-greedy,initial] [--planners gpd,oracle] [--out DIR] [--no-write]

Two runs of the same red_clutter trials, both with the protective stops switched off
(`protective_stops = false`: every contact before the close is recorded with its peak
force and the execution goes on): one under the first protocol's judging
(`legacy_judging = true`), one under the new one. A stop at threshold F would have
ended a trial exactly when one of its recorded contacts with a non-target object (or,
under the new protocol, any contact with the world) exceeded F; otherwise the trial
would have run identically (same seeds, deterministic physics). So each run is judged
again under every stop threshold and passenger rule without being re-run:

1. v1, the first protocol: stop above 1 N on anything but the target, passengers fail;
2. + stops only above 20 N on another object (world contacts still at 1 N);
3. + passengers recorded, not failed;
4. + the new judging (close settled for 0.1 s, lift held through the hold, one-finger
   touches are slips) and any world contact a stop: v2, the protocol of docs/protocol.md.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

STEPS = (
    ("v1: stop above 1 N, passengers fail", "legacy", 1.0, False, True),
    ("+ stop above 20 N (objects)", "legacy", 20.0, False, True),
    ("+ passengers recorded", "legacy", 20.0, False, False),
    ("+ new judging, any world contact stops (v2)", "new", 20.0, True, False),
)
REASONS = {
    1: "5 of 8 oracle and 3 of 7 gpd collision stops succeeded when allowed on: brushes of "
    "2.5-15 N moved neighbours 0.1-10 mm (issue 11); a real arm's protective stop is far "
    "above 1 N",
    2: "an object lifted along with a grasped target does not make the target's grasp fail",
    3: "the fingers chattered at the first slow sample; a target lifted once and dropped "
    "before the hold's end could count; any world contact is a real collision",
}


def task_variant(base: Path, out: Path, legacy: bool) -> Path:
    """red_clutter with the protective stops off and the chosen judging."""
    text = base.read_text()
    head = re.split(r"^\[success\].*$", text, flags=re.M)[0]
    out.write_text(
        head
        + "[success]\nlift_height_m = 0.10\nhold_s = 2.0\nshake = false\nabort_force_n = 20.0\n"
        + f"passengers_fail = false\nprotective_stops = false\nlegacy_judging = {str(legacy).lower()}\n"
    )
    return out


def rejudge(rec: dict[str, Any], stop_n: float, world_any: bool, passengers_fail: bool) -> bool:
    """Physical success of a no-stop record under one stop threshold and passenger rule."""
    ex = rec.get("execution") or {}
    target = (rec.get("target") or {}).get("instance")
    for c in ex.get("contacts_before_close", []):
        if c["instance"] == target:
            continue
        if c["instance"] == 0:  # the world: at any force (v2) or above 1 N (v1)
            limit = 0.0 if world_any else 1.0
        else:
            limit = stop_n
        if c["peak_force_n"] > limit:
            return False
    if passengers_fail and ex.get("passengers"):
        return False
    return bool(rec["physical_success"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--policies", default="oracle-greedy,initial")
    parser.add_argument("--planners", default="gpd,oracle")
    parser.add_argument("--out", type=Path, default=Path("results/protocol_ablation"))
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    from redsim import paths
    from redsim.benchmark import report
    from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark

    policies = tuple(args.policies.split(","))
    planners = tuple(args.planners.split(","))
    args.out.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict[str, dict[str, Any]]] = {}
    t0 = time.perf_counter()
    for judging in ("legacy", "new"):
        spec = task_variant(
            paths.tasks_dir() / "red_clutter.toml",
            args.out / f"{judging}.toml",
            judging == "legacy",
        )
        out = args.out / judging
        if judging == "new" and (args.out / "legacy" / "scenes").is_dir():
            (out / "scenes").mkdir(parents=True, exist_ok=True)
            for f in (args.out / "legacy" / "scenes").iterdir():  # the same scenes, once
                if not (out / "scenes" / f.name).exists():
                    (out / "scenes" / f.name).write_bytes(f.read_bytes())
        cfg = BenchConfig(str(spec), policies, ("oracle",), planners, args.trials)
        run_benchmark(cfg, out, workers=args.workers, progress=True)
        records[judging] = {r["key"]: r for r in read_records(out / "trials.jsonl")}
    wall = time.perf_counter() - t0
    combos = [(p, g) for p in policies for g in planners]
    table: dict[tuple[str, str], list[list[bool]]] = {}
    for policy, planner in combos:
        rows = []
        for _, judging, stop_n, world_any, pfail in STEPS:
            recs = sorted(
                (r for r in records[judging].values()
                 if r["spec"]["policy"] == policy and r["spec"]["planner"] == planner),
                key=lambda r: r["spec"]["index"],
            )  # fmt: skip
            rows.append([rejudge(r, stop_n, world_any, pfail) for r in recs])
        table[(policy, planner)] = rows
    lines = [
        "## Scoring protocol: before and after (`benchmarks/protocol_ablation.py`)",
        "",
        f"Machine: {machine()['cpu']}, {args.workers} workers; commit `{git_commit()}`, "
        f"{machine()['date']}. red_clutter trials 0..{args.trials - 1}, 480 x 640 live views, "
        f"detector `oracle`; each step adds one change to the one before it, on the same "
        f"trials (the same scenes, views and executed grasps). p: McNemar's exact test "
        f"against the step before. {wall / 60:.0f} min of wall time.",
        "",
        "| policy | planner | protocol step | physical success | p vs the step before | reason for the change |",
        "|---|---|---|---:|---:|---|",
    ]
    payload: dict[str, Any] = {"machine": machine(), "commit": git_commit(), "args": {
        k: str(v) for k, v in vars(args).items()}, "rows": []}  # fmt: skip
    for (policy, planner), rows in table.items():
        for i, (label, *_rest) in enumerate(STEPS):
            ok = rows[i]
            n, k = len(ok), sum(ok)
            lo, hi = report.wilson_interval(k, n)
            p = "-"
            if i:
                prev = rows[i - 1]
                a = sum(x and not y for x, y in zip(ok, prev, strict=True))
                b = sum(y and not x for x, y in zip(ok, prev, strict=True))
                p = f"{report.mcnemar_exact(a, b):.3g}"
            lines.append(
                f"| {policy} | {planner} | {label} | {100 * k / n:.0f} % [{100 * lo:.0f}, "
                f"{100 * hi:.0f}] ({k}/{n}) | {p} | {REASONS.get(i, '')} |"
            )
            payload["rows"].append(
                {"policy": policy, "planner": planner, "step": label, "successes": k, "trials": n}
            )
    md = "\n".join(lines)
    print(md)
    if not args.no_write:
        write_section("protocol_ablation", md, payload)


if __name__ == "__main__":
    main()
