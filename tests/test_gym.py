"""The Gymnasium adapters: env_checker, seeding, termination vs truncation, vector env."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import redsim.gym as rgym  # noqa: E402
from redsim.envs import BatchedViewpointEnv, ViewpointTaskConfig  # noqa: E402
from redsim.envs.simulator import EmbodiedSimulator  # noqa: E402
from redsim.episode.rules import EpisodeRules, protocol_rules  # noqa: E402
from redsim.errors import InvalidValueError, UnknownNameError  # noqa: E402
from redsim.observation import ObservationConfig  # noqa: E402


@pytest.fixture(scope="module")
def sim(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbodiedSimulator:
    return EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=256), cache_dir=tmp_path_factory.mktemp("c")
    )


def _rollout(env, seed: int, actions: list[int]) -> list[tuple]:  # type: ignore[no-untyped-def]
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), info["view"], info["target"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, term, trunc, info["view"]))
        if term or trunc:
            break
    return out


def test_viewpoint_env_passes_the_checker_and_repeats_with_its_seed(sim: EmbodiedSimulator) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures here
        check_env(rgym.ViewpointGymEnv(simulator=sim, split="all"), skip_render_check=True)
        check_env(
            rgym.ViewpointGymEnv(simulator=sim, split="all", images=True), skip_render_check=True
        )
    env = gym.make(rgym.VIEWPOINT_ID, simulator=sim, split="all")
    assert env.observation_space.shape == (256, 4) and env.action_space.n == 5
    acts = [0, 2, 1, 3, 0, 0, 2]
    a, b = _rollout(env, 7, acts), _rollout(env, 7, acts)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:]
    c = _rollout(env, 8, acts)
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a, c, strict=False))


def test_the_viewpoint_envs_serve_rgb_and_the_target_statistics(sim: EmbodiedSimulator) -> None:
    """With ``rgb`` and ``target_stats`` the observation is a Dict of the simulator's own
    arrays (the colour grid, the seven outline statistics); final observations too."""
    from redsim.policies.networks import NUM_TARGET_STATS

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = rgym.ViewpointGymEnv(simulator=sim, split="all", rgb=True, target_stats=True)
        check_env(env, skip_render_check=True)
    h, w = sim.grid_hw
    obs, info = env.reset(seed=5)
    assert set(obs) == {"points", "rgb", "target_stats"}
    assert obs["rgb"].shape == (h, w, 3) and obs["rgb"].dtype == np.uint8
    assert obs["target_stats"].shape == (NUM_TARGET_STATS,)
    scene = np.array([sim.scene_ids.index(info["scene_id"])])
    ref = sim.observe_batch(scene, np.array([info["view"]]), np.array([info["target"]]),
                            np.random.default_rng(0), rgb=True, target_stats=True)  # fmt: skip
    assert np.array_equal(obs["rgb"], ref["rgb"][0])
    assert np.array_equal(obs["target_stats"], ref["target_stats"][0])
    assert obs["rgb"].std() > 0  # a real image, not a blank
    venv = rgym.ViewpointVectorEnv(4, simulator=sim, split="all", max_steps=2, rgb=True,
                                   target_stats=True, images=True)  # fmt: skip
    assert set(venv.single_observation_space.spaces) == {
        "points",
        "depth",
        "mask",
        "rgb",
        "target_stats",
    }
    obs, _ = venv.reset(seed=1)
    assert obs["rgb"].shape == (4, h, w, 3) and obs["target_stats"].shape == (4, 7)
    venv.step(np.zeros(4, dtype=int))
    _, _, _, trunc, info = venv.step(np.zeros(4, dtype=int))
    assert trunc.all()
    assert all(venv.single_observation_space.contains(o) for o in info["final_obs"])


def test_grasp_terminates_and_the_step_cap_truncates(sim: EmbodiedSimulator) -> None:
    env = rgym.ViewpointGymEnv(simulator=sim, split="all", max_steps=3)
    env.reset(seed=1)
    _obs, _r, term, trunc, info = env.step(4)
    assert term and not trunc and info["success"] == (info["psi"] > 0.9)
    with pytest.raises(InvalidValueError, match="reset"):
        env.step(0)
    env.reset(seed=1)
    flags = [env.step(0)[2:4] for _ in range(3)]
    assert flags[:2] == [(False, False), (False, False)] and flags[2] == (False, True)
    env.reset(seed=1)
    for bad in (7, -1, float("nan"), "left"):
        with pytest.raises(InvalidValueError):
            env.step(bad)
    with pytest.raises(InvalidValueError, match="needs a dataset"):
        rgym.ViewpointGymEnv()


def test_the_vector_env_is_the_batched_env_with_same_step_autoreset(
    sim: EmbodiedSimulator,
) -> None:
    venv = gym.make_vec(
        rgym.VIEWPOINT_ID, num_envs=8, vectorization_mode="vector_entry_point",
        simulator=sim, split="all", max_steps=4,
    )  # fmt: skip
    assert venv.observation_space.shape == (8, 256, 4)
    rules = dataclasses.replace(protocol_rules("paper"), max_steps=4)
    ref = BatchedViewpointEnv(
        sim, ViewpointTaskConfig(split="all", episode=rules), batch_size=8, seed=3
    )
    obs, _ = venv.reset(seed=3)
    assert np.array_equal(obs, ref.reset()["points"])
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(12):
        actions = rng.integers(0, 5, 8)
        obs, r, term, trunc, info = venv.step(actions)
        ref_obs, ref_r, ref_done, ref_info = ref.step(actions)
        done = term | trunc
        assert np.array_equal(done, ref_done) and np.array_equal(r, ref_r)
        assert np.array_equal(obs, ref_obs["points"]) and np.array_equal(
            trunc, ref_info["truncated"]
        )
        if done.any():
            assert np.array_equal(info["_final_obs"], done)
            for i in np.flatnonzero(done):
                assert info["final_obs"][i].shape == (256, 4)
                assert info["final_info"][i]["episode_length"] <= 4
            finished += int(done.sum())
    assert finished > 0
    with pytest.raises(InvalidValueError, match="shape"):
        venv.step(np.zeros(3, dtype=int))


def test_the_envs_may_replace_the_protocols_target_rule(sim: EmbodiedSimulator) -> None:
    """``target_rule`` keeps the protocol's reward and delta and draws the targets of that
    rule; a rule that draws no target in every scene gets one clear error."""
    venv = rgym.ViewpointVectorEnv(16, simulator=sim, split="all", protocol="released",
                                   target_rule="least", seed=5)  # fmt: skip
    least = EpisodeRules(reward="released", delta=0.85, target_rule="least_visible")
    assert venv._env.config.episode == least
    venv.reset(seed=5)
    ref = BatchedViewpointEnv(sim, ViewpointTaskConfig(split="all", episode=least), 16, seed=5)
    ref.reset()
    assert np.array_equal(venv._env.target, ref.target)
    released = rgym.ViewpointVectorEnv(16, simulator=sim, split="all", protocol="released")
    released.reset(seed=5)  # the released rule takes the 2nd least visible too
    assert not np.array_equal(released._env.target, venv._env.target)
    env = rgym.ViewpointGymEnv(simulator=sim, split="all", target_rule="random")
    assert env._env.config.episode == protocol_rules("paper", target_rule="uniform")
    with pytest.raises(UnknownNameError, match="valid: least, random, released"):
        rgym.ViewpointGymEnv(simulator=sim, target_rule="fixed")


def test_registration_is_idempotent() -> None:
    rgym.register()
    assert rgym.VIEWPOINT_ID in gym.registry and rgym.ACTIVE_GRASP_ID in gym.registry


def test_active_grasp_env_passes_the_checker() -> None:
    """The live env (physics, rendering, the grasp on the UR5e) passes env_checker and
    reports the physical outcome after a grasp."""
    env = rgym.ActiveGraspGymEnv(
        "single_object", height=120, width=160, num_points=128, planner="oracle"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (128, 4) and 0.0 <= info["psi"] <= 1.0
    obs, _r, term, trunc, info = env.step(4)
    assert term and not trunc and isinstance(info["physical_success"], bool)


def test_active_grasp_env_steps_and_grasps() -> None:
    """One live episode: a camera move, then a grasp that ends it with its physical outcome."""
    env = gym.make(
        rgym.ACTIVE_GRASP_ID, task="single_object", height=120, width=160, num_points=128
    )
    assert env.observation_space.shape == (128, 4)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(2)  # up
    assert not (term or trunc) and np.isfinite(r)
    obs, r, term, trunc, info = env.step(4)  # grasp
    assert term and not trunc and isinstance(info["physical_success"], bool)
    assert env.observation_space.contains(obs)
