"""Render throughput at 480 x 640 and the physics real-time factor of a settled 8-object scene.

Usage: python benchmarks/bench_render.py [--cores 1] [--repeats 30] [--seed 7]

Pins the process to ``--cores`` CPUs (llvmpipe gets as many threads) and, in the
same process, times a baseline: MuJoCo's stock ``mujoco.Renderer`` with its
defaults (shadows and reflections on, one pass per image, its Python segmentation
decode; amodal masks by one segmentation pass per object with the others moved out
of view). The goal of the foundation issue is a full RED view (RGB + depth + modal
+ every amodal mask) of an 8-object scene in at most 50 ms on one core.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _pin(cores: int) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(range(min(cores, os.cpu_count() or 1))))
    os.environ["LP_NUM_THREADS"] = str(cores)
    os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cores", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--no-write", action="store_true", help="print only; do not update RESULTS.md"
    )
    args = parser.parse_args()
    _pin(args.cores)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import mujoco
    import numpy as np
    from _common import git_commit, machine, timeit, write_section

    from redsim import geometry as geo
    from redsim import render, scene
    from redsim.assets import robot

    sc = scene.sample_scene(args.seed, num_objects=8)
    sm = scene.build_model(sc, with_robot=True)
    data = sm.make_data()
    vp = geo.Viewpoint(50.0, 120.0)
    pose = render.viewpoint_pose(sm.turntable_pose(data), vp)
    r = render.SceneRenderer(sm, 480, 640)
    r.set_view_pose(data, pose)
    n = len(sc.objects)
    rows: dict[str, dict[str, float]] = {}
    rep = args.repeats
    rows["rgb"] = timeit(lambda: r.render_rgb(data), rep)
    rows["depth"] = timeit(lambda: r.render_depth(data), rep)
    rows["rgb+depth (one pass)"] = timeit(lambda: r.render_rgb_depth(data), rep)
    rows["modal"] = timeit(lambda: r.render_modal(data), rep)
    rows[f"amodal set ({n} objects)"] = timeit(lambda: r.render_amodal(data), max(5, rep // 3))
    rows["full RED view"] = timeit(lambda: r.render_view(data, pose), max(5, rep // 3))

    # ---- baseline: the stock renderer, defaults on
    base = mujoco.Renderer(sm.model, 480, 640)
    cam = sm.model.camera("view_camera").id
    robot_geoms = set(sm.robot_geoms.tolist())

    def stock_update(keep: set[int] | None = None) -> None:
        base.update_scene(data, cam)
        for g in base.scene.geoms[: base.scene.ngeom]:
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and (
                g.objid in robot_geoms or (keep is not None and g.objid not in keep)
            ):
                g.pos[:] = 1e6

    def stock_rgb() -> None:
        stock_update()
        base.render()

    def stock_depth() -> None:
        base.enable_depth_rendering()
        stock_update()
        base.render()
        base.disable_depth_rendering()

    def stock_seg() -> None:
        base.enable_segmentation_rendering()
        stock_update()
        base.render()
        base.disable_segmentation_rendering()

    obj_geoms = [set(np.flatnonzero(sm.instance_of_geom == i + 1).tolist()) for i in range(n)]

    def stock_amodal() -> None:
        base.enable_segmentation_rendering()
        for keep in obj_geoms:
            stock_update(keep)
            base.render()
        base.disable_segmentation_rendering()

    def stock_full() -> None:
        stock_rgb()
        stock_depth()
        stock_seg()
        stock_amodal()

    baseline = {
        "rgb": timeit(stock_rgb, rep),
        "depth": timeit(stock_depth, rep),
        "modal": timeit(stock_seg, rep),
        f"amodal set ({n} objects)": timeit(stock_amodal, max(5, rep // 3)),
        "full RED view": timeit(stock_full, max(5, rep // 3)),
    }
    base.close()
    r.close()

    # ---- physics real-time factor: arm held at home by PD + gravity feedforward
    m = sm.model
    arm_q = np.array([m.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
    arm_v = np.array([m.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
    act = np.array([m.actuator(a).id for a in robot.ARM_ACTUATORS])
    q_home = data.qpos[arm_q].copy()
    steps = 2500

    def physics() -> None:
        sm.reset(data)
        for _ in range(steps):
            data.ctrl[act] = (
                data.qfrc_bias[arm_v] + 400 * (q_home - data.qpos[arm_q]) - 40 * data.qvel[arm_v]
            )
            mujoco.mj_step(m, data)

    phys = timeit(physics, 3, warmup=1)
    rtf = steps * m.opt.timestep / phys["median_s"]
    drift = float(
        np.abs(
            sm.object_poses_world(data)[:, :3, 3] - sm.object_poses_world(sm.make_data())[:, :3, 3]
        ).max()
    )

    info = machine()
    commit = git_commit()
    lines = [
        f"## Rendering and physics (`benchmarks/bench_render.py --cores {args.cores}`)",
        "",
        f"Machine: {info['cpu']}, {args.cores} of {info['cores']} cores pinned, MuJoCo {info['mujoco']}, "
        f"MUJOCO_GL={info['gl']}; commit `{commit}`, {info['date']}.",
        f"Scene: seed {args.seed}, {n} objects ({', '.join(sc.names)}), 480 x 640, viewpoint "
        f"(elevation {vp.elevation_deg:g}, azimuth {vp.azimuth_deg:g}).",
        "Baseline: stock `mujoco.Renderer` with its defaults (shadows, reflections, one pass per image).",
        "",
        "| output | redsim [ms] | frames/s | stock renderer [ms] | speed-up |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, row in rows.items():
        ms = row["median_s"] * 1000
        b = baseline.get(key)
        bms = f"{b['median_s'] * 1000:.1f}" if b else "-"
        ratio = f"{b['median_s'] / row['median_s']:.2f}x" if b else "-"
        lines.append(f"| {key} | {ms:.1f} | {1000 / ms:.0f} | {bms} | {ratio} |")
    full_ms = rows["full RED view"]["median_s"] * 1000
    goal = "reached" if full_ms <= 50 else "not reached"
    lines += [
        "",
        f"Goal (full RED view of an 8-object scene <= 50 ms on one core): **{goal}**, {full_ms:.1f} ms.",
        "",
        f"Physics: {steps} steps of {m.opt.timestep * 1000:g} ms with the arm held at `home`: real-time factor "
        f"**{rtf:.1f}x** ({phys['median_s'] * 1000 / steps:.3f} ms per step); settled objects moved at most "
        f"{drift * 1000:.2f} mm in {steps * m.opt.timestep:g} s.",
    ]
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            f"render_{args.cores}core",
            markdown,
            {
                "machine": info,
                "commit": commit,
                "config": vars(args),
                "redsim_ms": {k: v["median_s"] * 1000 for k, v in rows.items()},
                "baseline_ms": {k: v["median_s"] * 1000 for k, v in baseline.items()},
                "physics_rtf": rtf,
                "physics_ms_per_step": phys["median_s"] * 1000 / steps,
                "settled_drift_m": drift,
            },
        )


if __name__ == "__main__":
    main()
