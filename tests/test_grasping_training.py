"""GPD training data, splits, metrics and the ``redsim train gpd`` command."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from redsim.errors import InvalidValueError
from redsim.grasping.classifier import load_classifier
from redsim.training import gpd as tr

# a small but real configuration: real scenes, renders, labels and training
TINY = tr.TrainConfig(
    single_scenes=1,
    clutter_scenes=1,
    clutter_size=(2, 2),
    views_per_scene=1,
    test_views_per_scene=1,
    resolution=(240, 320),
    min_target_pixels=200,
    samples_per_target=30,
    hands_per_target=16,
    test_single_scenes=1,
    test_clutter_scenes=1,
    test_hands_per_target=16,
    test_samples_per_target=40,
    epochs=1,
    workers=1,
    test_objects=tuple(
        n
        for n in (
            "stapler cup orange tape bowl box cola chip_jar juice sugar_jar spoon triangle knife "
            "notebook rubik_cube"
        ).split()
    ),
)


def test_held_out_objects_never_reach_training() -> None:
    """Training scenes hold only training objects; every held-out-object scene targets test objects."""
    cfg = tr.TrainConfig()
    jobs = tr.scene_jobs(cfg)
    assert set(cfg.test_objects).isdisjoint(cfg.train_objects)
    for job in jobs:
        if job.split in ("train", "test_views"):
            assert set(job.names) <= set(cfg.train_objects)
        else:
            assert job.targets and set(job.targets) <= set(cfg.test_objects)
    assert {n for j in jobs if j.split == "test_objects" for n in j.targets} == set(
        cfg.test_objects
    )
    assert len({(j.scene_seed, j.rng_seed) for j in jobs}) == len(jobs)


def test_scene_jobs_are_a_function_of_the_seed() -> None:
    """The same seed gives the same jobs; another seed gives other scenes."""
    a = tr.scene_jobs(tr.TrainConfig(seed=3))
    assert a == tr.scene_jobs(tr.TrainConfig(seed=3))
    b = tr.scene_jobs(tr.TrainConfig(seed=4))
    assert [j.scene_seed for j in a] != [j.scene_seed for j in b]


def test_train_config_rejects_bad_settings() -> None:
    """Unknown objects, a degenerate split and negative seeds raise InvalidValueError."""
    with pytest.raises(InvalidValueError, match="unknown test objects"):
        tr.TrainConfig(test_objects=("teapot",))
    with pytest.raises(InvalidValueError, match="at least two"):
        tr.TrainConfig(test_objects=(*TINY.test_objects, "cube"))
    with pytest.raises(InvalidValueError, match="seed"):
        tr.TrainConfig(seed=-1)


def test_metrics_match_their_definitions() -> None:
    """Accuracy, precision, recall and top-k precision equal hand counts."""
    scores = np.array([0.9, 0.8, 0.4, 0.6, 0.1, 0.7])
    labels = np.array([True, False, True, True, False, False])
    m = tr.classification_metrics(scores, labels)
    # predicted positive: 0, 1, 3, 5 -> tp 2 (0, 3), fp 2 (1, 5); fn 1 (2)
    assert m["accuracy"] == pytest.approx(3 / 6)
    assert m["precision"] == pytest.approx(2 / 4)
    assert m["recall"] == pytest.approx(2 / 3)
    top = [np.array([True, False, True, True, True]), np.array([False] * 5), None]
    assert tr.topk_precision(top, 1) == pytest.approx(1 / 3)
    assert tr.topk_precision(top, 5) == pytest.approx((4 / 5) / 3)


def test_a_training_job_renders_labels_and_repeats_exactly() -> None:
    """One real scene job yields labelled grasp images, and the same again when rerun."""
    job = next(j for j in tr.scene_jobs(TINY) if j.split == "train")
    a = tr._run_job((job, TINY, None))
    b = tr._run_job((job, TINY, None))
    assert a, "the object was not seen"
    d = TINY.descriptor
    for ra, rb in zip(a, b, strict=True):
        assert ra.images.shape[1:] == (d.channels, d.image_size, d.image_size)
        assert len(ra.labels) == len(ra.images) <= TINY.hands_per_target
        assert np.array_equal(ra.images, rb.images) and np.array_equal(ra.labels, rb.labels)
        assert np.isfinite(ra.images.astype(np.float32)).all()


@pytest.mark.slow
def test_train_gpd_end_to_end_is_independent_of_the_worker_count(tmp_path: Path) -> None:
    """A tiny real run writes a loadable checkpoint with metrics; 1 or 2 workers, same weights."""
    one = tr.train_gpd(tmp_path / "one.pt", TINY, save_data=tmp_path / "data")
    two = tr.train_gpd(tmp_path / "two.pt", dataclasses.replace(TINY, workers=2))
    assert one["evaluation"] == two["evaluation"]
    a, b = load_classifier(tmp_path / "one.pt"), load_classifier(tmp_path / "two.pt")
    for (k, va), vb in zip(a.net.state_dict().items(), b.net.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k
    assert set(one["evaluation"]) == {"test_views", "test_objects"}
    saved = np.load(tmp_path / "data" / "train.npz")
    assert len(saved["labels"]) == one["train"]["candidates"]


def test_cli_train_gpd_reports_bad_input_in_one_line(tmp_path: Path) -> None:
    """`redsim train gpd` with a bad seed exits 2 with a single error line."""
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "redsim.cli",
            "train",
            "gpd",
            "--seed",
            "-1",
            "--out",
            str(tmp_path / "x.pt"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("redsim: error:") and "seed" in lines[0]
    assert not (tmp_path / "x.pt").exists()
