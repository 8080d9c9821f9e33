"""Task specs (``tasks/*.toml``): load, validate, list.

A task names its scenes (seed and count, or a dataset split), the objects and how
many per scene, the episode rules (:class:`~redsim.episode.rules.EpisodeRules`:
target and start rules, delta, step cap) and the success criteria. The benchmark
and the dm_control suite read the same specs. Unknown keys and bad values are one
clear error naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from pathlib import Path
from typing import Any

from redsim import paths
from redsim.assets import catalog
from redsim.episode.rules import EpisodeRules
from redsim.errors import RedsimError, UnknownNameError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


TASK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
MAX_LIFT_M = 0.15
"""The executor lifts the tcp 15 cm: a higher success height could never be reached."""
MAX_HOLD_S = 60.0
"""Longest hold a task may ask for [s]."""


class TaskSpecError(RedsimError, ValueError):
    """A task spec file with an unknown key or a bad value."""


@dataclasses.dataclass(frozen=True)
class SceneSpec:
    seed: int = 0
    """Scene i is sampled from SeedSequence([seed, i])."""
    count: int = 100
    """Distinct scenes; trial i uses scene i % count."""
    split: str = "test"
    """Dataset split used when a dataset is given."""
    objects: tuple[str, ...] = ()
    """Object classes to draw from (empty: every object of the catalog, the 17 RED ones and
    any added with `redsim assets add`)."""
    num_objects: tuple[int, int] = (3, 8)
    """Inclusive range of objects per scene."""
    cycle_objects: bool = False
    """Scene i holds objects[i % len(objects)] alone (single-object tasks)."""
    layout: str = "drop"
    """How objects are placed: ``drop`` (RED-like clutter), ``packed`` or ``pile``
    (:data:`redsim.scene.sampling.LAYOUTS`)."""
    randomize: bool = False
    """Domain randomisation of the live renders (:mod:`redsim.randomization`: lights,
    object colours, table textures, camera noise, D435-like depth); trial i's look is
    drawn from ``(seed, i)``. Views read from a dataset are as the dataset holds them."""


@dataclasses.dataclass(frozen=True)
class SuccessSpec:
    """The scoring protocol of a physical grasp (docs/protocol.md)."""

    lift_height_m: float = 0.10
    """The target must rise at least this far above its start [m] ..."""
    hold_s: float = 2.0
    """... and stay that high for this long in the air [s]."""
    shake: bool = False
    """Shake the wrist during the hold."""
    abort_force_n: float = 20.0
    """Before closing, a robot contact with a non-target object above this normal force is
    a protective stop (``collision_before_grasp``); lighter ones are recorded [N]."""
    passengers_fail: bool = False
    """Objects lifted together with the target fail the grasp (``wrong_object``); by
    default they are recorded as passengers."""
    protective_stops: bool = True
    """Stop at a collision before the close (False: record the contacts and go on, for
    analyses that re-judge one run under several stop thresholds)."""
    legacy_judging: bool = False
    """The judging of the first protocol: the close judged at the first slow sample,
    the lift at the end of the hold only, a one-finger touch of the target not a slip,
    and world contacts aborting only above 1 N like objects (for before/after rows)."""


GRASP_CLOUDS = ("view", "fused")
"""What the grasp planner sees (:class:`GraspSpec`)."""


@dataclasses.dataclass(frozen=True)
class GraspSpec:
    """What the grasp planner is given."""

    cloud: str = "view"
    """``view``: the grasp view's cloud alone (the paper's pipeline: GPD plans from where
    the camera stopped); ``fused``: every distinct view the policy saw in the episode,
    fused into the grasp view's frame (each point's target flag from its own view's
    mask), as a next-best-view system that integrates its views would plan."""

    def __post_init__(self) -> None:
        if self.cloud not in GRASP_CLOUDS:
            raise RedsimError(f"grasp.cloud {self.cloud!r}; valid: {', '.join(GRASP_CLOUDS)}")


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    description: str
    scenes: SceneSpec
    episode: EpisodeRules
    success: SuccessSpec
    source: str = ""
    """The file it was loaded from."""
    grasp: GraspSpec = GraspSpec()

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        if self.grasp == GraspSpec():  # runs recorded before [grasp] existed still resume
            del out["grasp"]
        return out

    @property
    def object_names(self) -> tuple[str, ...]:
        return self.scenes.objects or catalog.object_names()

    def with_objects(self, names: tuple[str, ...] | list[str]) -> TaskSpec:
        """This task drawing from ``names`` instead (``redsim bench --objects``): each name
        must be in the catalog; the objects per scene are capped at ``len(names)``."""
        names = tuple(str(n) for n in names)
        if not names:
            raise TaskSpecError("--objects: give at least one object name")
        if len(set(names)) != len(names):
            raise TaskSpecError(f"--objects: names must be distinct, got {list(names)}")
        for n in names:
            catalog.spec(n)  # UnknownNameError listing the catalog's names
        lo, hi = self.scenes.num_objects
        k = len(names)
        scenes = dataclasses.replace(
            self.scenes, objects=names, num_objects=(min(lo, k), min(hi, k))
        )
        return dataclasses.replace(self, scenes=scenes)


_SECTIONS: dict[str, type] = {
    "scenes": SceneSpec,
    "episode": EpisodeRules,
    "success": SuccessSpec,
    "grasp": GraspSpec,
}


def _convert(cls: type, raw: dict[str, Any], where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in fields:
            raise TaskSpecError(f"{where}: unknown key {key!r}; valid: {', '.join(fields)}")
        default = fields[key].default
        if key == "objects":
            if value == "all":
                value = ()
            elif not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
                raise TaskSpecError(f'{where}.objects: must be "all" or a list of object names')
            else:
                for name in value:
                    try:
                        catalog.spec(name)
                    except UnknownNameError as exc:
                        raise TaskSpecError(f"{where}.objects: {exc}") from None
                value = tuple(value)
        elif key == "num_objects":
            if not (
                isinstance(value, list)
                and len(value) == 2
                and all(isinstance(v, int) for v in value)
            ):
                raise TaskSpecError(f"{where}.num_objects: must be [min, max], got {value!r}")
            n_all = len(catalog.object_names())
            if not 1 <= value[0] <= value[1] <= n_all:
                raise TaskSpecError(
                    f"{where}.num_objects: need 1 <= min <= max <= {n_all}, got {value}"
                )
            value = (value[0], value[1])
        elif key == "layout":
            from redsim.scene.sampling import LAYOUTS

            if value not in LAYOUTS:
                raise TaskSpecError(f"{where}.layout: {value!r}; valid: {', '.join(LAYOUTS)}")
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise TaskSpecError(f"{where}.{key}: must be true or false, got {value!r}")
        elif isinstance(default, int) or key in ("start_view", "target_instance"):
            if not isinstance(value, int) or isinstance(value, bool):
                raise TaskSpecError(f"{where}.{key}: must be an integer, got {value!r}")
        elif isinstance(default, float):
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise TaskSpecError(f"{where}.{key}: must be a number, got {value!r}")
            value = float(value)
        elif isinstance(default, str) and not isinstance(value, str):
            raise TaskSpecError(f"{where}.{key}: must be a string, got {value!r}")
        values[key] = value
    try:
        return cls(**values)
    except RedsimError as exc:
        raise TaskSpecError(f"{where}: {exc}") from None


def parse_task(data: dict[str, Any], source: str) -> TaskSpec:
    """Validate a parsed TOML document."""
    top = {"name", "description", *_SECTIONS}
    for key in data:
        if key not in top:
            raise TaskSpecError(f"{source}: unknown key {key!r}; valid: {', '.join(sorted(top))}")
    name = data.get("name")
    if not isinstance(name, str) or not TASK_NAME.fullmatch(name):
        raise TaskSpecError(
            f"{source}: 'name' must be letters, digits, '_' or '-' (it names files), got {name!r}"
        )
    sections = {}
    for key, cls in _SECTIONS.items():
        raw = data.get(key, {})
        if not isinstance(raw, dict):
            raise TaskSpecError(f"{source}: [{key}] must be a table")
        sections[key] = _convert(cls, raw, f"{source}: {key}")
    ep: EpisodeRules = sections["episode"]
    sc: SceneSpec = sections["scenes"]
    su: SuccessSpec = sections["success"]
    if ep.target_rule == "fixed":  # instance ids differ from scene to scene
        raise TaskSpecError(
            f"{source}: episode.target_rule {ep.target_rule!r}; valid: least_visible, released, uniform"
        )
    if sc.objects and not sc.cycle_objects and sc.num_objects[1] > len(sc.objects):
        raise TaskSpecError(
            f"{source}: scenes.num_objects {list(sc.num_objects)} asks for more objects than "
            f"scenes.objects names ({len(sc.objects)}); valid: a maximum of at most {len(sc.objects)}"
        )
    if sc.count < 1 or sc.seed < 0:
        raise TaskSpecError(f"{source}: scenes.count must be >= 1 and scenes.seed >= 0")
    if sc.split not in ("train", "val", "test", "all"):
        raise TaskSpecError(f"{source}: scenes.split {sc.split!r}; valid: train, val, test, all")
    if not (math.isfinite(su.lift_height_m) and 0 < su.lift_height_m <= MAX_LIFT_M):
        raise TaskSpecError(
            f"{source}: success.lift_height_m must be in (0, {MAX_LIFT_M}] m, got {su.lift_height_m}"
        )
    if not (math.isfinite(su.hold_s) and 0 <= su.hold_s <= MAX_HOLD_S):
        raise TaskSpecError(
            f"{source}: success.hold_s must be in [0, {MAX_HOLD_S}] s, got {su.hold_s}"
        )
    if not (math.isfinite(su.abort_force_n) and su.abort_force_n > 0):
        raise TaskSpecError(
            f"{source}: success.abort_force_n must be a positive force [N], got {su.abort_force_n}"
        )
    return TaskSpec(
        name=name,
        description=str(data.get("description", "")),
        scenes=sc,
        episode=ep,
        success=su,
        source=source,
        grasp=sections["grasp"],
    )


def task_names() -> tuple[str, ...]:
    """The task specs shipped in ``tasks/``."""
    return tuple(sorted(p.stem for p in paths.tasks_dir().glob("*.toml")))


def load_task(name_or_path: str | Path) -> TaskSpec:
    """A shipped task by name (``red_clutter``) or a spec file by path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = paths.tasks_dir() / f"{name_or_path}.toml"
        if not path.is_file():
            raise UnknownNameError("task", str(name_or_path), task_names())
    if not path.is_file():
        raise TaskSpecError(f"task spec {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TaskSpecError(f"{path}: not valid TOML ({exc})") from exc
    return parse_task(data, str(path))


__all__ = [
    "GRASP_CLOUDS",
    "GraspSpec",
    "SceneSpec",
    "SuccessSpec",
    "TaskSpec",
    "TaskSpecError",
    "load_task",
    "task_names",
]
