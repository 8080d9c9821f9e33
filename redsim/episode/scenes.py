"""The scene of a live trial and its visibility table, sampled once and cached.

Trial ``i`` of a task uses scene slot ``i % scenes.count``; a slot's objects and
their settled layout depend only on the task's scene seed and the slot, so every
policy, detector and planner meets the same clutter, in any process. The episode
chooser needs psi of every object at all 180 viewpoints: for live scenes it comes
from a 120 x 160 render pass over the grid (modal and amodal masks only). Both are
computed once and kept in the shared cache (:mod:`redsim.cache`), named by the
scene's seed and object list, with the oracle's feasibility answer for each target.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim import io
from redsim.episode.tasks import TaskSpec
from redsim.errors import RedsimError
from redsim.scene import Scene
from redsim.scene.sampling import LAYOUTS, sample_scene_with_retries

TABLE_RESOLUTION = (120, 160)
"""Rows x columns of the renders behind a live scene's visibility table."""


def trial_seed(task: TaskSpec, index: int) -> int:
    """Seed of trial ``index``'s start view and target (shared by all policies)."""
    return int(np.random.SeedSequence([task.scenes.seed, 0x7121A1, index]).generate_state(1)[0])


def scene_seed(task: TaskSpec, index: int) -> int:
    """Seed of the scene of trial ``index`` (its slot's)."""
    return int(
        np.random.SeedSequence([task.scenes.seed, index % task.scenes.count]).generate_state(1)[0]
    )


def scene_objects(task: TaskSpec, index: int) -> list[str]:
    """The object classes of trial ``index``'s scene, in catalog order."""
    names = task.object_names
    slot = index % task.scenes.count
    if task.scenes.cycle_objects:
        return [names[slot % len(names)]]
    lo, hi = task.scenes.num_objects
    rng = np.random.default_rng(scene_seed(task, index))
    n = int(rng.integers(lo, hi + 1))
    return [
        names[i] for i in sorted(rng.choice(len(names), size=min(n, len(names)), replace=False))
    ]


def scene_key(task: TaskSpec, index: int) -> str:
    """The cache name of trial ``index``'s scene: a hash of its seed and object list
    (all that its sampling depends on besides the code and the assets)."""
    ident: dict[str, object] = {
        "seed": scene_seed(task, index),
        "objects": scene_objects(task, index),
    }
    if task.scenes.layout != "drop":  # (drop scenes keep the names they always had)
        ident["layout"] = task.scenes.layout
    return io.sha256(io.dumps_json(ident).encode())[:20]


def trial_scene(
    task: TaskSpec, index: int, cache_dir: Path | None
) -> tuple[Scene, NDArray[np.float64]]:
    """The sampled scene of trial ``index`` and its (180, N) visibility table.

    With ``cache_dir`` (see :func:`redsim.cache.scene_cache_dir`) the pair is read from,
    or written to, one JSON file named by :func:`scene_key`; a damaged entry, or one
    that does not hold this seed and these objects, is rebuilt.
    """
    seed, names = scene_seed(task, index), scene_objects(task, index)
    path = cache_dir / f"scene_{scene_key(task, index)}.json" if cache_dir is not None else None
    if path is not None and path.is_file():
        try:
            data = json.loads(path.read_text())
            scene = Scene.from_dict(data["scene"])
            table = np.asarray(data["visibility"], dtype=np.float64)
            if (
                data["seed"] == seed
                and data["objects"] == names
                and data["resolution"] == list(TABLE_RESOLUTION)
                and table.shape == (geo.NUM_VIEWPOINTS, len(scene.objects))
            ):
                return scene, table
        except (ValueError, KeyError, TypeError, RedsimError):
            pass  # rebuild a damaged cache entry
    scene = sample_scene_with_retries(seed, names=names, config=LAYOUTS[task.scenes.layout])
    table = visibility_table(scene)
    if path is not None:
        io.atomic_write_json(
            path,
            {
                "seed": seed,
                "objects": names,
                "scene": scene.to_dict(),
                "visibility": table.tolist(),
                "resolution": list(TABLE_RESOLUTION),
            },
        )
    return scene, table


def visibility_table(
    scene: Scene, resolution: tuple[int, int] = TABLE_RESOLUTION
) -> NDArray[np.float64]:
    """psi of every object at every grid viewpoint, rendered at a low resolution."""
    from redsim import render
    from redsim.scene import build_model

    sm = build_model(scene, with_robot=False)
    data = sm.make_data()
    table = np.zeros((geo.NUM_VIEWPOINTS, len(scene.objects)))
    with render.SceneRenderer(sm, *resolution) as r:
        for v in range(geo.NUM_VIEWPOINTS):
            view = r.render_viewpoint(data, geo.viewpoint_from_index(v), rgb=False, depth=False)
            table[v] = view.need("visibility")
    return table


def target_feasible(
    task: TaskSpec, index: int, scene: Scene, target: int, cache_dir: Path | None
) -> bool:
    """:func:`redsim.episode.grasp.oracle_can_grasp` for trial ``index``'s scene and
    ``target``, cached beside the scene (one small file per scene and instance)."""
    from redsim.episode.grasp import oracle_can_grasp

    path = (
        cache_dir / f"scene_{scene_key(task, index)}_grasp_{int(target)}.json"
        if cache_dir is not None
        else None
    )
    if path is not None and path.is_file():
        try:
            data = json.loads(path.read_text())
            if data["instance"] == int(target) and isinstance(data["oracle_grasp"], bool):
                return data["oracle_grasp"]
        except (ValueError, KeyError, TypeError):
            pass  # rebuild a damaged entry
    feasible = oracle_can_grasp(scene, target)
    if path is not None:
        io.atomic_write_json(path, {"oracle_grasp": feasible, "instance": int(target)})
    return feasible
