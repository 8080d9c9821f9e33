"""RED-format datasets: generation, determinism, resume after kill -9, readers, export, verify."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from redsim import geometry as geo
from redsim.dataset import format as fmt
from redsim.dataset import generate as gen
from redsim.dataset import inspect
from redsim.dataset.export import export
from redsim.dataset.readers import RedOriginalReader, RedsimReader, open_dataset
from redsim.errors import DatasetError, RedsimError
from tests.conftest import DATASET_CONFIG as CONFIG


def _files(root: Path) -> dict[str, bytes]:
    """Every dataset file's bytes; dataset.json without its commit (the generator's checkout may
    change between two runs of one test session while code is being committed)."""
    out = {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and "cache" not in p.relative_to(root).parts
    }
    manifest = json.loads(out.pop("dataset.json"))
    manifest["generator"].pop("commit")
    out["dataset.json"] = json.dumps(manifest, sort_keys=True).encode()
    return out


def test_layout_and_manifest(dataset_dir: Path) -> None:
    """Every scene has scene.json, 180 complete views (4 images + record) and complete.json; the
    manifest holds format, config, commit, intrinsics, grid, catalog and a 70/15/15 split."""
    manifest = json.loads((dataset_dir / "dataset.json").read_text())
    assert manifest["format"] == "redsim-red" and manifest["format_version"] == 1
    assert manifest["generator"]["config"]["seed"] == 5 and "commit" in manifest["generator"]
    assert manifest["intrinsics"]["width"] == 160 and len(manifest["objects"]) == 17
    assert manifest["viewpoint_grid"]["elevations_deg"] == [30, 40, 50, 60, 70]
    splits = manifest["splits"]
    assert sorted(splits["train"] + splits["val"] + splits["test"]) == manifest["scenes"]
    assert len(splits["val"]) == 1 and len(splits["test"]) == 1
    for sid in manifest["scenes"]:
        folder = dataset_dir / "scenes" / sid
        assert (folder / "scene.json").is_file() and (folder / "complete.json").is_file()
        assert len(list((folder / "views").glob("*.json"))) == 180
        assert len(list((folder / "views").glob("*_rgb.jpg"))) == 180


def test_same_seed_same_files_whatever_the_workers(dataset_dir: Path, tmp_path: Path) -> None:
    """One worker writes byte-identical files to two workers for the same seed."""
    serial = tmp_path / "serial"
    gen.generate(serial, CONFIG, workers=1, progress=False)
    assert _files(serial) == _files(dataset_dir)


def test_resume_after_kill_9_loses_nothing(dataset_dir: Path, tmp_path: Path) -> None:
    """A generation killed with SIGKILL mid-scene resumes and ends byte-identical to an
    uninterrupted run; no reader accepts a half-written view meanwhile."""
    root = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "redsim.cli",
        "dataset",
        "generate",
        "--out",
        str(root),
        "--scenes",
        "3",
        "--seed",
        "5",
        "--workers",
        "1",
        "--resolution",
        "120x160",
        "--quiet",
    ]
    proc = subprocess.Popen(
        cmd, env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 120
    first = root / "scenes" / "scene_0000" / "views"
    while time.time() < deadline and len(list(first.glob("*.json"))) < 40:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list(first.glob("*.json")))
    assert 0 < done < 180, "the kill should land in the middle of the first scene"
    reader = RedsimReader(root)
    for v in range(180):  # every record present is whole and its images are readable
        if gen.view_done(root, "scene_0000", v):
            reader.view("scene_0000", v, rgb=True, amodal=True)
    report = gen.generate(root, CONFIG, workers=1, progress=False)
    assert report.scenes_written == 3 and report.views_written == 3 * 180 - done
    assert _files(root) == _files(dataset_dir)
    assert not list(root.rglob("*.tmp"))


def test_visibility_equals_pixel_count_and_amodal_contains_modal(dataset_dir: Path) -> None:
    """Stored psi equals visible / amodal pixel counts by brute force, and modal is inside amodal."""
    reader = open_dataset(dataset_dir)
    for sid in reader.scene_ids:
        for v in (0, 37, 91, 179):
            view = reader.view(sid, v, amodal=True)
            assert view.modal is not None and view.amodal is not None
            h, w = view.modal.shape
            for row, iid in enumerate(view.instance_ids):
                visible = sum(int(view.modal[y, x] == iid) for y in range(h) for x in range(w))
                full = sum(int(view.amodal[row, y, x]) for y in range(h) for x in range(w))
                expected = visible / full if full else 0.0
                assert view.visibility[row] == pytest.approx(expected, abs=1e-12)
                assert not np.any((view.modal == iid) & ~view.amodal[row])


def test_occlusion_order_reproduces_modal(dataset_dir: Path) -> None:
    """Stacking amodal masks in the stored back-to-front order reproduces the modal mask: on
    99 % of the object pixels on average, and on at least 90 % in every view (objects that
    occlude each other in turn, like a mug in a tape ring, have no exact order)."""
    from redsim.occlusion import paint

    reader = open_dataset(dataset_dir)
    agreement = []
    for sid in reader.scene_ids:
        for v in range(0, 180, 15):
            view = reader.view(sid, v, amodal=True)
            assert view.occlusion is not None and view.amodal is not None and view.modal is not None
            covered = view.amodal.any(axis=0)
            if covered.any():
                painted = paint(view.amodal, view.instance_ids, view.occlusion.order)
                agreement.append((painted[covered] == view.modal[covered]).mean())
            for front, back, pixels in view.occlusion.pairs:
                assert front in view.instance_ids and back in view.instance_ids and pixels > 0
    assert np.mean(agreement) >= 0.99 and min(agreement) >= 0.9, agreement


def test_verify_passes_then_names_every_broken_file(dataset_dir: Path, tmp_path: Path) -> None:
    """verify passes a whole dataset and lists exactly the missing and corrupted files."""
    assert inspect.verify(dataset_dir).ok
    broken = tmp_path / "broken"
    shutil.copytree(dataset_dir, broken, ignore=shutil.ignore_patterns("cache"))
    (broken / "scenes/scene_0001/views/007_depth.png").unlink()
    amodal = broken / "scenes/scene_0002/views/100_amodal.png"
    amodal.write_bytes(amodal.read_bytes()[:-20] + b"\0" * 20)
    (broken / "scenes/scene_0000/views/042.json").unlink()
    problems = inspect.verify(broken).problems
    assert any("scene_0001 view 007: 007_depth.png is missing" in p for p in problems)
    assert any("scene_0002 view 100: 100_amodal.png fails its sha256" in p for p in problems)
    assert any("scene_0000 view 042: record 042.json is missing" in p for p in problems)
    assert len(problems) == 3, problems


def test_missing_or_corrupt_files_raise_naming_the_file(dataset_dir: Path, tmp_path: Path) -> None:
    """Readers raise a DatasetError (a RedsimError) that names the missing or corrupt file."""
    broken = tmp_path / "broken2"
    shutil.copytree(dataset_dir, broken, ignore=shutil.ignore_patterns("cache"))
    reader = RedsimReader(broken)
    (broken / "scenes/scene_0000/views/003_modal.png").unlink()
    with pytest.raises(DatasetError, match=r"003_modal\.png"):
        reader.view("scene_0000", 3)
    rec = broken / "scenes/scene_0000/views/004.json"
    rec.write_text(rec.read_text()[:50])
    with pytest.raises(DatasetError, match=r"004\.json"):
        reader.view("scene_0000", 4)
    depth = broken / "scenes/scene_0000/views/005_depth.png"
    depth.write_bytes(b"garbage")
    with pytest.raises(RedsimError, match=r"005_depth\.png"):
        reader.view("scene_0000", 5)
    with pytest.raises(DatasetError, match="no scene"):
        reader.view("scene_9999", 0)
    with pytest.raises(DatasetError, match=r"dataset\.json"):
        (broken / "dataset.json").write_text("{")
        RedsimReader(broken)


def test_resume_with_other_settings_is_refused(dataset_dir: Path, tmp_path: Path) -> None:
    """Generating into a dataset made with another config is one clear error."""
    other = tmp_path / "other"
    shutil.copytree(dataset_dir, other, ignore=shutil.ignore_patterns("cache"))
    with pytest.raises(RedsimError, match="Resume with the same settings"):
        gen.generate(
            other, gen.GenerateConfig(scenes=3, seed=6, height=120, width=160), progress=False
        )


def test_original_layout_round_trips_through_export(dataset_dir: Path, tmp_path: Path) -> None:
    """Exported to RED's released layout and read back, every view has the same depth, class mask,
    RGB and visibility; the scene's objects come back by name."""
    out = tmp_path / "red"
    export(dataset_dir, out, progress=False)
    red = open_dataset(out)
    assert isinstance(red, RedOriginalReader)
    ours = RedsimReader(dataset_dir)
    mapping = json.loads((out / "redsim_export.json").read_text())["groups"]
    assert sorted(mapping.values()) == list(ours.scene_ids)
    # the release's nesting: Group_{k}_a/<four-digit scene>/ (e.g. Group_12_a/0091/)
    assert sorted(mapping) == ["Group_1_a/0000", "Group_1_a/0001", "Group_1_a/0002"]
    assert (out / "Group_1_a" / "0000" / "RGB" / "30_RGB_0.jpg").is_file()
    assert (out / "Group_1_a" / "0001" / "RGB" / "30_RGB_0" / "direct_mask.png").is_file()
    assert (out / "Group_1_a" / "0002" / "depth" / "70_depth_35.npy").is_file()
    for group, sid in mapping.items():
        info, red_info = ours.scene_info(sid), red.scene_info(group)
        assert sorted(info.names) == sorted(red_info.names)
        class_of = np.zeros(256, dtype=np.uint8)
        class_of[list(info.instance_ids)] = info.class_ids
        for v in (0, 64, 179):
            a = ours.view(sid, v, rgb=True)
            b = red.view(group, v, rgb=True)
            assert np.array_equal(a.depth_m, b.depth_m)
            assert np.array_equal(class_of[a.modal], b.modal)
            assert np.array_equal(a.rgb, b.rgb)
            psi = dict(zip(info.names, a.visibility, strict=True))
            assert dict(zip(red_info.names, b.visibility, strict=True)) == psi
        np.testing.assert_array_equal(
            red.visibility_table(group),
            ours.visibility_table(sid)[:, [info.names.index(n) for n in red_info.names]],
        )
    assert inspect.verify(out).ok


def test_info_reports_counts(dataset_dir: Path) -> None:
    """info counts scenes, objects per scene and every (view, object) visibility."""
    data = inspect.info(dataset_dir)
    assert data["scenes"] == 3 and data["complete_scenes"] == 3
    n_objects = sum(k * v for k, v in data["objects_per_scene"].items())
    assert sum(data["visibility_histogram"]["counts"]) == 180 * n_objects
    assert data["bytes_on_disk"] > 0
    assert "visibility psi" in inspect.format_info(data)


def test_bad_generate_arguments() -> None:
    """Impossible generator settings raise InvalidValueError naming what is allowed."""
    with pytest.raises(RedsimError, match="positive"):
        gen.GenerateConfig(scenes=0)
    with pytest.raises(RedsimError, match="3:4"):
        gen.GenerateConfig(height=100, width=100)
    assert fmt.view_filename(7, "depth") == "007_depth.png"
    assert geo.NUM_VIEWPOINTS == 180
