"""Physical success of gpd variants on validation clutter (not the reported trials).

Usage: python benchmarks/tune_gpd.py [--trials 30] [--workers 2] [--seed 9001]
           [--variants default,cone60,...] [--cloud view|fused]

The red_clutter task with another scene seed (``--seed``; the reported tables use 7001),
oracle-greedy views, the oracle detector and the v2 protocol (``--cloud fused``: the
planner sees every view visited, the task's ``[grasp] cloud``); each variant of the gpd
planner's settings runs the same trials, and each is compared with ``default`` by
McNemar's exact test. A change of gpd's defaults is chosen here, then measured on the
reported trials.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "cone60": {"candidates": {"max_approach_up_deg": -30.0}},
    "cone45": {"candidates": {"max_approach_up_deg": -45.0}},
    "cone30": {"candidates": {"max_approach_up_deg": -60.0}},
    "min10": {"candidates": {"min_points": 10}},
    "cone60_min10": {"candidates": {"max_approach_up_deg": -30.0, "min_points": 10}},
    "pad8": {"corridor": {"pad_m": 0.008}},
    "shadow30": {"corridor": {"shadow_m": 0.03}},
    "shadow60": {"corridor": {"shadow_m": 0.06}},
    "shadow100": {"corridor": {"shadow_m": 0.10}},
    "shadow30_block": {"corridor": {"shadow_m": 0.03, "shadow": "block"}},
    "shadow60_block": {"corridor": {"shadow_m": 0.06, "shadow": "block"}},
    "samples1000": {"candidates": {"num_samples": 1000}},
    "samples250": {"candidates": {"num_samples": 250}},
    "samples200": {"candidates": {"num_samples": 200}},
    "samples100": {"candidates": {"num_samples": 100}},
    "bite0": {"candidates": {"min_bite_m": 0.0}},
    "no_arm_check": {"episode": {"arm_cloud_check": False}},
    "bite5": {"candidates": {"min_bite_m": 0.005}},
    "bite8": {"candidates": {"min_bite_m": 0.008}},
    "bite10": {"candidates": {"min_bite_m": 0.010}},
    "cone60_min10_pad8": {
        "candidates": {"max_approach_up_deg": -30.0, "min_points": 10},
        "corridor": {"pad_m": 0.008},
    },
}
_STATE: dict[str, Any] = {}


def _init(variant: str, task_path: str, cache: str) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from redsim.grasping import candidates as cd
    from redsim.grasping import corridor as co
    from redsim.grasping import gpd

    v = VARIANTS[variant]
    if not v.get("episode", {}).get("arm_cloud_check", True):
        from redsim.episode import grasp as eg

        eg.plan_cloud_collision = lambda *a, **k: None  # the check before it existed
    cfg = gpd.GPDConfig(
        candidates=cd.CandidateConfig(**v.get("candidates", {})),
        corridor=co.CorridorConfig(**v.get("corridor", {})),
    )
    defaults = list(gpd.GPDPlanner.__init__.__defaults__ or ())
    defaults[0] = cfg  # GPDPlanner(config=None) builds this variant
    gpd.GPDPlanner.__init__.__defaults__ = tuple(defaults)
    _STATE.update(task_path=task_path, cache=cache)


def _trial(index: int) -> tuple[int, bool, str | None]:
    from redsim.benchmark.trial import TrialSpec, run_trial
    from redsim.episode.tasks import load_task

    task = load_task(_STATE["task_path"])
    spec = TrialSpec(task.name, index, "oracle-greedy", "oracle", "gpd")
    rec = run_trial(spec, task, scene_cache=Path(_STATE["cache"]))
    return index, rec.physical_success, rec.failure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=9001)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--cache", type=Path, default=Path("results/tune_gpd_scenes"))
    parser.add_argument("--out", type=Path, default=None, help="per-trial outcomes (JSON)")
    parser.add_argument("--cloud", choices=("view", "fused"), default="view")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from redsim import paths
    from redsim.benchmark import report

    text = (paths.tasks_dir() / "red_clutter.toml").read_text()
    text = re.sub(r"^seed = \d+", f"seed = {args.seed}", text, count=1, flags=re.M)
    text += f'\n[grasp]\ncloud = "{args.cloud}"\n'
    task_path = Path(tempfile.mkdtemp()) / "red_clutter_val.toml"
    task_path.write_text(text)
    args.cache.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[int, bool]] = {}
    for variant in args.variants.split(","):
        ctx = mp.get_context("spawn")
        init = (variant, str(task_path), str(args.cache))
        with ctx.Pool(args.workers, initializer=_init, initargs=init) as pool:
            out = pool.map(_trial, range(args.trials), chunksize=1)
        results[variant] = {i: ok for i, ok, _ in out}
        fails: dict[str, int] = {}
        for _, ok, why in out:
            if not ok:
                fails[str(why)] = fails.get(str(why), 0) + 1
        base = results.get("default", results[variant])
        a = sum(results[variant][i] and not base[i] for i in base)
        b = sum(base[i] and not results[variant][i] for i in base)
        k = sum(results[variant].values())
        print(
            f"{variant}: {k}/{args.trials} ({VARIANTS[variant]}); "
            f"vs default +{a} -{b}, McNemar p {report.mcnemar_exact(a, b):.3g}; failures {fails}",
            flush=True,
        )
        if args.out is not None:
            args.out.write_text(
                json.dumps({"seed": args.seed, "cloud": args.cloud, "results": results}, indent=1)
            )


if __name__ == "__main__":
    main()
