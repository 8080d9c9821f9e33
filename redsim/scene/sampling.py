"""Seeded clutter sampling and physical settling.

:func:`sample_scene` draws 3 to 8 distinct classes of the catalog's (RED's range; the 17 RED objects and
any added with ``redsim assets add``), or takes the classes it is given (a class may
repeat with ``allow_repeats``: two of a kind, which RED never holds), and
drops them onto the turntable one at a time, as a person building a clutter would:
each object gets a random pose above the settled ones, physics settles the pile
until it is at rest, and the drop is redone when an object leaves the turntable or
stays in penetration. Everything is a function of the seed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.assets import catalog
from redsim.errors import InvalidValueError, SceneError
from redsim.scene.compose import (
    PLATTER_RADIUS_M,
    SUPPORT_FREE_GEOMS,
    TURNTABLE_GEOM,
    SceneModel,
    build_model,
)
from redsim.scene.data import MAX_OBJECTS, MIN_OBJECTS, PlacedObject, Scene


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
    max_sim_time_s: float = 6.0
    """Give up settling after this much simulated time [s]."""
    rest_time_s: float = 1.0
    """Objects must stay below the speed thresholds for this long [s] (was 0.3 s)."""
    rest_linear_speed: float = 0.0005
    """[m/s] (was 5 mm/s: 7 of 50 scenes then drifted more than 5 mm in 8 s)"""
    rest_angular_speed: float = 0.005
    """[rad/s]"""
    drift_check_s: float = 3.0
    """The finished scene, rebuilt from its saved poses as a trial rebuilds it, is simulated
    this long [s] ... (0: no check)"""
    max_drift_m: float = 0.002
    """... and no object may move more than this on the turntable [m]; else the scene
    does not come to rest and sampling fails (trials resample with derived seeds)."""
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


def _choose_names(
    rng: np.random.Generator,
    num_objects: int | None,
    names: Sequence[str] | None,
    allow_repeats: bool = False,
) -> list[str]:
    """The classes of a new scene: ``names`` checked, or ``num_objects`` drawn from the catalog."""
    all_names = catalog.object_names()
    if names is not None:
        names = [str(n) for n in names]
        for n in names:
            catalog.spec(n)  # raises UnknownNameError listing the valid names
        if len(set(names)) != len(names) and not allow_repeats:
            raise InvalidValueError(
                f"object names must be distinct, got {names} (allow_repeats=True: two of a kind)"
            )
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
    return chosen


def sample_scene(
    seed: int,
    *,
    num_objects: int | None = None,
    names: Sequence[str] | None = None,
    config: SettleConfig | None = None,
    allow_repeats: bool = False,
) -> Scene:
    """Sample and settle a clutter scene; a pure function of its arguments.

    Args:
      seed: the only source of randomness.
      num_objects: how many objects (3..8 for RED-like scenes; 1..17 allowed);
        drawn uniformly from 3..8 when None.
      names: use exactly these object classes (then ``num_objects`` must match or be None).
      config: drop and rest settings.
      allow_repeats: ``names`` may hold a class more than once (each copy is its own
        instance, with its own id and body).
    """
    cfg = config or SettleConfig()
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidValueError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    chosen = _choose_names(rng, num_objects, names, allow_repeats)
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
    sc = Scene(tuple(objects), seed=int(seed), info=info)
    drift = scene_drift(sc, cfg.drift_check_s)
    if drift > cfg.max_drift_m:
        raise SceneError(
            f"seed {seed}, objects {chosen}: the settled scene drifts {drift * 1000:.1f} mm in "
            f"{cfg.drift_check_s:g} s (at most {cfg.max_drift_m * 1000:g} mm); it is not at rest"
        )
    return dataclasses.replace(sc, info={**info, "drift_m": round(drift, 6)})


LAYOUTS: dict[str, SettleConfig] = {
    "drop": SettleConfig(),
    "packed": SettleConfig(upright_probability=1.0, placement_radius_m=0.09, placement_tries=60),
    "pile": SettleConfig(upright_probability=0.0, placement_radius_m=0.035, placement_tries=1),
}
"""Scene layouts: ``drop`` (RED-like clutter: the defaults), ``packed`` (upright, side by
side: footprints are kept apart while any of 60 positions allows) and ``pile`` (lying,
dropped near the centre onto each other). The last two are the declutter layouts."""

SCENE_ATTEMPTS = 8
"""Placement seeds :func:`sample_scene_with_retries` tries before it gives up."""


def sample_scene_with_retries(
    seed: int,
    *,
    names: Sequence[str] | None = None,
    config: SettleConfig | None = None,
    attempts: int = SCENE_ATTEMPTS,
    allow_repeats: bool = False,
) -> Scene:
    """:func:`sample_scene` with ``seed``, then with seeds derived from it (deterministic)
    while the scene cannot be placed or does not come to rest. The scene's
    ``info["placement_attempt"]`` says which attempt succeeded (0: the seed itself)."""
    last: SceneError | None = None
    for attempt in range(attempts):
        s = (
            seed
            if attempt == 0
            else int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0])
        )
        try:
            sc = sample_scene(s, names=names, config=config, allow_repeats=allow_repeats)
        except SceneError as err:
            last = err
            continue
        return dataclasses.replace(sc, info={**sc.info, "placement_attempt": attempt})
    raise SceneError(
        f"no placement of {names or 'the seed objects'} settles after {attempts} seeds; last: {last}"
    )


def scene_drift(scene: Scene, seconds: float) -> float:
    """The largest displacement of an object on the turntable [m] when the scene is
    rebuilt from its poses (zero velocity, no robot) and simulated ``seconds``."""
    if seconds <= 0 or not scene.objects:
        return 0.0
    sm = build_model(scene, with_robot=False)
    data = sm.make_data()
    start = np.array([o.pos for o in scene.objects])
    for _ in range(round(seconds / sm.model.opt.timestep)):
        mujoco.mj_step(sm.model, data)
    tt_T_world = geo.invert_transform(sm.turntable_pose(data))
    now = geo.transform_points(tt_T_world, data.xpos[sm.object_body_ids])
    return float(np.linalg.norm(now - start, axis=1).max())


def _tuple3(v: NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _tuple4(v: NDArray[np.float64]) -> tuple[float, float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
