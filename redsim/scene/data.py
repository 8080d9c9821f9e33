"""The serialisable description of a clutter scene and its JSON.

A :class:`Scene` is which object classes, their instance ids (1..N) and their
settled poses in the frame of the turntable top (``turntable_top`` site at
turntable angle 0, z up). It is all that is needed to rebuild the identical MuJoCo
model (:mod:`redsim.scene.compose`); datasets store it as ``scene.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

from redsim.assets import catalog
from redsim.errors import InvalidValueError, SceneError, UnknownNameError
from redsim.io import atomic_write_text

SCENE_FORMAT_VERSION = 1
MIN_OBJECTS, MAX_OBJECTS = 3, 8  # RED: 3 to 8 objects per scene


@dataclasses.dataclass(frozen=True)
class PlacedObject:
    """One object instance of a scene."""

    instance_id: int
    """1..N, the value of the object's pixels in the modal mask."""
    name: str
    """Object class name (see redsim.assets.catalog)."""
    class_id: int
    """RED class id of ``name``."""
    pos: tuple[float, float, float]
    """Position of the body origin in the turntable-top frame [m]."""
    quat: tuple[float, float, float, float]
    """Orientation in the turntable-top frame (wxyz)."""

    @property
    def body_name(self) -> str:
        return f"obj{self.instance_id}_{self.name}"

    @property
    def prefix(self) -> str:
        return f"obj{self.instance_id}_"


@dataclasses.dataclass(frozen=True)
class Scene:
    """A serialisable clutter scene (JSON via :meth:`to_dict` / :meth:`save`)."""

    objects: tuple[PlacedObject, ...]
    seed: int | None = None
    """The seed it was sampled from, if any."""
    info: dict[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    """How it was made (attempts, settle time); not part of the scene's identity."""

    def __post_init__(self) -> None:
        ids = [o.instance_id for o in self.objects]
        if ids != list(range(1, len(ids) + 1)):
            raise InvalidValueError(f"instance ids must be 1..N in order, got {ids}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": SCENE_FORMAT_VERSION,
            "seed": self.seed,
            "frame": "turntable_top at turntable angle 0; positions [m], quaternions wxyz",
            "objects": [
                {
                    "instance_id": o.instance_id,
                    "name": o.name,
                    "class_id": o.class_id,
                    "pos": list(o.pos),
                    "quat": list(o.quat),
                }
                for o in self.objects
            ],
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "scene") -> Scene:
        try:
            version = data["format_version"]
            if version != SCENE_FORMAT_VERSION:
                raise InvalidValueError(
                    f"{source}: scene format_version {version!r} is not supported; valid: {SCENE_FORMAT_VERSION}"
                )
            objects = []
            for entry in data["objects"]:
                name = str(entry["name"])
                spec = catalog.spec(name)
                pos = tuple(float(x) for x in entry["pos"])
                quat = tuple(float(x) for x in entry["quat"])
                if len(pos) != 3 or len(quat) != 4 or not all(map(math.isfinite, pos + quat)):
                    raise InvalidValueError(
                        f"{source}: object {name!r} needs a finite pos[3] and quat[4]"
                    )
                norm = math.sqrt(sum(q * q for q in quat))
                if abs(norm - 1.0) > 1e-3:
                    raise InvalidValueError(
                        f"{source}: object {name!r} has a quaternion of norm {norm:.4g}; "
                        "valid: a unit quaternion (w, x, y, z)"
                    )
                if int(entry.get("class_id", spec.class_id)) != spec.class_id:
                    raise InvalidValueError(
                        f"{source}: object {name!r} has class_id {entry['class_id']}, expected {spec.class_id}"
                    )
                objects.append(
                    PlacedObject(int(entry["instance_id"]), name, spec.class_id, pos, quat)  # type: ignore[arg-type]
                )
            if not objects:
                raise InvalidValueError(f"{source}: a scene needs at least one object")
            seed = data.get("seed")
            return cls(
                tuple(objects), None if seed is None else int(seed), dict(data.get("info", {}))
            )
        except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as exc:
            if isinstance(exc, UnknownNameError | InvalidValueError):
                raise
            raise InvalidValueError(
                f"{source}: not a valid scene description ({type(exc).__name__}: {exc})"
            ) from exc

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=False) + "\n"

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the scene as JSON atomically (temp file, then rename)."""
        return atomic_write_text(Path(path), self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Scene:
        path = Path(path)
        if not path.is_file():
            raise SceneError(f"scene file {path} does not exist")
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SceneError(f"scene file {path} is not valid JSON: {exc}") from exc
        return cls.from_dict(data, source=str(path))
