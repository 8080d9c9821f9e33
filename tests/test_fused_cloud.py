"""Planning on the views seen so far: the fused cloud, its normals, the task switch, trials
and the suite (the table turns between the suite's views)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from dm_control.rl import control
from scipy.spatial import cKDTree

from redsim import geometry as geo
from redsim.benchmark.runner import BenchConfig, read_records, run_benchmark
from redsim.benchmark.views import LiveViewSource
from redsim.envs import Action
from redsim.episode.grasp import fused_cloud, view_cloud
from redsim.episode.scenes import trial_scene
from redsim.episode.tasks import GraspSpec, TaskSpecError, load_task, parse_task
from redsim.errors import InvalidValueError
from redsim.grasping.cloud import preprocess

SMALL = {"height": 120, "width": 160}


def _median_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Median distance from each point of ``a`` to the nearest of ``b``."""
    return float(np.median(cKDTree(b).query(a)[0]))


def test_fused_views_land_on_the_same_surfaces(tmp_path: Path) -> None:
    """Two live views of one scene, fused into the first's frame: the second's points are
    its own cloud moved by the relative pose (origins: its camera centre), and the target's
    surfaces seen by both coincide to millimetres."""
    task = load_task("single_object")
    scene, _ = trial_scene(task, 0, tmp_path)
    target = scene.objects[0].instance_id
    with LiveViewSource(scene, 240, 320) as src:
        a, b = src.view(geo.viewpoint_index(50, 0)), src.view(geo.viewpoint_index(50, 20))
        mask_a, mask_b = a.need("modal") == target, b.need("modal") == target
        alone = fused_cloud(a, mask_a)
        pts_a, roi_a = view_cloud(a, mask_a)
        assert alone[2] is None
        np.testing.assert_array_equal(alone[0], pts_a)
        np.testing.assert_array_equal(alone[1], roi_a)
        pts, roi, origins = fused_cloud(a, mask_a, [(b, mask_b)])
    pts_b, roi_b = view_cloud(b, mask_b)
    n = len(pts_a)
    assert len(pts) == n + len(pts_b) and origins is not None
    np.testing.assert_array_equal(roi[n:], roi_b)
    np.testing.assert_allclose(
        geo.transform_points(a.world_T_cam, pts[n:]),
        geo.transform_points(b.world_T_cam, pts_b),
        atol=1e-9,
    )
    assert np.all(origins[:n] == 0.0)
    cam_b_in_a = geo.transform_points(geo.invert_transform(a.world_T_cam), b.world_T_cam[:3, 3])
    np.testing.assert_allclose(origins[n:], np.broadcast_to(cam_b_in_a, (len(pts_b), 3)))
    gap = _median_gap(pts[n:][roi[n:]], pts_a[roi_a])
    assert gap < 0.003, gap


def test_normals_face_the_camera_each_point_was_seen_from() -> None:
    """A tabletop seen from above and a shelf's underside seen from below: with per-point
    camera centres the normals face each one's own camera; without them, all face the
    request's camera (above)."""
    g = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, 26), np.linspace(-0.05, 0.05, 26)), -1)
    g = g.reshape(-1, 2)
    top = np.column_stack([g, np.zeros(len(g))])
    under = np.column_stack([g, np.full(len(g), 0.06)])
    pts_world = np.concatenate([top, under])
    world_T_cam = geo.make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.5])
    pts_cam = geo.transform_points(geo.invert_transform(world_T_cam), pts_world)
    below = geo.transform_points(geo.invert_transform(world_T_cam), np.array([0.0, 0.0, -0.4]))
    origins = np.concatenate([np.zeros((len(top), 3)), np.broadcast_to(below, (len(under), 3))])
    roi = np.ones(len(pts_cam), dtype=bool)
    fused = preprocess(pts_cam, world_T_cam, roi, origins_cam=origins)
    single = preprocess(pts_cam, world_T_cam, roi)
    low = fused.points[:, 2] < 0.03
    assert low.any() and (~low).any()
    assert np.all(fused.normals[low, 2] > 0.99) and np.all(fused.normals[~low, 2] < -0.99)
    assert np.all(single.normals[:, 2] > 0.99)
    np.testing.assert_allclose(fused.points, single.points)
    with pytest.raises(InvalidValueError, match="origins_cam"):
        preprocess(pts_cam, world_T_cam, roi, origins_cam=origins[:-1])
    with pytest.raises(InvalidValueError, match="origins_cam"):
        preprocess(pts_cam, world_T_cam, roi, origins_cam=np.full_like(origins, np.nan))


def test_the_grasp_section_of_a_task_spec() -> None:
    """``[grasp] cloud`` takes view or fused; anything else is one error naming both. A
    task at the default keeps the config of runs recorded before the section existed."""
    spec = parse_task({"name": "x", "grasp": {"cloud": "fused"}}, "spec.toml")
    assert spec.grasp == GraspSpec("fused") and spec.to_dict()["grasp"] == {"cloud": "fused"}
    assert "grasp" not in load_task("red_clutter").to_dict()
    assert load_task("red_clutter").grasp.cloud == "view"
    with pytest.raises(TaskSpecError, match=r"spec\.toml: grasp.*'merged'.*view, fused"):
        parse_task({"name": "x", "grasp": {"cloud": "merged"}}, "spec.toml")
    with pytest.raises(TaskSpecError, match=r"grasp: unknown key 'views'"):
        parse_task({"name": "x", "grasp": {"views": 3}}, "spec.toml")


def test_a_fused_trial_plans_on_every_view_it_visited(tmp_path: Path) -> None:
    """red_clutter with ``cloud = "fused"``: the planner's cloud holds one view per distinct
    viewpoint the policy visited, and more of the target than the grasp view alone."""
    text = Path(load_task("red_clutter").source).read_text()
    for cloud in ("view", "fused"):
        spec = tmp_path / f"{cloud}.toml"
        spec.write_text(text + f'\n[grasp]\ncloud = "{cloud}"\n')
        cfg = BenchConfig(str(spec), ("random",), ("oracle",), ("baseline",), 1, **SMALL)
        run_benchmark(cfg, tmp_path / cloud, progress=False, cache=tmp_path / "cache")
    (view,) = read_records(tmp_path / "view" / "trials.jsonl")
    (fused,) = read_records(tmp_path / "fused" / "trials.jsonl")
    assert view["visited"] == fused["visited"] and len(set(fused["visited"])) >= 2
    assert view["planner"]["cloud_views"] == 1
    assert fused["planner"]["cloud_views"] == len(set(fused["visited"]))
    assert fused["planner"]["roi_points"] > view["planner"]["roi_points"]


def test_the_suite_carries_its_earlier_views_with_the_turntable() -> None:
    """In the suite the table turns for each azimuth: the earlier views, re-posed by the
    table's turn, still land on the target's surfaces seen now, and the grasp plans on all
    three views."""
    from redsim.suite.active_grasp import ActiveGrasp, ActiveGraspSettings, Physics

    spec = dataclasses.replace(load_task("single_object"), grasp=GraspSpec("fused"))
    task = ActiveGrasp(spec, ActiveGraspSettings(planner="baseline", **SMALL), random=3)
    env = control.Environment(Physics.from_scene(None), task, time_limit=float("inf"))
    env.reset()
    for a in (Action.RIGHT, Action.RIGHT):
        env.step(int(a))
    physics = env.physics
    seen = task.seen_views(physics)  # the poses the grasp will use
    assert len(seen) == 2
    now = task.current_view
    target = task.episode.target
    pts, roi, _ = fused_cloud(now, now.need("modal") == target, seen)
    n_now = len(view_cloud(now, now.need("modal") == target)[0])
    here = pts[:n_now][roi[:n_now]]
    assert _median_gap(pts[n_now:][roi[n_now:]], here) < 0.004
    ts = env.step(int(Action.GRASP))
    assert ts.last() and task.episode.attempt is not None
    assert task.episode.attempt.planner["cloud_views"] == 3
