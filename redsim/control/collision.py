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
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.control.executor import GraspPlan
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
