"""Summaries of trial records: success rates with Wilson intervals, failures, stage times.

``summary.json`` keeps this shape for other tools: top level ``config``, ``commit``,
``rows``; each row ``policy``, ``detector``, ``planner``, ``trials``,
``viewpoint_success``, ``physical_success`` (fractions in [0, 1]),
``physical_success_ci95`` ([low, high]), ``mean_views``, ``failures``
(reason -> count), ``stage_seconds`` (stage -> mean wall seconds); rows also carry
``viewpoint_success_ci95`` and ``mean_psi_grasp``.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from redsim import io


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a binomial proportion."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(
    records: Iterable[dict[str, Any]], config: dict[str, Any], commit: str
) -> dict[str, Any]:
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for rec in records:
        s = rec["spec"]
        groups[(s["policy"], s["detector"], s["planner"])].append(rec)
    rows = []
    for (policy, detector, planner), recs in sorted(groups.items()):
        n = len(recs)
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
            }
        )
    return {"config": config, "commit": commit, "rows": rows}


def markdown_table(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (one row per policy x detector x planner)."""
    lines = [
        "| policy | detector | planner | trials | viewpoint success | physical success (95 % CI) | mean views | failures | s/trial |",
        "|---|---|---|---:|---:|---:|---:|---|---:|",
    ]
    for r in summary["rows"]:
        lo, hi = r["physical_success_ci95"]
        fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items()) or "-"
        lines.append(
            f"| {r['policy']} | {r['detector']} | {r['planner']} | {r['trials']} | "
            f"{100 * r['viewpoint_success']:.0f} % | {100 * r['physical_success']:.0f} % "
            f"[{100 * lo:.0f}, {100 * hi:.0f}] | {r['mean_views']:.1f} | {fails} | "
            f"{r['stage_seconds'].get('total', float('nan')):.1f} |"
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
            "Viewpoint success: the policy grasped at psi > delta (the paper's simulation metric). "
            "Physical success: the target was lifted and held (the end-to-end metric).",
            "",
        ]
    )
    m = io.atomic_write_text(out / "summary.md", md)
    png = out / "success.png"
    ok, buf = cv2.imencode(".png", cv2.cvtColor(success_chart(summary), cv2.COLOR_RGB2BGR))
    if ok:
        io.atomic_write_bytes(png, buf.tobytes())
    return j, m, png


def success_chart(summary: dict[str, Any], width: int = 900, row_h: int = 56) -> np.ndarray:
    """Horizontal bars of viewpoint and physical success with 95 % intervals (RGB image)."""
    rows = summary["rows"]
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
        for j, kind in enumerate(("viewpoint", "physical")):
            p = r[f"{kind}_success"]
            yy = y + 8 + j * 22
            cv2.rectangle(img, (left, yy), (x(p), yy + 16), colours[kind], -1)
            if f"{kind}_success_ci95" in r:
                lo, hi = r[f"{kind}_success_ci95"]
                cv2.line(img, (x(lo), yy + 8), (x(hi), yy + 8), (0, 0, 0), 1)
                cv2.line(img, (x(lo), yy + 3), (x(lo), yy + 13), (0, 0, 0), 1)
                cv2.line(img, (x(hi), yy + 3), (x(hi), yy + 13), (0, 0, 0), 1)
            cv2.putText(
                img,
                f"{kind} {100 * p:.0f}%",
                (x(p) + 6, yy + 13),
                font,
                0.4,
                (40, 40, 40),
                1,
                cv2.LINE_AA,
            )
    return img
