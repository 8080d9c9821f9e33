"""Are sampled scenes at rest? Drift of the rebuilt scenes with the robot standing still.

Usage: python benchmarks/bench_scene_rest.py [--scenes 50] [--seconds 8] [--workers 2]
           [--label NAME] [--no-write]

For ``--scenes`` red_clutter scene slots (the benchmark's own seeds, resampled with
derived seeds exactly as trials do), the scene is rebuilt as a trial rebuilds it (the
world, the UR5e held at ``home`` by its PID, the objects at their saved poses, zero
velocity) and simulated for ``--seconds``; the largest displacement of any object on
the turntable is recorded. Also recorded: the sampling time, and how many placement
seeds each slot needed (a scene that does not come to rest is resampled).
Goal (issue 11): no scene drifts more than 5 mm in 8 s.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any


def measure(slot: int, seconds: float) -> dict[str, Any]:
    import numpy as np

    from redsim.control.physics import ScenePhysics
    from redsim.episode import scenes
    from redsim.episode.tasks import load_task

    task = load_task("red_clutter")
    t0 = time.perf_counter()
    seed, names = scenes.scene_seed(task, slot), scenes.scene_objects(task, slot)
    try:
        from redsim.scene.sampling import sample_scene_with_retries
    except ImportError:  # the first sampler (before commit fb5b445): count the seeds it tries
        attempts: list[int] = []
        orig = scenes.sample_scene

        def counting(s: int, **kw: Any) -> Any:
            attempts.append(s)
            return orig(s, **kw)

        scenes.sample_scene = counting
        try:
            sc = scenes.sample_with_retries(seed, names)
        finally:
            scenes.sample_scene = orig
        tried = len(attempts)
    else:
        sc = sample_scene_with_retries(seed, names=names)
        tried = int(sc.info["placement_attempt"]) + 1
    sample_s = time.perf_counter() - t0
    physics = ScenePhysics.from_scene(sc)
    start = physics.object_poses_on_turntable()[:, :3, 3]
    drift = []
    steps = round(1.0 / physics.timestep_s)
    for _ in range(round(seconds)):
        physics.run(steps=steps)
        now = physics.object_poses_on_turntable()[:, :3, 3]
        drift.append(float(np.linalg.norm(now - start, axis=1).max()))
    return {
        "slot": slot,
        "objects": len(sc.objects),
        "seeds_tried": tried,
        "sample_s": sample_s,
        "drift_mm": [d * 1000 for d in drift],
        "max_drift_mm": max(drift) * 1000,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--label", default="current sampler")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import git_commit, machine, write_section

    t0 = time.perf_counter()
    with cf.ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
        rows = list(pool.map(measure, range(args.scenes), [args.seconds] * args.scenes))
    wall = time.perf_counter() - t0
    drifts = sorted(r["max_drift_mm"] for r in rows)
    over5 = sum(d > 5 for d in drifts)
    over20 = sum(d > 20 for d in drifts)
    resampled = sum(r["seeds_tried"] > 1 for r in rows)
    mean_sample = sum(r["sample_s"] for r in rows) / len(rows)
    line = (
        f"| {args.label} | {len(rows)} | {over5} | {over20} | {drifts[len(drifts) // 2]:.2f} | "
        f"{drifts[-1]:.1f} | {resampled} | {mean_sample:.1f} |"
    )
    print(line)
    if args.no_write:
        return
    md = "\n".join(
        [
            "## Scenes at rest (`benchmarks/bench_scene_rest.py`)",
            "",
            f"Machine: {machine()['cpu']}, {args.workers} workers; commit `{git_commit()}`, "
            f"{machine()['date']}. red_clutter slots 0..{args.scenes - 1}, each rebuilt as a "
            f"trial rebuilds it and simulated {args.seconds:g} s with the robot held still; "
            f"drift = the largest displacement of an object on the turntable. {wall:.0f} s of wall time.",
            "",
            "| sampler | scenes | drift > 5 mm | drift > 20 mm | median drift [mm] | max drift [mm] "
            "| slots resampled | sampling time per scene [s] |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
            line,
        ]
    )
    write_section(
        "scene_rest",
        md,
        {"machine": machine(), "commit": git_commit(), "args": vars(args), "rows": rows},
    )


if __name__ == "__main__":
    main()
