"""Name -> class registries in dm_control's style: policies, planners, detectors.

    PLANNERS = Registry("planner", builtins=("redsim.grasping.gpd", ...))

    @PLANNERS.register
    class GPDPlanner:
        name = "gpd"
        ...

    planner = PLANNERS.make("gpd", num_samples=500)

A registered class names itself (its ``name`` class attribute), so the name a user
types, the name in a trial record and the class's own ``name`` cannot drift apart.
The modules that hold the built-in entries are imported once, on the first lookup.
An unknown name raises :class:`~redsim.errors.UnknownNameError` listing the valid ones.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

from redsim.errors import InvalidValueError, UnknownNameError

T = TypeVar("T")
C = TypeVar("C", bound=type)


class Registry(Generic[T]):
    """Classes registered under the unique names they carry."""

    def __init__(self, kind: str, builtins: tuple[str, ...] = ()) -> None:
        self.kind = kind
        self._builtins = builtins
        self._loaded = not builtins
        self._classes: dict[str, Callable[..., T]] = {}

    def register(self, cls: C) -> C:
        """Class decorator: register ``cls`` under ``cls.name``."""
        name = getattr(cls, "name", None)
        if not isinstance(name, str) or not name:
            raise InvalidValueError(f"a registered {self.kind} class needs a `name` string")
        if name in self._classes and self._classes[name] is not cls:
            raise InvalidValueError(f"{self.kind} {name!r} is already registered")
        self._classes[name] = cls
        return cls

    def _load_builtins(self) -> None:
        if not self._loaded:
            self._loaded = True  # before importing: the modules register into this registry
            for module in self._builtins:
                importlib.import_module(module)

    def make(self, name: str, **kwargs: Any) -> T:
        """Build the ``name`` entry with keyword arguments."""
        return self.factory(name)(**kwargs)

    def factory(self, name: str) -> Callable[..., T]:
        """The class registered as ``name``."""
        self._load_builtins()
        try:
            return self._classes[name]
        except KeyError:
            raise UnknownNameError(self.kind, name, self.names()) from None

    def names(self) -> tuple[str, ...]:
        self._load_builtins()
        return tuple(sorted(self._classes))

    def __contains__(self, name: object) -> bool:
        self._load_builtins()
        return name in self._classes

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())
