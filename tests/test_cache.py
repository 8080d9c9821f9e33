"""The shared scene cache: versioned by code and assets, rebuilt when damaged, same records."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from redsim import cache, paths
from redsim.cli import main
from redsim.episode.scenes import scene_key, target_feasible, trial_scene
from redsim.episode.tasks import load_task


def test_the_version_follows_the_code_the_entries_are_computed_with() -> None:
    """The hashed sources are the import closure of sampling, rendering and the oracle's
    check, and not the learned parts (a new GPD or policy keeps the cache)."""
    files = {p.relative_to(paths.PACKAGE_DIR).as_posix() for p in cache.source_files()}
    for needed in (
        "scene/sampling.py",
        "scene/compose.py",
        "render.py",
        "occlusion.py",
        "episode/scenes.py",
        "episode/grasp.py",
        "grasping/oracle.py",
        "grasping/hand.py",
        "control/physics.py",
        "control/executor.py",
        "control/collision.py",
        "assets/robot.py",
    ):
        assert needed in files, needed
    for unrelated in ("grasping/gpd.py", "grasping/classifier.py", "policies/learned.py"):
        assert unrelated not in files, unrelated
    assert len(cache.version()) == 16


def test_the_version_changes_with_the_assets(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = cache.version()
    copy = tmp_path / "assets"
    shutil.copytree(paths.assets_dir(), copy)
    catalog = copy / "objects" / "catalog.json"
    catalog.write_text(catalog.read_text() + "\n")
    monkeypatch.setenv("REDSIM_ASSETS", str(copy))
    assert cache.version() != before
    monkeypatch.delenv("REDSIM_ASSETS")
    assert cache.version() == before


def test_the_root_follows_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("REDSIM_CACHE", str(tmp_path / "c"))
    assert cache.cache_root() == (tmp_path / "c").resolve()
    assert cache.scene_cache_dir() == (tmp_path / "c").resolve() / "scenes" / cache.version()
    monkeypatch.setenv("REDSIM_CACHE", "off")
    assert cache.cache_root() is None and cache.scene_cache_dir() is None
    assert cache.info() == {"root": None, "enabled": False, "versions": []}
    monkeypatch.delenv("REDSIM_CACHE")
    assert cache.cache_root() is not None and cache.cache_root().name == "redsim"


def test_entries_are_reused_rebuilt_when_damaged_and_cleared(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A cached scene reads back equal; a torn or foreign entry is rebuilt, not trusted;
    `redsim cache info|clear` report and remove it (stale versions alone with --stale)."""
    monkeypatch.setenv("REDSIM_CACHE", str(tmp_path))
    folder = cache.scene_cache_dir()
    assert folder is not None
    task = load_task("single_object")
    scene, table = trial_scene(task, 0, folder)
    path = folder / f"scene_{scene_key(task, 0)}.json"
    assert path.is_file()
    again, table2 = trial_scene(task, 0, folder)
    assert again.to_dict() == scene.to_dict() and np.array_equal(table, table2)
    # a foreign entry under this name (another seed) is not trusted
    data = json.loads(path.read_text())
    data["seed"] += 1
    data["visibility"] = np.zeros_like(table).tolist()
    path.write_text(json.dumps(data))
    _, rebuilt = trial_scene(task, 0, folder)
    assert np.array_equal(rebuilt, table)
    path.write_text(path.read_text()[:100])  # torn
    _, rebuilt = trial_scene(task, 0, folder)
    assert np.array_equal(rebuilt, table)
    target = scene.objects[0].instance_id
    feasible = target_feasible(task, 0, scene, target, folder)
    grasp_file = folder / f"scene_{scene_key(task, 0)}_grasp_{target}.json"
    assert json.loads(grasp_file.read_text())["oracle_grasp"] is feasible
    stale = tmp_path / "scenes" / "0000000000000000"
    stale.mkdir()
    (stale / "scene_x.json").write_text("{}")
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert "1 scenes, 1 feasibility answers" in out and "stale" in out
    assert main(["cache", "clear", "--stale"]) == 0
    assert not stale.exists() and path.is_file()
    assert "removed 1 files" in capsys.readouterr().out
    assert main(["cache", "info", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [v["current"] for v in report["versions"]] == [True]
    assert main(["cache", "clear"]) == 0
    assert not folder.exists()
    monkeypatch.setenv("REDSIM_CACHE", "off")
    assert main(["cache", "clear"]) == 2  # one clear error: nothing to clear
