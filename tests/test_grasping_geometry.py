"""GPD building blocks: hand model, cloud cleaning, voxels, normals, eigenvectors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from redsim import geometry as geo
from redsim.assets import robot
from redsim.errors import InvalidValueError
from redsim.grasping import cloud as cl
from redsim.grasping.hand import hand_model


def test_hand_model_matches_gripper_xml() -> None:
    """The GPD hand is read from gripper.xml: fingers, opening and body boxes agree with the MJCF."""
    hand = hand_model()
    g = robot.gripper_geometry()
    assert hand.finger_width_m == g.finger_width_m
    assert hand.hand_depth_m == g.hand_depth_m
    assert hand.max_aperture_m == g.max_aperture_m
    assert hand.fingertip_z_m == g.tcp_to_fingertip_m
    # the fully opened fingers of the compiled model sit exactly on the finger boxes
    model = robot.compile_spec(robot.gripper_spec())
    data = mujoco.MjData(model)
    data.qpos[model.joint("left_finger_joint").qposadr[0]] = hand.max_aperture_m / 2
    data.qpos[model.joint("right_finger_joint").qposadr[0]] = hand.max_aperture_m / 2
    mujoco.mj_forward(model, data)
    tcp = data.site("tcp")
    left, right = hand.finger_boxes()
    for name, box in (("left_finger_collision", left), ("right_finger_collision", right)):
        gid = model.geom(name).id
        centre = tcp.xmat.reshape(3, 3).T @ (data.geom_xpos[gid] - tcp.xpos)
        half = model.geom_size[gid]
        lo, hi = centre - half, centre + half
        pad = model.geom(name.replace("finger_collision", "pad")).id
        pad_c = tcp.xmat.reshape(3, 3).T @ (data.geom_xpos[pad] - tcp.xpos)
        # the box spans finger + pad along y and the finger along x, z
        assert np.allclose([lo[0], hi[0]], [box.lo[0], box.hi[0]], atol=1e-9)
        assert np.allclose([lo[2], hi[2]], [box.lo[2], box.hi[2]], atol=1e-9)
        inner = pad_c[1] - np.sign(pad_c[1]) * model.geom_size[pad][1]
        assert abs(abs(inner) - hand.max_aperture_m / 2) < 1e-9
    base = model.body("gripper_base").id
    colliding = (model.geom_bodyid == base) & (model.geom_contype != 0)
    # the gripper body's boxes (housing, camera) and the arm's last wrist link with the flange
    assert len(hand.body_boxes) == int(colliding.sum()) + 1
    assert any(np.isclose(b.hi[2], hand.finger_root_z_m) for b in hand.body_boxes)
    camera = min(hand.body_boxes, key=lambda b: b.lo[0])
    assert (
        camera.hi[0] < -0.04
    )  # the wrist camera sits on the -x side only: the hand is not symmetric
    flange = -(robot.gripper_geometry().flange_to_tcp_m)
    wrist = min(hand.body_boxes, key=lambda b: b.lo[2])
    assert np.isclose(wrist.hi[2], flange) and wrist.lo[2] < flange - 0.04
    arm = robot.compile_spec(robot.arm_spec())
    assert np.isclose(wrist.hi[0], arm.geom("wrist_3_collision").size[0])


def test_voxelize_matches_brute_force(rng: np.random.Generator) -> None:
    """Voxel centroids and ROI majorities equal a per-voxel Python computation."""
    pts = rng.uniform(0.0, 0.05, size=(3000, 3))
    roi = rng.random(3000) < 0.4
    grid = cl.voxelize(pts, roi, 0.01)
    cells = np.floor((pts - pts.min(0)) / 0.01).astype(int)
    expected: dict[tuple[int, ...], list[int]] = {}
    for i, c in enumerate(map(tuple, cells)):
        expected.setdefault(c, []).append(i)
    assert len(grid.centroids) == len(expected)
    for cell, centroid, in_roi in zip(
        map(tuple, grid.cells), grid.centroids, grid.roi, strict=True
    ):
        members = expected[cell]
        assert np.allclose(centroid, pts[members].mean(0))
        assert in_roi == (2 * roi[members].sum() >= len(members))


def test_smallest_eigenvectors_match_numpy(rng: np.random.Generator) -> None:
    """The closed-form eigenvector of the smallest eigenvalue equals numpy.linalg.eigh's (up to sign)."""
    a = rng.normal(size=(500, 3, 3))
    sym = a @ a.transpose(0, 2, 1)
    sym[:5] = np.diag([1.0, 1.0, 1.0])  # isotropic: any unit vector is right
    moments = sym[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    ours = cl.smallest_eigenvectors(moments)
    ref = np.linalg.eigh(sym)[1][:, :, 0]
    assert np.allclose(np.linalg.norm(ours, axis=1), 1.0)
    assert np.abs(np.abs(np.einsum("ni,ni->n", ours[5:], ref[5:])) - 1).max() < 1e-6


def _plane_view(tilt_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame points of a tilted plane 0.5 m in front of the camera, its normal and pose."""
    uu, vv = np.meshgrid(np.linspace(-0.1, 0.1, 120), np.linspace(-0.1, 0.1, 120))
    t = np.radians(tilt_deg)
    pts = np.stack([uu.ravel(), vv.ravel(), 0.5 + np.tan(t) * uu.ravel()], 1)
    normal = np.array([np.sin(t), 0.0, -np.cos(t)])  # towards the camera at the origin
    return pts, normal, np.eye(4)


def test_normals_of_a_plane_point_to_the_camera() -> None:
    """Normals of a tilted plane equal its normal and face the camera."""
    pts, normal, pose = _plane_view(25.0)
    cloud = cl.preprocess(pts, pose, np.ones(len(pts), dtype=bool))
    interior = np.all(np.abs(cloud.points[:, :2]) < 0.09, axis=1)
    dots = cloud.normals[interior] @ normal
    assert dots.min() > 0.999


def test_nan_and_inf_rows_are_dropped_not_propagated() -> None:
    """Rows with NaN or inf leave the preprocessed cloud exactly as if they were absent."""
    pts, _, pose = _plane_view(10.0)
    roi = pts[:, 0] > 0
    clean = cl.preprocess(pts, pose, roi)
    dirty_pts = np.concatenate([pts, [[np.nan, 0, 0.5], [0, np.inf, 0.5], [0, 0, -np.inf]]])
    dirty_roi = np.concatenate([roi, [True, True, False]])
    dirty = cl.preprocess(dirty_pts, pose, dirty_roi)
    for a, b in (
        (clean.points, dirty.points),
        (clean.normals, dirty.normals),
        (clean.collision_points, dirty.collision_points),
    ):
        assert np.all(np.isfinite(b))
        assert np.array_equal(a, b)
    assert np.array_equal(clean.roi, dirty.roi)


def test_preprocess_rejects_bad_input() -> None:
    """Bad shapes raise one InvalidValueError that says what is expected."""
    pts = np.zeros((10, 3))
    with pytest.raises(InvalidValueError, match=r"\(N, 3\)"):
        cl.preprocess(np.zeros((10, 2)), np.eye(4), None)
    with pytest.raises(InvalidValueError, match="boolean"):
        cl.preprocess(pts, np.eye(4), np.ones(10, dtype=int))  # type: ignore[arg-type]
    with pytest.raises(InvalidValueError, match="one entry per point"):
        cl.preprocess(pts, np.eye(4), np.ones(9, dtype=bool))
    with pytest.raises(InvalidValueError, match="4x4"):
        cl.preprocess(pts, np.full((4, 4), np.nan), None)


def test_crop_keeps_only_the_rois_reach() -> None:
    """The workspace crop keeps the voxels within the margin of the ROI box and nothing beyond."""
    pts, _, pose = _plane_view(0.0)
    roi = np.all(np.abs(pts[:, :2]) < 0.01, axis=1)
    cfg = cl.CloudConfig(workspace_margin_m=0.03)
    cloud = cl.preprocess(pts, pose, roi, cfg)
    lo, hi = pts[roi].min(0) - 0.03, pts[roi].max(0) + 0.03
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    expected = cl.voxelize(pts[inside], roi[inside], cfg.voxel_size_m)
    local = geo.transform_points(geo.invert_transform(pose), cloud.points)
    assert np.all((local >= lo - 1e-12) & (local <= hi + 1e-12))
    assert np.allclose(np.sort(local, axis=0), np.sort(expected.centroids, axis=0))
