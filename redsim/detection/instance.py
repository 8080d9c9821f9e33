"""Instance segmentation: Panoptic-DeepLab's centre-and-offset grouping on the DeepLabV3+.

The instance model is the semantic network of :mod:`redsim.detection.segnet` with
``SegNetConfig(instance=True)``: beside the class logits it predicts, per pixel, a
centre heatmap (1 at each object's centre of mass, a Gaussian around it) and the
offset from the pixel to the centre of its object (Cheng et al., "Panoptic-DeepLab",
CVPR 2020). Grouping (:func:`group_instances`): the heatmap's local maxima above a
threshold are the instances' centres; every object pixel of the class map votes for
the centre nearest to where its offset points, among the centres on its own class (a
class without a centre is one instance); an instance's score is the mean probability
of its class over its pixels (``scoring="heat"`` multiplies it by its centre's heat,
closer to Panoptic-DeepLab). Panoptic-DeepLab's class-agnostic
rule (every pixel to the nearest centre, then the majority class) is
``grouping="agnostic"``.

Why not Mask R-CNN: torchvision's Mask R-CNN needs torchvision's compiled operators
(``nms``, ``roi_align``), and PyPI's torchvision wheels do not import beside the CPU
build ``torch==2.13.0`` that redsim pins. This model needs nothing beyond torch and
shares the semantic network's encoder, so it can start from the shipped semantic
weights.

Metrics (:func:`coco_instance_metrics`): COCO mask AP, AP50 and AP75 with
``pycocotools``, one image per view, the 17 object classes as categories.

RED holds each class at most once per scene, so there the class map already separates
the objects (read as instances by :func:`class_region_instances`); the instance model
separates two objects of one class, which a custom scene can hold.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import NDArray
from torch.nn import functional as F

from redsim.detection.base import DETECTORS, DetectionInput
from redsim.detection.learned import SegmentationDetector, _class_id
from redsim.detection.segnet import class_map
from redsim.errors import InvalidValueError

CENTRE_SIGMA_PX = 4.0
"""Standard deviation of the Gaussian around each centre in the heatmap target [pixels
at the network's resolution] (Panoptic-DeepLab: 8 at 1024 x 2048; RED's objects are
30-100 pixels across at 240 x 320)."""
CENTRE_THRESHOLD = 0.3
"""A heatmap maximum below this is no centre (Panoptic-DeepLab: 0.1). This value,
:data:`NMS_KERNEL` and :data:`SCORING` were chosen together for the shipped weights on
validation views only, RED's and fresh two-of-a-kind scenes' (``benchmarks/
instance_table.py``: mean AP 69.5, against 65.6 for the best setting with ``heat``
scoring and 58.2 with Panoptic-DeepLab's 0.1 and 7)."""
NMS_KERNEL = 35
"""Side of the window in which a centre must be the maximum [pixels at the network's
resolution] (Panoptic-DeepLab: 7): two centres of one class lie at least 18 pixels
apart, about the width of RED's smallest objects at 240 x 320."""
TOP_K = 32
"""Centres kept at most per view, highest first."""
MIN_PIXELS = 10
"""Instances with fewer pixels are dropped."""
CENTRE_LOSS_WEIGHT = 200.0
"""Weight of the heatmap's mean squared error in the training loss (Panoptic-DeepLab)."""
OFFSET_LOSS_WEIGHT = 0.01
"""Weight of the offsets' L1 error [pixels] over object pixels (Panoptic-DeepLab)."""


@dataclasses.dataclass
class Instance:
    """One detected object."""

    mask: NDArray[np.bool_]
    """(H, W) its pixels."""
    class_id: int
    """Its class (1..17, the catalog's ids)."""
    score: float
    """Confidence in [0, 1] (see :data:`SCORINGS`)."""


def object_centres(instance: NDArray[np.integer]) -> dict[int, tuple[float, float]]:
    """Centre of mass (row, column) of each instance id (> 0) of an (H, W) id image."""
    inst = np.asarray(instance)
    out = {}
    for iid in np.unique(inst):
        if iid > 0:
            r, c = np.nonzero(inst == iid)
            out[int(iid)] = (float(r.mean()), float(c.mean()))
    return out


def instance_targets(
    instance: NDArray[np.integer],
    centres: list[dict[int, tuple[float, float]]] | None = None,
    sigma: float = CENTRE_SIGMA_PX,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]:
    """Training targets of (B, H, W) instance ids (0: none): the (B, 1, H, W) centre
    heatmap, the (B, 2, H, W) offsets (rows, columns) from each pixel to its instance's
    centre, and the (B, 1, H, W) pixels that belong to an instance.

    ``centres[k]``: the centre of each instance of image k in its coordinates, e.g. the
    centre of the whole object in the view a training crop was cut from (it may lie
    outside the crop); by default the centre of mass of its pixels in the image."""
    inst = np.asarray(instance)
    b, h, w = inst.shape
    heat = np.zeros((b, 1, h, w), np.float32)
    offset = np.zeros((b, 2, h, w), np.float32)
    rows = np.arange(h, dtype=np.float32)[:, None]
    cols = np.arange(w, dtype=np.float32)[None, :]
    for k in range(b):
        given = centres[k] if centres is not None else {}
        for iid in np.unique(inst[k]):
            if iid == 0:
                continue
            r, c = np.nonzero(inst[k] == iid)
            cr, cc = given.get(int(iid), (float(r.mean()), float(c.mean())))
            g = np.exp(-((rows - cr) ** 2 + (cols - cc) ** 2) / (2.0 * sigma**2))
            np.maximum(heat[k, 0], g, out=heat[k, 0])
            offset[k, 0, r, c] = cr - r
            offset[k, 1, r, c] = cc - c
    return heat, offset, (inst > 0)[:, None]


def instance_loss(
    centre: torch.Tensor,
    offset: torch.Tensor,
    heat_t: torch.Tensor,
    offset_t: torch.Tensor,
    thing: torch.Tensor,
) -> torch.Tensor:
    """The instance branch's loss: weighted heatmap MSE plus weighted offset L1 over
    object pixels."""
    loss = CENTRE_LOSS_WEIGHT * F.mse_loss(centre, heat_t)
    weight = thing.to(offset.dtype)
    n = weight.sum()
    if float(n) > 0:
        loss = loss + OFFSET_LOSS_WEIGHT * ((offset - offset_t).abs() * weight).sum() / (2 * n)
    return loss


SCORINGS = ("heat", "class")
"""How an instance is scored (:func:`group_instances`): ``heat``, its centre's heat times
the mean probability of its class over its pixels (Panoptic-DeepLab's way, roughly), or
``class``, that probability alone."""
SCORING = "class"
"""The default scoring, chosen for the shipped weights on validation views with the
threshold and window (``benchmarks/instance_table.py``): the heat of a centre says how
sure the network is that an object is centred there, which ranks detections worse than
how sure it is of their class."""
GROUPINGS = ("class", "agnostic")
"""How pixels join centres: ``class`` (the default here), within each class of the class
map, among the centres that lie on that class, and a class with no centre is one
instance; ``agnostic`` (Panoptic-DeepLab's), every object pixel to the nearest centre,
and the instance takes its pixels' majority class."""


def group_instances(
    logits: torch.Tensor,
    centre: torch.Tensor,
    offset: torch.Tensor,
    *,
    threshold: float = CENTRE_THRESHOLD,
    nms_kernel: int = NMS_KERNEL,
    top_k: int = TOP_K,
    min_pixels: int = MIN_PIXELS,
    grouping: str = "class",
    classes: NDArray[np.uint8] | None = None,
    scoring: str = SCORING,
    split_ratio: float = 0.0,
) -> list[Instance]:
    """Instances of one view from its (C, H, W) logits, (1, H, W) heatmap and (2, H, W)
    offsets (see the module doc and :data:`GROUPINGS`), highest score first.
    ``classes``: the logits' class map, if already computed. ``scoring`` (:data:`SCORINGS`):
    an instance's score is its centre's heat times the mean probability of its class over
    its pixels (``heat``), or that probability alone (``class``). ``split_ratio``
    (class-aware grouping): a class's centres other than its strongest are used only if
    their heat is at least this fraction of the strongest's (0: all of them)."""
    if grouping not in GROUPINGS:
        raise InvalidValueError(f"grouping {grouping!r}: allowed {', '.join(GROUPINGS)}")
    if scoring not in SCORINGS:
        raise InvalidValueError(f"scoring {scoring!r}: allowed {', '.join(SCORINGS)}")
    if not 0.0 <= split_ratio <= 1.0:
        raise InvalidValueError(f"split_ratio must be in [0, 1], got {split_ratio}")
    if classes is None:
        classes = class_map(logits).numpy()
    heat = centre[0]
    pooled = _max_filter(heat, nms_kernel)
    peaks = torch.nonzero((heat == pooled) & (heat > threshold))
    heat_at = heat[peaks[:, 0], peaks[:, 1]]
    order = torch.argsort(heat_at, descending=True, stable=True)[:top_k]
    centres = peaks[order].numpy()
    values = heat_at[order].numpy()
    off = offset.numpy()
    heat_np = heat.numpy()
    # class probabilities at the object pixels only (the instance scores read no others)
    thing_r, thing_c = np.nonzero(classes > 0)
    rows_t, cols_t = torch.from_numpy(thing_r), torch.from_numpy(thing_c)
    thing_prob = torch.softmax(logits[:, rows_t, cols_t].float(), dim=0).numpy()
    slot = np.full(classes.shape, -1, dtype=np.intp)
    slot[thing_r, thing_c] = np.arange(len(thing_r))
    h, w = classes.shape

    def split(r: NDArray[np.intp], c: NDArray[np.intp], k: NDArray[np.intp]) -> NDArray[np.intp]:
        """Index into ``k`` of the centre each pixel (r, c) votes for."""
        target = np.stack([r + off[0, r, c], c + off[1, r, c]], axis=1)
        d2 = ((target[:, None, :] - centres[k][None, :, :].astype(np.float32)) ** 2).sum(axis=2)
        return np.argmin(d2, axis=1)  # type: ignore[no-any-return]

    def make(rk: NDArray[np.intp], ck: NDArray[np.intp], cls: int, heat_value: float) -> None:
        if len(rk) < min_pixels:
            return
        mask = np.zeros((h, w), dtype=bool)
        mask[rk, ck] = True
        score = float(thing_prob[cls, slot[rk, ck]].mean())
        if scoring == "heat":
            score *= heat_value
        out.append(Instance(mask, cls, min(max(score, 0.0), 1.0)))

    out: list[Instance] = []
    if grouping == "agnostic":
        r, c = np.nonzero(classes > 0)
        if len(r) and len(centres):
            owner = split(r, c, np.arange(len(centres)))
            for k in range(len(centres)):
                mine = owner == k
                rk, ck = r[mine], c[mine]
                votes = np.bincount(classes[rk, ck], minlength=logits.shape[0])
                make(rk, ck, int(np.argmax(votes)), float(values[k]))
    else:
        on_class = classes[centres[:, 0], centres[:, 1]] if len(centres) else np.zeros(0)
        for cls in np.unique(classes):
            if cls == 0:
                continue
            r, c = np.nonzero(classes == cls)
            mine_k = np.flatnonzero(on_class == cls)
            if len(mine_k) > 1 and split_ratio > 0:  # centres are in falling heat order
                mine_k = mine_k[values[mine_k] >= split_ratio * values[mine_k[0]]]
            if len(mine_k) == 0:  # no centre found on it: the class's pixels are one object
                make(r, c, int(cls), float(heat_np[r, c].max()))
                continue
            owner = split(r, c, mine_k)
            for j, kc in enumerate(mine_k.tolist()):
                sel = owner == j
                make(r[sel], c[sel], int(cls), float(values[kc]))
    out.sort(key=lambda i: -i.score)
    return out


def _max_filter(image: torch.Tensor, kernel: int) -> torch.Tensor:
    """The maximum over the ``kernel`` x ``kernel`` window around each pixel of (H, W)
    ``image`` (``max_pool2d`` with stride 1), as a row pass then a column pass: the same
    values, in time linear in the window's side instead of quadratic."""
    half = kernel // 2
    x = F.max_pool2d(image[None, None], (1, kernel), 1, (0, half))
    return F.max_pool2d(x, (kernel, 1), 1, (half, 0))[0, 0]


def class_region_instances(
    classes: NDArray[np.integer], logits: torch.Tensor | None = None
) -> list[Instance]:
    """A semantic class map read as instances: each class's pixels are one object.

    Its score is the mean softmax probability of its class over its pixels, from the
    (C, H, W) ``logits`` that made the map (the segmenter's own confidence, which ranks
    its detections for COCO AP); without ``logits`` every score is 1, so AP then depends
    on the order of ties. Highest score first."""
    classes = np.asarray(classes)
    ids = [int(c) for c in np.unique(classes) if c > 0]
    if logits is None:
        return [Instance(classes == c, c, 1.0) for c in ids]
    if tuple(logits.shape[-2:]) != classes.shape:
        raise InvalidValueError(
            f"class map {classes.shape} and logits {tuple(logits.shape)} differ in size"
        )
    flat = torch.from_numpy(classes.astype(np.int64).reshape(-1))
    logits = logits.float().reshape(logits.shape[0], -1)
    # log-softmax of each pixel's own class only: logit minus the log-sum-exp over classes
    own = logits.gather(0, flat[None])[0] - torch.logsumexp(logits, dim=0)
    prob = torch.exp(own).double()
    total = torch.zeros(logits.shape[0], dtype=torch.float64).index_add_(0, flat, prob)
    count = torch.bincount(flat, minlength=logits.shape[0]).double()
    out = [Instance(classes == c, c, float(total[c] / count[c])) for c in ids]
    out.sort(key=lambda i: -i.score)
    return out


def coco_instance_metrics(
    truths: list[list[tuple[NDArray[np.bool_], int]]],
    predictions: list[list[Instance]],
    num_classes: int = 17,
) -> dict[str, float]:
    """COCO mask AP (IoU 0.50:0.95), AP50 and AP75 over views (``pycocotools``).

    ``truths[i]``: view i's visible objects as (mask, class id); ``predictions[i]``: its
    detected instances."""
    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    if len(truths) != len(predictions):
        raise InvalidValueError(
            f"{len(truths)} views of ground truth but {len(predictions)} of predictions"
        )

    def rle(m: NDArray[np.bool_]) -> dict[str, Any]:
        return mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))  # type: ignore[no-any-return]

    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    results: list[dict[str, Any]] = []
    for i, (gt, pred) in enumerate(zip(truths, predictions, strict=True)):
        shape = gt[0][0].shape if gt else (pred[0].mask.shape if pred else (1, 1))
        images.append({"id": i, "height": int(shape[0]), "width": int(shape[1])})
        for m, cls in gt:
            enc = rle(m)
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": i,
                    "category_id": int(cls),
                    "segmentation": enc,
                    "area": float(mask_utils.area(enc)),
                    "bbox": [float(v) for v in mask_utils.toBbox(enc)],
                    "iscrowd": 0,
                }
            )
        for p in pred:
            results.append(
                {
                    "image_id": i,
                    "category_id": int(p.class_id),
                    "segmentation": rle(p.mask),
                    "score": float(p.score),
                }
            )
    if not annotations:
        raise InvalidValueError("no ground-truth object in the views: AP is undefined")
    if not results:
        return {"ap": 0.0, "ap50": 0.0, "ap75": 0.0}
    gt_api = COCO()
    gt_api.dataset = {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": c} for c in range(1, num_classes + 1)],
    }
    with contextlib.redirect_stdout(io.StringIO()):
        gt_api.createIndex()
        dt_api = gt_api.loadRes(results)
        ev = COCOeval(gt_api, dt_api, "segm")
        # only what AP, AP50 and AP75 read (all areas, 100 detections per image): the
        # same numbers as COCO's summary, about four times faster
        ev.params.areaRng, ev.params.areaRngLbl, ev.params.maxDets = [[0, 1e10]], ["all"], [100]
        ev.evaluate()
        ev.accumulate()
    precision = ev.eval["precision"][:, :, :, 0, 0]  # (IoU thresholds, recalls, classes)

    def mean(p: NDArray[np.float64]) -> float:
        valid = p[p > -1]
        return float(valid.mean()) if valid.size else 0.0

    iou = ev.params.iouThrs
    return {
        "ap": mean(precision),
        "ap50": mean(precision[np.isclose(iou, 0.5)]),
        "ap75": mean(precision[np.isclose(iou, 0.75)]),
    }


@DETECTORS.register
class PanopticDetector(SegmentationDetector):
    """Panoptic-DeepLab instances on the feature-fusion DeepLabV3+ (RGB and depth).

    ``detect`` returns the best-scoring instance of the target's class; where the
    grouping finds none of that class (no centre above the threshold), the class map's
    pixels of the class, as the semantic detectors do."""

    name = "panoptic-deeplab"
    fusion: ClassVar[str] = "feature"
    weights_name: ClassVar[str] = "panoptic-deeplab"

    def __init__(
        self,
        weights: str | os.PathLike[str] | None = None,
        threads: int = 0,
        grouping: str = "class",
        threshold: float = CENTRE_THRESHOLD,
        nms_kernel: int = NMS_KERNEL,
        scoring: str = SCORING,
    ) -> None:
        super().__init__(weights, threads)
        if grouping not in GROUPINGS:
            raise InvalidValueError(f"grouping {grouping!r}: allowed {', '.join(GROUPINGS)}")
        if scoring not in SCORINGS:
            raise InvalidValueError(f"scoring {scoring!r}: allowed {', '.join(SCORINGS)}")
        self.scoring = scoring
        if not 0.0 <= threshold < 1.0 or nms_kernel < 1 or nms_kernel % 2 == 0:
            raise InvalidValueError(
                f"threshold {threshold} must be in [0, 1) and nms_kernel {nms_kernel} odd and >= 1"
            )
        self.grouping, self.threshold, self.nms_kernel = grouping, threshold, nms_kernel
        if not self.net.config.instance:
            raise InvalidValueError(
                f"detector {self.name!r} needs an instance network (redsim train detector "
                "--model panoptic); these weights are a semantic segmenter"
            )

    def analyse(
        self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating] | None
    ) -> tuple[NDArray[np.uint8], list[Instance]]:
        """One forward pass: the class map and the instances (highest score first), both
        at the image's own size."""
        import cv2

        logits, centre, offset = self._outputs(rgb, depth_m)
        assert centre is not None and offset is not None
        classes = class_map(logits[0]).numpy()
        found = group_instances(
            logits[0],
            centre[0],
            offset[0],
            grouping=self.grouping,
            threshold=self.threshold,
            nms_kernel=self.nms_kernel,
            classes=classes,
            scoring=self.scoring,
        )
        h, w = rgb.shape[:2]
        if (h, w) != tuple(self.resolution):
            classes = cv2.resize(classes, (w, h), interpolation=cv2.INTER_NEAREST)
            for inst in found:
                small = inst.mask.astype(np.uint8)
                inst.mask = cv2.resize(small, (w, h), interpolation=cv2.INTER_NEAREST) > 0
        return classes, found

    def instances(
        self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating] | None
    ) -> list[Instance]:
        """The view's instances, masks at the image's own size, highest score first."""
        return self.analyse(rgb, depth_m)[1]

    def detect(self, view: DetectionInput) -> NDArray[np.bool_]:
        class_id = _class_id(view.target_class, self.net.config.classes, self.name)
        if view.rgb is None:
            raise InvalidValueError(f"detector {self.name!r} needs the RGB image")
        return target_mask(*self.analyse(view.rgb, view.depth_m), class_id)


def target_mask(
    classes: NDArray[np.uint8], found: list[Instance], class_id: int
) -> NDArray[np.bool_]:
    """The best-scoring instance of ``class_id`` (``found`` is sorted), else the class
    map's pixels of it."""
    for inst in found:
        if inst.class_id == class_id:
            return inst.mask
    return np.asarray(classes) == class_id
