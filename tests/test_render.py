"""Headless rendering against independent computations (pinhole model, planes, pixel counts)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from redsim import geometry as geo
from redsim import render
from redsim.assets import robot
from redsim.errors import InvalidValueError, RedsimError
from redsim.scene import build_model


def _world_with(bodies: list[tuple[str, dict]]) -> mujoco.MjModel:
    spec = robot.world_spec()
    for name, geom in bodies:
        body = spec.worldbody.add_body(
            name=name, pos=geom.pop("pos"), quat=geom.pop("quat", [1, 0, 0, 0])
        )
        body.add_geom(name=name, **geom)
    return robot.compile_spec(spec)


@pytest.mark.parametrize("size", [(480, 640), (120, 160)])
def test_projection_matches_pinhole_d435(size: tuple[int, int]) -> None:
    """A small sphere renders where the D435 pinhole model projects its centre, within 0.5 px."""
    model = _world_with(
        [
            (
                "ball",
                {
                    "type": mujoco.mjtGeom.mjGEOM_SPHERE,
                    "size": [0.006, 0, 0],
                    "pos": [0.06, -0.04, 0.80],
                },
            )
        ]
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    inst = np.zeros(model.ngeom, dtype=np.int64)
    inst[model.geom("ball").id] = 1
    world_T_cam = geo.look_at([0.35, 0.20, 1.10], [0.0, 0.0, 0.75])
    with render.Renderer(model, *size, instance_of_geom=inst) as r:
        for offset in ([0, 0, 0], [0.05, 0.03, 0.0], [-0.07, 0.04, 0.02]):
            model.body_pos[model.body("ball").id] = np.array([0.06, -0.04, 0.80]) + offset
            mujoco.mj_forward(model, data)
            view = r.render_view(data, world_T_cam, rgb=False, depth=False, amodal=False)
            rows, cols = np.nonzero(view.modal == 1)
            assert len(rows) > 0
            centre = geo.transform_points(
                geo.invert_transform(world_T_cam), data.geom("ball").xpos[None]
            )
            u, v = r.intrinsics.project(centre)[0]
            # the centroid of a sphere's image is the projection of its centre up to O((r/z)^2)
            assert abs(cols.mean() - u) < 0.5 and abs(rows.mean() - v) < 0.5, (
                cols.mean() - u,
                rows.mean() - v,
            )


def test_depth_equals_distance_to_plane() -> None:
    """Rendered z-depth equals the analytic ray-plane z-depth of a tilted plane, within 0.5 mm."""
    normal = np.array([0.2, -0.1, 1.0])
    normal /= np.linalg.norm(normal)
    quat = geo.matrix_to_quat(geo.look_at([0, 0, 0], -normal)[:3, :3] @ np.diag([1.0, -1.0, -1.0]))
    point = np.array([0.0, 0.0, 1.3])
    model = _world_with(
        [
            (
                "wall",
                {
                    "type": mujoco.mjtGeom.mjGEOM_BOX,
                    "size": [2, 2, 0.001],
                    "pos": point,
                    "quat": quat,
                },
            )
        ]
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    wall_normal = data.geom("wall").xmat.reshape(3, 3)[:, 2]
    surface = point + 0.001 * wall_normal * np.sign(
        wall_normal @ (np.array([0.1, 0.05, 1.75]) - point)
    )
    world_T_cam = geo.look_at([0.1, 0.05, 1.75], [0.0, 0.0, 1.3])
    with render.Renderer(model, 120, 160) as r:
        depth = (
            r.render_depth(data)
            if False
            else r.render_view(data, world_T_cam, rgb=False, modal=False, amodal=False).depth_m
        )
        k = r.intrinsics
    cam_T_world = geo.invert_transform(world_T_cam)
    n_cam = cam_T_world[:3, :3] @ wall_normal
    c_cam = n_cam @ geo.transform_points(cam_T_world, surface[None])[0]
    vv, uu = np.mgrid[0 : k.height, 0 : k.width]
    rays = np.stack([(uu - k.cx) / k.fx, (vv - k.cy) / k.fy, np.ones_like(uu, dtype=float)], -1)
    expected = c_cam / (rays @ n_cam)
    assert depth is not None and np.all(depth > 0)
    assert np.abs(depth - expected).max() < 5e-4


def test_background_depth_is_zero() -> None:
    """Pixels that hit nothing (sky) have depth 0, the 'no return' value."""
    model = robot.compile_spec(robot.world_spec())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with render.Renderer(model, 120, 160) as r:
        up = geo.look_at([0, 0, 1.5], [0.01, 0, 3.0], up=(1, 0, 0))
        view = r.render_view(data, up, rgb=False, modal=False, amodal=False)
    assert view.depth_m is not None and np.all(view.depth_m == 0)


def _occlusion_scene() -> tuple[mujoco.MjModel, np.ndarray, np.ndarray]:
    model = _world_with(
        [
            (
                "front",
                {
                    "type": mujoco.mjtGeom.mjGEOM_BOX,
                    "size": [0.03, 0.03, 0.05],
                    "pos": [-0.06, 0.0, 0.80],
                },
            ),
            (
                "back",
                {
                    "type": mujoco.mjtGeom.mjGEOM_CYLINDER,
                    "size": [0.04, 0.06, 0],
                    "pos": [0.05, 0.02, 0.81],
                },
            ),
            (
                "side",
                {
                    "type": mujoco.mjtGeom.mjGEOM_SPHERE,
                    "size": [0.03, 0, 0],
                    "pos": [0.0, -0.12, 0.78],
                },
            ),
        ]
    )
    inst = np.zeros(model.ngeom, dtype=np.int64)
    for i, name in enumerate(("front", "back", "side"), start=1):
        inst[model.geom(name).id] = i
    return (
        model,
        inst,
        geo.hemisphere_pose(
            geo.Viewpoint(30, 180), 0.5, geo.make_transform(np.eye(3), [0, 0, 0.75])
        ),
    )


def test_amodal_is_the_object_rendered_alone() -> None:
    """Each amodal mask equals that object's modal mask in a model holding only it, and contains its modal mask."""
    model, inst, pose = _occlusion_scene()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with render.Renderer(model, 120, 160, instance_of_geom=inst) as r:
        view = r.render_view(data, pose, rgb=False, depth=False)
    assert view.amodal is not None and view.modal is not None
    psi = view.visibility
    assert np.all((psi >= 0) & (psi <= 1))
    assert psi[1] < 0.9, "the cylinder is partly behind the box from this viewpoint"
    for row, name in enumerate(("front", "back", "side")):
        alone = _world_with([(name, {k: v for k, v in _spec_of(model, name).items()})])
        d2 = mujoco.MjData(alone)
        mujoco.mj_forward(alone, d2)
        inst2 = np.zeros(alone.ngeom, dtype=np.int64)
        inst2[alone.geom(name).id] = 1
        with render.Renderer(alone, 120, 160, instance_of_geom=inst2) as r2:
            # hide the world so that the object is truly alone
            hidden = np.array([g for g in range(alone.ngeom) if g != alone.geom(name).id])
            r2._hidden[hidden] = True
            ref = r2.render_view(d2, pose, rgb=False, depth=False, amodal=False).modal == 1
        assert np.array_equal(view.amodal[row], ref), name
        assert not np.any((view.modal == row + 1) & ~view.amodal[row]), name


def _spec_of(model: mujoco.MjModel, name: str) -> dict:
    g = model.geom(name)
    return {"type": int(g.type[0]), "size": g.size.tolist(), "pos": model.body(name).pos.tolist()}


def test_visibility_equals_pixel_count() -> None:
    """psi equals the brute-force count of visible over amodal pixels for every object."""
    model, inst, pose = _occlusion_scene()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with render.Renderer(model, 120, 160, instance_of_geom=inst) as r:
        view = r.render_view(data, pose, rgb=False, depth=False)
    for row, iid in enumerate(view.instance_ids):
        visible = sum(1 for y in range(120) for x in range(160) if view.modal[y, x] == iid)
        full = sum(1 for y in range(120) for x in range(160) if view.amodal[row, y, x])
        assert view.visibility[row] == pytest.approx(visible / full)


def test_robot_is_hidden_in_dataset_views() -> None:
    """Hiding the robot's geoms removes them from the image: the view equals the robot-less world's."""
    with_robot = build_model(None, with_robot=True)
    without = build_model(None, with_robot=False)
    d1, d2 = with_robot.make_data(), without.make_data()
    tcp = d1.site("tcp").xpos
    pose = geo.look_at(
        tcp + np.array([0.0, -0.6, 0.3]), tcp
    )  # the gripper is in the middle of this view
    with render.SceneRenderer(with_robot, 120, 160, hide_robot=True) as r1:
        hidden = r1.render_view(d1, pose, modal=False, amodal=False)
    with render.SceneRenderer(with_robot, 120, 160, hide_robot=False) as r1:
        shown = r1.render_view(d1, pose, modal=False, amodal=False)
    with render.SceneRenderer(without, 120, 160) as r2:
        ref = r2.render_view(d2, pose, modal=False, amodal=False)
    assert np.array_equal(hidden.depth_m, ref.depth_m)
    assert not np.array_equal(shown.depth_m, ref.depth_m)


def test_bad_renderer_arguments_raise() -> None:
    """Wrong camera names and image sizes raise a RedsimError that lists what is allowed."""
    model = robot.compile_spec(robot.world_spec())
    with pytest.raises(RedsimError, match="valid: view_camera"):
        render.Renderer(model, 120, 160, camera="nope")
    with pytest.raises(InvalidValueError, match="3:4"):
        render.Renderer(model, 100, 100)


def test_cropped_amodal_equals_full_frame_amodal() -> None:
    """The cropped-viewport amodal passes give exactly the pixels of full-frame passes."""
    model, inst, _ = _occlusion_scene()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for size in ((120, 160), (480, 640)):
        with render.Renderer(model, *size, instance_of_geom=inst) as r:
            for vp in (geo.Viewpoint(30, 180), geo.Viewpoint(70, 30), geo.Viewpoint(45, 300)):
                r.set_view_pose(
                    data, geo.hemisphere_pose(vp, 0.5, geo.make_transform(np.eye(3), [0, 0, 0.75]))
                )
                fast, ref = r.render_amodal(data), r.render_amodal_full_frame(data)
                assert np.array_equal(fast, ref), (size, vp, int((fast != ref).sum()))


def test_renderers_on_the_shared_context_draw_what_their_own_context_draws() -> None:
    """Renderers share one GL context per process; interleaved with a renderer of another
    model, each gives exactly the images of a renderer with a context of its own."""
    from redsim.scene import sample_scene

    scenes = [
        build_model(sample_scene(s, num_objects=n), with_robot=False) for s, n in ((3, 4), (5, 6))
    ]
    datas = [sm.make_data() for sm in scenes]
    vp = geo.Viewpoint(40.0, 70.0)
    own = []
    for sm, d in zip(scenes, datas, strict=True):
        with render.SceneRenderer(sm, 120, 160, own_context=True) as r:
            own.append(r.render_viewpoint(d, vp, rgb=True))
    a = render.SceneRenderer(scenes[0], 120, 160)
    b = render.SceneRenderer(scenes[1], 120, 160)
    assert a._gl is b._gl is render.shared_context()
    for _ in range(2):
        for r, d, ref in zip((a, b), datas, own, strict=True):
            v = r.render_viewpoint(d, vp, rgb=True)
            for field in ("rgb", "depth_m", "modal"):
                assert np.array_equal(getattr(v, field), getattr(ref, field)), field
            assert np.array_equal(v.need("visibility"), ref.need("visibility"))
    a.close()
    v = b.render_viewpoint(datas[1], vp, rgb=True)  # closing one leaves the context to the other
    assert np.array_equal(v.rgb, own[1].rgb)
    b.close()
