"""The dm_control suite: conformance (as dm_control's suite_test) and consistency with the dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dm_control.rl import control

from redsim import suite
from redsim.dataset.readers import open_dataset
from redsim.envs import Action
from redsim.errors import InvalidValueError

SMALL = {"height": 120, "width": 160}


def _episode(env: control.Environment, actions: list[int]) -> list:
    ts = env.reset()
    trace = [ts.observation["points"].copy()]
    for a in actions:
        ts = env.step(a)
        trace += [ts.reward, ts.observation["points"].copy()]
        if ts.last():
            break
    return trace


@pytest.mark.parametrize(("domain", "task"), suite.ALL_TASKS)
def test_task_conformance(domain: str, task: str) -> None:
    """Every task: specs hold, observations are finite and match their specs, rewards are finite and in
    range, a grasp ends the episode, and the same seed replays the same episode."""
    env = suite.load(domain, task, task_kwargs={"random": 3, "images": True, **SMALL})
    assert isinstance(env, control.Environment)
    obs_spec, action_spec = env.observation_spec(), env.action_spec()
    assert action_spec.num_values == 5
    low, high = env.task.reward_range()
    actions = [int(Action.RIGHT), int(Action.UP), int(Action.GRASP)]
    ts = env.reset()
    for name, spec in obs_spec.items():
        spec.validate(ts.observation[name])
        assert np.all(np.isfinite(ts.observation[name]))
    for bad in (True, "3", 2.5):  # not actions 1, 3 and 2: one clear error, nothing moves
        with pytest.raises(InvalidValueError, match=r"0\.\.4"):
            env.step(bad)
    assert env.task.episode.steps == 0
    for a in actions:
        ts = env.step(a)
        assert np.isfinite(ts.reward) and low <= ts.reward <= high
        for name, spec in obs_spec.items():
            spec.validate(ts.observation[name])
        if ts.last():
            break
    assert ts.last() and ts.discount == 0.0
    assert env.task.episode.physical_success in (True, False)
    again = suite.load(domain, task, task_kwargs={"random": 3, "images": True, **SMALL})
    first, second = (
        _episode(env_a := suite.load(domain, task, task_kwargs={"random": 5, **SMALL}), actions),
        _episode(again, actions),
    )
    del env_a
    replay = _episode(suite.load(domain, task, task_kwargs={"random": 5, **SMALL}), actions)
    for x, y in zip(first, replay, strict=True):
        assert np.array_equal(x, y)
    assert len(second) > 0


def test_unknown_names_list_the_valid_ones() -> None:
    """Unknown domains and tasks raise ValueError listing what exists."""
    with pytest.raises(ValueError, match="valid: active_grasp"):
        suite.load("cartpole", "swingup")
    with pytest.raises(ValueError, match="valid: red_clutter, single_object"):
        suite.load("active_grasp", "juggle")
    with pytest.raises(ValueError, match="observe_from"):
        suite.load("active_grasp", "single_object", task_kwargs={"observe_from": "sky"})


def test_live_observation_equals_the_dataset(dataset_dir: Path) -> None:
    """For a scene of a generated dataset, the live view after physical camera moves equals the
    dataset's view of the same viewpoint, at the grid pose (median depth within 2 mm, instance masks on
    98 % of the pixels, psi within 0.05 at 120 x 160) and, within the arm's accuracy, at the wrist camera's actual
    pose. The table and floor behind the turntable are world-fixed, so only the objects compare.
    The remaining difference is physical: turning the turntable lets the pile slip about 0.7 mm
    per 60 degrees on it, which moves object edges by a fraction of a pixel; a round object
    rolls further (this scene's orange, the target, gains 15 of its 250 visible pixels after a
    120-degree turn: psi 0.73 live against 0.69 in the dataset, and the median depth differs
    by 1.8 mm at the third view; the bounds were 0.03 and 1.5 mm on the scenes of the first
    sampler, which held no rolling target)."""
    reader = open_dataset(dataset_dir)
    for observe_from, depth_tol, mask_agree, psi_tol in (
        ("grid", 0.002, 0.98, 0.05),
        ("wrist", 0.02, 0.93, 0.1),
    ):
        env = suite.load(
            "active_grasp",
            "red_clutter",
            task_kwargs={
                "random": 0,
                "data": str(dataset_dir),
                "observe_from": observe_from,
                **SMALL,
            },
        )
        env.reset()
        task = env.task
        for action in (None, int(Action.LEFT), int(Action.DOWN)):
            if action is not None:
                env.step(action)
            ep = task.episode
            live = task.current_view
            sid = reader.split("test")[ep.slot % len(reader.split("test"))]
            rec = reader.view(sid, ep.view)
            # the table and the floor do not turn with the turntable: compare the objects only
            both = (live.modal > 0) & (rec.modal > 0)
            assert np.median(np.abs(live.depth_m[both] - rec.depth_m[both])) <= depth_tol, (
                observe_from
            )
            assert (live.modal == rec.modal).mean() >= mask_agree, observe_from
            row = rec.instance_ids.index(ep.target)
            assert abs(ep.psi - rec.visibility[row]) <= psi_tol, (
                observe_from,
                ep.psi,
                rec.visibility[row],
            )
