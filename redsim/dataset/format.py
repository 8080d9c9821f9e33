"""The redsim RED format (version 1): layout and encodings.

::

    DIR/
      dataset.json                 manifest, written once (format, generator config, commit,
                                   intrinsics, viewpoint grid, object catalog, splits)
      scenes/scene_0000/
        scene.json                 redsim.scene.Scene: rebuilds the MuJoCo scene
        views/000_rgb.jpg          RGB, JPEG quality 95 (OpenCV/libjpeg, 4:2:0 chroma)
        views/000_depth.png        z-depth, uint16 PNG, millimetres, 0 = no return
        views/000_modal.png        visible instance id per pixel, uint8 PNG, 0 = background
        views/000_amodal.png       every object's amodal mask, bit-packed: a uint8 PNG of
                                   shape (N * H, ceil(W / 8)), row block i is instance i + 1,
                                   bits big-endian along each row (numpy.packbits)
        views/000.json             the view's record, written last: viewpoint, world_T_cam,
                                   visibility and pixel counts, occlusion, file sizes and sha256
        ...                        views 000..179, index = elevation_index * 36 + azimuth_index
        complete.json              written when all 180 views exist: their visibility table
                                   and the sha256 of every view record
      cache/                       derived, memory-mapped arrays (redsim.envs.simulator); deletable

A view counts only once its ``NNN.json`` exists: it is renamed into place after the
image files, and readers check the files against its sizes (and ``verify``
against its checksums).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from redsim.errors import InvalidValueError
from redsim.geometry import DEPTH_SCALE

FORMAT_NAME = "redsim-red"
FORMAT_VERSION = 1
JPEG_QUALITY = 95
PNG_COMPRESSION = 3
ENCODINGS = {
    "rgb": f"JPEG quality {JPEG_QUALITY} (OpenCV libjpeg, 4:2:0 chroma subsampling), sRGB",
    "depth": "uint16 PNG, z-depth in millimetres (scale 1000), 0 = no return",
    "modal": "uint8 PNG, visible instance id per pixel, 0 = background",
    "amodal": "uint8 PNG (N*H, ceil(W/8)) of numpy.packbits(masks, axis=-1), big-endian bits",
}
VIEW_FILES = ("rgb", "depth", "modal", "amodal")
_EXT = {"rgb": "jpg", "depth": "png", "modal": "png", "amodal": "png"}


def scene_id(index: int) -> str:
    return f"scene_{index:04d}"


def scene_dir(root: Path, sid: str) -> Path:
    return Path(root) / "scenes" / sid


def view_filename(view: int, kind: str) -> str:
    """``NNN.json`` for the record, ``NNN_<kind>.<ext>`` for the images."""
    return f"{view:03d}.json" if kind == "json" else f"{view:03d}_{kind}.{_EXT[kind]}"


def view_file(root: Path, sid: str, view: int, kind: str) -> Path:
    return scene_dir(root, sid) / "views" / view_filename(view, kind)


def _png(image: NDArray[Any]) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise InvalidValueError("PNG encoding failed")
    return buf.tobytes()


def _decode(payload: bytes, flags: int, what: str) -> NDArray[Any]:
    image = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), flags)
    if image is None:
        raise InvalidValueError(f"cannot decode {what}")
    return image


def encode_rgb(rgb: NDArray[np.uint8], quality: int = JPEG_QUALITY) -> bytes:
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise InvalidValueError("JPEG encoding failed")
    return buf.tobytes()


def decode_rgb(payload: bytes) -> NDArray[np.uint8]:
    return np.asarray(
        cv2.cvtColor(_decode(payload, cv2.IMREAD_COLOR, "RGB JPEG"), cv2.COLOR_BGR2RGB),
        dtype=np.uint8,
    )


def depth_to_mm(depth_m: NDArray[np.floating]) -> NDArray[np.uint16]:
    """Round metres to uint16 millimetres; no return and anything beyond 65.535 m become 0."""
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * DEPTH_SCALE)
    mm[~np.isfinite(mm) | (mm < 0) | (mm > np.iinfo(np.uint16).max)] = 0
    return mm.astype(np.uint16)


def encode_depth(depth_m: NDArray[np.floating]) -> bytes:
    return _png(depth_to_mm(depth_m))


def _decode_plane(payload: bytes, dtype: type[np.generic], what: str) -> NDArray[Any]:
    """A single-channel PNG of ``dtype``, or an error naming ``what``."""
    img = _decode(payload, cv2.IMREAD_UNCHANGED, what)
    if img.dtype != dtype or img.ndim != 2:
        raise InvalidValueError(
            f"{what} must be single-channel {np.dtype(dtype).name}, got {img.dtype} {img.shape}"
        )
    return img


def decode_depth_mm(payload: bytes) -> NDArray[np.uint16]:
    return _decode_plane(payload, np.uint16, "depth PNG")


def decode_depth(payload: bytes) -> NDArray[np.float32]:
    return decode_depth_mm(payload).astype(np.float32) / np.float32(DEPTH_SCALE)


def encode_modal(modal: NDArray[np.uint8]) -> bytes:
    return _png(np.asarray(modal, dtype=np.uint8))


def decode_modal(payload: bytes) -> NDArray[np.uint8]:
    return _decode_plane(payload, np.uint8, "modal PNG")


def encode_amodal(masks: NDArray[np.bool_]) -> bytes:
    """Bit-pack (N, H, W) masks into one PNG; N = 0 gives an empty (H, ceil(W/8)) image."""
    n, h, w = masks.shape
    if n == 0:
        return _png(np.zeros((h, (w + 7) // 8), dtype=np.uint8))
    return _png(np.packbits(masks, axis=-1).reshape(n * h, -1))


def decode_amodal(payload: bytes, n: int, height: int, width: int) -> NDArray[np.bool_]:
    if n == 0:
        return np.zeros((0, height, width), dtype=bool)
    img = _decode(payload, cv2.IMREAD_UNCHANGED, "amodal PNG")
    if img.shape != (n * height, (width + 7) // 8):
        raise InvalidValueError(
            f"amodal PNG has shape {img.shape}, expected {(n * height, (width + 7) // 8)} for {n} objects"
        )
    bits = np.unpackbits(
        np.asarray(img, dtype=np.uint8).reshape(n, height, -1), axis=-1, count=width
    )
    return bits.astype(bool)
