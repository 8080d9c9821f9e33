"""Name -> factory registries in dm_control's style (planners, policies, detectors, ...).

    PLANNERS = Registry("planner")

    @PLANNERS.register("gpd")
    def _make_gpd(**kwargs) -> GraspPlanner: ...

    planner = PLANNERS.make("gpd", num_samples=500)

An unknown name raises :class:`~redsim.errors.UnknownNameError` listing the valid ones.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

from redsim.errors import InvalidValueError, UnknownNameError

T = TypeVar("T")


class Registry(Generic[T]):
    """Factories registered under unique names."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._factories: dict[str, Callable[..., T]] = {}

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """Decorator: register ``factory`` under ``name``."""

        def decorator(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._factories:
                raise InvalidValueError(f"{self.kind} {name!r} is already registered")
            self._factories[name] = factory
            return factory

        return decorator

    def make(self, name: str, **kwargs: Any) -> T:
        """Build the ``name`` entry with keyword arguments."""
        return self.factory(name)(**kwargs)

    def factory(self, name: str) -> Callable[..., T]:
        try:
            return self._factories[name]
        except KeyError:
            raise UnknownNameError(self.kind, name, self._factories) from None

    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self._factories))

    def __contains__(self, name: object) -> bool:
        return name in self._factories

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())
