"""One reader interface, two layouts: redsim's RED format and the original RED release.

:func:`open_dataset` picks the reader from what the folder holds. Both give the
same records (:class:`View`): depth, the visible-instance mask, visibility of
every object, and the camera pose, so the Real Embodied Simulator runs on either.

Original RED layout (docs/paper.md): per scene folder ``RGB/{elev}_RGB_{azim}.jpg``,
``depth/{elev}_depth_{azim}.npy`` (uint16 mm), ``RGB/{elev}_RGB_{azim}/direct_mask.png``
(class-id mask of the visible objects) and ``RGB/{elev}_RGB_{azim}/vis_demo.json``
(object name -> visibility), ``elev`` in 30..70 and ``azim`` an index 0..35; scene
folders are ``Group_{k}_a`` (directly under the root, or one level below it). Each
class appears at most once per RED scene, so its class id is its instance id. RED
releases neither amodal masks nor camera poses: the reader gives the nominal grid
pose around the turntable centre.
"""

from __future__ import annotations

import abc
import dataclasses
import functools
import json
import math
import os
import re
from collections import Counter
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.assets import catalog
from redsim.dataset import format as fmt
from redsim.errors import DatasetError, InvalidValueError, RedsimError, UnknownNameError
from redsim.occlusion import Occlusion
from redsim.view import View


@dataclasses.dataclass(frozen=True)
class Images:
    """Which images of a view to decode."""

    rgb: bool = False
    depth: bool = True
    modal: bool = True
    amodal: bool = False


@dataclasses.dataclass(frozen=True)
class SceneInfo:
    """The objects of a scene."""

    scene_id: str
    instance_ids: tuple[int, ...]
    names: tuple[str, ...]
    class_ids: tuple[int, ...]
    scene: Any = None
    """The :class:`redsim.scene.Scene` when the scene can be rebuilt in MuJoCo."""


SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
"""What a scene id or a file name read from a dataset may look like (no path parts)."""


class DatasetReader(abc.ABC):
    """Read-only access to a dataset of 180-view scenes."""

    layout: ClassVar[str]

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"dataset folder {self.root} does not exist")

    _scene_ids: tuple[str, ...]
    _intrinsics: geo.Intrinsics
    """Set by each reader's constructor."""

    @property
    def scene_ids(self) -> tuple[str, ...]:
        """The dataset's scenes, in order."""
        return self._scene_ids

    @property
    def intrinsics(self) -> geo.Intrinsics:
        """The camera intrinsics of every view."""
        return self._intrinsics

    @abc.abstractmethod
    def splits(self) -> dict[str, tuple[str, ...]]: ...

    @property
    def world_T_center(self) -> NDArray[np.float64]:
        """Pose of the viewing hemisphere's centre (the turntable top) in the world frame."""
        return np.eye(4)

    @abc.abstractmethod
    def scene_info(self, scene_id: str) -> SceneInfo: ...

    @abc.abstractmethod
    def scene_dir(self, scene_id: str) -> Path:
        """The folder that holds one scene's files."""

    @abc.abstractmethod
    def visibility_table(self, scene_id: str) -> NDArray[np.float64]:
        """(180, N) psi of every object at every view (0 where a view is missing)."""

    def view(
        self,
        scene_id: str,
        index: int,
        *,
        rgb: bool = False,
        depth: bool = True,
        modal: bool = True,
        amodal: bool = False,
    ) -> View:
        """Grid view ``index`` (0..179) of a scene, with the images asked for decoded."""
        self.check_scene(scene_id)
        self.check_index(index)
        return self._view(scene_id, int(index), Images(rgb, depth, modal, amodal))

    @abc.abstractmethod
    def _view(self, scene_id: str, index: int, images: Images) -> View:
        """:meth:`view` of a checked scene and index."""

    def split(self, name: str) -> tuple[str, ...]:
        """Scene ids of ``train``, ``val``, ``test`` or ``all``."""
        if name == "all":
            return self.scene_ids
        splits = self.splits()
        if name not in splits:
            raise UnknownNameError("split", name, [*splits, "all"])
        return splits[name]

    def check_scene(self, scene_id: str) -> None:
        if scene_id not in self.scene_ids:
            shown = ", ".join(self.scene_ids[:5]) + (", ..." if len(self.scene_ids) > 5 else "")
            raise DatasetError(
                f"{self.root} has no scene {scene_id!r}; it has {len(self.scene_ids)}: {shown}"
            )

    @staticmethod
    def check_index(index: int) -> None:
        if not (isinstance(index, int | np.integer) and 0 <= index < geo.NUM_VIEWPOINTS):
            raise InvalidValueError(
                f"view index {index!r} is out of range; valid: 0..{geo.NUM_VIEWPOINTS - 1}"
            )


def _read_bytes(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{what} is missing: {path}") from None
    except OSError as exc:
        raise DatasetError(f"cannot read {what} {path}: {exc}") from exc


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(_read_bytes(path, what))
    except (ValueError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{what} {path} is not valid JSON: {exc}") from exc


# --------------------------------------------------------------------------- redsim layout


class RedsimReader(DatasetReader):
    """Datasets written by :func:`redsim.dataset.generate.generate`."""

    layout = "redsim"

    def __init__(self, root: str | Path) -> None:
        super().__init__(root)
        self.manifest = _read_json(self.root / "dataset.json", "dataset manifest")
        if self.manifest.get("format") != fmt.FORMAT_NAME:
            raise DatasetError(f"{self.root / 'dataset.json'} is not a {fmt.FORMAT_NAME} manifest")
        version = self.manifest.get("format_version")
        if version != fmt.FORMAT_VERSION:
            raise DatasetError(
                f"{self.root}: format_version {version!r} is not supported; valid: {fmt.FORMAT_VERSION}"
            )
        try:
            self._intrinsics = geo.Intrinsics(**self.manifest["intrinsics"])
            scenes = self.manifest["scenes"]
            if not isinstance(scenes, list):
                raise TypeError("scenes is not a list")
        except (KeyError, TypeError, ValueError, RedsimError) as exc:
            raise DatasetError(f"{self.root / 'dataset.json'}: malformed manifest ({exc})") from exc
        for sid in scenes:  # ids name folders: nothing may point outside the dataset
            if not isinstance(sid, str) or not SAFE_NAME.fullmatch(sid):
                raise DatasetError(
                    f"{self.root / 'dataset.json'}: scene id {sid!r} is not a plain folder name "
                    "(letters, digits, '_', '-', '.')"
                )
        self._scene_ids = tuple(scenes)

    @property
    def world_T_center(self) -> NDArray[np.float64]:
        return np.asarray(self.manifest["viewpoint_grid"]["world_T_center"], dtype=np.float64)

    def splits(self) -> dict[str, tuple[str, ...]]:
        return {k: tuple(v) for k, v in self.manifest["splits"].items()}

    @functools.lru_cache(maxsize=512)  # noqa: B019 (readers live as long as their caches)
    def scene_info(self, scene_id: str) -> SceneInfo:
        from redsim.scene import Scene

        self.check_scene(scene_id)
        path = fmt.scene_dir(self.root, scene_id) / "scene.json"
        ids = self._manifest_class_ids()
        try:
            sc = Scene.load(path)
        except UnknownNameError:
            # an object this machine's catalog lacks (a user object added elsewhere): the
            # views still read, with the manifest's names and ids; the scene cannot be
            # rebuilt in MuJoCo here
            return self._info_without_catalog(scene_id, path, ids)
        except RedsimError as exc:
            raise DatasetError(f"scene {scene_id}: {exc}") from exc
        return SceneInfo(
            scene_id,
            tuple(o.instance_id for o in sc.objects),
            sc.names,
            tuple(ids.get(o.name, o.class_id) for o in sc.objects),
            sc,
        )

    def _manifest_class_ids(self) -> dict[str, int]:
        """The dataset's own name -> class id map (``dataset.json`` ``objects``)."""
        objects = self.manifest.get("objects")
        if not isinstance(objects, dict):
            return {}
        out = {}
        for name, rec in objects.items():
            cid = rec.get("class_id") if isinstance(rec, dict) else None
            if not isinstance(cid, int) or isinstance(cid, bool) or not 1 <= cid <= 255:
                raise DatasetError(
                    f"{self.root / 'dataset.json'}: object {name!r} has class id {cid!r}; "
                    "valid: an integer in 1..255"
                )
            out[str(name)] = cid
        return out

    def _info_without_catalog(self, scene_id: str, path: Path, ids: dict[str, int]) -> SceneInfo:
        data = _read_json(path, "scene file")
        try:
            objects = [(int(o["instance_id"]), str(o["name"])) for o in data["objects"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{path}: malformed objects ({exc})") from exc
        missing = [n for _, n in objects if n not in ids]
        if missing:
            raise DatasetError(
                f"scene {scene_id}: objects {missing} are neither in this catalog nor in the "
                "dataset's manifest"
            )
        return SceneInfo(
            scene_id,
            tuple(i for i, _ in objects),
            tuple(n for _, n in objects),
            tuple(ids[n] for _, n in objects),
            None,
        )

    def record(self, scene_id: str, index: int) -> dict[str, Any]:
        """The stored NNN.json record of a view."""
        self.check_scene(scene_id)
        self.check_index(index)
        return _read_json(
            fmt.view_file(self.root, scene_id, int(index), "json"), f"view record {index:03d}"
        )

    def is_complete(self, scene_id: str) -> bool:
        return (fmt.scene_dir(self.root, scene_id) / "complete.json").is_file()

    def scene_dir(self, scene_id: str) -> Path:
        self.check_scene(scene_id)
        return fmt.scene_dir(self.root, scene_id)

    @functools.lru_cache(maxsize=512)  # noqa: B019
    def visibility_table(self, scene_id: str) -> NDArray[np.float64]:
        self.check_scene(scene_id)
        n = len(self.scene_info(scene_id).instance_ids)
        complete = fmt.scene_dir(self.root, scene_id) / "complete.json"
        if complete.is_file():
            table = np.asarray(_read_json(complete, "scene index")["visibility"], dtype=np.float64)
            if table.shape != (geo.NUM_VIEWPOINTS, n):
                raise DatasetError(f"{complete}: visibility table has shape {table.shape}")
            return table
        table = np.zeros((geo.NUM_VIEWPOINTS, n))
        for v in range(geo.NUM_VIEWPOINTS):
            path = fmt.view_file(self.root, scene_id, v, "json")
            if path.is_file():
                table[v] = _read_json(path, "view record")["visibility"]
        return table

    def _view(self, scene_id: str, index: int, images: Images) -> View:
        rec = self.record(scene_id, index)
        ids = tuple(int(i) for i in rec["instance_ids"])
        folder = fmt.scene_dir(self.root, scene_id) / "views"
        k = self._intrinsics

        def payload(kind: str) -> bytes:
            meta = rec["files"][kind]
            if meta["name"] != fmt.view_filename(int(index), kind):
                raise DatasetError(
                    f"{folder}: view {index:03d} names its {kind} file {meta['name']!r}; "
                    f"valid: {fmt.view_filename(int(index), kind)!r}"
                )
            path = folder / meta["name"]
            data = _read_bytes(path, f"view {index:03d} {kind}")
            if len(data) != meta["bytes"]:
                raise DatasetError(
                    f"{path} has {len(data)} bytes, its record says {meta['bytes']}: corrupt"
                )
            return data

        def decoded(kind: str, fn: Any, *args: Any) -> Any:
            try:
                out = fn(payload(kind), *args)
            except InvalidValueError as exc:
                raise DatasetError(f"{folder / rec['files'][kind]['name']}: {exc}") from exc
            if kind != "amodal" and out.shape[:2] != (k.height, k.width):
                raise DatasetError(
                    f"{folder / rec['files'][kind]['name']}: image is {out.shape[:2]}"
                )
            return out

        return View(
            scene_id=scene_id,
            index=int(index),
            world_T_cam=np.asarray(rec["world_T_cam"], dtype=np.float64),
            intrinsics=k,
            instance_ids=ids,
            visibility=np.asarray(rec["visibility"], dtype=np.float64),
            rgb=decoded("rgb", fmt.decode_rgb) if images.rgb else None,
            depth_m=decoded("depth", fmt.decode_depth) if images.depth else None,
            modal=decoded("modal", fmt.decode_modal) if images.modal else None,
            amodal=decoded("amodal", fmt.decode_amodal, len(ids), k.height, k.width)
            if images.amodal
            else None,
            occlusion=Occlusion.from_dict(rec["occlusion"]),
        )


# --------------------------------------------------------------------------- original RED layout

_RGB_NAME = re.compile(r"^(\d+)_RGB_(\d+)\.jpg$")


def red_view_paths(scene_dir: Path, index: int) -> dict[str, Path]:
    """The four files of a view in the original RED layout."""
    vp = geo.viewpoint_from_index(index)
    e, a = int(vp.elevation_deg), int(vp.azimuth_deg) // 10
    stem = scene_dir / "RGB" / f"{e}_RGB_{a}"
    return {
        "rgb": scene_dir / "RGB" / f"{e}_RGB_{a}.jpg",
        "depth": scene_dir / "depth" / f"{e}_depth_{a}.npy",
        "modal": stem / "direct_mask.png",
        "visibility": stem / "vis_demo.json",
    }


def _is_red_scene(folder: Path) -> bool:
    return (folder / "RGB").is_dir() and (folder / "depth").is_dir()


class RedOriginalReader(DatasetReader):
    """The released RED layout (see the module docstring)."""

    layout = "red-original"

    def __init__(self, root: str | Path, split_seed: int = 0) -> None:
        super().__init__(root)
        scenes: dict[str, Path] = {}
        for child in sorted(p for p in self.root.iterdir() if p.is_dir()):
            if _is_red_scene(child):
                scenes[child.name] = child
            else:
                for sub in sorted(p for p in child.iterdir() if p.is_dir() and _is_red_scene(p)):
                    scenes[f"{child.name}/{sub.name}"] = sub
        if not scenes:
            raise DatasetError(f"{self.root} holds no RED scene folders (with RGB/ and depth/)")
        self._dirs = scenes
        self._scene_ids = tuple(scenes)
        self._split_seed = split_seed
        self._names_by_class = {catalog.class_id(n): n for n in catalog.object_names()}
        self._intrinsics = geo.D435.scaled(*self._resolution())

    def _resolution(self, sample: int = 7) -> tuple[int, int]:
        """The image size most of the first depth files share (one odd file does not set
        the resolution of the whole dataset: it is blamed on its own)."""
        shapes: Counter[tuple[int, int]] = Counter()
        for folder in self._dirs.values():
            for path in sorted((folder / "depth").glob("*_depth_*.npy"))[:sample]:
                try:
                    shapes[tuple(self._load_depth_mm(path).shape)] += 1  # type: ignore[index]
                except DatasetError:
                    continue
            if sum(shapes.values()) >= sample:
                break
        if not shapes:
            raise DatasetError(f"{self.root}: no readable depth/*.npy file in any scene")
        return shapes.most_common(1)[0][0]

    @staticmethod
    def _load_depth_mm(path: Path) -> NDArray[np.uint16]:
        try:
            depth = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise DatasetError(f"depth file is missing: {path}") from None
        except (OSError, ValueError) as exc:
            raise DatasetError(f"depth file {path} is corrupt: {exc}") from exc
        if depth.ndim != 2:
            raise DatasetError(f"depth file {path} has shape {depth.shape}, expected 2-D")
        if depth.dtype.kind not in "iu":
            raise DatasetError(
                f"depth file {path} holds {depth.dtype} values; valid: integer millimetres "
                "(uint16, as RED stores depth)"
            )
        if depth.size and (depth.min() < 0 or depth.max() > np.iinfo(np.uint16).max):
            raise DatasetError(
                f"depth file {path} has values in [{depth.min()}, {depth.max()}] mm; "
                "valid: 0..65535 (0 = no return)"
            )
        return depth.astype(np.uint16, copy=False)

    def scene_dir(self, scene_id: str) -> Path:
        self.check_scene(scene_id)
        return self._dirs[scene_id]

    def splits(self) -> dict[str, tuple[str, ...]]:
        from redsim.dataset.generate import make_splits

        return {
            k: tuple(v)
            for k, v in make_splits(
                list(self._scene_ids), self._split_seed, (0.7, 0.15, 0.15)
            ).items()
        }

    def _visibility_json(self, scene_id: str, index: int) -> dict[str, float]:
        path = red_view_paths(self._dirs[scene_id], index)["visibility"]
        data = _read_json(path, "RED visibility file")
        if not isinstance(data, dict):
            raise DatasetError(f"{path} must map object names to visibility")
        valid = set(catalog.object_names())  # the RED classes and user objects
        out = {}
        for name, value in data.items():
            if name not in valid:
                raise DatasetError(
                    f"{path}: unknown object {name!r}; valid: {', '.join(sorted(valid))}"
                )
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise DatasetError(
                    f"{path}: visibility of {name!r} is {value!r}; valid: a number in [0, 1]"
                )
            out[str(name)] = float(value)
        return out

    @functools.lru_cache(maxsize=512)  # noqa: B019
    def scene_info(self, scene_id: str) -> SceneInfo:
        self.check_scene(scene_id)
        names: set[str] = set()
        for v in range(geo.NUM_VIEWPOINTS):
            if red_view_paths(self._dirs[scene_id], v)["visibility"].is_file():
                names.update(self._visibility_json(scene_id, v))
        if not names:
            raise DatasetError(f"scene {scene_id}: no vis_demo.json in any view")
        class_ids = sorted(catalog.spec(n).class_id for n in names)
        return SceneInfo(
            scene_id,
            tuple(class_ids),
            tuple(self._names_by_class[c] for c in class_ids),
            tuple(class_ids),
            None,
        )

    @functools.lru_cache(maxsize=512)  # noqa: B019
    def visibility_table(self, scene_id: str) -> NDArray[np.float64]:
        info = self.scene_info(scene_id)
        table = np.zeros((geo.NUM_VIEWPOINTS, len(info.names)))
        for v in range(geo.NUM_VIEWPOINTS):
            if red_view_paths(self._dirs[scene_id], v)["visibility"].is_file():
                vis = self._visibility_json(scene_id, v)
                table[v] = [vis.get(n, 0.0) for n in info.names]
        return table

    def _view(self, scene_id: str, index: int, images: Images) -> View:
        if images.amodal:
            raise DatasetError("the original RED layout has no amodal masks")
        import cv2

        info = self.scene_info(scene_id)
        paths = red_view_paths(self._dirs[scene_id], int(index))
        vis = self._visibility_json(scene_id, int(index))
        k = self._intrinsics
        rgb_img = depth_img = modal_img = None
        if images.rgb:
            img = cv2.imread(str(paths["rgb"]), cv2.IMREAD_COLOR)
            if img is None:
                raise DatasetError(f"RED RGB image is missing or corrupt: {paths['rgb']}")
            rgb_img = np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        if images.depth:
            depth_img = self._load_depth_mm(paths["depth"]).astype(np.float32) / np.float32(
                geo.DEPTH_SCALE
            )
        if images.modal:
            mask = cv2.imread(str(paths["modal"]), cv2.IMREAD_UNCHANGED)
            if mask is None:
                raise DatasetError(f"RED mask is missing or corrupt: {paths['modal']}")
            if mask.ndim == 3:
                mask = mask[..., 0]
            modal_img = mask.astype(np.uint8)
        for kind, img in (("depth", depth_img), ("modal", modal_img), ("rgb", rgb_img)):
            if img is not None and img.shape[:2] != (k.height, k.width):
                raise DatasetError(
                    f"{paths[kind]}: image is {img.shape[:2]}, the dataset's is {(k.height, k.width)}"
                )
        vp = geo.viewpoint_from_index(int(index))
        return View(
            scene_id=scene_id,
            index=int(index),
            world_T_cam=geo.hemisphere_pose(vp),  # nominal: RED releases no poses
            intrinsics=k,
            instance_ids=info.instance_ids,
            visibility=np.asarray([vis.get(n, 0.0) for n in info.names], dtype=np.float64),
            rgb=rgb_img,
            depth_m=depth_img,
            modal=modal_img,
        )


def open_dataset(root: str | os.PathLike[str]) -> DatasetReader:
    """The right reader for a folder: redsim's format (dataset.json) or the original RED layout."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist")
    if (root / "dataset.json").is_file():
        return RedsimReader(root)
    try:
        return RedOriginalReader(root)
    except DatasetError as exc:
        raise DatasetError(
            f"{root} is not a dataset: no dataset.json (redsim layout) and no RED scene folders ({exc})"
        ) from None
