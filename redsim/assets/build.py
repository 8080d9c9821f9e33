"""Build the object assets: visual mesh, convex collision parts, MJCF, catalog.

``build_objects`` turns each :class:`~redsim.assets.catalog.ObjectSpec` into
``assets/objects/<name>/`` holding ``visual.obj``, ``collision_00.obj`` ... and a
standalone ``object.xml``, and records the result in ``catalog.json``. The build
is deterministic: meshes come from :mod:`redsim.assets.shapes` (pure numpy),
CoACD runs with a fixed seed (its output was found identical with 1 and 2 OpenMP
threads and across processes), every float is written rounded to a fixed number
of decimals, and no timestamps or absolute paths are written. Rerunning the
build reproduces the committed files byte for byte (``tests/test_objects.py``).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from tqdm import tqdm

from redsim import paths
from redsim.assets import shapes
from redsim.assets.catalog import (
    CATALOG_FILE,
    CATALOG_FORMAT_VERSION,
    OBJECT_NAMES,
    ObjectSpec,
    spec,
)
from redsim.errors import AssetError

COORD_DECIMALS = 6
"""Decimals of every vertex coordinate written [m] (1 micrometre)."""

COACD_THRESHOLD = 0.05
"""CoACD concavity threshold (relative to the normalised mesh)."""

COACD_MAX_HULLS = 24
"""Default cap on CoACD parts per object (scene speed); ``ObjectSpec.max_collision_parts``."""

COACD_MAX_HULL_VERTICES = 48
"""CoACD decimates each part's hull to at most this many vertices."""

HULL_MAX_VERTICES = 100
"""A collision hull keeps at most this many vertices (greedy, see ``_simplify_hull``)."""

FIDELITY_SAMPLES = 200
"""Surface samples per collision part for :func:`collision_fidelity`."""

HULL_TOLERANCE_M = 0.0002
"""Hull simplification stops once no dropped vertex is farther outside than this [m]."""

CONVEX_COMPONENT_RATIO = 1.01
"""A connected component whose hull volume is within this ratio of its own is one part."""

BUILDER_INFO: dict[str, Any] = {
    "coacd_threshold": COACD_THRESHOLD,
    "coacd_max_ch_vertex": COACD_MAX_HULL_VERTICES,
    "coacd_preprocess_mode": "off",
    "hull_max_vertices": HULL_MAX_VERTICES,
    "hull_tolerance_m": HULL_TOLERANCE_M,
    "coord_decimals": COORD_DECIMALS,
}


@dataclass(frozen=True)
class BuiltObject:
    """In-memory result of building one object (before writing)."""

    spec: ObjectSpec
    visual: trimesh.Trimesh
    parts: tuple[trimesh.Trimesh, ...]
    files: dict[str, str]
    """File name -> text content, for the object's folder."""
    entry: dict[str, Any]
    """The ``catalog.json`` record."""


# --------------------------------------------------------------------------------------
# Deterministic text output
# --------------------------------------------------------------------------------------


# Stiffer-than-default contact impedance (MuJoCo: 0.9 0.95 0.001): resting objects creep
# about 5x less down a pile (benchmarks: 3.9 -> 0.9 mm in 15 s) and the solver converges
# faster; scene.xml's table and platter use the same.
CONTACT_SOLIMP = "0.95 0.99 0.001"


def _round(x: np.ndarray) -> np.ndarray:
    out = np.round(np.asarray(x, dtype=np.float64), COORD_DECIMALS)
    return out + 0.0  # adding 0.0 turns -0.0 into 0.0


def obj_text(mesh: trimesh.Trimesh, comment: str) -> str:
    """Wavefront OBJ of ``mesh``: fixed '%.6f' vertices, 1-based faces, no timestamps."""
    lines = [f"# {comment}", f"# {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, metres"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    return "\n".join(lines) + "\n"


def _num(x: float, digits: int = 6) -> str:
    """A float rounded to ``digits`` decimals, shortest text, no negative zero."""
    v = round(float(x), digits)
    if v == 0.0:
        return "0"
    text = f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return text


def _sci(x: float) -> str:
    """A float with 7 significant digits in scientific notation (inertia)."""
    if x == 0.0:
        return "0"
    return f"{x:.6e}"


def _vec(values: Sequence[float], digits: int = 6) -> str:
    return " ".join(_num(v, digits) for v in values)


# --------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------


def _rounded_mesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(_round(vertices), np.asarray(faces, dtype=np.int64), process=False)


def _simplify_hull(points: np.ndarray, max_vertices: int, tol: float) -> np.ndarray:
    """Greedy hull simplification: keep the hull vertices farthest outside the kept hull.

    Starts from the extreme points along each axis and adds, one at a time, the
    vertex farthest outside the hull of those kept, until none is more than
    ``tol`` [m] outside or ``max_vertices`` are kept. Deterministic (first index on ties).
    """
    cand = np.asarray(trimesh.convex.convex_hull(points).vertices)
    if len(cand) <= max_vertices:
        return cand
    keep = sorted({int(f(cand[:, a])) for a in range(3) for f in (np.argmin, np.argmax)})
    while len(keep) < max_vertices:
        hull = trimesh.convex.convex_hull(cand[keep])
        normals = np.asarray(hull.face_normals)
        offsets = np.einsum("ij,ij->i", normals, np.asarray(hull.triangles)[:, 0])
        outside = (cand @ normals.T - offsets).max(axis=1)
        k = int(np.argmax(outside))
        if outside[k] <= tol:
            break
        keep.append(k)
    return cand[sorted(keep)]


def convex_part(points: np.ndarray, max_vertices: int | None = None) -> trimesh.Trimesh:
    """Convex hull of ``points`` rounded to the written precision; checked convex + closed."""
    pts = np.unique(_round(points), axis=0)
    hull = trimesh.convex.convex_hull(pts)
    if max_vertices is not None and len(hull.vertices) > max_vertices:
        hull = trimesh.convex.convex_hull(_simplify_hull(pts, max_vertices, HULL_TOLERANCE_M))
    part = _rounded_mesh(hull.vertices, hull.faces)
    if not (part.is_watertight and part.is_convex and part.volume > 0):
        raise AssetError("a collision part is not a closed convex volume")
    return part


def _coacd_parts(mesh: trimesh.Trimesh, seed: int, max_parts: int) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    result = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=COACD_THRESHOLD,
        max_convex_hull=max_parts,
        preprocess_mode="off",
        decimate=True,
        max_ch_vertex=COACD_MAX_HULL_VERTICES,
        seed=seed,
    )
    return [np.asarray(v, dtype=np.float64) for v, _ in result]


def collision_parts(
    visual: trimesh.Trimesh, method: str, seed: int, max_parts: int = COACD_MAX_HULLS
) -> tuple[trimesh.Trimesh, ...]:
    """Convex collision parts of a visual mesh, in a deterministic order.

    ``"convex_hull"``: one hull of the whole mesh. ``"coacd"``: each connected
    component that is convex (hull within :data:`CONVEX_COMPONENT_RATIO`) is one
    hull, the others go through CoACD. Parts are sorted by centroid (z, y, x).
    """
    if method == "convex_hull":
        return (convex_part(visual.vertices, HULL_MAX_VERTICES),)
    if method != "coacd":
        raise AssetError(f"unknown collision method {method!r}; valid: coacd, convex_hull")
    clouds: list[np.ndarray] = []
    for comp in _components(visual):
        if comp.convex_hull.volume <= CONVEX_COMPONENT_RATIO * comp.volume:
            clouds.append(np.asarray(comp.vertices))
        else:
            clouds.extend(_coacd_parts(comp, seed, max_parts))
    parts = [convex_part(c, HULL_MAX_VERTICES) for c in clouds]
    keys = [tuple(np.round(p.vertices.mean(axis=0)[::-1], 6)) for p in parts]
    return tuple(p for _, p in sorted(zip(keys, parts, strict=True), key=lambda kp: kp[0]))


def _components(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Connected components (by shared vertices), ordered by their lowest vertex index."""
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(mesh.faces))
    comps = []
    for lab in sorted(set(labels.tolist()), key=lambda lab: int(np.argmax(labels == lab))):
        sub = mesh.faces[labels == lab]
        used = np.unique(sub)
        remap = np.full(len(mesh.vertices), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        comps.append(trimesh.Trimesh(mesh.vertices[used], remap[sub], process=False))
    return comps


def _sample_surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniformly distributed over the surface of ``mesh`` (area weighted)."""
    areas = np.asarray(mesh.area_faces)
    faces = rng.choice(len(areas), size=n, p=areas / areas.sum())
    uv = rng.random((n, 2))
    flip = uv.sum(axis=1) > 1.0
    uv[flip] = 1.0 - uv[flip]
    tri = np.asarray(mesh.triangles)[faces]
    return tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    e = b - a
    t = np.clip(np.einsum("...k,...k->...", p - a, e) / np.einsum("...k,...k->...", e, e), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * e), axis=-1)


def surface_distance(points: np.ndarray, triangles: np.ndarray, chunk: int = 128) -> np.ndarray:
    """Exact distance from each point to the nearest of ``triangles`` ``(m, 3, 3)`` (brute force)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac = b - a, c - a
    normal = np.cross(ab, ac)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    g11, g22, g12 = (ab * ab).sum(1), (ac * ac).sum(1), (ab * ac).sum(1)
    det = g11 * g22 - g12 * g12
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk, None, :]
        ap = p - a
        d1, d2 = (ap * ab).sum(-1), (ap * ac).sum(-1)
        u, v = (g22 * d1 - g12 * d2) / det, (g11 * d2 - g12 * d1) / det
        inside = (u >= 0) & (v >= 0) & (u + v <= 1)
        plane = np.abs((ap * normal).sum(-1))
        edges = np.minimum(
            np.minimum(_segment_distance(p, a, b), _segment_distance(p, b, c)),
            _segment_distance(p, c, a),
        )
        out[s : s + chunk] = np.where(inside, plane, edges).min(axis=1)
    return out


def winding_number(points: np.ndarray, triangles: np.ndarray, chunk: int = 128) -> np.ndarray:
    """Generalised winding number of a closed mesh at each point (1 inside, 0 outside)."""
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk, None, :]
        a, b, c = triangles[None, :, 0] - p, triangles[None, :, 1] - p, triangles[None, :, 2] - p
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = (a * np.cross(b, c)).sum(-1)
        den = la * lb * lc + (a * b).sum(-1) * lc + (a * c).sum(-1) * lb + (b * c).sum(-1) * la
        out[s : s + chunk] = np.arctan2(num, den).sum(axis=1) / (2 * np.pi)
    return out


def collision_fidelity(
    visual: trimesh.Trimesh,
    parts: Sequence[trimesh.Trimesh],
    *,
    samples_per_part: int = FIDELITY_SAMPLES,
    seed: int = 0,
) -> tuple[float, float]:
    """How far the collision parts deviate from the visual surface [m].

    Returns ``(excess, deficit)``: the largest distance from a sampled point of a
    part's surface that lies outside the visual mesh to the visual surface (the
    collision sticks out: filled cavities, bridged gaps), and the largest distance
    from a sampled visual-surface point outside every part to the nearest part
    (the collision falls short). Both rounded to 0.1 mm; samples are seeded.
    """
    rng = np.random.default_rng(seed)
    tris = np.asarray(visual.triangles)
    on_parts = np.concatenate([_sample_surface(p, samples_per_part, rng) for p in parts])
    outside = winding_number(on_parts, tris) < 0.5
    excess = surface_distance(on_parts[outside], tris).max() if outside.any() else 0.0
    on_visual = _sample_surface(visual, samples_per_part * max(4, len(parts)), rng)
    uncovered = np.ones(len(on_visual), dtype=bool)
    for p in parts:
        normals = np.asarray(p.face_normals)
        offsets = np.einsum("ij,ij->i", normals, np.asarray(p.triangles)[:, 0])
        uncovered &= (on_visual @ normals.T - offsets).max(axis=1) > 1e-9
    deficit = 0.0
    if uncovered.any():
        part_tris = np.concatenate([np.asarray(p.triangles) for p in parts])
        deficit = surface_distance(on_visual[uncovered], part_tris).max()
    return round(float(excess), 4), round(float(deficit), 4)


def _inertia(visual: trimesh.Trimesh, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass [m] and full inertia tensor about it [kg m^2], uniform density."""
    props = trimesh.Trimesh(visual.vertices, visual.faces, process=False)
    props.density = mass / visual.volume
    com = np.asarray(props.center_mass, dtype=np.float64)
    inertia = np.asarray(props.moment_inertia, dtype=np.float64)
    scale = float(np.max(np.diag(inertia)))
    inertia = np.round(inertia / scale, 6) * scale  # drop round-off noise off the diagonal
    return _round(com), inertia


# --------------------------------------------------------------------------------------
# MJCF
# --------------------------------------------------------------------------------------


def object_xml(s: ObjectSpec, com: np.ndarray, inertia: np.ndarray, n_parts: int) -> str:
    """The standalone MJCF of one object (freejoint body, visual + collision geoms)."""
    n = s.name
    full = [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    rgba = _vec(s.rgba, 3)
    lines = [
        f'<mujoco model="{n}">',
        f"  <!-- {'RED ' if s.class_id <= 17 else 'user '}class {s.class_id} '{n}'. Generated by "
        "redsim.assets.build; do not edit. -->",
        f"  <!-- Source: {s.source.replace('--', '-')} -->",
        '  <compiler angle="radian"/>',
        "  <default>",
        f'    <default class="{n}_visual">',
        '      <geom type="mesh" contype="0" conaffinity="0" group="2" density="0"/>',
        "    </default>",
        f'    <default class="{n}_collision">',
        f'      <geom type="mesh" group="3" condim="4" friction="{_num(s.friction, 4)} 0.01 0.0001"'
        f' solimp="{CONTACT_SOLIMP}" density="0"/>',
        "    </default>",
        "  </default>",
        "  <asset>",
        f'    <material name="{n}_material" rgba="{rgba}" specular="{_num(s.specular, 3)}"'
        f' shininess="{_num(s.shininess, 3)}"/>',
        f'    <mesh name="{n}_visual" file="visual.obj"/>',
    ]
    lines += [
        f'    <mesh name="{n}_collision_{i:02d}" file="collision_{i:02d}.obj"/>'
        for i in range(n_parts)
    ]
    lines += [
        "  </asset>",
        "  <worldbody>",
        f'    <body name="{n}">',
        f'      <freejoint name="{n}_joint"/>',
        f'      <inertial pos="{_vec(com.tolist())}" mass="{_num(s.mass_kg, 6)}"'
        f' fullinertia="{" ".join(_sci(v) for v in full)}"/>',
        f'      <geom name="{n}_visual" class="{n}_visual" mesh="{n}_visual"'
        f' material="{n}_material"/>',
    ]
    lines += [
        f'      <geom name="{n}_collision_{i:02d}" class="{n}_collision" mesh="{n}_collision_{i:02d}"/>'
        for i in range(n_parts)
    ]
    lines += ["    </body>", "  </worldbody>", "</mujoco>"]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------------------


def build_object(
    s: ObjectSpec, *, coacd_seed: int = 0, mesh: trimesh.Trimesh | None = None
) -> BuiltObject:
    """Build one object in memory: meshes, collision parts, MJCF text, catalog record.

    ``mesh``: the visual mesh (a user object's, body frame); default the procedural
    shape of the RED class."""
    raw = mesh if mesh is not None else shapes.build_shape(s.name, s.dimensions_m)
    visual = _rounded_mesh(raw.vertices, raw.faces)
    if not (visual.is_watertight and visual.is_winding_consistent and visual.volume > 0):
        raise AssetError(f"{s.name}: visual mesh is not watertight after rounding")
    parts = collision_parts(visual, s.collision, coacd_seed, s.max_collision_parts)
    com, inertia = _inertia(visual, s.mass_kg)
    excess, deficit = collision_fidelity(visual, parts)
    files = {"visual.obj": obj_text(visual, f"redsim {s.name} visual mesh")}
    part_names = []
    for i, p in enumerate(parts):
        fname = f"collision_{i:02d}.obj"
        part_names.append(f"{s.name}/{fname}")
        files[fname] = obj_text(p, f"redsim {s.name} convex collision part {i}")
    files["object.xml"] = object_xml(s, com, inertia, len(parts))
    lo, hi = visual.vertices.min(axis=0), visual.vertices.max(axis=0)
    entry: dict[str, Any] = {
        "name": s.name,
        "class_id": s.class_id,
        "dimensions_m": _round(hi - lo).tolist(),
        "mass_kg": s.mass_kg,
        "friction": s.friction,
        "rgba": list(s.rgba),
        "graspable_width_m": s.graspable_width_m,
        "grasp_note": s.grasp_note,
        "aabb_min_m": _round(lo).tolist(),
        "aabb_max_m": _round(hi).tolist(),
        "half_height_m": float(_round(-lo[2])),
        "bounding_radius_m": float(_round(np.max(np.linalg.norm(visual.vertices, axis=1)))),
        "center_of_mass_m": com.tolist(),
        "volume_m3": float(np.format_float_scientific(visual.volume, precision=6)),
        "collision": s.collision,
        "num_collision_parts": len(parts),
        "collision_excess_m": excess,
        "collision_deficit_m": deficit,
        "num_visual_faces": len(visual.faces),
        "xml_path": f"{s.name}/object.xml",
        "visual_mesh_path": f"{s.name}/visual.obj",
        "collision_mesh_paths": part_names,
    }
    return BuiltObject(s, visual, parts, files, entry)


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temp file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def builder_info(coacd_seed: int) -> dict[str, Any]:
    """Tool versions and settings recorded in ``catalog.json`` (no host or time)."""
    info = dict(BUILDER_INFO)
    info["coacd_seed"] = coacd_seed
    for pkg in ("coacd", "trimesh", "numpy"):
        info[f"{pkg}_version"] = importlib.metadata.version(pkg)
    return info


def catalog_text(objects: dict[str, dict[str, Any]], coacd_seed: int) -> str:
    """``catalog.json`` content: sorted keys, 2-space indent, trailing newline."""
    doc = {
        "format_version": CATALOG_FORMAT_VERSION,
        "builder": builder_info(coacd_seed),
        "objects": objects,
    }
    return json.dumps(doc, indent=2, sort_keys=True) + "\n"


def _read_existing(path: Path) -> dict[str, dict[str, Any]]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        objects = data["objects"]
        if data.get("format_version") != CATALOG_FORMAT_VERSION or not isinstance(objects, dict):
            return {}
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    # the 17 RED records and every user object (a rebuild never drops one)
    return {
        k: v
        for k, v in objects.items()
        if k in OBJECT_NAMES or (isinstance(v, dict) and isinstance(v.get("spec"), dict))
    }


def build_objects(
    out_dir: Path | None = None,
    names: Sequence[str] | None = None,
    *,
    coacd_seed: int = 0,
    progress: bool = True,
) -> list[Path]:
    """Build object assets into ``out_dir`` (default ``paths.objects_dir()``).

    Builds ``names`` (default: all 17, in class-id order), writes each object's
    folder atomically, removes stale collision parts, and merges the records into
    ``catalog.json`` (records of objects not rebuilt are kept). Returns the paths of
    the written ``object.xml`` files. Raises ``UnknownNameError`` for an unknown name.
    """
    out = Path(out_dir) if out_dir is not None else paths.objects_dir()
    wanted = list(OBJECT_NAMES) if names is None else list(dict.fromkeys(names))
    specs = [spec(n) for n in wanted]
    out.mkdir(parents=True, exist_ok=True)
    catalog_file = out / CATALOG_FILE
    records = _read_existing(catalog_file)
    written: list[Path] = []
    for s in tqdm(specs, desc="objects", unit="obj", disable=not progress):
        built = build_object(s, coacd_seed=coacd_seed)
        folder = out / s.name
        for fname, text in built.files.items():
            _write_atomic(folder / fname, text)
        for stale in sorted(folder.glob("collision_*.obj")):
            if stale.name not in built.files:
                stale.unlink()
        records[s.name] = built.entry
        written.append(folder / "object.xml")
    ordered = dict(sorted(records.items(), key=lambda kv: int(kv[1]["class_id"])))
    _write_atomic(catalog_file, catalog_text(ordered, coacd_seed))
    return written


# --------------------------------------------------------------------------------------
# Contact sheet (docs/img/objects.png)
# --------------------------------------------------------------------------------------

SHEET_COLUMNS = 5
"""Objects per row of the contact sheet."""

SHEET_SPACING_M = (0.26, 0.36)
"""Grid spacing of the contact sheet along x (columns) and y (rows) [m]."""


def contact_sheet_spec(objects_dir: Path | None = None) -> Any:
    """An ``mujoco.MjSpec`` with all 17 objects resting on a floor in a grid, by class id.

    Row-major from the back-left, :data:`SHEET_COLUMNS` per row; camera ``sheet``
    looks down at 45 degrees.
    """
    import mujoco

    from redsim.assets.catalog import load_catalog

    folder = objects_dir or paths.objects_dir()
    catalog = load_catalog(folder)
    sheet = mujoco.MjSpec()
    sheet.modelname = "redsim_objects"
    sheet.visual.global_.offwidth = 1280
    sheet.visual.global_.offheight = 960
    sheet.visual.headlight.ambient = [0.3, 0.3, 0.3]
    sheet.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    world = sheet.worldbody
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, 2.0],
        dir=[0.3, 0.4, -1.0],
        diffuse=[0.5, 0.5, 0.5],
        castshadow=False,
    )
    sheet.add_material(name="floor", rgba=[0.55, 0.56, 0.58, 1.0])
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.1], material="floor"
    )
    rows = (len(catalog) + SHEET_COLUMNS - 1) // SHEET_COLUMNS
    for k, entry in enumerate(catalog.values()):
        row, col = divmod(k, SHEET_COLUMNS)
        x = (col - (SHEET_COLUMNS - 1) / 2) * SHEET_SPACING_M[0]
        y = ((rows - 1) / 2 - row) * SHEET_SPACING_M[1]
        child = mujoco.MjSpec.from_file(str(entry.xml_file(folder)))
        frame = world.add_frame(name=f"slot_{entry.name}", pos=[x, y, entry.half_height_m])
        sheet.attach(child, prefix=f"{k:02d}_", frame=frame)
    distance = 2.15  # fits the grid width at fovy 30 deg and a 4:3 image
    world.add_camera(
        name="sheet",
        pos=[0.0, -distance * np.sqrt(0.5), 0.05 + distance * np.sqrt(0.5)],
        xyaxes=[1.0, 0.0, 0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)],
        fovy=30.0,
    )
    return sheet


def render_contact_sheet(
    png_path: Path, objects_dir: Path | None = None, height: int = 480, width: int = 640
) -> Path:
    """Render all objects on a floor (MuJoCo offscreen, e.g. ``MUJOCO_GL=egl``) to a PNG.

    Each object is labelled with its class id and name. Returns ``png_path``.
    """
    import cv2
    import mujoco

    model = contact_sheet_spec(objects_dir).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera="sheet")
        rgb = renderer.render().copy()
    cam = model.camera("sheet").id
    world_R_cam = data.cam_xmat[cam].reshape(3, 3)
    focal = 0.5 * height / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for b in range(1, model.nbody):
        name = model.body(b).name
        if not name[:2].isdigit():
            continue
        # Label just above the projected top of the object (its back-top edge).
        top = data.xpos[b] + np.array([0.0, 0.06, float(model.body_subtreemass[b]) * 0.0])
        top[2] = 2.0 * data.xpos[b][2] + 0.01
        p_cam = world_R_cam.T @ (top - data.cam_xpos[cam])
        u = int(width / 2 + focal * p_cam[0] / -p_cam[2])
        v = int(height / 2 - focal * p_cam[1] / -p_cam[2])
        label = f"{int(name[:2]) + 1} {name[3:]}"
        scale = 0.38 * height / 480
        size = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0]
        org = (u - size[0] // 2, v - 2)
        cv2.putText(
            image, label, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA
        )
    png_path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(png_path), image, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise AssetError(f"could not write {png_path}")
    return png_path


# --------------------------------------------------------------------------------------
# Documentation table (docs/objects.md)
# --------------------------------------------------------------------------------------


def objects_markdown_table(objects_dir: Path | None = None) -> str:
    """The table of docs/objects.md, from the specs and the built catalog (one row per class)."""
    from redsim.assets.catalog import OBJECT_SPECS, load_catalog

    catalog = load_catalog(objects_dir)
    rows = [
        "| id | name | x × y × z (mm) | mass (g) | friction | grasp width (mm) | how to grasp "
        "| collision (parts) | excess / deficit (mm) | source of dimensions and mass |",
        "|---:|---|---|---:|---:|---:|---|---|---|---|",
    ]
    for s in OBJECT_SPECS:
        e = catalog[s.name]
        dims = " × ".join(_num(v * 1000, 1) for v in e.dimensions_m)
        method = "CoACD" if e.collision == "coacd" else "hull"
        rows.append(
            f"| {s.class_id} | `{s.name}` | {dims} | {_num(s.mass_kg * 1000, 1)} "
            f"| {_num(s.friction, 3)} | {_num(s.graspable_width_m * 1000, 1)} | {s.grasp_note} "
            f"| {method} ({e.num_collision_parts}) "
            f"| {e.collision_excess_m * 1000:.1f} / {e.collision_deficit_m * 1000:.1f} "
            f"| {s.source} |"
        )
    return "\n".join(rows) + "\n"
