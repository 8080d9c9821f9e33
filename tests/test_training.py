"""Training of the viewpoint policies: GAE, A2C, imitation, run folders, resume, evaluation."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from redsim.envs.simulator import EmbodiedSimulator
from redsim.errors import InvalidValueError, RedsimError
from redsim.observation import ObservationConfig
from redsim.policies import make_policy
from redsim.training import checkpoint as ckpt
from redsim.training.a2c import CPU_RECIPE, HPARAMS, A2CConfig, gae
from redsim.training.evaluate import EvalConfig, evaluate_network, evaluate_policy
from redsim.training.imitation import Demonstrations
from redsim.training.run import TrainConfig, make_config, train

NUM_POINTS = 128


@pytest.fixture(scope="module")
def sim(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbodiedSimulator:
    return EmbodiedSimulator(
        dataset_dir,
        ObservationConfig(num_points=NUM_POINTS),
        cache_dir=tmp_path_factory.mktemp("c"),
    )


def _config(dataset_dir: Path, **kw: object) -> TrainConfig:
    base = dict(
        data=str(dataset_dir),
        num_points=NUM_POINTS,
        eval_episodes=20,
        threads=1,
    )
    base.update(kw)
    return make_config(str(base.pop("method", "pointnet-a2c")), **base)  # type: ignore[arg-type]


def test_gae_matches_a_brute_force_sum() -> None:
    """GAE(gamma, lambda) equals sum_l (gamma lambda)^l delta_{t+l}, cut at episode ends."""
    rng = np.random.default_rng(0)
    steps, envs, gamma, lam = 7, 3, 0.9, 0.8
    r = rng.normal(size=(steps, envs))
    v = rng.normal(size=(steps, envs))
    d = (rng.random((steps, envs)) < 0.3).astype(float)
    last = rng.normal(size=envs)
    adv = gae(*(torch.tensor(x, dtype=torch.float64) for x in (r, v, d, last)), gamma, lam).numpy()
    nxt = np.vstack([v[1:], last[None]])
    delta = r + gamma * nxt * (1 - d) - v
    for t in range(steps):
        for b in range(envs):
            total, w = 0.0, 1.0
            for u in range(t, steps):
                total += w * delta[u, b]
                if d[u, b]:
                    break
                w *= gamma * lam
            assert adv[t, b] == pytest.approx(total)
    # lambda = 1: advantages + values are the bootstrapped discounted returns
    adv1 = gae(*(torch.tensor(x, dtype=torch.float64) for x in (r, v, d, last)), gamma, 1.0).numpy()
    ret = np.zeros(envs)
    ret_next = last.copy()
    for t in reversed(range(steps)):
        ret = r[t] + gamma * ret_next * (1 - d[t])
        assert np.allclose(adv1[t] + v[t], ret)
        ret_next = ret


def test_configs_validate_and_round_trip(dataset_dir: Path) -> None:
    """Bad settings raise RedsimError with the reason; TrainConfig survives JSON."""
    cfg = _config(dataset_dir, steps=640)
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert cfg.a2c == CPU_RECIPE  # the CPU recipe by default
    assert _config(dataset_dir, hparams="paper").a2c == A2CConfig() == HPARAMS["paper"]
    with pytest.raises(RedsimError, match="hyper-parameter set"):
        _config(dataset_dir, hparams="nope")
    with pytest.raises(RedsimError, match="unknown training method"):
        make_config("pointnet-ppo", data=str(dataset_dir))
    with pytest.raises(InvalidValueError, match="--expert"):
        make_config("cnn-il", data=str(dataset_dir))
    with pytest.raises(InvalidValueError, match="imitation"):
        make_config("pointnet-a2c", data=str(dataset_dir), expert="x.pt")
    with pytest.raises(InvalidValueError):
        A2CConfig(lr=0.0)
    with pytest.raises(InvalidValueError, match="move_cost"):
        A2CConfig(move_cost=float("nan"))
    with pytest.raises(InvalidValueError, match="--move-cost"):
        make_config("pointnet-dagger", data=str(dataset_dir), move_cost=0.02)
    assert make_config("pointnet-a2c", data=str(dataset_dir), move_cost=0.02).a2c.move_cost == 0.02


def test_the_learners_reward_adds_only_the_configured_shaping() -> None:
    """The move cost is charged for every move and never for the grasp; a timeout scored as
    a failed grasp adds psi - 1.5 at the cap; without shaping the task's reward is kept."""
    from redsim.training.a2c import learner_reward

    reward = np.array([0.1, -0.2, 0.25, 0.0])
    actions = np.array([0, 3, 4, 1])  # L, D, grasp, R
    info = {"truncated": np.array([False, False, False, True]), "psi": np.array([0.5] * 4)}
    assert np.array_equal(learner_reward(A2CConfig(), reward, actions, info), reward)
    shaped = learner_reward(A2CConfig(move_cost=0.05), reward, actions, info)
    assert np.allclose(shaped, [0.05, -0.25, 0.25, -0.05])
    both = learner_reward(
        A2CConfig(move_cost=0.05, timeout_as_failed_grasp=True), reward, actions, info
    )
    assert np.allclose(both, [0.05, -0.25, 0.25, -0.05 + 0.5 - 1.5])


def test_evaluation_uses_the_same_episodes_for_every_policy(sim: EmbodiedSimulator) -> None:
    """Two evaluations with one EvalConfig play the same episodes: `initial` grasps at the
    start view, so its success equals psi > delta at the drawn start views; oracle-greedy
    is deterministic on its seeded ties and reproduces itself."""
    config = EvalConfig(split="all", episodes=60, seed=5)
    init = evaluate_policy(lambda i: make_policy("initial", seed=i), sim, config)
    assert np.all(init.steps == 1) and np.all(init.grasped)
    assert np.array_equal(init.success, init.final_psi > config.episode.delta)
    a = evaluate_policy(lambda i: make_policy("oracle-greedy", seed=i), sim, config)
    b = evaluate_policy(lambda i: make_policy("oracle-greedy", seed=i), sim, config)
    assert np.array_equal(a.success, b.success) and np.array_equal(a.steps, b.steps)
    assert a.success_rate >= init.success_rate
    s = a.summary()
    assert s["episodes"] == 60 and 0 < s["success_ci95"] < 0.2


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_a2c_run_writes_logs_checkpoints_and_resumes_exactly(
    dataset_dir: Path, sim: EmbodiedSimulator, tmp_path: Path
) -> None:
    """A run writes config, CSV logs, checkpoint/best/final and a summary with the commit;
    a run stopped early and resumed ends with the same weights as an uninterrupted one."""
    cfg = _config(dataset_dir, steps=1280, num_envs=8, eval_every=640)
    whole = train(cfg, tmp_path / "whole", progress=False, simulator=sim)
    assert whole.summary["complete"] and whole.summary["steps"] == 1280
    for name in ("config.json", "checkpoint.pt", "best.pt", "final.pt", "train.csv", "eval.csv"):
        assert (tmp_path / "whole" / name).is_file(), name
    evals = _read_csv(tmp_path / "whole" / "eval.csv")
    assert [int(r["step"]) for r in evals] == [0, 640, 1280]
    assert "git_commit" in json.loads((tmp_path / "whole" / "config.json").read_text())
    first = train(cfg, tmp_path / "split", progress=False, simulator=sim, stop_after_s=0.0)
    assert not first.summary["complete"] and first.summary["stopped_at"] < 1280
    again = train(cfg, tmp_path / "split", progress=False, simulator=sim)
    assert again.resumed and again.summary["steps"] == 1280
    a = ckpt.load(tmp_path / "whole" / "final.pt")["state_dict"]
    b = ckpt.load(tmp_path / "split" / "final.pt")["state_dict"]
    for k in a:
        assert torch.equal(a[k], b[k]), k

    def no_clock(rows: list[dict[str, str]]) -> list[dict[str, str]]:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "eval_s")} for r in rows]

    for name in ("train.csv", "eval.csv"):
        assert no_clock(_read_csv(tmp_path / "split" / name)) == no_clock(
            _read_csv(tmp_path / "whole" / name)
        )
    # resuming with other settings is refused
    with pytest.raises(ckpt.CheckpointError, match="other settings"):
        train(
            _config(dataset_dir, steps=1280, num_envs=4, eval_every=640),
            tmp_path / "split",
            progress=False,
            simulator=sim,
        )


def test_cli_run_survives_kill_9(dataset_dir: Path, tmp_path: Path) -> None:
    """`redsim train viewpoint` killed with SIGKILL after its first checkpoint, then run
    again with the same command, ends with the weights of an uninterrupted run."""
    args = [
        sys.executable, "-m", "redsim.cli", "train", "viewpoint", "--policy", "pointnet-a2c",
        "--data", str(dataset_dir), "--seed", "3", "--steps", "3200", "--envs", "8",
        "--num-points", str(NUM_POINTS), "--eval-every", "320", "--eval-episodes", "10",
        "--threads", "1", "--quiet",
    ]  # fmt: skip
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    out = tmp_path / "killed"
    proc = subprocess.Popen([*args, "--out", str(out)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        rows = _read_csv(out / "eval.csv") if (out / "eval.csv").is_file() else []
        if len(rows) >= 2:  # two evaluations, hence two checkpoints, are on disk
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "summary.json").exists()
    done = subprocess.run([*args, "--out", str(out)], env=env, capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "resumed" in done.stdout
    ref = subprocess.run([*args, "--out", str(tmp_path / "ref")], env=env, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert ref.returncode == 0, ref.stderr
    a = ckpt.load(out / "final.pt")["state_dict"]
    b = ckpt.load(tmp_path / "ref" / "final.pt")["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not list(out.glob(".*.tmp"))


def test_bad_cli_input_is_one_line(dataset_dir: Path, tmp_path: Path) -> None:
    """An unknown method or a missing expert exits 2 with one `redsim: error:` line."""
    from redsim.cli import main

    assert main(["train", "viewpoint", "--policy", "pointnet-dqn", "--data", str(dataset_dir),
                 "--out", str(tmp_path / "x")]) == 2  # fmt: skip
    assert main(["train", "viewpoint", "--policy", "pointnet-il", "--data", str(dataset_dir),
                 "--out", str(tmp_path / "y")]) == 2  # fmt: skip


def test_short_training_beats_random(
    dataset_dir: Path, sim: EmbodiedSimulator, tmp_path: Path
) -> None:
    """A short, seeded A2C run on the tiny dataset beats the random policy on held-out
    episodes of its training scene; imitation of it then trains from its demos."""
    cfg = _config(
        dataset_dir, steps=TINY_STEPS, num_envs=16, eval_every=TINY_STEPS, lr=TINY_LR,
        hparams="paper",
    )  # fmt: skip
    result = train(cfg, tmp_path / "rl", progress=False, simulator=sim)
    assert result.summary["complete"]
    net = ckpt.network_from_payload(ckpt.load(tmp_path / "rl" / "best.pt"))
    episodes = EvalConfig(split="train", episodes=200, seed=99)
    learned = evaluate_network(net, sim, episodes).success_rate
    rand = evaluate_policy(lambda i: make_policy("random", seed=i), sim, episodes).success_rate
    assert learned > rand + 0.1, (learned, rand)
    il_cfg = _config(
        dataset_dir, method="pointnet-il", steps=20, eval_every=20, trajectories=50,
        expert=str(tmp_path / "rl" / "best.pt"),
    )  # fmt: skip
    il = train(il_cfg, tmp_path / "il", progress=False, simulator=sim)
    demos = Demonstrations.load(tmp_path / "il" / "demos.npz")
    assert demos.num_trajectories == 50 and demos.info["expert_method"] == "pointnet-a2c"
    assert il.summary["complete"] and il.summary["steps"] == 20
    assert make_policy("pointnet-il", checkpoint=tmp_path / "il" / "best.pt") is not None


# The released hyper-parameters with a larger learning rate: on 3 scenes and 16k steps
# the CPU recipe (its auxiliary visibility loss above all) still never grasps greedily;
# it needs the full dataset and ~100k+ steps (docs/viewpoint.md).
TINY_STEPS = 16_000
TINY_LR = 1e-3


def test_model_selection_breaks_success_ties_by_the_mean_return() -> None:
    """Equal validation success (often 0 for every early evaluation on a small split)
    keeps the checkpoint with the higher mean return, not the first (the untrained net)."""
    from redsim.training.run import _rank

    untrained = {"val_success": 0.0, "val_mean_return": -18.3}
    trained = {"val_success": 0.0, "val_mean_return": -1.3}
    assert _rank(trained) > _rank(untrained)
    assert _rank({"val_success": 0.1, "val_mean_return": -30.0}) > _rank(trained)


def test_a_greedy_expert_acts_as_in_evaluation(sim: EmbodiedSimulator) -> None:
    """Demonstrations of a greedy expert are its argmax actions, with the grasp at the
    step cap its checkpoint acts with; without that grasp a policy that only moves has
    no successful episode to give, and the error says so."""
    from redsim.envs.viewpoint import ViewpointTaskConfig
    from redsim.policies.networks import build_network, network_config
    from redsim.training.imitation import collect

    torch.manual_seed(0)
    net = build_network(network_config("pointnet"))
    last = net.policy_head[-1]
    with torch.no_grad():  # the argmax is always action 0 (a move)
        last.weight.zero_()
        last.bias.copy_(torch.tensor([5.0, 0.0, 0.0, 0.0, 0.0]))
    task = ViewpointTaskConfig(split="train")
    demos = collect(net, sim, task, 4, num_envs=8, seed=3, deterministic=True, grasp_at_cap=True)
    cap = task.max_steps
    assert demos.num_trajectories == 4 and demos.info["grasp_at_cap"]
    for k in range(4):
        acts = demos.action[demos.offsets[k] : demos.offsets[k + 1]].tolist()
        assert acts == [0] * (cap - 1) + [4], acts
    again = collect(net, sim, task, 4, num_envs=8, seed=3, deterministic=True, grasp_at_cap=True)
    assert np.array_equal(again.view, demos.view) and np.array_equal(again.scene, demos.scene)
    with pytest.raises(InvalidValueError, match="succeeded in only 0 of"):
        collect(net, sim, task, 4, num_envs=8, seed=3, deterministic=True, max_episodes=16)


def test_the_greedy_expert_option_is_for_imitation_only(dataset_dir: Path) -> None:
    cfg = _config(dataset_dir, method="pointnet-il", expert="x.pt", greedy_expert=True)
    assert cfg.il.deterministic_expert
    assert not _config(dataset_dir, method="pointnet-il", expert="x.pt").il.deterministic_expert
    with pytest.raises(InvalidValueError, match="--greedy-expert are for the imitation"):
        _config(dataset_dir, method="pointnet-dagger", greedy_expert=True)
