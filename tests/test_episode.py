"""The episode layer: one set of rules, one chooser, one action validator, one record type."""

from __future__ import annotations

import numpy as np
import pytest

from redsim import geometry as geo
from redsim.benchmark.trial import TrialRecord, TrialSpec
from redsim.envs import rewards
from redsim.episode.rules import EpisodeRules, choose_episode, choose_episodes
from redsim.errors import InvalidValueError, UnknownNameError


def _tables(rng: np.random.Generator, n: int, objects: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Random (n, 180, I) visibility tables with a padded last column in odd rows."""
    vis = rng.random((n, geo.NUM_VIEWPOINTS, objects))
    vis[vis < 0.3] = 0.0  # some objects hidden at some views
    ids = np.tile(np.arange(1, objects + 1), (n, 1))
    ids[1::2, -1] = 0
    vis[1::2, :, -1] = 0.0
    return vis, ids


def test_least_visible_target_is_the_least_visible_visible_candidate() -> None:
    """For many random tables, the chosen target is the smallest psi at the start view among the
    candidates visible there (achievable ones when asked), never a padding column."""
    rng = np.random.default_rng(0)
    vis, ids = _tables(rng, 200)
    for achievable_only in (True, False):
        rules = EpisodeRules(achievable_only=achievable_only)
        starts, cols = choose_episodes(rules, vis, ids, np.random.default_rng(1))
        for k in range(len(ids)):
            exists = ids[k] > 0
            best = vis[k].max(axis=0)
            pool = exists & (best > rules.delta) if achievable_only else exists
            if not pool.any():
                pool = exists
            psi0 = vis[k, starts[k]]
            visible = pool & (psi0 > 0)
            use = visible if visible.any() else pool
            assert ids[k, cols[k]] > 0 and use[cols[k]]
            assert psi0[cols[k]] == pytest.approx(psi0[use].min())


def test_a_single_episode_is_a_batch_of_one() -> None:
    """choose_episode on one table draws exactly what choose_episodes does on a batch of one
    with the same generator state (the trial and the env share one code path)."""
    rng = np.random.default_rng(3)
    vis, ids = _tables(rng, 20)
    for rule in ("least_visible", "uniform"):
        rules = EpisodeRules(target_rule=rule)
        for k in range(len(ids)):
            one = choose_episode(rules, vis[k], ids[k], np.random.default_rng(k))
            s, c = choose_episodes(rules, vis[k : k + 1], ids[k : k + 1], np.random.default_rng(k))
            assert one == (int(s[0]), int(c[0]))


def test_fixed_rules_missing_views_and_bad_rules() -> None:
    """Fixed start and target are honoured; starts avoid missing views; a scene without any
    view, a target absent from a scene and unknown rules are one clear error each."""
    rng = np.random.default_rng(5)
    vis, ids = _tables(rng, 8)
    rules = EpisodeRules(target_rule="fixed", target_instance=3, start_rule="fixed", start_view=17)
    starts, cols = choose_episodes(rules, vis, ids, rng)
    assert np.all(starts == 17) and np.all(ids[np.arange(8), cols] == 3)
    present = np.zeros((8, geo.NUM_VIEWPOINTS), dtype=bool)
    present[:, [5, 77]] = True
    starts, _ = choose_episodes(EpisodeRules(), vis, ids, rng, present=present)
    assert set(starts.tolist()) <= {5, 77}
    present[2] = False
    with pytest.raises(InvalidValueError, match=r"episodes \[2\].*usable view"):
        choose_episodes(EpisodeRules(), vis, ids, rng, present=present)
    with pytest.raises(InvalidValueError, match="not in every scene"):
        choose_episodes(EpisodeRules(target_rule="fixed", target_instance=6), vis, ids, rng)
    with pytest.raises(UnknownNameError, match="valid: fixed, least_visible, released, uniform"):
        EpisodeRules(target_rule="biggest")
    with pytest.raises(InvalidValueError, match="start_view"):
        EpisodeRules(start_rule="fixed")
    with pytest.raises(InvalidValueError, match="delta"):
        EpisodeRules(delta=1.5)


@pytest.mark.parametrize("good", [0, 3, np.int64(4), 2.0, np.float32(1.0), np.array([3]), [1]])
def test_action_validator_accepts_integers(good: object) -> None:
    """Integers of any kind, integral floats and one-element arrays are actions."""
    assert rewards.validate_action(good) == int(np.asarray(good).reshape(()))


@pytest.mark.parametrize(
    "bad", [True, False, np.bool_(True), "3", b"3", 2.5, float("nan"), 5, -1, None, [1, 2], {}]
)
def test_action_validator_rejects_the_rest(bad: object) -> None:
    """Booleans and strings are not actions (they used to pass as 1 and 3), nor are fractions,
    NaN, out-of-range numbers, None or several values: one clear error naming 0..4."""
    with pytest.raises(InvalidValueError, match=r"0\.\.4"):
        rewards.validate_action(bad)


def test_batched_validator_checks_shape_and_dtype() -> None:
    """The batched envs' validator wants one integer per environment."""
    assert rewards.validate_actions(np.array([0, 4, 2]), (3,)).dtype == np.int64
    with pytest.raises(InvalidValueError, match="shape"):
        rewards.validate_actions(np.array([0, 4]), (3,))
    with pytest.raises(InvalidValueError, match="integers"):
        rewards.validate_actions(np.array([True, False, True]), (3,))


def test_neighbour_psi_follows_the_moves() -> None:
    """neighbour_psi looks up the grid view each action leads to; invalid moves are NaN."""
    table = np.arange(geo.NUM_VIEWPOINTS, dtype=float)
    top = geo.viewpoint_index(70, 0)
    out = rewards.neighbour_psi(top, lambda v: table[v])
    assert np.isnan(out[int(rewards.Action.UP)])
    assert out[int(rewards.Action.GRASP)] == top
    assert out[int(rewards.Action.DOWN)] == geo.viewpoint_index(60, 0)
    assert out[int(rewards.Action.RIGHT)] == geo.viewpoint_index(70, 10)
    assert out[int(rewards.Action.LEFT)] == geo.viewpoint_index(70, 350)


def test_trial_records_of_results_and_errors_share_one_type() -> None:
    """An error record is a TrialRecord too: it names the error, counts as trial_error, and its
    dict leaves out the fields the trial never reached (a finished record keeps them all)."""
    spec = TrialSpec("single_object", 3, "initial", "oracle", "oracle")
    rec = TrialRecord.failed(spec, "DatasetError: gone").to_dict()
    assert rec["failure"] == "trial_error" and rec["error"] == "DatasetError: gone"
    assert rec["key"] == spec.key and not rec["physical_success"]
    assert "execution" not in rec and "visited" not in rec
    ok = TrialRecord(spec.key, spec.to_dict(), 1, 0.5, 0.5, False, True, None, {}).to_dict()
    assert "error" not in ok and ok["failure"] is None and "execution" in ok


def test_grasp_turntable_angles_start_at_the_view_and_include_the_home_four() -> None:
    """The grasp view's angle first, its quarter and half turns, then the four the
    achievable-target check tries (the home orientation's), each once and in range."""
    import math

    from redsim import geometry as geo
    from redsim.control.camera_motion import turntable_angle_for
    from redsim.episode.grasp import grasp_turntable_angles

    limit = math.pi + 0.1
    home = grasp_turntable_angles(0, limit)
    assert len(home) == 4
    for index in (0, 13, 95, 179):
        angles = grasp_turntable_angles(index, limit)
        az = geo.viewpoint_from_index(index).azimuth_deg
        assert angles[0] == turntable_angle_for(az, 0.0, limit)
        assert all(abs(a) <= limit for a in angles)
        assert len(angles) == len(set(np.round(angles, 9)))
        assert all(any(abs(a - h) < 1e-9 for a in angles) for h in home)
        assert 4 <= len(angles) <= 8
