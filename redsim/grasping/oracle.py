"""The ``oracle`` reference planner: grasps from the known pose and shape of the target.

It reads the simulation (privileged fields of :class:`PlanRequest`): the target's
collision meshes at their current world pose (exactly what the physics touches),
its centre of mass, the other objects and the turntable. It is the benchmark's
ceiling: what a planner that knew the scene exactly would do with this hand.

Hand poses are searched on a 1 cm grid across and along the approach, in three groups
of orientations, the later ones only while the earlier gave fewer than
``enough_grasps`` distinct grasps: top-down (approach straight down, the closing axis
at 12 yaws and square to the object's faces) and from the side (horizontal, from the
robot's side, closing horizontally); side edge pinches (closing vertically or at 45
degrees: a flat object lying on others); tilted approaches (20, 40 and 60 degrees from
the vertical, from four sides, six closing turns each). Each hand is checked with the
one hand model of :mod:`redsim.grasping.hand`:

* the *closing region* (between the pads: pad length along the approach, hand height
  across) holds no other object over the target's extent; each finger opens into the
  gap beside the target, by the clearance or less where a neighbour stands closer
  (at least ``min_clearance_m``);
* the two extreme contacts are antipodal: the mean outward surface normal there is
  within ``friction_cone_deg`` of the closing axis on both sides;
* the open fingers, swept along the approach, reach no object by more than a brush
  (``finger_contact_m``); the hand's body (housing, the wrist camera on one side, the
  wrist link) swept too, with ``body_pad_m`` to spare, touches nothing, checked both
  ways round (``Grasp.flip_checked`` when both are free); fingers and body stay above
  the turntable.

Feasible grasps are scored by normal alignment, by the lever arm of the centre of
mass about the closing axis (gravity torque), and by how much of the pads the
contact covers, and returned best first. ``Grasp.width_m`` is the opening before
closing; ``info`` names the object. The benchmark also checks each of its plans
against the true scene along the arm's whole path (``uses_privileged_information``,
:func:`redsim.control.collision.plan_collision`).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.assets import catalog, robot
from redsim.errors import InvalidValueError
from redsim.grasping.base import PLANNERS, TURN_ABOUT_APPROACH, Grasp, PlanRequest, PlanResult
from redsim.grasping.hand import hand_model
from redsim.scene import TURNTABLE_GEOM, TURNTABLE_SITE

FloatArray = NDArray[np.float64]

# robot base position is looked up by name; side grasps approach from its side
_ROBOT_BASE_BODY = robot.ROBOT_ROOT_BODY


@dataclasses.dataclass(frozen=True)
class OracleSettings:
    """Search and scoring settings of the oracle planner."""

    point_spacing_m: float = 0.004
    """Mean spacing of the surface samples on the collision meshes [m] ..."""
    min_points: int = 3000
    """... finer on small objects, so that each has at least this many samples."""
    sample_seed: int | None = 0
    """Seed of the surface samples. The oracle is a function of the scene: with a fixed
    seed the trial's executed plan and the feasibility check of the achievable targets
    (:func:`redsim.episode.grasp.oracle_can_grasp`) see the same grasps. None: the
    request's seed."""
    top_yaws: int = 12
    """Closing-axis yaws tried for top-down grasps (over 180 deg), besides the object's axes."""
    side_angles_deg: tuple[float, ...] = (0.0, -25.0, 25.0, -50.0, 50.0)
    """Side approaches, relative to the direction from the robot base to the object [deg]."""
    tilt_deg: tuple[float, ...] = (20.0, 40.0, 60.0)
    """Tilted approaches: angles of the approach from the vertical [deg] ..."""
    tilt_azimuths_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    """... from these directions around the object, relative to the robot's [deg] (the
    executor turns the turntable, so any side can face the robot) ..."""
    tilt_yaws: int = 6
    """... with this many closing-axis turns about the approach (over 180 deg)."""
    pinch_side: bool = True
    """Also side approaches that close vertically or at 45 deg (edge pinches of flat
    objects lying on others)."""
    grid_step_m: float = 0.01
    """Spacing of the hand positions tried across and along the approach [m]."""
    clearance_m: float = 0.01
    """Free space between each open pad and the object [m]; the opening is width + 2x."""
    min_clearance_m: float = 0.004
    """Smallest clearance accepted when the object is close to the maximum opening [m]."""
    friction_cone_deg: float = 35.0
    """Largest angle between a contact's surface normal and the closing axis [deg]."""
    contact_band_m: float = 0.0015
    """Surface samples this close to an extreme along the closing axis form its contact [m]."""
    min_aligned_fraction: float = 0.6
    """Share of a contact's samples that must lie within the friction cone."""
    min_contact_span_m: float = 0.002
    """Both contacts must have aligned surface over at least this length along the
    approach (a pad bearing on a sliver of a rim squeezes the object out) [m]."""
    torque_scale_nm: float = 0.5
    """Gravity torque about the closing axis that zeroes the torque term of the score [Nm]."""
    fingertip_clearance_m: float = 0.0015
    """Lowest point of the fingers above the turntable top [m]."""
    body_pad_m: float = 0.004
    """Clearance kept between the hand's body (housing, wrist camera, wrist link), swept
    along the approach, and every object [m] (about the surface samples' spacing)."""
    finger_contact_m: float = 0.002
    """How far another object's surface may reach into an open finger's swept volume [m]:
    a brush, which the protocol allows, instead of no contact at all."""
    max_grasps: int = 20
    """Grasps returned at most."""
    enough_grasps: int = 8
    """The pinch and tilted approaches are searched only while fewer distinct grasps than
    this were found (they cost five times the first group's time)."""
    side_bonus: float = 0.0
    """Score added to side grasps (negative prefers top-down)."""

    def __post_init__(self) -> None:
        if not (self.point_spacing_m > 0 and self.grid_step_m > 0 and self.clearance_m >= 0):
            raise InvalidValueError("OracleSettings: spacings must be positive")
        if self.top_yaws < 1 or self.max_grasps < 1:
            raise InvalidValueError("OracleSettings: top_yaws and max_grasps must be >= 1")


@dataclasses.dataclass
class _Cloud:
    points: FloatArray  # (N, 3) world
    normals: FloatArray  # (N, 3) outward unit normals (face normals; 0 at mesh vertices)
    owner: NDArray[np.int64]  # (N,) instance id


def _sample_geom(
    model: mujoco.MjModel, data: mujoco.MjData, geom: int, spacing: float, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Area-uniform samples (and outward normals) on a convex mesh geom, in the world."""
    mid = int(model.geom_dataid[geom])
    v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
    f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
    verts = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float64)
    faces = np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int64)
    tri = verts[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normals = cross / np.maximum(2 * area, 1e-15)[:, None]
    centre = verts.mean(axis=0)
    flip = np.einsum("ij,ij->i", normals, tri.mean(axis=1) - centre) < 0  # convex: outward
    normals[flip] *= -1
    count = max(1, round(float(area.sum()) / spacing**2))
    pick = rng.choice(len(faces), size=count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    swap = u + v > 1
    u[swap], v[swap] = 1 - u[swap], 1 - v[swap]
    t = tri[pick]
    local = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    local = np.concatenate([local, verts])
    # the vertices (corners and edges) bound the extents but have no normal
    nrm = np.concatenate([normals[pick], np.zeros_like(verts)])
    rot = data.geom_xmat[geom].reshape(3, 3)
    return local @ rot.T + data.geom_xpos[geom], nrm @ rot.T


def _mesh_area(model: mujoco.MjModel, geom: int) -> float:
    mid = int(model.geom_dataid[geom])
    v0, f0 = int(model.mesh_vertadr[mid]), int(model.mesh_faceadr[mid])
    faces = model.mesh_face[f0 : f0 + int(model.mesh_facenum[mid])]
    tri = np.asarray(model.mesh_vert[v0 : v0 + int(model.mesh_vertnum[mid])], dtype=np.float64)[
        faces
    ]
    return float(
        0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )


def object_cloud(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    instance_of_geom: NDArray[np.int64],
    spacing_m: float,
    seed: int,
    min_points: int = 0,
) -> _Cloud:
    """Surface samples of every object's collision meshes at the current poses.

    The spacing is ``spacing_m``, finer for small objects so that each gets at least
    ``min_points`` samples.
    """
    rng = np.random.default_rng(seed)
    geoms = [
        int(g)
        for g in np.flatnonzero(instance_of_geom > 0)
        if (model.geom_contype[g] or model.geom_conaffinity[g])  # not a visual geom
        and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    ]
    area: dict[int, float] = {}
    for g in geoms:
        area[int(instance_of_geom[g])] = area.get(int(instance_of_geom[g]), 0.0) + _mesh_area(
            model, g
        )
    pts, nrms, owners = [], [], []
    for g in geoms:
        inst = int(instance_of_geom[g])
        spacing = spacing_m
        if min_points > 0:
            spacing = min(spacing_m, math.sqrt(area[inst] / min_points))
        p, n = _sample_geom(model, data, g, spacing, rng)
        pts.append(p)
        nrms.append(n)
        owners.append(np.full(len(p), inst, dtype=np.int64))
    if not pts:
        return _Cloud(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64))
    return _Cloud(np.concatenate(pts), np.concatenate(nrms), np.concatenate(owners))


@dataclasses.dataclass(frozen=True)
class _Target:
    """The target and its surroundings, as the search sees them (world frame)."""

    instance: int
    name: str
    cloud: _Cloud
    mine: NDArray[np.bool_]
    """Which cloud points are the target's."""
    com: FloatArray
    body_R: FloatArray
    weight_n: float
    top_z: float
    """Height of the turntable top [m]."""
    tt_centre: FloatArray
    tt_radius: float
    robot_base: FloatArray


@dataclasses.dataclass(frozen=True)
class _Slice:
    """The cloud points that matter for hands at one (across, approach) grid position, in the
    hand frame at the COM (x across, y closing, z approach)."""

    xc: float
    zc: float
    q: FloatArray
    normals: FloatArray
    target: NDArray[np.bool_]
    face: NDArray[np.bool_]
    in_slab: NDArray[np.bool_]
    """Within the hand's height across."""

    def region(self, pad_half_m: float) -> NDArray[np.bool_]:
        """Points in the closing region along the approach (the pads' length)."""
        return self.in_slab & (self.q[:, 2] - self.zc >= -pad_half_m)


@PLANNERS.register
class OraclePlanner:
    """Reference grasps from privileged object pose and geometry (see module docstring)."""

    name = "oracle"
    uses_privileged_information = True
    """It reads the simulation; its plans are also checked against the true scene."""

    def __init__(self, settings: OracleSettings | None = None, **kwargs: Any) -> None:
        if kwargs:
            settings = dataclasses.replace(settings or OracleSettings(), **kwargs)
        self.settings = settings or OracleSettings()
        g = robot.gripper_geometry()
        self.hand = g
        # the pads are centred on the tcp along the approach, tcp_to_fingertip either side
        self.pad_half_m = g.tcp_to_fingertip_m
        self.finger_root_m = g.hand_depth_m - g.tcp_to_fingertip_m  # behind the tcp
        self.half_height_m = g.hand_height_m / 2
        # the hand's body behind the fingers: housing, wrist camera (on -x), wrist link
        self.body_boxes = hand_model().body_boxes
        pad = self.settings.body_pad_m
        self.body_reach_x_m = max(max(-b.lo[0], b.hi[0]) for b in self.body_boxes) + pad

    # ------------------------------------------------------------------ public

    def plan(self, request: PlanRequest) -> PlanResult:
        t0 = time.perf_counter()
        tgt = self._target(request)
        if tgt is None:
            return PlanResult([], reason="the target has no collision mesh", seconds=0.0)
        found: list[tuple[float, Grasp]] = []
        why: collections.Counter[str] = collections.Counter()
        grasps: list[Grasp] = []
        for group in self._frames(tgt):
            for kind, rot in group:
                found.extend(self._search(kind, rot, tgt, why))
            found.sort(key=lambda sg: -sg[0])
            grasps = _dedupe([g for _, g in found], self.settings.max_grasps)
            if len(grasps) >= self.settings.enough_grasps:
                break  # the wider grasp space is searched only where the first one is thin
        name = tgt.name
        entry = catalog.load_catalog().get(name) if name in catalog.object_names() else None
        for g in grasps:
            g.info.update(object=name)
            if entry is not None:
                g.info.update(catalog_graspable_width_m=entry.graspable_width_m)
        reason = None if grasps else f"no feasible grasp of {name} from above or the side"
        return PlanResult(
            grasps,
            reason=reason,
            seconds=time.perf_counter() - t0,
            info={
                "planner": "oracle",
                "object": name,
                "instance": int(tgt.instance),
                "points": int(tgt.mine.sum()),
                "candidates": len(found),
                "rejected": dict(sorted(why.items())),
            },
        )

    def _target(self, request: PlanRequest) -> _Target | None:
        """What the search needs to know of the target and its surroundings (None: it has
        no collision mesh); bad privileged fields raise :class:`InvalidValueError`."""
        sm, data, target = request.scene_model, request.data, request.target_instance
        if sm is None or data is None or target is None:
            raise InvalidValueError(
                "the oracle planner needs the privileged scene_model, data and target_instance"
            )
        n = len(sm.object_body_ids)
        if not (isinstance(target, int | np.integer) and 1 <= target <= n):
            raise InvalidValueError(f"target instance {target!r} does not exist; valid: 1..{n}")
        s = self.settings
        model = sm.model
        seed = request.seed if s.sample_seed is None else s.sample_seed
        cloud = object_cloud(
            model, data, sm.instance_of_geom, s.point_spacing_m, seed, s.min_points
        )
        mine = cloud.owner == target
        if not np.any(mine):
            return None
        body = int(sm.object_body_ids[target - 1])
        return _Target(
            instance=int(target),
            name=sm.scene.objects[target - 1].name
            if sm.scene is not None
            else f"instance {target}",
            cloud=cloud,
            mine=mine,
            com=data.xipos[body].copy(),
            body_R=data.xmat[body].reshape(3, 3).copy(),
            weight_n=float(model.body_subtreemass[body]) * float(np.linalg.norm(model.opt.gravity)),
            top_z=float(data.site(TURNTABLE_SITE).xpos[2]),
            tt_centre=data.site(TURNTABLE_SITE).xpos[:2].copy(),
            tt_radius=float(model.geom(TURNTABLE_GEOM).size[0]),
            robot_base=data.xpos[model.body(_ROBOT_BASE_BODY).id].copy(),
        )

    def _frames(self, tgt: _Target) -> list[list[tuple[str, FloatArray]]]:
        """Hand orientations to search, in three groups searched in turn: top-down at many
        closing yaws and from the side closing horizontally; side edge pinches (closing
        vertically or at 45 deg); tilted approaches."""
        s = self.settings
        # closing-axis yaws: a uniform fan plus the object's own horizontal axes (a box
        # that barely fits the hand only fits square to its faces)
        yaws = [math.pi * k / s.top_yaws for k in range(s.top_yaws)]
        for axis in tgt.body_R.T:
            if math.hypot(axis[0], axis[1]) > 0.5:
                yaws.append(math.atan2(axis[1], axis[0]) % math.pi)
        frames: list[tuple[str, FloatArray]] = []
        pinches: list[tuple[str, FloatArray]] = []
        tilted: list[tuple[str, FloatArray]] = []
        for psi in _distinct_angles(yaws, math.pi):
            y = np.array([math.cos(psi), math.sin(psi), 0.0])
            z = np.array([0.0, 0.0, -1.0])
            frames.append(("top", np.stack([np.cross(y, z), y, z], axis=1)))
        toward = tgt.com[:2] - tgt.robot_base[:2]
        alpha0 = math.atan2(toward[1], toward[0])
        approaches = [alpha0 + math.radians(d) for d in s.side_angles_deg]
        limit = math.radians(max(abs(d) for d in s.side_angles_deg))
        for axis in tgt.body_R.T:  # approaches that close square to the object's faces
            if math.hypot(axis[0], axis[1]) > 0.5:
                for a in (math.atan2(axis[1], axis[0]) + math.pi / 2 * k for k in range(4)):
                    if abs((a - alpha0 + math.pi) % (2 * math.pi) - math.pi) <= limit:
                        approaches.append(a)
        for a in _distinct_angles(approaches, 2 * math.pi):
            z = np.array([math.cos(a), math.sin(a), 0.0])
            frames.append(("side", _frame(z, a, 0.0)))  # closing horizontally
            if s.pinch_side:  # closing vertically or at 45 deg: an edge pinch
                pinches += [
                    ("side", _frame(z, a, c)) for c in (math.pi / 2, math.pi / 4, -math.pi / 4)
                ]
        for theta in s.tilt_deg:
            t = math.radians(theta)
            for d in s.tilt_azimuths_deg:
                a = alpha0 + math.radians(d)
                z = np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), -math.cos(t)])
                for k in range(s.tilt_yaws):
                    tilted.append(("tilted", _frame(z, a, math.pi * k / s.tilt_yaws)))
        return [frames, pinches, tilted]

    # ------------------------------------------------------------------ search

    def _search(
        self, kind: str, rot: FloatArray, tgt: _Target, why: collections.Counter[str]
    ) -> list[tuple[float, Grasp]]:
        """Every feasible hand of one orientation, on a grid across and along the approach."""
        s = self.settings
        cloud, mine = tgt.cloud, tgt.mine
        p = (cloud.points - tgt.com) @ rot  # frame axes at the COM: x across, y closing, z approach
        nrm = cloud.normals @ rot
        pt = p[mine]
        face = np.any(cloud.normals != 0.0, axis=1)
        out: list[tuple[float, Grasp]] = []
        xs = _grid(pt[:, 0].min(), pt[:, 0].max(), s.grid_step_m)
        z_first = pt[:, 2].min() - self.pad_half_m + 0.002  # pads overlap the object by 2 mm
        zs = _grid(z_first, pt[:, 2].max(), s.grid_step_m)
        if kind == "top":
            # also the deepest top-down grasp: fingertips just above the turntable
            deepest = tgt.com[2] - tgt.top_z - s.fingertip_clearance_m - self.pad_half_m - 5e-4
            if deepest >= z_first:
                zs = np.append(zs[zs < deepest], deepest)
        hh, pad = self.half_height_m, self.pad_half_m
        # only points the hand can reach anywhere on this grid can matter: across and along
        # the closing axis within the body's reach of the target, not ahead of the fingertips
        reach_y = self.hand.max_aperture_m / 2 + self.hand.finger_width_m + self.body_reach_x_m
        lo, hi = pt.min(axis=0), pt.max(axis=0)
        window = (
            (p[:, 0] >= lo[0] - self.body_reach_x_m)
            & (p[:, 0] <= hi[0] + self.body_reach_x_m)
            & (p[:, 1] >= lo[1] - reach_y)
            & (p[:, 1] <= hi[1] + reach_y)
            & (p[:, 2] <= zs.max() + pad)
        )
        p, nrm, mine, face = p[window], nrm[window], mine[window], face[window]
        for xc in xs:
            # only points within the body's reach across this slab can matter, sorted along
            # the approach: the points on the hand's side of the fingertips are a prefix
            near = np.flatnonzero(np.abs(p[:, 0] - xc) <= self.body_reach_x_m)
            near = near[np.argsort(p[near, 2], kind="stable")]
            pp, nn, mm, ff = p[near], nrm[near], mine[near], face[near]
            in_slab = np.abs(pp[:, 0] - xc) <= hh
            for zc in zs:
                k = int(np.searchsorted(pp[:, 2], zc + pad, side="right"))
                sl = _Slice(
                    xc=float(xc),
                    zc=float(zc),
                    q=pp[:k],
                    normals=nn[:k],
                    target=mm[:k],
                    face=ff[:k],
                    in_slab=in_slab[:k],
                )
                # candidate centre: the target's points in the region, near the COM line
                reg_t = sl.region(pad) & sl.target
                if not np.any(reg_t):
                    continue
                # the part of the object the open hand can enclose around y = 0 (COM line)
                for yc in _centres(sl.q[reg_t, 1], self.hand.max_aperture_m):
                    sel = reg_t & (np.abs(sl.q[:, 1] - yc) <= self.hand.max_aperture_m / 2)
                    if np.any(sel):
                        hand = self._hand(kind, rot, tgt, sl, sel, why)
                        if hand is not None:
                            out.append(hand)
        return out

    def _hand(
        self,
        kind: str,
        rot: FloatArray,
        tgt: _Target,
        sl: _Slice,
        sel: NDArray[np.bool_],
        why: collections.Counter[str],
    ) -> tuple[float, Grasp] | None:
        """The hand closing on the target points ``sel`` of one slice, scored; None (and the
        reason counted in ``why``) when a check fails."""
        s = self.settings
        max_open, fw = self.hand.max_aperture_m, self.hand.finger_width_m
        hh, pad = self.half_height_m, self.pad_half_m
        qq, qm, qs = sl.q, sl.target, sl.in_slab
        region = sl.region(pad)
        y_lo, y_hi = float(qq[sel, 1].min()), float(qq[sel, 1].max())
        width = y_hi - y_lo
        if width > max_open - 2 * s.min_clearance_m:
            why["too_wide"] += 1
            return None
        # nothing but target points between the pads over the target's extent ...
        if np.any(region & ~qm & (qq[:, 1] >= y_lo) & (qq[:, 1] <= y_hi)):
            why["other_object_between"] += 1
            return None
        # ... and each finger placed in the gap beside it: the opening on each side is the
        # clearance, or less where a neighbour stands closer (down to min_clearance_m)
        tol = s.finger_contact_m
        gaps = self._side_gaps(qq[qs & ~qm, 1], y_lo, y_hi)
        clears = [min(s.clearance_m, g - fw + tol) for g in gaps]
        room = max_open - width
        if sum(clears) > room:
            clears = [c * room / sum(clears) for c in clears]
        if min(clears) < s.min_clearance_m:
            why["other_object_between"] += 1
            return None
        c_lo, c_hi = clears
        yc2 = 0.5 * (y_lo - c_lo + y_hi + c_hi)
        half_open = 0.5 * (width + c_lo + c_hi)
        rel_y = qq[:, 1] - yc2
        # the open fingers, swept along the approach, reach no object by more than a brush
        finger_y = (np.abs(rel_y) > half_open + tol) & (np.abs(rel_y) <= half_open + fw - tol)
        if np.any(qs & finger_y):
            why["finger_collision"] += 1
            return None
        # the body behind the fingers (housing, camera, wrist), swept too, each way round
        free = [self._body_free(sl, yc2, turned) for turned in (False, True)]
        if not any(free):
            why["body_collision"] += 1
            return None
        align, ok_hi, ok_lo = self._antipodal(sl, sel, y_lo, y_hi)
        if align < s.min_aligned_fraction:
            why["not_antipodal"] += 1
            return None
        origin = tgt.com + rot @ np.array([sl.xc, yc2, sl.zc])
        pose = geo.make_transform(rot, origin)
        turns = [pose, pose @ TURN_ABOUT_APPROACH]
        free = [
            ok and self._above_turntable(t, half_open, tgt.top_z, tgt.tt_centre, tgt.tt_radius)
            for ok, t in zip(free, turns, strict=True)
        ]
        if not any(free):
            why["hits_turntable"] += 1
            return None
        pose = turns[0] if free[0] else turns[1]
        # score: alignment, gravity torque about the closing axis, and the length of the
        # well-aligned contact along the pads
        lever = abs(float(np.dot(tgt.com - origin, np.cross([0.0, 0.0, 1.0], rot[:, 1]))))
        torque = tgt.weight_n * lever
        span = min(_span(qq[ok_hi, 2]), _span(qq[ok_lo, 2]))
        if span < s.min_contact_span_m:
            why["contact_too_short"] += 1
            return None
        # ... and across the pads: a contact on a sliver of the pad's width (a lip, an
        # edge) lets the object twist out
        width_span = min(_span(qq[ok_hi, 0]), _span(qq[ok_lo, 0]))
        cover = min(span / (2 * pad), 1.0)
        cover_x = min(width_span / (2 * hh), 1.0)
        score = (
            0.3 * align
            + 0.3 * (1.0 - min(torque / s.torque_scale_nm, 1.0))
            + 0.2 * cover
            + 0.2 * cover_x
            + (s.side_bonus if kind == "side" else 0.0)
        )
        grasp = Grasp(
            pose,
            width_m=float(min(max_open, 2 * half_open)),
            score=float(np.clip(score, 0.0, 1.0)),
            info={
                "planner": "oracle",
                "instance": int(tgt.instance),
                "kind": kind,
                "object_width_m": round(width, 5),
                "lever_m": round(lever, 5),
            },
            flip_checked=all(free),
        )
        return score, grasp

    @staticmethod
    def _side_gaps(others_y: FloatArray, y_lo: float, y_hi: float) -> tuple[float, float]:
        """Free space along the closing axis below ``y_lo`` and above ``y_hi`` before the
        nearest of ``others_y`` (other objects' points across the fingers' slab) [m]."""
        below = others_y[others_y < y_lo]
        above = others_y[others_y > y_hi]
        return (
            y_lo - float(below.max()) if len(below) else math.inf,
            float(above.min()) - y_hi if len(above) else math.inf,
        )

    def _body_free(self, sl: _Slice, yc: float, turned: bool) -> bool:
        """No object point inside the hand's body boxes, grown by ``body_pad_m`` and swept
        back along the approach, for the hand at (``sl.xc``, ``yc``, ``sl.zc``) (turned 180
        deg about the approach: the camera on the other side)."""
        pad = self.settings.body_pad_m
        sign = -1.0 if turned else 1.0
        x = sign * (sl.q[:, 0] - sl.xc)
        y = sign * (sl.q[:, 1] - yc)
        dz = sl.q[:, 2] - sl.zc
        for b in self.body_boxes:
            inside = (
                (x >= b.lo[0] - pad)
                & (x <= b.hi[0] + pad)
                & (y >= b.lo[1] - pad)
                & (y <= b.hi[1] + pad)
                & (dz <= b.hi[2] + pad)
            )
            if inside.any():
                return False
        return True

    def _antipodal(
        self, sl: _Slice, sel: NDArray[np.bool_], y_lo: float, y_hi: float
    ) -> tuple[float, NDArray[np.bool_], NDArray[np.bool_]]:
        """Antipodal contacts: the face samples near each extreme of ``sel`` along the
        closing axis whose normals lie within the friction cone. Returns the smaller of the
        two sides' aligned fractions and the aligned samples of each side."""
        s = self.settings
        cos_cone = math.cos(math.radians(s.friction_cone_deg))
        qq, qf = sl.q, sl.face
        hi = sel & qf & (qq[:, 1] >= y_hi - s.contact_band_m)
        lo = sel & qf & (qq[:, 1] <= y_lo + s.contact_band_m)
        ok_hi = hi.copy()
        ok_hi[hi] = sl.normals[hi, 1] >= cos_cone
        ok_lo = lo.copy()
        ok_lo[lo] = -sl.normals[lo, 1] >= cos_cone
        n_hi, n_lo = int(hi.sum()), int(lo.sum())
        f_hi = ok_hi.sum() / n_hi if n_hi else 0.0
        f_lo = ok_lo.sum() / n_lo if n_lo else 0.0
        return float(min(f_hi, f_lo)), ok_hi, ok_lo

    def _above_turntable(
        self,
        pose: FloatArray,
        half_open: float,
        top_z: float,
        tt_centre: FloatArray,
        tt_radius: float,
    ) -> bool:
        """The open fingers and the hand's body behind them stay above the turntable top
        (or off it)."""
        g = self.hand
        ys = (half_open + g.finger_width_m, -half_open - g.finger_width_m, half_open, -half_open)
        fingers = [
            [x, y, z]
            for x in (-self.half_height_m, self.half_height_m)
            for y in ys
            for z in (-self.finger_root_m, self.pad_half_m)
        ]
        body = [
            [x, y, z]
            for b in self.body_boxes
            for x in (b.lo[0], b.hi[0])
            for y in (b.lo[1], b.hi[1])
            for z in (b.lo[2], b.hi[2])
        ]
        for corners, clearance in (
            (fingers, self.settings.fingertip_clearance_m),
            (body, 0.005),
        ):
            world = np.asarray(corners) @ pose[:3, :3].T + pose[:3, 3]
            over = np.linalg.norm(world[:, :2] - tt_centre, axis=1) <= tt_radius + 0.01
            if np.any(over) and world[over, 2].min() < top_z + clearance:
                return False
        return True


def _frame(z: FloatArray, azimuth: float, turn: float) -> FloatArray:
    """Hand axes (columns x, y = closing, z = approach) for approach ``z`` coming from
    ``azimuth``, the closing axis turned by ``turn`` from the horizontal [rad]."""
    u = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])  # horizontal, across z
    v = np.cross(z, u)
    y = math.cos(turn) * u + math.sin(turn) * v
    return np.stack([np.cross(y, z), y, z], axis=1)


def _distinct_angles(angles: list[float], period: float, tol: float = 0.02) -> list[float]:
    """The angles (mod ``period``) without near-duplicates, in first-seen order [rad]."""
    kept: list[float] = []
    for a in angles:
        a %= period
        if all(abs((a - b + period / 2) % period - period / 2) > tol for b in kept):
            kept.append(a)
    return kept


def _grid(lo: float, hi: float, step: float) -> FloatArray:
    mid = 0.5 * (lo + hi)
    half = max(0.0, 0.5 * (hi - lo))
    k = math.floor(half / step)
    return np.asarray(mid + step * np.arange(-k, k + 1), dtype=np.float64)


def _centres(ys: FloatArray, max_open: float) -> list[float]:
    """Closing-axis centres worth trying: the COM line (0) and the two ends of the extent."""
    lo, hi = float(ys.min()), float(ys.max())
    if hi - lo <= max_open:
        return [0.5 * (lo + hi)]
    half = max_open / 2
    return [lo + half - 0.002, 0.0, hi - half + 0.002]


def _span(values: FloatArray) -> float:
    return float(values.max() - values.min()) if len(values) else 0.0


def _dedupe(grasps: list[Grasp], limit: int) -> list[Grasp]:
    """Drop grasps within 8 mm and 10 deg of a better one; keep at most ``limit``, of which
    at most three quarters of one kind (top or side) while the other kind has more."""
    kept: list[Grasp] = []
    per_kind = max(1, math.ceil(0.75 * limit))
    kinds = collections.Counter(g.info.get("kind") for g in grasps)
    taken: collections.Counter[Any] = collections.Counter()
    for g in grasps:
        kind = g.info.get("kind")
        others = sum(v - taken[k] for k, v in kinds.items() if k != kind)
        if taken[kind] >= per_kind and others > 0:
            continue
        close = False
        for k in kept:
            if np.linalg.norm(g.world_T_tcp[:3, 3] - k.world_T_tcp[:3, 3]) < 0.008:
                rel = k.world_T_tcp[:3, :3].T @ g.world_T_tcp[:3, :3]
                cos = (np.trace(rel) - 1) / 2
                # the hand is symmetric under a half turn about the approach axis
                rel_f = k.world_T_tcp[:3, :3].T @ (
                    g.world_T_tcp[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
                )
                cos_f = (np.trace(rel_f) - 1) / 2
                if max(cos, cos_f) > math.cos(math.radians(10)):
                    close = True
                    break
        if not close:
            kept.append(g)
            taken[kind] += 1
            if len(kept) >= limit:
                break
    kept.sort(key=lambda g: -g.score)
    return kept
