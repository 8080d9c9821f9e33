"""Pictures of views for people: RGB | depth | modal | amodal panels."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from redsim.errors import InvalidValueError
from redsim.view import View


def instance_palette(n: int) -> NDArray[np.uint8]:
    """(n + 1, 3) RGB colours: black background, then well-separated hues."""
    colours = np.zeros((n + 1, 3), dtype=np.uint8)
    for i in range(1, n + 1):
        hue = int((i * 0.618033988749895 % 1.0) * 179)
        hsv = np.array([[[hue, 200, 255]]], dtype=np.uint8)
        colours[i] = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return colours


def colorize_depth(depth_m: NDArray[np.floating], max_m: float | None = None) -> NDArray[np.uint8]:
    """Turbo-coloured depth (near = red, far = blue); black where there is no return."""
    valid = depth_m > 0
    if not valid.any():
        return np.zeros((*depth_m.shape, 3), dtype=np.uint8)
    lo = float(depth_m[valid].min())
    # the far table would otherwise take the whole range: show 0.5 m beyond the nearest point
    hi = (
        float(max_m)
        if max_m is not None
        else min(float(np.percentile(depth_m[valid], 99)), lo + 0.5)
    )
    scaled = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
    img = cv2.applyColorMap((255 - scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    img[~valid] = 0
    return np.asarray(img, dtype=np.uint8)


def view_panels(view: View, labels: dict[int, str] | None = None) -> NDArray[np.uint8]:
    """One RGB image: colour | depth | modal instance mask | amodal outlines with psi."""
    if view.rgb is None or view.depth_m is None or view.modal is None or view.amodal is None:
        raise InvalidValueError(
            "view_panels needs a view rendered with rgb, depth, modal and amodal"
        )
    n = max(view.instance_ids, default=0)
    palette = instance_palette(n)
    modal_img = palette[view.modal]
    amodal_img = (view.rgb.astype(np.float32) * 0.45).astype(np.uint8)
    psi = view.need("visibility")
    scale = view.rgb.shape[0] / 480.0
    for row, inst in enumerate(view.instance_ids):
        mask = view.amodal[row].astype(np.uint8)
        if not mask.any():
            continue
        colour = tuple(int(c) for c in palette[inst])
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(amodal_img, contours, -1, colour, max(1, round(2 * scale)))
        ys, xs = np.nonzero(mask)
        name = (labels or {}).get(inst, str(inst))
        text = f"{name} {psi[row]:.2f}"
        org = (int(xs.min()), max(int(ys.min()) - 4, 10))
        cv2.putText(
            amodal_img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, colour, 1, cv2.LINE_AA
        )
    panels = [view.rgb, colorize_depth(view.depth_m), modal_img, amodal_img]
    return np.concatenate(panels, axis=1)


def caption(img: NDArray[np.uint8], text: str) -> NDArray[np.uint8]:
    """Write ``text`` in the top-left corner of ``img`` (in place; returned), dark on a
    white outline so it reads on any background."""
    for colour, width in (((255, 255, 255), 3), ((20, 20, 20), 1)):
        cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, width, cv2.LINE_AA)
    return img


def save_png(path: str | Path, rgb: NDArray[np.uint8]) -> Path:
    """Write an RGB image as PNG (creates the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise InvalidValueError(f"could not write image {path}")
    return path
