"""The object classes: the 17 of RED and any added by users, specs and the built catalog.

:data:`OBJECT_SPECS` is the design input of the asset build: real-world extents,
mass and friction of a typical item of each class, with the source of the
numbers. ``redsim assets build`` (:func:`redsim.assets.build.build_objects`) turns
each spec into meshes, convex collision parts and a standalone MJCF, and records
what it built in ``assets/objects/catalog.json``; :func:`load_catalog` reads that
file back as :class:`CatalogEntry` records for the rest of redsim.

Class ids and names are those of the released RED code (0 is background); objects
added with ``redsim assets add`` (:mod:`redsim.assets.custom`) take the ids after 17
and live only in ``catalog.json``, which holds their spec too. The catalog on disk is
the source of truth: :func:`object_names`, :func:`spec` and :func:`class_id` read it,
so added objects work by name everywhere, in every process.
Frames: body origin at the centre of the visual mesh's axis-aligned bounding box,
+z up in the resting ("upright") pose. Units are SI.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from redsim import paths
from redsim.errors import AssetError, UnknownNameError

CATALOG_FILE = "catalog.json"
"""Name of the built catalog inside the objects folder."""

CATALOG_FORMAT_VERSION = 1
"""Version of the ``catalog.json`` layout; bumped on incompatible changes."""

Collision = Literal["convex_hull", "coacd"]


@dataclass(frozen=True)
class ObjectSpec:
    """Design input for one object class."""

    name: str
    """Class name as in the released RED code, e.g. ``"cola"``."""
    class_id: int
    """RED class id, 1..17 (0 is background)."""
    dimensions_m: tuple[float, float, float]
    """Overall extents (x, y, z) of the axis-aligned bounding box in the resting pose [m]."""
    mass_kg: float
    """Total mass [kg]."""
    friction: float
    """Sliding friction coefficient of the surface (MuJoCo uses the max of a pair) [-]."""
    rgba: tuple[float, float, float, float]
    """Render colour, linear RGBA in [0, 1]; distinct per class."""
    graspable_width_m: float
    """Width the parallel gripper closes across in the grasp described by
    :attr:`grasp_note`: the object's narrowest whole-body width where that fits the
    85 mm gripper, otherwise a graspable feature (the bowl's rim wall) [m]."""
    grasp_note: str
    """How and where the object is graspable (approach direction and contact surfaces)."""
    source: str
    """Where the real-world dimensions and mass come from."""
    collision: Collision
    """``"convex_hull"`` (convex, or nearly so: one part) or ``"coacd"`` (convex decomposition)."""
    max_collision_parts: int = 24
    """Cap on CoACD parts (``max_convex_hull``); more parts follow the surface closer."""
    specular: float = 0.3
    """MuJoCo material specular reflectance in [0, 1]."""
    shininess: float = 0.3
    """MuJoCo material shininess in [0, 1]."""


OBJECT_SPECS: tuple[ObjectSpec, ...] = (
    ObjectSpec(
        name="cube",
        class_id=1,
        dimensions_m=(0.050, 0.050, 0.050),
        mass_kg=0.085,
        friction=0.5,
        rgba=(0.95, 0.80, 0.10, 1.0),
        graspable_width_m=0.050,
        grasp_note="any pair of opposite faces, from above or from the side",
        source="50 mm beech-wood toy building block (~700 kg/m^3): ~85 g",
        collision="convex_hull",
    ),
    ObjectSpec(
        name="stapler",
        class_id=2,
        dimensions_m=(0.150, 0.038, 0.058),
        mass_kg=0.25,
        friction=0.45,
        rgba=(0.13, 0.13, 0.15, 1.0),
        graspable_width_m=0.038,
        grasp_note="from above across the 38 mm width, on the arm and base together",
        source="full-strip desk stapler: ~150 x 38 x 58 mm, 200-300 g (metal base, plastic arm)",
        collision="coacd",
        specular=0.5,
        shininess=0.5,
    ),
    ObjectSpec(
        name="cup",
        class_id=3,
        dimensions_m=(0.104, 0.076, 0.090),
        mass_kg=0.30,
        friction=0.45,
        rgba=(0.93, 0.93, 0.89, 1.0),
        graspable_width_m=0.076,
        grasp_note="across the 76 mm body (handle along +x), or the 4 mm rim wall from above",
        source="8 oz ceramic coffee mug: 76 mm diameter x 90 mm, handle reach 28 mm, ~300 g",
        collision="coacd",
        specular=0.6,
        shininess=0.6,
    ),
    ObjectSpec(
        name="orange",
        class_id=4,
        dimensions_m=(0.074, 0.074, 0.070),
        mass_kg=0.17,
        friction=0.7,
        rgba=(1.00, 0.50, 0.00, 1.0),
        graspable_width_m=0.074,
        grasp_note="across the 74 mm diameter, from above or the side",
        source="medium navel orange: 70-80 mm diameter, 150-200 g",
        collision="convex_hull",
        specular=0.2,
        shininess=0.2,
    ),
    ObjectSpec(
        name="tape",
        class_id=5,
        dimensions_m=(0.098, 0.098, 0.048),
        mass_kg=0.20,
        friction=0.5,
        rgba=(0.78, 0.62, 0.38, 1.0),
        graspable_width_m=0.011,
        grasp_note="lying flat: from above across the 11 mm ring wall, one finger in the 76 mm core",
        source="48 mm x 50 m packing-tape roll on a 76 mm (3 in) core: ~98 mm OD, ~200 g",
        collision="coacd",
        specular=0.5,
        shininess=0.5,
    ),
    ObjectSpec(
        name="bowl",
        class_id=6,
        dimensions_m=(0.150, 0.150, 0.065),
        mass_kg=0.30,
        friction=0.45,
        rgba=(0.45, 0.70, 0.95, 1.0),
        graspable_width_m=0.005,
        grasp_note="from above across the 5 mm rim wall (the 150 mm body is wider than the gripper)",
        source="ceramic cereal bowl: 150 mm diameter x 65 mm, 5 mm wall, ~300 g",
        collision="coacd",
        max_collision_parts=32,
        specular=0.6,
        shininess=0.6,
    ),
    ObjectSpec(
        name="box",
        class_id=7,
        dimensions_m=(0.135, 0.075, 0.065),
        mass_kg=0.10,
        friction=0.55,
        rgba=(0.15, 0.50, 0.25, 1.0),
        graspable_width_m=0.075,
        grasp_note="from above or from the side, across the 75 mm width (the +-y faces)",
        source="25-bag tea box (cardboard): ~135 x 75 x 65 mm, ~100 g",
        collision="convex_hull",
        specular=0.1,
        shininess=0.1,
    ),
    ObjectSpec(
        name="cola",
        class_id=8,
        dimensions_m=(0.066, 0.066, 0.122),
        mass_kg=0.35,
        friction=0.38,
        rgba=(0.85, 0.05, 0.08, 1.0),
        graspable_width_m=0.066,
        grasp_note="across the 66 mm can diameter, from the side or from above",
        source="330 ml can: 66 mm x 122 mm, ~350 g full, standard beverage can",
        collision="convex_hull",
        specular=0.8,
        shininess=0.8,
    ),
    ObjectSpec(
        name="chip_jar",
        class_id=9,
        dimensions_m=(0.077, 0.077, 0.175),
        mass_kg=0.16,
        friction=0.5,
        rgba=(0.55, 0.80, 0.20, 1.0),
        graspable_width_m=0.075,
        grasp_note="across the 75 mm tube below the 77 mm lid, from the side",
        source="Pringles-style 110 g chip tube: 75 mm diameter (77 mm lid) x 175 mm, ~160 g",
        collision="convex_hull",
        specular=0.4,
        shininess=0.4,
    ),
    ObjectSpec(
        name="juice",
        class_id=10,
        dimensions_m=(0.070, 0.070, 0.165),
        mass_kg=0.53,
        friction=0.5,
        rgba=(0.90, 0.45, 0.65, 1.0),
        graspable_width_m=0.070,
        grasp_note="across the 70 mm square body, from the side or from above",
        source="500 ml gable-top juice carton (70 mm square base): 70 x 70 x 165 mm, ~530 g",
        collision="convex_hull",
        specular=0.2,
        shininess=0.2,
    ),
    ObjectSpec(
        name="sugar_jar",
        class_id=11,
        dimensions_m=(0.072, 0.072, 0.112),
        mass_kg=0.40,
        friction=0.45,
        rgba=(0.70, 0.92, 0.92, 1.0),
        graspable_width_m=0.069,
        grasp_note="across the 69 mm jar body (or the 72 mm lid), from the side or above",
        source="500 ml plastic sugar jar with screw lid: ~72 mm x 112 mm, ~400 g with ~350 g sugar",
        collision="convex_hull",
        specular=0.6,
        shininess=0.6,
    ),
    ObjectSpec(
        name="spoon",
        class_id=12,
        dimensions_m=(0.175, 0.040, 0.014),
        mass_kg=0.045,
        friction=0.4,
        rgba=(0.76, 0.76, 0.80, 1.0),
        graspable_width_m=0.012,
        grasp_note="from above across the 6-12 mm handle, near its end (a 3 mm sheet)",
        source="stainless table spoon: 175 mm long, 40 mm bowl, 40-50 g (sheet thickened to 3 mm)",
        collision="coacd",
        specular=0.9,
        shininess=0.9,
    ),
    ObjectSpec(
        name="triangle",
        class_id=13,
        dimensions_m=(0.060, 0.0533, 0.030),
        mass_kg=0.045,
        friction=0.5,
        rgba=(0.55, 0.25, 0.75, 1.0),
        graspable_width_m=0.0533,
        grasp_note="lying flat, from above: one finger on a side face, the other on the opposite "
        "rounded corner (53 mm)",
        source="wooden toy triangular-prism block: 67 mm equilateral side (rounded), 30 mm thick, ~45 g",
        collision="convex_hull",
        specular=0.2,
        shininess=0.2,
    ),
    ObjectSpec(
        name="knife",
        class_id=14,
        dimensions_m=(0.200, 0.020, 0.009),
        mass_kg=0.06,
        friction=0.4,
        rgba=(0.40, 0.46, 0.55, 1.0),
        graspable_width_m=0.015,
        grasp_note="from above across the 15 mm x 9 mm handle (the blade is 2.6 mm thick)",
        source="table knife with thick handle: 200 mm long, 20 mm blade, 50-70 g (blade 2.6 mm)",
        collision="coacd",
        specular=0.8,
        shininess=0.8,
    ),
    ObjectSpec(
        name="notebook",
        class_id=15,
        dimensions_m=(0.148, 0.105, 0.013),
        mass_kg=0.16,
        friction=0.55,
        rgba=(0.10, 0.18, 0.50, 1.0),
        graspable_width_m=0.013,
        grasp_note="across the 13 mm thickness at an edge (needs the edge free: on clutter, tilted "
        "or overhanging); flat on the table it is the hardest object",
        source="A6 notebook (105 x 148 mm), ~100 sheets of 80 g/m^2 paper: 13 mm, ~160 g",
        collision="convex_hull",
        specular=0.1,
        shininess=0.1,
    ),
    ObjectSpec(
        name="rubik_cube",
        class_id=16,
        dimensions_m=(0.057, 0.057, 0.057),
        mass_kg=0.10,
        friction=0.45,
        rgba=(0.00, 0.55, 0.55, 1.0),
        graspable_width_m=0.057,
        grasp_note="any pair of opposite faces, from above or from the side",
        source="standard 3x3 Rubik's cube: 57 mm, ~100 g",
        collision="convex_hull",
        specular=0.5,
        shininess=0.5,
    ),
    ObjectSpec(
        name="laundry_liquid",
        class_id=17,
        dimensions_m=(0.120, 0.070, 0.215),
        mass_kg=1.1,
        friction=0.4,
        rgba=(0.20, 0.35, 0.90, 1.0),
        graspable_width_m=0.070,
        grasp_note="across the 70 mm depth, at the body or the handle (14 mm bars) from the side "
        "or above",
        source="1 L laundry-detergent bottle with moulded handle: ~120 x 70 x 215 mm, ~1.1 kg full",
        collision="coacd",
        specular=0.5,
        shininess=0.5,
    ),
)
"""The 17 classes, ordered by class id."""

OBJECT_NAMES: tuple[str, ...] = tuple(s.name for s in OBJECT_SPECS)
"""The 17 RED class names ordered by class id (:func:`object_names` adds user objects)."""
RED_CLASSES = len(OBJECT_SPECS)

_BY_NAME = {s.name: s for s in OBJECT_SPECS}
_BY_ID = {s.class_id: s for s in OBJECT_SPECS}


def _custom_specs(objects_dir: Path | None = None) -> dict[str, ObjectSpec]:
    """The specs of user objects recorded in ``catalog.json`` (none if it is missing)."""
    path = catalog_path(objects_dir)
    try:
        stat = path.stat()
    except OSError:
        return {}
    return _custom_cached(str(path), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _custom_cached(path: str, size: int, mtime_ns: int) -> dict[str, ObjectSpec]:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        records = data["objects"].values()
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}
    out = {}
    for rec in records:
        raw = rec.get("spec") if isinstance(rec, dict) else None
        if isinstance(raw, dict):
            try:
                fields = dict(raw)
                for key in ("dimensions_m", "rgba"):
                    fields[key] = tuple(float(x) for x in fields[key])
                s = ObjectSpec(**fields)
            except (TypeError, ValueError, KeyError) as exc:
                raise AssetError(
                    f"object catalog {path}: malformed user object spec: {exc}"
                ) from exc
            out[s.name] = s
    return dict(sorted(out.items(), key=lambda kv: kv[1].class_id))


def object_names(objects_dir: Path | None = None) -> tuple[str, ...]:
    """Every object class by class id: the 17 RED ones, then those added by users."""
    return OBJECT_NAMES + tuple(_custom_specs(objects_dir))


def spec(name: str) -> ObjectSpec:
    """The design spec of object class ``name``; raises :class:`UnknownNameError`."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        pass
    custom = _custom_specs()
    if isinstance(name, str) and name in custom:
        return custom[name]
    raise UnknownNameError("object", name, object_names()) from None


def class_id(name: str) -> int:
    """The class id of object ``name`` (RED: 1..17, user objects after)."""
    return spec(name).class_id


def by_class_id(class_id: int) -> ObjectSpec:
    """The design spec of class id ``class_id``; raises :class:`UnknownNameError`."""
    try:
        return _BY_ID[class_id]
    except (KeyError, TypeError):
        pass
    for s in _custom_specs().values():
        if s.class_id == class_id:
            return s
    valid = [str(i) for i in (*_BY_ID, *(s.class_id for s in _custom_specs().values()))]
    raise UnknownNameError("object class id", class_id, valid) from None


@dataclass(frozen=True)
class CatalogEntry:
    """What the asset build recorded for one object (``catalog.json``); body frame, SI."""

    name: str
    """Class name."""
    class_id: int
    """RED class id."""
    dimensions_m: tuple[float, float, float]
    """AABB extents (x, y, z) of the visual mesh [m]."""
    mass_kg: float
    """Body mass in ``object.xml`` [kg]."""
    friction: float
    """Sliding friction of the collision geoms [-]."""
    rgba: tuple[float, float, float, float]
    """Material colour."""
    graspable_width_m: float
    """See :attr:`ObjectSpec.graspable_width_m` [m]."""
    grasp_note: str
    """See :attr:`ObjectSpec.grasp_note`."""
    aabb_min_m: tuple[float, float, float]
    """Visual-mesh AABB minimum corner in the body frame [m]."""
    aabb_max_m: tuple[float, float, float]
    """Visual-mesh AABB maximum corner in the body frame [m]."""
    half_height_m: float
    """Height of the body origin above the floor when resting upright (= -aabb_min z) [m]."""
    bounding_radius_m: float
    """Max distance from the body origin to a visual vertex [m]."""
    center_of_mass_m: tuple[float, float, float]
    """Centre of mass in the body frame (uniform density over the visual mesh) [m]."""
    volume_m3: float
    """Enclosed volume of the visual mesh [m^3]."""
    collision: str
    """Collision method: ``"convex_hull"`` or ``"coacd"``."""
    num_collision_parts: int
    """Number of convex collision meshes (geoms) in ``object.xml``."""
    collision_excess_m: float
    """Largest sampled distance by which the collision parts stick out of the visual
    surface (filled cavities, bridged gaps) [m]."""
    collision_deficit_m: float
    """Largest sampled distance by which the collision parts fall short of the visual
    surface [m]."""
    num_visual_faces: int
    """Triangles in the visual mesh."""
    xml_path: str
    """``object.xml`` relative to the objects folder."""
    visual_mesh_path: str
    """Visual OBJ relative to the objects folder."""
    collision_mesh_paths: tuple[str, ...]
    """Collision OBJs relative to the objects folder, in geom order."""

    def xml_file(self, objects_dir: Path | None = None) -> Path:
        """Absolute path of this object's MJCF (default folder: ``paths.objects_dir()``)."""
        return (objects_dir or paths.objects_dir()) / self.xml_path

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CatalogEntry:
        """Build from one ``catalog.json`` object record (tuples restored)."""
        known = {f.name for f in dataclasses.fields(cls)}
        fields = {k: v for k, v in data.items() if k in known}  # user objects add more
        for key in ("dimensions_m", "rgba", "aabb_min_m", "aabb_max_m", "center_of_mass_m"):
            fields[key] = tuple(float(x) for x in fields[key])
        fields["collision_mesh_paths"] = tuple(fields["collision_mesh_paths"])
        return cls(**fields)


def catalog_path(objects_dir: Path | None = None) -> Path:
    """``catalog.json`` inside ``objects_dir`` (default ``paths.objects_dir()``)."""
    return (objects_dir or paths.objects_dir()) / CATALOG_FILE


def load_catalog(objects_dir: Path | None = None) -> dict[str, CatalogEntry]:
    """Read the built ``catalog.json``: object name -> :class:`CatalogEntry`, by class id.

    Raises :class:`AssetError` naming the file if it is missing, unreadable, of
    another format version, or has malformed records.
    """
    path = catalog_path(objects_dir)
    if not path.is_file():
        raise AssetError(f"object catalog {path} is missing; run `redsim assets build`")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AssetError(f"object catalog {path} is unreadable: {exc}") from exc
    if not isinstance(data, dict) or data.get("format_version") != CATALOG_FORMAT_VERSION:
        found = data.get("format_version") if isinstance(data, dict) else None
        raise AssetError(
            f"object catalog {path} has format_version {found!r}; expected "
            f"{CATALOG_FORMAT_VERSION} (rebuild with `redsim assets build`)"
        )
    try:
        entries = [CatalogEntry.from_json(rec) for rec in data["objects"].values()]
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise AssetError(f"object catalog {path} has a malformed record: {exc!r}") from exc
    return {e.name: e for e in sorted(entries, key=lambda e: e.class_id)}


def object_xml_path(name: str, objects_dir: Path | None = None) -> Path:
    """Path of the standalone MJCF of object ``name``.

    Raises :class:`UnknownNameError` for an unknown name and :class:`AssetError`
    if the file has not been built.
    """
    spec(name)
    path = (objects_dir or paths.objects_dir()) / name / "object.xml"
    if not path.is_file():
        raise AssetError(f"object model {path} is missing; run `redsim assets build`")
    return path
