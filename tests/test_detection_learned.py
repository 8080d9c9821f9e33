"""Domain randomisation, the DeepLabV3+ detectors, their training and their evaluation.

Training runs for a few steps on the shared 3-scene 120 x 160 dataset: it checks that
the loss falls, that a stopped run resumes to the same weights, and that the detector
interface and ``redsim eval detector`` hold. Full training is the CLI's job.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch

from redsim import geometry as geo
from redsim import render, scene
from redsim.assets import catalog
from redsim.dataset import generate as gen
from redsim.detection import DETECTORS, DetectionInput, make_detector
from redsim.detection.checkpoint import load_weights
from redsim.detection.segnet import FUSIONS, DeepLabV3Plus, SegNetConfig
from redsim.errors import InvalidValueError, RedsimError
from redsim.randomization import (
    ON,
    Randomization,
    d435_depth,
    procedural_texture,
    scene_rng,
    view_rng,
)
from redsim.training import detector as dt


@pytest.fixture(scope="module")
def sampled_scene() -> scene.Scene:
    return scene.sample_scene_with_retries(11)


def _render(sc: scene.Scene, randomization: Randomization | None, seed: int = 0, v: int = 50):
    on = randomization is not None and randomization.enabled
    sm = scene.build_model(sc, with_robot=False, textured=on)
    data = sm.make_data()
    with render.SceneRenderer(sm, 120, 160, randomization=randomization) as r:
        if on:
            r.randomize_scene(scene_rng(seed, 0))
        return r.render_viewpoint(
            data, geo.viewpoint_from_index(v), rng=view_rng(seed, 0, v) if on else None
        )


# --------------------------------------------------------------------------- randomisation


def test_blank_textures_leave_the_look_unchanged(sampled_scene: scene.Scene) -> None:
    plain = _render(sampled_scene, None)
    sm = scene.build_model(sampled_scene, with_robot=False, textured=True)
    data = sm.make_data()
    with render.SceneRenderer(sm, 120, 160) as r:
        textured = r.render_viewpoint(data, geo.viewpoint_from_index(50))
    assert np.abs(plain.rgb.astype(int) - textured.rgb.astype(int)).max() <= 1
    np.testing.assert_array_equal(plain.modal, textured.modal)


def test_randomization_is_seeded_and_keeps_the_ground_truth(sampled_scene: scene.Scene) -> None:
    plain = _render(sampled_scene, None)
    a = _render(sampled_scene, ON, seed=3)
    b = _render(sampled_scene, ON, seed=3)
    c = _render(sampled_scene, ON, seed=4)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    assert np.abs(a.rgb.astype(int) - c.rgb.astype(int)).mean() > 5  # another look
    assert np.abs(a.rgb.astype(int) - plain.rgb.astype(int)).mean() > 5
    # masks, visibility and the occlusion order are the exact geometry's
    np.testing.assert_array_equal(a.modal, plain.modal)
    np.testing.assert_array_equal(a.amodal, plain.amodal)
    np.testing.assert_allclose(a.visibility, plain.visibility)
    # depth: dropouts read 0, the rest stays within a few mm of the truth
    valid = (a.depth_m > 0) & (plain.depth_m > 0)
    assert (a.depth_m[plain.depth_m == 0] == 0).all()
    assert 0.002 < ((plain.depth_m > 0) & (a.depth_m == 0)).mean() < 0.2
    assert np.abs(a.depth_m[valid] - plain.depth_m[valid]).mean() < 0.004


def test_renderer_requires_a_view_generator_when_randomizing(sampled_scene: scene.Scene) -> None:
    sm = scene.build_model(sampled_scene, with_robot=False, textured=True)
    data = sm.make_data()
    with render.SceneRenderer(sm, 120, 160, randomization=ON) as r:
        with pytest.raises(InvalidValueError, match="rng"):
            r.render_viewpoint(data, geo.viewpoint_from_index(0))
    with render.SceneRenderer(sm, 120, 160) as r:
        with pytest.raises(InvalidValueError, match="rng"):
            r.render_viewpoint(data, geo.viewpoint_from_index(0), rng=view_rng(0, 0, 0))
        with pytest.raises(InvalidValueError, match="without randomization"):
            r.randomize_scene(scene_rng(0, 0))


def test_d435_noise_grows_with_distance() -> None:
    cfg = Randomization(enabled=True, depth_edge_dropout=0, depth_speckle=0)
    rng = np.random.default_rng(0)
    sigmas = []
    for z in (0.3, 0.6, 1.2):
        depth = np.full((120, 160), z, np.float32)
        noisy = d435_depth(depth, cfg, rng, fx_px=616.0)
        sigmas.append(float(noisy.std()))
    assert sigmas[0] < sigmas[1] < sigmas[2]
    # sigma_z = z^2 * subpixel / (f * b): 0.65 mm at 0.5 m -> about 2.3 mm at 1.2 m
    assert 0.001 < sigmas[2] < 0.005


def test_randomization_config_checks_and_round_trips() -> None:
    with pytest.raises(InvalidValueError, match="probability"):
        Randomization(enabled=True, depth_speckle=2.0)
    with pytest.raises(InvalidValueError, match="unknown randomization field"):
        Randomization.from_value({"colour": True})
    cfg = Randomization.from_value({"pixel_noise": 0.0})
    assert cfg.enabled and cfg.pixel_noise == 0.0
    assert Randomization.from_value(cfg.to_dict()) == cfg
    assert procedural_texture(np.random.default_rng(1)).shape[2] == 3
    # a plain dataset's config keeps its old form; a randomised one records itself
    assert "randomization" not in gen.GenerateConfig(scenes=2).to_dict()
    c = gen.GenerateConfig(scenes=2, randomization=ON)
    assert gen.GenerateConfig.from_dict(c.to_dict()) == c
    assert gen.manifest(c)["randomization"]["enabled"] is True


def test_generate_randomized_dataset(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from redsim.dataset import inspect
    from redsim.dataset.readers import open_dataset

    cfg = gen.GenerateConfig(scenes=1, seed=2, height=120, width=160, randomization=ON)
    gen.generate(tmp_path / "dr", cfg, progress=False)
    assert json.loads((tmp_path / "dr" / "dataset.json").read_text())["randomization"]["enabled"]
    assert inspect.verify(tmp_path / "dr", progress=False).ok
    view = open_dataset(tmp_path / "dr").view("scene_0000", 40, rgb=True)
    assert view.rgb is not None and view.rgb.shape == (120, 160, 3)


# --------------------------------------------------------------------------- the network


@pytest.mark.parametrize("fine", [0, 8])
@pytest.mark.parametrize("fusion", FUSIONS)
def test_network_shapes(fusion: str, fine: int) -> None:
    net = DeepLabV3Plus(SegNetConfig(fusion=fusion, fine=fine)).eval()
    with torch.inference_mode():
        out = net(torch.rand(2, 3, 120, 160), torch.rand(2, 1, 120, 160))
    assert out.shape == (2, 18, 120, 160)
    assert (net.refine is not None) == (fine > 0)
    if fusion != "none":
        with pytest.raises(InvalidValueError, match="depth"):
            net(torch.rand(1, 3, 64, 64))
    with pytest.raises(InvalidValueError, match="fusion"):
        SegNetConfig(fusion="late")
    with pytest.raises(InvalidValueError, match="fine"):
        SegNetConfig(fine=-1)


def test_the_fine_skip_keeps_the_layout_of_older_weights() -> None:
    """Weights saved before the stride-2 skip existed (no ``fine`` in their network
    config) load into the same layout: the skip adds modules, it renames none."""
    old = DeepLabV3Plus(SegNetConfig(fusion="feature"))
    cfg = SegNetConfig.from_dict({k: v for k, v in old.config.to_dict().items() if k != "fine"})
    assert cfg.fine == 0
    DeepLabV3Plus(cfg).load_state_dict(old.state_dict())  # strict
    new = DeepLabV3Plus(SegNetConfig(fusion="feature", fine=8)).state_dict()
    assert set(old.state_dict()) < set(new)
    assert all(k.startswith(("fine_proj.", "refine.")) for k in set(new) - set(old.state_dict()))


def test_metrics_from_a_confusion_matrix() -> None:
    cm = np.array([[8, 2, 0], [1, 3, 0], [0, 0, 0]])  # class 2 absent
    m = dt.segmentation_metrics(cm)
    assert m["pixel_acc"] == pytest.approx(11 / 14)
    assert m["mean_acc"] == pytest.approx((0.8 + 0.75) / 2)
    assert m["mean_iu"] == pytest.approx((8 / 11 + 3 / 6) / 2)
    assert m["fw_iu"] == pytest.approx(10 / 14 * 8 / 11 + 4 / 14 * 3 / 6)
    ci = dt.bootstrap_intervals(np.stack([cm, cm * 2, np.eye(3, dtype=int)]), resamples=50)
    assert all(lo <= hi for lo, hi in ci.values())


def test_paired_bootstrap_resamples_groups_alike() -> None:
    """Paired over the same groups: a detector against itself differs by exactly 0; one
    that is right on every image is ahead in every resample; one group gives no spread."""
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 3, (12, 50))
    noisy = np.where(rng.random((12, 50)) < 0.3, (truth + 1) % 3, truth)

    def confusions(pred: np.ndarray) -> np.ndarray:
        out = np.zeros((len(truth), 3, 3), np.int64)
        for i in range(len(truth)):
            np.add.at(out[i], (truth[i], pred[i]), 1)
        return out

    per = {"noisy": confusions(noisy), "same": confusions(noisy), "right": confusions(truth)}
    groups = np.repeat(np.arange(4), 3)  # 4 scenes of 3 views
    res = dt.paired_bootstrap(per, groups, "noisy", resamples=200)
    assert res["same"]["diff"] == 0 and res["same"]["diff_95"] == [0.0, 0.0]
    assert res["same"]["not_ahead"] == 1.0
    assert res["right"]["value"] == 1.0 and res["right"]["not_ahead"] == 0.0
    assert res["right"]["diff_95"][0] > 0
    lo, hi = res["noisy"]["value_95"]
    assert lo <= res["noisy"]["value"] <= hi and lo < hi
    for name, cms in per.items():  # the value is the metric of all images summed
        assert res[name]["value"] == pytest.approx(dt.segmentation_metrics(cms.sum(0))["mean_iu"])
    # a group is its images wherever they lie: interleaved labels give the same resamples
    order = np.argsort(np.tile(np.arange(3), 4), kind="stable")  # views 0, 3, 6, 9, 1, ...
    shuffled = {n: c[order] for n, c in per.items()}
    res2 = dt.paired_bootstrap(shuffled, groups[order] + 10, "noisy", resamples=200)
    assert res2 == res
    one = dt.paired_bootstrap(per, np.zeros(12, int), "noisy", resamples=20)
    assert one["noisy"]["value_95"][0] == one["noisy"]["value_95"][1]
    with pytest.raises(InvalidValueError, match="baseline"):
        dt.paired_bootstrap(per, groups, "nope")
    with pytest.raises(InvalidValueError, match="group labels"):
        dt.paired_bootstrap(per, groups[:5], "noisy")
    with pytest.raises(InvalidValueError, match="resamples"):
        dt.paired_bootstrap(per, groups, "noisy", resamples=0)
    with pytest.raises(InvalidValueError, match="1-D"):
        dt.paired_bootstrap(per, groups.reshape(4, 3), "noisy")


# --------------------------------------------------------------------------- training


def _cfg(**kw):  # type: ignore[no-untyped-def]
    base = dict(
        fusion="pixel",
        steps=24,
        batch=4,
        crop=(64, 96),
        resolution=(120, 160),
        lr=3e-3,
        warmup=4,
        view_stride=30,
        val_stride=90,
        eval_every=8,
        threads=2,
    )
    return dt.DetectorTrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def trained(dataset_dir, tmp_path_factory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("det") / "run"
    dt.train_detector(dataset_dir, out, _cfg(), progress=False)
    return out


def test_training_lowers_the_loss(trained, dataset_dir) -> None:  # type: ignore[no-untyped-def]
    data = dt.SegmentationData.load(trained / "data" / "train")
    x, d, y, _ = dt._batch(data, np.random.default_rng(9), 8, (120, 160))
    trained_net, meta = load_weights(trained / "best.pt")
    torch.manual_seed(0)
    fresh = DeepLabV3Plus(SegNetConfig(fusion="pixel")).eval()
    with torch.inference_mode():
        before = torch.nn.functional.cross_entropy(fresh(x, d), y)
        after = torch.nn.functional.cross_entropy(trained_net(x, d), y)
    assert float(after) < 0.8 * float(before)
    log = [json.loads(line) for line in (trained / "log.jsonl").read_text().splitlines()]
    assert [e["step"] for e in log] == [8, 16, 24]
    assert meta["train"]["fusion"] == "pixel"


def test_stopped_run_resumes_to_the_same_weights(trained, dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "resumed"
    dt.train_detector(dataset_dir, out, _cfg(), progress=False, stop_after=13)
    dt.train_detector(dataset_dir, out, _cfg(), progress=False)
    a = torch.load(trained / "checkpoint.pt", weights_only=True)["state_dict"]
    b = torch.load(out / "checkpoint.pt", weights_only=True)["state_dict"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    with pytest.raises(RedsimError, match="config"):
        dt.train_detector(dataset_dir, out, _cfg(lr=1e-3), progress=False)


def test_weight_average_follows_the_weights_and_their_statistics() -> None:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4))
    start = {k: v.clone() for k, v in net.state_dict().items()}
    avg = dt.WeightAverage(net, 0.5)
    net.train()
    net(torch.randn(16, 3))  # moves the batch-norm statistics
    with torch.no_grad():
        net[0].weight.add_(1.0)
    avg.update(net, 0)  # the ramp: decay min(0.5, 1 / 10)
    torch.testing.assert_close(avg.net[0].weight, 0.1 * start["0.weight"] + 0.9 * net[0].weight)
    bn, mean = avg.net[1], 0.1 * start["1.running_mean"] + 0.9 * net[1].running_mean
    torch.testing.assert_close(bn.running_mean, mean)
    assert int(bn.num_batches_tracked) == 1 and not avg.net.training
    before = avg.net[0].weight.clone()
    avg.update(net, 100)  # past the ramp: the decay itself
    torch.testing.assert_close(avg.net[0].weight, 0.5 * before + 0.5 * net[0].weight)
    assert not any(p.requires_grad for p in avg.net.parameters())
    with pytest.raises(InvalidValueError, match="ema"):
        dt.DetectorTrainConfig(ema=1.0)


def test_averaged_run_trains_alike_resumes_and_keeps_the_average(
    trained, dataset_dir, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    """``ema``: the raw weights train exactly as without it; validation and best.pt get
    the average, which survives an interruption bit for bit."""
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    # one validation, at the end: best.pt is the final average
    dt.train_detector(dataset_dir, whole, _cfg(ema=0.9, eval_every=24), progress=False)
    dt.train_detector(dataset_dir, resumed, _cfg(ema=0.9), progress=False, stop_after=13)
    dt.train_detector(dataset_dir, resumed, _cfg(ema=0.9), progress=False)
    plain = torch.load(trained / "checkpoint.pt", weights_only=True)
    a = torch.load(whole / "checkpoint.pt", weights_only=True)
    b = torch.load(resumed / "checkpoint.pt", weights_only=True)
    assert "ema_state_dict" not in plain
    net, meta = load_weights(whole / "best.pt")
    assert meta["train"]["ema"] == 0.9 and meta["step"] == 24
    best = net.state_dict()
    for k in plain["state_dict"]:
        torch.testing.assert_close(a["state_dict"][k], plain["state_dict"][k], rtol=0, atol=0)
        torch.testing.assert_close(b["ema_state_dict"][k], a["ema_state_dict"][k], rtol=0, atol=0)
        torch.testing.assert_close(best[k], a["ema_state_dict"][k], rtol=0, atol=0)
    assert not torch.equal(
        a["ema_state_dict"]["classifier.weight"], a["state_dict"]["classifier.weight"]
    )


def test_rare_class_crops_land_on_rare_classes() -> None:
    """Rare class sampling: a class of few pixels is drawn far more often than a large
    one, and a placed crop always holds a pixel of the drawn class."""
    n, h, w = 6, 40, 60
    label = np.zeros((n, h, w), np.uint8)
    label[:, 10:30, 5:35] = 3  # a large object in every view
    label[4, 37, 58] = 7  # one pixel of a thin one, in view 4, at the corner
    label[1, 0, 0] = 9
    data = dt.SegmentationData(
        np.zeros((n, h, w, 3), np.uint8), np.zeros((n, h, w), np.uint16), label
    )
    rare = dt.RareClassCrops.build(data, 18, 0.01)
    assert list(rare.classes) == [3, 7, 9]
    assert rare.share[7] == rare.share[9] == 1 / (n * h * w)
    assert rare.prob[1] > 0.45 and rare.prob[0] < 1e-3  # exp(-0.25 / 0.01) against 1
    assert [list(v) for v in rare.views] == [list(range(n)), [4], [1]]
    rng = np.random.default_rng(0)
    for _ in range(50):
        view, y0, x0 = rare.place(data, rng, (16, 24))
        assert 0 <= y0 <= h - 16 and 0 <= x0 <= w - 24
        assert np.any(label[view, y0 : y0 + 16, x0 : x0 + 24] > 0)
    _, _, y, _ = dt._batch(data, np.random.default_rng(1), 8, (16, 24), rare, 8)
    assert all(bool((yy == 7).any() or (yy == 9).any() or (yy == 3).any()) for yy in y)
    hits = sum(int((yy == 7).any() or (yy == 9).any()) for yy in y)
    assert hits >= 6  # the two one-pixel classes hold nearly all the draws
    with pytest.raises(InvalidValueError, match="rare_crops"):
        dt.DetectorTrainConfig(rare_crops=1.5)
    with pytest.raises(InvalidValueError, match="rare_temperature"):
        dt.DetectorTrainConfig(rare_temperature=0.0)


def test_rare_crops_train_and_are_recorded(dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "rare"
    dt.train_detector(dataset_dir, out, _cfg(steps=8, eval_every=8, rare_crops=0.5), progress=False)
    _, meta = load_weights(out / "best.pt")
    assert meta["train"]["rare_crops"] == 0.5 and meta["train"]["rare_temperature"] == 0.01


def test_fine_skip_trains_and_is_stored_with_the_weights(dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "fine"
    dt.train_detector(
        dataset_dir,
        out,
        _cfg(fusion="feature", fine=8, steps=8, eval_every=8, loss="ohem"),
        progress=False,
    )
    net, meta = load_weights(out / "best.pt")
    assert isinstance(net, DeepLabV3Plus) and net.config.fine == 8 and net.refine is not None
    assert meta["train"]["fine"] == 8 and meta["train"]["loss"] == "ohem"
    det = make_detector("deeplab-feature", weights=out / "best.pt")
    rgb = np.zeros((120, 160, 3), np.uint8)
    assert det.segment(rgb, np.full((120, 160), 0.5)).shape == (120, 160)


def test_training_draws_on_several_datasets(dataset_dir, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A training-only dataset (``--split 1,0,0``) adds its scenes to the train cache; the
    run records its datasets and refuses to resume on others."""
    from redsim.cli import main
    from redsim.dataset.readers import open_dataset

    extra = tmp_path / "extra"
    assert main(
        [
            "dataset", "generate", "--out", str(extra), "--scenes", "1", "--seed", "8",
            "--resolution", "120x160", "--split", "1,0,0", "--workers", "1", "--quiet",
        ]
    ) == 0  # fmt: skip
    assert open_dataset(extra).splits() == {"train": ("scene_0000",), "val": (), "test": ()}
    assert main(["dataset", "generate", "--out", str(tmp_path / "x"), "--split", "1,0"]) != 0
    assert "three fractions TRAIN,VAL,TEST" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    a, b = open_dataset(dataset_dir), open_dataset(extra)
    one = dt.build_data(a, "train", 30, (120, 160), tmp_path / "one")
    both = dt.build_data([a, b], "train", 30, (120, 160), tmp_path / "both")
    assert len(both) == len(one) + 6
    np.testing.assert_array_equal(both.label[: len(one)], one.label)
    np.testing.assert_array_equal(both.rgb[len(one) :][0], dt.build_data(
        b, "train", 30, (120, 160), tmp_path / "b"
    ).rgb[0])  # fmt: skip
    # the cache knows its sources: asking for one dataset in the two-dataset folder redoes it
    assert len(dt.build_data(a, "train", 30, (120, 160), tmp_path / "both")) == len(one)
    out = tmp_path / "run"
    cfg = _cfg(steps=4, eval_every=2)
    summary = dt.train_detector([dataset_dir, extra], out, cfg, progress=False, stop_after=2)
    assert summary["data"] == [str(dataset_dir), str(extra)]
    assert len(dt.SegmentationData.load(out / "data" / "train")) == len(one) + 6
    with pytest.raises(RedsimError, match="trained on"):
        dt.train_detector(dataset_dir, out, cfg, progress=False)
    assert dt.train_detector([dataset_dir, extra], out, cfg, progress=False)["steps_done"] == 4


def test_learned_detector_interface(trained, dataset_dir) -> None:  # type: ignore[no-untyped-def]
    from redsim.dataset.readers import open_dataset

    assert {"deeplab-none", "deeplab-pixel", "deeplab-feature", "learned"} <= set(DETECTORS.names())
    reader = open_dataset(dataset_dir)
    sid = reader.split("test")[0]
    info = reader.scene_info(sid)
    view = reader.view(sid, 10, rgb=True)
    det = make_detector("deeplab-pixel", weights=trained / "best.pt")
    assert not det.uses_ground_truth
    mask = det.detect(DetectionInput(view.rgb, view.depth_m, info.names[0]))
    assert mask.shape == (120, 160) and mask.dtype == bool
    classes = det.segment(view.rgb, view.depth_m)  # type: ignore[attr-defined]
    assert classes.max() < 18
    # detect (the target's plane against the others) is the class map's target pixels,
    # at the network's resolution and at another size (nearest, as the class map)
    for name in info.names:
        cid = catalog.load_catalog()[name].class_id
        got = det.detect(DetectionInput(view.rgb, view.depth_m, name))
        assert np.array_equal(got, classes == cid)
    big_rgb = cv2.resize(view.rgb, (320, 240), interpolation=cv2.INTER_LINEAR)
    big_depth = cv2.resize(view.need("depth_m"), (320, 240), interpolation=cv2.INTER_NEAREST)
    big = det.detect(DetectionInput(big_rgb, big_depth, info.names[0]))
    cid = catalog.load_catalog()[info.names[0]].class_id
    assert big.shape == (240, 320)
    assert np.array_equal(big, det.segment(big_rgb, big_depth) == cid)  # type: ignore[attr-defined]
    with pytest.raises(InvalidValueError, match="fusion"):
        make_detector("deeplab-none", weights=trained / "best.pt")
    with pytest.raises(InvalidValueError, match="cannot find"):
        det.detect(DetectionInput(view.rgb, view.depth_m, "teapot"))


def test_eval_detector_cli(trained, dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from redsim.cli import main

    out = tmp_path / "eval"
    rc = main(
        [
            "eval", "detector", "--detector", "deeplab-pixel", "--weights", str(trained / "best.pt"),
            "--data", str(dataset_dir), "--view-stride", "30", "--out", str(out), "--quiet",
        ]
    )  # fmt: skip
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["images"] == 6 * len(open_dataset_split(dataset_dir, "test"))
    for k in ("pixel_acc", "mean_acc", "mean_iu", "fw_iu"):
        assert 0.0 <= m["metrics"][k] <= 1.0
        lo, hi = m["intervals_95"][k]
        assert lo <= m["metrics"][k] + 1e-9 and m["metrics"][k] <= hi + 1e-9
    assert m["git_commit"] and m["ms_per_view"] > 0
    assert 0.0 <= m["target_iou"] <= 1.0 and m["target_masks"] > 0
    # the summed confusion matrix: every labelled pixel once, its diagonal the correct ones
    cm = np.array(m["confusion"])
    assert cm.shape == (18, 18) and cm.sum() == m["images"] * 120 * 160
    assert np.trace(cm) / cm.sum() == pytest.approx(m["metrics"]["pixel_acc"])
    # the oracle detector has no class map: target masks only, and they are exact
    o = dt.evaluate_detector(
        "oracle", tmp_path / "o", data=dataset_dir, view_stride=60, progress=False
    )
    assert "metrics" not in o and o["target_iou"] == 1.0 and o["target_miss"] == 0.0


def test_pointnet_seg_trains_and_detects(dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from redsim.dataset.readers import open_dataset
    from redsim.detection.pointseg import PointSegNet

    cfg = _cfg(model="pointnet-seg", fusion="none", steps=30, batch=4, eval_every=15)
    out = tmp_path / "pseg"
    dt.train_detector(dataset_dir, out, cfg, progress=False)
    net, meta = load_weights(out / "best.pt")
    assert isinstance(net, PointSegNet) and meta["model"] == "pointnet-seg"
    data = dt.SegmentationData.load(out / "data" / "train")
    pts, tgt, lab = dt._point_batch(data, np.random.default_rng(3), 8, 18, 2048, 2)
    torch.manual_seed(0)
    fresh = PointSegNet().eval()
    with torch.inference_mode():
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        assert float(bce(net(pts, tgt), lab)) < float(bce(fresh(pts, tgt), lab))
    reader = open_dataset(dataset_dir)
    sid = reader.split("test")[0]
    view = reader.view(sid, 20, rgb=True)
    det = make_detector("pointnet-seg", weights=out / "best.pt")
    mask = det.detect(DetectionInput(view.rgb, view.depth_m, reader.scene_info(sid).names[0]))
    assert mask.shape == (120, 160) and mask.dtype == bool
    assert not mask[view.depth_m == 0].any()  # only cloud points can be flagged
    with pytest.raises(InvalidValueError, match="fusion"):
        dt.DetectorTrainConfig(model="pointnet-seg", fusion="pixel")
    with pytest.raises(InvalidValueError, match="deeplabv3"):
        make_detector("deeplab-none", weights=out / "best.pt")


def test_point_loss_weights_the_target_and_rewards_overlap() -> None:
    """Missing the target's points costs ``pos_weight`` times more than a false flag, and
    the Dice term is 0 for a confident, correct cloud and near 1 for one that flags
    nothing."""
    import torch

    labels = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    miss = torch.tensor([[-5.0, -5.0, -5.0, -5.0]])
    false_flag = torch.tensor([[5.0, 5.0, -5.0, -5.0]])
    right = torch.tensor([[9.0, -9.0, -9.0, -9.0]])
    one = dt.point_loss(miss, labels, 1.0, dice=False)
    four = dt.point_loss(miss, labels, 4.0, dice=False)
    assert float(four) > 3.5 * float(one)
    assert float(dt.point_loss(false_flag, labels, 4.0, False)) < float(four)
    assert float(dt.point_loss(right, labels, 4.0, True)) < 1e-3
    dice_only = dt.point_loss(miss, labels, 4.0, True) - dt.point_loss(miss, labels, 4.0, False)
    assert 0.9 < float(dice_only) <= 1.0
    with pytest.raises(InvalidValueError, match="point_pos_weight"):
        dt.DetectorTrainConfig(point_pos_weight=0.0)


def test_segmentation_losses() -> None:
    """``ce`` is the cross-entropy; ``ce+dice`` adds a term that is near 0 for confident,
    correct logits and near 1 for a class that is missed entirely; ``ohem`` averages the
    pixels whose true class is below probability 0.7, or the hardest eighth of them."""
    torch.manual_seed(0)
    labels = torch.randint(0, 3, (2, 8, 8))
    logits = torch.randn(2, 3, 8, 8)
    ce = torch.nn.functional.cross_entropy(logits, labels)
    torch.testing.assert_close(dt.segmentation_loss(logits, labels, "ce"), ce)
    right = torch.nn.functional.one_hot(labels, 3).permute(0, 3, 1, 2).float() * 20.0
    assert float(dt.segmentation_loss(right, labels, "ce+dice")) < 1e-3
    missed = right.clone()
    missed[:, 0] += 20.0 * (labels == 2)  # class 2 is always taken for class 0
    missed[:, 2] = -20.0
    dice_term = dt.segmentation_loss(missed, labels, "ce+dice") - dt.segmentation_loss(
        missed, labels, "ce"
    )
    n0, n2 = int((labels == 0).sum()), int((labels == 2).sum())
    dice = (2 * n0 / (2 * n0 + n2), 1.0, 0.0)  # per class: 2 |A & B| / (|A| + |B|)
    assert float(dice_term) == pytest.approx(1.0 - sum(dice) / 3, abs=1e-4)
    per_pixel = torch.nn.functional.cross_entropy(logits, labels, reduction="none").reshape(-1)
    hard = per_pixel > -math.log(dt.OHEM_PROBABILITY)
    assert int(hard.sum()) >= 16  # most pixels are hard for random logits
    torch.testing.assert_close(dt.segmentation_loss(logits, labels, "ohem"), per_pixel[hard].mean())
    easy = right.clone()
    easy[0, :, 0, 0] = 0.0  # one uncertain pixel: fewer hard pixels than an eighth
    ohem = dt.segmentation_loss(easy, labels, "ohem")
    per_pixel = torch.nn.functional.cross_entropy(easy, labels, reduction="none").reshape(-1)
    torch.testing.assert_close(ohem, per_pixel.topk(16).values.mean())
    with pytest.raises(InvalidValueError, match="ce\\+dice"):
        dt.DetectorTrainConfig(loss="focal")
    with pytest.raises(InvalidValueError, match="own loss"):
        dt.DetectorTrainConfig(model="pointnet-seg", loss="ohem")


def open_dataset_split(root, split):  # type: ignore[no-untyped-def]
    from redsim.dataset.readers import open_dataset

    return open_dataset(root).split(split)


def test_simulator_serves_the_detectors_flags(trained, dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from redsim.envs.simulator import EmbodiedSimulator
    from redsim.observation import ObservationConfig

    obs = ObservationConfig(num_points=256)
    truth = EmbodiedSimulator(dataset_dir, obs, cache_dir=tmp_path / "c")
    learned = EmbodiedSimulator(
        dataset_dir,
        obs,
        cache_dir=tmp_path / "c",
        detector="deeplab-pixel",
        detector_weights=trained / "best.pt",
    )
    assert learned.cache_dir != truth.cache_dir
    # psi (rewards, success) is the ground truth's; the flags are the detector's
    np.testing.assert_array_equal(learned.visibility, truth.visibility)
    np.testing.assert_array_equal(np.asarray(learned._depth), np.asarray(truth._depth))
    flags_l, flags_t = np.asarray(learned._modal), np.asarray(truth._modal)
    assert (flags_l != flags_t).any() and (flags_l == flags_t).mean() > 0.3
    with pytest.raises(InvalidValueError, match="semantic segmenter"):
        EmbodiedSimulator(dataset_dir, obs, cache_dir=tmp_path / "c", detector="pointnet-seg",
                          detector_weights=trained / "best.pt")  # fmt: skip


# --------------------------------------------------------------------------- live renders


def test_task_spec_switches_randomized_live_views(sampled_scene: scene.Scene) -> None:
    from redsim.benchmark.views import LiveViewSource
    from redsim.episode.tasks import TaskSpecError, parse_task

    spec = parse_task({"name": "t", "scenes": {"randomize": True}}, "t.toml")
    assert spec.scenes.randomize and not parse_task({"name": "t"}, "t.toml").scenes.randomize
    with pytest.raises(TaskSpecError, match="randomize"):
        parse_task({"name": "t", "scenes": {"randomize": "yes"}}, "t.toml")
    with LiveViewSource(sampled_scene, 120, 160, rgb=True) as plain:
        p = plain.view(30)
    with LiveViewSource(sampled_scene, 120, 160, rgb=True, randomize=(5, 2)) as a:
        va = a.view(30)
    with LiveViewSource(sampled_scene, 120, 160, rgb=True, randomize=(5, 2)) as b:
        vb = b.view(30)
    np.testing.assert_array_equal(va.rgb, vb.rgb)
    np.testing.assert_array_equal(va.modal, p.modal)
    assert np.abs(va.rgb.astype(int) - p.rgb.astype(int)).mean() > 5


def test_detection_quality_labels_misses() -> None:
    from redsim.benchmark.trial import detection_quality

    truth = np.zeros((10, 10), bool)
    truth[2:6, 2:6] = True
    assert detection_quality(truth, truth) == {
        "iou": 1.0, "detected_pixels": 16, "true_pixels": 16, "miss": False,
    }  # fmt: skip
    assert detection_quality(np.zeros_like(truth), truth)["miss"]
    shifted = np.roll(truth, 3, axis=1)  # 4 of 28 pixels shared
    q = detection_quality(shifted, truth)
    assert q["iou"] == pytest.approx(4 / 28) and q["miss"]


def test_folded_batch_norms_give_the_same_logits() -> None:
    from redsim.detection.segnet import fold_batch_norms

    torch.manual_seed(2)
    net = DeepLabV3Plus(SegNetConfig(fusion="feature", fine=8))
    net.train()
    with torch.no_grad():  # move the running statistics off their defaults
        for _ in range(3):
            net(torch.rand(2, 3, 64, 96), torch.rand(2, 1, 64, 96))
    net.eval()
    x, d = torch.rand(1, 3, 64, 96), torch.rand(1, 1, 64, 96)
    with torch.inference_mode():
        ref = net(x, d)
        folded = fold_batch_norms(net)
        assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
        torch.testing.assert_close(folded(x, d), ref, rtol=1e-4, atol=1e-4)
    with pytest.raises(InvalidValueError, match="eval"):
        fold_batch_norms(DeepLabV3Plus().train())


def _mean_object_iou(det, sampled_scene: scene.Scene, seed: int, view_index: int) -> float:  # type: ignore[no-untyped-def]
    """Mean IoU of ``det``'s masks of the objects (200+ pixels) in one randomised 240 x 320
    render of the scene (look ``seed``, grid view ``view_index``)."""
    sm = scene.build_model(sampled_scene, with_robot=False, textured=True)
    data = sm.make_data()
    with render.SceneRenderer(sm, 240, 320, randomization=ON) as r:
        r.randomize_scene(scene_rng(seed, 0))
        view = r.render_viewpoint(
            data,
            geo.viewpoint_from_index(view_index),
            amodal=False,
            rng=view_rng(seed, 0, view_index),
        )
    ious = []
    for obj in sampled_scene.objects:
        truth = view.modal == obj.instance_id
        if truth.sum() < 200:
            continue
        mask = det.detect(DetectionInput(view.rgb, view.depth_m, obj.name))
        ious.append((mask & truth).sum() / (mask | truth).sum())
    assert ious
    return float(np.mean(ious))


def test_shipped_learned_detector_finds_objects_in_a_randomised_render(
    sampled_scene: scene.Scene,
) -> None:
    """The shipped weights load and find the objects of a scene they never saw."""
    det = make_detector("learned")
    assert det.fusion == "feature"  # type: ignore[attr-defined]
    assert _mean_object_iou(det, sampled_scene, 77, 150) > 0.5


def test_shipped_pointnet_seg_flags_the_target_points(sampled_scene: scene.Scene) -> None:
    """The shipped point-cloud segmenter loads and flags most of each object's pixels in
    a randomised render it never saw."""
    assert _mean_object_iou(make_detector("pointnet-seg"), sampled_scene, 78, 120) > 0.4


def test_class_map_equals_argmax_ties_included() -> None:
    from redsim.detection.segnet import class_map

    torch.manual_seed(3)
    logits = torch.randn(2, 18, 24, 32)
    logits[:, 5] = logits[:, 2]  # exact ties: the lower class wins, as in argmax
    logits[0, :, 0, 0] = 1.0
    ids = class_map(logits)
    assert ids.dtype == torch.uint8 and ids.shape == (2, 24, 32)
    assert torch.equal(ids.long(), logits.argmax(1))
    assert torch.equal(class_map(logits[1]).long(), logits[1].argmax(0))


def test_target_mask_equals_the_class_maps_target_pixels() -> None:
    from redsim.detection.segnet import class_map, target_mask

    torch.manual_seed(5)
    logits = torch.randn(2, 18, 24, 32)
    logits[:, 7] = logits[:, 2]  # exact ties: the lower class wins
    logits[:, 9, :4] = logits[:, 11, :4]
    logits[0, :, 0, 0] = 1.0  # all tied: class 0
    ids = class_map(logits)
    for c in range(18):
        assert torch.equal(target_mask(logits, c), ids == c), c
        assert torch.equal(target_mask(logits[1], c), ids[1] == c), c
    with pytest.raises(InvalidValueError, match="not in"):
        target_mask(logits, 18)


@pytest.mark.parametrize("shape", [(2, 3, 8, 12), (1, 4, 7, 9), (1, 1, 1, 2)])
def test_inference_max_pool_equals_max_pool2d(shape: tuple[int, ...]) -> None:
    from redsim.detection.segnet import _max_pool_3x3_s2

    torch.manual_seed(4)
    x = torch.randn(shape)  # negatives too: the padding must not win
    assert torch.equal(_max_pool_3x3_s2(x), torch.nn.functional.max_pool2d(x, 3, 2, 1))
