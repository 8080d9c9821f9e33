"""Where a trial's views come from: a dataset on disk, or live renders with a cache.

Both give the same :class:`~redsim.view.View` for a grid viewpoint of the scene
(turntable at angle 0, robot hidden, as in the dataset): depth, the ground-truth
instance mask (for the oracle detector and for psi), psi of every object, and the
camera pose; RGB when a detector needs it. A source holds resources (a live one an
EGL context): use it in a ``with`` block.
"""

from __future__ import annotations

import abc
import time
from typing import Any, TypeVar

from redsim import geometry as geo
from redsim.scene import Scene
from redsim.view import View

_S = TypeVar("_S", bound="ViewSource")


class ViewSource(abc.ABC):
    """Views of one scene, cached by grid index."""

    kind: str = "views"

    def __init__(self, scene: Scene, *, rgb: bool = False) -> None:
        self.scene = scene
        self.want_rgb = rgb
        self._cache: dict[int, View] = {}
        self.seconds = 0.0
        """Wall time spent producing views (rendering or reading)."""

    def view(self, index: int) -> View:
        if index not in self._cache:
            t0 = time.perf_counter()
            self._cache[index] = self._produce(index)
            self.seconds += time.perf_counter() - t0
        return self._cache[index]

    def psi(self, index: int, instance_id: int) -> float:
        return self.view(index).psi(instance_id)

    @abc.abstractmethod
    def _produce(self, index: int) -> View: ...

    def close(self) -> None:
        self._cache.clear()

    def __enter__(self: _S) -> _S:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LiveViewSource(ViewSource):
    """Renders each requested grid view of the scene once (EGL, robot hidden)."""

    kind = "live"

    def __init__(
        self,
        scene: Scene,
        height: int = 480,
        width: int = 640,
        *,
        rgb: bool = False,
        randomize: tuple[int, int] | None = None,
    ) -> None:
        """``randomize``: ``(seed, slot)`` turns domain randomisation on, the scene's look
        drawn from them and each view's from ``(seed, slot, view)``."""
        super().__init__(scene, rgb=rgb)
        from redsim import render
        from redsim.randomization import ON, scene_rng
        from redsim.scene import build_model

        self._randomize = randomize
        self._sm = build_model(scene, with_robot=False, textured=randomize is not None)
        self._data = self._sm.make_data()
        self._renderer = render.SceneRenderer(
            self._sm, height, width, randomization=ON if randomize is not None else None
        )
        if randomize is not None:
            self._renderer.randomize_scene(scene_rng(*randomize))

    def _produce(self, index: int) -> View:
        from redsim.randomization import view_rng

        view = self._renderer.render_viewpoint(
            self._data,
            geo.viewpoint_from_index(index),
            rgb=self.want_rgb,
            depth=True,
            modal=True,
            amodal=True,
            rng=None if self._randomize is None else view_rng(*self._randomize, index),
        )
        view.index = index
        return view

    def close(self) -> None:
        super().close()
        self._renderer.close()


class DatasetViewSource(ViewSource):
    """Reads the views of one scene of a redsim-layout dataset."""

    kind = "dataset"

    def __init__(self, reader: Any, scene_id: str, *, rgb: bool = False) -> None:
        info = reader.scene_info(scene_id)
        if info.scene is None:
            from redsim.errors import DatasetError

            raise DatasetError(
                f"{reader.root} ({reader.layout}) cannot rebuild scene {scene_id} in MuJoCo"
            )
        super().__init__(info.scene, rgb=rgb)
        self.reader = reader
        self.scene_id = scene_id

    def _produce(self, index: int) -> View:
        return self.reader.view(self.scene_id, index, rgb=self.want_rgb, depth=True, modal=True)
