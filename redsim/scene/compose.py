"""MJCF composition of a scene with :class:`mujoco.MjSpec`.

:func:`build_model` composes the world of ``assets/world/world.xml``, the robot
(optional) and one free body per object at its settled pose, and compiles it into a
:class:`SceneModel` whose name lookups are done once.
"""

from __future__ import annotations

import dataclasses
import functools
import os

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.assets import catalog, robot
from redsim.errors import SceneError
from redsim.scene.data import Scene

TURNTABLE_SITE = "turntable_top"
TURNTABLE_JOINT = "turntable"
TURNTABLE_GEOM = "turntable_platter"
SUPPORT_FREE_GEOMS = ("table_top", "floor")  # touching these means "fell off"
PLATTER_RADIUS_M = 0.2  # the turntable_platter geom of the world (checked in tests)


@functools.lru_cache(maxsize=1)
def turntable_top_pose() -> NDArray[np.float64]:
    """``world_T_turntable`` of the turntable top at angle 0 (from scene.xml)."""
    model = robot.compile_spec(robot.world_spec())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    site = data.site(TURNTABLE_SITE)
    pose = geo.make_transform(site.xmat.reshape(3, 3), site.xpos)
    pose.setflags(write=False)
    return pose


def _object_spec(name: str) -> mujoco.MjSpec:
    path = catalog.object_xml_path(name)
    spec = mujoco.MjSpec.from_file(str(path))
    for mesh in spec.meshes:  # resolve mesh files before the spec leaves its folder
        if mesh.file and not os.path.isabs(mesh.file):
            mesh.file = str(path.parent / mesh.file)
    return spec


def _add_randomized_textures(world: mujoco.MjSpec) -> None:
    """Give the table and turntable top a blank texture each, for domain randomisation
    (:mod:`redsim.randomization` draws into them; white until then, so the look is
    unchanged)."""
    from redsim.randomization import RANDOMIZED_TEXTURES, TEXTURE_SIZE

    for mat_name, tex_name in RANDOMIZED_TEXTURES.items():
        world.add_texture(
            name=tex_name,
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
            width=TEXTURE_SIZE,
            height=TEXTURE_SIZE,
            rgb1=[1, 1, 1],
            rgb2=[1, 1, 1],
        )
        mat = world.material(mat_name)
        if mat is None:
            raise SceneError(f"the world has no material {mat_name!r} to texture")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex_name
        mat.texrepeat = [4, 4]
        mat.texuniform = True


def build_spec(
    scene: Scene | None, *, with_robot: bool = True, textured: bool = False
) -> mujoco.MjSpec:
    """The world (+ robot) (+ the scene's objects at their settled poses); ``textured``
    adds the blank table and turntable textures that domain randomisation draws into."""
    world = robot.world_spec()
    if textured:
        _add_randomized_textures(world)
    if with_robot:
        robot.attach_robot(world)
    if scene is not None:
        world_T_tt = turntable_top_pose()
        for obj in scene.objects:
            child = _object_spec(obj.name)
            body = child.body(obj.name)
            if body is None:
                raise SceneError(
                    f"{catalog.object_xml_path(obj.name)} has no body named {obj.name!r}"
                )
            pose = world_T_tt @ geo.make_transform(geo.quat_to_matrix(obj.quat), obj.pos)
            frame = world.worldbody.add_frame(
                pos=pose[:3, 3], quat=geo.matrix_to_quat(pose[:3, :3])
            )
            frame.attach_body(body, obj.prefix, "")
    return world


@dataclasses.dataclass
class SceneModel:
    """A compiled scene with its name lookups done once (ids by name, never literals)."""

    scene: Scene | None
    model: mujoco.MjModel
    with_robot: bool
    instance_of_geom: NDArray[np.int64]
    """(ngeom,) instance id of each geom, 0 for everything that is not an object."""
    object_body_ids: NDArray[np.int64]
    """(N,) body id of instance i + 1."""
    object_qpos_adr: NDArray[np.int64]
    """(N,) qpos address of each object's free joint (7 values: pos, quat wxyz)."""
    object_dof_adr: NDArray[np.int64]
    robot_geoms: NDArray[np.int64]
    """Geom ids of the arm and gripper (empty without robot)."""
    turntable_qpos_adr: int

    def make_data(self) -> mujoco.MjData:
        """Fresh data at the scene's settled poses (and the robot at ``home``)."""
        data = mujoco.MjData(self.model)
        self.reset(data)
        return data

    def reset(self, data: mujoco.MjData) -> None:
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(self.model, data, key)
            # the keyframe may predate the objects: put them back at their spec poses
            for adr in self.object_qpos_adr:
                data.qpos[adr : adr + 7] = self.model.qpos0[adr : adr + 7]
        else:
            mujoco.mj_resetData(self.model, data)
        mujoco.mj_forward(self.model, data)

    def object_poses_world(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(N, 4, 4) world poses of the object bodies."""
        out = np.empty((len(self.object_body_ids), 4, 4))
        for i, bid in enumerate(self.object_body_ids):
            out[i] = geo.make_transform(data.xmat[bid].reshape(3, 3), data.xpos[bid])
        return out

    def turntable_pose(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """``world_T_turntable`` at the turntable's current angle."""
        site = data.site(TURNTABLE_SITE)
        return geo.make_transform(site.xmat.reshape(3, 3), site.xpos)


def build_model(
    scene: Scene | None, *, with_robot: bool = True, textured: bool = False
) -> SceneModel:
    """Compile a scene and index its objects and robot (``textured``: see :func:`build_spec`)."""
    model = robot.compile_spec(build_spec(scene, with_robot=with_robot, textured=textured))
    objects = scene.objects if scene is not None else ()
    instance_of_geom = np.zeros(model.ngeom, dtype=np.int64)
    body_ids, qpos_adr, dof_adr = [], [], []
    for obj in objects:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, obj.body_name)
        if bid < 0:
            raise SceneError(f"composed model lacks body {obj.body_name!r}")
        body_ids.append(bid)
        jnt = model.body_jntadr[bid]
        qpos_adr.append(model.jnt_qposadr[jnt])
        dof_adr.append(model.jnt_dofadr[jnt])
        instance_of_geom[model.geom_bodyid == bid] = obj.instance_id
    robot_geoms = np.zeros(0, dtype=np.int64)
    if with_robot:
        root = model.body(robot.ROBOT_ROOT_BODY).id
        in_robot = np.zeros(model.nbody, dtype=bool)
        for b in range(model.nbody):  # bodies are ordered parents first
            in_robot[b] = b == root or (b > 0 and in_robot[model.body_parentid[b]])
        robot_geoms = np.flatnonzero(in_robot[model.geom_bodyid]).astype(np.int64)
    tt = model.joint(TURNTABLE_JOINT)
    return SceneModel(
        scene=scene,
        model=model,
        with_robot=with_robot,
        instance_of_geom=instance_of_geom,
        object_body_ids=np.asarray(body_ids, dtype=np.int64),
        object_qpos_adr=np.asarray(qpos_adr, dtype=np.int64),
        object_dof_adr=np.asarray(dof_adr, dtype=np.int64),
        robot_geoms=robot_geoms,
        turntable_qpos_adr=int(tt.qposadr[0]),
    )
