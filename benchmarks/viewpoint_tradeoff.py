"""Success against views of a shipped learned viewpoint policy, its grasp threshold swept.

Usage:
  python benchmarks/viewpoint_tradeoff.py --data data/red [--policy pointnet-dagger]
      [--thresholds 0.2 0.3 0.4 0.5 0.7 0.8 0.9] [--cache runs/tradeoff]
  python benchmarks/viewpoint_tradeoff.py --data data/red --policy pointnet-dagger \
      --checkpoint runs/vp/RUN/best.pt --grasp-at-cap --splits val --thresholds 0.5 0.7 0.9

With ``--checkpoint`` a trained run's weights take the shipped ones' place (grasping at
the cap only with ``--grasp-at-cap``), for choosing among runs on validation:
``--splits val`` plays the validation episodes only and prints them (RESULTS.md is
written only when both splits are played).

A learned policy's grasp rule sets how far it walks: with the argmax rule it grasps when
grasping is its most probable action; with a threshold it grasps only where its grasp
probability exceeds it, else it takes its most probable move (and at the step cap it
grasps, as shipped). For each rule this plays the same 1,000 seeded episodes of the
validation and the test split (protocol ``paper``, achievable filter, the simulator of
the dataset) and reports success (95 % Wilson interval) and mean steps; on test, each
rule is paired episode by episode with ``oracle-greedy`` and ``info-gain`` (McNemar's
exact test).

Issue 13's views goal is mean views <= oracle-greedy's + 2. The rule for it is chosen on
validation: the most successful one whose validation mean steps are within
oracle-greedy's validation steps + 2; it is then read on test. Per-episode outcomes are
cached in ``--cache`` (the same file names as ``viewpoint_table.py report``'s, so its
cache folder can be given). Writes the ``viewpoint_tradeoff`` section of RESULTS.md and
results/viewpoint_tradeoff.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BASELINES = ("oracle-greedy", "info-gain")
VIEWS_MARGIN = 2.0
"""Issue 13: mean views at most oracle-greedy's plus this."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--policy", default="pointnet-dagger")
    ap.add_argument(
        "--thresholds", type=float, nargs="+", default=[0.2, 0.3, 0.4, 0.5, 0.7, 0.8, 0.9]
    )
    ap.add_argument(
        "--checkpoint", type=Path, default=None, help="a run's weights in place of the shipped"
    )
    ap.add_argument(
        "--grasp-at-cap", action="store_true", help="--checkpoint: grasp at the step cap"
    )
    ap.add_argument("--splits", nargs="+", default=["val", "test"], choices=("val", "test"))
    ap.add_argument("--cache", type=Path, default=ROOT / "runs" / "tradeoff")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=2020)
    args = ap.parse_args()

    sys.path.insert(0, str(HERE))
    import torch
    from _common import cached_eval, git_commit, machine, write_section

    from redsim.benchmark.report import mcnemar_exact, wilson_interval
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.episode.rules import protocol_rules
    from redsim.observation import ObservationConfig
    from redsim.policies import make_policy
    from redsim.policies.learned import SHIPPED, LearnedPolicy
    from redsim.policies.networks import check_grasp_threshold
    from redsim.training.evaluate import EvalConfig, EvalResult, evaluate_network, evaluate_policy

    torch.set_num_threads(1)
    for t in args.thresholds:
        check_grasp_threshold(t)
    if args.checkpoint is not None:
        policy = make_policy(
            args.policy, checkpoint=args.checkpoint, grasp_at_cap=args.grasp_at_cap or None
        )
    else:
        policy = make_policy(args.policy)
    if not isinstance(policy, LearnedPolicy):
        raise SystemExit(f"--policy {args.policy!r} is not a learned policy: {sorted(SHIPPED)}")
    sims: dict[int, EmbodiedSimulator] = {}

    def sim_for(n: int) -> EmbodiedSimulator:
        if n not in sims:
            sims[n] = EmbodiedSimulator(args.data, ObservationConfig(num_points=n))
        return sims[n]

    args.cache.mkdir(parents=True, exist_ok=True)
    weights = args.checkpoint if args.checkpoint is not None else SHIPPED[args.policy]
    stamp = weights.stat().st_mtime
    # cache names: the shipped weights by policy name, a run's by its folder
    who = (
        f"{args.policy}-shipped"
        if args.checkpoint is None
        else f"{args.checkpoint.parent.name}-{args.checkpoint.stem}"
    )

    def cached(split: str, name: str, fn: Any, newer_than: float = 0.0) -> EvalResult:
        tag = "paper" if split == "test" else f"paper-{split}"
        path = args.cache / f"{tag}_{name}_{args.episodes}_{args.eval_seed}.npz"
        r: EvalResult = cached_eval(path, fn, newer_than)
        print(f"{split} {name}: {r.success_rate:.3f} in {r.steps.mean():.2f} steps", flush=True)
        return r

    def config(split: str) -> EvalConfig:
        return EvalConfig(split=split, episodes=args.episodes, seed=args.eval_seed,
                          episode=protocol_rules("paper", achievable_only=True))  # fmt: skip

    rules: list[float | None] = [None, *sorted(set(args.thresholds))]
    shipped_rule = policy.grasp_threshold
    cap = bool(policy.grasp_at_cap)
    n_points = policy.observation_config.num_points
    res: dict[str, dict[str, EvalResult]] = {"val": {}, "test": {}}
    for split in args.splits:
        for thr in rules:
            name = f"{who}{'-gac' if cap else ''}" + (f"-g{thr:g}" if thr is not None else "")
            res[split][_label(thr)] = cached(
                split,
                name,
                lambda split=split, thr=thr: evaluate_network(
                    policy.net, sim_for(n_points), config(split),
                    grasp_at_cap=cap, grasp_threshold=thr,
                ),
                stamp,
            )  # fmt: skip
        for b in BASELINES if split == "test" else BASELINES[:1]:

            def make(i: int, b: str = b, split: str = split) -> Any:
                return make_policy(b, seed=i, delta=config(split).episode.delta)

            n = 1024 if b == "info-gain" else 256
            res[split][b] = cached(
                split, b, lambda make=make, n=n, split=split: evaluate_policy(
                    make, sim_for(n), config(split))
            )  # fmt: skip

    if set(args.splits) != {"val", "test"}:
        return  # printed above; the table needs both splits
    og_val = float(res["val"]["oracle-greedy"].steps.mean())
    og_test = float(res["test"]["oracle-greedy"].steps.mean())
    within = [r for r in map(_label, rules) if res["val"][r].steps.mean() <= og_val + VIEWS_MARGIN]
    chosen = max(within, key=lambda r: res["val"][r].success_rate) if within else None

    def cell(r: EvalResult) -> str:
        k, n = int(r.success.sum()), len(r.success)
        lo, hi = wilson_interval(k, n)
        return f"{k / n:.3f} [{lo:.3f}, {hi:.3f}]"

    def paired(a: EvalResult, b: EvalResult) -> str:
        a_only = int((a.success & ~b.success).sum())
        b_only = int((b.success & ~a.success).sum())
        return f"{mcnemar_exact(a_only, b_only):.2g} ({a_only} / {b_only})"

    m = machine()
    lines = [
        f"## Success against views: `{args.policy if args.checkpoint is None else who}`'s grasp rule (`benchmarks/viewpoint_tradeoff.py`)",
        "",
        f"Commit `{git_commit()}`, {m.get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}. "
        f"`{args.data}`, protocol `paper` with the achievable filter, the same "
        f"{args.episodes} seeded episodes (seed {args.eval_seed}) for every row of a split; "
        f"{n_points} points per view; grasping at the step cap: {'yes' if cap else 'no'}. "
        f"Rows: {'the shipped weights' if args.checkpoint is None else f'the weights {args.checkpoint}'} with each grasp rule (argmax: grasp when it is the most "
        "probable action; a threshold: grasp only above that grasp probability, else the "
        "most probable move). Test pairs: McNemar's exact p (episodes only this rule / only "
        "the baseline solves).",
        "",
        "| rule | validation success | validation steps | test success (95 % Wilson) | test steps "
        "| vs oracle-greedy (test) | vs info-gain (test) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for thr in rules:
        r = _label(thr)
        v, t = res["val"][r], res["test"][r]
        tags = [
            s
            for s, ok in (
                ("shipped", args.checkpoint is None and thr == shipped_rule),
                ("views goal", r == chosen),
            )
            if ok
        ]
        name = r + (f" ({', '.join(tags)})" if tags else "")
        lines.append(
            f"| {name} | {v.success_rate:.3f} | {v.steps.mean():.2f} | {cell(t)} | "
            f"{t.steps.mean():.2f} | {paired(t, res['test']['oracle-greedy'])} | "
            f"{paired(t, res['test']['info-gain'])} |"
        )
    for b in BASELINES:
        t = res["test"][b]
        vb = res["val"].get(b)
        lines.append(
            f"| `{b}` (privileged) | {f'{vb.success_rate:.3f}' if vb else '-'} | "
            f"{f'{vb.steps.mean():.2f}' if vb else '-'} | {cell(t)} | {t.steps.mean():.2f} | - | - |"
        )
    lines.append("")
    if chosen is None:
        lines.append(
            f"Views goal (issue 13, mean views <= oracle-greedy + {VIEWS_MARGIN:g}): no rule is "
            f"within oracle-greedy's validation steps + {VIEWS_MARGIN:g} ({og_val + VIEWS_MARGIN:.2f})."
        )
    else:
        t = res["test"][chosen]
        ok = t.steps.mean() <= og_test + VIEWS_MARGIN
        lines.append(
            f"Views goal (issue 13, mean views <= oracle-greedy + {VIEWS_MARGIN:g}): the most "
            f"successful rule within {og_val + VIEWS_MARGIN:.2f} validation steps is {chosen}; "
            f"on test it takes {t.steps.mean():.2f} steps against oracle-greedy's "
            f"{og_test:.2f} + {VIEWS_MARGIN:g} ({'**within**' if ok else '**not within**'}), "
            f"at {t.success_rate:.3f} success (the {'shipped' if args.checkpoint is None else 'argmax'} rule: "
            f"{res['test'][_label(shipped_rule)].success_rate:.3f} in "
            f"{res['test'][_label(shipped_rule)].steps.mean():.2f} steps)."
        )
    md = "\n".join(lines) + "\n"
    payload = {
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
        "rows": {
            split: {
                k: {"success": r.success_rate, "steps": float(r.steps.mean())}
                for k, r in rs.items()
            }
            for split, rs in res.items()
        },
        "views_goal_rule": chosen,
    }
    # a run's table gets its own section: the shipped policy's stays as it is
    section = "viewpoint_tradeoff" if args.checkpoint is None else f"viewpoint_tradeoff_{who}"
    write_section(section, md, payload)
    print(md)


def _label(thr: float | None) -> str:
    return "argmax" if thr is None else f"threshold {thr:g}"


if __name__ == "__main__":
    main()
