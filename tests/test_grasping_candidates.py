"""GPD candidates, descriptors and antipodal labels, checked against independent computations."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
import trimesh
from synthetic import cylinder_view

from redsim import geometry as geo
from redsim.grasping import candidates as cd
from redsim.grasping import descriptors as ds
from redsim.grasping.cloud import Cloud, preprocess
from redsim.grasping.hand import HandModel, hand_model
from redsim.grasping.labels import SceneSurface, antipodal_labels


@functools.lru_cache(maxsize=2)
def _cylinder_cloud(lying: bool) -> Cloud:
    v = cylinder_view(lying=lying, yaw_deg=20.0)
    return preprocess(v.points_cam, v.world_T_cam, v.roi)


def _in_any_box(local: np.ndarray, boxes: tuple) -> np.ndarray:
    out = np.zeros(len(local), dtype=bool)
    for b in boxes:
        out |= np.all((local >= b.lo) & (local <= b.hi), axis=1)
    return out


@pytest.mark.parametrize("lying", [False, True])
def test_candidates_are_collision_free_and_enclose_points(lying: bool) -> None:
    """Every hand leaves the collision cloud out of its fingers and palm and encloses points."""
    cloud = _cylinder_cloud(lying)
    hand = hand_model()
    cfg = cd.CandidateConfig(num_samples=120)
    cands = cd.generate_candidates(cloud, hand, np.random.default_rng(0), cfg)
    assert len(cands) > 100
    boxes = (*hand.finger_boxes(), hand.palm_box(cfg.palm_depth_m))
    for pose, inside in zip(cands.world_T_tcp, cands.points_inside, strict=True):
        local = geo.transform_points(geo.invert_transform(pose), cloud.collision_points)
        assert not _in_any_box(local, boxes).any()
        between = (
            (np.abs(local[:, 0]) <= hand.hand_height_m / 2)
            & (np.abs(local[:, 1]) < hand.max_aperture_m / 2)
            & (local[:, 2] >= hand.finger_root_z_m)
            & (local[:, 2] <= hand.fingertip_z_m)
        )
        assert between.sum() == inside >= cfg.min_points
        rot = pose[:3, :3]
        assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-9) and np.linalg.det(rot) > 0
        assert rot[2, 2] <= math.sin(math.radians(cfg.max_approach_up_deg)) + 1e-9


def test_candidates_are_a_function_of_the_seed() -> None:
    """The same seed gives identical candidates; another seed samples other points."""
    cloud = _cylinder_cloud(False)
    hand = hand_model()
    cfg = cd.CandidateConfig(num_samples=60)
    a = cd.generate_candidates(cloud, hand, np.random.default_rng(3), cfg)
    b = cd.generate_candidates(cloud, hand, np.random.default_rng(3), cfg)
    c = cd.generate_candidates(cloud, hand, np.random.default_rng(4), cfg)
    assert np.array_equal(a.world_T_tcp, b.world_T_tcp)
    assert not np.array_equal(a.sample_index, c.sample_index)


def test_hand_orientations_rotate_about_the_curvature_axis() -> None:
    """All hands of one sample share the x axis; approaches span [-90, 90) deg around -normal."""
    cloud = _cylinder_cloud(True)
    samples = np.flatnonzero(cloud.roi)[:5]
    cfg = cd.CandidateConfig()
    normal, binormal, axis = cd.local_frames(cloud, samples, cfg)
    rot = cd.hand_rotations(normal, binormal, axis, cd.orientation_angles(8))
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.allclose(rot[:, :, :, 0], axis[:, None, :])
    cos = -np.einsum("kji,ki->kj", rot[:, :, :, 2], normal)
    assert np.allclose(cos, np.cos(cd.orientation_angles(8))[None, :])


def test_curvature_axis_of_a_lying_cylinder_is_its_axis() -> None:
    """On the curved side of a lying cylinder, the local frame's axis is the cylinder's axis."""
    view = cylinder_view(lying=True, yaw_deg=20.0)
    cloud = _cylinder_cloud(True)
    side = cloud.roi & (np.abs(cloud.normals @ view.axis) < 0.1)
    rel = cloud.points - view.centre
    along = rel @ view.axis
    side &= np.abs(along) < view.height_m / 2 - 0.015  # away from the caps' edges
    samples = np.flatnonzero(side)
    assert len(samples) > 50
    _, _, axis = cd.local_frames(cloud, samples, cd.CandidateConfig())
    assert np.median(np.abs(axis @ view.axis)) > 0.98


def _reference_images(cloud: Cloud, pose: np.ndarray, cfg: ds.DescriptorConfig) -> np.ndarray:
    """One hand's grasp image, computed point by point (the definition, no vectorisation)."""
    hand = hand_model()
    s = cfg.image_size
    hx, half_w = hand.hand_height_m / 2, hand.outer_diameter_m / 2
    z0, z1 = hand.finger_root_z_m, hand.fingertip_z_m
    inv = geo.invert_transform(pose)
    sums = np.zeros((3, 5, s, s))
    counts = np.zeros((3, s, s))
    shadow = np.zeros((3, s, s), dtype=bool)
    ray = pose[:3, 3] - cloud.camera_position
    ray = inv[:3, :3] @ (ray / np.linalg.norm(ray))
    steps = np.arange(1, cfg.shadow_samples + 1) * cfg.shadow_length_m / cfg.shadow_samples

    def pixels(p: np.ndarray) -> list[tuple[int, int, float]]:
        u = (p[0] + hx) / (2 * hx)
        v = (p[1] + half_w) / (2 * half_w)
        w = (p[2] - z0) / (z1 - z0)

        def px(c: float) -> int:
            return min(max(int(c * s), 0), s - 1)

        return [(px(w), px(v), u), (px(w), px(u), v), (px(u), px(v), w)]

    def inside(p: np.ndarray) -> bool:
        return abs(p[0]) <= hx and abs(p[1]) <= half_w and z0 <= p[2] <= z1

    for q, n in zip(cloud.points, cloud.normals, strict=True):
        p = inv[:3, :3] @ q + inv[:3, 3]
        if not inside(p):
            continue
        nh = inv[:3, :3] @ n
        for k, (r, c, t) in enumerate(pixels(p)):
            sums[k, :3, r, c] += nh
            sums[k, 3, r, c] += t
            counts[k, r, c] += 1
        for st in steps:
            sp = p + st * ray
            if inside(sp):
                for k, (r, c, _) in enumerate(pixels(sp)):
                    shadow[k, r, c] = True
    img = np.zeros((15, s, s))
    for k in range(3):
        occ = counts[k] > 0
        denom = np.where(occ, counts[k], 1)
        img[5 * k : 5 * k + 3] = sums[k, :3] / denom
        img[5 * k + 3] = np.where(occ, 1 - 0.75 * sums[k, 3] / denom, 0)
        img[5 * k + 4] = shadow[k]
    return img


def test_descriptors_equal_the_point_by_point_definition() -> None:
    """The vectorised 15-channel images equal a per-point loop over the same hands, and the
    12-channel ones are the same without the occlusion channels."""
    cloud = _cylinder_cloud(False)
    hand = hand_model()
    cands = cd.generate_candidates(
        cloud, hand, np.random.default_rng(1), cd.CandidateConfig(num_samples=20)
    )
    cfg = ds.DescriptorConfig(occlusion=True)
    pick = np.linspace(0, len(cands) - 1, 6).astype(int)
    # each sample lies at x = y = 0 of its own hands, on pixel edges: move the hands off
    # them, by a shift that leaves every point well inside its pixel (a point within
    # rounding of an edge may fall either side, and which side depends on the CPU)
    for shift in (3.7e-4, 4.3e-4, 5.9e-4, 7.1e-4, 8.3e-4):
        poses = cands.world_T_tcp[pick].copy()
        poses[:, :3, 3] += shift * (
            poses[:, :3, 0] + 0.61 * poses[:, :3, 1] + 0.37 * poses[:, :3, 2]
        )
        if _edge_distance(cloud, poses, hand, cfg.image_size) > 1e-6:
            break
    else:
        raise AssertionError("no shift keeps the points off the pixel edges")
    images = ds.grasp_images(cloud, poses, hand, cfg)
    assert images.shape == (6, 15, cfg.image_size, cfg.image_size)
    for img, pose in zip(images, poses, strict=True):
        ref = _reference_images(cloud, pose, cfg)
        assert ref[3].any()  # the hand sees the cylinder
        assert np.allclose(img, ref, atol=2e-5)
    twelve = ds.grasp_images(cloud, poses, hand, ds.DescriptorConfig(occlusion=False))
    assert np.array_equal(twelve, np.delete(images, [4, 9, 14], axis=1))


def _edge_distance(cloud: Cloud, poses: np.ndarray, hand: HandModel, size: int) -> float:
    """The smallest distance [pixels] of a described point to a pixel edge."""
    hx, half_w = hand.hand_height_m / 2.0, hand.outer_diameter_m / 2.0
    lo = np.array([-hx, -half_w, hand.finger_root_z_m])
    hi = np.array([hx, half_w, hand.fingertip_z_m])
    out = np.inf
    for pose in poses:
        pix = ((cloud.points - pose[:3, 3]) @ pose[:3, :3] - lo) / (hi - lo) * size
        pix = pix[np.all((pix > -0.5) & (pix < size + 0.5), axis=1)]  # the volume's points
        out = min(out, float(np.abs(pix - np.round(pix)).min(initial=np.inf)))
    return out


def _box_surface() -> SceneSurface:
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    box.apply_translation((0.0, 0.0, 0.025))
    return SceneSurface.from_meshes([box])


def _top_down(yaw_deg: float, x: float = 0.0, tip_height: float = 0.01) -> np.ndarray:
    """tcp pose approaching straight down, closing along ``yaw``, fingertips at ``tip_height``."""
    hand = hand_model()
    yaw = math.radians(yaw_deg)
    closing = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    approach = np.array([0.0, 0.0, -1.0])
    rot = np.stack([np.cross(closing, approach), closing, approach], 1)
    return geo.make_transform(rot, [x, 0.0, tip_height + hand.fingertip_z_m])


def test_antipodal_labels_on_a_cube() -> None:
    """Across two faces is good; across the diagonal (edges), beside it, or into it is not."""
    hand = hand_model()
    surface = _box_surface()
    poses = np.stack(
        [
            _top_down(90.0),  # across the +-y faces: antipodal
            _top_down(0.0, tip_height=0.03),  # across the +-x faces, higher up
            _top_down(45.0),  # diagonal: the fingers meet edges
            _top_down(90.0, x=0.2),  # nothing between the fingers
            _top_down(0.0, x=0.045),  # a finger inside the cube
        ]
    )
    lab = antipodal_labels(poses, surface, 1, hand)
    assert lab.good.tolist() == [True, True, False, False, False]
    assert lab.collides.tolist() == [False, False, False, False, True]
    assert lab.contacts_both[:3].all() and not lab.contacts_both[3]
    assert np.allclose(lab.width_m[:2], 0.05, atol=0.003)
    # another instance's surface does not count as the target
    assert not antipodal_labels(poses[:1], surface, 2, hand).good[0]


def test_narrower_friction_cone_rejects_tilted_contacts() -> None:
    """Closing 15 deg off a face pair meets the cube at opposite vertical edges: the patches
    lie mostly on the faces 15 deg off the closing axis and their centres on a diagonal 30 deg
    off it, so a 40 deg cone accepts the grasp and a 10 deg cone rejects it."""
    from redsim.grasping.labels import LabelConfig

    hand = hand_model()
    surface = _box_surface()
    pose = _top_down(90.0 + 15.0)[None]
    wide = antipodal_labels(pose, surface, 1, hand, LabelConfig(cone_deg=40.0))
    narrow = antipodal_labels(pose, surface, 1, hand, LabelConfig(cone_deg=10.0))
    assert wide.good[0] and not narrow.good[0]


def test_turned_hand_images_are_the_images_of_the_turned_hand() -> None:
    """turn_hand_images equals describing the hand turned 180 deg about its approach axis."""
    cloud = _cylinder_cloud(True)
    hand = hand_model()
    cands = cd.generate_candidates(
        cloud, hand, np.random.default_rng(2), cd.CandidateConfig(num_samples=20)
    )
    poses = cands.world_T_tcp[:40].copy()
    poses[:, :3, 3] += 3.7e-4 * poses[:, :3, 0] + 2.3e-4 * poses[:, :3, 1]  # off pixel edges
    turned = poses @ np.diag([-1.0, -1.0, 1.0, 1.0])
    for occlusion in (True, False):
        cfg = ds.DescriptorConfig(occlusion=occlusion)
        direct = ds.grasp_images(cloud, turned, hand, cfg)
        assert np.abs(direct).sum() > 0
        assert np.allclose(
            ds.turn_hand_images(ds.grasp_images(cloud, poses, hand, cfg), occlusion),
            direct,
            atol=2e-5,
        )


def test_bite_keeps_hands_whose_target_points_lie_deep_enough() -> None:
    """``biting``: a hand passes when min_points ROI voxels lie min_bite behind its
    fingertips; one whose target voxels only graze the fingertips does not."""
    cloud = _cylinder_cloud(True)
    hand = hand_model()
    cfg = cd.CandidateConfig(num_samples=120, min_bite_m=0.0)
    cands = cd.generate_candidates(cloud, hand, np.random.default_rng(0), cfg)
    poses = cands.world_T_tcp
    assert cd.biting(poses, cloud, hand, cfg).all()  # 0: off
    bite = dataclasses.replace(cfg, min_bite_m=0.01)
    ok = cd.biting(poses, cloud, hand, bite)
    target = cloud.points[cloud.roi]
    for pose, keep in zip(poses, ok, strict=True):
        local = geo.transform_points(geo.invert_transform(pose), target)
        deep = (
            (np.abs(local[:, 0]) <= hand.hand_height_m / 2)
            & (np.abs(local[:, 1]) <= hand.max_aperture_m / 2)
            & (local[:, 2] >= hand.finger_root_z_m)
            & (local[:, 2] <= hand.fingertip_z_m - 0.01)
        )
        assert keep == (deep.sum() >= cfg.min_points)
    # backing a kept hand out along its approach until only 4 mm of bite is left drops it
    i = int(np.flatnonzero(ok)[0])
    local = geo.transform_points(geo.invert_transform(poses[i]), target)
    between = (np.abs(local[:, 0]) <= hand.hand_height_m / 2) & (
        np.abs(local[:, 1]) <= hand.max_aperture_m / 2
    )
    shallowest = float(local[between, 2].min())
    back = poses[i].copy()
    back[:3, 3] -= (hand.fingertip_z_m - 0.004 - shallowest) * back[:3, 2]
    assert not cd.biting(back[None], cloud, hand, bite)[0]
    with pytest.raises(Exception, match="bite"):
        cd.CandidateConfig(min_bite_m=-0.001)


def test_biting_and_images_from_one_volume_search() -> None:
    """The planner searches each hand's descriptor volume once: ``biting`` on those pairs
    gives the counts of its own box search, and the images are the same, also after the
    kept hands are renumbered."""
    cloud = _cylinder_cloud(True)
    hand = hand_model()
    cfg = cd.CandidateConfig(num_samples=120, min_bite_m=0.012)
    poses = cd.generate_candidates(cloud, hand, np.random.default_rng(3), cfg).world_T_tcp
    volume = ds.volume_points(cloud, poses, hand)
    assert volume.inside.any() and volume.num_hands == len(poses)
    alone = cd.biting(poses, cloud, hand, cfg)
    assert 0 < alone.sum() < len(poses)  # the test decides something here
    np.testing.assert_array_equal(cd.biting(poses, cloud, hand, cfg, volume), alone)
    kept = np.flatnonzero(alone)
    np.testing.assert_array_equal(
        ds.grasp_images(cloud, poses[kept], hand, volume=volume.subset(kept)),
        ds.grasp_images(cloud, poses[kept], hand),
    )
    with pytest.raises(Exception, match="hands"):
        ds.grasp_images(cloud, poses[kept], hand, volume=volume)
    with pytest.raises(Exception, match="hands"):
        cd.biting(poses[kept], cloud, hand, cfg, volume)
    with pytest.raises(Exception, match="not inside the descriptor volume"):  # the palm is not
        volume.in_box(hand.palm_box(cfg.palm_depth_m), lambda h, j: (h, h, h))
