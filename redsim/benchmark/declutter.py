"""``redsim declutter``: declutter rounds per planner and seed, resumable, with a summary.

Each (planner, seed, round) is one item on the backend (local pool or Ray); finished
rounds are appended to ``OUT/rounds.jsonl`` (one fsynced line each) and skipped on
resume. The summary gives, per planner, the grasp success rate (successes / attempts
of each seed's rounds) and the declutter rate (mean share of the placed objects
removed by grasps), as mean +- std over the seeds, like VGN and GIGA report them.
"""

from __future__ import annotations

import traceback
from pathlib import Path
from typing import Any

import numpy as np

from redsim import io, provenance
from redsim.episode.declutter import DeclutterConfig, run_round
from redsim.episode.tasks import load_task
from redsim.errors import InvalidValueError, RedsimError
from redsim.grasping import PLANNERS
from redsim.parallel import Backend, LocalBackend

ROUNDS = "rounds.jsonl"


def _key(planner: str, seed: int, round_index: int) -> str:
    return f"{planner}/{seed:02d}/{round_index:03d}"


def _run_item(item: tuple[str, str, int, int]) -> dict[str, Any]:
    task_name, planner, seed, round_index = item
    config = DeclutterConfig.from_task(load_task(task_name))
    try:
        rec = run_round(config, planner, seed, round_index)
    except Exception as exc:  # one round's bug must not lose the others
        rec = {"error": f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}"}
    return {"key": _key(planner, seed, round_index), "task": task_name, **rec}


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per planner: grasp success and declutter rates, mean and std over the seeds."""
    rows = []
    for planner in sorted({r["planner"] for r in records if "planner" in r}):
        per_seed = []
        for seed in sorted({r["seed"] for r in records if r.get("planner") == planner}):
            rs = [r for r in records if r.get("planner") == planner and r["seed"] == seed]
            attempts = sum(len(r["attempts"]) for r in rs)
            successes = sum(r["successes"] for r in rs)
            per_seed.append(
                (
                    successes / attempts if attempts else 0.0,
                    float(np.mean([r["declutter_rate"] for r in rs])),
                    len(rs),
                    attempts,
                )
            )
        gs = np.array([p[0] for p in per_seed])
        dr = np.array([p[1] for p in per_seed])
        rows.append(
            {
                "planner": planner,
                "seeds": len(per_seed),
                "rounds": int(sum(p[2] for p in per_seed)),
                "attempts": int(sum(p[3] for p in per_seed)),
                "grasp_success_mean": float(gs.mean()),
                "grasp_success_std": float(gs.std(ddof=1)) if len(gs) > 1 else 0.0,
                "declutter_mean": float(dr.mean()),
                "declutter_std": float(dr.std(ddof=1)) if len(dr) > 1 else 0.0,
            }
        )
    return {"rows": rows}


def markdown_table(summary: dict[str, Any]) -> str:
    lines = [
        "| planner | seeds | rounds | grasps | grasp success % (mean +- std) | declutter % (mean +- std) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in summary["rows"]:
        lines.append(
            f"| {r['planner']} | {r['seeds']} | {r['rounds']} | {r['attempts']} | "
            f"{100 * r['grasp_success_mean']:.1f} +- {100 * r['grasp_success_std']:.1f} | "
            f"{100 * r['declutter_mean']:.1f} +- {100 * r['declutter_std']:.1f} |"
        )
    return "\n".join(lines)


def run_declutter(
    task: str,
    planners: tuple[str, ...],
    seeds: int,
    rounds: int,
    out: str | Path,
    *,
    workers: int = 1,
    backend: Backend | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) ``rounds`` rounds per seed and planner of a declutter task."""
    spec = load_task(task)
    DeclutterConfig.from_task(spec)  # a declutter task, or one clear error
    if spec.scenes.layout not in ("packed", "pile"):
        raise InvalidValueError(f"task {spec.name} is not a declutter task (layout packed or pile)")
    for p in planners:
        PLANNERS.factory(p)
    if not (1 <= seeds <= 100 and 1 <= rounds <= 10_000):
        raise InvalidValueError("seeds must be in 1..100 and rounds in 1..10000")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / ROUNDS
    from redsim.benchmark.runner import _append, read_records

    done = {r["key"]: r for r in read_records(path) if "error" not in r} if path.is_file() else {}
    items = [
        (task, p, s, k)
        for p in planners
        for s in range(seeds)
        for k in range(rounds)
        if _key(p, s, k) not in done
    ]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(planners) * seeds * rounds, initial=len(done), unit="round")
    errors = []
    with open(path, "ab") as fh:
        for rec in (backend or LocalBackend(workers)).map(_run_item, items):
            _append(fh, rec)
            if "error" in rec:
                errors.append(rec)
            else:
                done[rec["key"]] = rec
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    wanted = {_key(p, s, k) for p in planners for s in range(seeds) for k in range(rounds)}
    summary = {
        "task": spec.name,
        "config": {"planners": list(planners), "seeds": seeds, "rounds": rounds},
        "commit": provenance.git_commit(),
        **summarize([done[k] for k in sorted(wanted) if k in done]),
        "errors": [{"key": e["key"], "error": e["error"]} for e in errors],
    }
    io.atomic_write_json(out / "summary.json", summary)
    io.atomic_write_text(
        out / "summary.md",
        f"# redsim declutter: {spec.name}\n\ncommit `{summary['commit']}`; {seeds} seeds x "
        f"{rounds} rounds per planner.\n\n{markdown_table(summary)}\n",
    )
    if errors:
        raise RedsimError(
            f"{len(errors)} round(s) failed with an error; first: {errors[0]['error']}"
        )
    return summary


__all__ = ["ROUNDS", "markdown_table", "run_declutter", "summarize"]
