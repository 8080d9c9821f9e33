"""The UR5e arm, the 2F-85-style gripper and their composition (MuJoCo MjSpec).

``assets/ur5e/ur5e.xml`` is the arm only and ``gripper.xml`` the gripper with the
wrist camera; :func:`robot_spec` attaches the gripper at the arm's
``attachment_site``, and :func:`attach_robot` mounts the result on a world.
Element names stay unprefixed (``shoulder_pan_joint``, ``tcp``, ``wrist_camera``)
so every model redsim builds exposes the names of DESIGN.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import warnings
from collections.abc import Iterator

import mujoco
import numpy as np

from redsim import paths
from redsim.errors import AssetError

ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
ARM_ACTUATORS: tuple[str, ...] = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)
FINGER_JOINTS: tuple[str, ...] = ("left_finger_joint", "right_finger_joint")
GRIPPER_ACTUATOR = "gripper"
TCP_SITE = "tcp"
FLANGE_SITE = "attachment_site"
WRIST_CAMERA = "wrist_camera"
ROBOT_MOUNT_SITE = "robot_mount"
# Bodies of the robot (arm + gripper); everything under `base`.
ROBOT_ROOT_BODY = "base"


@contextlib.contextmanager
def _quiet_empty_prefix() -> Iterator[None]:
    """Silence MuJoCo's note that an empty attach prefix may hinder saving.

    redsim attaches with an empty prefix on purpose (stable names) and never relies
    on ``MjSpec.to_xml`` round-tripping the attached frames.
    """
    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if "empty prefix" in message:
            return
        if previous is not None:
            previous(message)
        else:
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    mujoco.set_mju_user_warning(handler)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*empty prefix.*")
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a spec built with redsim's unprefixed attachments."""
    with _quiet_empty_prefix():
        try:
            return spec.compile()
        except ValueError as exc:
            raise AssetError(f"MuJoCo cannot compile the model: {exc}") from exc


def _load_spec(filename: str) -> mujoco.MjSpec:
    path = paths.robot_dir() / filename
    if not path.is_file():
        raise AssetError(f"robot model file is missing: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise AssetError(f"cannot parse {path}: {exc}") from exc


def arm_spec() -> mujoco.MjSpec:
    """The UR5e arm alone (ur5e.xml)."""
    return _load_spec("ur5e.xml")


def gripper_spec() -> mujoco.MjSpec:
    """The gripper with the wrist camera alone (gripper.xml)."""
    return _load_spec("gripper.xml")


def robot_spec() -> mujoco.MjSpec:
    """The arm with the gripper attached at ``attachment_site``."""
    arm = arm_spec()
    gripper = gripper_spec()
    with _quiet_empty_prefix():
        arm.site(FLANGE_SITE).attach_body(gripper.body("gripper_base"), "", "")
    return arm


def world_spec() -> mujoco.MjSpec:
    """The empty world of scene.xml (table, turntable, lights, dataset camera)."""
    return _load_spec("scene.xml")


def attach_robot(world: mujoco.MjSpec) -> None:
    """Mount the robot (arm + gripper) on the world's ``robot_mount`` site."""
    mount = world.site(ROBOT_MOUNT_SITE)
    if mount is None:
        raise AssetError(f"the world has no site '{ROBOT_MOUNT_SITE}' to mount the robot on")
    robot = robot_spec()
    with _quiet_empty_prefix():
        mount.attach_body(robot.body(ROBOT_ROOT_BODY), "", "")


@functools.lru_cache(maxsize=1)
def home_arm_qpos() -> tuple[float, ...]:
    """The arm's ``home`` keyframe from ur5e.xml [rad]."""
    model = compile_spec(arm_spec())
    return tuple(float(x) for x in model.key("home").qpos)


@dataclasses.dataclass(frozen=True)
class GripperGeometry:
    """Hand geometry in the GPD sense, read from gripper.xml (never copied by hand)."""

    finger_width_m: float
    """Thickness of one finger along the closing axis (finger + pad) [m]."""
    hand_depth_m: float
    """Length of the fingers along the approach axis, root to tip [m]."""
    hand_height_m: float
    """Extent of the fingers normal to the closing and approach axes [m]."""
    max_aperture_m: float
    """Largest opening between the pad faces [m]."""
    tcp_to_fingertip_m: float
    """Distance from ``tcp`` to the fingertips along the approach axis [m]."""
    flange_to_tcp_m: float
    """Distance from the flange to ``tcp`` along the approach axis [m]."""

    @property
    def outer_diameter_m(self) -> float:
        """Aperture plus both fingers [m] (GPD's ``outer_diameter``)."""
        return self.max_aperture_m + 2.0 * self.finger_width_m


@functools.lru_cache(maxsize=1)
def gripper_geometry() -> GripperGeometry:
    """Measure the hand from the compiled gripper.xml."""
    model = compile_spec(gripper_spec())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # qpos0: fingers closed, pads touching at y = 0

    def geom_box(name: str) -> tuple[np.ndarray, np.ndarray]:
        gid = model.geom(name).id
        return data.geom_xpos[gid].copy(), model.geom_size[gid].copy()

    finger_pos, finger_size = geom_box("left_finger_collision")
    pad_pos, pad_size = geom_box("left_pad")
    finger_root_z = float(finger_pos[2] - finger_size[2])
    tip_z = float(max(finger_pos[2] + finger_size[2], pad_pos[2] + pad_size[2]))
    inner_y = float(pad_pos[1] - pad_size[1])
    outer_y = float(finger_pos[1] + finger_size[1])
    jnt = model.joint("left_finger_joint")
    tcp_z = float(data.site("tcp").xpos[2])
    return GripperGeometry(
        finger_width_m=round(outer_y - inner_y, 6),
        hand_depth_m=round(tip_z - finger_root_z, 6),
        hand_height_m=round(2.0 * float(finger_size[0]), 6),
        max_aperture_m=round(2.0 * float(jnt.range[1]), 6),
        tcp_to_fingertip_m=round(tip_z - tcp_z, 6),
        flange_to_tcp_m=round(tcp_z, 6),
    )
