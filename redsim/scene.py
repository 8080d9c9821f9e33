"""Clutter scenes: seeded sampling, physical settling and MJCF composition.

A :class:`Scene` is the serialisable description of one RED-like clutter: which
object classes, their instance ids (1..N) and their settled poses in the frame of
the turntable top (``turntable_top`` site at turntable angle 0, z up). From it
:func:`build_model` composes, with :class:`mujoco.MjSpec`, the identical MuJoCo
model every time: the world of ``assets/ur5e/scene.xml``, the robot (optional) and
one free body per object, whose initial pose is the settled pose.

:func:`sample_scene` draws 3 to 8 distinct classes of the 17 (RED's range) and
drops them onto the turntable one at a time, as a person building a clutter would:
each object gets a random pose above the settled ones, physics settles the pile
until it is at rest, and the drop is redone when an object leaves the turntable or
stays in penetration. Everything is a function of the seed.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.assets import catalog, robot
from redsim.errors import InvalidValueError, SceneError, UnknownNameError
from redsim.io import atomic_write_text

SCENE_FORMAT_VERSION = 1
MIN_OBJECTS, MAX_OBJECTS = 3, 8  # RED: 3 to 8 objects per scene
TURNTABLE_SITE = "turntable_top"
TURNTABLE_JOINT = "turntable"
TURNTABLE_GEOM = "turntable_platter"
SUPPORT_FREE_GEOMS = ("table_top", "floor")  # touching these means "fell off"
PLATTER_RADIUS_M = 0.2  # the turntable_platter geom of scene.xml (checked in tests)


# --------------------------------------------------------------------------- data


@dataclasses.dataclass(frozen=True)
class PlacedObject:
    """One object instance of a scene."""

    instance_id: int
    """1..N, the value of the object's pixels in the modal mask."""
    name: str
    """Object class name (see redsim.assets.catalog)."""
    class_id: int
    """RED class id of ``name``."""
    pos: tuple[float, float, float]
    """Position of the body origin in the turntable-top frame [m]."""
    quat: tuple[float, float, float, float]
    """Orientation in the turntable-top frame (wxyz)."""

    @property
    def body_name(self) -> str:
        return f"obj{self.instance_id}_{self.name}"

    @property
    def prefix(self) -> str:
        return f"obj{self.instance_id}_"


@dataclasses.dataclass(frozen=True)
class Scene:
    """A serialisable clutter scene (JSON via :meth:`to_dict` / :meth:`save`)."""

    objects: tuple[PlacedObject, ...]
    seed: int | None = None
    """The seed it was sampled from, if any."""
    info: dict[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    """How it was made (attempts, settle time); not part of the scene's identity."""

    def __post_init__(self) -> None:
        ids = [o.instance_id for o in self.objects]
        if ids != list(range(1, len(ids) + 1)):
            raise InvalidValueError(f"instance ids must be 1..N in order, got {ids}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": SCENE_FORMAT_VERSION,
            "seed": self.seed,
            "frame": "turntable_top at turntable angle 0; positions [m], quaternions wxyz",
            "objects": [
                {
                    "instance_id": o.instance_id,
                    "name": o.name,
                    "class_id": o.class_id,
                    "pos": list(o.pos),
                    "quat": list(o.quat),
                }
                for o in self.objects
            ],
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "scene") -> Scene:
        try:
            version = data["format_version"]
            if version != SCENE_FORMAT_VERSION:
                raise InvalidValueError(
                    f"{source}: scene format_version {version!r} is not supported; valid: {SCENE_FORMAT_VERSION}"
                )
            objects = []
            for entry in data["objects"]:
                name = str(entry["name"])
                spec = catalog.spec(name)
                pos = tuple(float(x) for x in entry["pos"])
                quat = tuple(float(x) for x in entry["quat"])
                if len(pos) != 3 or len(quat) != 4 or not all(map(math.isfinite, pos + quat)):
                    raise InvalidValueError(
                        f"{source}: object {name!r} needs a finite pos[3] and quat[4]"
                    )
                if int(entry.get("class_id", spec.class_id)) != spec.class_id:
                    raise InvalidValueError(
                        f"{source}: object {name!r} has class_id {entry['class_id']}, expected {spec.class_id}"
                    )
                objects.append(
                    PlacedObject(int(entry["instance_id"]), name, spec.class_id, pos, quat)  # type: ignore[arg-type]
                )
            seed = data.get("seed")
            return cls(
                tuple(objects), None if seed is None else int(seed), dict(data.get("info", {}))
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, UnknownNameError | InvalidValueError):
                raise
            raise InvalidValueError(
                f"{source}: not a valid scene description ({type(exc).__name__}: {exc})"
            ) from exc

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=False) + "\n"

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the scene as JSON atomically (temp file, then rename)."""
        return atomic_write_text(Path(path), self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Scene:
        path = Path(path)
        if not path.is_file():
            raise SceneError(f"scene file {path} does not exist")
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SceneError(f"scene file {path} is not valid JSON: {exc}") from exc
        return cls.from_dict(data, source=str(path))


# --------------------------------------------------------------------------- composition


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


def build_spec(scene: Scene | None, *, with_robot: bool = True) -> mujoco.MjSpec:
    """The world (+ robot) (+ the scene's objects at their settled poses)."""
    world = robot.world_spec()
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


def build_model(scene: Scene | None, *, with_robot: bool = True) -> SceneModel:
    """Compile a scene and index its objects and robot."""
    model = robot.compile_spec(build_spec(scene, with_robot=with_robot))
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


# --------------------------------------------------------------------------- sampling


@dataclasses.dataclass(frozen=True)
class SettleConfig:
    """How objects are dropped and when a layout counts as settled."""

    placement_radius_m: float = 0.12
    """Object centres are drawn uniformly in a disc of this radius on the turntable [m]."""
    edge_margin_m: float = 0.01
    """Footprints start at least this far inside the platter's edge [m]."""
    placement_tries: int = 20
    """Positions tried per object before it is stacked on others."""
    upright_probability: float = 0.5
    """Share of objects dropped upright (random yaw); the rest are dropped on a random face
    of their bounding box, so cans lie on their side and boxes on any face, as in RED."""
    max_tilt_deg: float = 15.0
    """Random tilt added to every drop orientation [deg], so poses are not axis-aligned."""
    drop_gap_m: float = 0.01
    """Clearance below each object when it is dropped [m]."""
    max_sim_time_s: float = 4.0
    """Give up settling after this much simulated time [s]."""
    rest_time_s: float = 0.3
    """Objects must stay below the speed thresholds for this long [s]."""
    rest_linear_speed: float = 0.005
    """[m/s]"""
    rest_angular_speed: float = 0.05
    """[rad/s]"""
    max_penetration_m: float = 0.003
    """A contact deeper than this at rest rejects the layout [m]."""
    max_attempts: int = 12
    """Drops tried per object before :func:`sample_scene` gives up."""


# The six ways to lay an object on a face of its bounding box: rotations taking
# body +z, -z, +x, -x, +y, -y to world +z.
_FACE_UP = (
    np.eye(3),
    np.diag([1.0, -1.0, -1.0]),
    np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
    np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
)


def _drop_orientation(rng: np.random.Generator, cfg: SettleConfig) -> NDArray[np.float64]:
    """Upright with a random yaw, or resting on a random face, slightly tilted."""
    face = _FACE_UP[0] if rng.random() < cfg.upright_probability else _FACE_UP[int(rng.integers(6))]
    tilt_axis = rng.normal(size=3)
    tilt_axis[2] = 0.0
    tilt_axis /= max(float(np.linalg.norm(tilt_axis)), 1e-12)
    angle = math.radians(cfg.max_tilt_deg) * rng.random()
    k = np.array(
        [
            [0, -tilt_axis[2], tilt_axis[1]],
            [tilt_axis[2], 0, -tilt_axis[0]],
            [-tilt_axis[1], tilt_axis[0], 0],
        ]
    )
    tilt = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
    return tilt @ geo.rotation_z(rng.uniform(-math.pi, math.pi)) @ face


def _convex_hull_2d(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Counter-clockwise convex hull of 2-D points (monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in points})
    if len(pts) <= 2:
        return np.asarray(pts)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1])


def _polygons_overlap(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Separating-axis test for two convex polygons (vertices in order)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            pa, pb = a @ (nx, ny), b @ (nx, ny)
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


def _footprint(
    entry: catalog.CatalogEntry, rot: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float, float]:
    """(convex footprint seen from above, depth below the origin, height) of a rotated object."""
    signs = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)
    lo, hi = np.asarray(entry.aabb_min_m), np.asarray(entry.aabb_max_m)
    corners = (lo + signs * (hi - lo)) @ rot.T
    return (
        _convex_hull_2d(corners[:, :2]),
        -float(corners[:, 2].min()),
        float(np.ptp(corners[:, 2])),
    )


def _drop_pose(
    entry: catalog.CatalogEntry,
    settled: Sequence[tuple[catalog.CatalogEntry, PlacedObject]],
    rng: np.random.Generator,
    cfg: SettleConfig,
    spread: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A drop pose (pos, quat) in the turntable frame for one more object.

    ``spread`` in (0, 1] scales the placement disc (retries move towards the centre).

    The orientation comes first; then up to ``cfg.placement_tries`` positions in the
    placement disc. The first whose footprint (the convex hull of the rotated
    bounding box seen from above) overlaps no settled object's footprint wins; when
    every try overlaps, the one that stacks lowest wins and the object is dropped
    just above the settled objects it overlaps, so crowded scenes become piles.
    """
    rot = _drop_orientation(rng, cfg)
    hull, bottom, _ = _footprint(entry, rot)
    others = []
    for other_entry, obj in settled:
        o_rot = geo.quat_to_matrix(obj.quat)
        o_hull, o_bottom, o_height = _footprint(other_entry, o_rot)
        others.append((o_hull + np.asarray(obj.pos[:2]), obj.pos[2] - o_bottom + o_height))
    reach = float(np.linalg.norm(hull, axis=1).max())
    max_r = spread * max(
        0.0, min(cfg.placement_radius_m, PLATTER_RADIUS_M - cfg.edge_margin_m - reach)
    )
    best: tuple[float, NDArray[np.float64]] | None = None
    for _ in range(cfg.placement_tries):
        r = max_r * math.sqrt(rng.random())
        phi = rng.uniform(-math.pi, math.pi)
        xy = np.array([r * math.cos(phi), r * math.sin(phi)])
        base = max((top for poly, top in others if _polygons_overlap(hull + xy, poly)), default=0.0)
        if best is None or base < best[0]:
            best = (base, xy)
        if base == 0.0:
            break
    assert best is not None
    base, xy = best
    return np.array([xy[0], xy[1], base + cfg.drop_gap_m + bottom]), geo.matrix_to_quat(rot)


def _supported_on_turntable(sm: SceneModel, data: mujoco.MjData) -> tuple[bool, str]:
    """Every object rests on the platter, directly or through other objects."""
    model = sm.model
    platter = model.geom(TURNTABLE_GEOM).id
    forbidden = {model.geom(n).id for n in SUPPORT_FREE_GEOMS}
    inst = sm.instance_of_geom
    n = len(sm.object_body_ids)
    touches_platter = np.zeros(n + 1, dtype=bool)
    links: set[tuple[int, int]] = set()
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        i1, i2 = int(inst[g1]), int(inst[g2])
        for a, b, gb in ((i1, i2, g2), (i2, i1, g1)):
            if a > 0 and gb in forbidden:
                return False, f"object {a} touches {model.geom(gb).name}"
            if a > 0 and gb == platter:
                touches_platter[a] = True
            if a > 0 and b > 0:
                links.add((a, b))
    supported = set(np.flatnonzero(touches_platter).tolist())
    grew = True
    while grew:
        grew = False
        for a, b in links:
            if b in supported and a not in supported:
                supported.add(a)
                grew = True
    missing = sorted(set(range(1, n + 1)) - supported)
    if missing:
        return False, f"objects {missing} are not supported by the turntable"
    world_T_tt = sm.turntable_pose(data)
    radius = float(model.geom(TURNTABLE_GEOM).size[0])
    for i, bid in enumerate(sm.object_body_ids):
        local = geo.transform_points(geo.invert_transform(world_T_tt), data.xipos[bid][None])[0]
        if math.hypot(local[0], local[1]) > radius:
            return False, f"object {i + 1} has its centre of mass beyond the turntable edge"
    return True, ""


def settle(sm: SceneModel, data: mujoco.MjData, cfg: SettleConfig) -> tuple[bool, str, float]:
    """Step until every object is at rest; check support and penetration.

    Returns ``(ok, reason, simulated seconds)``.
    """
    model = sm.model
    dt = model.opt.timestep
    need = max(1, round(cfg.rest_time_s / dt))
    calm = 0
    steps = 0
    max_steps = round(cfg.max_sim_time_s / dt)
    dofs = np.concatenate([np.arange(a, a + 6) for a in sm.object_dof_adr])
    lin = dofs.reshape(-1, 6)[:, :3]
    ang = dofs.reshape(-1, 6)[:, 3:]
    while steps < max_steps:
        mujoco.mj_step(model, data)
        steps += 1
        if not np.all(np.isfinite(data.qpos)):
            return False, "simulation became unstable", steps * dt
        v = data.qvel
        if (
            np.linalg.norm(v[lin], axis=1).max() < cfg.rest_linear_speed
            and np.linalg.norm(v[ang], axis=1).max() < cfg.rest_angular_speed
        ):
            calm += 1
            if calm >= need:
                break
        else:
            calm = 0
    else:
        return False, f"objects still moving after {cfg.max_sim_time_s} s", steps * dt
    mujoco.mj_forward(model, data)
    ok, reason = _supported_on_turntable(sm, data)
    if not ok:
        return False, reason, steps * dt
    inst = sm.instance_of_geom
    for c in data.contact[: data.ncon]:
        if (inst[c.geom1] > 0 or inst[c.geom2] > 0) and c.dist < -cfg.max_penetration_m:
            a, b = model.geom(int(c.geom1)).name, model.geom(int(c.geom2)).name
            return False, f"penetration {-c.dist * 1000:.1f} mm between {a} and {b}", steps * dt
    return True, "", steps * dt


def sample_scene(
    seed: int,
    *,
    num_objects: int | None = None,
    names: Sequence[str] | None = None,
    config: SettleConfig | None = None,
) -> Scene:
    """Sample and settle a clutter scene; a pure function of its arguments.

    Args:
      seed: the only source of randomness.
      num_objects: how many objects (3..8 for RED-like scenes; 1..17 allowed);
        drawn uniformly from 3..8 when None.
      names: use exactly these object classes (then ``num_objects`` must match or be None).
      config: drop and rest settings.
    """
    cfg = config or SettleConfig()
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidValueError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    all_names = catalog.OBJECT_NAMES
    if names is not None:
        names = [str(n) for n in names]
        for n in names:
            catalog.spec(n)  # raises UnknownNameError listing the valid names
        if len(set(names)) != len(names):
            raise InvalidValueError(f"object names must be distinct, got {names}")
        if num_objects is not None and num_objects != len(names):
            raise InvalidValueError(f"num_objects={num_objects} does not match {len(names)} names")
        chosen = list(names)
    else:
        if num_objects is None:
            num_objects = int(rng.integers(MIN_OBJECTS, MAX_OBJECTS + 1))
        if not 1 <= num_objects <= len(all_names):
            raise InvalidValueError(
                f"num_objects={num_objects} is out of range; valid: 1..{len(all_names)} (RED: 3..8)"
            )
        chosen = [
            all_names[i]
            for i in sorted(rng.choice(len(all_names), size=num_objects, replace=False))
        ]
    if not chosen:
        raise InvalidValueError("a scene needs at least one object")

    entries = catalog.load_catalog()
    objects: list[PlacedObject] = []
    failures: list[str] = []
    sim_total = 0.0
    for k, name in enumerate(chosen, start=1):
        for attempt in range(1, cfg.max_attempts + 1):
            spread = 1.0 - (attempt - 1) / cfg.max_attempts  # later tries drop nearer the centre
            pos, quat = _drop_pose(
                entries[name], [(entries[o.name], o) for o in objects], rng, cfg, spread
            )
            new = PlacedObject(k, name, catalog.spec(name).class_id, _tuple3(pos), _tuple4(quat))
            sm = build_model(Scene((*objects, new), seed=int(seed)), with_robot=False)
            data = sm.make_data()
            ok, reason, sim_s = settle(sm, data, cfg)
            sim_total += sim_s
            if ok:
                tt_T_world = geo.invert_transform(sm.turntable_pose(data))
                objects = [
                    dataclasses.replace(
                        obj,
                        pos=_tuple3(pose[:3, 3]),
                        quat=_tuple4(geo.matrix_to_quat(pose[:3, :3])),
                    )
                    for obj, pose in zip(
                        (*objects, new),
                        (tt_T_world @ p for p in sm.object_poses_world(data)),
                        strict=True,
                    )
                ]
                break
            failures.append(f"{name} (object {k}, try {attempt}): {reason}")
        else:
            raise SceneError(
                f"could not place {name!r} after {cfg.max_attempts} tries (seed {seed}, objects {chosen}); "
                f"last: {failures[-1]}"
            )
    info = {
        "drops": len(chosen) + len(failures),
        "settle_sim_s": round(sim_total, 4),
        "rejected": failures,
    }
    return Scene(tuple(objects), seed=int(seed), info=info)


def _tuple3(v: NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _tuple4(v: NDArray[np.float64]) -> tuple[float, float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
