"""Oracle grasps on each of the 17 objects alone on the turntable, seeded trials.

Usage: python benchmarks/validate_oracle.py [--trials 10] [--workers 2] [--shake]
                                            [--first-seed 0] [--objects cube,cola] [--no-write]

Trial ``k`` of object ``name`` samples the single-object scene
``scene.sample_scene(k, names=[name])`` (settled by physics), plans with the
``oracle`` planner (seed ``k``), and executes the first grasp whose whole motion
the IK can reach (:func:`redsim.episode.grasp.execute_ranked`): one
physical execution per trial, judged at the end of the 2 s hold. Trials are
independent and each is a pure function of (object, seed), so the table is the
same for any ``--workers``. The goal of issue 4 is at least 95 % per object.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures as cf
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

_STATE: dict[str, Any] = {}


def _init_worker() -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from redsim.control.ik import IKSolver
    from redsim.grasping.oracle import OraclePlanner

    _STATE["ik"] = IKSolver()
    # the planner class itself: make_planner() would import every registered planner module
    _STATE["planner"] = OraclePlanner()


def run_trial(name: str, seed: int, shake: bool) -> dict[str, Any]:
    """One trial: sample the scene, plan, execute; a JSON-serialisable record."""

    from redsim import scene
    from redsim.control.executor import ExecutionSettings
    from redsim.control.physics import ScenePhysics
    from redsim.episode.grasp import execute_ranked
    from redsim.grasping.base import PlanRequest

    if not _STATE:
        _init_worker()
    t0 = time.perf_counter()
    sc = scene.sample_scene(seed, names=[name])
    physics = ScenePhysics.from_scene(sc)
    request = PlanRequest.without_view(physics.scene_model, physics.data, 1, seed)
    result = _STATE["planner"].plan(request)
    record: dict[str, Any] = {
        "object": name,
        "seed": seed,
        "plan_s": result.seconds,
        "num_grasps": len(result.grasps),
    }
    if not result.grasps:
        record.update(success=False, reason="no_grasp", detail=result.reason or "", rank=None,
                      kind=None, lift_m=0.0, sim_s=0.0, exec_wall_s=0.0)  # fmt: skip
    else:
        ranked = execute_ranked(
            physics,
            result.grasps,
            target=1,
            settings=ExecutionSettings(shake=shake),
            ik=_STATE["ik"],
        )
        idx, out = ranked.rank, ranked.outcome
        kind = result.grasps[idx].info.get("kind") if idx is not None else None
        record.update(
            success=out.success,
            reason=out.reason,
            detail=out.detail,
            rank=idx,
            kind=kind,
            lift_m=round(out.lift_height_m, 4),
            sim_s=round(out.sim_seconds, 3),
            exec_wall_s=out.wall_seconds,
        )
    record["trial_wall_s"] = time.perf_counter() - t0
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--first-seed", type=int, default=0, help="scene seed of the first trial")
    parser.add_argument("--objects", type=str, default="", help="comma list (default: all 17)")
    parser.add_argument("--shake", action="store_true", help="shake the wrist during the hold")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    from redsim.assets import catalog

    names = [n for n in args.objects.split(",") if n] or list(catalog.OBJECT_NAMES)
    for n in names:
        catalog.spec(n)
    seeds = range(args.first_seed, args.first_seed + args.trials)
    jobs = [(n, k) for n in names for k in seeds]
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = []
    if args.workers <= 1:
        records = [run_trial(n, k, args.shake) for n, k in jobs]
    else:
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(args.workers, mp_context=ctx, initializer=_init_worker) as pool:
            futures = [pool.submit(run_trial, n, k, args.shake) for n, k in jobs]
            for f in cf.as_completed(futures):
                r = f.result()
                records.append(r)
                print(
                    f"{r['object']:>15} seed {r['seed']}: {'ok' if r['success'] else r['reason']}",
                    flush=True,
                )
    wall = time.perf_counter() - t0
    order = {n: i for i, n in enumerate(names)}
    records.sort(key=lambda r: (order[r["object"]], r["seed"]))

    by_obj: dict[str, list[dict[str, Any]]] = collections.defaultdict(list)
    for r in records:
        by_obj[r["object"]].append(r)
    entries = catalog.load_catalog()
    mode = "with a wrist shake during the hold" if args.shake else "still hold"
    info = machine()
    commit = git_commit()
    lines = [
        f"## Oracle grasps, one object alone on the turntable (`benchmarks/validate_oracle.py"
        f"{' --shake' if args.shake else ''}`)",
        "",
        f"{args.trials} seeded trials per object (scene seeds {seeds.start}..{seeds.stop - 1}), {mode}; one execution "
        "per trial: the first oracle grasp the IK reaches. Success: the target ends >= 10 cm above "
        "its start, touching both fingers, nothing else lifted, after the 2 s hold.",
        f"Machine: {info['cpu']}, {args.workers} worker processes, MuJoCo {info['mujoco']}; "
        f"commit `{commit}`, {info['date']}; {wall:.0f} s wall in all.",
        "",
        "| id | object | success | rate | grasp (top/side) | failures | seeds that failed |",
        "|---:|---|---:|---:|---|---|---|",
    ]
    total = 0
    for n in names:
        rs = by_obj[n]
        ok = sum(r["success"] for r in rs)
        total += ok
        kinds = collections.Counter(r["kind"] for r in rs if r["kind"])
        fails = collections.Counter(r["reason"] for r in rs if not r["success"])
        failed = [str(r["seed"]) for r in rs if not r["success"]]
        lines.append(
            f"| {entries[n].class_id} | `{n}` | {ok}/{len(rs)} | {100 * ok / len(rs):.0f} % | "
            f"{kinds.get('top', 0)}/{kinds.get('side', 0)} | "
            f"{', '.join(f'{k} x{v}' for k, v in sorted(fails.items())) or '-'} | "
            f"{', '.join(failed) or '-'} |"
        )
    below = [n for n in names if sum(r["success"] for r in by_obj[n]) < 0.95 * len(by_obj[n])]
    lines += [
        "",
        f"Overall: **{total}/{len(records)}** ({100 * total / max(1, len(records)):.1f} %). "
        f"Objects below the 95 % goal: {', '.join(f'`{n}`' for n in below) or 'none'}.",
    ]
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            ("oracle_validation_shake" if args.shake else "oracle_validation")
            + (f"_from{args.first_seed}" if args.first_seed else ""),
            markdown,
            {"machine": info, "commit": commit, "config": vars(args), "trials": records},
        )


if __name__ == "__main__":
    main()
