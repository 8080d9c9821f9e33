"""Instance segmentation: Panoptic-DeepLab's targets, grouping, COCO AP, training, detector."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from redsim.detection import DETECTORS, DetectionInput, make_detector
from redsim.detection.checkpoint import load_weights
from redsim.detection.instance import (
    Instance,
    class_region_instances,
    coco_instance_metrics,
    group_instances,
    instance_loss,
    instance_targets,
)
from redsim.detection.segnet import DeepLabV3Plus, SegNetConfig
from redsim.errors import InvalidValueError, RedsimError
from redsim.training import detector as dt


def _two_blobs() -> np.ndarray:
    inst = np.zeros((1, 40, 60), np.uint8)
    inst[0, 5:15, 5:20] = 1
    inst[0, 22:36, 30:52] = 2
    return inst


def test_targets_put_a_peak_at_each_centre_and_offsets_point_to_it() -> None:
    inst = _two_blobs()
    heat, offset, thing = instance_targets(inst)
    assert heat.shape == (1, 1, 40, 60) and offset.shape == (1, 2, 40, 60)
    for iid in (1, 2):
        r, c = np.nonzero(inst[0] == iid)
        cr, cc = r.mean(), c.mean()
        # every pixel of the object points at its centre of mass
        np.testing.assert_allclose(r + offset[0, 0, r, c], cr, atol=1e-4)
        np.testing.assert_allclose(c + offset[0, 1, r, c], cc, atol=1e-4)
        assert heat[0, 0, round(cr), round(cc)] > 0.95
    assert np.all(offset[0][:, inst[0] == 0] == 0) and np.array_equal(thing[0, 0], inst[0] > 0)
    assert heat.max() <= 1.0 and heat.min() >= 0.0
    # a given centre (the whole object's, outside a crop) is where the offsets point
    heat2, offset2, _ = instance_targets(inst, [{1: (-5.0, 12.0)}])
    r, c = np.nonzero(inst[0] == 1)
    np.testing.assert_allclose(r + offset2[0, 0, r, c], -5.0, atol=1e-4)
    np.testing.assert_array_equal(offset2[0][:, inst[0] == 2], offset[0][:, inst[0] == 2])
    assert heat2[0, 0, 0, 12] < 0.5  # the peak lies outside the image


def test_crop_centres_are_the_whole_views_centres() -> None:
    """A training crop's targets point at the centre of each object in the whole view,
    mirrored with the crop."""
    full = np.zeros((1, 40, 60), np.uint8)
    full[0, 10:30, 20:56] = 4
    data = dt.SegmentationData(
        np.zeros((1, 40, 60, 3), np.uint8), np.zeros((1, 40, 60), np.uint16), full // 4, full
    )
    cr, cc = 19.5, 37.5
    for seed in range(8):
        rng = np.random.default_rng(seed)
        _, _, _, crops = dt._batch(data, rng, 1, (20, 30))
        rng = np.random.default_rng(seed)
        rng.integers(0, 1, size=1)
        y0, x0 = int(rng.integers(0, 21)), int(rng.integers(0, 31))
        flip = rng.random() < 0.5
        assert crops is not None and 4 in crops.centres[0]
        want = (cr - y0, (29 - (cc - x0)) if flip else cc - x0)
        assert crops.centres[0][4] == pytest.approx(want)


def _outputs_for(inst: np.ndarray, classes: dict[int, int]) -> tuple[torch.Tensor, ...]:
    """Perfect network outputs for instance ids ``inst`` (1, H, W) of the given classes."""
    heat, offset, _ = instance_targets(inst)
    logits = torch.full((18, *inst.shape[1:]), -5.0)
    logits[0] = 5.0
    for iid, cls in classes.items():
        m = torch.from_numpy(inst[0] == iid)
        logits[0][m] = -5.0
        logits[cls][m] = 5.0
    return logits, torch.from_numpy(heat[0]), torch.from_numpy(offset[0])


def test_class_regions_scored_by_class_probability() -> None:
    classes = np.zeros((6, 8), np.uint8)
    classes[:, :4], classes[:3, 4:] = 2, 5
    logits = torch.zeros(18, 6, 8)
    logits[2, :, :4] = torch.linspace(1.0, 4.0, 4)  # confidence grows along the rows
    logits[5, :3, 4:] = 0.5
    found = class_region_instances(classes, logits)
    assert [i.class_id for i in found] == [2, 5]  # highest score first
    probs = torch.softmax(logits, dim=0)
    for inst in found:
        assert np.array_equal(inst.mask, classes == inst.class_id)
        expected = probs[inst.class_id][torch.from_numpy(inst.mask)].double().mean()
        assert inst.score == pytest.approx(float(expected), rel=1e-6)
    # without probabilities: score 1; logits of another size are refused
    assert [i.score for i in class_region_instances(classes)] == [1.0, 1.0]
    with pytest.raises(InvalidValueError, match="differ in size"):
        class_region_instances(classes, logits[:, :5])


def test_grouping_separates_two_objects_of_one_class() -> None:
    inst = _two_blobs()
    logits, heat, offset = _outputs_for(inst, {1: 3, 2: 3})
    found = group_instances(logits, heat, offset)
    assert len(found) == 2 and all(i.class_id == 3 for i in found)
    masks = sorted((i.mask for i in found), key=lambda m: int(m.sum()))
    assert np.array_equal(masks[0], inst[0] == 1) and np.array_equal(masks[1], inst[0] == 2)
    assert all(0.9 < i.score <= 1.0 for i in found)
    # the class map alone sees one object of class 3
    regions = class_region_instances(np.where(inst[0] > 0, 3, 0))
    assert len(regions) == 1 and regions[0].score == 1.0
    # Panoptic-DeepLab's class-agnostic rule gives the same two here
    agnostic = group_instances(logits, heat, offset, grouping="agnostic")
    assert sorted(int(i.mask.sum()) for i in agnostic) == sorted(int(m.sum()) for m in masks)
    # no centre above the threshold: the class is one object (agnostic: nothing)
    (whole,) = group_instances(logits, heat * 0.05, offset)
    assert np.array_equal(whole.mask, inst[0] > 0) and whole.score > 0.9  # its class is sure
    (weak,) = group_instances(logits, heat * 0.05, offset, scoring="heat")
    assert np.array_equal(weak.mask, whole.mask) and weak.score < 0.1  # its centre is not
    assert group_instances(logits, heat * 0.05, offset, grouping="agnostic") == []
    with pytest.raises(InvalidValueError, match="grouping"):
        group_instances(logits, heat, offset, grouping="nearest")


def test_grouping_scoring_and_split_ratio() -> None:
    inst = _two_blobs()
    logits, heat, offset = _outputs_for(inst, {1: 3, 2: 3})
    r, c = np.nonzero(inst[0] == 1)
    heat[0][torch.from_numpy(inst[0] == 1)] *= 0.4  # the first object's centre is weak
    two = group_instances(logits, heat, offset, scoring="heat")
    assert len(two) == 2 and two[1].score < 0.5 * two[0].score
    # a weak second centre of the class is dropped: the class is one instance
    (one,) = group_instances(logits, heat, offset, split_ratio=0.5)
    assert np.array_equal(one.mask, inst[0] > 0)
    assert len(group_instances(logits, heat, offset, split_ratio=0.3)) == 2
    # scored by the class probability alone (the default), both objects score the same
    by_class = group_instances(logits, heat, offset)
    prob = float(torch.softmax(logits[:, r[0], c[0]], 0)[3])
    assert [i.score for i in by_class] == pytest.approx([prob, prob])
    with pytest.raises(InvalidValueError, match="scoring"):
        group_instances(logits, heat, offset, scoring="area")
    with pytest.raises(InvalidValueError, match="split_ratio"):
        group_instances(logits, heat, offset, split_ratio=1.5)


def test_separable_max_filter_equals_max_pooling() -> None:
    from redsim.detection.instance import _max_filter

    x = torch.rand(37, 53)
    for k in (1, 3, 7, 25):
        want = torch.nn.functional.max_pool2d(x[None, None], k, 1, k // 2)[0, 0]
        assert torch.equal(_max_filter(x, k), want)


def test_coco_metrics_score_perfect_partial_and_empty_predictions() -> None:
    inst = _two_blobs()
    truths = [[(inst[0] == 1, 3), (inst[0] == 2, 5)]]
    perfect = [[Instance(inst[0] == 1, 3, 0.9), Instance(inst[0] == 2, 5, 0.8)]]
    m = coco_instance_metrics(truths, perfect)
    assert m == pytest.approx({"ap": 1.0, "ap50": 1.0, "ap75": 1.0})
    wrong_class = [[Instance(inst[0] == 1, 3, 0.9), Instance(inst[0] == 2, 6, 0.8)]]
    assert coco_instance_metrics(truths, wrong_class)["ap"] < 0.6
    assert coco_instance_metrics(truths, [[]]) == {"ap": 0.0, "ap50": 0.0, "ap75": 0.0}
    with pytest.raises(InvalidValueError, match="views"):
        coco_instance_metrics(truths, [])


def test_coco_metrics_equal_cocos_own_summary() -> None:
    """The shortened evaluation (all areas, 100 detections) gives COCO's AP, AP50, AP75."""
    import contextlib
    import io

    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    rng = np.random.default_rng(1)
    truths, preds = [], []
    for _ in range(40):
        gt, pr = [], []
        for cls in rng.choice(17, size=3, replace=False) + 1:
            m = np.zeros((40, 60), bool)
            r, c = rng.integers(0, 25), rng.integers(0, 40)
            m[r : r + int(rng.integers(5, 15)), c : c + int(rng.integers(5, 20))] = True
            gt.append((m, int(cls)))
            if rng.random() < 0.85:
                shifted = np.roll(m, int(rng.integers(-3, 4)), int(rng.integers(0, 2)))
                wrong = rng.random() < 0.1
                pr.append(Instance(shifted, int(cls) % 17 + 1 if wrong else int(cls), rng.random()))
        truths.append(gt)
        preds.append(pr)
    ours = coco_instance_metrics(truths, preds)

    def enc(m: np.ndarray) -> dict:  # type: ignore[type-arg]
        return mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))  # type: ignore[no-any-return]

    anns = [
        {"id": k, "image_id": i, "category_id": c, "segmentation": enc(m),
         "area": float(m.sum()), "bbox": [float(v) for v in mask_utils.toBbox(enc(m))],
         "iscrowd": 0}
        for k, (i, (m, c)) in enumerate(
            ((i, t) for i, gt in enumerate(truths) for t in gt), start=1
        )
    ]  # fmt: skip
    res = [
        {"image_id": i, "category_id": p.class_id, "segmentation": enc(p.mask), "score": p.score}
        for i, pr in enumerate(preds)
        for p in pr
    ]
    gt_api = COCO()
    gt_api.dataset = {
        "images": [{"id": i, "height": 40, "width": 60} for i in range(len(truths))],
        "annotations": anns,
        "categories": [{"id": c} for c in range(1, 18)],
    }
    with contextlib.redirect_stdout(io.StringIO()):
        gt_api.createIndex()
        ev = COCOeval(gt_api, gt_api.loadRes(res), "segm")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    assert 0.2 < ours["ap"] < 0.95
    assert [ours["ap"], ours["ap50"], ours["ap75"]] == pytest.approx(list(ev.stats[:3]), abs=1e-12)


def test_two_of_a_kind_scenes_repeat_one_red_class(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from redsim.assets import catalog

    names = [dt.two_of_a_kind_names(9100, i) for i in range(20)]
    assert names == [dt.two_of_a_kind_names(9100, i) for i in range(20)]  # seeded
    for n in names:
        assert n[0] == n[1] and len(set(n)) == len(n) - 1 and 4 <= len(n) <= 7
        assert set(n) <= set(catalog.OBJECT_NAMES)
    with pytest.raises(InvalidValueError, match="fresh scenes"):
        dt.evaluate_detector("oracle", tmp_path, data=tmp_path, two_of_a_kind=True)


def test_instance_network_heads_and_loss() -> None:
    torch.manual_seed(0)
    net = DeepLabV3Plus(SegNetConfig(fusion="feature", instance=True)).eval()
    x, d = torch.rand(2, 3, 64, 96), torch.rand(2, 1, 64, 96)
    logits, centre, offset = net.forward_all(x, d)
    assert logits.shape == (2, 18, 64, 96)
    assert centre is not None and centre.shape == (2, 1, 64, 96)
    assert offset is not None and offset.shape == (2, 2, 64, 96)
    torch.testing.assert_close(net(x, d), logits)
    # a semantic network has no instance heads, and its weights keep their layout
    plain = DeepLabV3Plus(SegNetConfig(fusion="feature"))
    assert plain.forward_all(x, d)[1:] == (None, None)
    assert set(net.state_dict()) - set(plain.state_dict()) == {
        k for k in net.state_dict() if k.startswith("instance_head.")
    }
    inst = np.zeros((2, 64, 96), np.uint8)
    inst[:, 10:30, 20:50] = 1
    heat_t, off_t, thing = (torch.from_numpy(a) for a in instance_targets(inst))
    zero = instance_loss(heat_t, off_t, heat_t, off_t, thing)
    assert float(zero) == 0.0
    assert float(instance_loss(heat_t * 0, off_t * 0, heat_t, off_t, thing)) > 0.1


def _cfg(**kw):  # type: ignore[no-untyped-def]
    base = dict(
        model="panoptic",
        fusion="feature",
        steps=24,
        batch=4,
        crop=(64, 96),
        resolution=(120, 160),
        lr=3e-3,
        warmup=4,
        view_stride=30,
        val_stride=90,
        eval_every=12,
        threads=2,
    )
    return dt.DetectorTrainConfig(**{**base, **kw})


def _loss(net: DeepLabV3Plus, batch: tuple) -> float:  # type: ignore[type-arg]
    x, d, y, crops = batch
    heat_t, off_t, thing = (torch.from_numpy(a) for a in instance_targets(crops.ids))
    with torch.inference_mode():
        logits, centre, offset = net.forward_all(x, d)
        assert centre is not None and offset is not None
        ce = torch.nn.functional.cross_entropy(logits, y)
        return float(ce + instance_loss(centre, offset, heat_t, off_t, thing))


def test_panoptic_trains_from_semantic_weights_and_detects(dataset_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from redsim.dataset.readers import open_dataset

    sem = tmp_path / "sem"
    dt.train_detector(
        dataset_dir, sem, _cfg(model="deeplabv3", steps=8, eval_every=8), progress=False
    )
    out = tmp_path / "pan"
    dt.train_detector(dataset_dir, out, _cfg(init=str(sem / "best.pt")), progress=False)
    data = dt.SegmentationData.load(out / "data" / "train")
    assert data.instance is not None  # decoded with instance ids for this model
    batch = dt._batch(data, np.random.default_rng(9), 8, (120, 160))
    trained, meta = load_weights(out / "best.pt")
    assert meta["model"] == "panoptic" and trained.config.instance
    torch.manual_seed(0)
    fresh = DeepLabV3Plus(SegNetConfig(fusion="feature", instance=True)).eval()
    assert _loss(trained, batch) < 0.8 * _loss(fresh, batch)
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [e["step"] for e in log] == [12, 24]
    assert all(0.0 <= e["val_ap"] <= 1.0 and "val_mean_iu" in e for e in log)

    # starting weights: the encoder is copied, only the instance heads start fresh
    net = dt.build_net(_cfg())
    missing = dt.init_from(net, sem / "best.pt")
    assert missing and all(k.startswith("instance_head.") for k in missing)
    src, _ = load_weights(sem / "best.pt")
    torch.testing.assert_close(net.encoder.stem[0][0].weight, src.encoder.stem[0][0].weight)
    with pytest.raises(RedsimError, match="does not fit"):
        dt.init_from(dt.build_net(_cfg(fusion="pixel")), sem / "best.pt")

    # the detector: instances at the image's size, the target's best instance
    assert "panoptic-deeplab" in DETECTORS.names()
    det = make_detector("panoptic-deeplab", weights=out / "best.pt")
    reader = open_dataset(dataset_dir)
    sid = reader.split("test")[0]
    info = reader.scene_info(sid)
    view = reader.view(sid, 10, rgb=True)
    found = det.instances(view.rgb, view.depth_m)  # type: ignore[attr-defined]
    assert all(i.mask.shape == (120, 160) and 0.0 <= i.score <= 1.0 for i in found)
    mask = det.detect(DetectionInput(view.rgb, view.depth_m, info.names[0]))
    assert mask.shape == (120, 160) and mask.dtype == bool
    with pytest.raises(InvalidValueError, match="instance network"):
        make_detector("panoptic-deeplab", weights=sem / "best.pt")

    # evaluation: COCO AP from the instances, and from class regions for a semantic model
    m = dt.evaluate_detector(
        "panoptic-deeplab", tmp_path / "ev", data=dataset_dir, weights=out / "best.pt",
        view_stride=60, progress=False,
    )  # fmt: skip
    assert m["instance_source"] == "instances" and 0.0 <= m["ap"] <= 1.0
    assert 0.0 <= m["ap75"] <= m["ap50"] <= 1.0 and "mean_iu" in m["metrics"]
    s = dt.evaluate_detector(
        "deeplab-feature", tmp_path / "ev2", data=dataset_dir, weights=sem / "best.pt",
        view_stride=60, progress=False,
    )  # fmt: skip
    assert s["instance_source"] == "class regions" and 0.0 <= s["ap"] <= 1.0


def test_shipped_panoptic_separates_two_cubes() -> None:
    """The shipped instance weights split two objects of one class, which the class map
    cannot, in randomised renders of a scene they never saw."""
    from redsim import geometry as geo
    from redsim import render, scene
    from redsim.randomization import ON, scene_rng, view_rng

    det = make_detector("panoptic-deeplab")
    assert det.scoring == "class"  # type: ignore[attr-defined]
    with pytest.raises(InvalidValueError, match="scoring"):
        make_detector("panoptic-deeplab", scoring="area")
    sc = scene.sample_scene(3, names=["cube", "orange", "cube"], allow_repeats=True)
    sm = scene.build_model(sc, with_robot=False, textured=True)
    data = sm.make_data()
    with render.SceneRenderer(sm, 240, 320, randomization=ON) as r:
        r.randomize_scene(scene_rng(79, 0))
        for v in (0, 60, 120):
            view = r.render_viewpoint(
                data, geo.viewpoint_from_index(v), amodal=False, rng=view_rng(79, 0, v)
            )
            cubes = [i.mask for i in det.instances(view.rgb, view.depth_m) if i.class_id == 1]  # type: ignore[attr-defined]
            picks = []
            for k in (1, 3):  # each true cube has its own instance, with IoU > 0.7
                truth = view.modal == k
                ious = [(m & truth).sum() / (m | truth).sum() for m in cubes]
                assert max(ious) > 0.7
                picks.append(int(np.argmax(ious)))
            assert picks[0] != picks[1]
