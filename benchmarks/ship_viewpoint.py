"""Ship a trained run (PointNet-A2C, -DAgger or -DAgger-A2C) as package weights, with a model card.

Usage: python benchmarks/ship_viewpoint.py --run runs/ship/pointnet-a2c-s0 --data data/red
       [--name pointnet-dagger-a2c] [--grasp-at-cap]

``--name`` ships under another registered policy than the run's method (a DAgger
student fine-tuned by A2C is a ``pointnet-a2c`` run with ``--init``: ship it as
``pointnet-dagger-a2c``); ``--grasp-at-cap`` stores that the policy grasps with its
last allowed action, and the metrics are measured so.

Evaluates the run's best-validation checkpoint on the validation and test splits
(the same seeded episodes as benchmarks/train_viewpoint.py), strips the training
state and writes the method's file of redsim/policies/weights/ (pointnet_a2c.pt,
pointnet_dagger.pt) and its model card beside it (MODEL_CARD.md for pointnet-a2c,
MODEL_CARD_pointnet_dagger.md; data, seed, command, config, metrics, size, commit).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--run", type=Path, required=True, help="a finished pointnet-a2c or -dagger run folder"
    )
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--eval-seed", type=int, default=2020)
    parser.add_argument(
        "--command", default="",
        help="the training commands, for the card, as Markdown (default: the run's command)",
    )  # fmt: skip
    parser.add_argument(
        "--data-label", default="",
        help="how the card names the dataset, as Markdown (default: the run's data path)",
    )  # fmt: skip
    parser.add_argument("--name", default=None, help="the shipped policy (default: the method)")
    parser.add_argument(
        "--section", default="train_viewpoint", help="the RESULTS.md section of the comparison"
    )
    parser.add_argument("--seed-choice", default="", help="why this seed, for the model card")
    parser.add_argument("--grasp-at-cap", action="store_true", help="grasp at the last step")
    parser.add_argument(
        "--grasp-threshold", type=float, default=None,
        help="grasp only above this grasp probability, else the most probable move",
    )  # fmt: skip
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    from _common import git_commit

    from redsim import io
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.episode.rules import EpisodeRules
    from redsim.observation import ObservationConfig
    from redsim.policies.learned import SHIPPED
    from redsim.policies.networks import num_parameters
    from redsim.training import checkpoint as ckpt
    from redsim.training.evaluate import EvalConfig, evaluate_network

    summary = json.loads((args.run / "summary.json").read_text())
    config = summary["config"]
    method = config["method"]
    name = args.name or method
    if name not in SHIPPED:
        sys.exit(f"{args.run}: {name} is not shipped; shipped policies: {', '.join(SHIPPED)}")
    rules = EpisodeRules(**config["episode"])
    payload = ckpt.load(args.run / "best.pt")
    net = ckpt.network_from_payload(payload, source=str(args.run / "best.pt"))
    sim = EmbodiedSimulator(
        args.data,
        ObservationConfig(
            num_points=config["num_points"],
            sampling=config.get("sampling", "window"),
            focus_points=config.get("focus_points", 0),
        ),
    )
    metrics = {}
    for split in ("val", "test"):
        cfg = EvalConfig(split=split, episodes=args.episodes, seed=args.eval_seed, episode=rules)
        metrics[split] = evaluate_network(
            net, sim, cfg, grasp_at_cap=args.grasp_at_cap, grasp_threshold=args.grasp_threshold
        ).summary()
        print(split, metrics[split])
    dst = SHIPPED[name]
    payload["train_state"] = None
    payload["act"] = {"grasp_at_cap": bool(args.grasp_at_cap)}
    if args.grasp_threshold is not None:
        payload["act"]["grasp_threshold"] = float(args.grasp_threshold)
    payload["metrics"] = {
        **metrics,
        "selected_at_step": summary["best_val"]["step"],
        "eval_episodes": args.episodes,
        "eval_seed": args.eval_seed,
    }
    default_command = (
        f"redsim train viewpoint --policy {method} --data {config['data']} "
        f"--seed {config['seed']} --steps {config['steps']} --out {args.run}"
        + (f" --hparams finetune --init {config['init']}" if config.get("init") else "")
    )
    command = args.command or default_command
    command_md = args.command or f"`{default_command}`"
    data_label = args.data_label or f"`{config['data']}` ({len(sim.scene_ids)} scenes, 480 x 640)"
    payload["run"] = {**payload.get("run", {}), "command": command, "shipped_commit": git_commit()}
    ckpt.save(dst, payload)
    size = dst.stat().st_size
    te, va = metrics["test"], metrics["val"]
    teacher = config["dagger"]["teacher"]
    how = {
        "pointnet-a2c": "PointNet actor-critic trained by A2C with GAE (redsim.training.a2c)",
        "pointnet-dagger": f"PointNet policy trained by DAgger with the privileged {teacher} "
        "teacher (redsim.training.dagger)",
        "pointnet-dagger-a2c": "PointNet policy trained by DAgger (redsim.training.dagger), then "
        "fine-tuned by A2C from the student's best checkpoint (redsim.training.a2c)",
    }[name]
    init = config.get("init") or ""
    stages = ""
    if init:  # the run started from another run's weights: describe that run too
        first = json.loads((Path(init).parent / "summary.json").read_text())
        fc = first["config"]
        stages = (
            f"| first stage | `{fc['method']}`, {first['steps']:,} steps in "
            f"{first['wall_s'] / 60:.1f} min wall with one torch thread, selected at step "
            f"{first['best_val']['step']:,}; settings {json.dumps(fc[fc['method'].split('-')[1]])} |\n"
        )
    unit = "environment steps" if method.endswith("a2c") else "gradient steps"
    algo = "a2c" if method.endswith("a2c") else "dagger"
    act = (
        "greedy (argmax) in evaluation mode"
        if args.grasp_threshold is None
        else f"greedy in evaluation mode: grasps only where its grasp probability exceeds "
        f"{args.grasp_threshold:g}, else its most probable move"
    )
    if args.grasp_at_cap:
        act += "; grasps with its last allowed action (step cap)"
    stats = (
        "; and the seven statistics of the target mask's outline in the depth and target-mask "
        "grid images (`redsim.policies.networks.target_statistics`: area, compactness, the "
        "shares of the outline at the image edge, at missing depth and in front of a nearer "
        "surface), so the live policy reads the grid images too"
        if payload["network"].get("target_stats")
        else ""
    )
    card = f"""# Model card: `{name}` (shipped weights)

`make_policy("{name}")` loads `{dst.name}` from this folder; no training step.

| | |
|---|---|
| method | {how} |
| network | {json.dumps(payload["network"])} |
| parameters | {num_parameters(net):,} ({size / 2**20:.2f} MB file) |
| observation | {config["num_points"]} points of the stride-3 view cloud: camera-frame xyz [m] + target flag (+1 / -1), as the Real Embodied Simulator gives them{stats} |
| actions | redsim encoding L R U D GRASP = 0..4; {act} |
| data | generated RED-format dataset {data_label}, train split for training, val split for model selection |
| task | {json.dumps(config["episode"])} (delta {rules.delta}, step cap {rules.max_steps}, start view uniform) |
| seed | {config["seed"]}{f" ({args.seed_choice})" if args.seed_choice else ""} |
{stages}| training | {summary["steps"]:,} {unit} in {summary["wall_s"] / 60:.1f} min wall with one torch thread; selected at step {summary["best_val"]["step"]:,} (best validation success) |
| {algo} settings | {json.dumps(config[algo])} |
| command | {command_md} |
| training commit | `{payload["provenance"]["git_commit"]}` |

## Metrics ({args.episodes} seeded episodes per split, seed {args.eval_seed})

| split | success (psi > {rules.delta} at grasp) | 95 % CI | mean steps | mean steps of successes | grasp rate |
|---|---|---|---|---|---|
| val | {va["success_rate"]:.3f} | +- {va["success_ci95"]:.3f} | {va["mean_steps"]:.2f} | {va["mean_steps_success"]:.2f} | {va["grasp_rate"]:.3f} |
| test | {te["success_rate"]:.3f} | +- {te["success_ci95"]:.3f} | {te["mean_steps"]:.2f} | {te["mean_steps_success"]:.2f} | {te["grasp_rate"]:.3f} |

Limits: trained and evaluated on generated data only (no sensor noise, oracle target
masks); the baselines and the seed comparison are in benchmarks/RESULTS.md
(section `{args.section}`) and docs/viewpoint.md (the experiments: docs/viewpoint_results.md).
"""
    card_path = dst.parent / (
        "MODEL_CARD.md" if name == "pointnet-a2c" else f"MODEL_CARD_{name.replace('-', '_')}.md"
    )
    io.atomic_write_text(card_path, card)
    for path in (dst, card_path):
        path.chmod(0o644)  # atomic writes are private (0600); package data is world-readable
    print(f"wrote {dst} ({size / 2**20:.2f} MB) and {card_path}")


if __name__ == "__main__":
    main()
