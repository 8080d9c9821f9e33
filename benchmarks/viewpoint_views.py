"""Where a learned viewpoint policy's views go: the walk, the stop, and what a stop rule can save.

Usage:
  python benchmarks/viewpoint_views.py --data data/red [--policy pointnet-dagger-a2c]
      [--checkpoint runs/RUN/best.pt] [--episodes 1000] [--section viewpoint_views]

Issue 13's views goal is mean views <= oracle-greedy's + 2. This takes a learned policy
(the shipped weights, or ``--checkpoint``'s, grasping at the step cap) apart on the same
seeded episodes (protocol ``paper``, achievable filter) of the validation and the test
split:

1. **Its own play** (argmax, grasping at the cap), step by step against the true psi
   map: how many moves bring the view closer to the nearest view with psi > delta (the
   goal distance of ``oracle-path``), how many lead away or sideways, and how many
   moves it makes *inside* the success region before it grasps.
2. **Stop rules on its own moves**, each played on the same episodes: "grasp where the
   grasp probability exceeds t, else the most probable move, and grasp with the K-th
   action at the latest" for a grid of t and K, and the *oracle stop*: the policy's most
   probable move until the true psi > delta (privileged), which is what a perfect stop
   decision would make of its moves. (The script's own play of the argmax rule is
   checked against :func:`redsim.training.evaluate.evaluate_network`, episode by
   episode.)

The rule for the views goal is chosen on validation (the most successful within
oracle-greedy's validation steps + 2) and read on test. Writes the RESULTS.md section
``--section`` and results/<section>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
VIEWS_MARGIN = 2.0
THRESHOLDS = (0.02, 0.05, 0.1, 0.2, 0.5)
GIVE_UP = (10, 12, 14, 16, 20)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--policy", default="pointnet-dagger-a2c")
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=2020)
    ap.add_argument("--section", default="viewpoint_views")
    ap.add_argument("--cache", type=Path, default=ROOT / "runs" / "views")
    args = ap.parse_args()

    sys.path.insert(0, str(HERE))
    import numpy as np
    import torch
    from _common import cached_eval, git_commit, machine, write_section

    from redsim.envs import rewards
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.episode.rules import protocol_rules
    from redsim.observation import ObservationConfig
    from redsim.policies import make_policy
    from redsim.policies.learned import LearnedPolicy
    from redsim.policies.networks import GRASP, greedy_actions
    from redsim.training.evaluate import (
        EvalConfig,
        evaluate_network,
        evaluate_policy,
        network_actor,
        run_episodes,
    )

    torch.set_num_threads(1)
    kwargs: dict[str, Any] = {"grasp_at_cap": True}
    if args.checkpoint is not None:
        kwargs["checkpoint"] = args.checkpoint
    policy = make_policy(args.policy, **kwargs)
    if not isinstance(policy, LearnedPolicy):
        raise SystemExit(f"--policy {args.policy!r} is not a learned policy")
    net = policy.net
    net.eval()
    sim = EmbodiedSimulator(
        args.data, ObservationConfig(num_points=policy.observation_config.num_points)
    )
    inputs = net.config.simulator_inputs
    rules = protocol_rules("paper", achievable_only=True)
    delta, cap = rules.delta, rules.max_steps

    def config(split: str) -> EvalConfig:
        return EvalConfig(split=split, episodes=args.episodes, seed=args.eval_seed, episode=rules)

    def play(
        split: str, threshold: float | None = None, give_up: int = 0, oracle_stop: bool = False
    ) -> dict[str, Any]:
        """Play one rule on the split's episodes: grasp where the grasp probability exceeds
        ``threshold`` (None: where grasping is the most probable action; with
        ``oracle_stop`` where the true psi > delta instead, privileged), else the most
        probable move, and grasp with the ``give_up``-th action at the latest (0: the
        cap's). Per state: episode, step, true psi, goal distance, action."""
        last = (give_up or cap) - 1
        rows: list[tuple[Any, ...]] = []

        def choose(logits: Any, idx: Any, env: Any) -> Any:
            if oracle_stop:
                move = logits[:, :GRASP].argmax(-1).numpy()
                a = np.where(env.psi[idx] > delta, rewards.GRASP, move)
            else:
                a = greedy_actions(logits, threshold).numpy()
            a = np.where(env.steps[idx] >= last, rewards.GRASP, a)
            d = env.neighbour_goal_distance(idx)[:, rewards.GRASP]
            rows.extend(zip(idx, env.steps[idx], env.psi[idx], d, a, strict=True))
            return a

        r = run_episodes(sim, config(split), network_actor(net, args.episodes, choose), **inputs)
        t = np.array(rows, dtype=np.float64)
        return {"result": r, "ep": t[:, 0].astype(int), "step": t[:, 1].astype(int),
                "psi": t[:, 2], "dist": t[:, 3], "a": t[:, 4].astype(int)}  # fmt: skip

    def breakdown(tr: dict[str, Any]) -> dict[str, float]:
        r = tr["result"]
        n = len(r.success)
        toward = np.zeros(n)
        away = np.zeros(n)
        side = np.zeros(n)
        inside = np.zeros(n)
        d0 = np.zeros(n)
        order = np.lexsort((tr["step"], tr["ep"]))
        ep, dist, a = tr["ep"][order], tr["dist"][order], tr["a"][order]
        for i in range(n):
            m = ep == i
            ds, acts = dist[m], a[m]
            d0[i] = ds[0]
            inside[i] = float(((ds == 0) & (acts != rewards.GRASP)).sum())
            for k in range(len(ds) - 1):
                if ds[k] > 0:
                    toward[i] += ds[k + 1] < ds[k]
                    away[i] += ds[k + 1] > ds[k]
                    side[i] += ds[k + 1] == ds[k]
        s = r.success
        return {"success": float(s.mean()), "mean_steps": float(r.steps.mean()),
                "steps_success": float(r.steps[s].mean()), "start_distance": float(d0.mean()),
                "start_distance_success": float(d0[s].mean()),
                "toward_success": float(toward[s].mean()), "away_success": float(away[s].mean()),
                "side_success": float(side[s].mean()), "inside_success": float(inside[s].mean()),
                "capped": float((r.steps >= cap).mean())}  # fmt: skip

    args.cache.mkdir(parents=True, exist_ok=True)
    og_sim = sim if sim.obs_config.num_points == 256 else None
    out: dict[str, Any] = {}
    check_ok = True
    for split in ("val", "test"):
        t0 = time.perf_counter()
        mine = play(split)
        own = breakdown(mine)
        played = evaluate_network(net, sim, config(split), grasp_at_cap=True)
        same = bool(
            np.array_equal(played.success, mine["result"].success)
            and np.array_equal(played.steps, mine["result"].steps)
        )
        check_ok &= same
        grid: dict[str, tuple[float, float]] = {}
        for k in GIVE_UP:
            for name, kw in (("oracle", {"oracle_stop": True}),
                             *((f"t{t:g}", {"threshold": t}) for t in THRESHOLDS)):  # fmt: skip
                r = play(split, give_up=k, **kw)["result"]
                grid[f"{name}/K{k}"] = (r.success_rate, float(r.steps.mean()))
        og = cached_eval(
            args.cache / f"paper-{split}_oracle-greedy_{args.episodes}_{args.eval_seed}.npz",
            lambda split=split: evaluate_policy(
                lambda i: make_policy("oracle-greedy", seed=i, delta=delta),
                og_sim or EmbodiedSimulator(args.data, ObservationConfig(num_points=256)),
                config(split),
            ),
        )  # fmt: skip
        out[split] = {"own": own, "grid": grid, "check_equal": same,
                      "oracle_greedy": (og.success_rate, float(og.steps.mean())),
                      "seconds": time.perf_counter() - t0}  # fmt: skip
        print(f"{split}: own {own}; check {'ok' if same else 'DIFFERS'} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
    if not check_ok:
        raise SystemExit("this script's argmax play differs from evaluate_network's")

    budget_val = out["val"]["oracle_greedy"][1] + VIEWS_MARGIN
    budget_test = out["test"]["oracle_greedy"][1] + VIEWS_MARGIN
    learned_rules = [k for k in out["val"]["grid"] if not k.startswith("oracle")]
    within = [k for k in learned_rules if out["val"]["grid"][k][1] <= budget_val]
    chosen = max(within, key=lambda k: out["val"]["grid"][k][0]) if within else None

    who = f"`{args.policy}`" + (f" (`{args.checkpoint}`)" if args.checkpoint else " (shipped)")
    m = machine()
    lines = [
        f"## Where the views go: {who} (`benchmarks/viewpoint_views.py`)",
        "",
        f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}. "
        f"`{args.data}`, the same {args.episodes} seeded episodes (seed {args.eval_seed}) per "
        "split, protocol `paper` with the achievable filter; the policy grasps at the step cap.",
        "",
        "**Its own play** (argmax). Moves are counted against the goal distance (moves to the "
        f"nearest view with true psi > {delta:g}); per successful episode:",
        "",
        "| split | success | mean steps | steps per success | start distance (successes) "
        "| toward | away | sideways | moves inside the success region | episodes at the cap |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for split in ("val", "test"):
        o = out[split]["own"]
        lines.append(
            f"| {split} | {o['success']:.3f} | {o['mean_steps']:.2f} | {o['steps_success']:.2f} "
            f"| {o['start_distance_success']:.2f} | {o['toward_success']:.2f} | "
            f"{o['away_success']:.2f} | {o['side_success']:.2f} | {o['inside_success']:.2f} | "
            f"{o['capped']:.3f} |"
        )
    lines += [
        "",
        "**Stop rules on its moves**, each played (success / mean steps; a row `tX`: grasp "
        "where the grasp probability exceeds X, else the most probable move, and grasp with "
        f"the K-th action at the latest; `oracle`: the most probable move until the true psi > "
        f"{delta:g}, a perfect stop decision, privileged).",
        "",
        "| rule | "
        + " | ".join(f"val K={k}" for k in GIVE_UP)
        + " | "
        + " | ".join(f"test K={k}" for k in GIVE_UP)
        + " |",
        "|---|" + "---:|" * (2 * len(GIVE_UP)),
    ]
    for name in ("oracle", *(f"t{t:g}" for t in THRESHOLDS)):
        cells = [
            "{:.3f} / {:.2f}".format(*out[split]["grid"][f"{name}/K{k}"])
            for split in ("val", "test")
            for k in GIVE_UP
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    og_v, og_t = out["val"]["oracle_greedy"], out["test"]["oracle_greedy"]
    lines += [
        "",
        f"`oracle-greedy` (privileged): validation {og_v[0]:.3f} in {og_v[1]:.2f} steps, test "
        f"{og_t[0]:.3f} in {og_t[1]:.2f}; the views budget (its steps + {VIEWS_MARGIN:g}) is "
        f"{budget_val:.2f} on validation and {budget_test:.2f} on test.",
    ]
    if chosen is not None:
        vs, vt = out["val"]["grid"][chosen]
        ts, tt = out["test"]["grid"][chosen]
        lines.append(
            f"Chosen on validation for the budget: `{chosen}` ({vs:.3f} in {vt:.2f}); on test "
            f"{ts:.3f} in {tt:.2f} steps ({'within' if tt <= budget_test else 'over'} the test "
            "budget)."
        )
    best_oracle = out["test"]["grid"][f"oracle/K{cap}"]
    lines.append(
        f"With the oracle stop its moves take {best_oracle[1]:.2f} test steps "
        f"({best_oracle[0]:.3f} success): "
        + ("within" if best_oracle[1] <= budget_test else "over")
        + " the budget, so "
        + ("a better stop decision alone could meet it." if best_oracle[1] <= budget_test
           else "no stop decision alone meets it with these moves; the moves must get "
           "shorter too.")
    )  # fmt: skip
    print("\n".join(lines))
    payload = {"commit": git_commit(), "machine": m, "chosen": chosen, "splits": out,
               "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}}  # fmt: skip
    write_section(args.section, "\n".join(lines), payload)


if __name__ == "__main__":
    main()
