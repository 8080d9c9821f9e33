"""The rules of one active-grasping episode, and the one chooser that applies them.

An episode of the viewpoint MDP (on a dataset) or of a live trial (the benchmark,
the dm_control suite) starts at a viewpoint of the RED grid, names a target object,
and ends when the policy grasps or after ``max_steps`` moves; it succeeds in the
paper's sense when the grasp is made where the target's visibility psi > delta.
:class:`EpisodeRules` holds those choices, and :func:`choose_episodes` draws the
start view and the target of a batch of episodes from the scenes' visibility
tables; a single trial is a batch of one, so every consumer draws the same way.

Rules (the paper and the released code, see docs/paper.md):

* start: ``uniform`` over the 180 viewpoints (the released code), or ``fixed``;
* target: ``least_visible`` (alias ``least``) at the start view among the candidates
  that are visible there (among all candidates if none is); ``released``: the 1st or
  the 2nd least visible of those, at random (the released code's ``randint(0, 1)``
  over the sorted visibilities); ``uniform`` (alias ``random``) over the candidates;
  or ``fixed`` (one instance id);
* candidates: every object, or with ``achievable_only`` the objects that some
  viewpoint shows with psi > delta (a scene with none keeps all its objects);
* delta 0.9 (paper; the released code uses 0.85) and a cap of 20 steps;
* reward: ``paper`` or ``released`` (see :mod:`redsim.envs.rewards`).

Two named protocols bundle these choices (:func:`protocol_rules`):

* ``paper``: the paper's reward, delta 0.9, the least visible target;
* ``released``: the released code's reward (with its -1 at the step cap), delta
  0.85, the 1st or 2nd least visible target.

Either comes with or without the achievable filter (neither source has it; it is
on by default here, because no viewpoint policy can succeed on the other targets).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.errors import InvalidValueError, UnknownNameError

TARGET_RULES = ("least_visible", "released", "uniform", "fixed")
TARGET_RULE_ALIASES = {"least": "least_visible", "random": "uniform"}
START_RULES = ("uniform", "fixed")
REWARDS = ("paper", "released")
DEFAULT_DELTA = 0.9
"""Visibility above which a grasp counts as a viewpoint success (the paper's delta)."""
DEFAULT_MAX_STEPS = 20
"""The released code's episode cap."""


@dataclasses.dataclass(frozen=True)
class EpisodeRules:
    """Start view, target, delta and step cap of an episode (see the module docstring)."""

    target_rule: str = "least_visible"
    """``least_visible`` (at the start view; alias ``least``), ``released`` (1st or 2nd
    least visible), ``uniform`` (alias ``random``) or ``fixed`` (``target_instance``)."""
    target_instance: int | None = None
    """The target's instance id with ``target_rule = "fixed"``."""
    achievable_only: bool = True
    """Draw targets only among objects that some viewpoint shows with psi > delta (no
    viewpoint policy can succeed on the others). The released code has no such filter;
    set False to reproduce it."""
    start_rule: str = "uniform"
    """``uniform`` over the 180 grid viewpoints or ``fixed`` (``start_view``)."""
    start_view: int | None = None
    """The start's grid index with ``start_rule = "fixed"``."""
    delta: float = DEFAULT_DELTA
    """Visibility above which a grasp succeeds (paper 0.9, released code 0.85)."""
    max_steps: int = DEFAULT_MAX_STEPS
    """Step cap: the episode ends after this many actions."""
    reward: str = "paper"
    """``paper`` or ``released`` (:mod:`redsim.envs.rewards`)."""

    def __post_init__(self) -> None:
        if self.target_rule in TARGET_RULE_ALIASES:
            object.__setattr__(self, "target_rule", TARGET_RULE_ALIASES[self.target_rule])
        if self.reward not in REWARDS:
            raise UnknownNameError("reward", self.reward, REWARDS)
        if self.target_rule not in TARGET_RULES:
            raise UnknownNameError("target rule", self.target_rule, TARGET_RULES)
        if self.start_rule not in START_RULES:
            raise UnknownNameError("start rule", self.start_rule, START_RULES)
        if self.target_rule == "fixed" and self.target_instance is None:
            raise InvalidValueError("target_rule 'fixed' needs target_instance")
        if self.start_rule == "fixed" and (
            self.start_view is None or not 0 <= self.start_view < geo.NUM_VIEWPOINTS
        ):
            raise InvalidValueError(
                f"start_rule 'fixed' needs start_view in 0..{geo.NUM_VIEWPOINTS - 1}"
            )
        if not 0.0 <= self.delta <= 1.0:
            raise InvalidValueError(f"delta {self.delta} must be in [0, 1]")
        if self.max_steps < 1:
            raise InvalidValueError(f"max_steps must be >= 1, got {self.max_steps}")

    def candidates(
        self, visibility: NDArray[np.floating], exists: NDArray[np.bool_]
    ) -> NDArray[np.bool_]:
        """(..., I) target candidates of scenes with (..., 180, I) visibility tables."""
        if not self.achievable_only:
            return exists
        achievable = exists & (visibility.max(axis=-2) > self.delta)
        return np.where(achievable.any(axis=-1, keepdims=True), achievable, exists)


def choose_episodes(
    rules: EpisodeRules,
    visibility: NDArray[np.floating],
    instance_ids: NDArray[np.integer],
    rng: np.random.Generator,
    *,
    present: NDArray[np.bool_] | None = None,
    candidates: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start views and target columns of ``n`` episodes.

    Args:
      visibility: (n, 180, I) psi of each object of each episode's scene at every
        viewpoint (columns past a scene's objects are padding).
      instance_ids: (n, I) instance id of each column, 0 for padding.
      rng: draws the starts (n integers), then one tie-break number per column (and
        with the ``released`` target rule one coin per episode).
      present: (n, 180) viewpoints that exist in the data (missing views of an
        incomplete dataset scene are never a start); all when None.
      candidates: (n, I) precomputed :meth:`EpisodeRules.candidates`.

    Returns:
      (starts (n,), target columns (n,)); the target's instance id is
      ``instance_ids[arange(n), columns]``.
    """
    visibility = np.asarray(visibility)
    instance_ids = np.asarray(instance_ids)
    n = len(instance_ids)
    if rules.start_rule == "fixed":
        starts = np.full(n, rules.start_view, dtype=np.int64)
    else:
        starts = _draw_starts(rng, n, present)
    rows = np.arange(n)
    if rules.target_rule == "fixed":
        cols = np.argmax(instance_ids == rules.target_instance, axis=1)
        if not np.all(instance_ids[rows, cols] == rules.target_instance):
            raise InvalidValueError(
                f"target instance {rules.target_instance} is not in every scene"
            )
        return starts, cols.astype(np.int64)
    pool = candidates if candidates is not None else rules.candidates(visibility, instance_ids > 0)
    psi0 = visibility[rows, starts]  # (n, I)
    tie = rng.random(psi0.shape)
    if rules.target_rule == "uniform":
        key = np.where(pool, tie, np.inf)
        return starts, np.argmin(key, axis=1).astype(np.int64)
    # least visible among the visible candidates; if none is visible, among all
    visible = pool & (psi0 > 0)
    pool = np.where(visible.any(axis=1, keepdims=True), visible, pool)
    key = np.where(pool, psi0 + 1e-9 * tie, np.inf)
    if rules.target_rule == "least_visible":
        return starts, np.argmin(key, axis=1).astype(np.int64)
    # released: the 1st or the 2nd least visible, at random (the 1st when it is alone)
    order = np.argsort(key, axis=1, kind="stable")
    second = rng.integers(0, 2, size=n).astype(bool) & (pool.sum(axis=1) > 1)
    return starts, order[rows, second.astype(np.int64)].astype(np.int64)


PROTOCOLS: dict[str, dict[str, object]] = {
    "paper": {"reward": "paper", "delta": 0.9, "target_rule": "least_visible"},
    "released": {"reward": "released", "delta": 0.85, "target_rule": "released"},
}
"""The named protocols (module docstring); each is a set of :class:`EpisodeRules` fields."""


DRAWN_TARGET_RULES = ("least", "released", "random")
"""The target rules that draw a target in any scene (``fixed`` names one instance id,
which differs from scene to scene): those a protocol's target rule may be replaced by."""


def protocol_rules(
    name: str,
    *,
    achievable_only: bool = True,
    target_rule: str | None = None,
    **overrides: object,
) -> EpisodeRules:
    """The :class:`EpisodeRules` of a named protocol (``paper`` or ``released``).

    ``target_rule`` (one of :data:`DRAWN_TARGET_RULES`, or its full name) replaces the
    protocol's and keeps its reward and delta, to tell the target rule's effect apart;
    other ``overrides`` are :class:`EpisodeRules` fields."""
    if name not in PROTOCOLS:
        raise UnknownNameError("protocol", name, tuple(PROTOCOLS))
    if target_rule is not None:
        full = TARGET_RULE_ALIASES.get(target_rule, target_rule)
        if full not in {TARGET_RULE_ALIASES.get(r, r) for r in DRAWN_TARGET_RULES}:
            raise UnknownNameError("target rule", target_rule, DRAWN_TARGET_RULES)
        overrides["target_rule"] = full
    fields = {**PROTOCOLS[name], "achievable_only": achievable_only, **overrides}
    return EpisodeRules(**fields)  # type: ignore[arg-type]


def _draw_starts(
    rng: np.random.Generator, n: int, present: NDArray[np.bool_] | None
) -> NDArray[np.int64]:
    """Uniform grid viewpoints, redrawn where a view is missing from the data."""
    starts = rng.integers(0, geo.NUM_VIEWPOINTS, size=n)
    if present is None:
        return starts
    present = np.asarray(present, dtype=bool)
    if not present.any(axis=1).all():
        empty = np.flatnonzero(~present.any(axis=1)).tolist()
        raise InvalidValueError(f"episodes {empty} are in scenes without any usable view")
    bad = ~present[np.arange(n), starts]
    while bad.any():  # incomplete scenes only; every scene has a view, so this ends
        starts[bad] = rng.integers(0, geo.NUM_VIEWPOINTS, size=int(bad.sum()))
        bad = ~present[np.arange(n), starts]
    return starts


def choose_episode(
    rules: EpisodeRules,
    visibility: NDArray[np.floating],
    instance_ids: NDArray[np.integer] | Sequence[int],
    rng: np.random.Generator,
) -> tuple[int, int]:
    """(start view, target column) of one episode: :func:`choose_episodes` on a batch of one.

    ``visibility`` is the scene's (180, I) table, ``instance_ids`` its I instance ids.
    """
    starts, cols = choose_episodes(
        rules, np.asarray(visibility)[None], np.asarray(instance_ids)[None], rng
    )
    return int(starts[0]), int(cols[0])
