"""IK solve time and the real-time factor of whole grasp executions, on one pinned core.

Usage: python benchmarks/bench_control.py [--cores 1] [--repeats 5] [--ik-samples 200]

* IK: median wall time of one :meth:`redsim.control.ik.IKSolver.solve` to random
  reachable tcp poses (forward kinematics of random joints around the tool-down
  ready pose, collision-free), from ``home`` (a far start) and from a configuration
  0.02 rad away (a warm start, like the executor's 1 cm waypoints).
* Execution: one whole :func:`redsim.control.executor.execute` (plan, turn the
  turntable by 90 deg, pre-grasp, approach, close, lift, 2 s hold) of the oracle's
  best reachable grasp, in a one-object scene (the cola) and in the 8-object scene
  of ``bench_render.py`` (seed 7). Real-time factor = simulated seconds / wall
  seconds, planning included. Baseline in the same process: the physics alone, i.e.
  the execution's recorded actuator commands replayed open loop into ``mj_step``
  from the same start (MuJoCo is deterministic, so it is the identical trajectory
  without the controller, monitors and IK).
The goal of issue 4 is >= 8x real time on one core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any


def _pin(cores: int) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(range(min(cores, os.cpu_count() or 1))))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(cores)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cores", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ik-samples", type=int, default=200)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    _pin(args.cores)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import mujoco
    import numpy as np
    from _common import git_commit, machine, write_section

    from redsim import scene
    from redsim.control.executor import execute, plan
    from redsim.control.ik import READY_QPOS, IKSolver
    from redsim.control.physics import ScenePhysics
    from redsim.errors import IKUnreachable
    from redsim.grasping.base import PlanRequest
    from redsim.grasping.oracle import OraclePlanner

    rng = np.random.default_rng(0)
    ik = IKSolver()
    # ---- IK
    targets = []
    while len(targets) < args.ik_samples:
        q = np.asarray(READY_QPOS) + rng.uniform(-0.7, 0.7, size=6)
        pose = ik.forward(q)
        if ik.collision(q) is None and pose[2, 3] > 0.8:
            targets.append((q, pose))
    far, near, iters_far, iters_near, fails = [], [], [], [], 0
    far_cpu, near_cpu = [], []
    for q, pose in targets:
        c0 = time.process_time()
        r = ik.solve(pose, ik.home_q)
        far_cpu.append(time.process_time() - c0)
        far.append(r.seconds)
        iters_far.append(r.iterations)
        fails += not r.success
        c0 = time.process_time()
        r = ik.solve(pose, q + rng.normal(0.0, 0.02, size=6))
        near_cpu.append(time.process_time() - c0)
        near.append(r.seconds)
        iters_near.append(r.iterations)
        fails += not r.success

    # ---- executions
    planner = OraclePlanner()

    def setup(sc: scene.Scene, target: int) -> tuple[ScenePhysics, object, object]:
        physics = ScenePhysics.from_scene(sc)
        request = PlanRequest(
            np.zeros((0, 3)),
            np.eye(4),
            np.zeros(0, dtype=bool),
            scene_model=physics.scene_model,
            data=physics.data,
            target_instance=target,
            seed=0,
        )
        angle = physics.turntable_angle() + np.pi / 2
        for g in planner.plan(request).grasps:
            try:
                plan(physics, g, turntable_angle_rad=angle, ik=ik)
            except IKUnreachable:
                continue
            return physics, g, angle
        raise SystemExit(f"no reachable oracle grasp of instance {target}")

    cases = {
        "cola alone": (scene.sample_scene(0, names=["cola"]), 1),
    }
    clutter = scene.sample_scene(7, num_objects=8)
    cases[f"8-object clutter (seed 7), target {clutter.objects[2].name}"] = (clutter, 3)
    rows = {}
    for label, (sc, target) in cases.items():
        runs = []
        cpus = []
        for _ in range(args.repeats):
            physics, grasp, angle = setup(sc, target)
            t0, c0 = time.perf_counter(), time.process_time()
            out = execute(physics, grasp, target=target, turntable_angle_rad=angle, ik=ik)  # type: ignore[arg-type]
            wall = time.perf_counter() - t0
            cpus.append(time.process_time() - c0)
            runs.append((wall, out))
        walls = [w for w, _ in runs]
        out = runs[0][1]
        steps = round(out.sim_seconds / physics.timestep_s)
        # baseline: record the commands of one execution, then replay them open loop
        physics, grasp, angle = setup(sc, target)
        recorded: list[np.ndarray] = []
        step = mujoco.mj_step

        def recording_step(
            m: mujoco.MjModel, d: mujoco.MjData, _rec: list = recorded, _step: Any = step
        ) -> None:
            _rec.append(d.ctrl.copy())
            _step(m, d)

        mujoco.mj_step = recording_step
        try:
            execute(physics, grasp, target=target, turntable_angle_rad=angle, ik=ik)  # type: ignore[arg-type]
        finally:
            mujoco.mj_step = step
        final = physics.data.qpos.copy()
        physics, _, _ = setup(sc, target)
        m, d = physics.model, physics.data
        t0, c0 = time.perf_counter(), time.process_time()
        for u in recorded:
            d.ctrl[:] = u
            step(m, d)
        bare, bare_cpu = time.perf_counter() - t0, time.process_time() - c0
        replay_error = float(np.abs(d.qpos - final).max())
        rows[label] = {
            "success": out.success,
            "reason": out.reason,
            "sim_s": out.sim_seconds,
            "wall_s": statistics.median(walls),
            "rtf": out.sim_seconds / statistics.median(walls),
            "cpu_s": statistics.median(cpus),
            "rtf_cpu": out.sim_seconds / statistics.median(cpus),
            "ik_s": out.info.get("ik_seconds", 0.0),
            "ik_solves": out.info.get("ik_solves", 0),
            "phases": out.phases,
            "bare_rtf": out.sim_seconds / bare,
            "bare_rtf_cpu": out.sim_seconds / bare_cpu,
            "replay_max_qpos_error": replay_error,
            "steps": steps,
        }

    info = machine()
    info["load_average_1_5_15"] = [round(x, 2) for x in os.getloadavg()]
    commit = git_commit()
    ms = lambda xs: 1000 * statistics.median(xs)  # noqa: E731
    lines = [
        f"## Control: IK and grasp execution (`benchmarks/bench_control.py --cores {args.cores}`)",
        "",
        f"Machine: {info['cpu']}, {args.cores} of {info['cores']} cores pinned, MuJoCo {info['mujoco']}; "
        f"commit `{commit}`, {info['date']}; load average at the end "
        f"{' / '.join(map(str, info['load_average_1_5_15']))} (other work shared the machine: the "
        "CPU-time columns, this process's own CPU seconds, are the numbers that do not depend on it).",
        "",
        f"IK (mink + daqp, 6 dofs, tolerance 0.1 mm / 1 mrad), {len(targets)} random reachable poses:",
        "",
        "| start | median solve, wall [ms] | median solve, CPU [ms] | median iterations | max iterations |",
        "|---|---:|---:|---:|---:|",
        f"| from `home` | {ms(far):.2f} | {ms(far_cpu):.2f} | {statistics.median(iters_far):.0f} | {max(iters_far)} |",
        f"| warm (0.02 rad away) | {ms(near):.2f} | {ms(near_cpu):.2f} | {statistics.median(iters_near):.0f} | {max(iters_near)} |",
        "",
        f"Unconverged solves: {fails} of {2 * len(targets)}.",
        "",
        f"One whole execution (plan all IK, turn the turntable 90 deg, pre-grasp, approach, close, "
        f"lift 15 cm, hold 2 s), median of {args.repeats}. Baseline: the physics alone (the run's recorded "
        "actuator commands replayed open loop into `mj_step`; it retraces the same trajectory):",
        "",
        "| scene | outcome | simulated [s] | wall [ms] | RTF (wall) | CPU [ms] | RTF (CPU) | IK [ms] (solves) | physics alone RTF (CPU) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, r in rows.items():
        outcome = "success" if r["success"] else r["reason"]
        lines.append(
            f"| {label} | {outcome} | {r['sim_s']:.2f} | {1000 * r['wall_s']:.0f} | {r['rtf']:.1f}x | "
            f"{1000 * r['cpu_s']:.0f} | **{r['rtf_cpu']:.1f}x** | {1000 * r['ik_s']:.0f} ({r['ik_solves']}) | "
            f"{r['bare_rtf_cpu']:.1f}x |"
        )
    replay = max(r["replay_max_qpos_error"] for r in rows.values())
    lines += ["", f"The replays end within {replay:.1e} of the controlled runs' final qpos."]
    worst = min(r["rtf"] for r in rows.values())
    worst_cpu = min(r["rtf_cpu"] for r in rows.values())
    lines += [
        "",
        f"Goal (>= 8x real time on one core): wall clock **{'reached' if worst >= 8 else 'not reached'}** "
        f"(slowest case {worst:.1f}x), CPU time **{'reached' if worst_cpu >= 8 else 'not reached'}** "
        f"(slowest case {worst_cpu:.1f}x).",
    ]
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            f"control_{args.cores}core",
            markdown,
            {
                "machine": info,
                "commit": commit,
                "config": vars(args),
                "ik_ms": {
                    "far_median": ms(far),
                    "near_median": ms(near),
                    "far_median_cpu": ms(far_cpu),
                    "near_median_cpu": ms(near_cpu),
                    "unconverged": fails,
                },
                "executions": rows,
            },
        )


if __name__ == "__main__":
    main()
