"""Generate a RED-format dataset from sampled MuJoCo scenes (resumable, parallel).

Scene ``i`` of a dataset with seed ``S`` is sampled from the seed
``SeedSequence([S, i])``, so every file depends only on ``(S, i)`` and the
generator config: the same seed gives byte-identical files whatever the number of
workers, and an interrupted run (even ``kill -9``) resumes where it stopped. Each
file is written through a temp file and a rename; a view counts as done once its
record ``NNN.json`` exists (written after its images).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from redsim import geometry as geo
from redsim import io, provenance
from redsim.assets import catalog
from redsim.dataset import format as fmt
from redsim.errors import InvalidValueError, RedsimError
from redsim.randomization import OFF, Randomization, scene_rng, view_rng
from redsim.scene import turntable_top_pose

SPLIT_NAMES = ("train", "val", "test")


@dataclasses.dataclass(frozen=True)
class GenerateConfig:
    """What defines a generated dataset (stored in dataset.json)."""

    scenes: int = 173
    """Number of scenes (RED: 173)."""
    seed: int = 0
    """Master seed: scene i is sampled from SeedSequence([seed, i]); the split too."""
    height: int = 480
    """Image rows [px]."""
    width: int = 640
    """Image columns [px]."""
    jpeg_quality: int = fmt.JPEG_QUALITY
    """RGB JPEG quality."""
    split: tuple[float, float, float] = (0.70, 0.15, 0.15)
    """Train / validation / test fractions, by scene."""
    randomization: Randomization = OFF
    """Domain randomisation of RGB and depth (:mod:`redsim.randomization`); off by default."""

    def __post_init__(self) -> None:
        if not isinstance(self.randomization, Randomization):
            object.__setattr__(self, "randomization", Randomization.from_value(self.randomization))
        if not (isinstance(self.scenes, int) and self.scenes >= 1):
            raise InvalidValueError(f"scenes must be a positive integer, got {self.scenes!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InvalidValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        geo.parse_resolution(f"{self.height}x{self.width}")
        if not 1 <= self.jpeg_quality <= 100:
            raise InvalidValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        if len(self.split) != 3 or min(self.split) < 0 or abs(sum(self.split) - 1.0) > 1e-9:
            raise InvalidValueError(
                f"split must be three non-negative fractions summing to 1, got {self.split}"
            )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["split"] = list(self.split)
        # a plain dataset's config reads as it did before randomisation existed
        if self.randomization.enabled:
            d["randomization"] = self.randomization.to_dict()
        else:
            del d["randomization"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GenerateConfig:
        d = dict(d)
        d["split"] = tuple(d["split"])
        if "randomization" in d:
            d["randomization"] = Randomization.from_value(d["randomization"])
        return cls(**d)


def scene_seed(seed: int, index: int) -> int:
    """The sampling seed of scene ``index`` (independent streams per scene)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def make_splits(
    scene_ids: list[str], seed: int, fractions: tuple[float, float, float]
) -> dict[str, list[str]]:
    """A seeded shuffle cut 70/15/15 (at least one validation and test scene from 3 scenes on)."""
    order = np.random.default_rng(np.random.SeedSequence([seed, 0x5917])).permutation(
        len(scene_ids)
    )
    n = len(scene_ids)
    n_val = round(fractions[1] * n)
    n_test = round(fractions[2] * n)
    if n >= 3:
        n_val, n_test = (
            max(n_val, 1 if fractions[1] > 0 else 0),
            max(n_test, 1 if fractions[2] > 0 else 0),
        )
    n_train = n - n_val - n_test
    shuffled = [scene_ids[i] for i in order]
    return {
        "train": sorted(shuffled[:n_train]),
        "val": sorted(shuffled[n_train : n_train + n_val]),
        "test": sorted(shuffled[n_train + n_val :]),
    }


def manifest(config: GenerateConfig) -> dict[str, Any]:
    """The dataset.json content for a config."""
    ids = [fmt.scene_id(i) for i in range(config.scenes)]
    entries = catalog.load_catalog()
    k = geo.D435.scaled(config.height, config.width)
    return {
        "format": fmt.FORMAT_NAME,
        "format_version": fmt.FORMAT_VERSION,
        "generator": {
            "config": config.to_dict(),
            "commit": provenance.git_commit(),
            **provenance.versions(),
        },
        "resolution": [config.height, config.width],
        "intrinsics": k.to_dict(),
        "depth_scale": geo.DEPTH_SCALE,
        "randomization": config.randomization.to_dict(),
        "encodings": fmt.ENCODINGS,
        "viewpoint_grid": {
            "world_T_center": [[float(x) for x in row] for row in turntable_top_pose()],
            "elevations_deg": list(geo.ELEVATIONS_DEG),
            "azimuths_deg": list(geo.AZIMUTHS_DEG),
            "radius_m": geo.VIEW_RADIUS_M,
            "index": "elevation_index * 36 + azimuth_index",
            "azimuth": "counter-clockwise about +z from the turntable's +x axis",
            "up": "image up is world +z projected (no roll)",
            "camera_frame": "world_T_cam is the optical frame: x right, y down, z forward",
        },
        "objects": {
            name: {
                "class_id": e.class_id,
                "dimensions_m": list(e.dimensions_m),
                "mass_kg": e.mass_kg,
            }
            for name, e in entries.items()
        },
        "scenes": ids,
        "splits": make_splits(ids, config.seed, config.split),
    }


# --------------------------------------------------------------------------- one view


def view_record(
    view: Any, index: int, instance_ids: tuple[int, ...], files: dict[str, bytes]
) -> dict[str, Any]:
    """The NNN.json record of a rendered view."""
    vp = geo.viewpoint_from_index(index)
    psi = view.visibility
    return {
        "index": index,
        "elevation_deg": vp.elevation_deg,
        "azimuth_deg": vp.azimuth_deg,
        "world_T_cam": [[float(x) for x in row] for row in view.world_T_cam],
        "instance_ids": list(instance_ids),
        "visibility": [float(x) for x in psi],
        "modal_pixels": [int(x) for x in view.modal_counts],
        "amodal_pixels": [int(x) for x in view.amodal.reshape(len(instance_ids), -1).sum(axis=1)],
        "occlusion": view.occlusion.to_dict(),
        "amodal_fixup_pixels": int(view.amodal_fixup_pixels),
        "files": {
            kind: {"name": fmt.view_filename(index, kind), "bytes": len(b), "sha256": io.sha256(b)}
            for kind, b in files.items()
        },
    }


def view_done(root: Path, sid: str, index: int, *, checksums: bool = False) -> bool:
    """Whether a view's record exists and names files of the recorded sizes (and, with
    ``checksums``, of the recorded sha256)."""
    record = read_view_record(root, sid, index)
    if record is None:
        return False
    folder = fmt.scene_dir(root, sid) / "views"
    try:
        for kind, meta in record["files"].items():
            path = folder / fmt.view_filename(index, kind)
            if not path.is_file() or path.stat().st_size != meta["bytes"]:
                return False
            if checksums and io.sha256_file(path) != meta["sha256"]:
                return False
    except (KeyError, TypeError, AttributeError):
        return False
    return True


def _mark_broken_views(root: Path, scenes: int) -> list[int]:
    """Drop the record (and the scene's complete.json) of every view whose files do not
    match their checksums, so that generation redoes them; the affected scene indices."""
    broken = []
    for i in range(scenes):
        sid = fmt.scene_id(i)
        done = fmt.scene_dir(root, sid) / "complete.json"
        if not done.is_file():
            continue
        bad = [v for v in range(geo.NUM_VIEWPOINTS) if not view_done(root, sid, v, checksums=True)]
        for v in bad:
            fmt.view_file(root, sid, v, "json").unlink(missing_ok=True)
        if bad:
            done.unlink()
            broken.append(i)
    return broken


def read_view_record(root: Path, sid: str, index: int) -> dict[str, Any] | None:
    import json

    path = fmt.view_file(root, sid, index, "json")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


# --------------------------------------------------------------------------- one scene


def _generate_scene(task: tuple[str, int, dict[str, Any]]) -> tuple[str, int, float]:
    """Worker: sample (or reload) one scene and write its missing views."""
    root_s, index, cfg_dict = task
    root = Path(root_s)
    cfg = GenerateConfig.from_dict(cfg_dict)
    t0 = time.perf_counter()
    from redsim import render, scene

    sid = fmt.scene_id(index)
    folder = fmt.scene_dir(root, sid)
    if folder.exists():
        io.remove_stale_temps(folder)
    scene_path = folder / "scene.json"
    if scene_path.is_file():
        sc = scene.Scene.load(scene_path)
    else:
        sc = scene.sample_scene_with_retries(scene_seed(cfg.seed, index))
        sc.save(scene_path)
    missing = [v for v in range(geo.NUM_VIEWPOINTS) if not view_done(root, sid, v)]
    if missing:
        dr = cfg.randomization
        # the robot is hidden in dataset views
        sm = scene.build_model(sc, with_robot=False, textured=dr.enabled)
        data = sm.make_data()
        with render.SceneRenderer(sm, cfg.height, cfg.width, randomization=dr) as renderer:
            if dr.enabled:
                renderer.randomize_scene(scene_rng(cfg.seed, index))
            for v in missing:
                view = renderer.render_viewpoint(
                    data,
                    geo.viewpoint_from_index(v),
                    occlusion=True,
                    rng=view_rng(cfg.seed, index, v) if dr.enabled else None,
                )
                assert view.rgb is not None and view.depth_m is not None
                assert view.modal is not None and view.amodal is not None
                files = {
                    "rgb": fmt.encode_rgb(view.rgb, cfg.jpeg_quality),
                    "depth": fmt.encode_depth(view.depth_m),
                    "modal": fmt.encode_modal(view.modal),
                    "amodal": fmt.encode_amodal(view.amodal),
                }
                for kind, payload in files.items():
                    io.atomic_write_bytes(fmt.view_file(root, sid, v, kind), payload)
                record = view_record(view, v, renderer.instance_ids, files)
                io.atomic_write_json(fmt.view_file(root, sid, v, "json"), record)
    _write_complete(root, sid)
    return sid, len(missing), time.perf_counter() - t0


def _write_complete(root: Path, sid: str) -> None:
    records = [read_view_record(root, sid, v) for v in range(geo.NUM_VIEWPOINTS)]
    if any(r is None for r in records):
        raise RedsimError(f"{sid}: views missing after generation")
    table = [r["visibility"] for r in records if r is not None]
    shas = [io.sha256_file(fmt.view_file(root, sid, v, "json")) for v in range(geo.NUM_VIEWPOINTS)]
    io.atomic_write_json(
        fmt.scene_dir(root, sid) / "complete.json",
        {"views": geo.NUM_VIEWPOINTS, "visibility": table, "view_record_sha256": shas},
    )


# --------------------------------------------------------------------------- the dataset


@dataclasses.dataclass
class GenerateReport:
    root: Path
    scenes_total: int
    scenes_written: int
    views_written: int
    seconds: float


def _check_or_write_manifest(root: Path, config: GenerateConfig) -> None:
    import json

    path = root / "dataset.json"
    wanted = manifest(config)
    if path.exists():
        try:
            existing = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise RedsimError(
                f"{path} exists but is not valid JSON ({exc}); remove it or use another --out"
            ) from exc
        if existing.get("format") != fmt.FORMAT_NAME:
            raise RedsimError(f"{path} is not a redsim dataset manifest; use an empty --out folder")
        old_cfg = existing.get("generator", {}).get("config")
        if old_cfg != wanted["generator"]["config"]:
            raise RedsimError(
                f"{root} was generated with config {old_cfg}; this run asks for {wanted['generator']['config']}. "
                "Resume with the same settings or use another --out"
            )
        return
    root.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(path, wanted)


def generate(
    root: str | os.PathLike[str],
    config: GenerateConfig,
    *,
    workers: int = 1,
    progress: bool = True,
    on_scene: Callable[[str, int, float], None] | None = None,
    repair: bool = False,
    backend: Any = None,
) -> GenerateReport:
    """Generate (or resume) a dataset in ``root``. With ``repair``, finished scenes are
    checked against their checksums first and the views that do not match are redone
    (a resume alone trusts finished scenes). ``backend``: a :class:`redsim.parallel.Backend`
    (e.g. Ray; its workers must see ``root``), default the local pool of ``workers``."""
    if workers < 1:
        raise InvalidValueError(f"workers must be >= 1, got {workers}")
    root = Path(root)
    _check_or_write_manifest(root, config)
    if repair:
        _mark_broken_views(root, config.scenes)
    t0 = time.perf_counter()
    pending = [
        i
        for i in range(config.scenes)
        if not (fmt.scene_dir(root, fmt.scene_id(i)) / "complete.json").is_file()
    ]
    tasks = [(str(root), i, config.to_dict()) for i in pending]
    written_views = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=config.scenes, initial=config.scenes - len(pending), unit="scene", desc="scenes"
        )
    for sid, n_views, seconds in _run(tasks, workers, backend):
        written_views += n_views
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{sid}: {n_views} views in {seconds:.1f} s")
        if on_scene is not None:
            on_scene(sid, n_views, seconds)
    if bar is not None:
        bar.close()
    return GenerateReport(
        root, config.scenes, len(pending), written_views, time.perf_counter() - t0
    )


def _run(
    tasks: list[tuple[str, int, dict[str, Any]]], workers: int, backend: Any = None
) -> Iterator[tuple[str, int, float]]:
    from redsim.parallel import LocalBackend

    yield from (backend or LocalBackend(workers)).map(_generate_scene, tasks)
