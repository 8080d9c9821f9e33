"""User objects: ``redsim assets add NAME --mesh FILE``, from a mesh file to a catalog entry.

:func:`add_object` turns a third-party mesh into an object like the 17 RED ones:

1. **Repair**: vertices closer than 1e-7 m are merged, degenerate (zero-area) and
   duplicate faces dropped, unreferenced vertices removed, the winding made
   consistent and outward, small holes filled. A mesh that is still not watertight
   (a closed surface) is refused with one clear error: its volume, mass and inside
   are undefined.
2. **Frame and size**: scaled by ``scale`` or to ``height_m`` (the z extent), then
   moved so that the body origin is the centre of its bounding box, +z up as given.
3. **Mass**: ``mass_kg``, or ``density`` x the repaired volume (default 400 kg/m^3).
4. **Collision**: one convex hull when it is close to the mesh (the hull's volume
   within 10 % of the mesh's), otherwise CoACD parts, as for the RED objects.
5. **Class id**: the next free one after 17 (and after earlier user objects).
6. **Catalog**: the object's folder (visual mesh, collision parts, ``object.xml``) and
   its ``catalog.json`` record, which holds its spec too, are written atomically;
   ``redsim assets build`` keeps user records when it rebuilds the RED ones.

From then on the name works everywhere objects are named: scene sampling, task
specs, ``redsim bench --objects NAME``, spawned and Ray workers (all read the catalog).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from redsim import paths
from redsim.assets import build
from redsim.assets.catalog import (
    CATALOG_FILE,
    CATALOG_FORMAT_VERSION,
    RED_CLASSES,
    ObjectSpec,
    _custom_specs,
    object_names,
)
from redsim.errors import AssetError, InvalidValueError

MAX_CLASS_ID = 255
"""Instance and class masks are uint8."""
HULL_VOLUME_RATIO = 1.10
"""A single convex hull is used when its volume is within this ratio of the mesh's."""
DEFAULT_DENSITY = 400.0
"""[kg/m^3] when neither a mass nor a density is given (a plastic or cardboard item)."""
NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{1,31}$")


def repair_mesh(
    mesh: trimesh.Trimesh, source: str = "mesh"
) -> tuple[trimesh.Trimesh, dict[str, int]]:
    """The repaired mesh (see the module doc) and what was changed; :class:`AssetError`
    when it cannot be made watertight."""
    m = trimesh.Trimesh(
        np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces), process=False
    )
    before_v, before_f = len(m.vertices), len(m.faces)
    if before_f == 0:
        raise AssetError(f"{source} has no faces")
    if not np.all(np.isfinite(m.vertices)):
        raise AssetError(f"{source} has non-finite vertex coordinates")
    m.merge_vertices(digits_vertex=7)
    areas = m.area_faces
    keep = np.isfinite(areas) & (areas > 1e-14)
    m.update_faces(keep)
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m)
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
    changes = {
        "merged_vertices": before_v - len(m.vertices),
        "dropped_faces": before_f - len(m.faces) if len(m.faces) <= before_f else 0,
    }
    if not m.is_watertight or not m.is_winding_consistent or not m.volume > 0:
        broken = len(trimesh.repair.broken_faces(m))
        raise AssetError(
            f"{source} is not a closed surface after repair ({broken} faces on open edges): "
            "redsim needs watertight meshes (volume, mass and collision depend on it); close "
            "it in a mesh editor (e.g. Blender's 3D-Print toolbox) and add it again"
        )
    return m, changes


def _colour(name: str) -> tuple[float, float, float, float]:
    h = int(hashlib.sha256(name.encode()).hexdigest()[:6], 16)
    hue = (h % 360) / 360.0
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(hue, 0.65, 0.85)
    return (round(r, 3), round(g, 3), round(b, 3), 1.0)


def add_object(
    name: str,
    mesh_file: str | Path,
    *,
    scale: float | None = None,
    height_m: float | None = None,
    mass_kg: float | None = None,
    density: float | None = None,
    friction: float = 0.5,
    objects_dir: Path | None = None,
    coacd_seed: int = 0,
    replace: bool = False,
) -> dict[str, Any]:
    """Add ``name`` from ``mesh_file`` to the catalog (see the module doc); returns its record."""
    out = Path(objects_dir) if objects_dir is not None else paths.objects_dir()
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise InvalidValueError(
            f"object name {name!r}: 2-32 characters, lower-case letters, digits and '_', "
            "starting with a letter"
        )
    existing = object_names(out)
    custom = _custom_specs(out)
    if name in existing and not (replace and name in custom):
        what = "a RED object" if name not in custom else "already in the catalog (--replace)"
        raise InvalidValueError(f"object {name!r} is {what}; choose another name")
    if (scale is None) == (height_m is None):
        if scale is None and height_m is None:
            scale = 1.0
        else:
            raise InvalidValueError("give --scale or --height, not both")
    if mass_kg is not None and density is not None:
        raise InvalidValueError("give --mass or --density, not both")
    for label, value in (("scale", scale), ("height", height_m), ("mass", mass_kg),
                         ("density", density)):  # fmt: skip
        if value is not None and not (np.isfinite(value) and value > 0):
            raise InvalidValueError(f"--{label} must be a positive number, got {value!r}")
    if not (np.isfinite(friction) and 0.05 <= friction <= 2.0):
        raise InvalidValueError(f"--friction {friction!r}: a sliding friction in 0.05..2")
    path = Path(mesh_file)
    if not path.is_file():
        raise AssetError(f"mesh file {path} does not exist")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise AssetError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise AssetError(f"{path} holds no triangle mesh")
    mesh, changes = repair_mesh(loaded, str(path))
    lo, hi = mesh.bounds
    if height_m is not None:
        if hi[2] - lo[2] <= 0:
            raise AssetError(f"{path} is flat along z: --height cannot scale it")
        scale = float(height_m) / float(hi[2] - lo[2])
    mesh.apply_translation(-(lo + hi) / 2.0)
    mesh.apply_scale(float(scale))  # type: ignore[arg-type]
    ext = mesh.extents
    if ext.max() > 0.40 or ext.min() < 0.005:
        raise InvalidValueError(
            f"{name}: extents {np.round(ext * 1000).astype(int).tolist()} mm; objects must fit "
            "the turntable (largest side <= 400 mm, smallest >= 5 mm): check --scale or --height"
        )
    mass = (
        float(mass_kg)
        if mass_kg is not None
        else float(density or DEFAULT_DENSITY) * float(mesh.volume)
    )
    hull_ratio = float(mesh.convex_hull.volume / mesh.volume)
    collision = "convex_hull" if hull_ratio <= HULL_VOLUME_RATIO else "coacd"
    ids = [s.class_id for s in custom.values() if s.name != name]
    class_id = custom[name].class_id if name in custom else max([RED_CLASSES, *ids]) + 1
    if class_id > MAX_CLASS_ID:
        raise AssetError(f"no free class id: masks are uint8, at most {MAX_CLASS_ID} classes")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    s = ObjectSpec(
        name=name,
        class_id=class_id,
        dimensions_m=tuple(float(x) for x in np.round(ext, 6)),  # type: ignore[arg-type]
        mass_kg=round(mass, 6),
        friction=float(friction),
        rgba=_colour(name),
        graspable_width_m=round(float(np.sort(ext[:2])[0]), 4),
        grasp_note="user object: the narrower horizontal extent",
        source=f"user mesh {path.name} (sha256 {digest}), scale {float(scale):.6g}",  # type: ignore[arg-type]
        collision=collision,  # type: ignore[arg-type]
    )
    built = build.build_object(s, coacd_seed=coacd_seed, mesh=mesh)
    folder = out / name
    for fname, text in built.files.items():
        build._write_atomic(folder / fname, text)
    for stale in sorted(folder.glob("collision_*.obj")):
        if stale.name not in built.files:
            stale.unlink()
    record = {**built.entry, "custom": True, "spec": _spec_json(s), "repair": changes,
              "hull_volume_ratio": round(hull_ratio, 4)}  # fmt: skip
    catalog_file = out / CATALOG_FILE
    doc = _read_catalog(catalog_file)
    doc["objects"][name] = record
    doc["objects"] = dict(sorted(doc["objects"].items(), key=lambda kv: int(kv[1]["class_id"])))
    build._write_atomic(catalog_file, json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return record


def remove_object(name: str, objects_dir: Path | None = None) -> None:
    """Take a user object out of the catalog and delete its folder (RED objects stay)."""
    import shutil

    out = Path(objects_dir) if objects_dir is not None else paths.objects_dir()
    if name not in _custom_specs(out):
        raise InvalidValueError(
            f"{name!r} is not a user object; user objects: {', '.join(_custom_specs(out)) or 'none'}"
        )
    catalog_file = out / CATALOG_FILE
    doc = _read_catalog(catalog_file)
    doc["objects"].pop(name, None)
    build._write_atomic(catalog_file, json.dumps(doc, indent=2, sort_keys=True) + "\n")
    shutil.rmtree(out / name, ignore_errors=True)


def _read_catalog(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise AssetError(f"object catalog {path} is missing; run `redsim assets build` first")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise AssetError(f"object catalog {path} is unreadable: {exc}") from exc
    if doc.get("format_version") != CATALOG_FORMAT_VERSION or not isinstance(
        doc.get("objects"), dict
    ):
        raise AssetError(
            f"object catalog {path} has another format; rebuild with `redsim assets build`"
        )
    return doc


def _spec_json(s: ObjectSpec) -> dict[str, Any]:
    import dataclasses

    d = dataclasses.asdict(s)
    d["dimensions_m"] = list(d["dimensions_m"])
    d["rgba"] = list(d["rgba"])
    return d
