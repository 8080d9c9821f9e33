"""Baseline viewpoint policies: no learning.

* ``initial``: grasp at once, no viewpoint optimisation (the paper's lower reference);
* ``random``: uniformly random actions (a move or grasp each step);
* ``oracle-greedy``: move to the neighbour with the best true psi, grasp when psi > delta
  or when no neighbour improves on the current view (an upper bound, privileged);
* ``top-down``: climb to elevation 70 deg, then grasp.
"""

from __future__ import annotations

import math

from redsim.envs.rewards import DEFAULT_DELTA, NUM_ACTIONS, Action
from redsim.geometry import ELEVATIONS_DEG
from redsim.policies.base import POLICIES, Observation, ViewpointPolicy


@POLICIES.register
class InitialPolicy(ViewpointPolicy):
    """Grasp from the start viewpoint."""

    name = "initial"

    def act(self, observation: Observation) -> int:
        return int(Action.GRASP)


@POLICIES.register
class RandomPolicy(ViewpointPolicy):
    """A uniformly random action each step (the grasp included)."""

    name = "random"

    def act(self, observation: Observation) -> int:
        return int(self.rng.integers(0, NUM_ACTIONS))


@POLICIES.register
class OracleGreedyPolicy(ViewpointPolicy):
    """Hill-climb the true visibility of the target; an upper bound for learned policies."""

    name = "oracle-greedy"
    uses_privileged_information = True

    def __init__(self, seed: int = 0, delta: float = DEFAULT_DELTA) -> None:
        super().__init__(seed)
        self.delta = delta

    def act(self, observation: Observation) -> int:
        ctx = self._require_context()
        if ctx.psi > self.delta:
            return int(Action.GRASP)
        moves = {
            a: p for a, p in ctx.neighbour_psi().items() if a != Action.GRASP and not math.isnan(p)
        }
        best = max(moves.values(), default=-1.0)
        if best <= ctx.psi:
            return int(Action.GRASP)  # a local maximum: no move helps
        ties = sorted(a for a, p in moves.items() if p == best)
        return int(ties[int(self.rng.integers(0, len(ties)))])


@POLICIES.register
class TopDownPolicy(ViewpointPolicy):
    """Go to the highest elevation (70 deg), then grasp."""

    name = "top-down"
    uses_privileged_information = True  # reads the current elevation from the context

    def act(self, observation: Observation) -> int:
        ctx = self._require_context()
        if ctx.viewpoint.elevation_deg < max(ELEVATIONS_DEG):
            return int(Action.UP)
        return int(Action.GRASP)
