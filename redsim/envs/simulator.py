"""The Real Embodied Simulator: a viewpoint's observation looked up from a dataset.

Given a scene and a viewpoint (a grid index, or any camera pose snapped to the
nearest grid viewpoint), it answers with that view's observation, as the released
code does (see :mod:`redsim.observation`): the depth image unprojected at a pixel stride
(every 3rd pixel), invalid depth dropped, ``N`` points sampled (1024 by default on
CPU, 3000 as in the paper), each with camera-frame xyz (optionally normalised) and
the target flag, +1 for the target and -1 for everything else.

Nothing is decoded per step. On first use the simulator builds a cache of
memory-mapped arrays for the whole dataset (decoding every view's depth and
mask once): the depth and instance images on the stride grid, and for every view
a seeded random permutation of its valid grid pixels, already unprojected (x, y,
z and instance id). With ``sampling="window"`` (the default) an observation is a
window of that permutation (any N consecutive entries are a uniform sample
without replacement) gathered with numpy, for one view or a batch of views at
once. With ``sampling="fresh"`` the N pixels are drawn anew on every step from
all of the view's valid grid pixels (uniformly, with replacement: about 1.5 % of
1,024 draws repeat a pixel of a 34,000-pixel view; by rejection: invalid draws are
drawn again), then unprojected; two derived files are built from the cache once,
on first use: each view's list of valid pixels and the depth and instance id
packed in one uint32 per pixel (one gather per point).

Optional seeded noise: depth noise growing with z^2 (stereo sensors), erosion or
dilation of the target mask, and jitter of the returned camera pose.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim import io
from redsim.dataset.readers import DatasetReader, open_dataset
from redsim.errors import DatasetError, InvalidValueError
from redsim.observation import ObservationConfig, focus_boxes, grid_shape, mask_boxes

CACHE_VERSION = 2
RGB_SUFFIXES = (".jpg", ".jpeg", ".png")
"""Suffixes of the files whose digest names the RGB grid file (the colour images; the
masks are PNGs too, so a changed mask also makes a new one, which is harmless)."""
TARGET_STATS_VERSION = 1
"""Version of the cached table of target statistics (bumped when their definition changes)."""


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """Seeded sensor noise (all off by default)."""

    depth_sigma_at_1m: float = 0.0
    """Gaussian depth noise std at 1 m [m]; it grows with z^2 (sigma = this * z^2)."""
    mask_morph_px: int = 0
    """Erode (> 0) or dilate (< 0) the target mask by this many grid pixels."""
    pose_jitter_m: float = 0.0
    """Std of the translation jitter of the returned world_T_cam [m]."""
    pose_jitter_deg: float = 0.0
    """Std of the rotation jitter of the returned world_T_cam [deg]."""

    @property
    def enabled(self) -> bool:
        return bool(
            self.depth_sigma_at_1m
            or self.mask_morph_px
            or self.pose_jitter_m
            or self.pose_jitter_deg
        )


@dataclasses.dataclass
class Observation:
    """One view's observation for one target."""

    points: NDArray[np.float32]
    """(N, 4): camera-frame x, y, z [m] (or normalised) and the target flag +1 / -1."""
    psi: float
    """The target's visibility at this view."""
    view: int
    """Grid index of the view."""
    world_T_cam: NDArray[np.float64]
    depth_m: NDArray[np.float32] | None = None
    """Depth on the stride grid (h, w) [m], when images were asked for."""
    target_mask: NDArray[np.bool_] | None = None
    """Target mask on the stride grid (h, w), noise applied, when images were asked for."""
    rgb: NDArray[np.uint8] | None = None
    """RGB on the stride grid (h, w, 3), when asked for."""


class EmbodiedSimulator:
    """Observations of a dataset's views, from a memory-mapped cache.

    Args:
      dataset: a dataset folder or an open :class:`DatasetReader` (either layout).
      observation: point-cloud settings.
      noise: sensor noise settings.
      cache_dir: where to keep the cache; default ``<dataset>/cache`` (or, if that is
        not writable, under ``redsim.paths.data_dir()``).
      progress: show a progress bar while the cache is built.
      detector: the detector whose target flags the observations carry (default
        ``oracle``: the ground-truth instance mask). A learned semantic segmenter
        (``deeplab-*``, ``learned``) runs once on every view's RGB and depth when the
        cache is built; each pixel it gives a class is flagged as that class's object of
        the scene. Visibility psi, and so rewards and success, stay the ground truth's.
      detector_weights: weights file of the detector (default: its shipped weights).
    """

    def __init__(
        self,
        dataset: str | os.PathLike[str] | DatasetReader,
        observation: ObservationConfig | None = None,
        noise: NoiseConfig | None = None,
        *,
        cache_dir: str | os.PathLike[str] | None = None,
        progress: bool = False,
        detector: str = "oracle",
        detector_weights: str | os.PathLike[str] | None = None,
    ) -> None:
        self.reader = dataset if isinstance(dataset, DatasetReader) else open_dataset(dataset)
        self.detector_name = detector
        self._detector_weights = None if detector_weights is None else Path(detector_weights)
        self._detector: Any = None
        if detector != "oracle":
            from redsim.detection import DETECTORS, make_detector

            if not hasattr(DETECTORS.factory(detector), "segment"):
                raise InvalidValueError(
                    f"detector {detector!r} gives one target's mask at a time; the simulator "
                    "caches a class map per view and needs a semantic segmenter "
                    "(deeplab-none, deeplab-pixel, deeplab-feature, learned) or oracle"
                )
            kwargs = {} if detector_weights is None else {"weights": detector_weights}
            self._detector = make_detector(detector, **kwargs)
        self.obs_config = observation or ObservationConfig()
        self.noise = noise or NoiseConfig()
        k = self.reader.intrinsics
        s = self.obs_config.stride
        self.grid_hw = grid_shape(k.height, k.width, s)
        rows = np.arange(0, k.height, s, dtype=np.float32)
        cols = np.arange(0, k.width, s, dtype=np.float32)
        vv, uu = np.meshgrid(rows, cols, indexing="ij")
        # (h*w, 2): (x / z, y / z) of each grid pixel's ray
        self._rays = (
            np.stack([(uu - k.cx) / k.fx, (vv - k.cy) / k.fy], -1).reshape(-1, 2).astype(np.float32)
        )
        self.scene_ids: tuple[str, ...] = tuple(self.reader.scene_ids)
        self._row_of_scene = {sid: i for i, sid in enumerate(self.scene_ids)}
        folder = self._cache_folder(cache_dir)
        if not (folder / "meta.json").is_file():
            self._build_cache(folder, progress)
        self._load_cache(folder)

    # ------------------------------------------------------------------ cache

    def _cache_key(self) -> str:
        r = self.reader
        ident = {
            "version": CACHE_VERSION,
            "layout": r.layout,
            "scenes": list(self.scene_ids),
            "stride": self.obs_config.stride,
            "cache_points": self.obs_config.cache_points,
            "resolution": [r.intrinsics.height, r.intrinsics.width],
        }
        manifest = r.root / "dataset.json"
        if manifest.is_file():
            ident["manifest_sha256"] = io.sha256(manifest.read_bytes())
        if self._detector is not None:  # the oracle's key is what it always was
            from redsim.detection.learned import weights_path

            ident["detector"] = self.detector_name
            ident["detector_weights_sha256"] = io.sha256_file(
                weights_path(self.detector_name, self._detector_weights)
            )
        ident["files"] = self._files_digest()
        return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]

    def _files_digest(self, suffixes: tuple[str, ...] = (".json", ".png", ".npy")) -> str:
        """Name, size and modification time of every file the cache is built from (those
        ending in ``suffixes``): a view repaired or replaced on disk makes a new cache (a
        stat per file, no reading)."""
        h = hashlib.sha256()
        for sid in self.scene_ids:
            for path in sorted(self.reader.scene_dir(sid).rglob("*")):
                if path.is_file() and path.suffix.lower() in suffixes:
                    st = path.stat()
                    h.update(
                        f"{path.relative_to(self.reader.root)}:{st.st_size}:{st.st_mtime_ns};".encode()
                    )
        return h.hexdigest()[:16]

    def _cache_folder(self, cache_dir: str | os.PathLike[str] | None) -> Path:
        name = (
            f"views_s{self.obs_config.stride}_k{self.obs_config.cache_points}_{self._cache_key()}"
        )
        if cache_dir is not None:
            return Path(cache_dir) / name
        default = self.reader.root / "cache"
        if os.access(self.reader.root, os.W_OK):
            return default / name
        from redsim import paths

        return (
            paths.data_dir()
            / "cache"
            / hashlib.sha256(str(self.reader.root.resolve()).encode()).hexdigest()[:12]
            / name
        )

    def _build_cache(self, folder: Path, progress: bool) -> None:
        r = self.reader
        s = self.obs_config.stride
        h, w = self.grid_hw
        n_scenes, n_views = len(self.scene_ids), geo.NUM_VIEWPOINTS
        n_inst = max((len(r.scene_info(sid).instance_ids) for sid in self.scene_ids), default=0)
        k_keep = int(self.obs_config.cache_points or 0)
        tmp = folder.parent / f".building-{folder.name}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        mm = np.lib.format.open_memmap
        depth = mm(
            tmp / "depth_mm.npy", mode="w+", dtype=np.uint16, shape=(n_scenes, n_views, h, w)
        )
        modal = mm(tmp / "modal.npy", mode="w+", dtype=np.uint8, shape=(n_scenes, n_views, h, w))
        samples = mm(
            tmp / "samples.npy", mode="w+", dtype=np.uint32, shape=(n_scenes, n_views, k_keep)
        )
        # the sampled pixels unprojected: x, y, z [m] and the instance id, one 16-byte row each
        cloud = mm(
            tmp / "points.npy", mode="w+", dtype=np.float32, shape=(n_scenes, n_views, k_keep, 4)
        )
        n_valid = np.zeros((n_scenes, n_views), dtype=np.int32)
        vis = np.zeros((n_scenes, n_views, n_inst), dtype=np.float32)
        inst = np.zeros((n_scenes, n_inst), dtype=np.uint8)
        poses = np.zeros((n_scenes, n_views, 4, 4), dtype=np.float64)
        present = np.zeros((n_scenes, n_views), dtype=bool)
        iterator: Any = enumerate(self.scene_ids)
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, total=n_scenes, unit="scene", desc="simulator cache")
        t0 = time.perf_counter()
        skipped: list[str] = []
        for si, sid in iterator:
            info = r.scene_info(sid)
            inst[si, : len(info.instance_ids)] = info.instance_ids
            table = r.visibility_table(sid)
            vis[si, :, : table.shape[1]] = table
            for v in range(n_views):
                try:
                    rec = r.view(sid, v, rgb=self._detector is not None, depth=True, modal=True)
                except DatasetError as exc:  # the environment never starts or moves there
                    skipped.append(f"{sid} view {v:03d}: {exc}")
                    continue
                present[si, v] = True
                poses[si, v] = rec.world_T_cam
                d_mm = np.rint(rec.need("depth_m")[::s, ::s] * geo.DEPTH_SCALE).astype(np.uint16)
                ids = (
                    rec.need("modal") if self._detector is None else self._detected_ids(rec, info)
                )[::s, ::s]
                depth[si, v] = d_mm
                modal[si, v] = ids
                n_valid[si, v] = self._sample_view(
                    d_mm, ids, _view_seed(sid, v), samples[si, v], cloud[si, v]
                )
        if skipped:
            warnings.warn(
                f"{r.root}: {len(skipped)} of {n_scenes * n_views} views are missing or "
                f"unreadable and left out (`redsim dataset verify` lists them); first: {skipped[0]}",
                RuntimeWarning,
                stacklevel=3,
            )
        for mapped in (depth, modal, samples, cloud):
            mapped.flush()
        del depth, modal, samples, cloud
        for name, arr in (
            ("n_valid", n_valid),
            ("visibility", vis),
            ("instance_ids", inst),
            ("world_T_cam", poses),
            ("present", present),
        ):
            np.save(tmp / f"{name}.npy", arr, allow_pickle=False)
        meta = {
            "version": CACHE_VERSION,
            "scenes": list(self.scene_ids),
            "grid": [h, w],
            "stride": s,
            "cache_points": k_keep,
            "dataset": str(r.root),
            "layout": r.layout,
            "detector": self.detector_name,
            "build_seconds": round(time.perf_counter() - t0, 2),
        }
        io.atomic_write_json(tmp / "meta.json", meta)
        folder.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(tmp, folder)  # atomic: readers see a whole cache or none
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)  # another process finished first
            if not (folder / "meta.json").is_file():
                raise

    def _detected_ids(self, rec: Any, info: Any) -> NDArray[np.uint8]:
        """The detector's instance map of a view: each pixel of a class the scene holds
        gets that object's instance id (RED: each class at most once per scene)."""
        classes = self._detector.segment(rec.need("rgb"), rec.need("depth_m"))
        lut = np.zeros(256, dtype=np.uint8)
        for iid, cid in zip(info.instance_ids, info.class_ids, strict=True):
            lut[cid] = iid
        return lut[classes]

    def _sample_view(
        self,
        d_mm: NDArray[np.uint16],
        ids: NDArray[np.uint8],
        seed: int,
        samples: NDArray[np.uint32],
        cloud: NDArray[np.float32],
    ) -> int:
        """Fill one view's rows of the cache: a seeded permutation of its valid grid pixels
        (``samples``, repeated cyclically past the last one) and those pixels unprojected
        with their instance ids (``cloud``). Returns how many pixels are valid (at most K)."""
        k_keep = len(samples)
        valid = np.flatnonzero(d_mm.ravel() > 0).astype(np.uint32)
        perm = np.random.default_rng(seed).permutation(valid)[:k_keep]
        if len(perm):
            full = perm[np.arange(k_keep) % len(perm)]  # cyclic past the last valid pixel
            samples[:] = full
            z = d_mm.ravel()[full].astype(np.float32) / np.float32(geo.DEPTH_SCALE)
            cloud[:, :2] = self._rays[full] * z[:, None]
            cloud[:, 2] = z
            cloud[:, 3] = ids.ravel()[full]
        return len(perm)

    def _load_cache(self, folder: Path) -> None:
        try:
            meta = json.loads((folder / "meta.json").read_text())
            self._depth = np.load(folder / "depth_mm.npy", mmap_mode="r")
            self._modal = np.load(folder / "modal.npy", mmap_mode="r")
            self._samples = np.load(folder / "samples.npy", mmap_mode="r")
            self._cloud = np.load(folder / "points.npy", mmap_mode="r")
            self.n_valid = np.load(folder / "n_valid.npy")
            self.visibility = np.load(folder / "visibility.npy")
            self.instance_ids = np.load(folder / "instance_ids.npy")
            self.poses = np.load(folder / "world_T_cam.npy")
            self.present = np.load(folder / "present.npy")
        except (OSError, ValueError) as exc:
            raise DatasetError(
                f"simulator cache {folder} is corrupt ({exc}); delete it to rebuild"
            ) from exc
        if meta["scenes"] != list(self.scene_ids):
            raise DatasetError(
                f"simulator cache {folder} was built for other scenes; delete it to rebuild"
            )
        self.cache_dir = folder
        self._target_stats: NDArray[np.float32] | None = None
        self._rgb: NDArray[np.uint8] | None = None
        # plain ndarray views of the memory maps (no memmap subclass overhead per gather)
        self._samples_flat = np.asarray(self._samples).reshape(-1)
        self._cloud_rows = np.asarray(self._cloud).reshape(-1, 4)
        self._n_valid_flat = np.ascontiguousarray(self.n_valid.reshape(-1))
        self.num_instances = (self.instance_ids > 0).sum(axis=1)
        self._arange_n = np.arange(self.obs_config.num_points, dtype=np.int64)
        if self.obs_config.sampling == "fresh":
            self._load_valid_pixels(folder)
        if self.obs_config.focus_points:
            self._load_target_boxes(folder)

    def _load_target_boxes(self, folder: Path) -> None:
        """Each (scene, view, instance column)'s box on the stride grid of its mask (the
        cached one: the detector's with a detector), built from the cache on first use
        (atomically)."""
        path = folder / "target_boxes.npy"
        if not path.is_file():
            modal = self._modal
            n_inst = self.instance_ids.shape[1]
            boxes = np.zeros((len(self.scene_ids), geo.NUM_VIEWPOINTS, n_inst, 4), np.int16)
            for si in range(len(self.scene_ids)):
                views = np.asarray(modal[si])
                for col, iid in enumerate(self.instance_ids[si]):
                    if iid:
                        boxes[si, :, col] = mask_boxes(views == iid)
            tmp = folder / f".target_boxes-{os.getpid()}.npy"
            np.save(tmp, boxes)
            os.replace(tmp, path)
        try:
            self._target_boxes = np.load(path).astype(np.int64)
        except (OSError, ValueError) as exc:
            raise DatasetError(
                f"simulator cache {folder} is corrupt ({exc}); delete it to rebuild"
            ) from exc
        self._depth_flat = np.asarray(self._depth).reshape(-1)
        self._modal_flat = np.asarray(self._modal).reshape(-1)

    def _load_valid_pixels(self, folder: Path) -> None:
        """Every view's valid grid pixels (flat indices, concatenated) and their offsets,
        built from the cached depth on first use (atomically; a second process that
        finishes first wins)."""
        h, w = self.grid_hw
        dtype = np.uint16 if h * w <= 1 << 16 else np.uint32
        index_path, offsets_path = folder / "valid_pixels.npy", folder / "valid_offsets.npy"
        if not (index_path.is_file() and offsets_path.is_file()):
            flat = np.asarray(self._depth).reshape(-1, h * w)
            counts = np.zeros(len(flat) + 1, dtype=np.int64)
            chunks = []
            for i in range(0, len(flat), 256):
                valid = flat[i : i + 256] > 0
                counts[i + 1 : i + 1 + len(valid)] = valid.sum(axis=1)
                chunks.append(np.nonzero(valid)[1].astype(dtype))
            offsets = np.cumsum(counts)
            tag = f"{os.getpid()}"
            tmp_index, tmp_offsets = (
                folder / f".valid_pixels-{tag}.npy",
                folder / f".valid_offsets-{tag}.npy",
            )
            np.save(tmp_index, np.concatenate(chunks) if chunks else np.zeros(0, dtype))
            np.save(tmp_offsets, offsets)
            os.replace(tmp_index, index_path)
            os.replace(tmp_offsets, offsets_path)
        try:
            # a plain ndarray view of the memory map (no memmap subclass cost per gather)
            self._valid_pixels = np.asarray(np.load(index_path, mmap_mode="r"))
            self._valid_offsets = np.load(offsets_path)
        except (OSError, ValueError) as exc:
            raise DatasetError(
                f"simulator cache {folder} is corrupt ({exc}); delete it to rebuild"
            ) from exc
        self._valid_count = np.diff(self._valid_offsets)
        self._ray_x = np.ascontiguousarray(self._rays[:, 0])
        self._ray_y = np.ascontiguousarray(self._rays[:, 1])
        # depth [mm] and instance id of every grid pixel in one uint32 (one gather, not two)
        packed_path = folder / "depth_modal_u32.npy"
        if not packed_path.is_file():
            tmp = folder / f".depth_modal_u32-{os.getpid()}.npy"
            depth, modal = np.asarray(self._depth), np.asarray(self._modal)
            out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint32, shape=depth.shape)
            for i in range(len(depth)):  # one scene at a time
                out[i] = depth[i].astype(np.uint32) | (modal[i].astype(np.uint32) << 16)
            out.flush()
            del out
            os.replace(tmp, packed_path)
        self._packed = np.asarray(np.load(packed_path, mmap_mode="r")).reshape(-1)

    # ------------------------------------------------------------------ lookups

    def scene_index(self, scene_id: str) -> int:
        try:
            return self._row_of_scene[scene_id]
        except KeyError:
            self.reader.check_scene(scene_id)
            raise

    def instance_column(self, scene: int, instance_id: int) -> int:
        """Column of ``instance_id`` in the scene's visibility table."""
        cols = np.flatnonzero(self.instance_ids[scene] == instance_id)
        if not len(cols) or instance_id == 0:
            valid = self.instance_ids[scene][self.instance_ids[scene] > 0].tolist()
            raise InvalidValueError(
                f"scene {self.scene_ids[scene]} has no instance {instance_id}; valid: {valid}"
            )
        return int(cols[0])

    def psi(self, scene: int, view: int, instance_id: int) -> float:
        """True visibility of an instance at a grid view."""
        return float(self.visibility[scene, view, self.instance_column(scene, instance_id)])

    def snap(self, world_T_cam: NDArray[np.float64]) -> int:
        """Grid index of the viewpoint nearest a camera pose (by its position on the hemisphere)."""
        pose = geo.check_transform(world_T_cam, "world_T_cam")
        local = geo.transform_points(
            geo.invert_transform(self.reader.world_T_center), pose[:3, 3][None]
        )[0]
        el = math.degrees(math.atan2(local[2], math.hypot(local[0], local[1])))
        az = math.degrees(math.atan2(local[1], local[0]))
        return geo.snap_to_grid(el, az).index

    # ------------------------------------------------------------------ observations

    def observe(
        self,
        scene_id: str,
        view: int | NDArray[np.float64],
        target_instance: int,
        rng: np.random.Generator,
        *,
        images: bool = False,
        rgb: bool = False,
    ) -> Observation:
        """The observation of one view (grid index or camera pose) for one target."""
        s = self.scene_index(scene_id)
        v = self.snap(view) if isinstance(view, np.ndarray) else int(view)
        DatasetReader.check_index(v)
        if not self.present[s, v]:
            raise DatasetError(f"scene {scene_id} has no view {v} in its dataset")
        col = self.instance_column(s, target_instance)
        batch = self.observe_batch(
            np.array([s]), np.array([v]), np.array([target_instance]), rng, images=images, rgb=rgb
        )
        return Observation(
            points=batch["points"][0],
            psi=float(self.visibility[s, v, col]),
            view=v,
            world_T_cam=batch["world_T_cam"][0],
            depth_m=batch["depth"][0] if images else None,
            target_mask=batch["target_mask"][0] if images else None,
            rgb=batch["rgb"][0] if rgb else None,
        )

    def observe_batch(
        self,
        scenes: NDArray[np.integer],
        views: NDArray[np.integer],
        targets: NDArray[np.integer],
        rng: np.random.Generator,
        *,
        images: bool = False,
        poses: bool = True,
        target_stats: bool = False,
        rgb: bool = False,
    ) -> dict[str, NDArray[Any]]:
        """Observations of B (scene row, view, target instance) triples at once.

        Returns ``points`` (B, N, 4) float32 and ``world_T_cam`` (B, 4, 4) (unless
        ``poses`` is False); with ``images`` also ``depth`` (B, h, w) float32 [m] and
        ``target_mask`` (B, h, w); with ``target_stats`` also ``target_stats`` (B, k)
        float32, :func:`redsim.policies.networks.target_statistics` of the target mask
        the policy sees (looked up in a table built once per cache; computed from the
        noisy mask where noise changes it); with ``rgb`` also ``rgb`` (B, h, w, 3) uint8,
        the view's colour image on the stride grid (from a file built from the dataset's
        RGB images on first use, once per cache). None of these draws random numbers.
        """
        cfg, noise = self.obs_config, self.noise
        h, w = self.grid_hw
        n = cfg.num_points
        base = np.asarray(scenes, dtype=np.int64) * geo.NUM_VIEWPOINTS + np.asarray(
            views, dtype=np.int64
        )
        b = len(base)
        # Any N consecutive entries of a view's random permutation are a uniform sample
        # without replacement; the window starts anywhere it fits (the cache repeats the
        # permutation cyclically past a view's last valid pixel when it has fewer than K).
        n_valid = self._n_valid_flat[base]
        if cfg.sampling == "fresh":
            points, fresh_pix = self._fresh_points(base, rng)
            pix: NDArray[np.int64] | None = fresh_pix
        else:
            k_keep = int(cfg.cache_points or 0)
            nv = np.minimum(n_valid, k_keep)
            room = np.maximum(nv - n, 0) + 1
            start = (rng.random(b) * room).astype(np.int64) + base * k_keep
            rows = start[:, None] + self._arange_n[None, :]  # (B, N) rows of the cached cloud
            # np.take: the same rows as fancy indexing, 5-6x faster for (B, N) row gathers
            points = np.take(self._cloud_rows, rows, axis=0)  # (B, N, 4): x, y, z, instance id
            pix = (
                np.take(self._samples_flat, rows).astype(np.int64) if noise.mask_morph_px else None
            )
        target_ids = np.asarray(targets, dtype=np.int64)
        # the target masks the policy sees, where noise changes them (no random draws)
        masks = self._target_masks(base, target_ids) if noise.mask_morph_px else None
        if cfg.focus_points:
            f = cfg.focus_points
            seen = None if masks is None else mask_boxes(masks)  # the noisy mask's box
            near, near_pix, ok = self._focus_points(base, target_ids, rng, seen)
            tail = points[:, n - f :]
            tail[ok] = near[ok]
            if pix is not None:
                pix[:, n - f :][ok] = near_pix[ok]
        if masks is not None:
            assert pix is not None
            on = masks.reshape(b, -1)[np.arange(b)[:, None], pix]
        else:
            on = points[..., 3] == target_ids[:, None].astype(np.float32)
        points[..., 3] = np.where(on, np.float32(1.0), np.float32(-1.0))
        if noise.depth_sigma_at_1m:
            z = points[..., 2]
            noisy = (
                z
                + rng.standard_normal(z.shape).astype(np.float32)
                * np.float32(noise.depth_sigma_at_1m)
                * z
                * z
            )
            points[..., :3] *= (
                np.maximum(noisy, np.float32(1e-3)) / np.maximum(z, np.float32(1e-6))
            )[..., None]
        empty = n_valid == 0
        if empty.any():
            points[empty] = 0.0
            points[empty, :, 3] = -1.0
        if cfg.normalize:
            xyz = points[..., :3]
            xyz -= xyz.mean(axis=1, keepdims=True)
            scale = np.linalg.norm(xyz, axis=-1).max(axis=1)
            xyz /= np.maximum(scale, 1e-6)[:, None, None]
        out: dict[str, NDArray[Any]] = {"points": points}
        if poses or noise.pose_jitter_m or noise.pose_jitter_deg:  # jitter draws: keep the stream
            out["world_T_cam"] = self._poses(base, rng)
        morphed = masks is not None
        if images or (target_stats and morphed):
            depth = self._depth.reshape(-1, h, w)[base].astype(np.float32) / np.float32(
                geo.DEPTH_SCALE
            )
            shown = masks if masks is not None else self._target_masks(base, target_ids)
            if images:
                out["depth"], out["target_mask"] = depth, shown
            if target_stats and morphed:  # noise changed the masks: computed from them
                out["target_stats"] = _statistics(depth, shown)
        if target_stats and not morphed:  # the cached masks: their statistics are looked up
            out["target_stats"] = self._lookup_target_stats(base, target_ids)
        if rgb:
            if self._rgb is None:
                self._rgb = self._load_rgb(self.cache_dir)
            out["rgb"] = np.take(self._rgb, base, axis=0)
        return out

    def _load_rgb(self, folder: Path) -> NDArray[np.uint8]:
        """(S * 180, h, w, 3) every view's RGB image on the stride grid, memory-mapped from
        a file built on first use (atomically) by decoding the dataset's colour images;
        its name carries a digest of those files, so a changed image makes a new one.
        Views the dataset lacks are black."""
        h, w = self.grid_hw
        s = self.obs_config.stride
        path = folder / f"rgb_grid_{self._files_digest(RGB_SUFFIXES)}.npy"
        if not path.is_file():
            n_views = geo.NUM_VIEWPOINTS
            tmp = folder / f".rgb_grid-{os.getpid()}.npy"
            out = np.lib.format.open_memmap(
                tmp, mode="w+", dtype=np.uint8, shape=(len(self.scene_ids) * n_views, h, w, 3)
            )
            for si, sid in enumerate(self.scene_ids):
                for v in np.flatnonzero(self.present[si]):
                    rec = self.reader.view(sid, int(v), rgb=True, depth=False, modal=False)
                    image = rec.need("rgb")
                    if image.shape[:2] != (
                        self.reader.intrinsics.height,
                        self.reader.intrinsics.width,
                    ):
                        raise DatasetError(
                            f"scene {sid} view {int(v):03d}: RGB image of shape {image.shape}, "
                            f"expected {self.reader.intrinsics.height} x "
                            f"{self.reader.intrinsics.width} x 3"
                        )
                    out[si * n_views + int(v)] = image[::s, ::s, :3]
            out.flush()
            del out
            os.replace(tmp, path)
        try:
            return np.asarray(np.load(path, mmap_mode="r"))
        except (OSError, ValueError) as exc:
            raise DatasetError(
                f"simulator cache {folder} is corrupt ({exc}); delete it to rebuild"
            ) from exc

    def _lookup_target_stats(
        self, base: NDArray[np.int64], targets: NDArray[np.int64]
    ) -> NDArray[np.float32]:
        """(B, k) :func:`redsim.policies.networks.target_statistics` of the cached target
        masks (the detector's with a detector), from a table built on first use (once per
        cache, atomically): what a network computes from the images, without the cost."""
        if self._target_stats is None:
            self._target_stats = self._load_target_stats(self.cache_dir)
        scenes = base // geo.NUM_VIEWPOINTS
        match = self.instance_ids[scenes] == targets[:, None]
        cols = match.argmax(axis=1)
        table = self._target_stats
        rows = table.reshape(-1, table.shape[2], table.shape[3])[base, cols]
        rows[~match.any(axis=1)] = 0.0  # not an instance of the scene: no target pixel
        return rows

    def _load_target_stats(self, folder: Path) -> NDArray[np.float32]:
        from redsim.policies.networks import NUM_TARGET_STATS

        path = folder / f"target_stats_v{TARGET_STATS_VERSION}.npy"
        if not path.is_file():
            n_inst = self.instance_ids.shape[1]
            table = np.zeros(
                (len(self.scene_ids), geo.NUM_VIEWPOINTS, n_inst, NUM_TARGET_STATS), np.float32
            )
            for si in range(len(self.scene_ids)):
                modal = np.asarray(self._modal[si])
                depth = np.asarray(self._depth[si]).astype(np.float32) / np.float32(geo.DEPTH_SCALE)
                for col, iid in enumerate(self.instance_ids[si]):
                    if iid:
                        table[si, :, col] = _statistics(depth, modal == int(iid))
            tmp = folder / f".target_stats-{os.getpid()}.npy"
            np.save(tmp, table)
            os.replace(tmp, path)
        try:
            return np.load(path)
        except (OSError, ValueError) as exc:
            raise DatasetError(
                f"simulator cache {folder} is corrupt ({exc}); delete it to rebuild"
            ) from exc

    def _fresh_points(
        self, base: NDArray[np.int64], rng: np.random.Generator
    ) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
        """(B, N, 4) points drawn anew from all valid grid pixels of each view, and their
        (B, N) grid pixel indices.

        Rejection sampling: pixels are drawn uniformly over the grid and the invalid ones
        (no depth) drawn again, which is exactly uniform over the valid ones and reads
        only the view's own pixels (cache-friendly); after 4 rounds the few left are
        drawn from the view's list of valid pixels (views mostly without depth)."""
        h, w = self.grid_hw
        hw = h * w
        n = self.obs_config.num_points
        b = len(base)
        pix = (rng.random((b, n), dtype=np.float32) * np.float32(hw)).astype(np.int64)
        np.minimum(pix, hw - 1, out=pix)
        offset = (base * hw)[:, None]
        packed = np.take(self._packed, pix + offset)
        for _ in range(4):
            bad = np.nonzero((packed & 0xFFFF) == 0)
            if not len(bad[0]):
                break
            redraw = (rng.random(len(bad[0]), dtype=np.float32) * np.float32(hw)).astype(np.int64)
            redraw = np.minimum(redraw, hw - 1)
            pix[bad] = redraw
            packed[bad] = np.take(self._packed, redraw + offset[bad[0], 0])
        bad = np.nonzero((packed & 0xFFFF) == 0)
        if len(bad[0]):  # views (nearly) without depth: draw from their valid pixels
            rows = base[bad[0]]
            count = self._valid_count[rows]
            has = count > 0
            pos = (rng.random(len(rows)) * np.maximum(count, 1)).astype(np.int64)
            pos = np.minimum(pos, np.maximum(count - 1, 0)) + self._valid_offsets[rows]
            last = max(len(self._valid_pixels) - 1, 0)
            pick = np.take(self._valid_pixels, np.minimum(pos, last)).astype(np.int64)
            pix[bad] = np.where(has, pick, pix[bad])
            packed[bad] = np.take(self._packed, pix[bad] + rows * hw)
        z = (packed & 0xFFFF).astype(np.float32)
        z *= np.float32(1.0 / geo.DEPTH_SCALE)
        points = np.empty((b, n, 4), dtype=np.float32)
        np.multiply(np.take(self._ray_x, pix), z, out=points[..., 0])
        np.multiply(np.take(self._ray_y, pix), z, out=points[..., 1])
        points[..., 2] = z
        points[..., 3] = packed >> 16
        return points, pix

    def _focus_points(
        self,
        base: NDArray[np.int64],
        targets: NDArray[np.int64],
        rng: np.random.Generator,
        mask_box: NDArray[np.int64] | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.int64], NDArray[np.bool_]]:
        """(B, F, 4) points drawn uniformly from the valid grid pixels of each target's
        focus box (:func:`redsim.observation.focus_boxes`), their (B, F) grid pixels and
        (B, F) which of them were drawn: none where the view shows no target pixel, and
        none of those still without depth after 4 rounds of rejection (about (1 - p)^5 of
        them where a share p of the box has depth: a few for the usual, mostly valid
        boxes). ``mask_box``: (B, 4) boxes of the masks the policy sees, where noise
        changed them (default: the cached masks' boxes)."""
        h, w = self.grid_hw
        f = self.obs_config.focus_points
        b = len(base)
        scenes = base // geo.NUM_VIEWPOINTS
        match = self.instance_ids[scenes] == targets[:, None]
        cols = match.argmax(axis=1)
        if mask_box is None:
            n_inst = self._target_boxes.shape[2]
            mask_box = self._target_boxes.reshape(-1, n_inst, 4)[base, cols]
        box = focus_boxes(mask_box, h, w, self.obs_config.focus_margin)
        has = match.any(axis=1) & (box[:, 1] > box[:, 0])
        r0, c0 = box[:, 0:1], box[:, 2:3]
        size_r = np.maximum(box[:, 1:2] - r0, 1)
        size_c = np.maximum(box[:, 3:4] - c0, 1)
        offset = (base * (h * w))[:, None]

        def draw(shape: tuple[int, ...], sr: Any, sc: Any, r: Any, c: Any) -> NDArray[np.int64]:
            """Uniform grid pixels of boxes (r, c: top-left; sr, sc: sizes)."""
            u = rng.random((2, *shape), dtype=np.float32)
            rr = np.minimum((u[0] * sr.astype(np.float32)).astype(np.int64), sr - 1)
            cc = np.minimum((u[1] * sc.astype(np.float32)).astype(np.int64), sc - 1)
            return (r + rr) * w + c + cc

        pix = draw((b, f), size_r, size_c, r0, c0)
        depth = np.take(self._depth_flat, pix + offset)
        for _ in range(4):
            bad = np.nonzero((depth == 0) & has[:, None])
            if not len(bad[0]):
                break
            i = bad[0]
            redraw = draw((len(i),), size_r[i, 0], size_c[i, 0], r0[i, 0], c0[i, 0])
            pix[bad] = redraw
            depth[bad] = np.take(self._depth_flat, redraw + offset[i, 0])
        ok = (depth > 0) & has[:, None]
        z = depth.astype(np.float32) * np.float32(1.0 / geo.DEPTH_SCALE)
        points = np.empty((b, f, 4), dtype=np.float32)
        np.multiply(self._rays[pix, 0], z, out=points[..., 0])
        np.multiply(self._rays[pix, 1], z, out=points[..., 1])
        points[..., 2] = z
        points[..., 3] = np.take(self._modal_flat, pix + offset)
        return points, pix, ok

    def _target_masks(
        self, base: NDArray[np.int64], targets: NDArray[np.int64]
    ) -> NDArray[np.bool_]:
        h, w = self.grid_hw
        masks = self._modal.reshape(-1, h, w)[base] == targets[:, None, None]
        k = self.noise.mask_morph_px
        for _ in range(abs(k)):
            masks = _morph(masks, erode=k > 0)
        return masks

    def _poses(self, base: NDArray[np.int64], rng: np.random.Generator) -> NDArray[np.float64]:
        poses = self.poses.reshape(-1, 4, 4)[base].copy()
        noise = self.noise
        if noise.pose_jitter_m:
            poses[:, :3, 3] += rng.normal(scale=noise.pose_jitter_m, size=(len(base), 3))
        if noise.pose_jitter_deg:
            for i, vec in enumerate(
                rng.normal(scale=math.radians(noise.pose_jitter_deg), size=(len(base), 3))
            ):
                poses[i, :3, :3] = _rotvec_matrix(vec) @ poses[i, :3, :3]
        return poses


def _morph(masks: NDArray[np.bool_], erode: bool) -> NDArray[np.bool_]:
    """One step of 4-neighbour binary erosion or dilation of (B, h, w) masks."""
    # beyond the image border counts as "inside" for erosion, "outside" for dilation
    pad = np.pad(masks, ((0, 0), (1, 1), (1, 1)), constant_values=erode)
    if erode:
        return masks & pad[:, :-2, 1:-1] & pad[:, 2:, 1:-1] & pad[:, 1:-1, :-2] & pad[:, 1:-1, 2:]
    return masks | pad[:, :-2, 1:-1] | pad[:, 2:, 1:-1] | pad[:, 1:-1, :-2] | pad[:, 1:-1, 2:]


def _rotvec_matrix(vec: NDArray[np.float64]) -> NDArray[np.float64]:
    angle = float(np.linalg.norm(vec))
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = vec / angle
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _view_seed(scene_id: str, view: int) -> int:
    """A seed per (scene, view) that does not depend on the order caches are built in."""
    digest = hashlib.sha256(f"{scene_id}/{view}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def _statistics(depth: NDArray[np.float32], masks: NDArray[Any]) -> NDArray[np.float32]:
    """:func:`redsim.policies.networks.target_statistics` of (B, h, w) depth [m] and target
    masks, as numpy (the one implementation, in torch, imported only when used)."""
    import torch

    from redsim.policies.networks import target_statistics

    mask = torch.from_numpy(np.ascontiguousarray(masks)).to(torch.float32)
    stats = target_statistics(torch.from_numpy(np.ascontiguousarray(depth)), mask)
    return stats.numpy().astype(np.float32, copy=False)
