"""Ship a trained PointNet-A2C run as the package's default weights, with a model card.

Usage: python benchmarks/ship_viewpoint.py --run runs/ship/pointnet-a2c-s0 --data data/red

Evaluates the run's best-validation checkpoint on the validation and test splits
(the same seeded episodes as benchmarks/train_viewpoint.py), strips the training
state and writes redsim/policies/weights/pointnet_a2c.pt and MODEL_CARD.md beside it
(data, seed, command, config, metrics, size, commit).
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
        "--run", type=Path, required=True, help="a finished pointnet-a2c run folder"
    )
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--eval-seed", type=int, default=2020)
    parser.add_argument("--command", default="", help="the training command, for the card")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    from _common import git_commit

    from redsim import io
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.observation import ObservationConfig
    from redsim.policies.learned import SHIPPED
    from redsim.policies.networks import num_parameters
    from redsim.training import checkpoint as ckpt
    from redsim.training.evaluate import EvalConfig, evaluate_network

    summary = json.loads((args.run / "summary.json").read_text())
    config = summary["config"]
    if config["method"] != "pointnet-a2c":
        sys.exit(f"{args.run} is a {config['method']} run, not pointnet-a2c")
    payload = ckpt.load(args.run / "best.pt")
    net = ckpt.network_from_payload(payload, source=str(args.run / "best.pt"))
    sim = EmbodiedSimulator(args.data, ObservationConfig(num_points=config["num_points"]))
    metrics = {}
    for split in ("val", "test"):
        cfg = EvalConfig(split=split, episodes=args.episodes, seed=args.eval_seed)
        metrics[split] = evaluate_network(net, sim, cfg).summary()
        print(split, metrics[split])
    dst = SHIPPED["pointnet-a2c"]
    payload["train_state"] = None
    payload["metrics"] = {
        **metrics,
        "selected_at_step": summary["best_val"]["step"],
        "eval_episodes": args.episodes,
        "eval_seed": args.eval_seed,
    }
    command = args.command or (
        f"redsim train viewpoint --policy pointnet-a2c --data {config['data']} "
        f"--seed {config['seed']} --steps {config['steps']} --out {args.run}"
    )
    payload["run"] = {**payload.get("run", {}), "command": command, "shipped_commit": git_commit()}
    ckpt.save(dst, payload)
    size = dst.stat().st_size
    te, va = metrics["test"], metrics["val"]
    card = f"""# Model card: `pointnet-a2c` (shipped default weights)

`make_policy("pointnet-a2c")` loads `pointnet_a2c.pt` from this folder; no training step.

| | |
|---|---|
| method | PointNet actor-critic trained by A2C with GAE (redsim.training) |
| network | {json.dumps(payload["network"])} |
| parameters | {num_parameters(net):,} ({size / 2**20:.2f} MB file) |
| observation | {config["num_points"]} points of the stride-3 view cloud: camera-frame xyz [m] + target flag (+1 / -1), as the Real Embodied Simulator gives them |
| actions | redsim encoding L R U D GRASP = 0..4; greedy (argmax) in evaluation mode |
| data | generated RED-format dataset `{config["data"]}` ({len(sim.scene_ids)} scenes, 480 x 640), train split for training, val split for model selection |
| task | delta = {config["delta"]}, step cap 20, start view uniform, target = least visible object at the start view among those some view shows with psi > delta (`achievable_only`) |
| seed | {config["seed"]} |
| training | {summary["steps"]:,} environment steps in {summary["wall_s"] / 60:.1f} min; selected at step {summary["best_val"]["step"]:,} (best validation success) |
| A2C | {json.dumps(config["a2c"])} |
| command | `{command}` |
| training commit | `{payload["provenance"]["git_commit"]}` |

## Metrics ({args.episodes} seeded episodes per split, seed {args.eval_seed})

| split | success (psi > {config["delta"]} at grasp) | 95 % CI | mean steps | mean steps of successes | grasp rate |
|---|---|---|---|---|---|
| val | {va["success_rate"]:.3f} | +- {va["success_ci95"]:.3f} | {va["mean_steps"]:.2f} | {va["mean_steps_success"]:.2f} | {va["grasp_rate"]:.3f} |
| test | {te["success_rate"]:.3f} | +- {te["success_ci95"]:.3f} | {te["mean_steps"]:.2f} | {te["mean_steps_success"]:.2f} | {te["grasp_rate"]:.3f} |

Limits: trained and evaluated on generated data only (no sensor noise, oracle target
masks); the baselines and the 5-seed comparison are in benchmarks/RESULTS.md
(section `train_viewpoint`) and docs/viewpoint.md.
"""
    io.atomic_write_text(dst.parent / "MODEL_CARD.md", card)
    for path in (dst, dst.parent / "MODEL_CARD.md"):
        path.chmod(0o644)  # atomic writes are private (0600); package data is world-readable
    print(f"wrote {dst} ({size / 2**20:.2f} MB) and {dst.parent / 'MODEL_CARD.md'}")


if __name__ == "__main__":
    main()
