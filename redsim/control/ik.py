"""Inverse kinematics of the tcp with mink (differential IK, iterated to convergence).

Tasks and limits (mink):

* a ``FrameTask`` on the ``tcp`` site (position and orientation);
* a ``PostureTask`` towards ``home`` with a small cost (it only picks among
  equivalent solutions and keeps the steps regular);
* a ``ConfigurationLimit`` (joint ranges) and a ``VelocityLimit`` (at most
  ``max_joint_speed_rad_s`` per unit of IK time, which bounds each iteration's step).

The solver works on a kinematic copy of the world with the arm's six joints only
(fingers rigid, turntable fixed) so each iteration handles 6 dofs. It starts from
the given configuration and iterates until the tcp is within tolerance. It never
raises for a target it cannot reach and never returns NaN: an out-of-reach pose,
one blocked by the joint limits, or a solution in collision (the robot with itself,
the table or the turntable, fingers at the given opening) comes back as an
:class:`IKResult` with ``success=False`` and a ``reason``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Iterable

import mink
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from redsim.assets import robot
from redsim.errors import InvalidValueError
from redsim.scene import build_model

FloatArray = NDArray[np.float64]

READY_QPOS: tuple[float, ...] = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
"""UR's tool-down "ready" configuration [rad]: a good seed for top-down and side grasps."""


@dataclasses.dataclass(frozen=True)
class IKSettings:
    """Settings of the iterative IK."""

    position_tolerance_m: float = 1e-4
    """Converged when the tcp position error is below this [m]."""
    orientation_tolerance_rad: float = 1e-3
    """... and the orientation error below this [rad]."""
    max_iterations: int = 200
    """Iterations before giving up."""
    dt_s: float = 0.1
    """IK time step of one iteration [s]: with the velocity limit, it bounds the step."""
    max_joint_speed_rad_s: float = 3.0
    """Velocity limit of every joint in the IK iterations [rad/s]."""
    position_cost: float = 1.0
    """FrameTask position cost [1/m]."""
    orientation_cost: float = 1.0
    """FrameTask orientation cost [1/rad]."""
    posture_cost: float = 1e-3
    """PostureTask cost towards ``home`` [1/rad]."""
    damping: float = 1e-4
    """Levenberg-Marquardt damping of the QP."""
    stall_iterations: int = 25
    """Give up when the error has not improved by 1 % for this many iterations."""
    check_collisions: bool = True
    """Reject solutions where the robot touches itself, the table or the turntable."""
    collision_margin_m: float = 0.0
    """A solution is in collision when a robot contact is deeper than this [m]."""

    def __post_init__(self) -> None:
        for name in (
            "position_tolerance_m",
            "orientation_tolerance_rad",
            "dt_s",
            "max_joint_speed_rad_s",
            "position_cost",
            "orientation_cost",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidValueError(f"IKSettings.{name} must be positive, got {v!r}")
        if self.max_iterations < 1:
            raise InvalidValueError("IKSettings.max_iterations must be >= 1")


@dataclasses.dataclass(frozen=True)
class IKResult:
    """Outcome of one IK solve. ``q`` is always finite (the seed if nothing better)."""

    success: bool
    q: FloatArray
    """(6,) arm configuration [rad], shoulder_pan .. wrist_3."""
    position_error_m: float
    orientation_error_rad: float
    iterations: int
    seconds: float
    """Wall time of the solve [s]."""
    reason: str | None = None
    """Why it failed: ``unreachable`` (did not converge: out of reach, or ``unreachable (at
    the limit of <joints>)``), ``collision: <geom> / <geom>`` (the robot with itself, the
    table or the turntable), or ``invalid target``."""


@functools.lru_cache(maxsize=1)
def _ik_model() -> mujoco.MjModel:
    """The world with the arm's six joints only (fingers rigid, turntable fixed)."""
    spec = robot.world_spec()
    robot.attach_robot(spec)
    for act in list(spec.actuators):
        if act.name in (robot.GRIPPER_ACTUATOR, "turntable"):
            spec.delete(act)
    for eq in list(spec.equalities):
        spec.delete(eq)
    for ten in list(spec.tendons):
        spec.delete(ten)
    for key in list(spec.keys):
        spec.delete(key)
    for name in (*robot.FINGER_JOINTS, "turntable"):
        spec.delete(spec.joint(name))
    model = robot.compile_spec(spec)
    if model.nq != 6:
        raise InvalidValueError(f"IK model should have the arm's 6 joints, has {model.nq}")
    return model


class IKSolver:
    """mink IK for the tcp of redsim's UR5e (one per thread/process: it holds state)."""

    def __init__(self, settings: IKSettings | None = None) -> None:
        self.settings = s = settings or IKSettings()
        self.model = _ik_model()
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(
            robot.TCP_SITE,
            "site",
            position_cost=s.position_cost,
            orientation_cost=s.orientation_cost,
        )
        self.posture_task = mink.PostureTask(self.model, cost=s.posture_cost)
        self.home_q = np.asarray(robot.home_arm_qpos(), dtype=np.float64)
        self.posture_task.set_target(self.home_q)
        self.limits = [
            mink.ConfigurationLimit(self.model),
            mink.VelocityLimit(self.model, {j: s.max_joint_speed_rad_s for j in robot.ARM_JOINTS}),
        ]
        self.lower = self.model.jnt_range[:, 0].copy()
        self.upper = self.model.jnt_range[:, 1].copy()
        self.tcp_site = self.model.site(robot.TCP_SITE).id
        # collision checks on the full robot (with fingers) in the empty world
        self._check = build_model(None, with_robot=True)
        self._check_data = mujoco.MjData(self._check.model)
        cm = self._check.model
        self._check_arm = np.array([cm.jnt_qposadr[cm.joint(j).id] for j in robot.ARM_JOINTS])
        self._check_fingers = np.array(
            [cm.jnt_qposadr[cm.joint(j).id] for j in robot.FINGER_JOINTS]
        )
        self._check_is_robot = np.zeros(cm.ngeom, dtype=bool)
        self._check_is_robot[self._check.robot_geoms] = True

    # ------------------------------------------------------------------ kinematics

    def forward(self, q: ArrayLike) -> FloatArray:
        """``world_T_tcp`` at arm configuration ``q``."""
        q = np.asarray(q, dtype=np.float64)
        self.configuration.update(q)
        return self.configuration.get_transform_frame_to_world(robot.TCP_SITE, "site").as_matrix()

    def collision(self, q: ArrayLike, gripper_width_m: float = 0.0) -> str | None:
        """``"geom / geom"`` of the deepest robot contact at ``q`` (without objects), or None."""
        m, d = self._check.model, self._check_data
        d.qpos[:] = m.qpos0
        d.qpos[self._check_arm] = np.asarray(q, dtype=np.float64)
        half = float(np.clip(gripper_width_m, 0.0, 0.085)) / 2
        d.qpos[self._check_fingers] = half
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        worst: tuple[float, int] | None = None
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            if not (self._check_is_robot[g1] or self._check_is_robot[g2]):
                continue
            if c.dist < -self.settings.collision_margin_m and (worst is None or c.dist < worst[0]):
                worst = (float(c.dist), i)
        if worst is None:
            return None
        c = d.contact[worst[1]]
        return f"{m.geom(int(c.geom[0])).name} / {m.geom(int(c.geom[1])).name}"

    # ------------------------------------------------------------------ solving

    def _errors(self) -> tuple[float, float]:
        err = self.frame_task.compute_error(self.configuration)
        return float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))

    def solve(
        self, world_T_tcp: ArrayLike, q_seed: ArrayLike, *, gripper_width_m: float = 0.0
    ) -> IKResult:
        """Configuration placing the tcp at ``world_T_tcp``, iterating from ``q_seed``."""
        t0 = time.perf_counter()
        s = self.settings
        seed = np.asarray(q_seed, dtype=np.float64).reshape(-1)
        target = np.asarray(world_T_tcp, dtype=np.float64)
        if seed.shape != (6,) or not np.all(np.isfinite(seed)):
            raise InvalidValueError(f"IK seed must be 6 finite joint angles, got {seed}")
        seed = np.clip(seed, self.lower, self.upper)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            return IKResult(
                False, seed, math.inf, math.inf, 0, time.perf_counter() - t0, "invalid target"
            )
        rot = target[:3, :3]
        if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-6 or np.linalg.det(rot) < 0:
            return IKResult(
                False, seed, math.inf, math.inf, 0, time.perf_counter() - t0, "invalid target"
            )
        cfg = self.configuration
        cfg.update(seed)
        self.frame_task.set_target(mink.SE3.from_matrix(target))
        tasks = [self.frame_task, self.posture_task]
        pos_err, rot_err = self._errors()
        best = (pos_err + 0.1 * rot_err, cfg.q.copy(), pos_err, rot_err)
        stall, it = 0, 0
        converged = pos_err < s.position_tolerance_m and rot_err < s.orientation_tolerance_rad
        while not converged and it < s.max_iterations:
            it += 1
            try:
                v = mink.solve_ik(cfg, tasks, s.dt_s, "daqp", damping=s.damping, limits=self.limits)
            except mink.NoSolutionFound:
                break
            if not np.all(np.isfinite(v)):
                break
            cfg.integrate_inplace(v, s.dt_s)
            pos_err, rot_err = self._errors()
            score = pos_err + 0.1 * rot_err
            if score < 0.99 * best[0]:
                stall = 0
            else:
                stall += 1
            if score < best[0]:
                best = (score, cfg.q.copy(), pos_err, rot_err)
            converged = pos_err < s.position_tolerance_m and rot_err < s.orientation_tolerance_rad
            if stall >= s.stall_iterations:
                break
        _, q, pos_err, rot_err = best
        q = np.clip(q, self.lower, self.upper)
        reason = None
        if not (pos_err < s.position_tolerance_m and rot_err < s.orientation_tolerance_rad):
            at_limit = [
                robot.ARM_JOINTS[j]
                for j in range(6)
                if min(q[j] - self.lower[j], self.upper[j] - q[j]) < 1e-3
            ]
            reason = "unreachable" + (
                f" (at the limit of {', '.join(at_limit)})" if at_limit else ""
            )
        elif s.check_collisions:
            hit = self.collision(q, gripper_width_m)
            if hit is not None:
                reason = f"collision: {hit}"
        return IKResult(reason is None, q, pos_err, rot_err, it, time.perf_counter() - t0, reason)

    def solve_any(
        self,
        world_T_tcp: ArrayLike,
        seeds: Iterable[ArrayLike],
        *,
        gripper_width_m: float = 0.0,
    ) -> IKResult:
        """The first successful solve over ``seeds`` (in order), else the last failure."""
        result: IKResult | None = None
        for seed in seeds:
            result = self.solve(world_T_tcp, seed, gripper_width_m=gripper_width_m)
            if result.success:
                return result
        if result is None:
            raise InvalidValueError("solve_any needs at least one seed")
        return result

    def ready_seed(self, world_point: ArrayLike) -> FloatArray:
        """The tool-down ready pose with the base turned towards ``world_point``."""
        q = np.asarray(READY_QPOS, dtype=np.float64)
        p0 = self.forward(q)[:3, 3]
        base = self._base_position()
        target = np.asarray(world_point, dtype=np.float64)
        a0 = math.atan2(p0[1] - base[1], p0[0] - base[0])
        a1 = math.atan2(target[1] - base[1], target[0] - base[0])
        q[0] = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
        return q

    @functools.cached_property
    def _base_pos(self) -> FloatArray:
        d = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, d)
        return d.xpos[self.model.body(robot.ROBOT_ROOT_BODY).id].copy()

    def _base_position(self) -> FloatArray:
        return self._base_pos


def pose_error(a_T: ArrayLike, b_T: ArrayLike) -> tuple[float, float]:
    """(position distance [m], rotation angle [rad]) between two poses."""
    a = np.asarray(a_T, dtype=np.float64)
    b = np.asarray(b_T, dtype=np.float64)
    rel = a[:3, :3].T @ b[:3, :3]
    angle = math.acos(float(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), angle


__all__ = ["READY_QPOS", "IKResult", "IKSettings", "IKSolver", "pose_error"]
