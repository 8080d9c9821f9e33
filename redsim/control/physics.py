"""A scene's MuJoCo model and data with named readouts and the low-level controllers.

:class:`ScenePhysics` looks every MuJoCo id up by name once, at construction
(CONVENTIONS item 4), and exposes what the executor and the tests read:
``arm_qpos()``, ``tcp_pose()``, ``wrist_camera_pose()``, ``gripper_width()``,
``turntable_angle()``, ``object_height(i)``, ``finger_contacts()``, ...

It also owns the three low-level loops, all closed at the physics rate by
:meth:`ScenePhysics.step`:

* the arm: :class:`~redsim.control.pid.JointPID` towards ``arm_q_ref`` /
  ``arm_qd_ref`` on the six torque motors;
* the gripper: :class:`~redsim.control.gripper.Gripper` (opening width or a
  force-limited squeeze);
* the turntable: its position servo (``turntable`` actuator) at ``turntable_ref``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from redsim import geometry as geo
from redsim.assets import robot
from redsim.control.gripper import Gripper, GripperSettings
from redsim.control.pid import JointPID, PIDGains
from redsim.control.trajectory import JointTrajectory
from redsim.errors import InvalidValueError
from redsim.scene import Scene, SceneModel, build_model

FloatArray = NDArray[np.float64]
Monitor = Callable[[], "str | None"]
"""Called every few steps while tracking; a returned string aborts the move with that reason."""


def _contiguous(adr: NDArray[np.int64]) -> slice | NDArray[np.int64]:
    """A slice when the addresses are consecutive (cheaper indexing), else the array."""
    if len(adr) and np.all(np.diff(adr) == 1):
        return slice(int(adr[0]), int(adr[-1]) + 1)
    return adr


@dataclasses.dataclass(frozen=True)
class RobotContact:
    """One contact between a robot geom and something else."""

    robot: str
    """The robot geom's name."""
    other: str
    """The other geom's name."""
    instance: int
    """The other geom's object instance id; 0 for the world (floor, table, turntable)."""
    force_n: float
    """Normal force [N]."""


class ScenePhysics:
    """A compiled scene with its data, named readouts and the robot's controllers.

    Args:
      scene_model: a scene built with the robot (``build_model(scene, with_robot=True)``).
      data: its data; a fresh one at the scene's settled poses and ``home`` when None.
      gains: arm PID gains.
      gripper: gripper settings.
    """

    def __init__(
        self,
        scene_model: SceneModel,
        data: mujoco.MjData | None = None,
        *,
        gains: PIDGains | None = None,
        gripper: GripperSettings | None = None,
    ) -> None:
        if not scene_model.with_robot:
            raise InvalidValueError("ScenePhysics needs a scene model built with the robot")
        self.scene_model = scene_model
        self.model: mujoco.MjModel = scene_model.model
        self.data: mujoco.MjData = data if data is not None else scene_model.make_data()
        m = self.model
        self.timestep_s = float(m.opt.timestep)
        # ---- arm
        self.arm_joint_ids = np.array([m.joint(j).id for j in robot.ARM_JOINTS])
        qadr = np.array([m.jnt_qposadr[j] for j in self.arm_joint_ids], dtype=np.int64)
        vadr = np.array([m.jnt_dofadr[j] for j in self.arm_joint_ids], dtype=np.int64)
        act = np.array([m.actuator(a).id for a in robot.ARM_ACTUATORS], dtype=np.int64)
        self.arm_qpos_adr, self.arm_dof_adr, self.arm_actuators = qadr, vadr, act
        self._q, self._v, self._u = _contiguous(qadr), _contiguous(vadr), _contiguous(act)
        self.arm_torque_limits_nm = m.actuator_ctrlrange[act, 1].copy()
        self.arm_joint_range = m.jnt_range[self.arm_joint_ids].copy()
        self.pid = JointPID(
            gains or PIDGains(),
            self.arm_torque_limits_nm,
            self.timestep_s,
            viscous_nm_s=m.dof_damping[vadr],
        )
        # ---- gripper, tcp, camera
        self.gripper = Gripper(m, gripper or GripperSettings())
        self.tcp_site = m.site(robot.TCP_SITE).id
        self.wrist_camera = m.camera(robot.WRIST_CAMERA).id
        self.left_finger_body = m.body("left_finger").id
        self.right_finger_body = m.body("right_finger").id
        self.left_finger_geoms = np.flatnonzero(m.geom_bodyid == self.left_finger_body)
        self.right_finger_geoms = np.flatnonzero(m.geom_bodyid == self.right_finger_body)
        self.is_left_finger = np.zeros(m.ngeom, dtype=bool)
        self.is_left_finger[self.left_finger_geoms] = True
        self.is_right_finger = np.zeros(m.ngeom, dtype=bool)
        self.is_right_finger[self.right_finger_geoms] = True
        self.finger_qpos_adr = np.array(
            [m.jnt_qposadr[m.joint(j).id] for j in robot.FINGER_JOINTS], dtype=np.int64
        )
        self.is_robot = np.zeros(m.ngeom, dtype=bool)
        self.is_robot[scene_model.robot_geoms] = True
        # ---- turntable
        self.turntable_joint = m.joint("turntable").id
        self.turntable_qpos_adr = int(m.jnt_qposadr[self.turntable_joint])
        self.turntable_dof_adr = int(m.jnt_dofadr[self.turntable_joint])
        self.turntable_actuator = m.actuator("turntable").id
        self.turntable_ctrl_range = m.actuator_ctrlrange[self.turntable_actuator].copy()
        # ---- references, set by the executor and held by step()
        self.arm_q_ref = self.arm_qpos()
        self.arm_qd_ref = np.zeros(6)
        self.turntable_ref = self.turntable_angle()
        self.gripper.hold(self.gripper_width())
        self.step_observer: Callable[[ScenePhysics], None] | None = None
        """Called after every physics step (e.g. a video recorder); it must only read."""

    @classmethod
    def from_scene(cls, scene: Scene | None, **kwargs: object) -> ScenePhysics:
        """Compile ``scene`` with the robot and wrap it."""
        return cls(build_model(scene, with_robot=True), **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the scene's settled poses with the arm at ``home``; controllers reset."""
        self.scene_model.reset(self.data)
        self.pid.reset()
        self.hold_current()

    def hold_current(self) -> None:
        """Make the current configuration the reference of every controller."""
        self.arm_q_ref = self.arm_qpos()
        self.arm_qd_ref = np.zeros(6)
        self.turntable_ref = self.turntable_angle()
        self.gripper.hold(self.gripper_width())

    def set_arm_qpos(self, q: ArrayLike) -> None:
        """Teleport the arm (no dynamics) and hold it there; for setting up tests."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise InvalidValueError(f"arm configuration must be 6 finite angles, got {q}")
        self.data.qpos[self._q] = q
        self.data.qvel[self._v] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.pid.reset()
        self.hold_current()

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------------ stepping

    def step(self, n: int = 1) -> None:
        """``n`` physics steps, each closing the arm PID, gripper and turntable loops."""
        self.run(steps=n)

    def run(
        self,
        trajectory: JointTrajectory | None = None,
        *,
        steps: int | None = None,
        turntable: NDArray[np.float64] | None = None,
        monitor: Monitor | None = None,
        every: int = 10,
    ) -> str | None:
        """Track an arm trajectory (and optionally a turntable reference per step).

        Runs ``len(trajectory)`` steps (or ``steps`` holding the current references);
        ``monitor`` is called every ``every`` steps and at the end, and a string it
        returns stops the run early and is returned. The references stay at the
        trajectory's last sample afterwards.
        """
        n = len(trajectory) if trajectory is not None else int(steps or 0)
        if turntable is not None and len(turntable) != n:
            raise InvalidValueError("turntable reference must have one sample per step")
        m, d = self.model, self.data
        q_sl, v_sl, u_sl = self._q, self._v, self._u
        pid, grip, tt_act = self.pid, self.gripper, self.turntable_actuator
        observer = self.step_observer
        for k in range(n):
            if trajectory is not None:
                self.arm_q_ref = trajectory.q[k]
                self.arm_qd_ref = trajectory.qd[k]
            if turntable is not None:
                self.turntable_ref = float(turntable[k])
            d.ctrl[u_sl] = pid.torque(
                d.qpos[q_sl], d.qvel[v_sl], self.arm_q_ref, self.arm_qd_ref, d.qfrc_bias[v_sl]
            )
            grip.apply(d)
            d.ctrl[tt_act] = self.turntable_ref
            mujoco.mj_step(m, d)
            if observer is not None:
                observer(self)
            if monitor is not None and (k + 1) % every == 0:
                reason = monitor()
                if reason is not None:
                    return reason
        if trajectory is not None and n:
            self.arm_qd_ref = np.zeros(6)
        if monitor is not None:
            return monitor()
        return None

    def is_stable(self) -> bool:
        """No NaN/Inf in the state and no MuJoCo instability warning so far."""
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return False
        bad = (
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQPOS,
        )
        return not any(d.warning[int(w)].number for w in bad)

    # ------------------------------------------------------------------ readouts

    def arm_qpos(self) -> FloatArray:
        """Arm joint angles [rad], shoulder_pan .. wrist_3 (a copy)."""
        return np.array(self.data.qpos[self._q], dtype=np.float64)

    def arm_qvel(self) -> FloatArray:
        """Arm joint velocities [rad/s] (a copy)."""
        return np.array(self.data.qvel[self._v], dtype=np.float64)

    def arm_torque(self) -> FloatArray:
        """Last commanded arm torques [Nm]."""
        return np.array(self.data.ctrl[self._u], dtype=np.float64)

    def tcp_pose(self) -> FloatArray:
        """``world_T_tcp`` of the tcp site (z = approach, y = closing axis)."""
        d = self.data
        return geo.make_transform(
            d.site_xmat[self.tcp_site].reshape(3, 3), d.site_xpos[self.tcp_site]
        )

    def wrist_camera_pose(self) -> FloatArray:
        """``world_T_cam`` of the wrist camera, optical frame (x right, y down, z forward)."""
        d = self.data
        rot = geo.optical_from_mujoco(d.cam_xmat[self.wrist_camera].reshape(3, 3))
        return geo.make_transform(rot, d.cam_xpos[self.wrist_camera])

    def gripper_width(self) -> float:
        """Opening between the finger pads [m] (tendon ``opening``)."""
        return self.gripper.width(self.data)

    def turntable_angle(self) -> float:
        """Turntable angle [rad] (hinge ``turntable``)."""
        return float(self.data.qpos[self.turntable_qpos_adr])

    def turntable_pose(self) -> FloatArray:
        """``world_T_turntable`` (the ``turntable_top`` site) at the current angle."""
        return self.scene_model.turntable_pose(self.data)

    @property
    def num_objects(self) -> int:
        return len(self.scene_model.object_body_ids)

    def _body(self, instance: int) -> int:
        if not (isinstance(instance, int | np.integer) and 1 <= instance <= self.num_objects):
            raise InvalidValueError(
                f"object instance {instance!r} does not exist; valid: 1..{self.num_objects}"
            )
        return int(self.scene_model.object_body_ids[instance - 1])

    def object_pose(self, instance: int) -> FloatArray:
        """``world_T_object`` of instance ``instance`` (1..N), body frame."""
        b = self._body(instance)
        return geo.make_transform(self.data.xmat[b].reshape(3, 3), self.data.xpos[b])

    def object_height(self, instance: int) -> float:
        """World z of the object's centre of mass [m]."""
        return float(self.data.xipos[self._body(instance)][2])

    def object_heights(self) -> FloatArray:
        """(N,) world z of every object's centre of mass [m]."""
        return np.array(self.data.xipos[self.scene_model.object_body_ids, 2], dtype=np.float64)

    def finger_contacts(self) -> tuple[set[int], set[int]]:
        """Instance ids of the objects touching the left and the right finger."""
        d = self.data
        if d.ncon == 0:
            return set(), set()
        geom = d.contact.geom
        touching = d.contact.dist <= 0
        g1, g2 = geom[touching, 0], geom[touching, 1]
        inst = self.scene_model.instance_of_geom
        left: set[int] = set()
        right: set[int] = set()
        for a, b in ((g1, g2), (g2, g1)):
            obj = inst[b]
            left.update(int(i) for i in obj[self.is_left_finger[a] & (obj > 0)])
            right.update(int(i) for i in obj[self.is_right_finger[a] & (obj > 0)])
        return left, right

    def robot_contacts(self, exclude_instance: int | None = None) -> list[RobotContact]:
        """Touching robot geoms and what they touch (not the robot itself, nor
        ``exclude_instance``), with the contact's normal force."""
        d, m = self.data, self.model
        if d.ncon == 0:
            return []
        geom = d.contact.geom
        r1, r2 = self.is_robot[geom[:, 0]], self.is_robot[geom[:, 1]]
        pick = (r1 != r2) & (d.contact.dist <= 0)
        inst = self.scene_model.instance_of_geom
        if exclude_instance is not None:
            other = np.where(r1, geom[:, 1], geom[:, 0])
            pick &= inst[other] != exclude_instance
        out = []
        force = np.zeros(6)
        for i in np.flatnonzero(pick):
            g1, g2 = int(geom[i, 0]), int(geom[i, 1])
            r, o = (g1, g2) if self.is_robot[g1] else (g2, g1)
            mujoco.mj_contactForce(m, d, int(i), force)
            out.append(
                RobotContact(m.geom(r).name, m.geom(o).name, int(inst[o]), float(abs(force[0])))
            )
        return out

    def object_poses_on_turntable(self) -> FloatArray:
        """(N, 4, 4) object body poses in the turntable-top frame (they turn with it)."""
        tt_T_world = geo.invert_transform(self.turntable_pose())
        return tt_T_world @ self.scene_model.object_poses_world(self.data)

    def turntable_target(self, angle_rad: float) -> float:
        """Check a turntable angle against the servo's range [rad]."""
        lo, hi = self.turntable_ctrl_range
        if not (math.isfinite(angle_rad) and lo <= angle_rad <= hi):
            raise InvalidValueError(
                f"turntable angle {angle_rad!r} rad is out of range; valid: [{lo:.4f}, {hi:.4f}]"
            )
        return float(angle_rad)
