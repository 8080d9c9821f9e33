"""Physical check of the ``gpd`` and ``baseline`` planners: one object alone, one view, one grasp.

Usage: python benchmarks/physical_check_gpd.py [--seeds 5] [--workers 2]
                                               [--planners gpd,baseline] [--objects cube,cola]
                                               [--weights FILE] [--no-write]

Trial ``k`` of object ``name`` samples the single-object scene
``scene.sample_scene(k, names=[name])`` (settled by physics), renders it at
480 x 640 from the RED viewpoint at elevation 50 deg and a seeded azimuth (a
multiple of 10 deg drawn from ``(k, class id)``), unprojects the depth, takes the
target's modal mask as the ROI and plans with the planner (seed ``k``). The best
grasp is executed with the issue-4 executor: in rank order (at most 5 grasps) and,
as in the benchmark trials, with the turntable first turned so the viewpoint's
azimuth faces the robot, then a quarter and a half turn away, the first grasp
whose whole motion the IK reaches runs, once. Success is the executor's: the
target ends at least 10 cm up, touching both fingers, after the 2 s hold.
The goal of issue 5 is at least 80 % for ``gpd``.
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
ELEVATION_DEG = 50.0
MAX_GRASPS = 5


def _init_worker(
    planners: tuple[str, ...], weights: str | None, samples: int | None = None
) -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)
    from redsim.control.ik import IKSolver
    from redsim.grasping.base import make_planner

    _STATE["ik"] = IKSolver()
    kwargs: dict[str, Any] = {}
    if weights:
        kwargs["weights"] = weights
    if samples:
        import dataclasses

        from redsim.grasping.candidates import CandidateConfig
        from redsim.grasping.gpd import GPDConfig

        kwargs["config"] = GPDConfig(
            candidates=dataclasses.replace(CandidateConfig(), num_samples=samples)
        )
    _STATE["planners"] = {
        p: make_planner(p, **kwargs) if (p == "gpd" and kwargs) else make_planner(p)
        for p in planners
    }


def view_azimuth_deg(seed: int, class_id: int) -> float:
    """The seeded grid azimuth of trial ``seed`` for an object [deg]."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence([seed, class_id]))
    return float(10 * int(rng.integers(0, 36)))


def run_trial(name: str, seed: int, planner_name: str) -> dict[str, Any]:
    """One trial: scene, view, plan, execute; a JSON-serialisable record."""
    from redsim import geometry as geo
    from redsim import render, scene
    from redsim.assets import catalog
    from redsim.control.physics import ScenePhysics
    from redsim.episode.grasp import execute_ranked, grasp_turntable_angles
    from redsim.grasping.base import PlanRequest

    t0 = time.perf_counter()
    sc = scene.sample_scene(seed, names=[name])
    physics = ScenePhysics.from_scene(sc)
    vp = geo.Viewpoint(ELEVATION_DEG, view_azimuth_deg(seed, catalog.spec(name).class_id))
    with render.SceneRenderer(physics.scene_model, 480, 640) as renderer:
        view = renderer.render_viewpoint(physics.data, vp, rgb=False, amodal=False)
    assert view.depth_m is not None and view.modal is not None
    pts, rc = geo.unproject_depth(view.depth_m, view.intrinsics)
    roi = view.modal[rc[:, 0], rc[:, 1]] == 1
    result = _STATE["planners"][planner_name].plan(
        PlanRequest(points_cam=pts, world_T_cam=view.world_T_cam, roi=roi, seed=seed)
    )
    record: dict[str, Any] = {
        "object": name,
        "seed": seed,
        "planner": planner_name,
        "azimuth_deg": vp.azimuth_deg,
        "plan_s": result.seconds,
        "num_grasps": len(result.grasps),
        "top_score": result.grasps[0].score if result.grasps else None,
        "rank": None,
        "turn": None,
    }
    if not result.grasps:
        record.update(success=False, reason="no_grasp", detail=result.reason or "")
        record["trial_wall_s"] = time.perf_counter() - t0
        return record
    angles = grasp_turntable_angles(vp.index, float(physics.turntable_ctrl_range[1]))
    ranked = execute_ranked(
        physics,
        result.grasps,
        target=1,
        turntable_angles=angles,
        ik=_STATE["ik"],
        max_tries=MAX_GRASPS,
    )
    out = ranked.outcome
    record.update(success=out.success, reason=out.reason, detail=out.detail)
    if ranked.rank is not None:
        record.update(
            rank=ranked.rank,
            turn=angles.index(ranked.turntable_angle_rad),
            score=result.grasps[ranked.rank].score,
            lift_m=round(out.lift_height_m, 4),
            sim_s=round(out.sim_seconds, 3),
        )
    record["trial_wall_s"] = time.perf_counter() - t0
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--planners", default="gpd,baseline")
    parser.add_argument("--objects", default="", help="comma list (default: all 17)")
    parser.add_argument("--weights", default=None, help="GPD checkpoint (default: the shipped one)")
    parser.add_argument(
        "--samples", type=int, default=None, help="gpd's sampled points (default 500)"
    )
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    from redsim.assets import catalog

    names = [n for n in args.objects.split(",") if n] or list(catalog.OBJECT_NAMES)
    for n in names:
        catalog.spec(n)
    planners = tuple(p for p in args.planners.split(",") if p)
    jobs = [(n, k, p) for n in names for k in range(args.seeds) for p in planners]
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = []
    if args.workers <= 1:
        _init_worker(planners, args.weights, args.samples)
        records = [run_trial(*j) for j in jobs]
    else:
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(
            args.workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(planners, args.weights, args.samples),
        ) as pool:
            futures = [pool.submit(run_trial, *j) for j in jobs]
            for f in cf.as_completed(futures):
                r = f.result()
                records.append(r)
                print(
                    f"{r['planner']:>8} {r['object']:>15} seed {r['seed']}: "
                    f"{'ok' if r['success'] else r['reason']}",
                    flush=True,
                )
    wall = time.perf_counter() - t0
    order = {n: i for i, n in enumerate(names)}
    records.sort(key=lambda r: (order[r["object"]], r["seed"], planners.index(r["planner"])))

    by: dict[tuple[str, str], list[dict[str, Any]]] = collections.defaultdict(list)
    for r in records:
        by[(r["planner"], r["object"])].append(r)
    entries = catalog.load_catalog()
    info = machine()
    commit = git_commit()
    weights_note = args.weights or "the shipped `redsim/grasping/weights/gpd_lenet.pt`"
    lines = [
        "## GPD physical check, one object alone (`benchmarks/physical_check_gpd.py"
        + (f" --samples {args.samples}" if args.samples else "")
        + "`)",
        "",
        f"{args.seeds} seeded trials per object and planner: scene seed = trial index, one "
        f"480 x 640 view at elevation {ELEVATION_DEG:g} deg and a seeded grid azimuth, the target's "
        f"modal mask as ROI; one execution per trial: the best of the first {MAX_GRASPS} grasps the "
        "IK reaches (turntable facing the view first). Success: the target ends >= 10 cm up, "
        "touching both fingers, after the 2 s hold. GPD weights: " + weights_note + ".",
        f"Machine: {info['cpu']}, {args.workers} worker processes, MuJoCo {info['mujoco']}; "
        f"commit `{commit}`, {info['date']}; {wall:.0f} s wall in all.",
        "",
        "| id | object | " + " | ".join(f"{p} success | {p} failures" for p in planners) + " |",
        "|---:|---|" + "---:|---|" * len(planners),
    ]
    totals = {p: 0 for p in planners}
    for n in names:
        cells = []
        for p in planners:
            rs = by[(p, n)]
            ok = sum(r["success"] for r in rs)
            totals[p] += ok
            fails = collections.Counter(r["reason"] for r in rs if not r["success"])
            cells.append(f"{ok}/{len(rs)}")
            cells.append(", ".join(f"{k} x{v}" for k, v in sorted(fails.items())) or "-")
        lines.append(f"| {entries[n].class_id} | `{n}` | " + " | ".join(cells) + " |")
    n_trials = len(names) * args.seeds
    lines.append("")
    for p in planners:
        rate = 100 * totals[p] / max(1, n_trials)
        plan_s = sorted(r["plan_s"] for r in records if r["planner"] == p)
        med = plan_s[len(plan_s) // 2] if plan_s else float("nan")
        goal = (
            f" (goal >= 80 %: **{'reached' if rate >= 80 else 'not reached'}**)"
            if p == "gpd"
            else ""
        )
        lines.append(
            f"- `{p}`: **{totals[p]}/{n_trials}** ({rate:.1f} %){goal}; median planning time "
            f"{med * 1000:.0f} ms per view (in a worker process, machine shared)."
        )
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            f"gpd_physical_check_samples{args.samples}" if args.samples else "gpd_physical_check",
            markdown,
            {"machine": info, "commit": commit, "config": vars(args), "trials": records},
        )


if __name__ == "__main__":
    main()
