"""Viewpoint policies compared on one dataset split, paired episode by episode.

Usage:
  python benchmarks/viewpoint_compare.py --data data/red_v3 --split val \\
      --policy new=pointnet-dagger-a2c:runs/vp5/RUN/best.pt \\
      --policy pointnet-dagger-a2c --policy pointnet-dagger --baseline info-gain \\
      [--reference new] [--section viewpoint_fresh] [--cache runs/compare]

Each ``--policy`` is a learned policy: a shipped name (its weights, grasp threshold and
grasp at the cap as shipped) or ``LABEL=NAME:CHECKPOINT`` (a run's weights loaded as
``NAME``; ``--grasp-at-cap`` and ``--grasp-threshold`` set their rule, argmax by
default). Each ``--baseline`` is any other policy by name (the privileged ones get the
protocol's delta). All play the same seeded episodes of ``--split`` (protocol ``paper``
with the achievable filter by default); every row is paired with ``--reference``
(McNemar's exact test). For choosing on data no policy was chosen on (fresh scenes), or
a plain comparison. Per-episode outcomes are cached in ``--cache``; writes the RESULTS.md
section ``--section`` and results/<section>.json (commit, machine, arguments).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PRIVILEGED = ("oracle-greedy", "oracle-path", "info-gain")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--policy", action="append", default=[], help="NAME or LABEL=NAME:CKPT")
    ap.add_argument("--baseline", action="append", default=[], help="a policy by name")
    ap.add_argument("--reference", default=None, help="the row the others are paired with")
    ap.add_argument("--grasp-at-cap", action="store_true", help="checkpoints: grasp at the cap")
    ap.add_argument("--grasp-threshold", type=float, default=None, help="checkpoints' rule")
    ap.add_argument("--protocol", default="paper", choices=("paper", "released"))
    ap.add_argument("--all-targets", action="store_true")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=2020)
    ap.add_argument("--section", default="viewpoint_compare")
    ap.add_argument("--cache", type=Path, default=ROOT / "runs" / "compare")
    args = ap.parse_args()

    sys.path.insert(0, str(HERE))
    import torch
    from _common import cached_eval, git_commit, machine, write_section

    from redsim.benchmark.report import mcnemar_exact, wilson_interval
    from redsim.dataset.readers import open_dataset
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.episode.rules import protocol_rules
    from redsim.errors import InvalidValueError
    from redsim.observation import ObservationConfig
    from redsim.policies import make_policy
    from redsim.policies.learned import SHIPPED, LearnedPolicy
    from redsim.training.evaluate import EvalConfig, EvalResult, evaluate_network, evaluate_policy

    torch.set_num_threads(1)
    rules = protocol_rules(args.protocol, achievable_only=not args.all_targets)
    config = EvalConfig(split=args.split, episodes=args.episodes, seed=args.eval_seed,
                        episode=rules)  # fmt: skip
    sims: dict[int, EmbodiedSimulator] = {}

    def sim_for(n: int) -> EmbodiedSimulator:
        if n not in sims:
            sims[n] = EmbodiedSimulator(args.data, ObservationConfig(num_points=n))
        return sims[n]

    tag = f"{args.data.name}-{args.split}-{args.protocol}{'-all' if args.all_targets else ''}"
    args.cache.mkdir(parents=True, exist_ok=True)
    rows: dict[str, EvalResult] = {}
    described: dict[str, str] = {}
    for spec in args.policy:
        label, _, rest = spec.partition("=")
        name, _, checkpoint = (rest or label).partition(":")
        if checkpoint:
            policy = make_policy(name, checkpoint=checkpoint,
                                 grasp_at_cap=args.grasp_at_cap or None,
                                 grasp_threshold=args.grasp_threshold)  # fmt: skip
            weights = Path(checkpoint)
        else:
            if name not in SHIPPED:
                raise InvalidValueError(
                    f"--policy {name!r} has no shipped weights: {sorted(SHIPPED)}"
                )
            policy, weights = make_policy(name), SHIPPED[name]
        if not isinstance(policy, LearnedPolicy):
            raise InvalidValueError(f"--policy {name!r} is not a learned policy")
        rule = "argmax" if policy.grasp_threshold is None else f"g{policy.grasp_threshold:g}"
        key = f"{label}-{weights.parent.name}-{weights.stem}-{rule}{'-gac' if policy.grasp_at_cap else ''}"
        path = args.cache / f"{tag}_{key}_{args.episodes}_{args.eval_seed}.npz"
        rows[label] = cached_eval(
            path,
            lambda p=policy: evaluate_network(
                p.net, sim_for(p.observation_config.num_points), config,
                grasp_at_cap=p.grasp_at_cap, grasp_threshold=p.grasp_threshold,
            ),
            weights.stat().st_mtime,
        )  # fmt: skip
        described[label] = (
            f"`{name}`, {'the shipped weights' if not checkpoint else f'`{checkpoint}`'}, "
            f"{'argmax' if policy.grasp_threshold is None else f'threshold {policy.grasp_threshold:g}'}"
            f"{', grasping at the cap' if policy.grasp_at_cap else ''}"
        )
        print(f"{label}: {rows[label].success_rate:.3f} in {rows[label].steps.mean():.2f} steps")
    for b in args.baseline:
        kw = {"delta": rules.delta} if b in PRIVILEGED else {}
        n = 1024 if b.startswith("info-gain") else 256
        path = args.cache / f"{tag}_{b}_{args.episodes}_{args.eval_seed}.npz"
        rows[b] = cached_eval(
            path,
            lambda b=b, kw=kw, n=n: evaluate_policy(
                lambda i: make_policy(b, seed=i, **kw), sim_for(n), config
            ),
        )  # fmt: skip
        described[b] = f"`{b}`" + (" (privileged)" if b in PRIVILEGED else "")
        print(f"{b}: {rows[b].success_rate:.3f} in {rows[b].steps.mean():.2f} steps")
    if not rows:
        raise InvalidValueError("give at least one --policy or --baseline")
    ref = args.reference or next(iter(rows))
    if ref not in rows:
        raise InvalidValueError(f"--reference {ref!r} is not a row: {list(rows)}")

    # every row may come from the cache, with no simulator opened
    n_scenes = len(open_dataset(args.data).split(args.split))
    lines = [
        f"## Viewpoint policies on `{args.data}` ({args.split}), paired (`benchmarks/viewpoint_compare.py`)",
        "",
        f"Commit `{git_commit()}`, {machine().get('cpu', 'unknown CPU')}, {time.strftime('%Y-%m-%d')}. "
        f"The same {args.episodes} seeded episodes (seed {args.eval_seed}) of the {n_scenes} "
        f"`{args.split}` scenes for every row; protocol `{args.protocol}`"
        f"{', all targets' if args.all_targets else ', achievable filter'}. Each row is paired "
        f"with `{ref}` (McNemar's exact p; episodes only it / only the row solves).",
        "",
        "| row | policy | success (95 % Wilson) | mean steps | vs the reference |",
        "|---|---|---:|---:|---:|",
    ]
    a = rows[ref].success
    for label, r in rows.items():
        k = int(r.success.sum())
        lo, hi = wilson_interval(k, len(r.success))
        if label == ref:
            versus = "-"
        else:
            only_ref, only_row = int((a & ~r.success).sum()), int((r.success & ~a).sum())
            versus = f"{mcnemar_exact(only_ref, only_row):.2g} ({only_ref} / {only_row})"
        lines.append(
            f"| {label} | {described[label]} | {k / len(r.success):.3f} [{lo:.3f}, {hi:.3f}] | "
            f"{r.steps.mean():.2f} | {versus} |"
        )
    md = "\n".join(lines) + "\n"
    payload = {
        "git_commit": git_commit(),
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
        "rows": {
            k: {"success": r.success_rate, "steps": float(r.steps.mean())} for k, r in rows.items()
        },
        "reference": ref,
    }
    write_section(args.section, md, payload)
    print(md)


if __name__ == "__main__":
    main()
