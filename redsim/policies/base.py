"""The viewpoint policy interface, its registry, and the context baselines may read.

A policy sees observations (the dict of :class:`redsim.envs.ViewpointEnv`:
``points`` and, if enabled, ``depth`` and ``mask``) and returns a redsim action
index (:class:`redsim.envs.Action`: L R U D GRASP = 0..4). ``reset`` starts an
episode. Reference baselines that need privileged information (the true psi of
the neighbouring viewpoints, the current viewpoint) read it from the
:class:`PolicyContext` they are given; learned policies must not.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.registry import Registry

Observation = Mapping[str, NDArray[Any]]


@runtime_checkable
class PolicyContext(Protocol):
    """What an environment exposes to reference policies (ViewpointEnv and the live suite)."""

    @property
    def viewpoint(self) -> geo.Viewpoint: ...

    @property
    def psi(self) -> float: ...

    def neighbour_psi(self) -> dict[int, float]:
        """True psi after each redsim action from the current viewpoint (NaN: invalid move)."""
        ...

    def psi_map(self) -> NDArray[np.float64]:
        """The target's true psi at every grid viewpoint, (180,) (NaN: a view the scene
        does not have); read by ``oracle-path``."""
        ...


class ViewpointPolicy(abc.ABC):
    """A viewpoint policy: ``reset(obs, context)`` then ``act(obs)`` until it returns GRASP."""

    name: ClassVar[str] = "policy"
    uses_privileged_information: ClassVar[bool] = False

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.context: PolicyContext | None = None

    def reset(self, observation: Observation, context: PolicyContext | None = None) -> None:
        """Start an episode; ``context`` is required by privileged baselines."""
        self.context = context

    @abc.abstractmethod
    def act(self, observation: Observation) -> int:
        """The next action (redsim encoding)."""

    def _require_context(self) -> PolicyContext:
        if self.context is None:
            from redsim.errors import InvalidValueError

            raise InvalidValueError(
                f"policy {self.name!r} needs the environment context in reset(obs, context)"
            )
        return self.context


POLICIES: Registry[ViewpointPolicy] = Registry(
    "policy",
    builtins=("redsim.policies.baselines", "redsim.policies.learned", "redsim.policies.info_gain"),
)


def make_policy(name: str, **kwargs: Any) -> ViewpointPolicy:
    """Build a registered policy by name (``initial``, ``random``, ``oracle-greedy``, ...)."""
    return POLICIES.make(name, **kwargs)


def policy_names() -> tuple[str, ...]:
    """The registered policies (built-ins included)."""
    return POLICIES.names()
