"""The viewpoint MDP: actions, rewards, episodes, specs, batching."""

from __future__ import annotations

from pathlib import Path

import dm_env
import numpy as np
import pytest

from redsim import geometry as geo
from redsim.envs import Action, BatchedViewpointEnv, ViewpointEnv, ViewpointTaskConfig, rewards
from redsim.envs.simulator import EmbodiedSimulator
from redsim.episode.rules import EpisodeRules, protocol_rules
from redsim.errors import InvalidValueError, RedsimError


@pytest.fixture(scope="module")
def sim(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbodiedSimulator:
    return EmbodiedSimulator(dataset_dir, cache_dir=tmp_path_factory.mktemp("cache"))


def test_reward_branches() -> None:
    """Reward = tendency + grasping on one hand-built case per branch (delta 0.9)."""
    move, grasp = int(Action.LEFT), int(Action.GRASP)
    # a valid move: only the tendency psi' - psi
    assert rewards.reward(0.3, 0.55, move, True) == pytest.approx(0.25)
    assert rewards.reward(0.6, 0.2, move, True) == pytest.approx(-0.4)
    # grasp with psi > delta: +0.25 (no tendency: the view does not change)
    assert rewards.reward(0.95, 0.95, grasp, True) == pytest.approx(0.25)
    # grasp with psi <= delta: psi - 1.5 (delta itself fails)
    assert rewards.reward(0.4, 0.4, grasp, True) == pytest.approx(-1.1)
    assert rewards.reward(0.9, 0.9, grasp, True) == pytest.approx(-0.6)
    # an invalid move: the penalty alone
    assert rewards.reward(0.5, 0.5, int(Action.UP), False) == pytest.approx(-1.0)
    assert rewards.reward(0.85, 0.85, grasp, True, delta=0.85) == pytest.approx(-0.65)


def test_boundary_moves() -> None:
    """Elevation 70 + U and 30 + D are invalid and stay; azimuth 350 + R goes to 0 and 0 + L to 350."""
    v70 = geo.viewpoint_index(70, 120)
    new, valid = rewards.move(np.array([v70]), np.array([Action.UP]))
    assert not valid[0] and new[0] == v70
    v30 = geo.viewpoint_index(30, 0)
    new, valid = rewards.move(np.array([v30]), np.array([Action.DOWN]))
    assert not valid[0] and new[0] == v30
    new, valid = rewards.move(np.array([geo.viewpoint_index(50, 350)]), np.array([Action.RIGHT]))
    assert valid[0] and new[0] == geo.viewpoint_index(50, 0)
    new, valid = rewards.move(np.array([geo.viewpoint_index(50, 0)]), np.array([Action.LEFT]))
    assert valid[0] and new[0] == geo.viewpoint_index(50, 350)
    new, valid = rewards.move(np.array([geo.viewpoint_index(50, 0)]), np.array([Action.UP]))
    assert valid[0] and new[0] == geo.viewpoint_index(60, 0)
    assert np.all(rewards.RELEASED_TO_REDSIM[rewards.REDSIM_TO_RELEASED] == np.arange(5))
    assert (
        rewards.REDSIM_TO_RELEASED[Action.GRASP] == 0 and rewards.REDSIM_TO_RELEASED[Action.UP] == 1
    )


def test_invalid_move_in_the_env_penalises_and_stays(sim: EmbodiedSimulator) -> None:
    """In the environment, U at elevation 70 earns -1 and leaves the viewpoint where it was."""
    start = geo.viewpoint_index(70, 90)
    env = ViewpointEnv(
        sim,
        ViewpointTaskConfig(
            split="all", episode=EpisodeRules(start_rule="fixed", start_view=start)
        ),
        seed=1,
    )
    env.reset()
    ts = env.step(int(Action.UP))
    assert ts.reward == pytest.approx(-1.0) and env.view_index == start and ts.mid()


def test_episode_is_deterministic_for_a_seed(sim: EmbodiedSimulator) -> None:
    """Two environments with one seed play the same episode to the bit; another seed differs."""

    def play(seed: int) -> list:
        env = ViewpointEnv(sim, ViewpointTaskConfig(split="all"), seed=seed)
        ts = env.reset()
        trace = [env.scene_id, env.target, env.view_index, ts.observation["points"].tobytes()]
        for a in [0, 2, 1, 1, 3, 0]:
            ts = env.step(a)
            trace += [ts.reward, env.view_index, ts.observation["points"].tobytes()]
            if ts.last():
                break
        return trace

    assert play(7) == play(7)
    assert play(7) != play(8)


def test_specs_and_episode_structure(sim: EmbodiedSimulator) -> None:
    """Observations (with the images and target statistics) match observation_spec; an episode is truncated at 20 steps; a grasp terminates it
    and succeeds exactly when psi > delta."""
    task = ViewpointTaskConfig(split="all", images=True, target_stats=True)
    env = ViewpointEnv(sim, task, seed=3)
    spec = env.observation_spec()
    ts = env.reset()
    assert ts.first() and set(ts.observation) == set(spec)
    assert {"depth", "mask", "target_stats"} <= set(spec)
    for name, s in spec.items():
        s.validate(ts.observation[name])
    assert env.action_spec().num_values == 5
    steps = 0
    while True:
        ts = env.step(int(Action.LEFT))
        steps += 1
        for name, s in spec.items():
            s.validate(ts.observation[name])
        if ts.last():
            break
    assert steps == 20 and ts.discount == 1.0  # truncation, not termination
    ts = env.reset()
    psi = env.psi
    ts = env.step(int(Action.GRASP))
    assert ts.last() and ts.discount == 0.0
    assert env.success == (psi > 0.9)
    assert ts.reward == pytest.approx(0.25 if psi > 0.9 else psi - 1.5)


def test_target_and_start_rules(sim: EmbodiedSimulator) -> None:
    """least_visible picks the least visible visible object of the start view; fixed rules hold."""
    for achievable_only in (True, False):
        for seed in range(10):
            env = ViewpointEnv(
                sim,
                ViewpointTaskConfig(
                    split="all", episode=EpisodeRules(achievable_only=achievable_only)
                ),
                seed=seed,
            )
            env.reset()
            s = sim.scene_index(env.scene_id)
            n = sim.num_instances[s]
            psi0 = sim.visibility[s, env.view_index, :n]
            best = sim.visibility[s, :, :n].max(axis=0)
            pool = (
                (best > 0.9) if achievable_only and (best > 0.9).any() else np.ones(n, dtype=bool)
            )
            visible = psi0[pool & (psi0 > 0)]
            assert env.psi == pytest.approx(visible.min() if len(visible) else psi0[pool].min())
            if achievable_only:
                assert best[sim.instance_column(s, env.target)] > 0.9 or not (best > 0.9).any()
    sid = sim.scene_ids[0]
    target = int(sim.instance_ids[0][1])
    cfg = ViewpointTaskConfig(
        scene_ids=(sid,),
        episode=EpisodeRules(
            target_rule="fixed", target_instance=target, start_rule="fixed", start_view=17
        ),
    )
    env = ViewpointEnv(sim, cfg, seed=0)
    env.reset()
    assert env.target == target and env.view_index == 17 and env.scene_id == sid
    with pytest.raises(RedsimError, match="valid"):
        EpisodeRules(target_rule="biggest")


def test_released_encoding(sim: EmbodiedSimulator) -> None:
    """With the released encoding, 1 is U and 0 is grasp."""
    start = geo.viewpoint_index(40, 10)
    cfg = ViewpointTaskConfig(
        split="all",
        episode=EpisodeRules(start_rule="fixed", start_view=start),
        action_encoding="released",
    )
    env = ViewpointEnv(sim, cfg, seed=0)
    env.reset()
    env.step(1)
    assert env.view_index == geo.viewpoint_index(50, 10)
    assert env.step(0).last()


def test_batched_env_steps_all_and_resets_finished(sim: EmbodiedSimulator) -> None:
    """B environments step at once; finished ones restart, reporting how their episode ended."""
    env = BatchedViewpointEnv(sim, ViewpointTaskConfig(split="all"), batch_size=8, seed=0)
    obs = env.reset()
    assert obs["points"].shape == (8, 1024, 4)
    actions = np.array([4, 0, 1, 2, 3, 4, 0, 1])
    psi_before = env.psi.copy()
    obs, r, done, info = env.step(actions)
    assert np.array_equal(done, actions == 4)
    assert np.array_equal(info["success"], (actions == 4) & (psi_before > 0.9))
    np.testing.assert_allclose(
        r[actions == 4], np.where(psi_before > 0.9, 0.25, psi_before - 1.5)[actions == 4]
    )
    assert np.all(env.steps[done] == 0) and np.all(env.steps[~done] == 1)
    with pytest.raises(InvalidValueError, match=r"0\.\.4"):
        env.step(np.array([5, 0, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(InvalidValueError, match="integers"):
        env.step(np.array([np.nan] * 8))


def test_single_env_is_a_dm_env(sim: EmbodiedSimulator) -> None:
    """ViewpointEnv is a dm_env.Environment whose step after the last step starts a new episode."""
    env = ViewpointEnv(sim, ViewpointTaskConfig(split="all"), seed=0)
    assert isinstance(env, dm_env.Environment)
    env.reset()
    for bad in (True, "3"):
        with pytest.raises(InvalidValueError, match=r"0\.\.4"):
            env.step(bad)
    assert env.step(int(Action.GRASP)).last()
    assert env.step(int(Action.LEFT)).first()


@pytest.mark.parametrize(
    ("encoding", "protocol"), [("redsim", "paper"), ("released", "paper"), ("redsim", "released")]
)
def test_the_single_env_fast_path_equals_the_batched_env(
    sim: EmbodiedSimulator, encoding: str, protocol: str
) -> None:
    """The dm_env's scalar step gives exactly the batched env's (B = 1) observations,
    rewards, ends and infos for the same seed and actions, across grasps, invalid moves
    and truncations, under both reward protocols; and the move tables equal the
    elevation/azimuth arithmetic."""
    cfg = ViewpointTaskConfig(
        split="all", action_encoding=encoding, episode=protocol_rules(protocol)
    )
    single = ViewpointEnv(sim, cfg, seed=11)
    batched = BatchedViewpointEnv(sim, cfg, batch_size=1, seed=11)
    single.reset()
    batched.reset()
    rng = np.random.default_rng(5)
    ends = {"grasp": 0, "cap": 0, "invalid": 0}
    grasp = 0 if encoding == "released" else 4
    p = np.full(5, 0.24)
    p[grasp] = 0.04
    for _ in range(1500):
        a = int(rng.choice(5, p=p))
        ref_obs, ref_r, ref_done, ref_info = batched.step(np.array([a]))
        env = single.batched
        if encoding == "released":
            a_dec = int(rewards.RELEASED_TO_REDSIM[a])
        else:
            a_dec = a
        obs, r, done, info = env._advance_one(a_dec)
        assert np.array_equal(obs["points"], ref_obs["points"])
        assert np.array_equal(r, ref_r) and np.array_equal(done, ref_done)
        for k in ref_info:
            assert np.array_equal(info[k], ref_info[k]), k
        ends["grasp"] += int(ref_info["grasped"][0])
        ends["cap"] += int(ref_info["truncated"][0])
        ends["invalid"] += int(not ref_info["valid_move"][0])
    assert min(ends.values()) > 0, ends
    views = np.repeat(np.arange(180), 5)
    acts = np.tile(np.arange(5), 180)
    e, az = np.divmod(views, 36)
    e2 = e + np.array([0, 0, 1, -1, 0])[acts]
    ok = (e2 >= 0) & (e2 < 5)
    expect = np.where(ok, e2 * 36 + (az + np.array([-1, 1, 0, 0, 0])[acts]) % 36, views)
    new, valid = rewards.move(views, acts)
    assert np.array_equal(new, expect) and np.array_equal(valid, ok)
