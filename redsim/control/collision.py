"""Checking a grasp plan against the true scene, before anything moves (privileged).

The executor's IK keeps the arm off the table, the turntable and itself, but knows
nothing of the objects. A planner that sees only the camera's cloud cannot check
the arm's whole path (``gpd`` and ``baseline`` check the hand's way in against the
cloud, :mod:`redsim.grasping.corridor`); the privileged ``oracle`` planner may, and
:func:`plan_collision` is how: every robot geom along the whole plan (the joint-space
move to the hover pose, the descent to the pre-grasp, the straight approach, with the
gripper open) against the objects' collision meshes where they will be (turned with
the turntable to the plan's angle), on a scratch copy of the simulation state.

Contacts allowed: the fingers (and pads) may touch the target, and brush another
object by at most ``finger_brush_m``; nothing else of the robot may touch an object.

:func:`plan_cloud_collision` is the check a planner without privileged information
gets: the arm links the hand model does not cover (shoulder to wrist 2) along the same
path, against the view's cloud (the points on the turntable turned with it), kept
``pad_m`` away from every seen point. What the camera did not see is not checked.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from redsim import geometry as geo
from redsim.assets import robot as robot_assets
from redsim.control.executor import GraspPlan, _turn_about_turntable
from redsim.control.physics import ScenePhysics

FloatArray = NDArray[np.float64]
MAX_JOINT_STEP_RAD = 0.05
"""Sampling step of the joint-space move to the hover pose [rad]."""


def _turn_objects(physics: ScenePhysics, data: mujoco.MjData, angle_rad: float) -> None:
    """Set the turntable of ``data`` to ``angle_rad`` and carry the objects along."""
    sm = physics.scene_model
    delta = angle_rad - float(data.qpos[sm.turntable_qpos_adr])
    if abs(delta) < 1e-12:
        return
    centre = physics.turntable_pose()[:3, 3]
    rot = geo.rotation_z(delta)
    q_turn = geo.matrix_to_quat(rot)
    for adr in sm.object_qpos_adr:
        pos = data.qpos[adr : adr + 3]
        data.qpos[adr : adr + 3] = rot @ (pos - centre) + centre
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, q_turn, data.qpos[adr + 3 : adr + 7])
        data.qpos[adr + 3 : adr + 7] = quat
    data.qpos[sm.turntable_qpos_adr] = angle_rad


def _path(physics: ScenePhysics, plan: GraspPlan) -> FloatArray:
    """Every arm configuration the plan passes through, sampled."""
    q0 = physics.arm_qpos()
    n = max(1, math.ceil(float(np.abs(plan.hover_q - q0).max()) / MAX_JOINT_STEP_RAD))
    move = q0 + np.linspace(0.0, 1.0, n + 1)[:, None] * (plan.hover_q - q0)
    return np.concatenate([move, plan.descent, plan.approach])


def plan_collision(
    physics: ScenePhysics,
    plan: GraspPlan,
    target: int | None,
    *,
    finger_brush_m: float = 0.002,
) -> str | None:
    """The first forbidden contact along ``plan`` (``"<robot geom> / <other geom> at
    waypoint k"``), or None when the whole way in is free (see the module docstring)."""
    sm, model = physics.scene_model, physics.model
    data = copy.copy(physics.data)
    if plan.turntable_angle_rad is not None:
        _turn_objects(physics, data, float(plan.turntable_angle_rad))
    fingers = physics.is_left_finger | physics.is_right_finger
    half = min(plan.width_m, physics.gripper.max_width_m) / 2.0
    for joint in physics.finger_qpos_adr:
        data.qpos[joint] = half
    inst = sm.instance_of_geom
    robot = physics.is_robot
    for k, q in enumerate(_path(physics, plan)):
        data.qpos[physics.arm_qpos_adr] = q
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if robot[g1] == robot[g2]:
                continue
            r, o = (g1, g2) if robot[g1] else (g2, g1)
            obj = int(inst[o])
            if obj == 0:
                continue  # the IK already keeps the arm off the world
            if fingers[r] and (obj == target or c.dist > -finger_brush_m):
                continue
            return f"{model.geom(r).name} / {model.geom(o).name} at waypoint {k}"
    return None


ARM_CLOUD_PAD_M = 0.005
"""Clearance kept between the arm links and the seen cloud [m]."""
_SUPPORT_BAND_M = 0.01
"""Points less than this above the turntable top are the support (the IK keeps the arm
off it) [m]."""


def arm_link_geoms(physics: ScenePhysics) -> list[int]:
    """Collision geoms of the links moved by the shoulder .. wrist 2 joints: the arm the
    hand model (the gripper with wrist 3, :mod:`redsim.grasping.hand`) leaves out."""
    model = physics.model
    bodies = {int(model.joint(j).bodyid[0]) for j in robot_assets.ARM_JOINTS[:5]}
    return [
        g
        for g in range(model.ngeom)
        if physics.is_robot[g]
        and int(model.geom_bodyid[g]) in bodies
        and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]


def _inside_geom(
    model: mujoco.MjModel, data: mujoco.MjData, g: int, points: FloatArray, pad_m: float
) -> NDArray[np.bool_]:
    """Which world ``points`` lie inside geom ``g`` grown by ``pad_m`` (capsules,
    cylinders, boxes and spheres; other types by their bounding sphere)."""
    local = (points - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)
    size = model.geom_size[g]
    kind = model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        dz = local[:, 2] - np.clip(local[:, 2], -size[1], size[1])  # past the segment
        return np.asarray(np.hypot(np.hypot(local[:, 0], local[:, 1]), dz) <= size[0] + pad_m)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        r = np.hypot(local[:, 0], local[:, 1])
        return np.asarray((r <= size[0] + pad_m) & (np.abs(local[:, 2]) <= size[1] + pad_m))
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return np.asarray(np.all(np.abs(local) <= size[:3] + pad_m, axis=1))
    radius = size[0] if kind == mujoco.mjtGeom.mjGEOM_SPHERE else model.geom_rbound[g]
    return np.asarray(np.linalg.norm(local, axis=1) <= radius + pad_m)


def plan_cloud_collision(
    physics: ScenePhysics,
    plan: GraspPlan,
    points_world: NDArray[np.floating],
    *,
    pad_m: float = ARM_CLOUD_PAD_M,
) -> str | None:
    """The first arm link along ``plan`` that comes within ``pad_m`` of a seen point
    (``"<geom> / cloud (n points) at waypoint k"``), or None (see the module docstring).

    ``points_world``: the view's cloud in the world frame at the current turntable angle;
    points above the turntable top are carried to the plan's turntable angle."""
    pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    top = physics.turntable_pose()
    pts = pts[pts[:, 2] > top[2, 3] + _SUPPORT_BAND_M]
    if len(pts) == 0:
        return None
    if plan.turntable_angle_rad is not None:
        delta = (
            physics.turntable_target(float(plan.turntable_angle_rad)) - physics.turntable_angle()
        )  # the turn the grasp pose got in plan(), applied to the seen points
        pts = geo.transform_points(_turn_about_turntable(physics, np.eye(4), delta), pts)
    model = physics.model
    geoms = arm_link_geoms(physics)
    data = mujoco.MjData(model)
    data.qpos[:] = physics.data.qpos
    tree = cKDTree(pts)
    for k, q in enumerate(_path(physics, plan)):
        data.qpos[physics.arm_qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        for g in geoms:
            near = tree.query_ball_point(data.geom_xpos[g], float(model.geom_rbound[g]) + pad_m)
            if not near:
                continue
            hit = _inside_geom(model, data, g, pts[near], pad_m)
            if hit.any():
                return f"{model.geom(g).name} / cloud ({int(hit.sum())} points) at waypoint {k}"
    return None
