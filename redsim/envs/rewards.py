"""Actions and the mask-guided reward of the viewpoint MDP (docs/paper.md).

Actions A = {L, R, U, D, grasp}: move 10 degrees along the parallel (L: azimuth
-10, R: azimuth +10; azimuth wraps around) or along the meridian (U: elevation
+10, D: -10, clamped to 30..70 — an invalid move is penalised and does not move),
or stop and grasp. L and R are the camera's left and right as it looks at the
turntable (increasing azimuth moves it to its right).

redsim's indices follow the paper's order; the released code's encoding is
available through :data:`RELEASED_TO_REDSIM` / :data:`REDSIM_TO_RELEASED`:

    action   redsim  released
    L        0       3
    R        1       4
    U        2       1
    D        3       2
    grasp    4       0

Two reward schemes (``EpisodeRules.reward``), both tendency + grasping, with psi the
target's visibility and tendency = psi(s_{t+1}) - psi(s_t):

* ``paper``: grasping = 0.25 if a = grasp and psi > delta, psi - 1.5 if a = grasp and
  psi <= delta, 0 otherwise; delta = 0.9. An episode that reaches the step cap
  without grasping gets nothing more (its return telescopes to psi_end - psi_start).
* ``released`` (the released code): grasping = 0.25 psi if a = grasp and psi > delta;
  -0.5 - (1 - psi) - 0.05 (T - t) if a = grasp and psi <= delta, with T the step cap
  (20) and t the number of actions taken before the grasp (grasping early at a poor
  view costs more); the step that reaches the cap without a grasp earns -1 in place
  of its reward; delta = 0.85.

In both, an invalid move earns the released code's -1 instead (the viewpoint, hence
psi, does not change).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.episode.rules import DEFAULT_DELTA, DEFAULT_MAX_STEPS, REWARDS
from redsim.errors import InvalidValueError, UnknownNameError


class Action(enum.IntEnum):
    LEFT = 0
    RIGHT = 1
    UP = 2
    DOWN = 3
    GRASP = 4


NUM_ACTIONS = len(Action)
GRASP = int(Action.GRASP)
ACTION_NAMES = tuple(a.name for a in Action)
REDSIM_TO_RELEASED = np.array([3, 4, 1, 2, 0], dtype=np.int64)
RELEASED_TO_REDSIM = np.argsort(REDSIM_TO_RELEASED).astype(np.int64)

GRASP_SUCCESS_REWARD = 0.25
GRASP_FAILURE_OFFSET = -1.5
INVALID_MOVE_PENALTY = -1.0
RELEASED_FAILURE_BASE = -0.5
RELEASED_FAILURE_PER_STEP = -0.05
RELEASED_CAP_PENALTY = -1.0

# Grid steps of each action: (d elevation index, d azimuth index).
_D_ELEV = np.array([0, 0, 1, -1, 0], dtype=np.int64)
_D_AZIM = np.array([-1, 1, 0, 0, 0], dtype=np.int64)
N_ELEV, N_AZIM = len(geo.ELEVATIONS_DEG), len(geo.AZIMUTHS_DEG)


def _move_tables() -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    views = np.repeat(np.arange(N_ELEV * N_AZIM, dtype=np.int64), NUM_ACTIONS)
    actions = np.tile(np.arange(NUM_ACTIONS, dtype=np.int64), N_ELEV * N_AZIM)
    e, a = np.divmod(views, N_AZIM)
    e2 = e + _D_ELEV[actions]
    valid = (e2 >= 0) & (e2 < N_ELEV)
    a2 = (a + _D_AZIM[actions]) % N_AZIM
    new = np.where(valid, e2 * N_AZIM + a2, views)
    return new.reshape(-1, NUM_ACTIONS), valid.reshape(-1, NUM_ACTIONS)


_NEXT_VIEW, _VALID_MOVE = _move_tables()
"""(180, 5) tables: the view each action leads to, and whether the move is valid."""


def move(
    views: NDArray[np.integer], actions: NDArray[np.integer]
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Apply actions to grid view indices; returns (new views, valid). Grasp stays put.

    Up and down change the elevation (invalid past 30 or 70 deg: the view stays), left
    and right the azimuth, wrapping around; looked up in tables built once."""
    views = np.asarray(views, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    return _NEXT_VIEW[views, actions], _VALID_MOVE[views, actions]


def grasp_reward(
    psi: NDArray[np.floating] | float,
    delta: float = DEFAULT_DELTA,
    scheme: str = "paper",
    steps_before: NDArray[np.integer] | int = 0,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> NDArray[np.float64]:
    """The grasping term of a grasp at visibility ``psi`` (module docstring).

    ``paper``: 0.25 if psi > delta, else psi - 1.5. ``released``: 0.25 psi if psi > delta,
    else -0.5 - (1 - psi) - 0.05 (max_steps - steps_before)."""
    psi = np.asarray(psi, dtype=np.float64)
    if scheme == "paper":
        return np.where(psi > delta, GRASP_SUCCESS_REWARD, psi + GRASP_FAILURE_OFFSET)
    if scheme != "released":
        raise UnknownNameError("reward", scheme, REWARDS)
    t = np.asarray(steps_before, dtype=np.float64)
    fail = RELEASED_FAILURE_BASE - (1.0 - psi) + RELEASED_FAILURE_PER_STEP * (max_steps - t)
    return np.where(psi > delta, GRASP_SUCCESS_REWARD * psi, fail)


def reward(
    psi_before: NDArray[np.floating] | float,
    psi_after: NDArray[np.floating] | float,
    actions: NDArray[np.integer] | int,
    valid: NDArray[np.bool_] | bool,
    delta: float = DEFAULT_DELTA,
    invalid_penalty: float = INVALID_MOVE_PENALTY,
    *,
    scheme: str = "paper",
    steps_before: NDArray[np.integer] | int = 0,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> NDArray[np.float64]:
    """Tendency + grasping reward; the penalty for an invalid move; with the ``released``
    scheme, -1 for the step that reaches the cap without a grasp.

    ``steps_before``: actions taken before this one (0 at the start view)."""
    before = np.asarray(psi_before, dtype=np.float64)
    after = np.asarray(psi_after, dtype=np.float64)
    actions = np.asarray(actions)
    grasp = actions == GRASP
    tendency = after - before
    g = grasp_reward(before, delta, scheme, steps_before, max_steps)
    r = np.where(np.asarray(valid), tendency + np.where(grasp, g, 0.0), invalid_penalty)
    if scheme == "released":
        capped = (np.asarray(steps_before) + 1 >= max_steps) & ~grasp
        r = np.where(capped, RELEASED_CAP_PENALTY, r)
    return r


def validate_actions(actions: Any, shape: tuple[int, ...]) -> NDArray[np.int64]:
    """``actions`` as int64 of ``shape``, or one clear error.

    Integers (any integer dtype) and integral floats in 0..4 are actions; booleans,
    strings, NaN, fractions and anything out of range are not.
    """
    try:
        arr = np.asarray(actions)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    allowed = f"integers 0..{NUM_ACTIONS - 1}"
    if arr.dtype.kind not in "iuf":
        raise InvalidValueError(f"actions must be {allowed}, got {actions!r}")
    if arr.shape != shape:
        raise InvalidValueError(f"actions must have shape {shape}, got {arr.shape}")
    if arr.dtype.kind == "f" and not (np.all(np.isfinite(arr)) and np.all(arr == np.round(arr))):
        raise InvalidValueError(f"actions must be {allowed}, got {actions!r}")
    if arr.size and (arr.min() < 0 or arr.max() >= NUM_ACTIONS):
        raise InvalidValueError(f"actions must be {allowed}, got {actions!r}")
    return arr.astype(np.int64)


def validate_action(action: Any) -> int:
    """One action as an int (a scalar or an array of one element), or one clear error."""
    if type(action) is int and 0 <= action < NUM_ACTIONS:  # the common case, fast
        return action
    try:
        arr = np.asarray(action)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.size != 1:
        raise InvalidValueError(f"action must be one integer 0..{NUM_ACTIONS - 1}, got {action!r}")
    return int(validate_actions(arr.reshape(()), ())[()])


def neighbour_psi(view: int, psi_at: Callable[[int], float]) -> dict[int, float]:
    """psi after each action from grid ``view`` (``psi_at(view)`` looks it up); NaN for an
    invalid move. The grasp stays put, so its entry is the current psi."""
    new, valid = move(np.full(NUM_ACTIONS, view), np.arange(NUM_ACTIONS))
    return {
        int(a): (float(psi_at(int(v))) if ok else math.nan)
        for a, v, ok in zip(range(NUM_ACTIONS), new, valid, strict=True)
    }
