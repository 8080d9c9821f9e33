"""The ``gpd`` and ``baseline`` planners end to end, with the shipped LeNet weights."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from synthetic import SyntheticView, cylinder_view

from redsim import geometry as geo
from redsim.errors import AssetError, InvalidValueError, UnknownNameError
from redsim.grasping import PLANNERS, PlanRequest, PlanResult, make_planner
from redsim.grasping.baseline import BaselinePlanner
from redsim.grasping.classifier import DEFAULT_WEIGHTS, load_classifier
from redsim.grasping.gpd import GPDPlanner
from redsim.grasping.hand import hand_model
from redsim.grasping.labels import SceneSurface, antipodal_labels


@functools.lru_cache(maxsize=4)
def _view(lying: bool) -> SyntheticView:
    return cylinder_view(lying=lying, yaw_deg=20.0)


@functools.lru_cache(maxsize=4)
def _plan(planner: str, lying: bool, seed: int = 0) -> PlanResult:
    v = _view(lying)
    return make_planner(planner).plan(PlanRequest(v.points_cam, v.world_T_cam, v.roi, seed=seed))


def _axis_between_fingers(pose: np.ndarray, view: SyntheticView) -> bool:
    """Whether the cylinder's axis passes through the closing region of the hand at ``pose``."""
    hand = hand_model()
    t = np.linspace(-view.height_m / 2, view.height_m / 2, 241)
    axis_pts = view.centre + t[:, None] * view.axis
    local = geo.transform_points(geo.invert_transform(pose), axis_pts)
    return bool(
        np.any(
            (np.abs(local[:, 0]) <= hand.hand_height_m / 2)
            & (np.abs(local[:, 1]) < hand.max_aperture_m / 2)
            & (local[:, 2] >= hand.finger_root_z_m)
            & (local[:, 2] <= hand.fingertip_z_m)
        )
    )


@pytest.mark.parametrize("lying", [False, True])
def test_top_gpd_grasps_on_a_cylinder_close_across_the_diameter_and_are_antipodal(
    lying: bool,
) -> None:
    """On a synthetic cylinder cloud, the five best GPD grasps close across the diameter
    (closing axis normal to the cylinder axis, contacts a diameter apart) and pass the
    antipodal test on the exact cylinder mesh."""
    view = _view(lying)
    result = _plan("gpd", lying)
    assert result.reason is None and len(result.grasps) >= 5
    top = result.grasps[:5]
    scores = [g.score for g in result.grasps]
    assert scores == sorted(scores, reverse=True)
    for g in top:
        assert abs(g.world_T_tcp[:3, 1] @ view.axis) < math.sin(math.radians(20))
    surface = SceneSurface.from_meshes([view.mesh()])
    labels = antipodal_labels(np.stack([g.world_T_tcp for g in top]), surface, 1, hand_model())
    assert labels.good.all()
    # contacts a diameter apart: the closing line passes within 11 mm of the axis
    assert np.allclose(labels.width_m, 2 * view.radius_m, atol=0.004)


def test_baseline_grasps_a_lying_cylinder_from_above_across_it() -> None:
    """The geometric baseline approaches a lying cylinder from above, closing across its diameter."""
    view = _view(True)
    result = _plan("baseline", True)
    assert result.reason is None and result.grasps
    best = result.grasps[0].world_T_tcp
    assert np.allclose(best[:3, 2], [0.0, 0.0, -1.0])
    assert abs(best[:3, 1] @ view.axis) < math.sin(math.radians(5))
    assert _axis_between_fingers(best, view)


def _points_in_hand(
    pose: np.ndarray, points_world: np.ndarray, palm_depth_m: float, shrink_m: float = 0.0
) -> int:
    """How many points lie inside the open fingers or the palm (shrunk by ``shrink_m``)."""
    hand = hand_model()
    local = geo.transform_points(geo.invert_transform(pose), points_world)
    count = 0
    for box in (*hand.finger_boxes(), hand.palm_box(palm_depth_m)):
        lo, hi = np.asarray(box.lo) + shrink_m, np.asarray(box.hi) - shrink_m
        count += int(np.all((local >= lo) & (local <= hi), axis=1).sum())
    return count


@functools.lru_cache(maxsize=1)
def _clutter_view() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rendered 3-object clutter at 240 x 320: cloud, ROI of object 1, camera pose."""
    from redsim import render, scene

    sc = scene.sample_scene(11, names=["cola", "box", "cup"])
    sm = scene.build_model(sc, with_robot=False)
    data = sm.make_data()
    with render.SceneRenderer(sm, 240, 320) as r:
        view = r.render_viewpoint(data, geo.Viewpoint(45.0, 60.0), rgb=False, amodal=False)
    assert view.depth_m is not None and view.modal is not None
    pts, rc = geo.unproject_depth(view.depth_m, view.intrinsics)
    return pts, view.modal[rc[:, 0], rc[:, 1]] == 1, view.world_T_cam


@pytest.mark.parametrize("planner", ["gpd", "baseline"])
def test_no_returned_grasp_collides_with_the_cloud(planner: str) -> None:
    """No point of the planner's voxel cloud of a rendered clutter view lies inside a returned
    hand's open fingers or palm, and no input point lies deeper inside them than the voxel
    resolution (half a voxel diagonal)."""
    from redsim.grasping.cloud import preprocess

    pts, roi, pose = _clutter_view()
    p = make_planner(planner)
    result = p.plan(PlanRequest(pts, pose, roi, seed=2))
    assert result.grasps, result.reason
    cloud = preprocess(pts, pose, roi, p.config.cloud)
    world = geo.transform_points(pose, pts)
    palm = p.config.candidates.palm_depth_m if planner == "gpd" else p.config.palm_depth_m
    slack = math.sqrt(3) * p.config.cloud.voxel_size_m / 2
    for g in result.grasps:
        assert _points_in_hand(g.world_T_tcp, cloud.points, palm) == 0
        assert _points_in_hand(g.world_T_tcp, world, palm, shrink_m=slack) == 0


@pytest.mark.parametrize("planner", ["gpd", "baseline"])
def test_empty_roi_returns_no_grasps_with_a_reason(planner: str) -> None:
    """An ROI with no points, or only non-finite ones, gives no grasps and says why."""
    v = _view(False)
    p = make_planner(planner)
    empty = p.plan(PlanRequest(v.points_cam, v.world_T_cam, np.zeros(len(v.roi), dtype=bool)))
    assert (
        empty.grasps == []
        and isinstance(empty.reason, str)
        and "region of interest" in empty.reason
    )
    pts = v.points_cam.copy()
    pts[v.roi] = np.nan
    nan_roi = p.plan(PlanRequest(pts, v.world_T_cam, v.roi))
    assert nan_roi.grasps == [] and nan_roi.reason


def test_nan_points_are_dropped_not_propagated() -> None:
    """Adding NaN and inf rows to the cloud changes nothing in the plan."""
    v = _view(True)
    clean = _plan("gpd", True, seed=5)
    extra = np.array([[np.nan, 0.0, 0.4], [0.01, np.inf, 0.5], [np.nan] * 3])
    pts = np.concatenate([v.points_cam[:100], extra, v.points_cam[100:]])
    roi = np.concatenate([v.roi[:100], [True, True, False], v.roi[100:]])
    dirty = make_planner("gpd").plan(PlanRequest(pts, v.world_T_cam, roi, seed=5))
    assert len(dirty.grasps) == len(clean.grasps)
    for a, b in zip(clean.grasps, dirty.grasps, strict=True):
        assert np.all(np.isfinite(b.world_T_tcp)) and np.isfinite(b.score)
        assert np.array_equal(a.world_T_tcp, b.world_T_tcp) and a.score == b.score


def test_classifier_loads_the_shipped_weights_and_scores_deterministically() -> None:
    """The packaged checkpoint loads with its training record; scores and plans repeat exactly."""
    assert DEFAULT_WEIGHTS.is_file()
    clf = load_classifier()
    assert clf.meta["evaluation"]["test_objects"]["n"] > 0
    d = clf.descriptor
    images = np.random.default_rng(0).random((64, d.channels, d.image_size, d.image_size))
    images = images.astype(np.float32)
    first = clf.score(images)
    assert np.all((first >= 0) & (first <= 1))
    assert np.array_equal(first, clf.score(images))
    assert np.array_equal(first, clf.score(images[::-1])[::-1])  # batching does not matter
    v = _view(False)
    a = GPDPlanner().plan(PlanRequest(v.points_cam, v.world_T_cam, v.roi, seed=9))
    b = GPDPlanner().plan(PlanRequest(v.points_cam, v.world_T_cam, v.roi, seed=9))
    assert [g.score for g in a.grasps] == [g.score for g in b.grasps]
    assert all(
        np.array_equal(x.world_T_tcp, y.world_T_tcp)
        for x, y in zip(a.grasps, b.grasps, strict=True)
    )


def test_planners_are_registered_and_bad_weights_fail_clearly(tmp_path: Path) -> None:
    """gpd and baseline are in the registry; missing or corrupt weights raise one AssetError."""
    assert isinstance(make_planner("baseline"), BaselinePlanner)
    assert isinstance(make_planner("gpd"), GPDPlanner)
    assert {"gpd", "baseline"} <= set(PLANNERS.names())
    with pytest.raises(UnknownNameError, match="gpd"):
        make_planner("gdp")
    with pytest.raises(AssetError, match="redsim train gpd"):
        GPDPlanner(weights=tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(AssetError, match="not a readable torch file"):
        GPDPlanner(weights=bad)


def test_loaded_weights_hold_no_subnormal_number_and_score_as_before() -> None:
    """Subnormal weights are zeroed at load (they only slow some CPUs down) and no score
    moves; the bf16 option scores close to float32; a bad precision is refused."""
    import torch

    from redsim.grasping.classifier import GraspClassifier, LeNet
    from redsim.grasping.gpd import GPDConfig

    clf = load_classifier()
    tiny = torch.finfo(torch.float32).tiny
    for name, param in clf.net.named_parameters():
        assert not bool(((param.abs() < tiny) & (param != 0)).any()), name
    d = clf.descriptor
    images = np.random.default_rng(1).random((32, d.channels, d.image_size, d.image_size))
    images = images.astype(np.float32)
    # the same weights with every zero made subnormal score the same, once cleaned
    net = LeNet(clf.net.channels, clf.net.size)
    net.load_state_dict(clf.net.state_dict())
    with torch.no_grad():
        for param in net.parameters():
            param[param == 0] = tiny / 4
    before = [float(p.abs().lt(tiny).logical_and(p != 0).sum()) for p in net.parameters()]
    assert sum(before) > 0
    dirty = GraspClassifier(net, d)
    assert not any(bool(((p.abs() < tiny) & (p != 0)).any()) for p in dirty.net.parameters())
    assert np.array_equal(dirty.score(images), clf.score(images))
    bf16 = clf.score(images, "bfloat16")
    assert np.abs(bf16 - clf.score(images)).max() < 0.05
    with pytest.raises(InvalidValueError, match="float32, bfloat16"):
        clf.score(images, "float16")
    with pytest.raises(InvalidValueError, match="float32, bfloat16"):
        GPDConfig(precision="half")


@pytest.mark.parametrize("size", [16, 17, 20, 23])
def test_lenet_inference_path_gives_the_training_path_numbers_to_the_bit(size: int) -> None:
    """In eval mode the LeNet pools before its ReLUs with strided maxima; the scores are
    exactly those of the layer stack used in training (odd sizes included)."""
    import torch

    from redsim.grasping.classifier import LeNet

    torch.manual_seed(size)
    net = LeNet(12, size)
    x = torch.randn(33, 12, size, size)
    x[x < 0.5] = 0.0  # grasp images are mostly empty: ties at zero
    with torch.no_grad():
        trained = net.head(net.features(x))
        net.eval()
        fast = net(x)
    assert torch.equal(fast, trained)
    if size == 20:
        clf = load_classifier()
        images = np.abs(np.random.default_rng(0).normal(size=(50, 12, 20, 20))).astype(np.float32)
        with torch.no_grad():
            stack = clf.net.head(clf.net.features(torch.from_numpy(images)))
        expected = torch.softmax(stack.double(), dim=1)[:, 1].numpy()
        np.testing.assert_array_equal(clf.score(images), expected)
