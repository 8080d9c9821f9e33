"""Learned viewpoint policies: networks, checkpoints, the registry, the shipped weights."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from redsim.envs import NUM_ACTIONS, ViewpointEnv, ViewpointTaskConfig
from redsim.envs.simulator import EmbodiedSimulator
from redsim.errors import InvalidValueError, RedsimError, UnknownNameError
from redsim.observation import ObservationConfig
from redsim.policies import make_policy, policy_names
from redsim.policies import networks as nets
from redsim.policies.learned import SHIPPED, LearnedPolicy
from redsim.training import checkpoint as ckpt

NUM_POINTS = 256


@pytest.fixture(scope="module")
def sim(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbodiedSimulator:
    return EmbodiedSimulator(
        dataset_dir,
        ObservationConfig(num_points=NUM_POINTS),
        cache_dir=tmp_path_factory.mktemp("c"),
    )


def _checkpoint(path: Path, method: str, kind: str, seed: int = 0) -> Path:
    torch.manual_seed(seed)
    net = nets.build_network(nets.network_config(kind))
    payload = ckpt.make_payload(
        method, net, {"num_points": NUM_POINTS, "stride": 3, "normalize": False}, {"delta": 0.9}
    )
    return ckpt.save(path, payload)


def _observations(sim: EmbodiedSimulator, images: bool, n: int = 6) -> list[dict[str, np.ndarray]]:
    env = ViewpointEnv(sim, ViewpointTaskConfig(split="all", images=images), seed=3)
    ts = env.reset()
    out = [ts.observation]
    for a in range(n - 1):
        ts = env.step(a % 4)
        if ts.last():
            ts = env.reset()
        out.append(ts.observation)
    return out


def test_registry_lists_the_learned_policies() -> None:
    """The four learned methods are registered next to the baselines."""
    names = policy_names()
    for name in ("pointnet-a2c", "cnn-a2c", "pointnet-il", "cnn-il", "random", "oracle-greedy"):
        assert name in names


@pytest.mark.parametrize("kind", ["pointnet", "cnn"])
def test_network_outputs_match_the_env_specs(
    sim: EmbodiedSimulator, kind: str, tmp_path: Path
) -> None:
    """On ViewpointEnv observations a policy returns an int the action spec accepts; the
    network gives (B, 5) float32 logits and (B,) float32 values."""
    images = kind == "cnn"
    env = ViewpointEnv(sim, ViewpointTaskConfig(split="all", images=images), seed=0)
    ts = env.reset()
    for key, spec in env.observation_spec().items():
        spec.validate(ts.observation[key])
    policy = make_policy(
        f"{kind}-a2c", checkpoint=_checkpoint(tmp_path / "c.pt", f"{kind}-a2c", kind)
    )
    policy.reset(ts.observation)
    for _ in range(5):
        a = policy.act(ts.observation)
        assert isinstance(a, int)
        env.action_spec().validate(np.int64(a))
        ts = env.step(a)
        if ts.last():
            ts = env.reset()
            policy.reset(ts.observation)
    assert isinstance(policy, LearnedPolicy)
    batch = {k: np.stack([ts.observation[k]] * 3) for k in ts.observation}
    logits, value, state = policy.net(nets.obs_to_tensors(batch, policy.net.config))
    assert logits.shape == (3, NUM_ACTIONS) and logits.dtype == torch.float32
    assert value.shape == (3,) and value.dtype == torch.float32
    assert state is None


def test_cnn_policy_without_images_says_so(sim: EmbodiedSimulator, tmp_path: Path) -> None:
    """A CNN policy on a points-only observation raises one clear RedsimError."""
    policy = make_policy("cnn-a2c", checkpoint=_checkpoint(tmp_path / "c.pt", "cnn-a2c", "cnn"))
    obs = _observations(sim, images=False, n=1)[0]
    with pytest.raises(InvalidValueError, match="images=True"):
        policy.act(obs)


def test_paper_sizes_follow_paper_facts() -> None:
    """The paper presets: PointNet point MLP ending in 1024 with 512/256 heads; CNN conv
    64@10, 64@5, 32@3, 16@3 and fc 4096, 2048, 1024; the LSTM cell is optional (1024)."""
    pn = nets.build_network(nets.network_config("pointnet", "paper"))
    widths = [m.out_features for m in pn.point_mlp if isinstance(m, torch.nn.Linear)]
    assert widths == [64, 64, 64, 128, 1024]
    heads = [m.out_features for m in pn.policy_head if isinstance(m, torch.nn.Linear)]
    assert heads == [512, 256, NUM_ACTIONS]
    assert pn.point_mlp[0].in_features == 4  # xyz + flag, as released
    cnn = nets.build_network(nets.network_config("cnn", "paper"))
    convs = [m for m in cnn.conv if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size[0]) for c in convs] == [
        (64, 10),
        (64, 5),
        (32, 3),
        (16, 3),
    ]
    assert [m.out_features for m in cnn.fc if isinstance(m, torch.nn.Linear)] == [4096, 2048, 1024]
    lstm = nets.build_network(nets.network_config("pointnet", "paper", lstm_hidden=1024))
    assert lstm.lstm is not None and lstm.lstm.hidden_size == 1024
    # the defaults are much smaller (CPU): under 0.5 M parameters each
    for kind in ("pointnet", "cnn"):
        assert nets.num_parameters(nets.build_network(nets.network_config(kind))) < 500_000


def test_network_config_round_trip_and_validation() -> None:
    """Configs survive to_dict -> config_from_dict; bad settings raise RedsimError."""
    for kind in ("pointnet", "cnn"):
        for size in ("default", "paper"):
            cfg = nets.network_config(kind, size, lstm_hidden=16)
            assert nets.config_from_dict(cfg.to_dict()) == cfg
    with pytest.raises(UnknownNameError):
        nets.network_config("mlp")
    with pytest.raises(UnknownNameError):
        nets.PointNetConfig(pooling="sum")
    with pytest.raises(InvalidValueError):
        nets.CNNConfig(input_hw=(8, 8))
    with pytest.raises(InvalidValueError):
        nets.config_from_dict({"kind": "pointnet", "widths": [1]})


@pytest.mark.parametrize("kind", ["pointnet", "cnn"])
def test_act_is_deterministic_in_eval_mode(
    sim: EmbodiedSimulator, kind: str, tmp_path: Path
) -> None:
    """Greedy act(): the same observations give the same actions, in any order, from two
    instances; sampling with the same seed repeats its draws."""
    path = _checkpoint(tmp_path / "c.pt", f"{kind}-a2c", kind, seed=4)
    observations = _observations(sim, images=kind == "cnn")
    a = make_policy(f"{kind}-a2c", checkpoint=path)
    b = make_policy(f"{kind}-a2c", checkpoint=path)
    first = [a.act(o) for o in observations]
    assert [a.act(o) for o in observations] == first
    assert [b.act(o) for o in reversed(observations)] == first[::-1]
    s1 = make_policy(f"{kind}-a2c", checkpoint=path, deterministic=False, seed=7)
    s2 = make_policy(f"{kind}-a2c", checkpoint=path, deterministic=False, seed=7)
    draws = [s1.act(observations[0]) for _ in range(30)]
    assert draws == [s2.act(observations[0]) for _ in range(30)]
    p = a.probabilities(observations[0])  # type: ignore[attr-defined]
    assert np.isclose(p.sum(), 1.0) and int(np.argmax(p)) == first[0]


def test_recurrent_policy_resets_its_state(sim: EmbodiedSimulator, tmp_path: Path) -> None:
    """With an LSTM, act() depends on the episode's history and reset() forgets it."""
    torch.manual_seed(0)
    net = nets.build_network(nets.network_config("pointnet", lstm_hidden=32))
    path = ckpt.save(
        tmp_path / "r.pt",
        ckpt.make_payload("pointnet-a2c", net, {"num_points": NUM_POINTS}, {"delta": 0.9}),
    )
    policy = make_policy("pointnet-a2c", checkpoint=path)
    obs = _observations(sim, images=False)
    policy.reset(obs[0])
    p0 = policy.probabilities(obs[0])  # type: ignore[attr-defined]
    for o in obs:
        policy.act(o)
    assert not np.allclose(policy.probabilities(obs[0]), p0)  # type: ignore[attr-defined]
    policy.reset(obs[0])
    assert np.allclose(policy.probabilities(obs[0]), p0)  # type: ignore[attr-defined]


def test_grasp_threshold_walks_on_until_the_policy_is_sure(
    sim: EmbodiedSimulator, tmp_path: Path
) -> None:
    """With a grasp threshold the greedy action is a grasp only above that grasp
    probability, else the most probable move; a checkpoint's ``act`` settings carry it
    and the argument overrides it; values outside (0, 1) are refused."""
    logits = torch.log(
        torch.tensor([[0.1, 0.2, 0.1, 0.1, 0.5], [0.05, 0.05, 0.05, 0.05, 0.8]])
    )  # fmt: skip
    assert nets.greedy_actions(logits).tolist() == [4, 4]
    assert nets.greedy_actions(logits, 0.6).tolist() == [1, 4]
    assert nets.greedy_actions(logits, 0.9).tolist() == [1, 0]
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(InvalidValueError, match="grasp_threshold"):
            nets.check_grasp_threshold(bad)
    path = _checkpoint(tmp_path / "g.pt", "pointnet-dagger", "pointnet", seed=2)
    payload = ckpt.load(path)
    payload["act"] = {"grasp_at_cap": True, "grasp_threshold": 0.99}
    ckpt.save(path, payload)
    sure = make_policy("pointnet-dagger", checkpoint=path)
    assert sure.grasp_threshold == 0.99 and sure.grasp_at_cap  # type: ignore[attr-defined]
    plain = make_policy("pointnet-dagger", checkpoint=path, grasp_threshold=0.5)
    for o in _observations(sim, images=False):
        p = plain.probabilities(o)  # type: ignore[attr-defined]
        expect = 4 if p[4] > 0.5 else int(np.argmax(p[:4]))
        assert plain.act(o) == expect
        assert sure.act(o) != 4  # an untrained network is never 99 % sure
    with pytest.raises(InvalidValueError, match="grasp_threshold"):
        make_policy("pointnet-dagger", checkpoint=path, grasp_threshold=1.5)


def test_checkpoint_round_trip(sim: EmbodiedSimulator, tmp_path: Path) -> None:
    """save -> load gives the same weights, config, metadata and the same logits."""
    torch.manual_seed(1)
    net = nets.build_network(nets.network_config("pointnet"))
    obs_cfg = {"num_points": NUM_POINTS, "stride": 3, "normalize": False}
    path = ckpt.save(
        tmp_path / "x.pt",
        ckpt.make_payload("pointnet-il", net, obs_cfg, {"delta": 0.9}, metrics={"val": 0.5}),
    )
    payload = ckpt.load(path)
    assert payload["method"] == "pointnet-il" and payload["metrics"] == {"val": 0.5}
    assert "git_commit" in payload["provenance"]
    again = ckpt.network_from_payload(payload)
    assert again.config == net.config
    for k, v in net.state_dict().items():
        assert torch.equal(v, again.state_dict()[k])
    obs = nets.obs_to_tensors(
        {"points": np.stack([o["points"] for o in _observations(sim, False)])}, net.config
    )
    with torch.no_grad():
        assert torch.equal(net(obs)[0], again(obs)[0])
    policy = make_policy("pointnet-il", checkpoint=path)
    assert policy.observation_config.num_points == NUM_POINTS  # type: ignore[attr-defined]


def test_wrong_architecture_fails_clearly(tmp_path: Path) -> None:
    """A checkpoint of another architecture, method or shape, or not a checkpoint at all,
    raises a CheckpointError (a RedsimError) that names the problem."""
    pn = _checkpoint(tmp_path / "pn.pt", "pointnet-a2c", "pointnet")
    cnn = _checkpoint(tmp_path / "cnn.pt", "cnn-a2c", "cnn")
    with pytest.raises(ckpt.CheckpointError, match=r"holds a pointnet network.*cnn one was asked"):
        make_policy("cnn-a2c", checkpoint=pn)
    with pytest.raises(ckpt.CheckpointError, match="holds a cnn network"):
        make_policy("pointnet-il", checkpoint=cnn)
    with pytest.raises(ckpt.CheckpointError, match="'pointnet-a2c' policy, not 'pointnet-il'"):
        make_policy("pointnet-il", checkpoint=pn)
    # weights that do not fit the declared network (a paper-size config over default weights)
    payload = ckpt.load(pn)
    payload["network"] = nets.network_config("pointnet", "paper").to_dict()
    bad = ckpt.save(tmp_path / "bad.pt", payload)
    with pytest.raises(ckpt.CheckpointError, match="weights do not fit"):
        make_policy("pointnet-a2c", checkpoint=bad)
    with pytest.raises(ckpt.CheckpointError, match="differs from the one asked for"):
        ckpt.network_from_payload(
            ckpt.load(pn), expect_config=nets.network_config("pointnet", "paper")
        )
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ckpt.CheckpointError, match="not a readable"):
        make_policy("pointnet-a2c", checkpoint=junk)
    with pytest.raises(ckpt.CheckpointError, match="does not exist"):
        make_policy("pointnet-a2c", checkpoint=tmp_path / "missing.pt")
    with pytest.raises(RedsimError, match="no shipped weights"):
        make_policy("cnn-il")


@pytest.mark.parametrize(
    ("name", "card"),
    [
        ("pointnet-a2c", "MODEL_CARD.md"),
        ("pointnet-dagger", "MODEL_CARD_pointnet_dagger.md"),
        ("pointnet-dagger-a2c", "MODEL_CARD_pointnet_dagger_a2c.md"),
    ],
)
def test_shipped_policies_load_without_training(
    sim: EmbodiedSimulator, name: str, card: str
) -> None:
    """make_policy(name) loads the packaged weights (<= 20 MB, with a model card) and acts
    on environment observations."""
    path = SHIPPED[name]
    assert path.is_file(), "the shipped checkpoint is missing"
    assert path.stat().st_size <= 20 * 2**20
    assert (path.parent / card).is_file()
    policy = make_policy(name)
    assert isinstance(policy, LearnedPolicy) and policy.checkpoint == path
    meta = policy.metadata
    assert meta["method"] in (policy.methods or (name,))
    assert meta["metrics"]["test"]["success_rate"] > 0
    # a network that reads the grid images (the target statistics) needs them served
    task = ViewpointTaskConfig(split="all", images=policy.uses_images)
    ts = ViewpointEnv(sim, task, seed=0).reset()
    policy.reset(ts.observation)
    assert 0 <= policy.act(ts.observation) < NUM_ACTIONS
    assert dataclasses.asdict(policy.observation_config)["num_points"] >= 1
