"""The robot model files: compile, step, kinematics, camera, gripper, reachability."""

from __future__ import annotations

import math

import mink
import mujoco
import numpy as np
import pytest

from redsim import geometry as geo
from redsim import paths
from redsim.assets import robot
from redsim.scene import build_model
from tests.conftest import assert_no_warnings

# UR5e DH parameters (Universal Robots): (d, a, alpha) per joint.
UR5E_DH = [
    (0.1625, 0.0, math.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.3922, 0.0),
    (0.1333, 0.0, math.pi / 2),
    (0.0997, 0.0, -math.pi / 2),
    (0.0996, 0.0, 0.0),
]
UR5E_LINK_MASSES = [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]


def dh_forward(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for (d, a, alpha), theta in zip(UR5E_DH, q, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        t = t @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0, sa, ca, d],
                [0, 0, 0, 1],
            ]
        )
    return t


MODEL_FILES = ("ur5e/ur5e.xml", "gripper_2f85/gripper.xml", "world/world.xml", "world/scene.xml")


@pytest.mark.parametrize("filename", MODEL_FILES)
def test_xml_compiles_and_steps(filename: str) -> None:
    """Each model file compiles alone and steps 1 s with no MuJoCo warning."""
    model = mujoco.MjModel.from_xml_path(str(paths.assets_dir() / filename))
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    for _ in range(round(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    assert_no_warnings(data)


def test_viewer_scene_is_the_composed_world_with_the_robot() -> None:
    """assets/world/scene.xml, the one file a viewer opens, is up to date with the three source
    files and compiles to the model redsim composes: the same bodies, geoms, joints, actuators,
    cameras and masses, the same forward kinematics at `home`, and the same motion under gravity."""
    path = paths.world_dir() / "scene.xml"
    assert path.read_text() == robot.scene_xml_text(), "run `redsim assets build`"
    viewer = mujoco.MjModel.from_xml_path(str(path))
    ours = build_model(None, with_robot=True).model
    for obj, count in (
        (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
        (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
        (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
        (mujoco.mjtObj.mjOBJ_CAMERA, "ncam"),
        (mujoco.mjtObj.mjOBJ_SITE, "nsite"),
    ):
        names = [mujoco.mj_id2name(ours, obj, i) for i in range(getattr(ours, count))]
        assert names == [mujoco.mj_id2name(viewer, obj, i) for i in range(getattr(viewer, count))]
    np.testing.assert_allclose(viewer.body_mass, ours.body_mass)
    a, b = mujoco.MjData(viewer), mujoco.MjData(ours)
    for m, d in ((viewer, a), (ours, b)):
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        mujoco.mj_forward(m, d)
    np.testing.assert_allclose(a.site_xpos, b.site_xpos, atol=1e-12)
    for _ in range(200):
        mujoco.mj_step(viewer, a)
        mujoco.mj_step(ours, b)
    np.testing.assert_allclose(a.qpos, b.qpos, atol=1e-9)


def test_composed_world_steps_and_exposes_design_names() -> None:
    """The world with robot compiles, steps 1 s warning-free, and has the documented element names (docs/architecture.md)."""
    sm = build_model(None, with_robot=True)
    m = sm.model
    for joint in (*robot.ARM_JOINTS, "turntable"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint) >= 0, joint
    for site in ("attachment_site", "tcp", "turntable_top"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0, site
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "wrist_camera") >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0
    data = sm.make_data()
    # hold the arm with a PD + gravity feedforward so it does not fall onto the table
    arm_q = np.array([m.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
    arm_v = np.array([m.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
    act = np.array([m.actuator(a).id for a in robot.ARM_ACTUATORS])
    q_home = data.qpos[arm_q].copy()
    for _ in range(500):
        tau = data.qfrc_bias[arm_v] + 400 * (q_home - data.qpos[arm_q]) - 40 * data.qvel[arm_v]
        data.ctrl[act] = tau
        mujoco.mj_step(m, data)
    assert_no_warnings(data)
    assert np.abs(data.qpos[arm_q] - q_home).max() < 0.02
    # the arm at home touches nothing
    assert not any(
        c.dist < 0
        for c in data.contact[: data.ncon]
        if c.geom1 in sm.robot_geoms or c.geom2 in sm.robot_geoms
    )


def test_forward_kinematics_match_dh(rng: np.random.Generator) -> None:
    """attachment_site's pose equals the UR5e DH forward kinematics within 1 mm for random joints."""
    model = robot.compile_spec(robot.arm_spec())
    data = mujoco.MjData(model)
    site = model.site("attachment_site").id
    for _ in range(100):
        q = rng.uniform(-math.pi, math.pi, size=6)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        ref = dh_forward(q)
        assert np.linalg.norm(data.site_xpos[site] - ref[:3, 3]) < 1e-3
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), ref[:3, :3], atol=1e-6)


def test_link_masses_limits_and_torques() -> None:
    """Link masses, joint limits and torque limits are the published UR5e values."""
    model = robot.compile_spec(robot.arm_spec())
    masses = [
        model.body(b).mass[0]
        for b in (
            "shoulder_link",
            "upper_arm_link",
            "forearm_link",
            "wrist_1_link",
            "wrist_2_link",
            "wrist_3_link",
        )
    ]
    np.testing.assert_allclose(masses, UR5E_LINK_MASSES)
    for j in robot.ARM_JOINTS:
        lim = model.joint(j).range
        expected = math.pi if j == "elbow_joint" else 2 * math.pi
        assert lim[1] == pytest.approx(expected, abs=1e-4) and lim[0] == pytest.approx(
            -expected, abs=1e-4
        )
    torque = [model.actuator(a).ctrlrange[1] for a in robot.ARM_ACTUATORS]
    assert torque == [150, 150, 150, 28, 28, 28]


@pytest.mark.parametrize("camera", ["wrist_camera", "view_camera"])
def test_cameras_have_d435_intrinsics(camera: str) -> None:
    """Both cameras are configured with RED's D435 intrinsics at 640 x 480."""
    m = build_model(None, with_robot=True).model
    cid = m.camera(camera).id
    assert list(m.cam_resolution[cid]) == [640, 480]
    pitch = m.cam_sensorsize[cid] / m.cam_resolution[cid]
    fx, fy = m.cam_intrinsic[cid][:2] / pitch
    assert fx == pytest.approx(geo.D435.fx, rel=1e-5) and fy == pytest.approx(geo.D435.fy, rel=1e-5)
    px, py = m.cam_intrinsic[cid][2:] / pitch
    assert px == pytest.approx((640 - 1) / 2 - geo.D435.cx, abs=1e-3)
    assert py == pytest.approx((480 - 1) / 2 - geo.D435.cy, abs=1e-3)
    assert m.vis.map.znear * m.stat.extent == pytest.approx(0.02)


def test_gripper_geometry_from_xml() -> None:
    """The hand geometry read from gripper.xml is the 2F-85/GPD one: 85 mm aperture, 1 cm fingers."""
    g = robot.gripper_geometry()
    assert g.max_aperture_m == pytest.approx(0.085)
    assert g.finger_width_m == pytest.approx(0.01)
    assert g.hand_depth_m == pytest.approx(0.06)
    assert g.outer_diameter_m == pytest.approx(0.105)
    assert 0 < g.tcp_to_fingertip_m < g.hand_depth_m


def test_gripper_actuator_opens_and_closes() -> None:
    """The gripper actuator's command is the opening width: it opens to 85 mm and closes to 0."""
    model = robot.compile_spec(robot.gripper_spec())
    data = mujoco.MjData(model)
    width = lambda: data.qpos[0] + data.qpos[1]  # noqa: E731
    for target in (0.085, 0.04, 0.0):
        data.ctrl[0] = target
        for _ in range(500):
            mujoco.mj_step(model, data)
        assert width() == pytest.approx(target, abs=1e-3)
        assert data.qpos[0] == pytest.approx(data.qpos[1], abs=5e-4)  # fingers mirror
    assert_no_warnings(data)


class _IK:
    """A small mink solver for the reachability checks (redsim.control has the full one)."""

    def __init__(self) -> None:
        self.sm = build_model(None, with_robot=True)
        self.model = self.sm.model
        self.data = self.sm.make_data()
        self.cfg = mink.Configuration(self.model)
        self.task = mink.FrameTask("tcp", "site", position_cost=1.0, orientation_cost=1.0)
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.posture.set_target(self.data.qpos.copy())
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.arm = np.array([self.model.joint(j).dofadr[0] for j in robot.ARM_JOINTS])

    def solve(
        self, world_T_tcp: np.ndarray, q0: np.ndarray
    ) -> tuple[np.ndarray, float, float, bool]:
        self.cfg.update(q0)
        self.task.set_target(mink.SE3.from_matrix(world_T_tcp))
        mask = np.zeros(self.model.nv, dtype=bool)
        mask[self.arm] = True
        for _ in range(400):
            v = mink.solve_ik(
                self.cfg, [self.task, self.posture], 0.05, "daqp", damping=1e-3, limits=self.limits
            )
            v[~mask] = 0.0
            self.cfg.integrate_inplace(v, 0.05)
            err = self.task.compute_error(self.cfg)
            if np.linalg.norm(err[:3]) < 1e-4 and np.linalg.norm(err[3:]) < 1e-3:
                break
        err = self.task.compute_error(self.cfg)
        self.data.qpos[:] = self.cfg.q
        mujoco.mj_forward(self.model, self.data)
        collides = any(c.dist < 0 for c in self.data.contact[: self.data.ncon])
        return (
            self.cfg.q.copy(),
            float(np.linalg.norm(err[:3])),
            math.degrees(np.linalg.norm(err[3:])),
            collides,
        )


@pytest.fixture(scope="module")
def ik() -> _IK:
    return _IK()


def test_viewing_arc_is_reachable(ik: _IK) -> None:
    """Every elevation 30..70 of the robot-side viewing arc is reachable by the wrist camera, collision-free."""
    d = ik.data
    cam, tcp = d.cam("wrist_camera"), d.site("tcp")
    world_T_tcp = geo.make_transform(tcp.xmat.reshape(3, 3), tcp.xpos)
    world_T_cam = geo.make_transform(geo.optical_from_mujoco(cam.xmat.reshape(3, 3)), cam.xpos)
    cam_T_tcp = geo.invert_transform(world_T_cam) @ world_T_tcp
    center = ik.sm.turntable_pose(d)
    q = d.qpos.copy()
    for elevation in (70, 65, 60, 55, 50, 45, 40, 35, 30):  # move along the arc like the rig
        target = geo.hemisphere_pose(geo.Viewpoint(elevation, 180.0), 0.5, center) @ cam_T_tcp
        q, pos_err, rot_err, collides = ik.solve(target, q)
        assert pos_err < 1e-3 and rot_err < 1.0, (elevation, pos_err, rot_err)
        assert not collides, elevation


def test_top_down_grasps_reach_the_platter(ik: _IK) -> None:
    """Top-down tcp poses 3 cm above the platter are reachable across it (centre and 14 cm ring)."""
    center = ik.sm.turntable_pose(ik.data)[:3, 3]
    down = np.diag([1.0, -1.0, -1.0])
    # seed: UR's tool-down "ready" pose (differential IK from the camera pose `home` would have
    # to unwind the whole wrist; the executor of redsim.control moves through such a pose)
    seed = ik.data.qpos.copy()
    seed[ik.arm] = [0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0]
    for r, phi in [(0.0, 0.0)] + [(0.14, a) for a in np.radians([0, 90, 180, 270])]:
        p = center + np.array([r * math.cos(phi), r * math.sin(phi), 0.03])
        _, pos_err, rot_err, collides = ik.solve(geo.make_transform(down, p), seed)
        assert pos_err < 1e-3 and rot_err < 1.0 and not collides, (r, phi)
