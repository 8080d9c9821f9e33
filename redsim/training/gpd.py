"""Training data, training and evaluation of the GPD LeNet (``redsim train gpd``).

Data: single objects and small clutters (2-4 objects) are sampled and settled
(:func:`redsim.scene.sample_scene`), rendered at 480 x 640 from random hemisphere
viewpoints (elevation 30-70 deg, any azimuth, 0.5 m) with the project renderer,
unprojected, and every object seen by at least ``min_target_pixels`` pixels
becomes the ROI of one *target view*. GPD candidates are generated on it exactly
as the planner does, a seeded subset is labelled by the frictionless antipodal
test on the full meshes (:mod:`~redsim.grasping.labels`) and described
(:mod:`~redsim.grasping.descriptors`).

Splits: ``test_objects`` never appear in training. The training scenes hold only
the other objects; the test scenes are new seeds (new layouts, new viewpoints):
``held-out views`` of the training objects, and ``held-out objects`` (scenes
with the test objects as targets, the clutter around them drawn from all objects).

Metrics on each test split: accuracy, precision and recall of the classifier at
0.5 on a uniform subset of the candidates, and precision of the top-1 and top-5
candidates of every target view ranked over *all* its candidates (what the
planner returns), for the LeNet and for the geometric baseline planner.

Everything is a function of ``TrainConfig.seed``: jobs carry their own seeds, so
the result does not depend on the number of worker processes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from redsim import provenance
from redsim.errors import InvalidValueError, SceneError
from redsim.grasping.baseline import BaselineConfig, top_down_grasps
from redsim.grasping.candidates import CandidateConfig
from redsim.grasping.classifier import GraspClassifier, LeNet, load_classifier
from redsim.grasping.cloud import CloudConfig
from redsim.grasping.descriptors import DescriptorConfig, grasp_images, turn_hand_images
from redsim.grasping.hand import hand_model
from redsim.grasping.labels import LabelConfig, SceneSurface, antipodal_labels

DEFAULT_TEST_OBJECTS = ("cola", "juice", "knife", "cup")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (stored in the checkpoint)."""

    seed: int = 0
    """The one source of randomness (scenes, viewpoints, samples, subsets, torch)."""
    test_objects: tuple[str, ...] = DEFAULT_TEST_OBJECTS
    """Objects held out of training (one per shape family; a relative stays in training)."""
    single_scenes: int = 6
    """Single-object training scenes per training object."""
    clutter_scenes: int = 144
    """Training clutters of 2-4 training objects. The shipped weights use these (6 and
    144: 2,484 target views); the first ones used 3 and 36 (716 views), and the fourfold
    data raised validation clutter from 43 to 45 of 60 and the single-object check from
    75 to 77 of 85 (docs/gpd.md)."""
    clutter_size: tuple[int, int] = (2, 4)
    """Objects per clutter, inclusive range."""
    views_per_scene: int = 5
    """Random viewpoints rendered per training scene."""
    test_views_per_scene: int = 3
    """Random viewpoints rendered per test scene."""
    elevation_deg: tuple[float, float] = (30.0, 70.0)
    """Viewpoint elevations are drawn uniformly in this range [deg] (RED's grid)."""
    resolution: tuple[int, int] = (480, 640)
    """Rendered rows x columns."""
    min_target_pixels: int = 800
    """An object is a target of a view when at least this many of its pixels are visible."""
    samples_per_target: int = 150
    """ROI samples per training target view (the planner uses 500)."""
    hands_per_target: int = 64
    """Candidates labelled per training target view (uniform subset)."""
    test_single_scenes: int = 2
    """Single-object test scenes per object (per split)."""
    test_clutter_scenes: int = 6
    """Test clutters per split."""
    test_hands_per_target: int = 96
    """Candidates labelled per test target view for accuracy, precision and recall."""
    test_samples_per_target: int = 500
    """ROI samples of a test target view (the planner's default) for top-k precision."""
    epochs: int = 12
    batch_size: int = 128
    learning_rate: float = 1e-3
    """Adam step size, decayed by cosine to 5 % over the epochs."""
    weight_decay: float = 1e-4
    augment_turn: bool = True
    """Show each hand also turned 180 deg about its approach (the same grasp for the
    symmetric gripper; :func:`~redsim.grasping.descriptors.turn_hand_images`)."""
    workers: int = 2
    """Processes generating data (results do not depend on it)."""
    threads: int = 1
    """torch threads for training (1: the other core makes data; deterministic)."""
    descriptor: DescriptorConfig = dataclasses.field(default_factory=DescriptorConfig)
    cloud: CloudConfig = dataclasses.field(default_factory=CloudConfig)
    candidates: CandidateConfig = dataclasses.field(default_factory=CandidateConfig)
    labels: LabelConfig = dataclasses.field(default_factory=LabelConfig)

    def __post_init__(self) -> None:
        from redsim.assets.catalog import OBJECT_NAMES

        unknown = [n for n in self.test_objects if n not in OBJECT_NAMES]
        if unknown:
            raise InvalidValueError(
                f"unknown test objects {unknown}; valid: {', '.join(OBJECT_NAMES)}"
            )
        if len(self.test_objects) >= len(OBJECT_NAMES) - 1:
            raise InvalidValueError("leave at least two objects for training")
        lo, hi = self.clutter_size
        if not 2 <= lo <= hi <= 8:
            raise InvalidValueError(
                f"clutter_size {self.clutter_size} must satisfy 2 <= lo <= hi <= 8"
            )
        if (
            min(
                self.views_per_scene,
                self.test_views_per_scene,
                self.hands_per_target,
                self.test_hands_per_target,
            )
            < 1
        ):
            raise InvalidValueError("views and hands per target must be >= 1")
        if min(self.epochs, self.batch_size, self.workers, self.threads) < 1:
            raise InvalidValueError("epochs, batch_size, workers and threads must be >= 1")
        if self.seed < 0:
            raise InvalidValueError(f"seed must be >= 0, got {self.seed}")
        if min(self.clutter_scenes, self.single_scenes) < 0 or (
            self.clutter_scenes + self.single_scenes == 0
        ):
            raise InvalidValueError(
                f"clutter_scenes ({self.clutter_scenes}) and single_scenes "
                f"({self.single_scenes}) must be >= 0, and not both 0"
            )

    @property
    def train_objects(self) -> tuple[str, ...]:
        from redsim.assets.catalog import OBJECT_NAMES

        return tuple(n for n in OBJECT_NAMES if n not in self.test_objects)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------- jobs


@dataclasses.dataclass(frozen=True)
class SceneJob:
    """One scene to render: its objects, which of them are targets, and seeds."""

    split: str
    """``train``, ``test_views`` or ``test_objects``."""
    index: int
    scene_seed: int
    rng_seed: int
    names: tuple[str, ...]
    targets: tuple[str, ...]


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


def scene_jobs(cfg: TrainConfig) -> list[SceneJob]:
    """Every scene of the run, each with its own seeds (a function of ``cfg.seed``)."""
    rng = np.random.default_rng(_seed(cfg.seed, 1))
    train, test = cfg.train_objects, cfg.test_objects
    everything = train + test
    jobs: list[SceneJob] = []

    def add(split: str, names: Sequence[str], targets: Sequence[str]) -> None:
        code = {"train": 0, "test_views": 1, "test_objects": 2}[split]
        i = len(jobs)
        jobs.append(
            SceneJob(
                split,
                i,
                _seed(cfg.seed, 2, code, i),
                _seed(cfg.seed, 3, code, i),
                tuple(names),
                tuple(targets),
            )
        )

    def clutter(pool: Sequence[str], must: str | None) -> tuple[str, ...]:
        lo, hi = cfg.clutter_size
        n = min(int(rng.integers(lo, hi + 1)), len(pool))
        rest = [o for o in pool if o != must]
        picked = [str(o) for o in rng.choice(rest, size=n - (must is not None), replace=False)]
        return tuple(sorted(([must] if must else []) + picked))

    for name in train:
        for _ in range(cfg.single_scenes):
            add("train", (name,), (name,))
    for _ in range(cfg.clutter_scenes):
        names = clutter(train, None)
        add("train", names, names)
    for name in train:
        for _ in range(max(1, cfg.test_single_scenes // 2)):
            add("test_views", (name,), (name,))
    for _ in range(cfg.test_clutter_scenes):
        names = clutter(train, None)
        add("test_views", names, names)
    for name in test:
        for _ in range(cfg.test_single_scenes):
            add("test_objects", (name,), (name,))
    for k in range(cfg.test_clutter_scenes):
        must = test[k % len(test)]
        names = clutter(everything, must)
        add("test_objects", names, tuple(n for n in names if n in test))
    return jobs


@dataclasses.dataclass
class TargetViewData:
    """Labelled candidates of one target view."""

    split: str
    job: int
    view: int
    target: str
    images: NDArray[np.float16]
    labels: NDArray[np.bool_]
    collides: int
    candidates: int
    # test views only: top-k labels of the classifier and the baseline (best first)
    gpd_topk: NDArray[np.bool_] | None = None
    baseline_topk: NDArray[np.bool_] | None = None
    scores: NDArray[np.float32] | None = None


def _job_scene(job: SceneJob) -> Any:
    """The job's settled scene: its seed, or (a layout that cannot be settled) the next seeds
    of the job; None after five failures."""
    from redsim import scene

    for attempt in range(5):
        try:
            seed = _seed(job.scene_seed, attempt) if attempt else job.scene_seed
            return scene.sample_scene(seed, names=list(job.names))
        except SceneError:
            continue
    return None


def _rank(
    record: TargetViewData,
    classifier: GraspClassifier,
    cloud: Any,
    cands: Any,
    sub: NDArray[np.intp],
    surface: SceneSurface,
    inst: int,
    cfg: TrainConfig,
    cand_cfg: CandidateConfig,
) -> None:
    """Score all candidates with ``classifier`` and label the top five of gpd and of the
    geometric baseline (what the planners would return) into ``record``."""
    from redsim.grasping.gpd import rank_candidates

    hand = hand_model()
    scores = classifier.score(grasp_images(cloud, cands.world_T_tcp, hand, classifier.descriptor))
    top = rank_candidates(cloud, cands, scores, hand, 5, cand_cfg.palm_depth_m).order
    record.gpd_topk = antipodal_labels(cands.world_T_tcp[top], surface, inst, hand, cfg.labels).good
    record.scores = scores[sub].astype(np.float32)
    poses, _, _ = top_down_grasps(cloud, hand, BaselineConfig(cloud=cfg.cloud))
    record.baseline_topk = antipodal_labels(poses[:5], surface, inst, hand, cfg.labels).good


def _run_job(args: tuple[SceneJob, TrainConfig, str | None]) -> list[TargetViewData]:
    """Render one scene's views and label candidates for each target (a worker process)."""
    job, cfg, weights = args
    torch.set_num_threads(1)
    from redsim import geometry as geo
    from redsim import render, scene
    from redsim.grasping.gpd import view_candidates

    hand = hand_model()
    rng = np.random.default_rng(job.rng_seed)
    sc = _job_scene(job)
    if sc is None:
        return []
    sm = scene.build_model(sc, with_robot=False)
    data = sm.make_data()
    surface = SceneSurface.from_poses(sc.names, sm.object_poses_world(data), cfg.labels)
    instance = {o.name: o.instance_id for o in sc.objects}
    classifier = load_classifier(weights) if weights else None
    testing = job.split != "train"
    cand_cfg = dataclasses.replace(
        cfg.candidates,
        num_samples=cfg.test_samples_per_target if testing else cfg.samples_per_target,
    )
    out: list[TargetViewData] = []
    height, width = cfg.resolution
    with render.SceneRenderer(sm, height, width) as renderer:
        for v in range(cfg.test_views_per_scene if testing else cfg.views_per_scene):
            vp = geo.Viewpoint(
                float(rng.uniform(*cfg.elevation_deg)), float(rng.uniform(0.0, 360.0))
            )
            view = renderer.render_viewpoint(data, vp, rgb=False, amodal=False)
            assert view.depth_m is not None and view.modal is not None
            pts, rc = geo.unproject_depth(view.depth_m, view.intrinsics)
            ids = view.modal[rc[:, 0], rc[:, 1]]
            for name in job.targets:
                inst = instance[name]
                roi = ids == inst
                if int(roi.sum()) < cfg.min_target_pixels:
                    continue
                cloud, cands = view_candidates(
                    pts, view.world_T_cam, roi, rng, cfg.cloud, cand_cfg, hand
                )
                if len(cands) == 0:
                    continue
                n_sub = cfg.test_hands_per_target if testing else cfg.hands_per_target
                sub = np.sort(rng.choice(len(cands), size=min(n_sub, len(cands)), replace=False))
                lab = antipodal_labels(cands.world_T_tcp[sub], surface, inst, hand, cfg.labels)
                record = TargetViewData(
                    job.split,
                    job.index,
                    v,
                    name,
                    grasp_images(cloud, cands.world_T_tcp[sub], hand, cfg.descriptor).astype(
                        np.float16
                    ),
                    lab.good,
                    int(lab.collides.sum()),
                    len(cands),
                )
                if classifier is not None:
                    _rank(record, classifier, cloud, cands, sub, surface, inst, cfg, cand_cfg)
                out.append(record)
    return out


def _map_jobs(
    jobs: Sequence[SceneJob],
    cfg: TrainConfig,
    weights: str | None,
    progress: Callable[[Iterable[Any], int, str], Iterable[Any]],
    desc: str,
) -> list[TargetViewData]:
    from redsim.parallel import LocalBackend

    args = [(j, cfg, weights) for j in jobs]
    per_job = [
        r for r in progress(LocalBackend(cfg.workers).map(_run_job, args), len(args), desc) if r
    ]
    order = {job.index: k for k, job in enumerate(jobs)}
    per_job.sort(key=lambda records: order[records[0].job])  # job order, whatever finished first
    return [r for records in per_job for r in records]


# --------------------------------------------------------------------------- training


def _stack(records: Sequence[TargetViewData]) -> tuple[NDArray[np.float16], NDArray[np.bool_]]:
    if not records:
        raise InvalidValueError("no labelled candidates were generated")
    return np.concatenate([r.images for r in records]), np.concatenate([r.labels for r in records])


def train_lenet(
    images: NDArray[np.float16],
    labels: NDArray[np.bool_],
    cfg: TrainConfig,
    progress: Callable[[Iterable[Any], int, str], Iterable[Any]],
) -> tuple[LeNet, list[dict[str, float]]]:
    """Adam on class-balanced cross-entropy, with the 180 deg turn augmentation; seeded."""
    torch.manual_seed(_seed(cfg.seed, 4))
    torch.set_num_threads(cfg.threads)
    d = cfg.descriptor
    net = LeNet(d.channels, d.image_size)
    x = torch.from_numpy(images)
    y = torch.from_numpy(labels.astype(np.int64))
    pos = float(labels.mean())
    weight = torch.tensor([0.5 / max(1.0 - pos, 1e-3), 0.5 / max(pos, 1e-3)], dtype=torch.float32)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    steps = cfg.epochs * ((len(x) + cfg.batch_size - 1) // cfg.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=0.05 * cfg.learning_rate)
    loss_fn = torch.nn.CrossEntropyLoss(weight=weight)
    gen = torch.Generator().manual_seed(_seed(cfg.seed, 5))
    history = []
    net.train()
    for epoch in progress(range(cfg.epochs), cfg.epochs, "train"):
        perm = torch.randperm(len(x), generator=gen)
        total, correct, seen = 0.0, 0, 0
        for i in range(0, len(x), cfg.batch_size):
            idx = perm[i : i + cfg.batch_size]
            xb, yb = x[idx].float(), y[idx]
            if cfg.augment_turn:  # half the batch as the same hand turned 180 deg
                turn = torch.rand(len(idx), generator=gen) < 0.5
                if bool(turn.any()):
                    turned = turn_hand_images(xb[turn].numpy(), d.occlusion)
                    xb[turn] = torch.from_numpy(turned)
            logits = net(xb)
            loss = loss_fn(logits, yb)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
            correct += int((logits.argmax(1) == yb).sum())
            seen += len(idx)
        history.append({"epoch": epoch + 1, "loss": total / seen, "train_accuracy": correct / seen})
    net.eval()
    return net, history


def classification_metrics(
    scores: NDArray[np.floating], labels: NDArray[np.bool_]
) -> dict[str, float]:
    """Accuracy, precision and recall at 0.5, with the counts behind them."""
    pred = np.asarray(scores) >= 0.5
    lab = np.asarray(labels, dtype=bool)
    tp = int((pred & lab).sum())
    fp = int((pred & ~lab).sum())
    fn = int((~pred & lab).sum())
    n = len(lab)
    return {
        "n": n,
        "positives": int(lab.sum()),
        "accuracy": float((pred == lab).mean()) if n else float("nan"),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "recall": tp / (tp + fn) if tp + fn else float("nan"),
    }


def topk_precision(topk: Sequence[NDArray[np.bool_] | None], k: int) -> float:
    """Mean over target views of the share of good grasps among the first ``k`` (none = 0)."""
    vals = []
    for t in topk:
        t = np.zeros(0, dtype=bool) if t is None else t
        vals.append(float(t[:k].sum()) / k)
    return float(np.mean(vals)) if vals else float("nan")


def _save_records(path: Path, records: Sequence[TargetViewData]) -> None:
    """Images, labels and per-candidate split/target/job of labelled records (npz)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    count = [len(r.labels) for r in records]
    np.savez(
        path,
        images=np.concatenate([r.images for r in records]),
        labels=np.concatenate([r.labels for r in records]),
        split=np.repeat([r.split for r in records], count),
        target=np.repeat([r.target for r in records], count),
        job=np.repeat([r.job for r in records], count),
    )


def _no_progress(it: Iterable[Any], total: int, desc: str) -> Iterable[Any]:
    return it


def tqdm_progress(it: Iterable[Any], total: int, desc: str) -> Iterable[Any]:
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, unit="scene" if desc != "train" else "epoch")


def evaluate_splits(test_data: Sequence[TargetViewData]) -> dict[str, Any]:
    """Classifier metrics and top-k precision of gpd and the baseline on each test split."""
    evaluation: dict[str, Any] = {}
    for split in ("test_views", "test_objects"):
        recs = [r for r in test_data if r.split == split]
        if not recs:
            continue
        lab = np.concatenate([r.labels for r in recs])
        sc = np.concatenate([r.scores for r in recs if r.scores is not None])
        evaluation[split] = {
            "scenes": len({r.job for r in recs}),
            "target_views": len(recs),
            **classification_metrics(sc, lab),
            "gpd_top1_precision": topk_precision([r.gpd_topk for r in recs], 1),
            "gpd_top5_precision": topk_precision([r.gpd_topk for r in recs], 5),
            "baseline_top1_precision": topk_precision([r.baseline_topk for r in recs], 1),
            "baseline_top5_precision": topk_precision([r.baseline_topk for r in recs], 5),
            "per_object": {
                name: {
                    "target_views": sum(r.target == name for r in recs),
                    "gpd_top1_precision": topk_precision(
                        [r.gpd_topk for r in recs if r.target == name], 1
                    ),
                    "baseline_top1_precision": topk_precision(
                        [r.baseline_topk for r in recs if r.target == name], 1
                    ),
                }
                for name in sorted({r.target for r in recs})
            },
        }
    return evaluation


def train_gpd(
    out: str | Path,
    config: TrainConfig | None = None,
    progress: Callable[[Iterable[Any], int, str], Iterable[Any]] | None = None,
    command: str = "",
    save_data: str | Path | None = None,
) -> dict[str, Any]:
    """Generate data, train the LeNet, evaluate it on the held-out splits, save ``out``.

    Returns the training record (also stored in the checkpoint's ``meta`` and, as
    JSON, next to it as ``<out>.json``). With ``save_data``, the labelled images of
    both splits are also written there (``train.npz``, ``test.npz``) for ablations.
    """
    cfg = config or TrainConfig()
    progress = progress or _no_progress
    out = Path(out)
    t_start = time.perf_counter()
    jobs = scene_jobs(cfg)
    train_jobs = [j for j in jobs if j.split == "train"]
    test_jobs = [j for j in jobs if j.split != "train"]

    t0 = time.perf_counter()
    train_data = _map_jobs(train_jobs, cfg, None, progress, "train data")
    t_data = time.perf_counter() - t0
    images, labels = _stack(train_data)
    if save_data is not None:
        _save_records(Path(save_data) / "train.npz", train_data)

    t0 = time.perf_counter()
    net, history = train_lenet(images, labels, cfg, progress)
    t_train = time.perf_counter() - t0
    del images

    meta: dict[str, Any] = {
        "config": cfg.to_dict(),
        "command": command,
        "git_commit": provenance.git_commit(),
        "torch": str(torch.__version__),
        "python": platform.python_version(),
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform()},
        "train_objects": list(cfg.train_objects),
        "test_objects": list(cfg.test_objects),
        "train": {
            "scenes": len(train_jobs),
            "target_views": len(train_data),
            "candidates": len(labels),
            "positive_rate": float(labels.mean()),
            "collision_rate": float(sum(r.collides for r in train_data) / len(labels)),
            "history": history,
        },
    }
    classifier = GraspClassifier(net, cfg.descriptor, meta)
    tmp = out.with_name(f".{out.name}.eval.pt")
    classifier.save(tmp)
    try:
        t0 = time.perf_counter()
        test_data = _map_jobs(test_jobs, cfg, str(tmp), progress, "test data")
        t_test = time.perf_counter() - t0
    finally:
        tmp.unlink(missing_ok=True)

    if save_data is not None:
        _save_records(Path(save_data) / "test.npz", test_data)
    evaluation = evaluate_splits(test_data)
    meta["evaluation"] = evaluation
    meta["seconds"] = {
        "train_data": round(t_data, 1),
        "training": round(t_train, 1),
        "test_data_and_eval": round(t_test, 1),
        "total": round(time.perf_counter() - t_start, 1),
    }
    classifier.meta = meta
    classifier.save(out)
    out.with_suffix(out.suffix + ".json").write_text(
        json.dumps(meta, indent=2, sort_keys=True) + "\n"
    )
    return meta
