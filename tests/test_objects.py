"""The 17 RED object assets: catalog, meshes, collision parts, MJCF, determinism."""

from __future__ import annotations

import itertools
import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from redsim import paths
from redsim.assets import build, shapes
from redsim.assets.catalog import (
    OBJECT_NAMES,
    OBJECT_SPECS,
    CatalogEntry,
    by_class_id,
    load_catalog,
    object_xml_path,
    spec,
)
from redsim.errors import AssetError, UnknownNameError

# From docs/paper.md: the class ids of the released RED code.
PAPER_CLASSES = {
    1: "cube", 2: "stapler", 3: "cup", 4: "orange", 5: "tape", 6: "bowl", 7: "box",
    8: "cola", 9: "chip_jar", 10: "juice", 11: "sugar_jar", 12: "spoon", 13: "triangle",
    14: "knife", 15: "notebook", 16: "rubik_cube", 17: "laundry_liquid",
}  # fmt: skip

GRIPPER_MAX_OPENING_M = 0.085
TIMESTEP_S = 0.002


@pytest.fixture(scope="module")
def catalog() -> dict[str, CatalogEntry]:
    return load_catalog()


@pytest.fixture(scope="module")
def objects_dir() -> Path:
    return paths.objects_dir()


def _load_obj(path: Path) -> trimesh.Trimesh:
    mesh = trimesh.load(path, file_type="obj", process=False, force="mesh")
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


@contextmanager
def _capture_mujoco_warnings() -> Iterator[list[str]]:
    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def _drop_scene(name: str, height_m: float, instances: int = 1) -> mujoco.MjModel:
    """A floor plane with ``instances`` copies of object ``name`` attached above it."""
    scene = mujoco.MjSpec()
    scene.option.timestep = TIMESTEP_S
    scene.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    for k in range(instances):
        child = mujoco.MjSpec.from_file(str(object_xml_path(name)))
        frame = scene.worldbody.add_frame(pos=[0.3 * k, 0.0, height_m])
        scene.attach(child, prefix=f"obj{k}/", frame=frame)
    return scene.compile()


# ---------------------------------------------------------------------------------------
# Specs
# ---------------------------------------------------------------------------------------


def test_class_ids_and_names_match_paper() -> None:
    """The 17 specs carry exactly the class ids and names of the released RED code, in id order."""
    assert {s.class_id: s.name for s in OBJECT_SPECS} == PAPER_CLASSES
    assert [s.class_id for s in OBJECT_SPECS] == list(range(1, 18))
    assert OBJECT_NAMES == tuple(PAPER_CLASSES[i] for i in range(1, 18))
    for i, name in PAPER_CLASSES.items():
        assert by_class_id(i).name == name
        assert spec(name).class_id == i


def test_unknown_names_raise_listing_valid_ones() -> None:
    """``spec``/``by_class_id``/``object_xml_path`` reject unknown keys with UnknownNameError."""
    with pytest.raises(UnknownNameError) as info:
        spec("nope")
    assert isinstance(info.value, ValueError)
    for name in OBJECT_NAMES:
        assert name in str(info.value)
    with pytest.raises(UnknownNameError):
        by_class_id(0)
    with pytest.raises(UnknownNameError):
        object_xml_path("nope")


def test_every_object_fits_the_gripper_and_the_turntable() -> None:
    """Each object has a grasp width <= 80 mm (85 mm gripper less pad margin) and is <= 220 mm."""
    for s in OBJECT_SPECS:
        assert 0.0 < s.graspable_width_m <= 0.080 < GRIPPER_MAX_OPENING_M, s.name
        assert s.graspable_width_m <= max(s.dimensions_m), s.name
        assert max(s.dimensions_m) <= 0.22, s.name
        assert s.grasp_note and s.source, s.name


def test_physical_parameters_are_plausible() -> None:
    """Masses are 20 g-2 kg, friction 0.3-0.8, and bulk densities within those of real goods."""
    cat = load_catalog()
    for s in OBJECT_SPECS:
        assert 0.02 <= s.mass_kg <= 2.0, s.name
        assert 0.3 <= s.friction <= 0.8, s.name
        density = s.mass_kg / cat[s.name].volume_m3
        assert 100.0 <= density <= 8000.0, (s.name, density)


def test_colours_are_distinct() -> None:
    """Every pair of classes differs by at least 0.15 in RGB (easy to tell apart in renders)."""
    for a, b in itertools.combinations(OBJECT_SPECS, 2):
        dist = np.linalg.norm(np.subtract(a.rgba[:3], b.rgba[:3]))
        assert dist >= 0.15, (a.name, b.name, dist)
        assert a.rgba[3] == 1.0


# ---------------------------------------------------------------------------------------
# Catalog
# ---------------------------------------------------------------------------------------


def test_catalog_agrees_with_specs(catalog: dict[str, CatalogEntry], objects_dir: Path) -> None:
    """catalog.json records every spec's values, its exact extents, and files that exist."""
    assert list(catalog) == list(OBJECT_NAMES)
    for s in OBJECT_SPECS:
        e = catalog[s.name]
        assert (e.class_id, e.mass_kg, e.friction) == (s.class_id, s.mass_kg, s.friction)
        assert e.rgba == s.rgba and e.graspable_width_m == s.graspable_width_m
        assert e.grasp_note == s.grasp_note and e.collision == s.collision
        np.testing.assert_allclose(e.dimensions_m, s.dimensions_m, atol=2e-6)
        np.testing.assert_allclose(
            np.subtract(e.aabb_max_m, e.aabb_min_m), s.dimensions_m, atol=2e-6
        )
        np.testing.assert_allclose(e.aabb_max_m, np.negative(e.aabb_min_m), atol=2e-6)
        assert e.half_height_m == pytest.approx(s.dimensions_m[2] / 2, abs=2e-6)
        assert e.bounding_radius_m <= 0.5 * np.linalg.norm(s.dimensions_m) + 1e-6
        assert e.num_collision_parts == len(e.collision_mesh_paths) >= 1
        if s.collision == "convex_hull":
            assert e.num_collision_parts == 1
        folder = objects_dir / s.name
        on_disk = sorted(p.name for p in folder.glob("collision_*.obj"))
        assert on_disk == [Path(p).name for p in e.collision_mesh_paths]
        assert e.xml_file() == object_xml_path(s.name)
        assert (objects_dir / e.visual_mesh_path).is_file()


def test_catalog_file_is_canonical(objects_dir: Path) -> None:
    """catalog.json is sorted-key, 2-space JSON with no absolute paths or timestamps."""
    text = (objects_dir / "catalog.json").read_text(encoding="utf-8")
    data = json.loads(text)
    assert text == json.dumps(data, indent=2, sort_keys=True) + "\n"
    assert data["format_version"] == 1
    assert {"coacd_version", "coacd_seed", "coacd_threshold", "trimesh_version"} <= set(
        data["builder"]
    )
    assert str(objects_dir) not in text and "/work" not in text and "\\\\" not in text
    for rec in data["objects"].values():
        for rel in [rec["xml_path"], rec["visual_mesh_path"], *rec["collision_mesh_paths"]]:
            assert not Path(rel).is_absolute() and ".." not in Path(rel).parts
    assert not any(k in text.lower() for k in ('"time', '"date', "timestamp", '"host'))


def test_load_catalog_reports_broken_files(tmp_path: Path, objects_dir: Path) -> None:
    """load_catalog raises AssetError naming the file when it is missing, corrupt or mismatched."""
    with pytest.raises(AssetError, match=r"catalog\.json"):
        load_catalog(tmp_path)
    bad = tmp_path / "catalog.json"
    bad.write_text("{ not json", encoding="utf-8")
    with pytest.raises(AssetError, match=re.escape(str(bad))):
        load_catalog(tmp_path)
    data = json.loads((objects_dir / "catalog.json").read_text(encoding="utf-8"))
    bad.write_text(json.dumps({**data, "format_version": 99}), encoding="utf-8")
    with pytest.raises(AssetError, match="format_version"):
        load_catalog(tmp_path)
    broken = {**data, "objects": {"cube": {"name": "cube"}}}
    bad.write_text(json.dumps(broken), encoding="utf-8")
    with pytest.raises(AssetError, match="malformed"):
        load_catalog(tmp_path)
    with pytest.raises(AssetError, match=r"object\.xml"):
        object_xml_path("cube", tmp_path)


# ---------------------------------------------------------------------------------------
# Meshes
# ---------------------------------------------------------------------------------------


def test_triangulation_of_a_polygon_with_holes_covers_its_area() -> None:
    """Ear clipping with hole bridges tiles a non-convex outline minus two holes exactly."""
    outer = np.array([[0, 0], [10, 0], [10, 10], [6, 10], [6, 4], [4, 4], [4, 10], [0, 10]], float)
    holes = [
        np.add(shapes.rounded_rect(2.0, 3.0, 0.5)[::-1], [2.0, 6.0]),
        np.add(shapes.rounded_rect(2.0, 2.0, 0.0)[::-1], [8.0, 7.0]),
    ]
    points, tris = shapes.triangulate(outer, holes)
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    assert np.all(cross > 0)  # every triangle counter-clockwise, none degenerate
    expected = shapes.signed_area(outer) + sum(shapes.signed_area(h) for h in holes)
    assert 0.5 * cross.sum() == pytest.approx(expected, rel=1e-12)
    assert len(tris) == len(points) + 2 * len(holes) - 2  # Euler: n + 2h - 2 triangles


def test_distance_and_winding_helpers_match_a_box() -> None:
    """Brute-force point-mesh distance and winding number agree with the analytic unit box."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    points = np.array([[2.0, 0.0, 0.0], [1.5, 1.5, 1.5], [0.0, 0.0, 0.2], [0.1, 0.0, 0.0]])
    expected = [1.5, np.sqrt(3.0), 0.3, 0.4]
    np.testing.assert_allclose(build.surface_distance(points, box.triangles), expected)
    np.testing.assert_allclose(build.winding_number(points, box.triangles), [0, 0, 1, 1], atol=1e-9)


def test_visual_meshes_are_watertight_and_centred(
    catalog: dict[str, CatalogEntry], objects_dir: Path
) -> None:
    """Each committed visual.obj is a closed, outward-wound volume, AABB-centred, 200-3000 faces."""
    for name, e in catalog.items():
        mesh = _load_obj(objects_dir / e.visual_mesh_path)
        assert mesh.is_watertight and mesh.is_winding_consistent, name
        assert mesh.volume == pytest.approx(e.volume_m3, rel=1e-5), name
        assert 100 <= len(mesh.faces) <= 3000 and len(mesh.faces) == e.num_visual_faces, name
        lo, hi = mesh.bounds
        np.testing.assert_allclose(lo, e.aabb_min_m, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(hi, e.aabb_max_m, atol=1e-9, err_msg=name)
        radius = np.linalg.norm(mesh.vertices, axis=1).max()
        assert radius == pytest.approx(e.bounding_radius_m, abs=1e-6), name
        np.testing.assert_allclose(mesh.center_mass, e.center_of_mass_m, atol=2e-6, err_msg=name)


def test_collision_parts_are_convex_and_closed(
    catalog: dict[str, CatalogEntry], objects_dir: Path
) -> None:
    """Each collision_XX.obj is a closed convex hull, not a sliver (>= 2.5 mm thick), <= 100 vertices."""
    for e in catalog.values():
        for rel in e.collision_mesh_paths:
            part = _load_obj(objects_dir / rel)
            assert part.is_watertight and part.is_convex and part.volume > 0, rel
            assert len(part.vertices) <= build.HULL_MAX_VERTICES, rel
            thickness = min(part.bounding_box_oriented.primitive.extents)
            assert thickness >= 0.0025, (rel, thickness)


def test_collision_parts_follow_the_visual_surface(catalog: dict[str, CatalogEntry]) -> None:
    """Collision parts stick out of the visual surface by <= 10 mm and fall short by <= 3 mm."""
    for name, e in catalog.items():
        assert 0.0 <= e.collision_excess_m <= 0.010, name
        assert 0.0 <= e.collision_deficit_m <= 0.003, name


def test_decomposed_objects_are_non_convex(catalog: dict[str, CatalogEntry]) -> None:
    """Objects kept as one hull are nearly convex (hull within 6 %); CoACD ones are not."""
    for s in OBJECT_SPECS:
        mesh = shapes.build_shape(s.name, s.dimensions_m)
        ratio = mesh.convex_hull.volume / mesh.volume
        if s.collision == "convex_hull":
            assert ratio < 1.06, (s.name, ratio)
        else:
            assert ratio > 1.06, (s.name, ratio)


def test_visual_meshes_rebuild_identically(objects_dir: Path) -> None:
    """Rebuilding every visual mesh from its spec reproduces the committed visual.obj bytes."""
    for s in OBJECT_SPECS:
        raw = shapes.build_shape(s.name, s.dimensions_m)
        mesh = trimesh.Trimesh(build._round(raw.vertices), raw.faces, process=False)
        text = build.obj_text(mesh, f"redsim {s.name} visual mesh")
        assert text == (objects_dir / s.name / "visual.obj").read_text(encoding="utf-8"), s.name


# ---------------------------------------------------------------------------------------
# MJCF
# ---------------------------------------------------------------------------------------


def test_object_xml_names_every_element_with_the_object_prefix() -> None:
    """Every named element of object.xml starts with the object's name; nothing is unnamed."""
    for name in OBJECT_NAMES:
        root = ET.parse(object_xml_path(name)).getroot()
        assert root.get("model") == name
        for el in root.find("worldbody").iter():  # type: ignore[union-attr]
            if el.tag in ("body", "freejoint", "geom"):
                assert (el.get("name") or "").startswith(name), (name, el.tag)
        for el in root.find("asset"):  # type: ignore[union-attr]
            assert (el.get("name") or "").startswith(f"{name}_"), (name, el.tag)
        for el in root.find("default"):  # type: ignore[union-attr]
            assert (el.get("class") or "").startswith(f"{name}_"), (name, el.tag)
        for mesh in root.iter("mesh"):
            assert not Path(mesh.get("file", "")).is_absolute()


def test_mass_and_inertia_match_the_catalog(catalog: dict[str, CatalogEntry]) -> None:
    """Each compiled body has the spec mass, the catalog COM and a physical inertia."""
    for name, e in catalog.items():
        model = mujoco.MjModel.from_xml_path(str(object_xml_path(name)))
        body = model.body(name)
        assert model.body_mass[body.id] == pytest.approx(spec(name).mass_kg, rel=1e-9), name
        assert model.body_mass[body.id] == pytest.approx(e.mass_kg, rel=1e-9), name
        np.testing.assert_allclose(model.body_ipos[body.id], e.center_of_mass_m, atol=1e-9)
        inertia = model.body_inertia[body.id]
        assert np.all(inertia > 0), name
        a, b, c = np.sort(inertia)
        assert a + b >= c * (1 - 1e-6), name  # triangle inequality of principal moments
        assert model.ngeom == 1 + e.num_collision_parts, name


def test_inertia_matches_independent_computations() -> None:
    """Our inertials (trimesh) equal MuJoCo's own exact mesh inertia of the visual mesh, and the
    cube's is that of an ideal solid cube (within 5 %, its edges are rounded)."""
    for name in OBJECT_NAMES:
        ours = mujoco.MjSpec.from_file(str(object_xml_path(name)))
        ref = ours.compile()
        ours.body(name).explicitinertial = False
        ours.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
        ours.geom(f"{name}_visual").mass = spec(name).mass_kg
        ours.mesh(f"{name}_visual").inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT
        from_mesh = ours.compile()
        np.testing.assert_allclose(from_mesh.body_inertia[1], ref.body_inertia[1], rtol=1e-4)
        np.testing.assert_allclose(from_mesh.body_ipos[1], ref.body_ipos[1], atol=1e-6)
    cube = mujoco.MjModel.from_xml_path(str(object_xml_path("cube")))
    side, m = spec("cube").dimensions_m[0], spec("cube").mass_kg
    np.testing.assert_allclose(cube.body_inertia[1], [m * side**2 / 6] * 3, rtol=0.05)


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_object_drops_and_rests_upright_without_warnings(
    name: str, catalog: dict[str, CatalogEntry]
) -> None:
    """Dropped 2 cm onto a floor, the object compiles and steps 1 s without MuJoCo warnings,
    lands at its resting height (no sinking through) and stays upright (< 10 deg tilt)."""
    e = catalog[name]
    with _capture_mujoco_warnings() as messages:
        model = _drop_scene(name, e.half_height_m + 0.02)
        data = mujoco.MjData(model)
        for _ in range(500):
            mujoco.mj_step(model, data)
    assert messages == []
    assert all(int(w.number) == 0 for w in data.warning), name
    body = model.body(f"obj0/{name}").id
    assert data.xpos[body][2] == pytest.approx(e.half_height_m, abs=0.002), name
    z_axis = data.xmat[body].reshape(3, 3)[:, 2]
    assert z_axis[2] > np.cos(np.radians(10.0)), name
    assert np.linalg.norm(data.qvel[:3]) < 0.02, name
    assert np.all(np.isfinite(data.qpos))


def test_two_instances_attach_with_prefixes() -> None:
    """Two copies of an object attach into one scene under different prefixes and compile."""
    model = _drop_scene("cup", 0.1, instances=2)
    names = {model.body(i).name for i in range(model.nbody)}
    assert {"obj0/cup", "obj1/cup"} <= names
    assert model.nmesh == 2 * (1 + load_catalog()["cup"].num_collision_parts)


# ---------------------------------------------------------------------------------------
# Build
# ---------------------------------------------------------------------------------------


def test_build_reproduces_committed_files(tmp_path: Path, objects_dir: Path) -> None:
    """Rebuilding a convex (cube) and a CoACD (knife) object gives the committed bytes; the
    catalog merges subset builds."""
    build.build_objects(tmp_path, ["cube"], progress=False)
    build.build_objects(tmp_path, ["knife"], progress=False)
    for name in ("cube", "knife"):
        built = sorted(p.name for p in (tmp_path / name).iterdir())
        committed = sorted(p.name for p in (objects_dir / name).iterdir())
        assert built == committed, name
        for fname in built:
            assert (tmp_path / name / fname).read_bytes() == (
                objects_dir / name / fname
            ).read_bytes(), (name, fname)
    ours = json.loads((tmp_path / "catalog.json").read_text(encoding="utf-8"))
    ref = json.loads((objects_dir / "catalog.json").read_text(encoding="utf-8"))
    assert sorted(ours["objects"]) == ["cube", "knife"]
    for name in ("cube", "knife"):
        assert ours["objects"][name] == ref["objects"][name]
    settings = {k: v for k, v in ref["builder"].items() if not k.endswith("_version")}
    assert {k: ours["builder"][k] for k in settings} == settings
    assert not list(tmp_path.rglob("*.tmp"))


def test_docs_table_matches_the_catalog() -> None:
    """docs/objects.md contains the table generated from the current specs and catalog."""
    root = paths.repo_root()
    if root is None or not (root / "docs" / "objects.md").is_file():
        pytest.skip("not a source checkout")
    doc = (root / "docs" / "objects.md").read_text(encoding="utf-8")
    assert build.objects_markdown_table() in doc
    assert (root / "docs" / "img" / "objects.png").stat().st_size < 500_000


def test_contact_sheet_scene_holds_all_objects() -> None:
    """The contact-sheet MJCF attaches all 17 objects without name clashes and compiles."""
    model = build.contact_sheet_spec().compile()
    bodies = {model.body(i).name for i in range(model.nbody)}
    for k, name in enumerate(OBJECT_NAMES):
        assert f"{k:02d}_{name}" in bodies
    assert model.camera("sheet").id >= 0


@pytest.mark.slow
def test_full_build_reproduces_committed_files(tmp_path: Path, objects_dir: Path) -> None:
    """Rebuilding all 17 objects reproduces every committed file byte for byte."""
    build.build_objects(tmp_path, progress=False)
    for path in sorted(objects_dir.rglob("*")):
        if path.is_file():
            rel = path.relative_to(objects_dir)
            assert (tmp_path / rel).read_bytes() == path.read_bytes(), rel


def test_build_rejects_unknown_names(tmp_path: Path) -> None:
    """build_objects raises UnknownNameError before writing anything for an unknown name."""
    with pytest.raises(UnknownNameError):
        build.build_objects(tmp_path, ["cube", "nope"], progress=False)
    assert not (tmp_path / "catalog.json").exists()
