"""What one view's target statistics tell about psi > delta, offline.

Usage: python benchmarks/viewpoint_stats_offline.py --data data/red [--steps 3000]

For every (scene, view, target) of the training scenes where the target is seen and
achievable (some view shows it with psi > 0.9), the simulator's table of
:func:`redsim.policies.networks.target_statistics`; a small MLP (7-64-64-1) learns
psi > 0.9 from them (or from a subset of the columns), and is scored on the validation
scenes: accuracy, the share of views with psi in (0.7, 0.9] it calls good, and its
recall on the good views. Prints a table (docs/viewpoint_results.md quotes it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from redsim.envs import EmbodiedSimulator
from redsim.observation import ObservationConfig

SUBSETS = {"area+seen": [0, 1], "area+seen+compactness": [0, 1, 2], "all seven": list(range(7))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    sim = EmbodiedSimulator(args.data, ObservationConfig(num_points=256), progress=True)
    first = np.array([int(sim.instance_ids[0][0])])
    sim._lookup_target_stats(np.array([0]), first)  # builds or loads the table
    table = sim._target_stats
    assert table is not None

    def rows(split: str) -> tuple[torch.Tensor, torch.Tensor]:
        idx = [sim.scene_index(s) for s in sim.reader.split(split)]
        x, psi = table[idx], sim.visibility[idx]
        keep = (psi.max(axis=1, keepdims=True) > 0.9) & (x[..., 1] > 0)
        return torch.from_numpy(x[keep]), torch.from_numpy(psi[keep].astype(np.float32))

    x_tr, y_tr = rows("train")
    x_va, y_va = rows("val")
    print(f"{len(x_tr)} training states, {len(x_va)} validation states")
    print("| statistics | val accuracy | called good, psi in (0.7, 0.9] | recall on psi > 0.9 |")
    print("|---|---:|---:|---:|")
    for name, cols in SUBSETS.items():
        torch.manual_seed(args.seed)
        net = torch.nn.Sequential(
            torch.nn.Linear(len(cols), 64), torch.nn.ReLU(),
            torch.nn.Linear(64, 64), torch.nn.ReLU(), torch.nn.Linear(64, 1),
        )  # fmt: skip
        opt = torch.optim.Adam(net.parameters(), 3e-3)
        for _ in range(args.steps):
            i = torch.randint(0, len(x_tr), (1024,))
            logit = net(x_tr[i][:, cols]).squeeze(1)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                logit, (y_tr[i] > 0.9).float()
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            good_call = net(x_va[:, cols]).squeeze(1) > 0
        good, border = y_va > 0.9, (y_va > 0.7) & (y_va <= 0.9)
        acc = float((good_call == good).float().mean())
        print(
            f"| {name} | {acc:.3f} | {float(good_call[border].float().mean()):.3f} | "
            f"{float(good_call[good].float().mean()):.3f} |"
        )


if __name__ == "__main__":
    main()
