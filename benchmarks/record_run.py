"""Record a finished ``redsim bench`` run in RESULTS.md, with the physical-score goals.

Usage: python benchmarks/record_run.py RUN_DIR [RUN_DIR ...] [--name physical_score] [--goals]

Reads each ``RUN_DIR/config.json`` and ``RUN_DIR/trials.jsonl`` (the runs' own records,
at the commits they were made with; the runs must be of the same task, and a later
run's record replaces an earlier one of the same trial key; a copy of the task that
differs only in its ``[grasp] cloud`` counts as the same task, its rows' planner named
``gpd+fused``, so they pair with the others trial by trial), summarises them as
``redsim bench`` does and writes
the tables (per row, achievable targets, the psi split, collision aborts, disturbance,
McNemar's exact tests) to the ``--name`` section. ``--goals`` adds the physical-score
goals of red_clutter (100 trials): oracle-greedy + oracle >= 95 % of the achievable
targets, oracle-greedy + gpd >= 80 %, <= 3 collision aborts per 100 trials for every
planner, oracle-greedy vs initial with gpd at McNemar p < 0.01, and psi > delta vs
psi <= delta at least 20 points apart with gpd.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _row(summary: dict[str, Any], policy: str, planner: str) -> dict[str, Any] | None:
    for r in summary["rows"]:
        if r["policy"] == policy and r["planner"] == planner and r["trials"]:
            return r
    return None


def _pair(summary: dict[str, Any], a: str, b: str) -> dict[str, Any] | None:
    for p in summary["paired"]:
        if {p["a"], p["b"]} == {a, b}:
            return p
    return None


def goal_lines(summary: dict[str, Any]) -> list[str]:
    """The goals table: what was measured, the goal, and whether it was reached."""
    rows: list[tuple[str, str, str, bool | None]] = []

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.0f} %"

    og_or = _row(summary, "oracle-greedy", "oracle")
    if og_or:
        a = og_or["achievable"]
        rows.append(
            (
                "oracle-greedy + oracle, physical, achievable targets",
                f"{pct(a['rate'])} ({a['successes']} / {a['trials']})",
                ">= 95 %",
                a["rate"] is not None and a["rate"] >= 0.95,
            )
        )
    og_gpd = _row(summary, "oracle-greedy", "gpd")
    if og_gpd:
        rows.append(
            (
                "oracle-greedy + gpd, physical",
                pct(og_gpd["physical_success"]),
                ">= 80 %",
                og_gpd["physical_success"] >= 0.80,
            )
        )
    for r in summary["rows"]:
        if r["trials"]:
            per100 = 100.0 * r["collision_aborts"] / r["trials"]
            rows.append(
                (
                    f"collision aborts, {r['policy']} + {r['planner']}",
                    f"{r['collision_aborts']} / {r['trials']}",
                    "<= 3 per 100",
                    per100 <= 3.0,
                )
            )
    pair = _pair(summary, "oracle-greedy/oracle/gpd", "initial/oracle/gpd")
    if pair:
        og_only = pair["a_only"] if pair["a"].startswith("oracle-greedy") else pair["b_only"]
        init_only = pair["b_only"] if pair["a"].startswith("oracle-greedy") else pair["a_only"]
        rows.append(
            (
                "oracle-greedy vs initial, same trials, gpd",
                f"McNemar p = {pair['mcnemar_p']:.3g} (only oracle-greedy {og_only}, only initial {init_only})",
                "p < 0.01",
                pair["mcnemar_p"] < 0.01,
            )
        )
    for r in summary["rows"]:
        if r["trials"] and r["planner"] == "gpd":
            hi, lo = r["by_psi"]["above_delta"], r["by_psi"]["at_or_below_delta"]
            gap = None if hi["rate"] is None or lo["rate"] is None else hi["rate"] - lo["rate"]
            rows.append(
                (
                    f"psi > delta vs psi <= delta, {r['policy']} + gpd",
                    f"{pct(hi['rate'])} vs {pct(lo['rate'])}",
                    ">= 20 points apart",
                    None if gap is None else gap >= 0.20,
                )
            )
    out = ["| what | measured | goal | reached |", "|---|---:|---:|---|"]
    for what, measured, goal, ok in rows:
        out.append(
            f"| {what} | {measured} | {goal} | {'-' if ok is None else ('yes' if ok else '**no**')} |"
        )
    return out


def _same_task(spec: dict[str, Any]) -> str:
    """The task spec without what may differ between runs of one task: its name and file,
    and the grasp planner's input (rows are labelled by it instead)."""
    rest = {k: v for k, v in spec.items() if k not in ("name", "source", "grasp")}
    return json.dumps(rest, sort_keys=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="redsim bench --out folders")
    parser.add_argument("--name", default="physical_score", help="RESULTS.md section")
    parser.add_argument("--title", default="Physical score of the viewpoint policies")
    parser.add_argument("--goals", action="store_true", help="add the physical-score goals")
    parser.add_argument("--note", default="", help="a paragraph after the tables")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import write_section

    from redsim.benchmark import report
    from redsim.benchmark.runner import RECORDS, read_records

    by_key: dict[str, dict[str, Any]] = {}
    made_at: dict[str, str] = {}
    identities = []
    for run in args.runs:
        cfg = json.loads((run / "config.json").read_text())
        identities.append(cfg.get("identity", {}))
        cloud = cfg.get("identity", {}).get("task_spec", {}).get("grasp", {}).get("cloud", "view")
        for rec in read_records(run / RECORDS):
            if cloud != "view":
                rec["spec"] = {**rec["spec"], "planner": f"{rec['spec']['planner']}+{cloud}"}
            by_key[rec["key"]] = rec
            made_at[rec["key"]] = str(cfg.get("commit", "unknown"))[:7]
    tasks = {_same_task(i.get("task_spec", {})) for i in identities}
    if len(tasks) != 1 or not by_key:
        names = sorted({str(i.get("task")) for i in identities})
        raise SystemExit(f"the runs must hold records of one task, got {names}")
    records = [by_key[k] for k in sorted(by_key)]
    delta = identities[-1].get("task_spec", {}).get("episode", {}).get("delta", 0.9)
    commits = sorted(set(made_at.values()))
    summary = report.summarize(
        records, {"runs": [str(r) for r in args.runs], "delta": delta}, ",".join(commits)
    )
    trials = max(r["trials"] for r in summary["rows"])
    row_commits: dict[str, set[str]] = {}
    for k, rec in by_key.items():
        s_ = rec["spec"]
        row_commits.setdefault(f"{s_['policy']} + {s_['planner']}", set()).add(made_at[k])
    where = (
        f"`{commits[0]}` (every row)"
        if len(commits) == 1
        else "; ".join(f"{row}: `{', '.join(sorted(c))}`" for row, c in sorted(row_commits.items()))
    )
    c = identities[0]
    lines = [
        f"## {args.title}",
        "",
        f"`redsim bench --task {c.get('task')}` runs, live rendering at {c.get('height')} x "
        f"{c.get('width')}, recorded by `benchmarks/record_run.py`; the records of each row were "
        f"made at commit {where}. Every row runs the same {trials} trials (scenes, start views, "
        "targets), so rows are compared pairwise.",
        "",
        report.markdown_table(summary),
        "",
        report.markdown_details(summary),
    ]
    if args.goals:
        lines += ["", "Goals:", "", *goal_lines(summary)]
    if args.note:
        lines += ["", args.note]
    markdown = "\n".join(lines)
    print(markdown)
    write_section(
        args.name,
        markdown,
        {"runs": [str(r) for r in args.runs], "commits": commits, "summary": summary},
    )


if __name__ == "__main__":
    main()
