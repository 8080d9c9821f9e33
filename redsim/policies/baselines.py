"""Baseline viewpoint policies: no learning.

* ``initial``: grasp at once, no viewpoint optimisation (the paper's lower reference);
* ``random``: uniformly random actions (a move or grasp each step);
* ``oracle-greedy``: move to the neighbour with the best true psi, grasp when psi > delta
  or when no neighbour improves on the current view (an upper bound, privileged);
* ``top-down``: climb to elevation 70 deg, then grasp.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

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
        nb = ctx.neighbour_psi()
        row = np.array([[nb.get(a, math.nan) for a in range(NUM_ACTIONS)]], dtype=np.float64)
        return int(greedy_actions(np.array([ctx.psi]), row, self.delta, self.rng)[0])


def greedy_actions(
    psi: NDArray[np.floating],
    neighbour_psi: NDArray[np.floating],
    delta: float,
    rng: np.random.Generator,
) -> NDArray[np.int64]:
    """Oracle-greedy's actions for a batch (the privileged teacher of DAgger, too).

    ``psi`` (n,) the target's true visibility now, ``neighbour_psi`` (n, 5) after each
    action (NaN: an invalid move). Grasp when psi > delta or when no move improves
    psi (a local maximum); else move to the best neighbour, ties broken at random
    (one ``rng.integers`` per moving row, as :class:`OracleGreedyPolicy` draws)."""
    psi = np.asarray(psi, dtype=np.float64)
    moves = np.asarray(neighbour_psi, dtype=np.float64)[:, : int(Action.GRASP)]
    moves = np.where(np.isnan(moves), -np.inf, moves)
    best = moves.max(axis=1)
    out = np.full(len(psi), int(Action.GRASP), dtype=np.int64)
    moving = np.flatnonzero((psi <= delta) & (best > psi))
    if len(moving):
        ties = moves[moving] == best[moving, None]
        counts = ties.sum(axis=1)
        pick = rng.integers(0, counts)  # the k-th tied action in index order
        rank = np.cumsum(ties, axis=1) - 1
        out[moving] = np.argmax(ties & (rank == pick[:, None]), axis=1)
    return out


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
