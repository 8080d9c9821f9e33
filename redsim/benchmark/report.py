"""Summaries of trial records: success rates with Wilson intervals, failures, stage times.

``summary.json`` keeps this shape for other tools: top level ``config``, ``commit``,
``rows``; each row ``policy``, ``detector``, ``planner``, ``trials``,
``viewpoint_success``, ``physical_success`` (fractions in [0, 1]),
``physical_success_ci95`` ([low, high]), ``mean_views``, ``failures``
(reason -> count), ``stage_seconds`` (stage -> mean wall seconds); rows also carry
``viewpoint_success_ci95``, ``mean_psi_grasp`` and ``by_psi`` (physical success of
the trials grasped at psi > delta and at psi <= delta). ``paired`` compares every two
rows on the trials they share (the same scenes, start views and targets): McNemar's
exact test on the discordant pairs of physical success (rows that executed their
grasps); ``paired_viewpoint`` does the same on viewpoint success for every row, the
viewpoint-only rows of planner ``none`` included.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from redsim import io
from redsim.benchmark.trial import NO_PLANNER


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a binomial proportion."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts (a binomial test of
    ``a_only`` out of ``a_only + b_only`` at one half)."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return float(min(1.0, 2.0 * tail))


def _rate(successes: int, trials: int) -> dict[str, Any]:
    return {
        "trials": trials,
        "successes": successes,
        "rate": successes / trials if trials else None,
        "ci95": list(wilson_interval(successes, trials)),
    }


def achievable_rate(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Physical success over the trials whose target was achievable (some view shows it with
    psi > delta and the oracle can grasp it)."""
    mine = [r for r in records if (r.get("target") or {}).get("achievable")]
    return _rate(sum(bool(r["physical_success"]) for r in mine), len(mine))


def psi_split(records: list[dict[str, Any]], delta: float) -> dict[str, Any]:
    """Physical success of the trials grasped at psi > delta and at psi <= delta."""
    high = [r for r in records if r.get("psi_grasp", 0.0) > delta]
    low = [r for r in records if r.get("psi_grasp", 0.0) <= delta]
    return {
        "above_delta": _rate(sum(bool(r["physical_success"]) for r in high), len(high)),
        "at_or_below_delta": _rate(sum(bool(r["physical_success"]) for r in low), len(low)),
    }


def execution_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """What the executions did to the scene: the largest neighbour displacement per trial
    (mean and 90th percentile over the trials that moved the robot, mm), collision aborts,
    closes whose fingers settled, and successes with passengers."""
    worst = []
    closes = []
    for r in records:
        ex = r.get("execution") or {}
        moved = ex.get("disturbance_mm")
        if moved is not None:
            worst.append(max(moved.values(), default=0.0))
        if ex.get("close"):
            closes.append(bool(ex["close"].get("settled")))
    return {
        "disturbance_mm": {
            "trials": len(worst),
            "mean": float(np.mean(worst)) if worst else None,
            "p90": float(np.percentile(worst, 90)) if worst else None,
        },
        "collision_aborts": sum(r.get("failure") == "collision_before_grasp" for r in records),
        "closes_settled": {"closes": len(closes), "settled": sum(closes)},
        "with_passengers": sum(
            bool(r["physical_success"] and (r.get("execution") or {}).get("passengers"))
            for r in records
        ),
    }


def detection_stats(records: list[dict[str, Any]]) -> dict[str, Any] | None:
    """A learned detector's mask at the grasp views: mean IoU with the truth, misses
    (empty or IoU < 0.5), and the trials labelled ``detector_miss``; None for the oracle."""
    dets = [r["detection"] for r in records if r.get("detection")]
    if not dets:
        return None
    return {
        "trials": len(dets),
        "mean_iou": float(np.mean([d["iou"] for d in dets])),
        "misses": sum(bool(d["miss"]) for d in dets),
        "detector_miss_failures": sum(r.get("failure") == "detector_miss" for r in records),
    }


def paired_tests(
    groups: dict[tuple[str, str, str], list[dict[str, Any]]], field: str = "physical_success"
) -> list[dict[str, Any]]:
    """McNemar's exact test on ``field`` between every two rows, on the trial indices both
    ran (physical success: only rows that executed their grasps)."""
    if field == "physical_success":
        groups = {k: v for k, v in groups.items() if k[2] != NO_PLANNER}
    by_index = {
        key: {int(r["spec"]["index"]): bool(r[field]) for r in recs} for key, recs in groups.items()
    }
    out = []
    keys = sorted(by_index)
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            common = sorted(set(by_index[a]) & set(by_index[b]))
            a_only = sum(by_index[a][t] and not by_index[b][t] for t in common)
            b_only = sum(by_index[b][t] and not by_index[a][t] for t in common)
            out.append(
                {
                    "a": "/".join(a),
                    "b": "/".join(b),
                    "trials": len(common),
                    "a_success": sum(by_index[a][t] for t in common),
                    "b_success": sum(by_index[b][t] for t in common),
                    "a_only": a_only,
                    "b_only": b_only,
                    "mcnemar_p": mcnemar_exact(a_only, b_only),
                }
            )
    return out


def summarize(
    records: Iterable[dict[str, Any]], config: dict[str, Any], commit: str
) -> dict[str, Any]:
    delta = float(config.get("delta", 0.9))
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    errors: list[dict[str, Any]] = []
    error_count: Counter[tuple[str, str, str]] = Counter()
    for rec in records:
        s = rec["spec"]
        key = (s["policy"], s["detector"], s["planner"])
        if rec.get("failure") == "trial_error":  # not a grasp failure: kept apart
            errors.append({"key": rec["key"], "error": str(rec.get("error", ""))})
            error_count[key] += 1
            groups.setdefault(key, [])
            continue
        groups[key].append(rec)
    rows = []
    for (policy, detector, planner), recs in sorted(groups.items()):
        n = len(recs)
        if n == 0:
            rows.append(
                {"policy": policy, "detector": detector, "planner": planner, "trials": 0,
                 "trial_errors": error_count[(policy, detector, planner)]}
            )  # fmt: skip
            continue
        vs = sum(bool(r["viewpoint_success"]) for r in recs)
        ps = sum(bool(r["physical_success"]) for r in recs)
        failures = Counter(r["failure"] for r in recs if not r["physical_success"])
        stages: dict[str, list[float]] = defaultdict(list)
        for r in recs:
            for k, v in r["timing"].items():
                stages[k].append(float(v))
        rows.append(
            {
                "policy": policy,
                "detector": detector,
                "planner": planner,
                "trials": n,
                "viewpoint_success": vs / n,
                "viewpoint_success_ci95": list(wilson_interval(vs, n)),
                "physical_success": ps / n,
                "physical_success_ci95": list(wilson_interval(ps, n)),
                "mean_views": float(np.mean([r["views"] for r in recs])),
                "mean_psi_grasp": float(np.mean([r["psi_grasp"] for r in recs])),
                "failures": dict(sorted(failures.items(), key=lambda kv: (-kv[1], str(kv[0])))),
                "stage_seconds": {k: float(np.mean(v)) for k, v in sorted(stages.items())},
                "trial_errors": error_count[(policy, detector, planner)],
                "by_psi": psi_split(recs, delta),
                "achievable": achievable_rate(recs),
                "detection": detection_stats(recs),
                **execution_stats(recs),
            }
        )
    ran = {k: v for k, v in groups.items() if v}
    return {
        "config": config,
        "commit": commit,
        "rows": rows,
        "paired": paired_tests(ran),
        "paired_viewpoint": paired_tests(ran, "viewpoint_success"),
        "errors": errors,
    }


def markdown_table(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (one row per policy x detector x planner)."""
    lines = [
        "| policy | detector | planner | trials | viewpoint success | physical success (95 % CI) | mean views | failures | s/trial |",
        "|---|---|---|---:|---:|---:|---:|---|---:|",
    ]
    for r in summary["rows"]:
        if not r["trials"]:
            lines.append(
                f"| {r['policy']} | {r['detector']} | {r['planner']} | 0 | - | - | - | "
                f"trial_error {r['trial_errors']} (not counted) | - |"
            )
            continue
        lo, hi = r["physical_success_ci95"]
        fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items()) or "-"
        physical = f"{100 * r['physical_success']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
        if r["planner"] == NO_PLANNER:
            physical, fails = "- (not executed)", "-"
        if r.get("trial_errors"):
            fails += f"; trial_error {r['trial_errors']} (not counted)"
        lines.append(
            f"| {r['policy']} | {r['detector']} | {r['planner']} | {r['trials']} | "
            f"{100 * r['viewpoint_success']:.0f} % | {physical} "
            f"| {r['mean_views']:.1f} | {fails} | "
            f"{r['stage_seconds'].get('total', float('nan')):.1f} |"
        )
    return "\n".join(lines)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def markdown_details(summary: dict[str, Any]) -> str:
    """Physical success split by psi at the grasp, and the paired tests, as Markdown."""
    delta = summary["config"].get("delta")
    lines = [
        "Physical success over all targets and over the achievable ones (some view shows the "
        "target with psi > delta and the privileged oracle can grasp it):",
        "",
        "| policy | detector | planner | all targets | achievable targets |",
        "|---|---|---|---:|---:|",
    ]
    executed = [r for r in summary["rows"] if r["trials"] and r["planner"] != NO_PLANNER]
    for r in executed:
        a = r.get("achievable") or {"rate": None, "successes": 0, "trials": 0}
        lines.append(
            f"| {r['policy']} | {r['detector']} | {r['planner']} | "
            f"{_pct(r['physical_success'])} ({round(r['physical_success'] * r['trials'])} / "
            f"{r['trials']}) | {_pct(a['rate'])} ({a['successes']} / {a['trials']}) |"
        )
    lines += [
        "",
        f"Physical success by the target's psi at the grasp (delta {delta}):",
        "",
        "| policy | detector | planner | psi > delta: success / trials | psi <= delta: success / trials "
        "| collision aborts | neighbour displacement mean / p90 [mm] | successes with passengers |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in executed:
        hi, lo = r["by_psi"]["above_delta"], r["by_psi"]["at_or_below_delta"]
        d = r.get("disturbance_mm") or {}
        moved = "-" if d.get("mean") is None else f"{d['mean']:.1f} / {d['p90']:.1f}"
        lines.append(
            f"| {r['policy']} | {r['detector']} | {r['planner']} | "
            f"{_pct(hi['rate'])} ({hi['successes']} / {hi['trials']}) | "
            f"{_pct(lo['rate'])} ({lo['successes']} / {lo['trials']}) | "
            f"{r.get('collision_aborts', 0)} | {moved} | {r.get('with_passengers', 0)} |"
        )
    if summary.get("errors"):
        lines += [
            "",
            f"Trials that did not run to an outcome ({len(summary['errors'])}; rerun on resume):",
            "",
        ]
        lines += [
            f"- `{e['key']}`: {e['error'].splitlines()[0] if e['error'] else ''}"
            for e in summary["errors"][:20]
        ]
    for key, what in (("paired", "physical"), ("paired_viewpoint", "viewpoint")):
        if not summary.get(key):
            continue
        lines += [
            "",
            f"Paired comparisons on the same trials (McNemar's exact test on {what} success):",
            "",
            "| a | b | trials | a successes | b successes | only a | only b | p |",
            "|---|---|---:|---:|---:|---:|---:|---:|",
        ]
        for t in summary[key]:
            lines.append(
                f"| {t['a']} | {t['b']} | {t['trials']} | {t['a_success']} | {t['b_success']} | "
                f"{t['a_only']} | {t['b_only']} | {t['mcnemar_p']:.3g} |"
            )
    return "\n".join(lines)


def write_summary(out: Path, summary: dict[str, Any]) -> tuple[Path, Path, Path]:
    """summary.json, summary.md and success.png in ``out``."""
    out = Path(out)
    j = io.atomic_write_json(out / "summary.json", summary)
    cfg = summary["config"]
    md = "\n".join(
        [
            f"# redsim bench: {cfg.get('task')}",
            "",
            f"commit `{summary['commit']}`; views: {cfg.get('views')}; {cfg.get('trials')} trials per row; "
            f"delta {cfg.get('delta')}.",
            "",
            markdown_table(summary),
            "",
            markdown_details(summary),
            "",
            "Viewpoint success: the policy grasped at psi > delta (the paper's simulation metric). "
            "Physical success: the target was lifted and held (the end-to-end metric).",
            "",
            *_video_links(out, summary),
        ]
    )
    m = io.atomic_write_text(out / "summary.md", md)
    png = out / "success.png"
    ok, buf = cv2.imencode(".png", cv2.cvtColor(success_chart(summary), cv2.COLOR_RGB2BGR))
    if ok:
        io.atomic_write_bytes(png, buf.tobytes())
    return j, m, png


def _video_links(out: Path, summary: dict[str, Any]) -> list[str]:
    """Markdown list of the run's trial videos (``redsim bench --video``), with outcomes."""
    folder = out / "videos"
    if not folder.is_dir():
        return []
    files = sorted(p.name for p in folder.glob("*.mp4"))
    if not files:
        return []
    outcome: dict[str, dict[str, Any]] = {}
    records = out / "trials.jsonl"
    if records.is_file():
        for line in records.read_text().splitlines():
            try:
                r = json.loads(line)
                outcome[str(r["key"]).replace("/", "__") + ".mp4"] = r
            except (ValueError, KeyError, TypeError):
                continue
    lines = ["## Trial videos", ""]
    for name in files:
        r = outcome.get(name)
        what = ("success" if r["physical_success"] else r["failure"]) if r else ""
        lines.append(f"- [{name}](videos/{name}){f': {what}' if what else ''}")
    return [*lines, ""]


def success_chart(summary: dict[str, Any], width: int = 900, row_h: int = 56) -> np.ndarray:
    """Horizontal bars of viewpoint and physical success with 95 % intervals (RGB image)."""
    rows = [r for r in summary["rows"] if r["trials"]]
    left, right, top = 260, 40, 50
    h = top + row_h * max(1, len(rows)) + 40
    img = np.full((h, width, 3), 255, dtype=np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(
        img,
        f"{summary['config'].get('task', '')}: success rate (95 % Wilson interval)",
        (10, 28),
        font,
        0.6,
        (20, 20, 20),
        1,
        cv2.LINE_AA,
    )
    span = width - left - right

    def x(p: float) -> int:
        return int(left + p * span)

    for tick in range(0, 11, 2):
        xx = x(tick / 10)
        cv2.line(img, (xx, top - 5), (xx, h - 35), (225, 225, 225), 1)
        cv2.putText(
            img, f"{tick * 10}%", (xx - 14, h - 15), font, 0.4, (90, 90, 90), 1, cv2.LINE_AA
        )
    colours = {"viewpoint": (120, 170, 230), "physical": (40, 110, 40)}
    for i, r in enumerate(rows):
        y = top + i * row_h
        label = f"{r['policy']} / {r['detector']} / {r['planner']}"
        cv2.putText(img, label[:34], (10, y + 30), font, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
        kinds = ("viewpoint",) if r["planner"] == NO_PLANNER else ("viewpoint", "physical")
        for j, kind in enumerate(kinds):
            p = r[f"{kind}_success"]
            yy = y + 8 + j * 22
            cv2.rectangle(img, (left, yy), (x(p), yy + 16), colours[kind], -1)
            end, start = p, p
            if f"{kind}_success_ci95" in r:
                lo, hi = r[f"{kind}_success_ci95"]
                cv2.line(img, (x(lo), yy + 8), (x(hi), yy + 8), (0, 0, 0), 1)
                cv2.line(img, (x(lo), yy + 3), (x(lo), yy + 13), (0, 0, 0), 1)
                cv2.line(img, (x(hi), yy + 3), (x(hi), yy + 13), (0, 0, 0), 1)
                end, start = max(p, hi), min(p, lo)
            text = f"{kind} {100 * p:.0f}%"
            tw = cv2.getTextSize(text, font, 0.4, 1)[0][0]
            at, colour = x(end) + 6, (40, 40, 40)  # past the whisker
            if at + tw > width - 4 and x(start) - 6 - tw >= left + 2:
                at, colour = x(start) - 6 - tw, (255, 255, 255)  # inside the bar, before it
            at = min(at, width - 4 - tw)
            cv2.putText(img, text, (at, yy + 13), font, 0.4, colour, 1, cv2.LINE_AA)
    return img
