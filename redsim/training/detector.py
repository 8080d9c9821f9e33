"""Train and evaluate the semantic-segmentation detectors on a RED-format dataset.

Data: the views of a split are decoded once into a cache of three arrays (RGB, depth
in mm, class labels) at the network's resolution, written atomically in the run
folder (``data/``); training reads random crops of them. Labels are class ids per
pixel (0 = background, 1..17 the catalog classes), from each view's instance mask and
its scene's objects.

Training: AdamW with a linear warm-up and cosine decay, cross-entropy, random crops
and horizontal flips. The run folder holds ``checkpoint.pt`` (everything needed to
resume exactly, written every ``eval_every`` steps), ``best.pt`` (the weights with the
best validation mean IU) and ``log.jsonl``. A run that is stopped resumes where its
checkpoint stands; the same seed gives the same weights.

Metrics (:func:`segmentation_metrics`) come from the summed confusion matrix
(``torchmetrics``): pixel accuracy, mean class accuracy, mean IU and frequency-weighted
IU, as in the paper's Table I (Long et al.'s definitions). Intervals are a bootstrap
over test images.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from redsim import io, provenance
from redsim.detection.checkpoint import FORMAT, FORMAT_VERSION
from redsim.detection.segnet import DeepLabV3Plus, SegNetConfig, class_map, to_tensors
from redsim.errors import InvalidValueError, RedsimError
from redsim.training.checkpoint import save

MODELS = ("deeplabv3", "pointnet-seg", "panoptic")
"""``deeplabv3``: semantic segmentation of the image (:mod:`redsim.detection.segnet`);
``pointnet-seg``: target / other per point of the view cloud (:mod:`redsim.detection.pointseg`);
``panoptic``: the DeepLabV3+ with Panoptic-DeepLab's instance heads
(:mod:`redsim.detection.instance`)."""


LOSSES = ("ce", "ce+dice", "ohem")
"""The semantic losses of :class:`DetectorTrainConfig`'s ``loss``."""
OHEM_PROBABILITY = 0.7
"""``ohem``: a pixel is hard while its true class has a probability below this."""
OHEM_MIN_FRACTION = 0.125
"""``ohem``: the hardest fraction of the pixels kept at least."""


@dataclasses.dataclass(frozen=True)
class DetectorTrainConfig:
    """A detector training run (stored in its checkpoint)."""

    model: str = "deeplabv3"
    fusion: str = "none"
    seed: int = 0
    steps: int = 3000
    batch: int = 8
    crop: tuple[int, int] = (120, 160)
    """Training crops (rows, cols) of the full-resolution views."""
    resolution: tuple[int, int] = (240, 320)
    """The network's input size; views of another size are resized to it."""
    lr: float = 3e-3
    weight_decay: float = 1e-4
    warmup: int = 100
    view_stride: int = 3
    """Train on every ``view_stride``-th view of each training scene (60 of 180)."""
    val_stride: int = 9
    eval_every: int = 250
    class_weights: str = "none"
    """Cross-entropy class weights: ``none``, or ``sqrt`` (1 / sqrt(frequency) on the
    training pixels, normalised to mean 1: thin objects count more, but the background
    counts so little that a first run painted the textured turntable as objects: val
    pixel acc 0.72 after 1,000 steps)."""
    loss: str = "ce"
    """The semantic loss (:func:`segmentation_loss`): ``ce`` (cross-entropy), ``ce+dice``
    (plus one minus the soft Dice overlap of each class present in the batch, so that a
    thin class counts as much as the background) or ``ohem`` (the cross-entropy of the
    hard pixels only: those whose true class has probability below 0.7, and at least the
    hardest eighth of the batch)."""
    point_pos_weight: float = 4.0
    """``pointnet-seg``: weight of the target's points in the binary cross-entropy. About
    5 % of a view's points are the target; unweighted, a first run learned to flag
    nothing (validation target IoU 0.04 after 500 steps)."""
    point_dice: bool = True
    """``pointnet-seg``: add a soft Dice loss per cloud (the IoU-like overlap of the
    predicted and true target points) to the cross-entropy."""
    threads: int = 0
    """Torch threads (0: torch's default)."""
    fine: int = 0
    """``deeplabv3``: channels of the stride-2 decoder skip (:class:`SegNetConfig`'s
    ``fine``; 0: none)."""
    rare_crops: float = 0.0
    """The fraction of each batch's crops placed on a pixel of a rarely seen object class
    (:class:`RareClassCrops`: class ``c`` drawn with probability proportional to
    ``exp((1 - f_c) / rare_temperature)``, ``f_c`` its share of the training pixels, as in
    DAFormer's rare class sampling, Hoyer et al., CVPR 2022); 0: every crop uniform."""
    rare_temperature: float = 0.01
    """The temperature of :attr:`rare_crops`' class draw: lower draws the rarest classes
    more often (0.01, DAFormer's, gives 0.2-12 % per class on the RED training views)."""
    ema: float = 0.0
    """Decay of an exponential moving average of the weights and batch-norm statistics
    (0: none). With it, validation, ``best.pt`` and the shipped weights are the average,
    not the raw weights; training itself is unchanged. The decay ramps up as
    ``min(ema, (1 + step) / (10 + step))`` so that early averages do not hold on to the
    random start."""
    init: str = ""
    """A detector weights file to start from (e.g. the shipped semantic weights for a
    ``panoptic`` run: its new instance heads start fresh); "": random initialisation.
    The network shapes must match apart from the instance heads."""

    def __post_init__(self) -> None:
        if not self.point_pos_weight > 0:
            raise InvalidValueError(f"point_pos_weight must be > 0, got {self.point_pos_weight}")
        if self.model not in MODELS:
            raise InvalidValueError(
                f"unknown detector model {self.model!r}; valid: {', '.join(MODELS)}"
            )
        SegNetConfig(fusion=self.fusion, fine=self.fine)  # checks the fusion and the skip
        if self.model == "pointnet-seg" and self.fusion != "none":
            raise InvalidValueError(
                "pointnet-seg reads depth as its point cloud: it takes no --depth fusion"
            )
        if self.loss != "ce" and self.model == "pointnet-seg":
            raise InvalidValueError(
                "pointnet-seg has its own loss (point_pos_weight, point_dice); loss is for "
                "the deeplabv3 and panoptic models"
            )
        if self.init and self.model == "pointnet-seg":
            raise InvalidValueError(
                "init (starting weights) is for the deeplabv3 and panoptic models"
            )
        if not 0.0 <= self.rare_crops <= 1.0:
            raise InvalidValueError(
                f"rare_crops (a fraction) must be in [0, 1], got {self.rare_crops}"
            )
        if not self.rare_temperature > 0:
            raise InvalidValueError(f"rare_temperature must be > 0, got {self.rare_temperature}")
        if self.rare_crops > 0 and self.model == "pointnet-seg":
            raise InvalidValueError("rare_crops places image crops: it is for the deeplabv3 model")
        if not 0.0 <= self.ema < 1.0:
            raise InvalidValueError(f"ema (a decay) must be in [0, 1), got {self.ema}")
        for name in ("steps", "batch", "view_stride", "val_stride", "eval_every"):
            if int(getattr(self, name)) < 1:
                raise InvalidValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.class_weights not in ("none", "sqrt"):
            raise InvalidValueError(
                f"class_weights must be none or sqrt, got {self.class_weights!r}"
            )
        if self.loss not in LOSSES:
            raise InvalidValueError(f"unknown loss {self.loss!r}; valid: {', '.join(LOSSES)}")
        if self.crop[0] > self.resolution[0] or self.crop[1] > self.resolution[1]:
            raise InvalidValueError(f"crop {self.crop} must fit the resolution {self.resolution}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DetectorTrainConfig:
        kwargs: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**kwargs)


# --------------------------------------------------------------------------- data


@dataclasses.dataclass
class SegmentationData:
    """Decoded views: rgb (N, H, W, 3) uint8, depth_mm (N, H, W) uint16, label (N, H, W)
    uint8 and, when decoded with ``instances``, instance (N, H, W) uint8 (the modal
    instance ids)."""

    rgb: NDArray[np.uint8]
    depth_mm: NDArray[np.uint16]
    label: NDArray[np.uint8]
    instance: NDArray[np.uint8] | None = None

    def __len__(self) -> int:
        return len(self.label)

    @staticmethod
    def load(folder: Path) -> SegmentationData:
        rgb, depth, label = (
            np.load(folder / f"{k}.npy", mmap_mode="r") for k in ("rgb", "depth_mm", "label")
        )
        inst = folder / "instance.npy"
        return SegmentationData(
            rgb, depth, label, np.load(inst, mmap_mode="r") if inst.is_file() else None
        )

    def objects(self, i: int) -> list[tuple[NDArray[np.bool_], int]]:
        """View i's visible objects as (mask, class id); needs the instance array."""
        if self.instance is None:
            raise InvalidValueError("these views were decoded without instance ids")
        inst, label = np.asarray(self.instance[i]), np.asarray(self.label[i])
        out = []
        for iid in np.unique(inst):
            if iid > 0:
                mask = inst == iid
                out.append((mask, int(np.bincount(label[mask]).argmax())))
        return out


def view_labels(
    modal: NDArray[np.uint8], instance_ids: tuple[int, ...], class_ids: tuple[int, ...]
) -> NDArray[np.uint8]:
    """Class id per pixel from a view's instance mask and its scene's objects."""
    lut = np.zeros(256, dtype=np.uint8)
    for iid, cid in zip(instance_ids, class_ids, strict=True):
        lut[iid] = cid
    return lut[modal]


def _resize(img: NDArray[Any], size: tuple[int, int], nearest: bool) -> NDArray[Any]:
    import cv2

    if img.shape[:2] == size:
        return img
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
    return cv2.resize(img, (size[1], size[0]), interpolation=interp)


def build_data(
    reader: Any,
    split: str,
    stride: int,
    resolution: tuple[int, int],
    folder: Path,
    progress: bool = False,
    instances: bool = False,
) -> SegmentationData:
    """Decode every ``stride``-th view of a split into ``folder`` (atomically; reused).

    ``reader``: one dataset reader, or a list of them: their ``split`` scenes are decoded
    one after the other into one cache (e.g. a dataset's train split and the scenes of a
    training-only dataset made with ``dataset generate --split 1,0,0``). The cache records
    its sources and is redone when they change. ``instances``: also keep the instance ids
    (a cache decoded without them is redone)."""
    readers = list(reader) if isinstance(reader, (list, tuple)) else [reader]
    sources = [
        {"root": str(Path(r.root).resolve()), "scenes": list(r.split(split))} for r in readers
    ]
    done = folder / "done.json"
    if done.is_file() and (not instances or (folder / "instance.npy").is_file()):
        record = json.loads(done.read_text())
        # a cache written before sources were recorded holds one dataset's split
        if record.get("sources", sources if len(readers) == 1 else None) == sources and (
            record.get("stride", stride) == stride
        ):
            return SegmentationData.load(folder)
    views = [(r, s, v) for r in readers for s in r.split(split) for v in range(0, 180, stride)]
    if not views:
        roots = ", ".join(str(r.root) for r in readers)
        raise RedsimError(f"{roots}: no {split!r} scenes")
    h, w = resolution
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    rgb = np.lib.format.open_memmap(tmp / "rgb.npy", "w+", np.uint8, (len(views), h, w, 3))
    depth = np.lib.format.open_memmap(tmp / "depth_mm.npy", "w+", np.uint16, (len(views), h, w))
    label = np.lib.format.open_memmap(tmp / "label.npy", "w+", np.uint8, (len(views), h, w))
    inst = (
        np.lib.format.open_memmap(tmp / "instance.npy", "w+", np.uint8, (len(views), h, w))
        if instances
        else None
    )
    it: Any = enumerate(views)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(views), desc=f"decode {split}", unit="view")
    infos: dict[tuple[int, str], Any] = {}
    for k, (r, sid, v) in it:
        key = (id(r), sid)
        info = infos.get(key) or infos.setdefault(key, r.scene_info(sid))
        view = r.view(sid, v, rgb=True, depth=True, modal=True)
        if view.rgb is None:
            raise RedsimError(f"{r.root}: scene {sid} view {v} has no RGB image")
        rgb[k] = _resize(view.rgb, resolution, nearest=False)
        mm = np.rint(np.asarray(view.depth_m) * 1000.0).clip(0, 65535).astype(np.uint16)
        depth[k] = _resize(mm, resolution, nearest=True)
        label[k] = _resize(
            view_labels(view.modal, info.instance_ids, info.class_ids), resolution, nearest=True
        )
        if inst is not None:
            inst[k] = _resize(np.asarray(view.modal, np.uint8), resolution, nearest=True)
    for a in (rgb, depth, label, inst):
        if a is not None:
            a.flush()
    del rgb, depth, label, inst
    io.atomic_write_json(
        tmp / "done.json",
        {"split": split, "stride": stride, "views": len(views), "sources": sources},
    )
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return SegmentationData.load(folder)


@dataclasses.dataclass
class InstanceCrops:
    """The instance ids of a batch of training crops, and the centre of each object of
    the whole view it was cut from, in the crop's coordinates (it may lie outside): the
    centre an evaluation on the whole view finds."""

    ids: NDArray[np.uint8]
    centres: list[dict[int, tuple[float, float]]]


@dataclasses.dataclass
class RareClassCrops:
    """Where to place crops on rare classes: each object class's probability of being
    drawn and the training views that hold it (built once from the labels)."""

    classes: NDArray[np.int64]
    prob: NDArray[np.float64]
    views: list[NDArray[np.int64]]
    share: NDArray[np.float64]
    """Each class's share of the training pixels (all classes, background first)."""

    @staticmethod
    def build(data: SegmentationData, classes: int, temperature: float) -> RareClassCrops:
        n = len(data)
        counts = np.zeros((n, classes), np.int64)
        for k in range(0, n, 256):
            block = np.asarray(data.label[k : k + 256]).reshape(min(256, n - k), -1)
            for j, row in enumerate(block):
                counts[k + j] = np.bincount(row, minlength=classes)[:classes]
        total = counts.sum(axis=0).astype(np.float64)
        share = total / total.sum()
        present = np.flatnonzero(total[1:] > 0) + 1  # object classes seen in training
        if present.size == 0:
            raise RedsimError("rare_crops: the training views hold no object pixels")
        logit = (1.0 - share[present]) / temperature
        prob = np.exp(logit - logit.max())
        return RareClassCrops(
            present,
            prob / prob.sum(),
            [np.flatnonzero(counts[:, c] > 0) for c in present],
            share,
        )

    def place(
        self, data: SegmentationData, rng: np.random.Generator, crop: tuple[int, int]
    ) -> tuple[int, int, int]:
        """(view, top row, left column) of a crop that holds a pixel of a drawn class."""
        k = int(rng.choice(len(self.classes), p=self.prob))
        view = int(rng.choice(self.views[k]))
        _, h, w = data.label.shape
        pixels = np.flatnonzero(np.asarray(data.label[view]).ravel() == self.classes[k])
        py, px = divmod(int(rng.choice(pixels)), w)
        ch, cw = crop
        y0 = int(rng.integers(max(0, py - ch + 1), min(py, h - ch) + 1))
        x0 = int(rng.integers(max(0, px - cw + 1), min(px, w - cw) + 1))
        return view, y0, x0


def _batch(
    data: SegmentationData,
    rng: np.random.Generator,
    batch: int,
    crop: tuple[int, int],
    rare: RareClassCrops | None = None,
    rare_count: int = 0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, InstanceCrops | None]:
    """Random crops (flipped half the time): RGB, depth, class labels and, where the
    data hold them, the crops' instances. With ``rare``, the first ``rare_count`` crops
    are placed on a rare class's pixel (:class:`RareClassCrops`)."""
    from redsim.detection.instance import object_centres

    n, h, w = data.label.shape
    idx = rng.integers(0, n, size=batch)
    ch, cw = crop
    placed = [rare.place(data, rng, crop) for _ in range(rare_count)] if rare is not None else []
    rgb = np.empty((batch, ch, cw, 3), np.uint8)
    dep = np.empty((batch, ch, cw), np.uint16)
    lab = np.empty((batch, ch, cw), np.uint8)
    ins = np.empty((batch, ch, cw), np.uint8) if data.instance is not None else None
    centres: list[dict[int, tuple[float, float]]] = []
    for b, i in enumerate(idx):
        if b < len(placed):
            i, y0, x0 = placed[b]
        else:
            y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
        sl = (int(i), slice(y0, y0 + ch), slice(x0, x0 + cw))
        r, d, lb = data.rgb[sl], data.depth_mm[sl], data.label[sl]
        ib = data.instance[sl] if data.instance is not None else None
        flip = rng.random() < 0.5
        if flip:
            r, d, lb = r[:, ::-1], d[:, ::-1], lb[:, ::-1]
            ib = ib[:, ::-1] if ib is not None else None
        rgb[b], dep[b], lab[b] = r, d, lb
        if ins is not None and ib is not None and data.instance is not None:
            ins[b] = ib
            whole = object_centres(data.instance[int(i)])
            centres.append(
                {
                    k: (cr - y0, (cw - 1 - (cc - x0)) if flip else cc - x0)
                    for k, (cr, cc) in whole.items()
                }
            )
    x, d_t = to_tensors(rgb, dep)
    crops = InstanceCrops(ins, centres) if ins is not None else None
    return x, d_t, torch.from_numpy(lab.astype(np.int64)), crops


# --------------------------------------------------------------------------- metrics


def confusion_per_image(
    net: DeepLabV3Plus, data: SegmentationData, batch: int = 8, progress: bool = False
) -> NDArray[np.int64]:
    """(N, C, C) confusion matrix of each image (rows: truth, columns: prediction)."""
    from torchmetrics.functional.classification import multiclass_confusion_matrix

    c = net.config.classes
    out = np.zeros((len(data), c, c), dtype=np.int64)
    net.eval()
    starts: Any = range(0, len(data), batch)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="evaluate", unit="batch")
    with torch.inference_mode():
        for s in starts:
            sl = slice(s, min(s + batch, len(data)))
            x, d = to_tensors(data.rgb[sl], data.depth_mm[sl])
            pred = class_map(net(x, d)).long()
            truth = torch.from_numpy(np.asarray(data.label[sl], dtype=np.int64))
            for k in range(pred.shape[0]):
                out[s + k] = multiclass_confusion_matrix(
                    pred[k].reshape(-1), truth[k].reshape(-1), num_classes=c
                ).numpy()
    return out


def class_ious(confusion: NDArray[np.integer]) -> NDArray[np.float64]:
    """Each class's IU from a (C, C) confusion matrix; 0 for a class neither true nor
    predicted anywhere."""
    cm = np.asarray(confusion, dtype=np.float64)
    tp = np.diag(cm)
    union = cm.sum(axis=1) + cm.sum(axis=0) - tp
    return np.where(union > 0, tp / np.maximum(union, 1), 0.0)


def segmentation_metrics(confusion: NDArray[np.integer]) -> dict[str, float]:
    """Pixel acc, mean acc, mean IU, f.w. IU from a (C, C) confusion matrix; classes
    absent from the truth do not count in the means."""
    cm = np.asarray(confusion, dtype=np.float64)
    truth = cm.sum(axis=1)
    tp = np.diag(cm)
    present = truth > 0
    iu = class_ious(confusion)
    acc = np.where(present, tp / np.maximum(truth, 1), 0.0)
    freq = truth / max(truth.sum(), 1.0)
    return {
        "pixel_acc": float(tp.sum() / max(cm.sum(), 1.0)),
        "mean_acc": float(acc[present].mean()),
        "mean_iu": float(iu[present].mean()),
        "fw_iu": float((freq[present] * iu[present]).sum()),
    }


def bootstrap_intervals(
    per_image: NDArray[np.integer], resamples: int = 1000, seed: int = 0
) -> dict[str, list[float]]:
    """95 % percentile intervals of each metric, resampling images with replacement."""
    rng = np.random.default_rng(seed)
    n = len(per_image)
    flat = per_image.reshape(n, -1)
    samples: dict[str, list[float]] = {}
    for _ in range(resamples):
        counts = np.bincount(rng.integers(0, n, n), minlength=n)
        cm = (counts @ flat).reshape(per_image.shape[1:])
        for k, v in segmentation_metrics(cm).items():
            samples.setdefault(k, []).append(v)
    return {
        k: [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] for k, v in samples.items()
    }


def paired_bootstrap(
    per_image: dict[str, NDArray[np.integer]],
    groups: NDArray[np.integer],
    baseline: str,
    metric: str = "mean_iu",
    resamples: int = 2000,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Compare detectors scored on the same images, resampling whole groups (e.g. scenes).

    ``per_image``: name -> (N, C, C) confusion matrix of each of the same N images;
    ``groups``: (N,) the group of each image. A resample draws the groups with
    replacement and sums their confusions; every detector gets the same draws, so the
    differences are paired. Views of one scene are alike, so the scene, not the view,
    is the unit that varies between data sets. Per name: ``value`` (``metric`` over all
    images), ``value_95``, and against ``baseline``: ``diff``, ``diff_95`` and
    ``not_ahead`` (the share of resamples where it is not above the baseline)."""
    if baseline not in per_image:
        raise InvalidValueError(f"baseline {baseline!r} is not one of {', '.join(per_image)}")
    if resamples < 1:
        raise InvalidValueError(f"resamples must be >= 1, got {resamples}")
    groups = np.asarray(groups)
    if groups.ndim != 1:
        raise InvalidValueError(
            f"groups must be one label per image (1-D), got shape {groups.shape}"
        )
    ids, index = np.unique(groups, return_inverse=True)
    sums: dict[str, NDArray[np.int64]] = {}
    for name, cms in per_image.items():
        if len(cms) != len(groups):
            raise InvalidValueError(f"{name}: {len(cms)} images, but {len(groups)} group labels")
        g = np.zeros((len(ids), *cms.shape[1:]), np.int64)
        np.add.at(g, index, cms)
        sums[name] = g
    rng = np.random.default_rng(seed)
    draws = [
        np.bincount(rng.integers(0, len(ids), len(ids)), minlength=len(ids))
        for _ in range(resamples)
    ]
    boot = {
        n: np.array([segmentation_metrics(np.tensordot(w, g, axes=1))[metric] for w in draws])
        for n, g in sums.items()
    }
    value = {n: segmentation_metrics(g.sum(axis=0))[metric] for n, g in sums.items()}
    out: dict[str, dict[str, Any]] = {}
    for n in per_image:
        d = boot[n] - boot[baseline]
        out[n] = {
            "value": value[n],
            "value_95": [float(np.percentile(boot[n], q)) for q in (2.5, 97.5)],
            "diff": value[n] - value[baseline],
            "diff_95": [float(np.percentile(d, q)) for q in (2.5, 97.5)],
            "not_ahead": float((d <= 0).mean()),
        }
    return out


# --------------------------------------------------------------------------- weights


def _model_name(net: torch.nn.Module) -> str:
    from redsim.detection.pointseg import PointSegNet

    if isinstance(net, PointSegNet):
        return "pointnet-seg"
    return "panoptic" if net.config.instance else "deeplabv3"  # type: ignore[union-attr]


def build_net(config: DetectorTrainConfig) -> Any:
    from redsim.detection.pointseg import PointSegNet

    if config.model == "pointnet-seg":
        return PointSegNet()
    return DeepLabV3Plus(
        SegNetConfig(fusion=config.fusion, fine=config.fine, instance=config.model == "panoptic")
    )


def init_from(net: DeepLabV3Plus, path: str | os.PathLike[str]) -> list[str]:
    """Copy a weights file's parameters into ``net``; returns the names it lacked (the
    instance heads, when a semantic file starts an instance run). Any other mismatch
    is an error."""
    from redsim.detection.checkpoint import load_weights

    src, _ = load_weights(path)
    if not isinstance(src, DeepLabV3Plus):
        raise RedsimError(f"{path} holds no DeepLabV3+ network to start from")
    theirs = src.state_dict()
    mine = net.state_dict()
    missing = [k for k in mine if k not in theirs]
    bad = [k for k in mine if k in theirs and theirs[k].shape != mine[k].shape]
    extra = [k for k in theirs if k not in mine]
    if bad or extra or any(not k.startswith("instance_head.") for k in missing):
        raise RedsimError(
            f"{path} does not fit this network (fusion {net.config.fusion!r}, fine "
            f"{net.config.fine}): its network is {src.config.to_dict()}; give weights of the "
            "same fusion and fine skip"
        )
    net.load_state_dict({**mine, **{k: v for k, v in theirs.items()}})
    return missing


def save_weights(path: Path, net: Any, extra: dict[str, Any]) -> Path:
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model": _model_name(net),
        "network": net.config.to_dict(),
        "state_dict": {
            k: v.detach().clone(memory_format=torch.contiguous_format)
            for k, v in net.state_dict().items()
        },
        "provenance": {"git_commit": provenance.git_commit(), **provenance.versions()},
        **extra,
    }
    return save(path, payload)


# --------------------------------------------------------------------------- point clouds


def _point_batch(
    data: SegmentationData, rng: np.random.Generator, batch: int, classes: int, n: int, stride: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Clouds of random views, each with a target class (present 90 % of the time) and
    its per-point labels; mirrored left-right half the time."""
    from redsim.detection.pointseg import view_cloud

    pts = np.zeros((batch, n, 6), np.float32)
    lab = np.zeros((batch, n), np.float32)
    tgt = np.zeros(batch, np.int64)
    for b in range(batch):
        i = int(rng.integers(len(data)))
        depth = np.asarray(data.depth_mm[i], np.float32) / 1000.0
        feats, rc = view_cloud(np.asarray(data.rgb[i]), depth, stride)
        labels = np.asarray(data.label[i])[rc[:, 0], rc[:, 1]]
        present = np.unique(labels[labels > 0])
        if present.size == 0 or rng.random() < 0.1:
            t = int(rng.integers(1, classes))
        else:
            t = int(rng.choice(present))
        if len(feats) == 0:
            continue
        pick = rng.choice(len(feats), size=n, replace=len(feats) < n)
        f = feats[pick]
        if rng.random() < 0.5:
            f[:, 0] = -f[:, 0]
        pts[b], lab[b], tgt[b] = f, labels[pick] == t, t
    return torch.from_numpy(pts), torch.from_numpy(tgt), torch.from_numpy(lab)


def point_loss(
    logits: torch.Tensor, labels: torch.Tensor, pos_weight: float, dice: bool
) -> torch.Tensor:
    """``pointnet-seg``'s loss on (B, N) logits and 0/1 labels: the cross-entropy with the
    target's points weighted ``pos_weight``, plus (``dice``) one minus the soft Dice
    overlap of each cloud, averaged over the clouds that hold target points."""
    weight = torch.tensor(pos_weight, dtype=logits.dtype)
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels, pos_weight=weight)
    if dice:
        prob = torch.sigmoid(logits)
        has = labels.sum(dim=1) > 0
        if bool(has.any()):
            inter = (prob * labels).sum(dim=1)
            total = prob.sum(dim=1) + labels.sum(dim=1)
            loss = loss + (1.0 - 2.0 * inter[has] / total[has].clamp_min(1e-6)).mean()
    return loss


def segmentation_loss(
    logits: torch.Tensor, labels: torch.Tensor, kind: str, weight: torch.Tensor | None = None
) -> torch.Tensor:
    """The semantic loss ``kind`` (:data:`LOSSES`) of (B, C, H, W) logits against (B, H, W)
    class ids; ``weight``: the cross-entropy's class weights."""
    F = torch.nn.functional
    if kind == "ohem":
        per_pixel = F.cross_entropy(logits, labels, weight=weight, reduction="none").reshape(-1)
        # a pixel's loss is -log p(true class) (times its class weight): hard while p < 0.7
        hard = per_pixel > -math.log(OHEM_PROBABILITY) * (
            1.0 if weight is None else weight[labels.reshape(-1)]
        )
        least = max(1, int(OHEM_MIN_FRACTION * per_pixel.numel()))
        if int(hard.sum()) >= least:
            return per_pixel[hard].mean()
        return torch.topk(per_pixel, least, sorted=False).values.mean()
    loss = F.cross_entropy(logits, labels, weight=weight)
    if kind == "ce+dice":
        classes = logits.shape[1]
        prob = torch.softmax(logits, dim=1)
        onehot = F.one_hot(labels, classes).permute(0, 3, 1, 2).to(prob.dtype)
        inter = (prob * onehot).sum(dim=(0, 2, 3))
        total = prob.sum(dim=(0, 2, 3)) + onehot.sum(dim=(0, 2, 3))
        present = onehot.sum(dim=(0, 2, 3)) > 0
        loss = loss + (1.0 - 2.0 * inter[present] / total[present].clamp_min(1e-6)).mean()
    elif kind != "ce":
        raise InvalidValueError(f"unknown loss {kind!r}; valid: {', '.join(LOSSES)}")
    return loss


def target_ious(
    masks_of: Callable[[int, list[int]], list[NDArray[np.bool_]]],
    data: SegmentationData,
    progress: bool = False,
) -> NDArray[np.float64]:
    """IoU of the target mask of every object of every view (``masks_of(i, classes)``
    gives view i's masks for those classes); an object with no visible pixel is skipped."""
    out: list[float] = []
    it: Any = range(len(data))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="target masks", unit="view")
    for i in it:
        label = np.asarray(data.label[i])
        present = [int(c) for c in np.unique(label) if c > 0]
        for c, mask in zip(present, masks_of(i, present), strict=True):
            truth = label == c
            union = np.count_nonzero(mask | truth)
            out.append(np.count_nonzero(mask & truth) / union if union else 1.0)
    return np.asarray(out)


def _pointseg_masks(net: Any, data: SegmentationData) -> Callable[[int, list[int]], list[Any]]:
    from redsim.detection.pointseg import predict_masks

    def masks_of(i: int, classes: list[int]) -> list[NDArray[np.bool_]]:
        depth = np.asarray(data.depth_mm[i], np.float32) / 1000.0
        return predict_masks(net, np.asarray(data.rgb[i]), depth, classes)

    return masks_of


def panoptic_predictions(
    net: DeepLabV3Plus, data: SegmentationData, batch: int = 8
) -> tuple[NDArray[np.int64], list[Any]]:
    """An instance network on every view: the (N, C, C) confusion matrices of its class
    maps and the instances of each view (:func:`~redsim.detection.instance.group_instances`)."""
    from torchmetrics.functional.classification import multiclass_confusion_matrix

    from redsim.detection.instance import group_instances

    c = net.config.classes
    confusion = np.zeros((len(data), c, c), dtype=np.int64)
    found: list[Any] = []
    net.eval()
    with torch.inference_mode():
        for s in range(0, len(data), batch):
            sl = slice(s, min(s + batch, len(data)))
            x, d = to_tensors(data.rgb[sl], data.depth_mm[sl])
            logits, centre, offset = net.forward_all(x, d)
            assert centre is not None and offset is not None
            pred = class_map(logits).long()
            truth = torch.from_numpy(np.asarray(data.label[sl], dtype=np.int64))
            for k in range(pred.shape[0]):
                confusion[s + k] = multiclass_confusion_matrix(
                    pred[k].reshape(-1), truth[k].reshape(-1), num_classes=c
                ).numpy()
                found.append(group_instances(logits[k], centre[k], offset[k]))
    return confusion, found


def _validate(
    net: Any, val: SegmentationData, config: DetectorTrainConfig
) -> tuple[float, dict[str, float]]:
    """(the score that picks the best checkpoint, the validation metrics)."""
    if config.model == "panoptic":
        from redsim.detection.instance import coco_instance_metrics

        confusion, found = panoptic_predictions(net, val)
        m = segmentation_metrics(confusion.sum(axis=0))
        truths = [val.objects(i) for i in range(len(val))]
        m.update(coco_instance_metrics(truths, found, net.config.classes - 1))
        return m["ap"], m
    if config.model == "pointnet-seg":
        net.eval()
        ious = target_ious(_pointseg_masks(net, val), val)
        m = {"target_iou": float(ious.mean()), "target_miss": float((ious < 0.5).mean())}
        return m["target_iou"], m
    m = segmentation_metrics(confusion_per_image(net, val).sum(axis=0))
    return m["mean_iu"], m


# --------------------------------------------------------------------------- training


class WeightAverage:
    """An exponential moving average of a network's weights and floating-point buffers
    (the batch-norm running statistics; integer buffers such as the batch count are
    copied). ``net`` is the averaged copy, always in eval mode."""

    def __init__(self, net: torch.nn.Module, decay: float) -> None:
        import copy

        self.decay = decay
        self.net = copy.deepcopy(net).eval()
        for p in self.net.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, net: torch.nn.Module, step: int) -> None:
        """Fold in ``net`` after optimiser step ``step`` (0-based)."""
        d = min(self.decay, (1.0 + step) / (10.0 + step))
        mine: list[torch.Tensor] = list(self.net.parameters())
        theirs = [p.detach() for p in net.parameters()]
        torch._foreach_lerp_(mine, theirs, 1.0 - d)
        for a, b in zip(self.net.buffers(), net.buffers(), strict=True):
            if a.dtype.is_floating_point:
                a.lerp_(b, 1.0 - d)
            else:
                a.copy_(b)


def _lr_at(step: int, cfg: DetectorTrainConfig) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * min(t, 1.0)))


def train_detector(
    data_dir: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    config: DetectorTrainConfig,
    *,
    progress: bool = True,
    stop_after: int | None = None,
    on_eval: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train (or resume) in ``out``; returns the summary written to ``out/metrics.json``.

    ``data_dir``: a RED-format dataset, or several: training then draws from all their
    train splits and validates on all their val splits (a dataset generated with
    ``--split 1,0,0`` adds training scenes only). ``stop_after``: stop once this many
    steps are done in total (a test's interruption).
    """
    from redsim.dataset.readers import open_dataset

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    dirs = [data_dir] if isinstance(data_dir, (str, os.PathLike)) else list(data_dir)
    if not dirs:
        raise InvalidValueError("train_detector needs at least one dataset folder")
    readers = [open_dataset(d) for d in dirs]
    roots = [str(Path(r.root).resolve()) for r in readers]
    ckpt_path = out / "checkpoint.pt"
    torch.manual_seed(config.seed)
    net = build_net(config)
    if isinstance(net, DeepLabV3Plus):
        # channels-last weights make every convolution (and so its input and output)
        # channels-last: the same functions, about 1.2x faster per training step on a CPU
        # (benchmarks/RESULTS.md, detector_train_step). Sums run in another order and
        # dropout draws its mask in memory order, so a run is reproducible from its seed
        # but not bitwise equal to a contiguous one. The weight files stay contiguous.
        net = net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0xDE7]))
    step, best, log = 0, -1.0, []
    if ckpt_path.is_file():
        state = io.load_torch_payload(
            ckpt_path, FORMAT + "-train", RedsimError, "detector checkpoint"
        )
        # through from_dict: a run written before a setting existed reads its default
        if DetectorTrainConfig.from_dict(state["config"]) != config:
            raise RedsimError(
                f"{out} holds a run with config {state['config']}; this run asks for "
                f"{config.to_dict()}. Resume with the same settings or use another --out"
            )
        # a checkpoint written before the datasets were recorded names none
        if state.get("data", roots) != roots:
            raise RedsimError(
                f"{out} holds a run trained on {state['data']}; this run asks for {roots}. "
                "Resume with the same --data folders or use another --out"
            )
        net.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        rng.bit_generator.state = json.loads(state["rng"])
        torch.set_rng_state(state["torch_rng"])
        step, best, log = state["step"], state["best"], json.loads(state["log"])
    elif config.init:
        init_from(net, config.init)
    # the averaged copy is what validation scores and best.pt keeps
    ema = WeightAverage(net, config.ema) if config.ema > 0 else None
    if ema is not None and ckpt_path.is_file():
        ema.net.load_state_dict(state["ema_state_dict"])
    scored = net if ema is None else ema.net
    panoptic = config.model == "panoptic"
    train = build_data(
        readers,
        "train",
        config.view_stride,
        config.resolution,
        out / "data" / "train",
        progress,
        instances=panoptic,
    )
    val = build_data(
        readers,
        "val",
        config.val_stride,
        config.resolution,
        out / "data" / "val",
        progress,
        instances=panoptic,
    )
    weight = None
    if config.class_weights == "sqrt" and config.model != "pointnet-seg":
        classes = net.config.classes
        freq = np.zeros(classes, np.float64)
        for k in range(0, len(train), 256):
            freq += np.bincount(np.asarray(train.label[k : k + 256]).ravel(), minlength=classes)[
                :classes
            ]
        w = np.where(freq > 0, 1.0 / np.sqrt(np.maximum(freq, 1.0) / freq.sum()), 0.0)
        weight = torch.tensor(w / w[freq > 0].mean(), dtype=torch.float32)
    rare, rare_count = None, 0
    if config.rare_crops > 0:
        rare = RareClassCrops.build(train, net.config.classes, config.rare_temperature)
        rare_count = round(config.rare_crops * config.batch)
    bar = None
    if progress:
        from tqdm import tqdm

        name = config.model if config.model != "deeplabv3" else f"deeplab-{config.fusion}"
        bar = tqdm(total=config.steps, initial=step, desc=name, unit="step")
    t0 = time.perf_counter()
    end = config.steps if stop_after is None else min(config.steps, stop_after)
    running = 0.0
    while step < end:
        net.train()
        for g in opt.param_groups:
            g["lr"] = _lr_at(step, config)
        if config.model == "pointnet-seg":
            pc = net.config
            pts, tgt, lab = _point_batch(
                train, rng, config.batch, pc.classes, pc.num_points, pc.stride
            )
            loss = point_loss(net(pts, tgt), lab, config.point_pos_weight, config.point_dice)
        elif panoptic:
            from redsim.detection.instance import instance_loss, instance_targets

            x, d, y, crops = _batch(train, rng, config.batch, config.crop, rare, rare_count)
            assert crops is not None
            logits, centre, offset = net.forward_all(x, d)
            heat_t, off_t, thing = (
                torch.from_numpy(a) for a in instance_targets(crops.ids, crops.centres)
            )
            loss = segmentation_loss(logits, y, config.loss, weight)
            loss = loss + instance_loss(centre, offset, heat_t, off_t, thing)
        else:
            x, d, y, _ = _batch(train, rng, config.batch, config.crop, rare, rare_count)
            loss = segmentation_loss(net(x, d), y, config.loss, weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if ema is not None:
            ema.update(net, step)
        step += 1
        lv = float(loss.detach())
        running = 0.95 * running + 0.05 * lv if step > 1 else lv
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"loss {running:.3f}")
        if step % config.eval_every == 0 or step == config.steps:
            score, m = _validate(scored, val, config)
            entry = {
                "step": step,
                "loss": running,
                "seconds": time.perf_counter() - t0,
                **{f"val_{k}": v for k, v in m.items()},
            }
            log.append(entry)
            if on_eval is not None:
                on_eval(entry)
            if score > best:
                best = score
                save_weights(
                    out / "best.pt", scored, {"train": config.to_dict(), "step": step, "val": m}
                )
            save(
                ckpt_path,
                {
                    "format": FORMAT + "-train",
                    "config": config.to_dict(),
                    "data": roots,
                    "state_dict": net.state_dict(),
                    **({} if ema is None else {"ema_state_dict": ema.net.state_dict()}),
                    "optimizer": opt.state_dict(),
                    "rng": json.dumps(rng.bit_generator.state),
                    "torch_rng": torch.get_rng_state(),
                    "step": step,
                    "best": best,
                    "log": json.dumps(log),
                },
            )
            io.atomic_write_text(out / "log.jsonl", "".join(json.dumps(e) + "\n" for e in log))
    if bar is not None:
        bar.close()
    summary = {
        "config": config.to_dict(),
        "data": str(dirs[0]) if len(dirs) == 1 else [str(d) for d in dirs],
        "steps_done": step,
        "best_val_score": best,
        "val_score": {"pointnet-seg": "target_iou", "panoptic": "ap"}.get(config.model, "mean_iu"),
        "log": log,
        "git_commit": provenance.git_commit(),
    }
    io.atomic_write_json(out / "metrics.json", summary)
    return summary


# --------------------------------------------------------------------------- evaluation


@dataclasses.dataclass
class _EvalView:
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    modal: NDArray[np.uint8]
    objects: list[tuple[int, int, str]]
    """(instance id, class id, name) of each object of the scene."""


def two_of_a_kind_names(seed: int, index: int) -> list[str]:
    """The classes of fresh scene ``index`` with a repeated class: 3 to 6 distinct RED
    classes drawn from ``(seed, index)``, the first of them twice."""
    from redsim.assets import catalog

    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 0x2C0]))
    pool = list(catalog.OBJECT_NAMES)
    picked = [pool[i] for i in rng.choice(len(pool), size=int(rng.integers(3, 7)), replace=False)]
    return [picked[0], *picked]


def _fresh_views(
    scenes: int,
    seed: int,
    resolution: tuple[int, int],
    view_stride: int,
    two_of_a_kind: bool = False,
) -> Any:
    """Views of ``scenes`` freshly sampled scenes, rendered with randomisation on
    (``two_of_a_kind``: each scene holds one class twice, :func:`two_of_a_kind_names`)."""
    from redsim import geometry as geo
    from redsim import render, scene
    from redsim.assets import catalog
    from redsim.dataset.generate import scene_seed
    from redsim.randomization import ON, scene_rng, view_rng

    entries = catalog.load_catalog()
    for i in range(scenes):
        if two_of_a_kind:
            sc = scene.sample_scene_with_retries(
                scene_seed(seed, i), names=two_of_a_kind_names(seed, i), allow_repeats=True
            )
        else:
            sc = scene.sample_scene_with_retries(scene_seed(seed, i))
        sm = scene.build_model(sc, with_robot=False, textured=True)
        data = sm.make_data()
        objects = [(o.instance_id, entries[o.name].class_id, o.name) for o in sc.objects]
        with render.SceneRenderer(sm, *resolution, randomization=ON) as r:
            r.randomize_scene(scene_rng(seed, i))
            for v in range(0, geo.NUM_VIEWPOINTS, view_stride):
                view = r.render_viewpoint(
                    data, geo.viewpoint_from_index(v), amodal=False, rng=view_rng(seed, i, v)
                )
                yield _EvalView(view.need("rgb"), view.need("depth_m"), view.need("modal"), objects)


def _dataset_views(data: str | os.PathLike[str], split: str, view_stride: int) -> Any:
    from redsim.dataset.readers import open_dataset

    reader = open_dataset(data)
    for sid in reader.split(split):
        info = reader.scene_info(sid)
        objects = list(zip(info.instance_ids, info.class_ids, info.names, strict=True))
        for v in range(0, 180, view_stride):
            view = reader.view(sid, v, rgb=True, depth=True, modal=True)
            if view.rgb is None:
                raise RedsimError(f"{reader.root}: scene {sid} view {v} has no RGB image")
            yield _EvalView(view.rgb, view.need("depth_m"), view.need("modal"), objects)


def _mask_iou(mask: NDArray[np.bool_], truth: NDArray[np.bool_]) -> float:
    union = np.count_nonzero(mask | truth)
    return np.count_nonzero(mask & truth) / union if union else 1.0


def evaluate_detector(
    name: str,
    out: str | os.PathLike[str],
    *,
    data: str | os.PathLike[str] | None = None,
    split: str = "test",
    scenes: int | None = None,
    seed: int = 0,
    weights: str | os.PathLike[str] | None = None,
    view_stride: int = 1,
    resolution: tuple[int, int] = (240, 320),
    progress: bool = True,
    two_of_a_kind: bool = False,
    detector_options: dict[str, Any] | None = None,
    instances_out: list[Any] | None = None,
) -> dict[str, Any]:
    """Score detector ``name`` on a dataset split (``data``) or on ``scenes`` fresh scenes
    rendered with randomisation on (at ``resolution``; ``two_of_a_kind``: each holds one
    class twice); writes ``out/metrics.json``.

    Every detector gets the target-mask scores: for each visible object of each view, the
    IoU of its mask against the object's true visible pixels (``target_iou``, the mean;
    ``target_miss``, the fraction below 0.5, the benchmark's ``detector_miss``). A
    semantic segmenter also gets pixel acc, mean acc, mean IU and f.w. IU over its class
    map, with 95 % bootstrap intervals over views, per-class IU (``class_iu``) and the
    summed confusion matrix (``confusion``: rows truth, columns prediction). Instance
    scores (``ap``, ``ap50``, ``ap75``: COCO mask AP over the visible objects,
    ``pycocotools``) come from an instance model's instances (``instance_source``
    ``instances``) or, for a semantic segmenter, from its class map with each class's
    pixels as one object, scored by the mean probability of its class there (``class
    regions``; ``class regions, score 1`` for a segmenter that gives no probabilities).
    An instance model's target mask is what its ``detect`` returns (the best instance
    of the class). ``detector_options``: keyword arguments of the
    detector (e.g. ``grouping``), recorded. ``instances_out``: a list that receives, per
    view, (its true objects as (mask, class id), the detected instances), e.g. for a
    bootstrap of AP.
    """
    from torchmetrics.functional.classification import multiclass_confusion_matrix

    from redsim.detection import DetectionInput, make_detector

    if view_stride < 1:
        raise InvalidValueError(f"view_stride must be >= 1, got {view_stride}")
    options = dict(detector_options or {})
    if weights is not None:
        options["weights"] = weights
    detector = make_detector(name, **options)
    segment = getattr(detector, "segment", None)
    analyse = getattr(detector, "analyse", None)
    regions = getattr(detector, "class_regions", None)
    if data is not None:
        views = _dataset_views(data, split, view_stride)
        source: dict[str, Any] = {"data": str(data), "split": split}
    elif scenes is not None:
        if scenes < 1:
            raise InvalidValueError(f"scenes must be >= 1, got {scenes}")
        res = tuple(getattr(detector, "resolution", resolution))
        views = _fresh_views(scenes, seed, res, view_stride, two_of_a_kind)  # type: ignore[arg-type]
        source = {
            "scenes": scenes,
            "seed": seed,
            "randomization": "on",
            "resolution": list(res),
            "two_of_a_kind": two_of_a_kind,
        }
    else:
        raise InvalidValueError("give data=DIR or scenes=N")
    if two_of_a_kind and scenes is None:
        raise InvalidValueError("two_of_a_kind applies to fresh scenes (scenes=N), not to data")
    if progress:
        from tqdm import tqdm

        views = tqdm(views, desc=f"evaluate {name}", unit="view")
    classes = 18
    per_image: list[NDArray[np.int64]] = []
    truths: list[list[tuple[NDArray[np.bool_], int]]] = []
    found: list[list[Any]] = []
    ious: list[float] = []
    seconds, n_views = 0.0, 0
    for ev in views:
        n_views += 1
        visible = [o for o in ev.objects if np.any(ev.modal == o[0])]
        t0 = time.perf_counter()
        if segment is not None:
            from redsim.detection.instance import class_region_instances, target_mask

            if analyse is not None:
                pred, view_found = analyse(ev.rgb, ev.depth_m)
            elif regions is not None:
                pred, view_found = regions(ev.rgb, ev.depth_m)
            else:
                pred = segment(ev.rgb, ev.depth_m)
                view_found = class_region_instances(pred)
            seconds += time.perf_counter() - t0
            found.append(view_found)
            truths.append([(ev.modal == iid, c) for iid, c, _ in visible])
            label = view_labels(ev.modal, *zip(*[(o[0], o[1]) for o in ev.objects], strict=True))
            per_image.append(
                multiclass_confusion_matrix(
                    torch.from_numpy(pred.astype(np.int64)).reshape(-1),
                    torch.from_numpy(label.astype(np.int64)).reshape(-1),
                    num_classes=classes,
                ).numpy()
            )
            ious += [
                _mask_iou(
                    target_mask(pred, view_found, c) if analyse is not None else pred == c,
                    ev.modal == iid,
                )
                for iid, c, _ in visible
            ]
        else:
            for iid, _, obj in visible:
                mask = detector.detect(
                    DetectionInput(ev.rgb, ev.depth_m, obj, modal=ev.modal, target_instance=iid)
                )
                ious.append(_mask_iou(mask, ev.modal == iid))
            seconds += time.perf_counter() - t0
    if n_views == 0:
        raise RedsimError("no views to evaluate")
    iou_arr = np.asarray(ious)
    rng = np.random.default_rng(seed)
    boot = [iou_arr[rng.integers(0, len(iou_arr), len(iou_arr))].mean() for _ in range(1000)]
    result: dict[str, Any] = {
        "detector": name,
        "weights": str(weights) if weights is not None else "shipped",
        "detector_options": {k: v for k, v in options.items() if k != "weights"},
        **source,
        "view_stride": view_stride,
        "images": n_views,
        "target_masks": len(iou_arr),
        "target_iou": float(iou_arr.mean()) if len(iou_arr) else None,
        "target_iou_95": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))],
        "target_miss": float((iou_arr < 0.5).mean()) if len(iou_arr) else None,
        "ms_per_view": 1000.0 * seconds / n_views,
        "torch_threads": torch.get_num_threads(),
        "git_commit": provenance.git_commit(),
        **provenance.versions(),
    }
    if per_image:
        stack = np.stack(per_image)
        total = stack.sum(axis=0)
        result.update(
            metrics=segmentation_metrics(total),
            intervals_95=bootstrap_intervals(stack, seed=seed),
            class_iu=[float(x) for x in class_ious(total)],
            confusion=total.astype(np.int64).tolist(),
        )
        if instances_out is not None:
            instances_out.extend(zip(truths, found, strict=True))
        if any(truths):
            from redsim.detection.instance import coco_instance_metrics

            result.update(coco_instance_metrics(truths, found, classes - 1))
            result["instance_source"] = (
                "instances"
                if analyse is not None
                else "class regions"
                if regions is not None
                else "class regions, score 1"
            )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(out / "metrics.json", result)
    return result
