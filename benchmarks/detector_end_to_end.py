"""Issue 12's end-to-end row: a learned detector beside the ground-truth one, on the same
red_clutter trials (oracle-greedy viewpoints, gpd grasps, physical execution).

Usage:
  python benchmarks/detector_end_to_end.py run --out runs/bench_learned [--trials 100]
      [--detector deeplab-pixel]
  python benchmarks/detector_end_to_end.py report --out runs/bench_learned

``run`` is ``redsim bench --task red_clutter --policy oracle-greedy --detector
oracle,<detector> --planner gpd --trials N --workers 2`` (resumable: an interrupted
run goes on where it stopped). ``report`` scores the trial indices both detectors
finished (a stopped run still gives paired numbers) and writes the
``detector_end_to_end`` section of RESULTS.md and results/detector_end_to_end.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import git_commit, machine, write_section  # noqa: E402


def cmd_run(args: argparse.Namespace) -> None:
    subprocess.run(
        [
            sys.executable, "-m", "redsim.cli", "bench", "--task", "red_clutter",
            "--policy", "oracle-greedy", "--detector", f"oracle,{args.detector}",
            "--planner", "gpd", "--trials", str(args.trials), "--workers", "2",
            "--out", str(args.out), "--quiet",
        ],
        check=False,
    )  # fmt: skip


def cmd_report(args: argparse.Namespace) -> None:
    from redsim.benchmark import report

    records = [
        json.loads(line) for line in (args.out / "trials.jsonl").read_text().splitlines() if line
    ]
    by_det: dict[str, dict[int, dict]] = defaultdict(dict)
    for r in records:
        if r.get("failure") != "trial_error":
            by_det[r["spec"]["detector"]][int(r["spec"]["index"])] = r
    common = set.intersection(*(set(v) for v in by_det.values())) if by_det else set()
    paired = [r for v in by_det.values() for i, r in v.items() if i in common]
    config = (
        json.loads((args.out / "config.json").read_text())
        if (args.out / "config.json").is_file()
        else {}
    )
    summary = report.summarize(paired, config, git_commit())
    asked = int(config.get("config", {}).get("trials") or len(common))
    scope = (
        f"all {len(common)} trials, paired"
        if len(common) >= asked
        else f"the {len(common)} trial indices both detectors finished (the run was stopped "
        "there; the rows are paired)"
    )
    m = machine()
    lines = [
        "## A learned detector end to end (`benchmarks/detector_end_to_end.py`)",
        "",
        f"Trials run at commit {str(config.get('commit', '?'))[:7]}, reported at "
        f"{git_commit()}, {m['cpu']}, {m['date']}. red_clutter, oracle-greedy "
        f"viewpoints, gpd grasps, physical execution; {scope}. The learned detector is "
        "`learned` (the shipped best, `deeplab-feature`). Live renders "
        "are plain (the task does not randomise); the learned detector was trained on "
        "randomised 240 x 320 renders and sees the 480 x 640 views resized.",
        "",
        report.markdown_table(summary),
        "",
    ]
    for row in summary["rows"]:
        det = row.get("detection")
        if det:
            lines.append(
                f"`{row['detector']}` at the grasp view: mean target IoU {det['mean_iou']:.3f}, "
                f"{det['misses']} misses (empty or IoU < 0.5) in {det['trials']} trials, "
                f"{det['detector_miss_failures']} failures labelled `detector_miss`."
            )
    for t in summary["paired"]:
        lines.append(
            f"Paired physical success, {t['a']} vs {t['b']}: {t['a_success']} vs "
            f"{t['b_success']} of {t['trials']} ({t['a_only']} / {t['b_only']} discordant), "
            f"McNemar exact p = {t['mcnemar_p']:.3g}."
        )
    md = "\n".join(lines)
    write_section(
        "detector_end_to_end",
        md,
        {
            "summary": summary,
            "trial_indices": sorted(common),
            "machine": m,
            "git_commit": git_commit(),
        },
    )
    print(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--trials", type=int, default=100)
    r.add_argument("--detector", default="learned")
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=cmd_report)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
