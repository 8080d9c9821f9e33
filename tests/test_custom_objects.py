"""User objects: `redsim assets add` from a mesh made here, to a benchmark run on it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from redsim import paths
from redsim.assets import catalog
from redsim.assets.custom import add_object, repair_mesh
from redsim.cli import main
from redsim.errors import AssetError, InvalidValueError, UnknownNameError


def _banana() -> trimesh.Trimesh:
    """A bent capsule (not convex: it needs CoACD parts), in millimetres."""
    m = trimesh.creation.capsule(height=60.0, radius=14.0, count=[16, 16])
    v = m.vertices.copy()
    v[:, 0] += 0.012 * v[:, 2] ** 2  # bend along x
    return trimesh.Trimesh(v, m.faces, process=False)


@pytest.fixture()
def assets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private copy of the assets (the shipped catalog is never touched)."""
    copy = tmp_path / "assets"
    shutil.copytree(paths.assets_dir(), copy)
    monkeypatch.setenv("REDSIM_ASSETS", str(copy))
    return copy


def test_repair_merges_drops_and_refuses_open_meshes(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    # split every vertex per face (as STL stores them) and add a zero-area face
    v = box.vertices[box.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    f = np.vstack([f, [[0, 0, 1]]])
    fixed, changes = repair_mesh(trimesh.Trimesh(v, f, process=False))
    assert fixed.is_watertight and changes["merged_vertices"] > 0 and changes["dropped_faces"] >= 1
    assert np.isclose(fixed.volume, 0.05 * 0.04 * 0.03)
    # a big open region cannot be closed: one clear error
    sphere = trimesh.creation.icosphere(subdivisions=2)
    keep = sphere.triangles_center[:, 2] < 0.3
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    with pytest.raises(AssetError, match="not a closed surface"):
        repair_mesh(open_mesh, "cup.stl")


def test_a_mesh_becomes_an_object_and_a_benchmark_runs_on_it(
    assets: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mesh_file = tmp_path / "banana.stl"
    _banana().export(mesh_file)
    assert main(["assets", "add", "banana", "--mesh", str(mesh_file), "--scale", "0.001",
                 "--mass", "0.12", "--friction", "0.6"]) == 0  # fmt: skip
    assert "added banana (class 18)" in capsys.readouterr().out
    assert catalog.object_names()[-1] == "banana" and catalog.class_id("banana") == 18
    rec = json.loads((assets / "objects" / "catalog.json").read_text())["objects"]["banana"]
    assert rec["collision"] == "coacd" and rec["num_collision_parts"] >= 2
    assert rec["mass_kg"] == 0.12 and rec["custom"] is True
    assert np.all(np.isfinite(rec["dimensions_m"])) and 0.05 < max(rec["dimensions_m"]) < 0.12
    entry = catalog.load_catalog()["banana"]
    assert entry.class_id == 18 and (assets / "objects" / entry.xml_path).is_file()
    # a second object takes the next id; names are checked
    cube_file = tmp_path / "block.obj"
    trimesh.creation.box(extents=(40.0, 30.0, 20.0)).export(cube_file)
    rec2 = add_object("block", cube_file, height_m=0.03, density=600.0)
    assert rec2["class_id"] == 19 and rec2["collision"] == "convex_hull"
    assert np.isclose(rec2["dimensions_m"][2], 0.03)
    with pytest.raises(InvalidValueError, match="RED object"):
        add_object("cola", cube_file)
    with pytest.raises(InvalidValueError, match="already in the catalog"):
        add_object("block", cube_file)
    with pytest.raises(InvalidValueError, match="lower-case"):
        add_object("Bad Name", cube_file)
    # rebuilding a RED object keeps the user records
    from redsim.assets import build

    build.build_objects(assets / "objects", ["cube"], progress=False)
    assert {"banana", "block"} <= set(catalog.object_names())
    # the benchmark runs on it by name, in spawned workers too
    out = tmp_path / "run"
    assert main(["bench", "--task", "single_object", "--objects", "banana,block", "--policy",
                 "initial", "--planner", "oracle", "--trials", "2", "--workers", "2",
                 "--resolution", "120x160", "--out", str(out), "--quiet"]) == 0  # fmt: skip
    records = [json.loads(x) for x in (out / "trials.jsonl").read_text().splitlines()]
    assert sorted(r["target"]["name"] for r in records) == ["banana", "block"]
    assert all("error" not in r for r in records), [r.get("error") for r in records]
    with pytest.raises(UnknownNameError, match="banana"):
        catalog.spec("bananas")


def test_a_dataset_with_an_object_this_catalog_lacks_still_reads(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """Names and class ids come from the dataset's manifest: a user object added on another
    machine reads with its own id (the scene just cannot be rebuilt in MuJoCo here)."""
    from redsim.dataset.readers import open_dataset

    copy = tmp_path / "ds"
    shutil.copytree(dataset_dir, copy)
    manifest = json.loads((copy / "dataset.json").read_text())
    sid = manifest["scenes"][0]
    scene_file = copy / "scenes" / sid / "scene.json"
    scene = json.loads(scene_file.read_text())
    old = scene["objects"][0]["name"]
    scene["objects"][0]["name"] = "mystery_mug"
    scene_file.write_text(json.dumps(scene))
    manifest["objects"]["mystery_mug"] = {"class_id": 40, "dimensions_m": [0.1] * 3, "mass_kg": 0.2}
    (copy / "dataset.json").write_text(json.dumps(manifest))
    info = open_dataset(copy).scene_info(sid)
    assert info.scene is None and info.names[0] == "mystery_mug" and info.class_ids[0] == 40
    assert old not in info.names[:1]
    manifest["objects"]["mystery_mug"]["class_id"] = "forty"
    (copy / "dataset.json").write_text(json.dumps(manifest))
    from redsim.errors import DatasetError

    with pytest.raises(DatasetError, match=r"1\.\.255"):
        open_dataset(copy).scene_info(sid)
