"""Move the wrist camera to a hemisphere viewpoint the way the RED rig does.

The RED rig keeps its camera on one 0.5 m arc and turns the turntable for the
azimuth. redsim's arc is the one at world azimuth 180 deg (scene.xml): a viewpoint
(elevation ``el``, azimuth ``a``), measured on the turntable, is seen by turning the
table to ``theta`` with ``a + theta = 180 deg (mod 360)`` and placing the camera on
the arc at elevation ``el``, looking at the turntable top with no roll. The target
camera pose is exactly ``render.viewpoint_pose(turntable_pose, Viewpoint(el, a))``
once the table has turned.

:func:`move_camera_to` turns the table (by the shorter way, within the servo's
range) while the arm moves: along the arc in elevation steps when the camera is
already on it, otherwise by one joint move. It reports the pose error it reached.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim import render
from redsim.control import trajectory as tr
from redsim.control.ik import IKSolver, pose_error
from redsim.control.physics import ScenePhysics
from redsim.errors import IKUnreachable

FloatArray = NDArray[np.float64]

ARC_WORLD_AZIMUTH_DEG = 180.0
"""World azimuth of the robot's viewing arc (camera on the -x side of the turntable)."""


@dataclasses.dataclass(frozen=True)
class CameraMotionSettings:
    """Speeds and tolerances of :func:`move_camera_to`."""

    max_joint_speed_rad_s: float = 1.5
    """Peak arm joint speed [rad/s]."""
    turntable_speed_rad_s: float = 1.0
    """Peak turntable speed [rad/s] (RED spins at 0.25 pi)."""
    arc_step_deg: float = 5.0
    """Elevation spacing of the IK waypoints along the arc [deg]."""
    on_arc_tolerance_m: float = 0.02
    """The camera counts as on the arc within this distance of it [m]."""
    position_tolerance_m: float = 0.005
    """Reached when the camera is this close to the viewpoint pose [m] ..."""
    orientation_tolerance_deg: float = 1.0
    """... and turned at most this much from it [deg]."""
    settle_max_s: float = 1.5
    """Longest wait for the camera to settle after the move [s]."""


@dataclasses.dataclass(frozen=True)
class CameraMove:
    """Result of :func:`move_camera_to`."""

    reached: bool
    viewpoint: geo.Viewpoint
    turntable_angle_rad: float
    """Turntable angle at the end [rad]."""
    position_error_m: float
    """Distance of the wrist camera from the viewpoint pose at the end [m]."""
    orientation_error_deg: float
    """Rotation between the wrist camera and the viewpoint pose at the end [deg]."""
    sim_seconds: float
    reason: str | None = None
    """``ik_unreachable: ...`` or ``not settled`` when not reached."""


def turntable_angle_for(azimuth_deg: float, current_rad: float, limit_rad: float) -> float:
    """The turntable angle [rad] putting ``azimuth_deg`` on the arc, nearest ``current_rad``
    within +-``limit_rad``."""
    base = math.radians((ARC_WORLD_AZIMUTH_DEG - azimuth_deg) % 360.0)
    k = round((current_rad - base) / (2 * math.pi))
    options = [base + 2 * math.pi * j for j in (k - 1, k, k + 1)]
    options = [a for a in options if abs(a) <= limit_rad + 1e-9] or [base]
    return min(options, key=lambda a: abs(a - current_rad))


def _camera_T_tcp(physics: ScenePhysics) -> FloatArray:
    """The fixed transform from the wrist camera (optical) to the tcp."""
    return geo.invert_transform(physics.wrist_camera_pose()) @ physics.tcp_pose()


def _arc_elevation(physics: ScenePhysics) -> float | None:
    """Elevation [deg] of the camera if it sits on the viewing arc, else None."""
    centre = physics.turntable_pose()[:3, 3]
    cam = physics.wrist_camera_pose()
    rel = cam[:3, 3] - centre
    el = math.degrees(math.atan2(rel[2], math.hypot(rel[0], rel[1])))
    lo, hi = geo.ELEVATION_RANGE_DEG
    if not (lo < el <= hi):
        return None
    world_tt = physics.turntable_pose()
    vp_world = geo.Viewpoint(el, ARC_WORLD_AZIMUTH_DEG)
    ideal = geo.hemisphere_pose(
        vp_world, geo.VIEW_RADIUS_M, geo.make_transform(np.eye(3), world_tt[:3, 3])
    )
    dist, ang = pose_error(ideal, cam)
    return el if dist < 0.02 and math.degrees(ang) < 3.0 else None


def _arc_path(
    physics: ScenePhysics,
    elevation_deg: float,
    arc_tcp: Callable[[float], FloatArray],
    s: CameraMotionSettings,
    ik: IKSolver,
) -> FloatArray:
    """Joint waypoints to the arc pose at ``elevation_deg``: along the arc in
    ``arc_step_deg`` steps when the camera is on it, else one free move (from the current
    joints or from home). Raises :class:`IKUnreachable` when no IK reaches the pose."""
    q_now = physics.arm_qpos()
    width = physics.gripper_width()
    el0 = _arc_elevation(physics)
    if el0 is not None:
        n = max(1, math.ceil(abs(elevation_deg - el0) / s.arc_step_deg))
        path: list[FloatArray] = [q_now]
        q = q_now
        for el in np.linspace(el0, elevation_deg, n + 1)[1:]:
            res = ik.solve(arc_tcp(float(el)), q, gripper_width_m=width)
            if not res.success:
                break
            q = res.q
            path.append(q)
        else:
            return np.asarray(path)
    res = ik.solve_any(arc_tcp(elevation_deg), [q_now, ik.home_q], gripper_width_m=width)
    if not res.success:
        raise IKUnreachable(str(res.reason))
    return np.asarray([q_now, res.q])


def move_camera_to(
    physics: ScenePhysics,
    elevation_deg: float,
    azimuth_deg: float,
    *,
    settings: CameraMotionSettings | None = None,
    ik: IKSolver | None = None,
) -> CameraMove:
    """Turn the table for ``azimuth_deg`` and move the camera along the arc to ``elevation_deg``.

    Raises :class:`~redsim.errors.InvalidValueError` for a viewpoint off the hemisphere
    (before anything moves); an unreachable arc pose is reported, not raised.
    """
    s = settings or CameraMotionSettings()
    vp = geo.Viewpoint(float(elevation_deg), float(azimuth_deg))
    ik = ik or IKSolver()
    t_start = physics.time_s
    dt = physics.timestep_s
    theta0 = physics.turntable_angle()
    limit = float(physics.turntable_ctrl_range[1])
    theta1 = turntable_angle_for(vp.azimuth_deg, theta0, limit)
    # the world-fixed target: the arc point at this elevation, around the turntable top
    centre_T = geo.make_transform(np.eye(3), physics.turntable_pose()[:3, 3])
    cam_T_tcp = _camera_T_tcp(physics)

    def arc_tcp(el: float) -> FloatArray:
        cam = geo.hemisphere_pose(
            geo.Viewpoint(el, ARC_WORLD_AZIMUTH_DEG), geo.VIEW_RADIUS_M, centre_T
        )
        return cam @ cam_T_tcp

    try:
        arm_path = _arc_path(physics, vp.elevation_deg, arc_tcp, s, ik)
    except IKUnreachable as exc:
        return CameraMove(False, vp, theta0, math.inf, math.inf, 0.0, f"ik_unreachable: {exc}")
    t_arm = tr.path_duration(arm_path, s.max_joint_speed_rad_s, min_duration_s=0.3)
    t_tt = tr.path_duration(np.array([[theta0], [theta1]]), s.turntable_speed_rad_s)
    duration = max(t_arm, t_tt)
    arm = tr.along_path(arm_path, duration, dt)
    table = tr.along_path(np.array([[theta0], [theta1]]), duration, dt).q[:, 0]

    def error() -> tuple[float, float]:
        target = render.viewpoint_pose(physics.turntable_pose(), vp)
        d, a = pose_error(target, physics.wrist_camera_pose())
        return d, math.degrees(a)

    why = physics.run(
        arm, turntable=table, monitor=lambda: None if physics.is_stable() else "sim_unstable"
    )
    if why:
        return CameraMove(
            False, vp, physics.turntable_angle(), math.inf, math.inf, physics.time_s - t_start, why
        )
    settle_steps = max(1, round(s.settle_max_s / dt))
    waited = 0
    d, a = error()
    while waited < settle_steps and not (
        d < s.position_tolerance_m / 5 and a < s.orientation_tolerance_deg / 5
    ):
        physics.run(steps=10)
        waited += 10
        d, a = error()
    reached = d < s.position_tolerance_m and a < s.orientation_tolerance_deg
    return CameraMove(
        reached,
        vp,
        physics.turntable_angle(),
        d,
        a,
        physics.time_s - t_start,
        None if reached else "not settled",
    )
