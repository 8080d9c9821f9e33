"""Bad input gets one clear error and nothing is lost (the reproductions of issue 16)."""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
from pathlib import Path

import pytest

from redsim.benchmark.runner import BenchConfig, _exclusive, run_benchmark
from redsim.episode.tasks import TaskSpecError, parse_task
from redsim.errors import DatasetError, InvalidValueError, RedsimError
from redsim.scene import Scene


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"name": "../../../x"}, "name"),
        ({"name": "x", "success": {"lift_height_m": math.nan}}, "lift_height_m"),
        ({"name": "x", "success": {"hold_s": math.inf}}, "hold_s"),
        ({"name": "x", "success": {"hold_s": 100000.0}}, "hold_s"),
        ({"name": "x", "success": {"abort_force_n": -1.0}}, "abort_force_n"),
        ({"name": "x", "scenes": {"objects": ["cube"], "num_objects": [3, 8]}}, "num_objects"),
        ({"name": "x", "episode": {"delta": math.nan}}, "delta"),
    ],
)
def test_task_values_that_cannot_run_are_refused(doc: dict, match: str) -> None:
    """A task name that would write outside --out, NaN/inf or endless holds, and an object list
    shorter than the objects asked per scene are each one TaskSpecError naming file and key."""
    with pytest.raises(TaskSpecError, match=rf"spec\.toml.*{match}"):
        parse_task(doc, "spec.toml")


def _scene_doc() -> dict:
    return {"format_version": 1, "seed": 1, "objects": [
        {"instance_id": 1, "name": "cube", "class_id": 1, "pos": [0, 0, 0.025], "quat": [1, 0, 0, 0]}
    ]}  # fmt: skip


def test_scene_json_without_objects_or_with_a_zero_quaternion_is_refused(tmp_path: Path) -> None:
    """Scene files that used to reach the renderer as raw ValueErrors name the file instead."""
    good = Scene.from_dict(_scene_doc(), "ok.json")
    assert len(good.objects) == 1
    empty = {**_scene_doc(), "objects": []}
    with pytest.raises(InvalidValueError, match=r"empty\.json.*at least one object"):
        Scene.from_dict(empty, "empty.json")
    zero = _scene_doc()
    zero["objects"][0]["quat"] = [0, 0, 0, 0]
    path = tmp_path / "zero.json"
    path.write_text(json.dumps(zero))
    with pytest.raises(InvalidValueError, match=r"zero\.json.*unit quaternion"):
        Scene.load(path)


def test_dataset_names_cannot_point_outside_the_dataset(dataset_dir: Path, tmp_path: Path) -> None:
    """A manifest scene id or a view record's file name with path parts is refused, never read."""
    from redsim.dataset.readers import open_dataset

    root = tmp_path / "ds"
    shutil.copytree(dataset_dir, root, ignore=shutil.ignore_patterns("cache"))
    manifest = json.loads((root / "dataset.json").read_text())
    sid = manifest["scenes"][0]
    record_path = root / "scenes" / sid / "views" / "000.json"
    record = json.loads(record_path.read_text())
    record["files"]["depth"]["name"] = "../../../../etc/hostname"
    record_path.write_text(json.dumps(record))
    with pytest.raises(DatasetError, match="names its depth file"):
        open_dataset(root).view(sid, 0)
    manifest["scenes"][0] = "../../EVIL"
    (root / "dataset.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="not a plain folder name"):
        open_dataset(root)


def test_an_env_over_a_scene_without_views_fails_at_once(dataset_dir: Path, tmp_path: Path) -> None:
    """A dataset scene with no usable view (an interrupted generation) makes the viewpoint env
    raise one DatasetError naming the scene, instead of reset() looping forever."""
    from redsim.envs import EmbodiedSimulator, ViewpointEnv, ViewpointTaskConfig

    root = tmp_path / "ds"
    shutil.copytree(dataset_dir, root, ignore=shutil.ignore_patterns("cache"))
    sid = json.loads((root / "dataset.json").read_text())["scenes"][0]
    for f in (root / "scenes" / sid / "views").glob("*.json"):
        f.unlink()
    (root / "scenes" / sid / "complete.json").unlink(missing_ok=True)
    sim = EmbodiedSimulator(root, cache_dir=tmp_path / "cache")
    with pytest.raises(DatasetError, match=rf"{sid}.*no usable view"):
        ViewpointEnv(sim, ViewpointTaskConfig(split="all"), seed=0)


def test_one_output_folder_one_run_and_files_follow_the_umask(tmp_path: Path) -> None:
    """A second run on an --out another run holds fails at once (it would run the same trials
    twice); atomically written files get the umask's mode, not mkstemp's 0600."""
    from redsim import io

    out = tmp_path / "out"
    out.mkdir()
    config = BenchConfig("single_object", ("initial",), ("oracle",), ("oracle",), 1)
    with _exclusive(out), pytest.raises(RedsimError, match="in use by another redsim bench"):
        run_benchmark(config, out, progress=False)
    old = os.umask(0o022)
    try:
        path = io.atomic_write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
