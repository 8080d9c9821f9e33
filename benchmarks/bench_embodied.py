"""Throughput of the Real Embodied Simulator and the viewpoint MDP on a generated dataset.

Usage: python benchmarks/bench_embodied.py [--data DIR] [--scenes 4] [--workers 2]

Generates (or reuses) a 480 x 640 dataset, then measures, in one process:
environment steps per second of the dm_env ``ViewpointEnv`` and of the
``BatchedViewpointEnv`` at several batch sizes, with 1024-point observations (and
the paper's 3000), against two versions of what the released code does on every step:

* **baseline**: a vectorised NumPy port of the released per-step path, on the
  dataset exported to the released RED layout: read the view's ``vis_demo.json``,
  ``cv2.imread`` its class mask, ``np.load`` its depth, unproject every 3rd pixel,
  drop zero depth, sample the points without replacement and flag the target's;
* **naive**: the same in a Python double loop over the pixels (kept for the record:
  it is what a first port looks like, not a fair baseline).

Ratios are against the baseline at the same number of points. Goals: >= 20,000
steps/s in one process at 1024 points; single env >= 30x, batched at 3000 points
>= 100x the baseline (issue 15).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data", type=Path, default=None, help="dataset folder (generated if missing)"
    )
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import cv2
    import numpy as np
    from _common import git_commit, machine, write_section

    from redsim import geometry as geo
    from redsim import paths
    from redsim.dataset import generate as gen
    from redsim.dataset.readers import RedsimReader
    from redsim.envs import BatchedViewpointEnv, ViewpointEnv, ViewpointTaskConfig
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.observation import ObservationConfig

    root = args.data or paths.data_dir() / "bench" / f"red_{args.scenes}x480x640"
    config = gen.GenerateConfig(scenes=args.scenes, seed=2020, height=480, width=640)
    t0 = time.perf_counter()
    report = gen.generate(root, config, workers=args.workers, progress=True)
    gen_s = time.perf_counter() - t0
    size = sum(p.stat().st_size for p in (root / "scenes").rglob("*") if p.is_file())
    rng = np.random.default_rng(0)

    def rate(fn, unit_count: int) -> float:  # type: ignore[no-untyped-def]
        fn()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < args.seconds:
            fn()
            n += 1
        return n * unit_count / (time.perf_counter() - t0)

    results: dict[str, float] = {}
    t0 = time.perf_counter()
    sim = EmbodiedSimulator(root, ObservationConfig(num_points=1024))
    cache_s = time.perf_counter() - t0
    task = ViewpointTaskConfig(split="all")
    single = ViewpointEnv(sim, task, seed=0)
    single.reset()
    results["dm_env ViewpointEnv (B = 1)"] = rate(lambda: single.step(int(rng.integers(0, 4))), 1)
    for b in (16, 64, 256, 1024):
        env = BatchedViewpointEnv(sim, task, batch_size=b, seed=0)
        env.reset()
        results[f"BatchedViewpointEnv B = {b}"] = rate(
            lambda env=env, b=b: env.step(rng.integers(0, 5, b)), b
        )
    fresh = EmbodiedSimulator(root, ObservationConfig(num_points=1024, sampling="fresh"))
    for b in (64, 256):
        env = BatchedViewpointEnv(fresh, task, batch_size=b, seed=0)
        env.reset()
        results[f"BatchedViewpointEnv B = {b}, fresh points"] = rate(
            lambda env=env, b=b: env.step(rng.integers(0, 5, b)), b
        )
    sim3000 = EmbodiedSimulator(root, ObservationConfig(num_points=3000))
    env = BatchedViewpointEnv(sim3000, task, batch_size=256, seed=0)
    env.reset()
    results["BatchedViewpointEnv B = 256, 3000 points"] = rate(
        lambda: env.step(rng.integers(0, 5, 256)), 256
    )

    # ---- baselines: the released code's per-step work, on the released layout
    import json

    from redsim.dataset.export import export
    from redsim.dataset.readers import red_view_paths

    reader = RedsimReader(root)
    k = reader.intrinsics
    red_root = root.parent / f"{root.name}_red_original"
    if not (red_root / "redsim_export.json").is_file():
        export(root, red_root, layout="red-original", progress=False)
    group = sorted(red_root.glob("Group_*_a/*/RGB"))[0].parent  # the first scene folder
    info0 = reader.scene_info(reader.scene_ids[0])
    target_class = int(info0.class_ids[0])
    rows, cols = np.mgrid[0 : k.height : 3, 0 : k.width : 3]

    def released_vectorised(num_points: int) -> None:
        paths_v = red_view_paths(group, int(rng.integers(0, geo.NUM_VIEWPOINTS)))
        json.loads(paths_v["visibility"].read_text())
        mask = cv2.imread(str(paths_v["modal"]), cv2.IMREAD_UNCHANGED)
        depth = np.load(paths_v["depth"])
        z = depth[rows, cols].astype(np.float32) / 1000.0
        ok = z > 0
        z, r, c = z[ok], rows[ok], cols[ok]
        cloud = np.stack(
            [(c - k.cx) * z / k.fx, (r - k.cy) * z / k.fy, z,
             np.where(mask[r, c] == target_class, 1.0, -1.0)], axis=1,
        ).astype(np.float32)  # fmt: skip
        cloud[rng.choice(len(cloud), num_points, replace=False)]

    def released_naive() -> None:
        paths_v = red_view_paths(group, int(rng.integers(0, geo.NUM_VIEWPOINTS)))
        json.loads(paths_v["visibility"].read_text())
        mask = cv2.imread(str(paths_v["modal"]), cv2.IMREAD_UNCHANGED)
        depth = np.load(paths_v["depth"])
        pts = []
        for r in range(0, k.height, 3):
            for c in range(0, k.width, 3):
                z = depth[r, c] / 1000.0
                if z > 0:
                    pts.append(
                        ((c - k.cx) * z / k.fx, (r - k.cy) * z / k.fy, z,
                         1.0 if mask[r, c] == target_class else -1.0)
                    )  # fmt: skip
        cloud = np.asarray(pts, dtype=np.float32)
        cloud[rng.choice(len(cloud), 1024, replace=False)]

    baseline = {n: rate(lambda n=n: released_vectorised(n), 1) for n in (1024, 3000)}
    naive = rate(released_naive, 1)
    best = max(v for key, v in results.items() if "3000" not in key)
    best_fresh = max(v for key, v in results.items() if "fresh" in key)
    info = machine()
    commit = git_commit()
    lines = [
        "## Real Embodied Simulator (`benchmarks/bench_embodied.py`)",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores, one process; commit `{commit}`, {info['date']}.",
        f"Dataset: {args.scenes} generated scenes at 480 x 640 ({report.scenes_written} generated in this run in "
        f"{gen_s:.0f} s with {args.workers} workers), {size / 1e6 / args.scenes:.0f} MB per scene on disk; "
        f"simulator cache built in {cache_s:.1f} s.",
        "",
        "| what | environment steps/s | vs the vectorised released path (same points) |",
        "|---|---:|---:|",
    ]
    for key, value in results.items():
        base = baseline[3000 if "3000" in key else 1024]
        lines.append(f"| {key} | {value:,.0f} | {value / base:,.1f}x |")
    lines += [
        f"| baseline: the released per-step path, vectorised NumPy, 1024 points | {baseline[1024]:,.0f} | 1x |",
        f"| baseline: the same, 3000 points | {baseline[3000]:,.0f} | 1x |",
        f"| naive: the released path in a Python pixel loop, 1024 points | {naive:,.1f} | {naive / baseline[1024]:.3f}x |",
    ]
    goal = "reached" if best >= 20000 else "not reached"
    single = results["dm_env ViewpointEnv (B = 1)"] / baseline[1024]
    batched3000 = results["BatchedViewpointEnv B = 256, 3000 points"] / baseline[3000]
    lines += [
        "",
        f"Goal (>= 20,000 steps/s in one process, 1024 points): **{goal}**, best {best:,.0f} steps/s.",
        f"Goals of issue 15 against the vectorised baseline: single env >= 30x: "
        f"**{'reached' if single >= 30 else 'not reached'}** ({single:.1f}x); batched at 3000 points "
        f">= 100x: **{'reached' if batched3000 >= 100 else 'not reached'}** ({batched3000:.1f}x).",
        f"Issue 13, fresh points on every step (drawn anew from all valid stride-3 pixels, "
        f'`sampling="fresh"`) >= 20,000 steps/s at 1024 points: '
        f"**{'reached' if best_fresh >= 20_000 else 'not reached'}**, best {best_fresh:,.0f} steps/s.",
        "Steps are random actions with auto-reset; each returns a fresh observation per environment. "
        "The baselines read the dataset exported to the released RED layout (`redsim dataset export "
        "--layout red-original`): JSON visibility, PNG class mask, `.npy` depth.",
    ]
    if report.scenes_written:
        per_view = gen_s / (report.scenes_written * geo.NUM_VIEWPOINTS)
        lines.append(
            f"Generation: {per_view * 1000:.0f} ms per view with {args.workers} workers (RGB, depth, modal, "
            f"amodal + occlusion, encoding, atomic writes); the full 173-scene dataset would take about "
            f"{173 * 180 * per_view / 3600:.1f} h and {173 * size / args.scenes / 1e9:.1f} GB."
        )
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            "embodied",
            markdown,
            {
                "machine": info,
                "commit": commit,
                "config": {k: str(v) for k, v in vars(args).items()},
                "steps_per_second": results,
                "baseline_steps_per_second": {str(n): v for n, v in baseline.items()},
                "naive_steps_per_second": naive,
                "generation_seconds": gen_s,
                "bytes_per_scene": size / args.scenes,
            },
        )


if __name__ == "__main__":
    main()
