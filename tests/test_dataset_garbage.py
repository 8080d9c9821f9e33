"""Garbage in a dataset is one clear error or a verify failure, never served silently."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from redsim.dataset import inspect
from redsim.dataset.export import export
from redsim.dataset.readers import open_dataset, red_view_paths
from redsim.errors import DatasetError


@pytest.fixture(scope="module")
def red_dir(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("red") / "red"
    export(dataset_dir, out, progress=False)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("cache"))
    return dst


@pytest.mark.parametrize("value", [1.7, math.nan, -0.5, "0.5", True])
def test_red_visibility_out_of_range_or_of_the_wrong_type(
    red_dir: Path, tmp_path: Path, value: object
) -> None:
    """A visibility outside [0, 1], NaN, a string or a boolean in vis_demo.json is one
    DatasetError naming the file and the object (verify used to say OK; a string raised a raw
    traceback)."""
    root = _copy(red_dir, tmp_path / "red")
    reader = open_dataset(root)
    group = reader.scene_ids[0]
    path = red_view_paths(reader.scene_dir(group), 5)["visibility"]
    vis = json.loads(path.read_text())
    name = next(iter(vis))
    vis[name] = value
    path.write_text(json.dumps(vis))
    with pytest.raises(DatasetError, match=rf"vis_demo\.json.*{name}.*valid: a number in \[0, 1\]"):
        open_dataset(root).view(group, 5)
    assert not inspect.verify(root).ok


@pytest.mark.parametrize("kind", ["metres", "nan", "negative"])
def test_red_depth_that_is_not_millimetres(red_dir: Path, tmp_path: Path, kind: str) -> None:
    """Float metres, NaN or negative depth in a .npy is refused with the file's name."""
    root = _copy(red_dir, tmp_path / "red")
    reader = open_dataset(root)
    group = reader.scene_ids[0]
    path = red_view_paths(reader.scene_dir(group), 7)["depth"]
    mm = np.load(path)
    bad = {
        "metres": mm.astype(np.float32) / 1000.0,
        "nan": np.full(mm.shape, np.nan, dtype=np.float32),
        "negative": -mm.astype(np.int32) - 1,
    }[kind]
    np.save(path, bad)
    with pytest.raises(DatasetError, match=r"depth file .*_depth_.*\.npy"):
        open_dataset(root).view(group, 7)


def test_one_odd_depth_file_does_not_set_the_resolution(red_dir: Path, tmp_path: Path) -> None:
    """The first depth file of the wrong shape is blamed alone; the other views read fine."""
    root = _copy(red_dir, tmp_path / "red")
    reader = open_dataset(root)
    group = reader.scene_ids[0]
    first = sorted((reader.scene_dir(group) / "depth").glob("*.npy"))[0]
    np.save(first, np.zeros((10, 10), dtype=np.uint16))
    again = open_dataset(root)
    assert (again.intrinsics.height, again.intrinsics.width) == (120, 160)
    problems = inspect.verify(root).problems
    assert len(problems) == 1 and first.name in problems[0]


def test_red_verify_names_an_object_visible_without_pixels(red_dir: Path, tmp_path: Path) -> None:
    """An object listed as visible in a view whose class mask has none of its pixels (an extra
    object) fails verify, naming the view and the class."""
    root = _copy(red_dir, tmp_path / "red")
    reader = open_dataset(root)
    group = reader.scene_ids[0]
    info = reader.scene_info(group)
    v = int(np.argmin(reader.visibility_table(group)[:, 0]))  # a view where object 0 is least seen
    path = red_view_paths(reader.scene_dir(group), v)["modal"]
    import cv2

    mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    mask[mask == info.class_ids[0]] = 0
    cv2.imwrite(str(path), mask)
    vis_path = red_view_paths(reader.scene_dir(group), v)["visibility"]
    vis = json.loads(vis_path.read_text())
    vis[info.names[0]] = 0.5
    vis_path.write_text(json.dumps(vis))
    problems = inspect.verify(root).problems
    assert any(f"class {info.class_ids[0]} has visibility" in p for p in problems), problems


def test_our_layout_corrupt_views_are_warned_repaired_and_never_stale(
    dataset_dir: Path, tmp_path: Path
) -> None:
    """A same-size corruption of one view: the simulator warns that it leaves the view out
    (it used to drop it silently); `generate --repair` redoes that view (a plain resume wrote
    nothing); the repaired dataset verifies and the simulator builds a new cache for it (its
    cache was keyed on dataset.json alone, so a repaired view stayed missing)."""
    from redsim.dataset import generate as gen
    from redsim.envs import EmbodiedSimulator
    from tests.conftest import DATASET_CONFIG

    root = _copy(dataset_dir, tmp_path / "ds")
    sid = open_dataset(root).scene_ids[1]
    depth = root / "scenes" / sid / "views" / "033_depth.png"
    data = bytearray(depth.read_bytes())
    data[40:60] = b"\xff" * 20
    depth.write_bytes(bytes(data))
    with pytest.warns(RuntimeWarning, match="1 of 540 views are missing or unreadable"):
        broken = EmbodiedSimulator(root, cache_dir=tmp_path / "cache")
    assert not broken.present[1, 33] and broken.present.sum() == 539
    assert gen.generate(root, DATASET_CONFIG, progress=False).views_written == 0
    report = gen.generate(root, DATASET_CONFIG, progress=False, repair=True)
    assert report.views_written == 1 and inspect.verify(root).ok
    fixed = EmbodiedSimulator(root, cache_dir=tmp_path / "cache")
    assert fixed.cache_dir != broken.cache_dir and fixed.present.all()
