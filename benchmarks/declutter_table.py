"""Declutter rounds of `gpd`, `baseline` and `oracle` on packed and pile scenes (issue 14).

Usage: python benchmarks/declutter_table.py [--seeds 5] [--rounds 2] [--workers 2]

Runs `redsim declutter` (redsim.benchmark.declutter) for both tasks and writes the
table beside GIGA's (RSS 2021, Table I, single view, their objects) into RESULTS.md.
Our objects are the 17 RED ones (and a 215 mm bottle), not GIGA's, and our robot is a
UR5e with a 2F-85-style gripper seen from one 60-degree viewpoint: the rows compare
protocols, not methods across papers.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

GIGA = {  # grasp success %, packed / pile (GIGA, RSS 2021, Table I)
    "GPD": (35.4, 17.7),
    "VGN": (74.5, 60.7),
    "GIGA": (87.9, 69.8),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--planners", default="gpd,baseline,oracle")
    parser.add_argument("--out", type=Path, default=Path("results/declutter"))
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    from redsim.benchmark.declutter import run_declutter

    planners = tuple(p for p in args.planners.split(",") if p)
    results = {}
    for task in ("declutter_packed", "declutter_pile"):
        results[task] = run_declutter(
            task, planners, args.seeds, args.rounds, args.out / task, workers=args.workers
        )
    info, commit = machine(), git_commit()
    rows = {t: {r["planner"]: r for r in s["rows"]} for t, s in results.items()}
    lines = [
        f"## Declutter rounds (`benchmarks/declutter_table.py --seeds {args.seeds} --rounds {args.rounds}`)",
        "",
        f"Machine: {info['cpu']}, {args.workers} workers; commit `{commit}`, {info['date']}. "
        f"{args.seeds} seeds x {args.rounds} rounds of 5 objects per planner and layout (the "
        "protocol of VGN and GIGA: grasp anything seen from one viewpoint, remove what was "
        "lifted, stop when clear, when no grasp is found or after 2 failures in a row). "
        "Mean +- std over the seeds.",
        "",
        "| planner | packed: grasp success % | packed: declutter % | pile: grasp success % | pile: declutter % | grasps (packed / pile) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for p in planners:
        a, b = rows["declutter_packed"].get(p), rows["declutter_pile"].get(p)
        if a is None or b is None:
            continue
        lines.append(
            f"| redsim `{p}` | {100 * a['grasp_success_mean']:.1f} +- {100 * a['grasp_success_std']:.1f} | "
            f"{100 * a['declutter_mean']:.1f} +- {100 * a['declutter_std']:.1f} | "
            f"{100 * b['grasp_success_mean']:.1f} +- {100 * b['grasp_success_std']:.1f} | "
            f"{100 * b['declutter_mean']:.1f} +- {100 * b['declutter_std']:.1f} | "
            f"{a['attempts']} / {b['attempts']} |"
        )
    for name, (pk, pl) in GIGA.items():
        lines.append(
            f"| GIGA paper: {name} (their objects, single view) | {pk} | - | {pl} | - | - |"
        )
    lines += [
        "",
        "The objects differ: ours are the 17 RED classes (a 215 mm laundry bottle and a 3 mm-thick "
        "knife among them) on a turntable, GIGA's are their packed and pile object sets on a "
        "table; the GIGA rows are quoted, not rerun. `oracle` is privileged (true meshes and poses).",
    ]
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            "declutter",
            markdown,
            {"machine": info, "commit": commit, "config": {k: str(v) for k, v in vars(args).items()},
             "results": results, "giga": GIGA},
        )  # fmt: skip


if __name__ == "__main__":
    main()
