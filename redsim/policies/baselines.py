"""Baseline viewpoint policies: no learning.

* ``initial``: grasp at once, no viewpoint optimisation (the paper's lower reference);
* ``random``: uniformly random actions (a move or grasp each step);
* ``oracle-greedy``: move to the neighbour with the best true psi, grasp when psi > delta
  or when no neighbour improves on the current view (an upper bound, privileged);
* ``oracle-path``: walk the shortest path of moves to the nearest viewpoint where the
  target's true psi > delta, then grasp (privileged: it reads the whole psi map; an
  upper bound that, unlike oracle-greedy, is not stopped by local maxima);
* ``top-down``: climb to elevation 70 deg, then grasp.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from redsim.envs import rewards
from redsim.envs.rewards import DEFAULT_DELTA, NUM_ACTIONS, Action
from redsim.geometry import ELEVATIONS_DEG
from redsim.policies.base import POLICIES, Observation, PolicyContext, ViewpointPolicy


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
    delta: float | NDArray[np.floating],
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


def greedy_optimal(
    actions: NDArray[np.integer], neighbour_psi: NDArray[np.floating]
) -> NDArray[np.bool_]:
    """(n, 5) every action oracle-greedy counts as optimal where it took ``actions``: the
    grasp alone where it grasps, else every move tied for the best neighbour psi."""
    actions = np.asarray(actions, dtype=np.int64)
    nb = np.asarray(neighbour_psi, dtype=np.float64)[:, : int(Action.GRASP)]
    moves = np.where(np.isnan(nb), -np.inf, nb)
    out = np.zeros((len(actions), NUM_ACTIONS), dtype=bool)
    moving = actions != int(Action.GRASP)
    out[:, : int(Action.GRASP)] = moving[:, None] & (moves == moves.max(axis=1, keepdims=True))
    out[:, int(Action.GRASP)] = ~moving
    return out


UNREACHABLE = np.iinfo(np.int32).max
"""The goal distance of a view from which no view with psi > delta can be reached."""


def goal_distances(
    psi_map: NDArray[np.floating], delta: float | NDArray[np.floating]
) -> NDArray[np.int32]:
    """Moves from every grid view to the nearest view where psi > delta.

    ``psi_map`` (..., 180): the target's true psi at each grid view (NaN: a view the
    scene does not have, which a path cannot enter); leading dimensions are independent
    maps. Returns int32 distances of the same shape, 0 at the goal views and
    :data:`UNREACHABLE` where no goal can be reached (a breadth-first search over the
    move graph, run as a relaxation on all maps at once). ``delta`` may be an array that
    broadcasts against ``psi_map`` (a threshold per map)."""
    psi = np.asarray(psi_map, dtype=np.float64)
    n_views = psi.shape[-1]
    present = ~np.isnan(psi)
    big = np.int64(UNREACHABLE)
    dist = np.where(present & (psi > delta), 0, big)
    views = np.arange(n_views)
    moves = [rewards.move(views, np.full(n_views, a)) for a in range(int(Action.GRASP))]
    for _ in range(n_views):
        best = dist
        for new, valid in moves:
            step = np.where(valid, dist[..., new] + 1, big)
            best = np.minimum(best, step)
        best = np.where(present, np.minimum(best, big), big)
        if np.array_equal(best, dist):
            break
        dist = best
    return dist.astype(np.int32)


def path_actions(
    psi: NDArray[np.floating],
    neighbour_psi: NDArray[np.floating],
    neighbour_distance: NDArray[np.integer],
    delta: float | NDArray[np.floating],
    rng: np.random.Generator,
) -> NDArray[np.int64]:
    """Oracle-path's actions for a batch (a DAgger teacher, too).

    ``psi`` (n,) the true psi now; ``neighbour_psi`` and ``neighbour_distance`` (n, 5)
    the psi and the goal distance (:func:`goal_distances`) after each action (NaN and
    :data:`UNREACHABLE` for an invalid move; the grasp's entry is the current view's).
    Grasp when psi > delta; else take a move with the smallest goal distance, ties
    broken by the higher psi, then at random. Where no neighbour is closer to a goal
    than the current view (no goal can be reached, which happens only without the
    achievable filter, or the map's goal is not one at the psi the context reports)
    it acts as :func:`greedy_actions`."""
    psi = np.asarray(psi, dtype=np.float64)
    nb_psi = np.asarray(neighbour_psi, dtype=np.float64)
    out = greedy_actions(psi, nb_psi, delta, rng)
    all_dist = np.asarray(neighbour_distance, dtype=np.int64)
    dist = all_dist[:, : int(Action.GRASP)]
    best = dist.min(axis=1)
    walking = np.flatnonzero((psi <= delta) & (best < all_dist[:, int(Action.GRASP)]))
    if len(walking):
        move_psi = nb_psi[walking, : int(Action.GRASP)]
        moves = np.where(np.isnan(move_psi), -np.inf, move_psi)
        closest = dist[walking] == best[walking, None]
        top = np.where(closest, moves, -np.inf).max(axis=1)
        ties = closest & (moves == top[:, None])
        pick = rng.integers(0, ties.sum(axis=1))
        rank = np.cumsum(ties, axis=1) - 1
        out[walking] = np.argmax(ties & (rank == pick[:, None]), axis=1)
    return out


def path_optimal(
    psi: NDArray[np.floating],
    neighbour_distance: NDArray[np.integer],
    delta: float | NDArray[np.floating],
) -> NDArray[np.bool_]:
    """(n, 5) every action :func:`path_actions` would count as optimal: the grasp alone
    where psi > delta, else every move with the smallest goal distance (before the
    psi tie-break); rows with no closer neighbour hold only the action taken there."""
    psi = np.asarray(psi, dtype=np.float64)
    all_dist = np.asarray(neighbour_distance, dtype=np.int64)
    moves = all_dist[:, : int(Action.GRASP)]
    best = moves.min(axis=1)
    out = np.zeros((len(psi), NUM_ACTIONS), dtype=bool)
    walking = (psi <= delta) & (best < all_dist[:, int(Action.GRASP)])
    out[:, : int(Action.GRASP)] = walking[:, None] & (moves == best[:, None])
    out[:, int(Action.GRASP)] = psi > delta
    return out


@POLICIES.register
class OraclePathPolicy(ViewpointPolicy):
    """Walk the shortest path to the nearest view with true psi > delta (privileged)."""

    name = "oracle-path"
    uses_privileged_information = True

    def __init__(self, seed: int = 0, delta: float = DEFAULT_DELTA) -> None:
        super().__init__(seed)
        self.delta = delta
        self._dist: NDArray[np.int32] | None = None

    def reset(self, observation: Observation, context: PolicyContext | None = None) -> None:
        super().reset(observation, context)
        self._dist = None

    def act(self, observation: Observation) -> int:
        ctx = self._require_context()
        if ctx.psi > self.delta:
            return int(Action.GRASP)
        psi_map = getattr(ctx, "psi_map", None)
        if psi_map is None:
            from redsim.errors import InvalidValueError

            raise InvalidValueError(
                "policy 'oracle-path' needs a context with psi_map() (the true psi at every view)"
            )
        if self._dist is None:  # one search per episode: the map does not change
            self._dist = goal_distances(psi_map(), self.delta)
        new, valid = rewards.move(np.full(NUM_ACTIONS, ctx.viewpoint.index), np.arange(NUM_ACTIONS))
        dist = np.where(valid, self._dist[new], UNREACHABLE)[None, :]
        nb = ctx.neighbour_psi()
        row = np.array([[nb.get(a, math.nan) for a in range(NUM_ACTIONS)]], dtype=np.float64)
        return int(path_actions(np.array([ctx.psi]), row, dist, self.delta, self.rng)[0])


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
