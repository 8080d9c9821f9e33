"""Videos of trials: what the policy looked at, then the grasp as the robot made it.

A :class:`TrialRecorder` collects frames of one trial, two panels side by side:

* while the policy looks around: the view it saw (RGB when rendered, else depth in
  grey) with the detector's target mask tinted, beside the map of the 180 viewpoints
  (5 elevations x 36 azimuths) coloured by the target's psi, the visited path drawn
  and the current view ringed;
* during the grasp: the wrist camera beside an outside camera, ``fps`` frames per
  simulated second, from the physics as it runs (rendering reads the state and
  changes nothing: records are the same with and without a video).

:meth:`TrialRecorder.write_mp4` encodes H.264 with the ffmpeg that ``imageio-ffmpeg``
ships; :meth:`TrialRecorder.write_frames` saves PNGs. ``redsim bench --video
failures|all`` and ``redsim replay`` use it.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.errors import InvalidValueError, RedsimError

VIDEO_MODES = ("none", "failures", "all")
OUTSIDE_VIEW = geo.Viewpoint(elevation_deg=40.0, azimuth_deg=320.0)
"""Where the outside camera looks from, in the turntable's frame when the grasp starts
(then fixed in the world while the turntable turns), far enough to see the arm."""
OUTSIDE_RADIUS_M = 1.45


def _label(img: NDArray[np.uint8], text: str) -> None:
    """White text on a dark strip along the top edge."""
    cv2.rectangle(img, (0, 0), (img.shape[1], 22), (0, 0, 0), -1)
    cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)


def _fit(img: NDArray[np.uint8], height: int, width: int) -> NDArray[np.uint8]:
    if img.shape[:2] == (height, width):
        return img
    return np.asarray(cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA), np.uint8)


class TrialRecorder:
    """Frames of one trial (see the module doc); ``height`` x ``width`` per panel."""

    def __init__(self, height: int = 240, width: int = 320, fps: int = 20) -> None:
        if height <= 0 or width <= 0 or height * 4 != width * 3 or height % 2 or width % 2:
            raise InvalidValueError(
                f"video panels {height}x{width}: even sizes with the 3:4 aspect (240x320)"
            )
        if not 1 <= fps <= 60:
            raise InvalidValueError(f"video fps {fps} must be in 1..60")
        self.height, self.width, self.fps = height, width, fps
        self.frames: list[NDArray[np.uint8]] = []
        self._physics: Any = None
        self._renderer: Any = None
        self._every = 1
        self._count = 0

    # ------------------------------------------------------------------ looking

    def add_view(
        self,
        view: Any,
        mask: NDArray[np.bool_],
        visited: list[int],
        psi_table: NDArray[np.float64] | None,
        caption: str,
        seconds: float = 0.5,
    ) -> None:
        """Hold the view the policy saw for ``seconds``, beside the viewpoint map."""
        if view.rgb is not None:
            img = np.array(view.rgb, dtype=np.uint8)
        else:
            depth = view.need("depth_m")
            valid = depth > 0
            grey = np.zeros(depth.shape, dtype=np.uint8)
            if valid.any():
                lo, hi = float(depth[valid].min()), float(depth[valid].max())
                grey[valid] = (230 - 200 * (depth[valid] - lo) / max(hi - lo, 1e-6)).astype(
                    np.uint8
                )
            img = np.asarray(
                cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_BONE), cv2.COLOR_BGR2RGB),
                dtype=np.uint8,
            )
            img[~valid] = 0
        m = np.asarray(mask, dtype=bool)
        img[m] = (0.5 * img[m] + 0.5 * np.array([255, 60, 40])).astype(np.uint8)
        left = _fit(img, self.height, self.width)
        _label(left, caption)
        right = self._view_map(visited, psi_table)
        frame = np.concatenate([left, right], axis=1)
        self.frames.extend([frame] * max(1, round(seconds * self.fps)))

    def _view_map(self, visited: list[int], psi: NDArray[np.float64] | None) -> NDArray[np.uint8]:
        h, w = self.height, self.width
        out = np.full((h, w, 3), 30, dtype=np.uint8)
        ne, na = len(geo.ELEVATIONS_DEG), len(geo.AZIMUTHS_DEG)
        top, cell_w = 40, w / na
        cell_h = (h - top - 30) / ne
        for v in range(geo.NUM_VIEWPOINTS):
            e, a = divmod(v, na)
            p = float(psi[v]) if psi is not None else 0.0
            colour = (int(255 * (1 - p)), int(60 + 195 * p), 60)
            y0 = int(top + (ne - 1 - e) * cell_h)  # high elevations at the top
            x0 = int(a * cell_w)
            cv2.rectangle(out, (x0, y0), (int(x0 + cell_w) - 1, int(y0 + cell_h) - 1), colour, -1)

        def centre(v: int) -> tuple[int, int]:
            e, a = divmod(v, na)
            return (int((a + 0.5) * cell_w), int(top + (ne - 1 - e + 0.5) * cell_h))

        for a, b in itertools.pairwise(visited):
            cv2.line(out, centre(a), centre(b), (255, 255, 255), 1, cv2.LINE_AA)
        if visited:
            cv2.circle(out, centre(visited[0]), 4, (200, 200, 200), 1, cv2.LINE_AA)
            cv2.circle(out, centre(visited[-1]), 6, (255, 255, 0), 2, cv2.LINE_AA)
        _label(out, "viewpoints: psi of the target (green = 1)")
        cv2.putText(
            out, "elev 70", (2, top + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (220, 220, 220), 1
        )
        cv2.putText(out, "elev 30 / azimuth 0..350", (2, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (220, 220, 220), 1)  # fmt: skip
        return out

    # ------------------------------------------------------------------ the grasp

    def attach(self, physics: Any) -> None:
        """Record ``physics`` (a :class:`~redsim.control.physics.ScenePhysics`) as it steps."""
        from redsim import render

        self.detach()
        self._physics = physics
        self._renderer = render.SceneRenderer(
            physics.scene_model, self.height, self.width, hide_robot=False
        )
        self._every = max(1, round(1.0 / (self.fps * physics.timestep_s)))
        self._count = 0
        from redsim.render import viewpoint_pose

        self._outside = viewpoint_pose(
            physics.scene_model.turntable_pose(physics.data), OUTSIDE_VIEW, OUTSIDE_RADIUS_M
        )
        physics.step_observer = self._on_step
        self._on_step(physics, force=True)

    def detach(self) -> None:
        if self._physics is not None:
            self._physics.step_observer = None
            self._physics = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _on_step(self, physics: Any, force: bool = False) -> None:
        self._count += 1
        if not force and self._count % self._every:
            return
        from redsim.assets import robot

        r, d = self._renderer, physics.data
        wrist = r.render_rgb(d, robot.WRIST_CAMERA)
        r.set_view_pose(d, self._outside)
        outside = r.render_rgb(d)
        _label(wrist, f"wrist camera  t = {physics.time_s:5.2f} s")
        _label(outside, f"gripper {physics.gripper_width() * 1000:4.0f} mm")
        self.frames.append(np.concatenate([wrist, outside], axis=1))

    def add_caption_frames(self, text: str, seconds: float = 1.0) -> None:
        """Hold the last frame with ``text`` written on it (the outcome)."""
        if not self.frames:
            return
        last = self.frames[-1].copy()
        cv2.rectangle(last, (0, self.height - 28), (last.shape[1], self.height), (0, 0, 0), -1)
        cv2.putText(last, text, (8, self.height - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
        self.frames.extend([last] * max(1, round(seconds * self.fps)))

    # ------------------------------------------------------------------ files

    def write_mp4(self, path: str | Path) -> Path:
        """Encode the frames (H.264, yuv420p) atomically to ``path``."""
        if not self.frames:
            raise RedsimError("no frames to write")
        try:
            import imageio_ffmpeg
        except ImportError:
            raise RedsimError("videos need imageio-ffmpeg: pip install imageio-ffmpeg") from None
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.mp4")
        h, w = self.frames[0].shape[:2]
        writer = imageio_ffmpeg.write_frames(
            str(tmp), (w, h), fps=self.fps, codec="libx264", pix_fmt_out="yuv420p",
            macro_block_size=2, quality=7, ffmpeg_log_level="error",
        )  # fmt: skip
        writer.send(None)
        for frame in self.frames:
            writer.send(np.ascontiguousarray(frame))
        writer.close()
        tmp.replace(path)
        return path

    def write_frames(self, folder: str | Path, every: int = 1) -> list[Path]:
        """Save every ``every``-th frame as ``frame_NNNNN.png`` in ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("frame_*.png"):  # a folder holds one trial's frames
            old.unlink()
        out = []
        for k in range(0, len(self.frames), max(1, every)):
            p = folder / f"frame_{k:05d}.png"
            cv2.imwrite(str(p), cv2.cvtColor(self.frames[k], cv2.COLOR_RGB2BGR))
            out.append(p)
        return out

    @property
    def seconds(self) -> float:
        return len(self.frames) / self.fps


def video_name(key: str) -> str:
    """The file name of a trial's video: its key with ``/`` as ``__``."""
    return key.replace("/", "__") + ".mp4"


def grid_psi(table: NDArray[np.float64], column: int) -> NDArray[np.float64]:
    """The target's column of a (180, N) visibility table (NaN as 0)."""
    col = np.asarray(table[:, column], dtype=np.float64)
    return np.where(np.isfinite(col), col, 0.0)


__all__ = ["VIDEO_MODES", "TrialRecorder", "grid_psi", "video_name"]
