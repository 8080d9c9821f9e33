"""The ``oracle`` reference planner: registration, geometry of its grasps, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from redsim import scene
from redsim.assets import catalog, robot
from redsim.errors import InvalidValueError, UnknownNameError
from redsim.grasping.base import PLANNERS, Grasp, PlanRequest, make_planner
from redsim.grasping.oracle import OraclePlanner, OracleSettings, object_cloud


def request_for(
    sm: scene.SceneModel, data: object, target: int | None, seed: int = 0
) -> PlanRequest:
    return PlanRequest.without_view(sm, data, target, seed)


@pytest.fixture(scope="module")
def two_objects() -> tuple[scene.SceneModel, object]:
    sm = scene.build_model(scene.sample_scene(5, names=["cola", "bowl"]), with_robot=True)
    return sm, sm.make_data()


def test_oracle_is_registered() -> None:
    """make_planner("oracle") builds an OraclePlanner; its settings pass through; unknown names list the valid ones."""
    planner = make_planner("oracle", top_yaws=6)
    assert isinstance(planner, OraclePlanner) and planner.name == "oracle"
    assert planner.settings.top_yaws == 6
    assert "oracle" in PLANNERS
    with pytest.raises(UnknownNameError):
        make_planner("no-such-planner")


def test_oracle_needs_privileged_state(two_objects: tuple[scene.SceneModel, object]) -> None:
    """Without scene_model/data/target, or with a target that does not exist, it raises InvalidValueError."""
    sm, data = two_objects
    planner = OraclePlanner()
    with pytest.raises(InvalidValueError):
        planner.plan(request_for(sm, data, None))
    with pytest.raises(InvalidValueError):
        planner.plan(request_for(sm, data, 3))
    with pytest.raises(InvalidValueError):
        OracleSettings(top_yaws=0)


def test_oracle_grasps_are_ranked_fit_the_hand_and_name_the_object(
    two_objects: tuple[scene.SceneModel, object],
) -> None:
    """Grasps come best first, open at most 85 mm, centre on the target, and their info names it;
    top-down grasps approach straight down, side grasps horizontally, tilted ones at one of the
    tilts from the vertical (20, 40, 60 deg)."""
    sm, data = two_objects
    hand = robot.gripper_geometry()
    for target, name in ((1, "cola"), (2, "bowl")):
        result = OraclePlanner().plan(request_for(sm, data, target))
        assert result.grasps, result.reason
        scores = [g.score for g in result.grasps]
        assert scores == sorted(scores, reverse=True)
        centre = data.xipos[sm.object_body_ids[target - 1]]  # type: ignore[attr-defined]
        for g in result.grasps:
            assert isinstance(g, Grasp)
            assert 0 < g.width_m <= hand.max_aperture_m + 1e-9
            assert g.info["object"] == name and g.info["instance"] == target
            assert g.info["kind"] in ("top", "side", "tilted")
            assert g.info["object_width_m"] < g.width_m
            assert np.linalg.norm(g.world_T_tcp[:3, 3] - centre) < 0.12
            if g.info["kind"] == "top":
                np.testing.assert_allclose(g.approach, [0.0, 0.0, -1.0], atol=1e-9)
            elif g.info["kind"] == "side":
                assert abs(g.approach[2]) < 1e-9
            else:
                tilt = np.degrees(np.arccos(-g.approach[2]))
                assert min(abs(tilt - t) for t in (20.0, 40.0, 60.0)) < 1e-6
        assert result.info["object"] == name


def test_bowl_is_grasped_by_its_rim() -> None:
    """The upright 150 mm bowl is wider than the hand: every oracle grasp closes across its thin
    wall (< 25 mm), from above (straight or tilted), at the rim."""
    sm = scene.build_model(scene.sample_scene(0, names=["bowl"]), with_robot=True)
    data = sm.make_data()
    assert data.xmat[sm.object_body_ids[0]].reshape(3, 3)[2, 2] > 0.99  # upright
    result = OraclePlanner().plan(request_for(sm, data, 1))
    assert result.grasps
    centre = data.xpos[sm.object_body_ids[0]]
    for g in result.grasps:
        assert g.info["object_width_m"] < 0.025 and g.info["kind"] in ("top", "tilted")
        radial = np.linalg.norm(g.world_T_tcp[:2, 3] - centre[:2])
        assert 0.05 < radial < 0.08  # at the rim (radius 75 mm)


def test_oracle_grasps_are_antipodal_on_a_box() -> None:
    """On the box (a convex hull), the closing axis of the best grasp is normal to two opposite faces."""
    sm = scene.build_model(scene.sample_scene(0, names=["box"]), with_robot=True)
    data = sm.make_data()
    best = OraclePlanner().plan(request_for(sm, data, 1)).grasps[0]
    body_R = data.xmat[sm.object_body_ids[0]].reshape(3, 3)
    closing_in_body = body_R.T @ best.world_T_tcp[:3, 1]
    assert np.max(np.abs(closing_in_body)) > np.cos(np.radians(10))  # along a face normal


def test_oracle_is_deterministic(two_objects: tuple[scene.SceneModel, object]) -> None:
    """The same request (same seed) gives the same grasps."""
    sm, data = two_objects
    a = OraclePlanner().plan(request_for(sm, data, 1, seed=3)).grasps
    b = OraclePlanner().plan(request_for(sm, data, 1, seed=3)).grasps
    assert len(a) == len(b)
    for ga, gb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ga.world_T_tcp, gb.world_T_tcp)
        assert ga.width_m == gb.width_m and ga.score == gb.score


def test_oracle_is_a_function_of_the_scene(two_objects: tuple[scene.SceneModel, object]) -> None:
    """By default the request's seed does not change the oracle's grasps (the feasibility
    check and the executed plan see the same ones); ``sample_seed=None`` uses it."""
    sm, data = two_objects

    def poses(planner: OraclePlanner, seed: int) -> np.ndarray:
        return np.stack(
            [g.world_T_tcp for g in planner.plan(request_for(sm, data, 1, seed)).grasps]
        )

    np.testing.assert_array_equal(poses(OraclePlanner(), 0), poses(OraclePlanner(), 7))
    seeded = OraclePlanner(OracleSettings(sample_seed=None))
    a, b = poses(seeded, 0), poses(seeded, 7)
    assert a.shape != b.shape or not np.array_equal(a, b)


def test_object_cloud_lies_on_the_collision_meshes(
    two_objects: tuple[scene.SceneModel, object],
) -> None:
    """Surface samples stay inside each object's bounding radius and have unit or zero normals."""
    sm, data = two_objects
    cloud = object_cloud(sm.model, data, sm.instance_of_geom, 0.003, 0, min_points=2000)
    for inst, name in ((1, "cola"), (2, "bowl")):
        pts = cloud.points[cloud.owner == inst]
        assert len(pts) >= 2000
        centre = data.xpos[sm.object_body_ids[inst - 1]]  # type: ignore[attr-defined]
        radius = catalog.load_catalog()[name].bounding_radius_m
        assert np.linalg.norm(pts - centre, axis=1).max() < radius + 0.006
    norms = np.linalg.norm(cloud.normals, axis=1)
    assert np.all((np.abs(norms - 1) < 1e-9) | (norms == 0))


def test_flat_notebook_has_no_grasp() -> None:
    """The notebook lying flat offers no antipodal grasp to a parallel hand: the planner says so."""
    sc = scene.sample_scene(0, names=["notebook"])
    sm = scene.build_model(sc, with_robot=True)
    data = sm.make_data()
    up = data.xmat[sm.object_body_ids[0]].reshape(3, 3)[:, 2]
    assert abs(up[2]) > 0.95  # flat
    result = OraclePlanner().plan(request_for(sm, data, 1))
    assert result.grasps == [] and result.reason is not None and "notebook" in result.reason
