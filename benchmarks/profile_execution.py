"""Where the grasp execution's time goes in 8-object clutter, and what other physics settings would change.

Usage: python benchmarks/profile_execution.py [--trials 8] [--variants sleep,dt4,...] [--no-write]

On the first ``--trials`` red_clutter trials whose scene holds 8 objects (policy
``initial``, planner ``gpd``, warm scene cache), in one process:

1. **as shipped**: the execution's real-time factor (simulated / wall seconds of the
   execute stage, IK and path checks included) and milliseconds per physics step;
2. **profiled**: the same trials again with MuJoCo's timers on (``mjcb_time``) and a step
   observer, for the per-step counts and the share of a step spent in collision
   detection, in building the constraints and in the solver (both cost time, so this
   pass's rate is not reported);
3. **other physics settings** (``--variants``, each alone): sleeping islands
   (``mjENBL_SLEEP``, MuJoCo's default tolerance), a 4 ms timestep, pyramidal friction
   cones, the CG solver, and 4 ms with pyramidal cones. For each: the real-time factor,
   how many trials end with the same record as shipped, and how many with the same
   outcome. A change of physics settings is only adopted if outcomes do not change; the
   table says what each would buy and what it would cost.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

VARIANTS: dict[str, str] = {
    "sleep": "sleeping islands (mjENBL_SLEEP)",
    "dt4": "timestep 4 ms",
    "pyramidal": "pyramidal friction cones",
    "cg": "CG solver",
    "dt4-pyramidal": "timestep 4 ms, pyramidal cones",
}
"""The physics settings ``--variants`` can compare with the shipped ones."""


def _apply(variant: str, model: Any) -> None:
    """Change ``model``'s options to ``variant`` (before the physics reads them)."""
    import mujoco

    if variant not in VARIANTS and variant != "shipped":
        raise SystemExit(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    for part in variant.split("-"):
        if part == "sleep":
            model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        elif part == "dt4":
            model.opt.timestep = 0.004
        elif part == "pyramidal":
            model.opt.cone = int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
        elif part == "cg":
            model.opt.solver = int(mujoco.mjtSolver.mjSOL_CG)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument(
        "--variants",
        default="sleep,dt4,pyramidal,cg,dt4-pyramidal",
        help=f"comma-separated physics settings to compare with the shipped ones ({', '.join(VARIANTS)})",
    )
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import mujoco
    import numpy as np
    from _common import git_commit, machine, write_section

    from redsim.benchmark.trial import TrialSpec, run_trial
    from redsim.cache import scene_cache_dir
    from redsim.control import physics as phys
    from redsim.episode.scenes import scene_objects
    from redsim.episode.tasks import load_task

    task = load_task("red_clutter")
    indices = [i for i in range(task.scenes.count) if len(scene_objects(task, i)) == 8]
    indices = indices[: args.trials]
    cache = scene_cache_dir()
    specs = [TrialSpec("red_clutter", i, "initial", "oracle", "gpd") for i in indices]
    for s in specs:  # fill the cache: the rows below time warm trials only
        run_trial(s, task, scene_cache=cache)

    stats: dict[str, list[float]] = {}
    original_init = phys.ScenePhysics.__init__

    def observe(p: Any) -> None:
        d = p.data
        stats.setdefault("ncon", []).append(d.ncon)
        stats.setdefault("nefc", []).append(d.nefc)
        stats.setdefault("niter", []).append(int(d.solver_niter[: max(1, d.nisland)].max()))
        stats.setdefault("nisland", []).append(d.nisland)

    def run(variant: str, watch: bool) -> tuple[list[dict[str, Any]], float, float, int]:
        timestep = [0.0]  # the physics' own, after the variant's settings

        def init(self: Any, scene_model: Any, *a: Any, **k: Any) -> None:
            _apply(variant, scene_model.model)  # before ScenePhysics reads the timestep
            timestep[0] = float(scene_model.model.opt.timestep)
            original_init(self, scene_model, *a, **k)
            if watch:
                self.step_observer = observe

        phys.ScenePhysics.__init__ = init  # type: ignore[method-assign]
        try:
            recs, sim_s, wall_s, steps = [], 0.0, 0.0, 0
            for s in specs:
                rec = run_trial(s, task, scene_cache=cache)
                ex = rec.execution or {}
                sim_s += float(ex.get("sim_seconds", 0.0))
                wall_s += float(rec.timing.get("execute", 0.0))
                if timestep[0] > 0:
                    steps += round(float(ex.get("sim_seconds", 0.0)) / timestep[0])
                d = rec.to_dict()
                d.pop("timing")
                if isinstance(d.get("execution"), dict):
                    d["execution"].pop("wall_seconds", None)
                recs.append(d)
            return recs, sim_s, wall_s, steps
        finally:
            phys.ScenePhysics.__init__ = original_init  # type: ignore[method-assign]

    shipped, sim_a, wall_a, steps_a = run("shipped", watch=False)
    # MuJoCo's timers (a Python callback: slower, used for shares only)
    timers = ("mjTIMER_POS_COLLISION", "mjTIMER_POS_MAKE", "mjTIMER_CONSTRAINT", "mjTIMER_STEP")
    totals = dict.fromkeys(timers, 0.0)
    mujoco.set_mjcb_time(time.perf_counter)

    def timed_observe(p: Any) -> None:
        observe(p)
        for t in timers:
            totals[t] += float(p.data.timer[int(getattr(mujoco.mjtTimer, t))].duration)
            p.data.timer[int(getattr(mujoco.mjtTimer, t))].duration = 0.0

    def init_t(self: Any, *a: Any, **k: Any) -> None:
        original_init(self, *a, **k)
        self.step_observer = timed_observe

    phys.ScenePhysics.__init__ = init_t  # type: ignore[method-assign]
    sim_p = 0.0
    try:
        for s in specs:
            rec = run_trial(s, task, scene_cache=cache)
            sim_p += float((rec.execution or {}).get("sim_seconds", 0.0))
    finally:
        phys.ScenePhysics.__init__ = original_init  # type: ignore[method-assign]
        mujoco.set_mjcb_time(None)
    variants = [v for v in args.variants.split(",") if v]
    rows = []
    for v in variants:
        recs, sim_v, wall_v, steps_v = run(v, watch=False)
        rows.append(
            {
                "variant": v,
                "rtf": sim_v / wall_v,
                "ms_per_step": 1000 * wall_v / max(steps_v, 1),
                "identical": sum(a == b for a, b in zip(shipped, recs, strict=True)),
                "same_outcome": sum(
                    (a["physical_success"], a["failure"]) == (b["physical_success"], b["failure"])
                    for a, b in zip(shipped, recs, strict=True)
                ),
                "successes": sum(bool(r["physical_success"]) for r in recs),
            }
        )
    fastest = max(rows, key=lambda r: r["rtf"]) if rows else None
    step = totals["mjTIMER_STEP"] or 1.0
    info, commit = machine(), git_commit()
    mean = {k: float(np.mean(v)) for k, v in stats.items()}
    lines = [
        f"## Execution physics in 8-object clutter (`benchmarks/profile_execution.py --trials {len(specs)}`)",
        "",
        f"Machine: {info['cpu']}, one process; commit `{commit}`, {info['date']}. red_clutter trials "
        f"{indices} (8 objects each), policy `initial`, planner `gpd`, warm cache; MuJoCo "
        f"{info['mujoco']}, timestep 2 ms, implicitfast, elliptic cones.",
        "",
        "| run | real-time factor (sim / wall of the execute stage) | ms per step (execute wall / steps) | records as shipped | physical successes |",
        "|---|---:|---:|---:|---:|",
        f"| as shipped | {sim_a / wall_a:.1f}x | {1000 * wall_a / max(steps_a, 1):.3f} | - | "
        f"{sum(bool(r['physical_success']) for r in shipped)} of {len(specs)} |",
        *(
            f"| {VARIANTS[r['variant']]} | {r['rtf']:.1f}x | {r['ms_per_step']:.3f} | "
            f"{r['identical']} of {len(specs)} identical, {r['same_outcome']} of {len(specs)} "
            f"with the same outcome | {r['successes']} of {len(specs)} |"
            for r in rows
        ),
        "",
        f"Per step (the profiled pass; means): {mean.get('ncon', 0):.1f} contacts, {mean.get('nefc', 0):.0f} "
        f"constraint rows, {mean.get('niter', 0):.1f} solver iterations (the largest island's), "
        f"{mean.get('nisland', 0):.1f} islands. Share of mj_step (MuJoCo timers): collision "
        f"{100 * totals['mjTIMER_POS_COLLISION'] / step:.0f} %, making constraints "
        f"{100 * totals['mjTIMER_POS_MAKE'] / step:.0f} %, the constraint solver "
        f"{100 * totals['mjTIMER_CONSTRAINT'] / step:.0f} %.",
        "",
        f"mj_step alone (MuJoCo's step timer in the profiled pass) takes "
        f"{1000 * step / max(round(sim_p / 0.002), 1):.3f} ms per step: with no Python around "
        f"it at all, the execution could run at most {sim_p / step:.1f}x real time, so the "
        "goal below needs a change of the physics itself (timestep, solver, contacts), "
        "which changes the records.",
        *(
            [
                "",
                f"Of the settings tried, the fastest ({VARIANTS[fastest['variant']]}) runs at "
                f"{fastest['rtf']:.1f}x and changes the outcome of "
                f"{len(specs) - fastest['same_outcome']} of {len(specs)} trials "
                f"(physical successes: {fastest['successes']}, against "
                f"{sum(bool(r['physical_success']) for r in shipped)} as shipped).",
            ]
            if fastest
            else []
        ),
        "",
        "Goal (issue 15): >= 15x real time in 8-object clutter with outcomes unchanged: "
        + (
            "**reached**"
            if sim_a / wall_a >= 15
            else f"**not reached** ({sim_a / wall_a:.1f}x as shipped)"
        )
        + ".",
    ]
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        write_section(
            "execution_profile",
            markdown,
            {"machine": info, "commit": commit, "trials": indices, "stats": mean,
             "timers_s": totals, "rtf": {"shipped": sim_a / wall_a, "mj_step_only": sim_p / step},
             "variants": rows},
        )  # fmt: skip


if __name__ == "__main__":
    main()
