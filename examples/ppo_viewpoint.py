"""PPO from stable-baselines3 on ``redsim/Viewpoint-v0`` (an example, not part of redsim).

    pip install -e ".[sb3]"                 # gymnasium + stable-baselines3
    python examples/ppo_viewpoint.py --data data/red --minutes 10

Without ``--data`` a small dataset (12 scenes at 120 x 160, about 2 min on two cores)
is generated under ``$REDSIM_DATA`` (default ``~/.cache/redsim``) the first time.
Every rollout prints the mean return and viewpoint success of the episodes it
finished; at the end the first and last fifth of the run are compared. The
observation is the (N, 4) point cloud flattened into an MLP: the simplest thing that
runs, not the paper's PointNet (``redsim train viewpoint`` trains that).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="RED-format dataset folder")
    parser.add_argument("--minutes", type=float, default=10.0, help="wall-clock budget")
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--points", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--split", default="train")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError:
        print('this example needs stable-baselines3: pip install -e ".[sb3]"', file=sys.stderr)
        return 2
    import numpy as np

    from redsim import paths
    from redsim.dataset import generate as gen
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.gym import ViewpointGymEnv
    from redsim.observation import ObservationConfig

    torch.set_num_threads(1)
    data = args.data
    if data is None:
        data = paths.data_dir() / "examples" / "red_12x120x160"
        cfg = gen.GenerateConfig(scenes=12, seed=2020, height=120, width=160)
        gen.generate(data, cfg, workers=2, progress=True)
    sim = EmbodiedSimulator(data, ObservationConfig(num_points=args.points))
    venv = make_vec_env(
        ViewpointGymEnv,
        n_envs=args.envs,
        seed=args.seed,
        env_kwargs={"simulator": sim, "split": args.split},
    )
    log: list[tuple[float, int, float, float]] = []  # (wall s, steps, mean return, success)
    t0 = time.perf_counter()

    class Report(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.successes: list[float] = []

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self.returns.append(float(info["episode"]["r"]))
                    self.successes.append(float(info["success"]))
            return time.perf_counter() - t0 < args.minutes * 60

        def _on_rollout_end(self) -> None:
            if self.returns:
                row = (time.perf_counter() - t0, self.num_timesteps,
                       float(np.mean(self.returns)), float(np.mean(self.successes)))  # fmt: skip
                log.append(row)
                print(f"{row[0]:6.0f} s {row[1]:8d} steps: mean return {row[2]:7.3f}, "
                      f"success {row[3]:.2f} ({len(self.returns)} episodes)", flush=True)  # fmt: skip
                self.returns, self.successes = [], []

    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=512, learning_rate=3e-4,
                gamma=0.99, seed=args.seed, verbose=0, device="cpu")  # fmt: skip
    model.learn(total_timesteps=10**9, callback=Report())
    if len(log) >= 5:
        k = max(1, len(log) // 5)
        first = np.mean([r[2] for r in log[:k]])
        last = np.mean([r[2] for r in log[-k:]])
        s_first = np.mean([r[3] for r in log[:k]])
        s_last = np.mean([r[3] for r in log[-k:]])
        print(f"mean return, first fifth {first:.3f} -> last fifth {last:.3f}; "
              f"success {s_first:.2f} -> {s_last:.2f}; {log[-1][1]} steps in {log[-1][0]:.0f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
