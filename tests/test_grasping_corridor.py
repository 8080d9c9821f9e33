"""The motion-corridor test of planned grasps (redsim/grasping/corridor.py)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from synthetic import cylinder_view

from redsim import geometry as geo
from redsim.control.executor import ExecutionSettings
from redsim.errors import InvalidValueError
from redsim.grasping import PlanRequest, make_planner
from redsim.grasping.corridor import (
    CorridorConfig,
    corridor_collides,
    lift_above_support,
    support_height,
)
from redsim.grasping.gpd import GPDConfig
from redsim.grasping.hand import hand_model


def _top_down(x: float, y: float, tcp_z: float) -> np.ndarray:
    """A tcp pose approaching straight down (-z), closing along world y."""
    rot = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    return geo.make_transform(rot, np.array([x, y, tcp_z]))


def _slab(x0: float, x1: float, y0: float, y1: float, z: float, step: float = 0.004) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], axis=1)


def test_defaults_follow_the_executor() -> None:
    assert CorridorConfig().approach_m == ExecutionSettings().pregrasp_distance_m
    with pytest.raises(InvalidValueError, match=r"lengths and margin"):
        CorridorConfig(pad_m=-1.0)


def test_an_obstacle_on_the_way_in_blocks_the_grasp_and_the_target_does_not() -> None:
    """A point 6 cm above a finger (on the approach, outside the hand at the grasp) blocks
    the grasp; the same point flagged as the target's, inside the closing region, does not;
    a point beside the corridor does not."""
    hand = hand_model()
    pose = _top_down(0.0, 0.0, 0.10)
    finger_y = hand.max_aperture_m / 2 + hand.finger_width_m / 2
    cfg = CorridorConfig(support=False)
    tip_z = 0.10 - hand.fingertip_z_m
    on_way = np.array([[0.0, finger_y, tip_z + hand.hand_depth_m + 0.06]])
    beside = np.array([[0.0, finger_y + 0.10, tip_z + 0.03]])
    between = np.array([[0.0, 0.0, tip_z + 0.01]])
    assert corridor_collides(pose, on_way, hand, cfg)[0]
    assert not corridor_collides(pose, beside, hand, cfg)[0]
    assert not corridor_collides(pose, between, hand, cfg, target=np.array([True]))[0]
    # the same obstacle is missed when the approach check is off, caught again by the descent
    assert not corridor_collides(pose, on_way, hand, CorridorConfig(approach_m=0, rise_m=0))[0]


def test_support_height_and_lifting_out_of_it() -> None:
    """The support is the plane under the target, not a larger lower one; a downward hand
    below it is backed out to clear it, a horizontal one cannot be."""
    cfg = CorridorConfig()
    table = _slab(-0.4, 0.4, -0.4, 0.4, 0.72, step=0.01)
    platter = _slab(-0.15, 0.15, -0.15, 0.15, 0.75)
    target = _slab(-0.02, 0.02, -0.01, 0.01, 0.76)
    pts = np.concatenate([table, platter, target])
    roi = np.r_[np.zeros(len(table) + len(platter), bool), np.ones(len(target), bool)]
    z = support_height(pts, roi, cfg)
    assert z is not None and abs(z - 0.75) < 1e-6
    hand = hand_model()
    low = _top_down(0.0, 0.0, 0.75 + hand.fingertip_z_m - 0.01)  # fingertips 1 cm into it
    side = geo.make_transform(
        np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), np.array([0, 0, 0.755])
    )
    moved, ok = lift_above_support(np.stack([low, side]), hand, 0.75, 0.003)
    assert ok.tolist() == [True, False]
    tips = moved[0, 2, 3] - hand.fingertip_z_m
    assert tips == pytest.approx(0.753, abs=1e-9)
    assert corridor_collides(low, np.zeros((0, 3)), hand, cfg, support_z=0.75)[0]
    assert not corridor_collides(moved[0], np.zeros((0, 3)), hand, cfg, support_z=0.75)[0]


@functools.lru_cache(maxsize=1)
def _cylinder_with_wall() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The synthetic standing cylinder plus a tall wall of points 7 cm to one side."""
    v = cylinder_view(yaw_deg=20.0)
    world = geo.transform_points(v.world_T_cam, v.points_cam)
    ys, zs = np.meshgrid(np.arange(-0.1, 0.1, 0.004), np.arange(0.0, 0.25, 0.004))
    wall = np.stack([np.full(ys.size, 0.07), ys.ravel(), zs.ravel()], axis=1)
    wall[:, :2] += v.centre[:2]
    pts = np.concatenate([world, wall])
    cam = geo.transform_points(geo.invert_transform(v.world_T_cam), pts)
    roi = np.r_[v.roi, np.zeros(len(wall), bool)]
    return cam, roi, v.world_T_cam


def test_planned_grasps_have_a_free_way_in_and_stay_above_the_support() -> None:
    """With a wall beside the cylinder, no returned gpd grasp's corridor meets the wall or
    goes below the plane; without the corridor test some do."""
    pts, roi, pose = _cylinder_with_wall()
    hand = hand_model()
    on = make_planner("gpd").plan(PlanRequest(pts, pose, roi, seed=0))
    off = make_planner(
        "gpd", config=GPDConfig(corridor=CorridorConfig(approach_m=0, rise_m=0, support=False))
    ).plan(PlanRequest(pts, pose, roi, seed=0))
    assert on.grasps and off.grasps
    world = geo.transform_points(pose, pts)
    others = world[~roi]
    strict = CorridorConfig(pad_m=0.0)
    poses_on = np.stack([g.world_T_tcp for g in on.grasps])
    poses_off = np.stack([g.world_T_tcp for g in off.grasps])
    assert not corridor_collides(poses_on, others, hand, strict, support_z=0.0).any()
    assert corridor_collides(poses_off, others, hand, strict, support_z=0.0).any()


def test_hands_that_would_squeeze_a_neighbour_are_dropped() -> None:
    """A wall of another object's points between the fingers of the cylinder's grasps: the
    planner keeps none of the hands that enclose it (at most ``max_other_points``)."""
    from redsim.grasping.candidates import others_between_fingers
    from redsim.grasping.cloud import preprocess

    v = cylinder_view(yaw_deg=20.0)
    world = geo.transform_points(v.world_T_cam, v.points_cam)
    # a thin upright plate of another object touching the cylinder's side
    ys, zs = np.meshgrid(np.arange(-0.02, 0.02, 0.003), np.arange(0.0, 0.10, 0.003))
    plate = np.stack([np.full(ys.size, 0.036), ys.ravel(), zs.ravel()], axis=1)
    plate[:, :2] += v.centre[:2]
    pts = geo.transform_points(geo.invert_transform(v.world_T_cam), np.concatenate([world, plate]))
    roi = np.r_[v.roi, np.zeros(len(plate), bool)]
    req = PlanRequest(pts, v.world_T_cam, roi, seed=0)
    planner = make_planner("gpd")
    result = planner.plan(req)
    loose = make_planner("gpd", config=GPDConfig(max_other_points=None)).plan(req)
    cloud = preprocess(pts, v.world_T_cam, roi, planner.config.cloud)
    hand = hand_model()
    if result.grasps:
        kept = others_between_fingers(np.stack([g.world_T_tcp for g in result.grasps]), cloud, hand)
        assert kept.max() <= planner.config.max_other_points
    assert loose.grasps
    loose_counts = others_between_fingers(
        np.stack([g.world_T_tcp for g in loose.grasps]), cloud, hand
    )
    assert loose_counts.max() > 3
    with pytest.raises(InvalidValueError, match="max_other_points"):
        GPDConfig(max_other_points=-1)


def test_the_support_just_under_the_fingertips_does_not_block() -> None:
    """A top-down hand with its fingertips 3 mm above the table (non-target points) has a
    free way in: the clearance pad is sideways and behind, never past the fingertips."""
    hand = hand_model()
    pose = _top_down(0.0, 0.0, 0.75 + 0.003 + hand.fingertip_z_m)
    table = _slab(-0.2, 0.2, -0.2, 0.2, 0.75)
    assert not corridor_collides(pose, table, hand, CorridorConfig(), support_z=0.75)[0]
    lower = _top_down(0.0, 0.0, 0.75 - 0.002 + hand.fingertip_z_m)
    assert corridor_collides(lower, table, hand, CorridorConfig(), support_z=0.75)[0]


def _side_camera() -> np.ndarray:
    """A camera 1 m in front of the origin (at -x), 0.8 m up, looking along world +x."""
    rot = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns x, y, z
    return geo.make_transform(rot, np.array([-1.0, 0.0, 0.8]))


def test_the_unseen_space_behind_a_neighbour_is_a_shadow() -> None:
    """A camera sees a neighbour's front face; a top-down grasp whose fingers go down just
    behind that face meets no seen point but crosses the neighbour's shadow: ``prefer``
    ranks it after a grasp in the open, ``block`` drops it, 0 depth leaves it alone."""
    from redsim.grasping.candidates import prefer_seen_free
    from redsim.grasping.corridor import Corridor, shadow_points

    ys, zs = np.meshgrid(np.arange(0.0, 0.12, 0.004), np.arange(0.70, 0.86, 0.004))
    face = np.stack([np.full(ys.size, 0.05), ys.ravel(), zs.ravel()], axis=1)
    target = _slab(-0.02, 0.02, -0.10, -0.08, 0.72)
    world = np.concatenate([face, target])
    roi = np.r_[np.zeros(len(face), bool), np.ones(len(target), bool)]
    cam = _side_camera()
    points_cam = geo.transform_points(geo.invert_transform(cam), world)
    request = PlanRequest(points_cam, cam, roi)
    hand = hand_model()
    behind = _top_down(0.09, 0.06, 0.78)  # fingers 2-6 cm behind the face
    open_ = _top_down(-0.06, 0.06, 0.78)  # in front of it, in the camera's view
    poses = np.stack([behind, open_])

    seen_only = Corridor.from_request(request, hand, CorridorConfig(support=False))
    assert not seen_only.blocked(poses).any() and not seen_only.shadowed(poses).any()
    prefer = Corridor.from_request(request, hand, CorridorConfig(support=False, shadow_m=0.06))
    assert prefer.shadowed(poses).tolist() == [True, False]
    assert not prefer.blocked(poses).any()
    order, ranked, flip, shadowed = prefer_seen_free(poses, np.array([False, False]), prefer)
    assert order.tolist() == [1, 0] and shadowed.tolist() == [False, True]
    assert not flip.any()
    np.testing.assert_array_equal(ranked[0], open_)
    block = Corridor.from_request(
        request, hand, CorridorConfig(support=False, shadow_m=0.06, shadow="block")
    )
    assert block.blocked(poses).tolist() == [True, False]
    # the shadow runs along the camera ray, to the depth asked, one point per voxel
    sh = shadow_points(np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 3)), 0.03, 0.008)
    assert np.allclose(sh[:, :2], 0.0) and 1.0 < sh[:, 2].min() and sh[:, 2].max() <= 1.031
    with pytest.raises(InvalidValueError, match=r"shadow 'maybe': allowed prefer, block"):
        CorridorConfig(shadow="maybe")


def test_a_grasp_free_both_ways_keeps_the_turn_out_of_the_shadow() -> None:
    """Of a grasp the planner checked both ways, only the turn whose way in is out of the
    shadow is kept, and the executor may no longer turn it."""
    from types import SimpleNamespace

    from redsim.grasping.base import TURN_ABOUT_APPROACH
    from redsim.grasping.candidates import prefer_seen_free

    pose = _top_down(0.0, 0.0, 0.8)
    turned = pose @ TURN_ABOUT_APPROACH

    def shadowed(poses: np.ndarray) -> np.ndarray:  # only the turned hand is in a shadow
        return np.array([np.allclose(p, turned) for p in poses])

    corridor = SimpleNamespace(config=CorridorConfig(shadow_m=0.03), shadowed=shadowed)
    for start in (pose, turned):
        _, ranked, flip, shade = prefer_seen_free(start[None], np.array([True]), corridor)
        np.testing.assert_allclose(ranked[0], pose, atol=1e-12)
        assert flip.tolist() == [False] and shade.tolist() == [False]


def test_the_descent_test_matches_raising_the_hand_step_by_step() -> None:
    """The interval form of the descent check gives what raising every hand by each
    sampled offset and testing its boxes gives, on random hands and points."""
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from redsim.grasping.corridor import _descent_hits, poses_hit_boxes

    rng = np.random.default_rng(3)
    hand = hand_model()
    box = hand.body_boxes[0]
    n = 300
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    poses[:, :3, 3] = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], (n, 3))
    rise = rng.uniform(0.0, 0.25, n)
    rise[:10] = 0.0
    rise[10:20] = 0.2  # an exact multiple of the step
    points = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.4], (400, 3))
    step = 0.01
    got = _descent_hits(poses, rise, step, points, box, cKDTree(points[:, :2]))
    want = np.zeros(n, dtype=bool)
    tree = cKDTree(points)
    for k in range(1, int(np.ceil(rise.max() / step - 1e-9)) + 1):
        todo = np.flatnonzero(rise > (k - 1) * step)
        up = poses[todo].copy()
        up[:, 2, 3] += np.minimum(k * step, rise[todo])
        want[todo] |= poses_hit_boxes(up, points, (box,), tree)
    assert 20 < want.sum() < n - 20  # both outcomes occur
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("aspect", [0.5, 1.0, 1.5, 3.0, 100.0])
def test_box_pairs_find_every_point_once_whatever_the_tiling(aspect: float) -> None:
    """``box_pairs`` cuts a box into tiles searched one by one: the (pose, point) pairs
    are exactly those a test of every point at every pose finds, each once."""
    from scipy.spatial import cKDTree

    from redsim.grasping.corridor import box_pairs, tcp_coordinates
    from redsim.grasping.hand import Box

    rng = np.random.default_rng(5)
    rotations = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(40)]
    poses = np.stack(
        [
            geo.make_transform(r * np.sign(np.linalg.det(r)), rng.uniform(-0.05, 0.05, 3))
            for r in rotations
        ]
    )
    points = rng.uniform(-0.12, 0.12, (3000, 3))
    local = tcp_coordinates(poses, points)
    m_all, n_all = np.meshgrid(np.arange(len(poses)), np.arange(len(points)), indexing="ij")
    every = np.stack(local(m_all.ravel(), n_all.ravel()), axis=1)
    tree = cKDTree(points)
    boxes = (
        Box((-0.011, -0.005, -0.16), (0.011, 0.005, 0.02)),  # a finger swept 14 cm back
        Box((-0.1, -0.1, -0.0001), (0.1, 0.1, 0.0001)),  # a flat plate: at most 8 x 8 tiles
    )
    for box in boxes:
        h, j, xyz = box_pairs(poses, box, tree, local, aspect=aspect)
        inside = box.contains(every)
        expected = set(
            zip(m_all.ravel()[inside].tolist(), n_all.ravel()[inside].tolist(), strict=True)
        )
        found = list(zip(h.tolist(), j.tolist(), strict=True))
        assert len(expected) > 20 and len(found) == len(set(found)) and set(found) == expected
        np.testing.assert_array_equal(xyz, np.stack(local(h, j), axis=1))
    inverted = Box((0.01, 0.0, 0.0), (-0.01, 0.01, 0.01))
    assert len(box_pairs(poses, inverted, tree, local)[0]) == 0
