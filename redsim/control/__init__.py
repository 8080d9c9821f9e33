"""Robot control and physical grasp execution.

* :mod:`~redsim.control.physics`: :class:`ScenePhysics`, a scene with named readouts
  and the low-level loops (arm PID, gripper, turntable) closed at the physics rate;
* :mod:`~redsim.control.pid`: joint PID with gravity feed-forward on the UR5e motors;
* :mod:`~redsim.control.gripper`: open, force-limited close, width readout;
* :mod:`~redsim.control.ik`: mink differential IK of the tcp;
* :mod:`~redsim.control.trajectory`: minimum-jerk joint references;
* :mod:`~redsim.control.executor`: ``execute(physics, grasp) -> GraspOutcome``;
* :mod:`~redsim.control.camera_motion`: ``move_camera_to(physics, elevation, azimuth)``.
"""

from redsim.control.camera_motion import CameraMotionSettings, CameraMove, move_camera_to
from redsim.control.executor import (
    FAILURE_REASONS,
    ExecutionSettings,
    FailureReason,
    GraspOutcome,
    GraspPlan,
    execute,
    plan,
)
from redsim.control.gripper import Gripper, GripperSettings
from redsim.control.ik import READY_QPOS, IKResult, IKSettings, IKSolver
from redsim.control.physics import ScenePhysics
from redsim.control.pid import UR5E_TORQUE_LIMITS_NM, JointPID, PIDGains

__all__ = [
    "FAILURE_REASONS",
    "READY_QPOS",
    "UR5E_TORQUE_LIMITS_NM",
    "CameraMotionSettings",
    "CameraMove",
    "ExecutionSettings",
    "FailureReason",
    "GraspOutcome",
    "GraspPlan",
    "Gripper",
    "GripperSettings",
    "IKResult",
    "IKSettings",
    "IKSolver",
    "JointPID",
    "PIDGains",
    "ScenePhysics",
    "execute",
    "move_camera_to",
    "plan",
]
