"""Occlusion order from amodal masks and per-object depth (RED's occlusion order).

Where two amodal masks overlap, the object whose own surface is nearer to the
camera (its amodal z-depth, rendered alone) occludes the other there. The pairwise
relations give a back-to-front order: painting the amodal masks in that order
reproduces the modal mask ("occlusion is reproduced by stacking masks in that
order", docs/paper.md), exactly when the relations have no cycle.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclasses.dataclass(frozen=True)
class Occlusion:
    """Pairwise occlusions and a back-to-front stacking order of one view."""

    pairs: tuple[tuple[int, int, int], ...]
    """(front instance, back instance, overlapping amodal pixels) for every overlapping pair."""
    order: tuple[int, ...]
    """Instance ids back to front (paint amodal masks in this order)."""

    def to_dict(self) -> dict[str, Any]:
        return {"back_to_front": list(self.order), "pairs": [list(p) for p in self.pairs]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Occlusion:
        return cls(
            pairs=tuple((int(a), int(b), int(c)) for a, b, c in data["pairs"]),
            order=tuple(int(i) for i in data["back_to_front"]),
        )


def occlusion_from_depth(
    amodal: NDArray[np.bool_], amodal_depth_m: NDArray[np.floating], instance_ids: Sequence[int]
) -> Occlusion:
    """Occlusion relations and order from (N, H, W) amodal masks and their depths."""
    ids = list(instance_ids)
    n = len(ids)
    flat = amodal.reshape(n, -1)
    depth = amodal_depth_m.reshape(n, -1)
    pairs: list[tuple[int, int, int]] = []
    behind: dict[int, set[int]] = {i: set() for i in ids}  # i -> objects i occludes
    rows = [np.flatnonzero(flat[k]) for k in range(n)]
    for a in range(n):
        if rows[a].size == 0:
            continue
        for b in range(a + 1, n):
            if rows[b].size == 0:
                continue
            overlap = np.intersect1d(rows[a], rows[b], assume_unique=True)
            if overlap.size == 0:
                continue
            diff = float(np.median(depth[a, overlap] - depth[b, overlap]))
            front, back = (ids[a], ids[b]) if diff < 0 else (ids[b], ids[a])
            pairs.append((front, back, int(overlap.size)))
            behind[front].add(back)
    far = {
        ids[k]: (float(np.median(depth[k, rows[k]])) if rows[k].size else np.inf) for k in range(n)
    }
    return Occlusion(pairs=tuple(sorted(pairs)), order=_back_to_front(ids, behind, far))


def _back_to_front(
    ids: list[int], behind: dict[int, set[int]], far: dict[int, float]
) -> tuple[int, ...]:
    """Paint an object once everything it occludes is painted; farthest first, cycles broken by depth."""
    remaining = set(ids)
    order: list[int] = []
    while remaining:
        ready = [i for i in remaining if not (behind[i] & remaining)]
        pool = ready or list(remaining)  # a cycle: fall back to the farthest object
        pick = max(pool, key=lambda i: (far[i], -i))
        order.append(pick)
        remaining.remove(pick)
    return tuple(order)


def paint(
    amodal: NDArray[np.bool_], instance_ids: Sequence[int], order: Sequence[int]
) -> NDArray[np.uint8]:
    """Stack amodal masks back to front: the modal mask the order implies."""
    out = np.zeros(amodal.shape[1:], dtype=np.uint8)
    row_of = {iid: r for r, iid in enumerate(instance_ids)}
    for iid in order:
        out[amodal[row_of[iid]]] = iid
    return out
