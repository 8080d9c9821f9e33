"""Viewpoint protocols (paper / released), fresh point sampling, the oracle-greedy teacher
and DAgger, and viewpoint-only benchmark trials (planner ``none``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from redsim import geometry as geo
from redsim.envs import Action, BatchedViewpointEnv, ViewpointTaskConfig, rewards
from redsim.envs.simulator import EmbodiedSimulator
from redsim.episode.rules import EpisodeRules, choose_episodes, protocol_rules
from redsim.errors import InvalidValueError, UnknownNameError
from redsim.observation import ObservationConfig
from redsim.policies import make_policy
from redsim.policies.baselines import (
    UNREACHABLE,
    goal_distances,
    greedy_actions,
    greedy_optimal,
    path_actions,
    path_optimal,
)
from redsim.training import checkpoint as ckpt
from redsim.training.evaluate import EvalConfig, evaluate_network, evaluate_policy
from redsim.training.run import make_config, train

NUM_POINTS = 128


@pytest.fixture(scope="module")
def sim(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbodiedSimulator:
    return EmbodiedSimulator(
        dataset_dir,
        ObservationConfig(num_points=NUM_POINTS),
        cache_dir=tmp_path_factory.mktemp("c"),
    )


# ---------------------------------------------------------------- protocols


def test_protocols_and_rule_names() -> None:
    paper, released = protocol_rules("paper"), protocol_rules("released", achievable_only=False)
    assert (paper.reward, paper.delta, paper.target_rule) == ("paper", 0.9, "least_visible")
    assert (released.reward, released.delta, released.target_rule) == ("released", 0.85, "released")
    assert paper.achievable_only and not released.achievable_only
    assert EpisodeRules() == paper  # the default is the paper's protocol with the filter
    assert EpisodeRules(target_rule="least").target_rule == "least_visible"
    assert EpisodeRules(target_rule="random").target_rule == "uniform"
    with pytest.raises(UnknownNameError, match="valid: paper, released"):
        protocol_rules("nope")
    with pytest.raises(UnknownNameError, match="reward"):
        EpisodeRules(reward="sparse")


def test_a_training_run_may_replace_its_protocols_target_rule() -> None:
    """``--target-rule``: the protocol's reward and delta stay, only the target changes;
    a rule that names no training target gets one clear error listing the allowed."""
    cfg = make_config("pointnet-dagger", data="d", protocol="released", target_rule="least")
    rules = cfg.episode
    assert (rules.reward, rules.delta, rules.target_rule) == ("released", 0.85, "least_visible")
    assert make_config("pointnet-dagger", data="d", protocol="released").episode == (
        protocol_rules("released")
    )
    random = make_config("pointnet-a2c", data="d", target_rule="random", achievable_only=False)
    assert (random.episode.reward, random.episode.target_rule) == ("paper", "uniform")
    assert not random.episode.achievable_only
    with pytest.raises(UnknownNameError, match="valid: least, random, released"):
        make_config("pointnet-dagger", data="d", target_rule="fixed")


def test_the_released_target_rule_takes_the_first_or_second_least_visible() -> None:
    """Among the objects visible at the start view, the released rule picks the least or
    the second least visible at random; the least rule always the least; an invisible
    object is never picked while a visible one exists; a lone candidate is always it."""
    n = 4000
    vis = np.zeros((n, geo.NUM_VIEWPOINTS, 4))
    vis[:, :, :] = [0.0, 0.7, 0.2, 0.5]  # object 0 invisible; order 2 < 3 < 1
    ids = np.tile([1, 2, 3, 4], (n, 1))
    rules = EpisodeRules(target_rule="released", achievable_only=False)
    _, cols = choose_episodes(rules, vis, ids, np.random.default_rng(0))
    counts = np.bincount(cols, minlength=4)
    assert counts[0] == counts[1] == 0
    assert abs(counts[2] / n - 0.5) < 0.05 and counts[2] + counts[3] == n
    _, least = choose_episodes(
        EpisodeRules(achievable_only=False), vis, ids, np.random.default_rng(0)
    )
    assert np.all(least == 2)
    vis[:, :, 3] = 0.0
    vis[:, :, 1] = 0.0  # only object 2 is visible
    _, lone = choose_episodes(rules, vis, ids, np.random.default_rng(1))
    assert np.all(lone == 2)


def test_released_reward_branches() -> None:
    """The released reward: 0.25 psi for a success, -0.5 - (1 - psi) - 0.05 (20 - t) for a
    failed grasp after t actions, -1 for the step that reaches the cap."""
    grasp, move = int(Action.GRASP), int(Action.LEFT)

    def r(before: float, after: float, a: int, t: int, valid: bool = True) -> float:
        return float(
            rewards.reward(before, after, a, valid, 0.85, scheme="released", steps_before=t)
        )

    assert r(0.9, 0.9, grasp, 3) == pytest.approx(0.225)
    assert r(0.5, 0.5, grasp, 0) == pytest.approx(-0.5 - 0.5 - 1.0)
    assert r(0.5, 0.5, grasp, 15) == pytest.approx(-0.5 - 0.5 - 0.25)
    assert r(0.85, 0.85, grasp, 19) == pytest.approx(-0.5 - 0.15 - 0.05)  # delta itself fails
    assert r(0.3, 0.6, move, 5) == pytest.approx(0.3)
    assert r(0.3, 0.6, move, 19) == pytest.approx(-1.0)  # the 20th action without a grasp
    assert r(0.9, 0.9, grasp, 19) == pytest.approx(0.225)  # a grasp at the cap is a grasp
    assert r(0.5, 0.5, int(Action.UP), 4, valid=False) == pytest.approx(-1.0)


def test_a_released_episode_never_telescopes_to_a_free_timeout(sim: EmbodiedSimulator) -> None:
    """Under the released protocol an episode that never grasps ends at the cap with -1 in
    its return; under the paper's, its return is psi_end - psi_start (no penalty)."""
    for name in ("paper", "released"):
        env = BatchedViewpointEnv(
            sim, ViewpointTaskConfig(split="all", episode=protocol_rules(name)), 16, seed=3
        )
        env.reset()
        psi0 = env.psi.copy()
        for _ in range(19):
            env.step(np.full(16, int(Action.LEFT)))  # azimuth wraps: always a valid move
        psi_end = env.psi.copy()
        _, r, done, info = env.step(np.full(16, int(Action.LEFT)))
        assert done.all() and info["truncated"].all()
        telescoped = info["psi"] - psi0
        if name == "paper":
            assert np.allclose(info["episode_return"], telescoped)
        else:
            assert np.allclose(r, -1.0)
            assert np.allclose(info["episode_return"], psi_end - psi0 - 1.0)


# ---------------------------------------------------------------- fresh observations


def test_fresh_points_are_drawn_anew_from_all_valid_pixels(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """``sampling="fresh"``: every point is a valid stride-grid pixel of the view,
    unprojected, with the right target flag; successive draws differ and together cover
    far more pixels than the window's cache; the window mode is unchanged."""
    cfg = ObservationConfig(num_points=256, cache_points=256, sampling="fresh")
    fresh = EmbodiedSimulator(dataset_dir, cfg, cache_dir=tmp_path)
    window = EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=256, cache_points=256), cache_dir=tmp_path
    )
    assert fresh.cache_dir == window.cache_dir  # one cache; the pixel lists are derived files
    sid = fresh.scene_ids[0]
    target = int(fresh.instance_ids[0][0])
    rng = np.random.default_rng(0)
    obs = fresh.observe(sid, 40, target, rng, images=True)
    depth, mask = obs.depth_m, obs.target_mask
    assert depth is not None and mask is not None
    k = fresh.reader.intrinsics
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols]
    grid = np.stack(
        [(cols * 3 - k.cx) / k.fx * z, (rows * 3 - k.cy) / k.fy * z, z], axis=1
    )  # every valid pixel of the stride grid, unprojected
    seen: set[tuple[float, float, float]] = set()
    for _ in range(40):
        pts = fresh.observe(sid, 40, target, rng).points
        d = np.linalg.norm(pts[:, None, :3] - grid[None], axis=-1)
        nearest = d.argmin(axis=1)
        assert d[np.arange(len(pts)), nearest].max() < 1e-5
        flag = np.where(mask[rows[nearest], cols[nearest]], 1.0, -1.0)
        assert np.array_equal(pts[:, 3], flag)
        seen.update(map(tuple, np.round(pts[:, :3], 6).tolist()))
    assert len(seen) > 4 * 256  # not a fixed window of 256 cached pixels
    w = window.observe(sid, 40, target, np.random.default_rng(0)).points
    assert len({tuple(p) for p in np.round(w[:, :3], 6).tolist()}) <= 256


def test_fresh_sampling_is_seeded_and_batched(dataset_dir: Path, tmp_path: Path) -> None:
    cfg = ObservationConfig(num_points=64, sampling="fresh")
    sim = EmbodiedSimulator(dataset_dir, cfg, cache_dir=tmp_path)
    scenes, views, targets = np.array([0, 1]), np.array([3, 100]), sim.instance_ids[[0, 1], 0]
    a = sim.observe_batch(scenes, views, targets, np.random.default_rng(4))["points"]
    b = sim.observe_batch(scenes, views, targets, np.random.default_rng(4))["points"]
    c = sim.observe_batch(scenes, views, targets, np.random.default_rng(5))["points"]
    assert a.shape == (2, 64, 4) and np.array_equal(a, b) and not np.array_equal(a, c)
    with pytest.raises(UnknownNameError, match="fresh, window"):
        ObservationConfig(sampling="cached")


# ---------------------------------------------------------------- focus points


def _grid_pixels(pts: np.ndarray, k: geo.Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """The stride-3 grid (row, col) each camera-frame point was unprojected from."""
    col = np.rint((pts[:, 0] / pts[:, 2] * k.fx + k.cx) / 3).astype(int)
    row = np.rint((pts[:, 1] / pts[:, 2] * k.fy + k.cy) / 3).astype(int)
    return row, col


@pytest.mark.parametrize("sampling", ["window", "fresh"])
def test_focus_points_come_from_the_targets_box(
    dataset_dir: Path, tmp_path: Path, sampling: str
) -> None:
    """The last ``focus_points`` points are valid grid pixels inside the target mask's box
    grown by the margin, with the right flags; the rest are the unfocused draws; seeded."""
    from redsim.observation import FOCUS_MIN_PX, focus_boxes, mask_boxes

    cfg = ObservationConfig(num_points=96, focus_points=64, sampling=sampling)
    sim = EmbodiedSimulator(dataset_dir, cfg, cache_dir=tmp_path)
    k = sim.reader.intrinsics
    checked = 0
    for scene in range(len(sim.scene_ids)):
        for col in range(int(sim.num_instances[scene])):
            target = int(sim.instance_ids[scene][col])
            views = np.flatnonzero(sim.visibility[scene, :, col] > 0.05)[:3]
            for v in views:
                obs = sim.observe(
                    sim.scene_ids[scene], int(v), target, np.random.default_rng(v), images=True
                )
                mask, depth = obs.target_mask, obs.depth_m
                assert mask is not None and depth is not None and mask.any()
                r0, r1, c0, c1 = focus_boxes(mask_boxes(mask), *mask.shape, cfg.focus_margin)
                assert r1 - r0 >= min(mask.shape[0], 2 * FOCUS_MIN_PX)
                row, c = _grid_pixels(obs.points[32:], k)
                assert ((row >= r0) & (row < r1) & (c >= c0) & (c < c1)).all()
                assert (depth[row, c] > 0).all()
                assert np.allclose(depth[row, c], obs.points[32:, 2], atol=1e-6)
                flag = np.where(mask[row, c], 1.0, -1.0)
                assert np.array_equal(obs.points[32:, 3], flag)
                again = sim.observe(
                    sim.scene_ids[scene], int(v), target, np.random.default_rng(v)
                ).points
                assert np.array_equal(again, obs.points)
                checked += 1
    assert checked >= 4
    # the target is seen far more densely than by the unfocused points
    plain = EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=96, sampling=sampling), cache_dir=tmp_path
    )
    scenes = np.zeros(64, dtype=np.int64)
    views = np.arange(64) * 2
    targets = np.full(64, sim.instance_ids[0][0])
    on = sim.observe_batch(scenes, views, targets, np.random.default_rng(1))["points"][..., 3]
    off = plain.observe_batch(scenes, views, targets, np.random.default_rng(1))["points"][..., 3]
    assert (on > 0).sum() > 3 * (off > 0).sum()


def test_focus_points_without_a_visible_target_stay_uniform(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """A view that shows no target pixel gets the unfocused draws; the live observation
    function treats an empty mask the same way and focuses like the simulator otherwise."""
    from redsim.observation import cloud_observation, focus_boxes, mask_boxes

    cfg = ObservationConfig(num_points=96, focus_points=64)
    sim = EmbodiedSimulator(dataset_dir, cfg, cache_dir=tmp_path)
    plain = EmbodiedSimulator(dataset_dir, ObservationConfig(num_points=96), cache_dir=tmp_path)
    # a target no view shows (an id the scenes lack): no box, the plain draws
    args = (np.array([0, 1]), np.array([5, 60]), np.array([255, 255]))
    a = sim.observe_batch(*args, np.random.default_rng(3))["points"]
    b = plain.observe_batch(*args, np.random.default_rng(3))["points"]
    assert np.array_equal(a, b) and (a[..., 3] == -1).all()
    k = sim.reader.intrinsics
    rec = sim.reader.view(sim.scene_ids[0], 30, depth=True, modal=True)
    depth = rec.need("depth_m")
    target = int(sim.instance_ids[0][0])
    mask = rec.need("modal") == target
    empty = np.zeros_like(mask)
    a = cloud_observation(depth, empty, k, np.random.default_rng(2), cfg)
    b = cloud_observation(
        depth, empty, k, np.random.default_rng(2), ObservationConfig(num_points=96)
    )
    assert np.array_equal(a, b)
    live = cloud_observation(depth, mask, k, np.random.default_rng(2), cfg)
    grid = mask[::3, ::3]
    r0, r1, c0, c1 = focus_boxes(mask_boxes(grid), *grid.shape, cfg.focus_margin)
    row, c = _grid_pixels(live[32:].astype(np.float64), k)
    assert ((row >= r0) & (row < r1) & (c >= c0) & (c < c1)).all()
    assert np.array_equal(live[32:, 3], np.where(grid[row, c], 1.0, -1.0))
    # mask noise: the focus box is the noisy mask's (eroded away here: the plain draws)
    from redsim.envs.simulator import NoiseConfig

    gone = NoiseConfig(mask_morph_px=60)
    noisy = EmbodiedSimulator(dataset_dir, cfg, gone, cache_dir=tmp_path)
    noisy_plain = EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=96), gone, cache_dir=tmp_path
    )
    args = (np.array([0, 1]), np.array([5, 60]), sim.instance_ids[[0, 1], 0])
    a = noisy.observe_batch(*args, np.random.default_rng(3))["points"]
    b = noisy_plain.observe_batch(*args, np.random.default_rng(3))["points"]
    assert np.array_equal(a, b) and (a[..., 3] == -1).all()
    with pytest.raises(InvalidValueError, match="focus_points must be in"):
        ObservationConfig(num_points=16, focus_points=17)
    with pytest.raises(InvalidValueError, match="focus_margin"):
        ObservationConfig(focus_margin=-0.1)


def test_mask_and_focus_boxes() -> None:
    from redsim.observation import focus_boxes, mask_boxes

    m = np.zeros((2, 40, 50), dtype=bool)
    m[0, 10:20, 5:9] = True
    box = mask_boxes(m)
    assert box.tolist() == [[10, 20, 5, 9], [0, 0, 0, 0]]
    grown = focus_boxes(box, 40, 50, 0.5)
    assert grown.tolist() == [[5, 25, 1, 13], [0, 0, 0, 0]]  # 5 rows, 4 (the least) columns
    assert focus_boxes(np.array([0, 40, 0, 50]), 40, 50, 0.5).tolist() == [0, 40, 0, 50]


# ---------------------------------------------------------------- teacher and DAgger


def test_greedy_actions_follow_oracle_greedy() -> None:
    nan = np.nan
    psi = np.array([0.95, 0.4, 0.4, 0.4, 0.0])
    nb = np.array(
        [
            [0.1, 0.2, 0.3, 0.4, 0.95],  # psi > delta: grasp
            [0.1, 0.6, nan, 0.3, 0.4],  # best neighbour: R
            [0.1, 0.2, 0.3, 0.35, 0.4],  # a local maximum: grasp
            [0.7, 0.7, nan, 0.1, 0.4],  # a tie between L and R
            [nan, nan, nan, nan, 0.0],  # no valid move: grasp
        ]
    )
    a = greedy_actions(psi, nb, 0.9, np.random.default_rng(0))
    assert a[0] == a[2] == a[4] == int(Action.GRASP) and a[1] == int(Action.RIGHT)
    ties = {
        int(greedy_actions(psi[3:4], nb[3:4], 0.9, np.random.default_rng(s))[0]) for s in range(20)
    }
    assert ties == {int(Action.LEFT), int(Action.RIGHT)}
    optimal = greedy_optimal(a, nb)  # the set labels: a tie holds both moves
    assert optimal[3].tolist() == [True, True, False, False, False]
    assert optimal[1].tolist() == [False, True, False, False, False]
    assert optimal[[0, 2, 4], 4].all() and not optimal[[0, 2, 4], :4].any()


def test_oracle_greedy_policy_and_the_batched_teacher_agree(sim: EmbodiedSimulator) -> None:
    """The per-episode policy (through its context) and the batched teacher give the
    same success on the same evaluation episodes."""
    ev = EvalConfig(split="all", episodes=150, seed=8)

    def teacher(obs: dict, idx: np.ndarray, env: BatchedViewpointEnv) -> np.ndarray:
        return greedy_actions(
            env.psi[idx], env.neighbour_psi(idx), ev.episode.delta, np.random.default_rng(0)
        )

    from redsim.training.evaluate import run_episodes

    batched = run_episodes(sim, ev, teacher, images=False)
    single = evaluate_policy(lambda i: make_policy("oracle-greedy", seed=i), sim, ev)
    assert batched.success_rate == pytest.approx(single.success_rate, abs=0.02)
    assert single.success_rate > 0.8


def test_goal_distances_are_shortest_paths_on_the_move_graph() -> None:
    """Distances to the nearest view with psi > delta: 0 there, one per move, the
    azimuth wrapping around; absent views (NaN) are not entered; none: UNREACHABLE.
    The path teacher walks down them and grasps only where psi > delta."""
    psi = np.zeros(geo.NUM_VIEWPOINTS)
    goal = geo.viewpoint_index(50.0, 0.0)
    psi[goal] = 0.95
    d = goal_distances(np.stack([psi, np.zeros_like(psi)]), 0.9)
    assert d[0, goal] == 0 and (d[1] == UNREACHABLE).all()
    for view in range(geo.NUM_VIEWPOINTS):  # brute-force breadth-first check
        vp = geo.viewpoint_from_index(view)
        rings = abs(geo.ELEVATIONS_DEG.index(vp.elevation_deg) - geo.ELEVATIONS_DEG.index(50.0))
        steps_az = round(min(vp.azimuth_deg, 360 - vp.azimuth_deg) / 10)
        assert d[0, view] == rings + steps_az
    blocked = psi.copy()
    blocked[geo.viewpoint_index(50.0, 10.0)] = np.nan  # wall on one side of the goal
    db = goal_distances(blocked, 0.9)
    assert db[geo.viewpoint_index(50.0, 20.0)] == 4  # around: up (or down), 2 left, back
    assert db[geo.viewpoint_index(50.0, 10.0)] == UNREACHABLE
    # the teacher, walked from every view, reaches the goal in d moves and grasps there
    rng = np.random.default_rng(0)
    for start in range(0, geo.NUM_VIEWPOINTS, 7):
        view, moves = start, 0
        while True:
            new, valid = rewards.move(np.full(5, view), np.arange(5))
            nb_psi = np.where(valid, psi[new], np.nan)[None]
            nb_d = np.where(valid, d[0, new], UNREACHABLE)[None]
            a = int(path_actions(psi[view : view + 1], nb_psi, nb_d, 0.9, rng)[0])
            if a == int(Action.GRASP):
                break
            view, moves = int(new[a]), moves + 1
        assert view == goal and moves == d[0, start]


def test_goal_margin_moves_the_teachers_goal_inside_the_success_region(
    sim: EmbodiedSimulator,
) -> None:
    """With a goal margin the path teacher's goal views need psi > delta + margin where
    the target has one (else delta): at such a target's views with delta < psi <= delta +
    margin it moves on; margin 0 gives the old distances; DAggerConfig checks it."""
    from redsim.training.dagger import DAggerConfig

    env = BatchedViewpointEnv(sim, ViewpointTaskConfig(split="all"), batch_size=400, seed=1)
    env.reset()
    m = 0.05
    goal = env.goal_threshold(margin=m)
    assert np.isin(np.round(goal, 9), [0.9, 0.95]).all()
    best = np.where(sim.present[env.scene][:, :, None], sim.visibility[env.scene], -1.0)
    best = best[np.arange(400), :, env.target_col].max(axis=1)
    assert np.array_equal(goal > 0.9, best > 0.95)
    psi_map = np.where(sim.present[:, :, None], sim.visibility, np.nan)
    old = goal_distances(np.moveaxis(psi_map, 1, 2), 0.9)
    d0 = env.neighbour_goal_distance()
    scene, col = env.scene, env.target_col
    new, valid = rewards.move(env.view[:, None], np.arange(5)[None, :])
    assert np.array_equal(d0, np.where(valid, old[scene[:, None], col[:, None], new], UNREACHABLE))
    dm = env.neighbour_goal_distance(margin=m)
    assert (dm[:, 4] >= d0[:, 4]).all() and (dm[:, 4] > d0[:, 4]).any()
    between = (env.psi > 0.9) & (env.psi <= goal)
    optimal = path_optimal(env.psi, dm, goal)
    assert not optimal[between, 4].any() and optimal[env.psi > goal, 4].all()
    with pytest.raises(InvalidValueError, match="oracle-path"):
        DAggerConfig(goal_margin=0.05)
    with pytest.raises(InvalidValueError, match=r"\[0, 1\)"):
        DAggerConfig(teacher="oracle-path", goal_margin=-0.1)


def test_oracle_path_beats_oracle_greedy_and_teaches(
    dataset_dir: Path, sim: EmbodiedSimulator, tmp_path: Path
) -> None:
    """oracle-path (the per-episode policy) succeeds whenever a reachable view has psi >
    delta, so never less often than oracle-greedy, and reaches every achievable target;
    its batched form teaches a DAgger student."""
    ev = EvalConfig(split="all", episodes=150, seed=8)
    path = evaluate_policy(lambda i: make_policy("oracle-path", seed=i), sim, ev)
    greedy = evaluate_policy(lambda i: make_policy("oracle-greedy", seed=i), sim, ev)
    assert path.success_rate >= greedy.success_rate and path.success_rate > 0.97
    cfg = make_config(
        "pointnet-dagger", data=str(dataset_dir), num_points=NUM_POINTS, steps=40,
        eval_every=40, eval_episodes=10, threads=1, num_envs=8, teacher="oracle-path",
        labels="set",
    )  # fmt: skip
    assert (cfg.dagger.teacher, cfg.dagger.labels) == ("oracle-path", "set")
    run = train(cfg, tmp_path / "path", progress=False, simulator=sim)
    assert run.summary["complete"]
    rows = (tmp_path / "path" / "train.csv").read_text().splitlines()
    loss = [float(r.split(",")[rows[0].split(",").index("loss")]) for r in rows[1:]]
    assert loss[-1] < loss[0]
    optimal = path_optimal(np.array([0.95, 0.2, 0.2]), np.array(
        [[3, 3, 3, 3, 0], [2, 1, 1, UNREACHABLE, 2], [5, 5, 5, 5, 4]]), 0.9)  # fmt: skip
    assert optimal.tolist() == [
        [False, False, False, False, True],  # psi > delta: the grasp alone
        [False, True, True, False, False],  # both closer moves
        [False, False, False, False, False],  # no closer neighbour: what greedy does
    ]
    with pytest.raises(InvalidValueError, match="--teacher"):
        make_config("pointnet-a2c", data=str(dataset_dir), teacher="oracle-path")
    # RL fine-tuning starts from the student's weights: its first validation is the student's
    best = tmp_path / "path" / "best.pt"
    tune = make_config(
        "pointnet-a2c", data=str(dataset_dir), num_points=NUM_POINTS, steps=640, hparams="finetune",
        init=str(best), eval_every=640, eval_episodes=10, threads=1,
    )  # fmt: skip
    tuned = train(tune, tmp_path / "tune", progress=False, simulator=sim)
    assert tuned.summary["complete"]
    first = (tmp_path / "tune" / "eval.csv").read_text().splitlines()
    col = first[0].split(",").index("val_success")
    student = ckpt.network_from_payload(ckpt.load(best))
    expect = evaluate_network(student, sim, tune.eval_config()).success_rate
    assert float(first[1].split(",")[col]) == pytest.approx(expect)
    # grasping with the last allowed action: the same episodes up to the cap, none truncated
    ev = EvalConfig(split="all", episodes=60, seed=5)
    plain = evaluate_network(student, sim, ev)
    capped = evaluate_network(student, sim, ev, grasp_at_cap=True)
    assert capped.grasped.all() and (capped.success >= plain.success).all()
    assert (capped.steps == plain.steps).all()
    policy = make_policy("pointnet-dagger", checkpoint=best, grasp_at_cap=True, max_steps=3)
    obs = {"points": np.zeros((NUM_POINTS, 4), dtype=np.float32)}
    policy.reset(obs)
    assert [policy.act(obs) for _ in range(3)][-1] == int(Action.GRASP)
    assert not make_policy("pointnet-dagger", checkpoint=best).grasp_at_cap
    wrong = dataclasses.replace(tune, num_points=NUM_POINTS * 2)
    with pytest.raises(ckpt.CheckpointError, match="--num-points"):
        train(wrong, tmp_path / "wrong", progress=False)


def _assert_resumes_exactly(config, tmp_path: Path, sim: EmbodiedSimulator) -> None:  # type: ignore[no-untyped-def]
    """A run stopped at its first checkpoint and resumed ends with the weights of an
    uninterrupted one."""
    train(config, tmp_path / "short", progress=False, simulator=sim)
    first = train(config, tmp_path / "split", progress=False, simulator=sim, stop_after_s=0.0)
    assert not first.summary["complete"]
    train(config, tmp_path / "split", progress=False, simulator=sim)
    a = ckpt.load(tmp_path / "short" / "final.pt")["state_dict"]
    b = ckpt.load(tmp_path / "split" / "final.pt")["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_dagger_learns_the_teacher_and_resumes_exactly(
    dataset_dir: Path, sim: EmbodiedSimulator, tmp_path: Path
) -> None:
    """A short DAgger run: the loss falls, the greedy student beats random on its
    training scenes by a wide margin, and a run stopped and resumed ends with the same
    weights as an uninterrupted one."""

    def config(steps: int, every: int):  # type: ignore[no-untyped-def]
        return make_config(
            "pointnet-dagger", data=str(dataset_dir), num_points=NUM_POINTS, steps=steps,
            eval_every=every, eval_episodes=20, threads=1, num_envs=16,
        )  # fmt: skip

    whole = train(config(300, 150), tmp_path / "whole", progress=False, simulator=sim)
    assert whole.summary["complete"] and whole.summary["steps"] == 300
    rows = (tmp_path / "whole" / "train.csv").read_text().splitlines()
    header = rows[0].split(",")
    loss = [float(r.split(",")[header.index("loss")]) for r in rows[1:]]
    assert loss[-1] < loss[0]
    net = ckpt.network_from_payload(ckpt.load(tmp_path / "whole" / "final.pt"))
    ev = EvalConfig(split="train", episodes=200, seed=99)
    student = evaluate_network(net, sim, ev).success_rate
    rand = evaluate_policy(lambda i: make_policy("random", seed=i), sim, ev).success_rate
    assert student > rand + 0.2, (student, rand)
    assert make_policy("pointnet-dagger", checkpoint=tmp_path / "whole" / "best.pt") is not None
    short = config(30, 15)
    _assert_resumes_exactly(short, tmp_path, sim)


def test_dagger_with_focus_points_and_the_visibility_loss(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """DAgger with focus points and the auxiliary psi loss: the auxiliary loss falls, a
    stopped run resumes to the same weights, and the checkpoint carries the focus setting
    to the policy that loads it (and to a fine-tuning run, which must match it)."""

    def config(steps: int, every: int, **kw: object):  # type: ignore[no-untyped-def]
        return make_config(
            "pointnet-dagger", data=str(dataset_dir), num_points=64, focus_points=32,
            steps=steps, eval_every=every, eval_episodes=10, threads=1, num_envs=16,
            aux_visibility=10.0, teacher="oracle-path", labels="set", **kw,
        )  # fmt: skip

    cache = tmp_path / "cache"
    focus_sim = EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=64, focus_points=32), cache_dir=cache
    )
    run = train(config(60, 30), tmp_path / "run", progress=False, simulator=focus_sim)
    assert run.config.dagger.aux_visibility_coef == 10.0
    rows = (tmp_path / "run" / "train.csv").read_text().splitlines()
    header = rows[0].split(",")
    aux = [float(r.split(",")[header.index("aux_loss")]) for r in rows[1:]]
    assert aux[-1] < aux[0]
    policy = make_policy("pointnet-dagger", checkpoint=tmp_path / "run" / "final.pt")
    assert policy.observation_config.focus_points == 32  # type: ignore[attr-defined]
    short = config(20, 10)
    _assert_resumes_exactly(short, tmp_path, focus_sim)
    plain = make_config(
        "pointnet-a2c", data=str(dataset_dir), num_points=64, hparams="finetune",
        init=str(tmp_path / "run" / "final.pt"), steps=64,
    )  # fmt: skip
    with pytest.raises(ckpt.CheckpointError, match="32 of them focus points"):
        train(plain, tmp_path / "ft", progress=False, simulator=EmbodiedSimulator(
            dataset_dir, ObservationConfig(num_points=64), cache_dir=cache))  # fmt: skip
    with pytest.raises(InvalidValueError, match="--aux-visibility"):
        make_config("pointnet-il", data=str(dataset_dir), expert="x.pt", aux_visibility=1.0)


def test_target_crops_follow_the_targets_box() -> None:
    from redsim.policies.networks import target_crops

    depth = torch.full((2, 40, 50), 0.5)
    mask = torch.zeros(2, 40, 50)
    mask[0, 10:20, 5:9] = 1.0
    depth[0, 10:20, 10:13] = 0.45  # an occluder in front, right of the target
    depth[:, 30:, :] = 0.0  # no depth below row 30
    crops, box = target_crops(depth, mask, 20)
    assert crops.shape == (2, 3, 20, 20) and box.shape == (2, 4)
    # the box grown by half its size (rows) and by the least 4 pixels (columns)
    assert torch.allclose(box[0], torch.tensor([5 / 40, 25 / 40, 1 / 50, 13 / 50]))
    assert torch.allclose(box[1], torch.tensor([0.0, 1.0, 0.0, 1.0]))  # no target: all
    target, rel, valid = crops[0]
    assert target.sum() > 0 and float(target[10, 10]) == 1.0  # cell rows 10 -> pixel 15
    assert torch.allclose(rel[target > 0], torch.zeros(()))  # the target's own depth
    assert float(rel[10, 19]) == pytest.approx(-1.0)  # pixel (15, 12): 5 cm in front
    assert float(valid.min()) == 1.0 and float(crops[1, 0].sum()) == 0.0
    assert float(crops[1, 2][-1].sum()) == 0.0  # the image's rows without depth


def _train_and_act_live(cfg, sim: EmbodiedSimulator, tmp_path: Path) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """Train ``cfg`` (a DAgger student that reads the grid images) and check that its loss
    falls and that the policy loaded from its checkpoint acts on a live observation
    (points and grid images), which is returned."""
    from redsim.observation import cloud_observation, grid_images

    train(cfg, tmp_path / "run", progress=False, simulator=sim)
    rows = (tmp_path / "run" / "train.csv").read_text().splitlines()
    header = rows[0].split(",")
    loss = [float(r.split(",")[header.index("loss")]) for r in rows[1:]]
    assert loss[-1] < loss[0]
    policy = make_policy("pointnet-dagger", checkpoint=tmp_path / "run" / "final.pt")
    assert policy.uses_images  # type: ignore[attr-defined]
    rec = sim.reader.view(sim.scene_ids[0], 30, depth=True, modal=True)
    mask = rec.need("modal") == int(sim.instance_ids[0][0])
    depth = rec.need("depth_m")
    obs = {
        "points": cloud_observation(depth, mask, rec.intrinsics, np.random.default_rng(0),
                                    policy.observation_config),  # type: ignore[attr-defined]
        **grid_images(depth, mask),
    }  # fmt: skip
    policy.reset(obs)
    assert 0 <= policy.act(obs) < 5
    return obs


def test_pointnet_with_a_crop_trains_and_acts_live(dataset_dir: Path, tmp_path: Path) -> None:
    """A PointNet with a target crop reads the grid images: DAgger trains it (loss falls),
    the policy loaded from its checkpoint acts on the live observation (points and grid
    images), and a crop is refused for the CNN and without images."""
    from redsim.policies.networks import build_network, network_config, obs_to_tensors

    cfg = make_config(
        "pointnet-dagger", data=str(dataset_dir), num_points=64, crop=16, steps=40,
        eval_every=20, eval_episodes=10, threads=1, num_envs=16, teacher="oracle-path",
    )  # fmt: skip
    assert cfg.task().images and cfg.network().uses_images
    sim = EmbodiedSimulator(dataset_dir, ObservationConfig(num_points=64), cache_dir=tmp_path)
    obs = _train_and_act_live(cfg, sim, tmp_path)
    with pytest.raises(InvalidValueError, match="for PointNet"):
        network_config("cnn", crop_size=16)
    with pytest.raises(InvalidValueError, match="crop_size must be"):
        network_config("pointnet", crop_size=4)
    net = build_network(network_config("pointnet", crop_size=16))
    with pytest.raises(InvalidValueError, match="images=True"):
        obs_to_tensors({"points": obs["points"][None]}, net.config)


def test_target_statistics_read_the_targets_outline() -> None:
    """Area, compactness and the shares of the outline at the image edge, at missing depth
    and in front of a nearer surface (2 cm: past the 1 cm gap, not the 3 cm one)."""
    from redsim.policies.networks import NUM_TARGET_STATS, target_statistics

    depth = torch.full((3, 10, 12), 0.5)
    mask = torch.zeros(3, 10, 12)
    mask[0, 3:7, 4:8] = 1.0  # a 4 x 4 target: 16 pixels, 16 outline edges
    depth[0, 3:7, 8] = 0.48  # right of it, 2 cm nearer: 4 edges occluded
    depth[0, 2, 4:8] = 0.0  # above it, no depth: 4 edges
    depth[0, 7, 4:8] = 0.6  # below it, farther: free
    mask[1, 0:2, 0:3] = 1.0  # in the corner: 5 of its 10 edges at the image's edge
    stats = target_statistics(depth, mask)
    assert stats.shape == (3, NUM_TARGET_STATS)
    expected0 = [np.log1p(16) / 8, 1.0, 16 / 4 / 8, 0.0, 4 / 16, 4 / 16, 0.0]
    assert torch.allclose(stats[0], torch.tensor(expected0, dtype=torch.float32))
    assert torch.allclose(stats[1, 3:], torch.tensor([0.5, 0.0, 0.0, 0.0]))
    assert torch.equal(stats[2], torch.zeros(NUM_TARGET_STATS))  # no target pixel
    depth[0, 3:7, 8] = 0.45  # 5 cm nearer: past both gaps
    assert torch.allclose(target_statistics(depth, mask)[0, 5:], torch.tensor([0.25, 0.25]))


def test_target_statistics_served_trained_and_acting_live(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """The simulator serves the target statistics without the images: its table (and, with
    noisy masks, its computation) equals what the network computes from the images, and
    a network reads either the same way. DAgger trains a student on the statistics alone,
    and the policy loaded from its checkpoint acts on the live observation (points and
    grid images)."""
    from redsim.envs.simulator import NoiseConfig
    from redsim.policies.networks import (
        build_network,
        network_config,
        obs_to_tensors,
        target_statistics,
    )

    sim = EmbodiedSimulator(dataset_dir, ObservationConfig(num_points=64), cache_dir=tmp_path)
    morph = EmbodiedSimulator(
        dataset_dir, ObservationConfig(num_points=64), noise=NoiseConfig(mask_morph_px=2),
        cache_dir=tmp_path,
    )  # fmt: skip
    n = len(sim.scene_ids)
    rng = np.random.default_rng(0)
    scenes = rng.integers(0, n, 64)
    views = rng.integers(0, 180, 64)
    targets = np.array([sim.instance_ids[s][rng.integers(0, sim.num_instances[s])] for s in scenes])
    targets[0] = 99  # not an instance of the scene: no target pixel, all zero
    net = build_network(network_config("pointnet", target_stats=True))
    net.eval()
    for source in (sim, morph):
        args = (scenes, views, targets)
        obs = source.observe_batch(*args, np.random.default_rng(1), images=True, poses=False)
        assert "target_stats" not in obs  # asked for the images only
        stats = source.observe_batch(
            *args, np.random.default_rng(1), target_stats=True, poses=False
        )
        assert "depth" not in stats and "target_mask" not in stats
        assert np.array_equal(stats["points"], obs["points"])  # the same random stream
        computed = target_statistics(
            torch.from_numpy(obs["depth"]),
            torch.from_numpy(obs["target_mask"].astype(np.float32)),
        )
        assert torch.allclose(torch.from_numpy(stats["target_stats"]), computed, atol=1e-6)
        assert float(computed[:, 1].sum()) > 32 and not stats["target_stats"][0].any()
        with torch.no_grad():
            from_images = net(obs_to_tensors(obs, net.config))[0]
            from_stats = net(obs_to_tensors(stats, net.config))[0]
        assert torch.allclose(from_images, from_stats, atol=1e-5)
    with pytest.raises(InvalidValueError, match="target_stats=True"):
        obs_to_tensors({"points": obs["points"]}, net.config)
    with pytest.raises(InvalidValueError, match="images=True"):  # a crop needs the images
        obs_to_tensors(stats, network_config("pointnet", crop_size=16, target_stats=True))
    with pytest.raises(InvalidValueError, match="for PointNet"):
        network_config("cnn", target_stats=True)
    cfg = make_config(
        "pointnet-dagger", data=str(dataset_dir), num_points=64, target_stats=True, steps=40,
        eval_every=20, eval_episodes=10, threads=1, num_envs=16, teacher="oracle-path",
    )  # fmt: skip
    task = cfg.task()
    assert task.target_stats and not task.images and cfg.network().uses_images
    _train_and_act_live(cfg, sim, tmp_path)


def test_recurrent_dagger_trains_on_whole_episodes_and_resumes_exactly(
    dataset_dir: Path, sim: EmbodiedSimulator, tmp_path: Path
) -> None:
    """A DAgger student with an LSTM: it trains on stored whole episodes (the unrolled
    trunk equals stepping the LSTM through each episode), the loss falls, a stopped run
    resumes to the same weights, and the checkpoint acts as a recurrent policy."""
    from redsim.policies.networks import obs_to_tensors
    from redsim.training.dagger import DAggerConfig, DAggerLearner

    with pytest.raises(InvalidValueError, match="--expert"):
        make_config("pointnet-dagger", data=str(dataset_dir), expert="x.pt")

    def config(steps: int, every: int):  # type: ignore[no-untyped-def]
        return make_config(
            "pointnet-dagger", data=str(dataset_dir), lstm=32, protocol="released",
            num_points=NUM_POINTS, steps=steps, eval_every=every, eval_episodes=10,
            threads=1, num_envs=16, teacher="oracle-path", labels="set",
        )  # fmt: skip

    cfg = config(80, 80)
    assert cfg.episode.reward == "released" and cfg.network().lstm_hidden == 32
    run = train(cfg, tmp_path / "run", progress=False, simulator=sim)
    assert run.summary["complete"]
    rows = (tmp_path / "run" / "train.csv").read_text().splitlines()
    header = rows[0].split(",")
    loss = [float(r.split(",")[header.index("loss")]) for r in rows[1:]]
    assert np.mean(loss[-2:]) < np.mean(loss[:2]), loss
    policy = make_policy("pointnet-dagger", checkpoint=tmp_path / "run" / "final.pt")
    net = policy.net  # type: ignore[attr-defined]
    assert net.recurrent
    # the sequence trunk of a batch of stored episodes equals stepping through each
    learner = DAggerLearner(
        net, sim, DAggerConfig(teacher="oracle-path", num_envs=8, batch_size=64),
        cfg.task("train"), seed=3,
    )  # fmt: skip
    learner.update()
    assert learner.episodes_stored > 0
    episode_rows, lengths = learner._sample()
    assert lengths is not None and len(episode_rows) == int(lengths.sum())
    obs = obs_to_tensors(
        sim.observe_batch(*episode_rows[:, :3].T, np.random.default_rng(0), poses=False),
        net.config,
    )
    net.eval()
    with torch.no_grad():
        unrolled = net.sequence_trunk(obs, lengths)
        stepped, start = [], 0
        for n in lengths.tolist():
            state = None
            for t in range(start, start + n):
                x, state = net.trunk({"points": obs["points"][t : t + 1]}, state)
                stepped.append(x)
            start += n
    torch.testing.assert_close(unrolled, torch.cat(stepped), rtol=1e-5, atol=1e-5)
    # the policy carries its state: the same observation twice gives new logits
    one = {"points": sim.observe_batch(*episode_rows[:1, :3].T, np.random.default_rng(1),
                                       poses=False)["points"][0]}  # fmt: skip
    policy.reset(one)
    policy.act(one)
    assert policy._state is not None and float(policy._state[0].abs().sum()) > 0  # type: ignore[attr-defined]
    _assert_resumes_exactly(config(20, 10), tmp_path, sim)


# ---------------------------------------------------------------- info-gain


def test_info_gain_maps_views_and_moves_toward_hidden_space(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """The occupancy map marks the target's surface and frees the space in front of it;
    a second view of the far side reveals unknown target-region voxels; on the tiny
    dataset the policy beats grasping at once, and it times its steps."""
    from redsim.policies.info_gain import _POSES, InfoGainPolicy, _toward

    sim = EmbodiedSimulator(dataset_dir, ObservationConfig(num_points=1024), cache_dir=tmp_path)
    # a partly hidden target seen from the middle elevation
    vis = sim.visibility[0]
    middle = (np.arange(180) // 36 == 2)[:, None]
    view, col = map(int, np.argwhere((vis > 0.3) & (vis < 0.9) & middle)[0])
    target = int(sim.instance_ids[0][col])
    pol = InfoGainPolicy()
    obs = sim.observe(sim.scene_ids[0], view, target, np.random.default_rng(0))
    pol.integrate(obs.points, _POSES[view])
    assert pol.target.sum() > 0 and (pol.state == 1).sum() > (pol.state == 2).sum() > 0
    before = len(pol.region())
    far = (view + 18) % 36 + 36 * (view // 36)  # the same elevation, opposite azimuth
    gain = pol.gains(np.array([far, view]))
    assert gain[0] > gain[1] >= 0
    pol.integrate(
        sim.observe(sim.scene_ids[0], far, target, np.random.default_rng(1)).points, _POSES[far]
    )
    assert len(pol.region()) < before
    assert _toward(0, 36) == int(Action.UP) and _toward(0, 1) == int(Action.RIGHT)
    assert _toward(0, 35) == int(Action.LEFT)
    ev = EvalConfig(split="all", episodes=40, seed=3)
    made: list[InfoGainPolicy] = []

    def make(i: int) -> InfoGainPolicy:
        made.append(make_policy("info-gain", seed=i))  # type: ignore[arg-type]
        return made[-1]

    ig = evaluate_policy(make, sim, ev).success_rate
    init = evaluate_policy(lambda i: make_policy("initial"), sim, ev).success_rate
    assert ig > init + 0.2, (ig, init)
    assert sum(p.steps for p in made) > 40 and sum(p.seconds for p in made) > 0


# ---------------------------------------------------------------- planner none


def test_viewpoint_only_trials_run_no_execution(tmp_path: Path) -> None:
    """``--planner none``: live viewpoint trials with no planning, physics or feasibility
    check; the summary reports viewpoint success and pairs rows on it."""
    from redsim.benchmark.report import markdown_table
    from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark

    cfg = BenchConfig(
        "red_clutter",
        ("initial", "oracle-greedy"),
        ("oracle",),
        ("none",),
        2,
        height=120,
        width=160,
    )
    summary = run_benchmark(cfg, tmp_path / "run", workers=1, progress=False, cache=tmp_path / "c")
    records = read_records(tmp_path / "run" / "trials.jsonl")
    assert len(records) == 4
    for r in records:
        assert r["failure"] == "not_executed" and not r["physical_success"]
        assert r["execution"] is None and r["target"]["oracle_grasp"] is None
        assert "execute" not in r["timing"] and "physics_build" not in r["timing"]
    assert summary["paired"] == [] and len(summary["paired_viewpoint"]) == 1
    assert "not executed" in markdown_table(summary)
    greedy = [r for r in records if r["spec"]["policy"] == "oracle-greedy"]
    assert any(r["views"] > 1 for r in greedy)
    with pytest.raises(UnknownNameError, match="none"):
        run_benchmark(
            BenchConfig(
                "red_clutter", ("initial",), ("oracle",), ("nope",), 1, height=120, width=160
            ),
            tmp_path / "bad",
            progress=False,
        )


# ---------------------------------------------------------------- released networks


def test_the_released_pointnet_has_an_input_transform_that_starts_as_the_identity() -> None:
    from redsim.policies.networks import build_network, network_config

    cfg = network_config("pointnet", "released", 1024)
    assert cfg.input_transform and cfg.point_channels == (64, 128, 1024) and cfg.lstm_hidden == 1024
    net = build_network(cfg)
    x = {"points": torch.randn(2, 300, 4)}
    with torch.no_grad():
        with_tnet = net.features(x)
        tnet, net.tnet = net.tnet, None
        without = net.features(x)
        net.tnet = tnet
    assert torch.allclose(with_tnet, without, atol=1e-6)  # identity at initialisation
    logits, value, state = net(x)
    assert logits.shape == (2, 5) and value.shape == (2,) and state is not None
    loss = logits.sum() + value.sum()
    loss.backward()
    assert net.tnet is not None and any(p.grad is not None for p in net.tnet.parameters())


def test_the_released_cnn_reads_rgb_and_mask_with_the_released_strides() -> None:
    from redsim.policies.networks import CNNConfig, build_network, network_config, obs_to_tensors

    cfg = network_config("cnn", "released")
    assert isinstance(cfg, CNNConfig) and cfg.inputs == "rgb+mask" and cfg.uses_rgb
    assert cfg.conv_channels == (64, 64, 32, 16) and cfg.conv_kernels == (10, 5, 3, 3)
    assert cfg.conv_strides == (3, 2, 2, 2) and cfg.fc_hidden == (4096, 2048, 1024)
    assert cfg.input_hw == (160, 214) and cfg.conv_output_hw() == (5, 7)
    assert cfg.simulator_inputs == {"images": True, "target_stats": False, "rgb": True}
    net = build_network(cfg)
    first = net.conv[0]
    assert isinstance(first, torch.nn.Conv2d) and first.in_channels == 4
    assert first.stride == (3, 3)
    rgb = torch.randint(0, 256, (2, 160, 214, 3), dtype=torch.uint8)
    mask = torch.zeros(2, 160, 214)
    mask[:, 60:90, 80:120] = 1.0
    obs = {"points": np.zeros((2, 8, 4), np.float32), "depth": np.zeros((2, 160, 214), np.float32),
           "target_mask": mask.numpy(), "rgb": rgb.numpy()}  # fmt: skip
    logits, value, _ = net(obs_to_tensors(obs, cfg))
    assert logits.shape == (2, 5) and value.shape == (2,)
    # the colours matter to it (the depth does not)
    other = dict(obs, rgb=np.ascontiguousarray(255 - obs["rgb"]), depth=obs["depth"] + 1.0)
    with torch.no_grad():
        a, b = net(obs_to_tensors(obs, cfg))[1], net(obs_to_tensors(other, cfg))[1]
        c = net(obs_to_tensors(dict(obs, depth=obs["depth"] + 1.0), cfg))[1]
    assert not torch.allclose(a, b) and torch.equal(a, c)
    with pytest.raises(InvalidValueError, match="rgb=True"):
        obs_to_tensors({k: v for k, v in obs.items() if k != "rgb"}, cfg)
    paper = network_config("cnn", "paper", cnn_inputs="rgb+mask")
    assert isinstance(paper, CNNConfig) and paper.uses_rgb and paper.conv_strides == (4, 2, 1, 1)
    depth_released = network_config("cnn", "released", cnn_inputs="depth+mask")
    assert isinstance(depth_released, CNNConfig) and not depth_released.uses_rgb
    assert network_config("cnn").simulator_inputs["rgb"] is False
    with pytest.raises(UnknownNameError, match="depth\\+mask"):
        network_config("cnn", cnn_inputs="rgb")
    with pytest.raises(InvalidValueError, match="for CNN"):
        network_config("pointnet", cnn_inputs="rgb+mask")


def test_the_simulator_serves_rgb_and_a_cnn_on_rgb_trains_and_acts_live(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """The simulator serves each view's RGB image on the stride grid (the dataset's image
    subsampled, built into a file once; no random draws, so the points are unchanged), the
    dm_env env observes it, DAgger trains a CNN on RGB + mask (its loss falls), and the
    policy loaded from the checkpoint acts in a live viewpoint-only benchmark trial,
    which renders the RGB for it."""
    from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark
    from redsim.envs import ViewpointEnv
    from redsim.policies.base import POLICIES
    from redsim.policies.learned import LearnedPolicy

    sim = EmbodiedSimulator(dataset_dir, ObservationConfig(num_points=64), cache_dir=tmp_path)
    rng = np.random.default_rng(0)
    scenes = rng.integers(0, len(sim.scene_ids), 16)
    views = rng.integers(0, 180, 16)
    targets = np.array([sim.instance_ids[s][0] for s in scenes])
    args = (scenes, views, targets)
    plain = sim.observe_batch(*args, np.random.default_rng(1), images=True, poses=False)
    served = sim.observe_batch(*args, np.random.default_rng(1), images=True, rgb=True, poses=False)
    assert served["rgb"].dtype == np.uint8 and served["rgb"].shape == (16, *sim.grid_hw, 3)
    assert np.array_equal(served["points"], plain["points"])
    for i in (0, 7):
        rec = sim.reader.view(sim.scene_ids[scenes[i]], int(views[i]), rgb=True)
        assert np.array_equal(served["rgb"][i], rec.need("rgb")[::3, ::3])
    assert len(list(sim.cache_dir.glob("rgb_grid_*.npy"))) == 1
    env = ViewpointEnv(sim, ViewpointTaskConfig(split="train", images=True, rgb=True))
    first = env.reset().observation
    assert first["rgb"].shape == env.observation_spec()["rgb"].shape == (*sim.grid_hw, 3)

    cfg = make_config(
        "cnn-dagger", data=str(dataset_dir), num_points=64, cnn_inputs="rgb+mask", steps=40,
        eval_every=20, eval_episodes=10, threads=1, num_envs=16, teacher="oracle-path",
    )  # fmt: skip
    task = cfg.task()
    assert task.rgb and task.images and cfg.network().uses_rgb
    train(cfg, tmp_path / "run", progress=False, simulator=sim)
    rows = (tmp_path / "run" / "train.csv").read_text().splitlines()
    header = rows[0].split(",")
    loss = [float(r.split(",")[header.index("loss")]) for r in rows[1:]]
    assert np.mean(loss[-2:]) < np.mean(loss[:2]), loss
    weights = tmp_path / "run" / "final.pt"
    policy = make_policy("cnn-dagger", checkpoint=weights)
    assert policy.uses_rgb  # type: ignore[attr-defined]

    seen: list[set[str]] = []

    class RGBPolicy(LearnedPolicy):  # a user's own learned policy, registered by name
        name = "test-rgb-cnn"
        kind = "cnn"
        methods = ("cnn-dagger",)

        def __init__(self, seed: int = 0, **kwargs: object) -> None:
            super().__init__(checkpoint=weights, seed=seed, grasp_at_cap=True)

        def act(self, observation: dict[str, np.ndarray]) -> int:  # type: ignore[override]
            seen.append(set(observation))
            assert observation["rgb"].shape == (*observation["mask"].shape, 3)
            return super().act(observation)

    if "test-rgb-cnn" not in POLICIES:
        POLICIES.register(RGBPolicy)
    bench = BenchConfig("red_clutter", ("test-rgb-cnn",), ("oracle",), ("none",), 1,
                        height=120, width=160)  # fmt: skip
    run_benchmark(bench, tmp_path / "bench", workers=1, progress=False, cache=tmp_path / "c")
    (record,) = read_records(tmp_path / "bench" / "trials.jsonl")
    assert record["failure"] == "not_executed" and record["views"] >= 1
    assert seen and all({"points", "depth", "mask", "rgb"} <= keys for keys in seen)
