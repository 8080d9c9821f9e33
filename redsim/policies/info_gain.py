"""``info-gain``: a next-best-view baseline that fuses the views into an occupancy grid.

In the style of active_grasp (Breyer et al., 2022): the policy keeps a voxel map of
the workspace, fused from every view it has seen, and moves toward the view that
would reveal the most unknown space around the target.

* **Map.** Voxels of ``voxel_m`` (1 cm) over the turntable's workspace, in the frame
  of the hemisphere centre (the turntable top): unknown, free or occupied, plus a
  target flag. Each observed point (camera-frame xyz and the target flag) is placed
  with the camera pose of its viewpoint; the voxels its ray crosses become free
  unless already occupied, and its end voxel becomes occupied (and target).
* **Target region.** The box around the target's occupied voxels, grown by
  ``margin_m`` sideways and upward and down to the table: what is unknown there
  may be hidden target.
* **Gain of a view.** The number of unknown voxels of the region that a camera at
  that viewpoint sees along a free line of sight (a ray from the camera centre to
  the voxel that meets no occupied voxel on the way), by ray marching at 3/4 of a
  voxel from where the ray enters the map.
* **Step.** The candidates are the grid views within ``radius`` moves; the policy
  takes one move toward the best (elevation first when both differ).
* **Stop.** Grasp when the target's psi > delta (read from the context: privileged,
  as for ``oracle-greedy``), or when the best gain is below ``min_gain`` voxels.
  ``info-gain-blind`` has no psi: it grasps when the best gain is below ``min_gain``
  or not above ``here_ratio`` (1.5) times the gain of the current view. The map has
  holes (the points are a sparse sample of each view), so some unknown voxels stay
  in sight from anywhere and an absolute threshold alone never stops it; a move
  must reveal clearly more than staying.
  Its camera pose is the one thing both variants read from the context (a robot
  knows where its camera is).

The map's cost is reported by :attr:`InfoGainPolicy.seconds` (wall seconds spent in
``act``, summed over the episode).
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.envs.rewards import DEFAULT_DELTA, Action
from redsim.errors import InvalidValueError
from redsim.policies.base import POLICIES, Observation, PolicyContext, ViewpointPolicy

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
STOPS = ("psi-or-gain", "gain")
# camera centres of the 180 grid views in the hemisphere-centre frame
_CENTRES = np.array([geo.hemisphere_pose(vp)[:3, 3] for vp in geo.grid_viewpoints()])
_POSES = np.stack([geo.hemisphere_pose(vp) for vp in geo.grid_viewpoints()])
_N_AZ = len(geo.AZIMUTHS_DEG)


class InfoGainPolicy(ViewpointPolicy):
    """Next-best view by occupancy-grid information gain (module docstring)."""

    name: ClassVar[str] = "info-gain"
    uses_privileged_information: ClassVar[bool] = True  # the psi > delta stop
    stop: ClassVar[str] = "psi-or-gain"
    default_here_ratio: ClassVar[float] = 0.0

    def __init__(
        self,
        seed: int = 0,
        delta: float = DEFAULT_DELTA,
        voxel_m: float = 0.01,
        extent_m: tuple[float, float, float] = (0.36, 0.36, 0.24),
        margin_m: float = 0.03,
        radius: int = 2,
        min_gain: int = 8,
        max_rays: int = 400,
        here_ratio: float | None = None,
    ) -> None:
        super().__init__(seed)
        if not (voxel_m > 0 and margin_m >= 0 and radius >= 1 and min_gain >= 0):
            raise InvalidValueError(
                "info-gain needs voxel_m > 0, margin_m >= 0, radius >= 1 and min_gain >= 0"
            )
        self.delta, self.voxel, self.margin = float(delta), float(voxel_m), float(margin_m)
        self.radius, self.min_gain, self.max_rays = int(radius), int(min_gain), int(max_rays)
        self.here_ratio = float(self.default_here_ratio if here_ratio is None else here_ratio)
        ex, ey, ez = extent_m
        self.origin = np.array([-ex / 2, -ey / 2, -0.02])
        self.shape = tuple(math.ceil(e / voxel_m) for e in (ex, ey, ez + 0.02))
        self.seconds = 0.0
        self.steps = 0
        self._clear()

    def _clear(self) -> None:
        self.state = np.zeros(self.shape, dtype=np.int8)
        self.target = np.zeros(self.shape, dtype=bool)

    def reset(self, observation: Observation, context: PolicyContext | None = None) -> None:
        super().reset(observation, context)
        self._clear()
        self.seconds, self.steps = 0.0, 0

    # ------------------------------------------------------------------ map

    def _voxels(self, points: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        idx = np.floor((points - self.origin) / self.voxel).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=-1)
        return idx, inside

    def _march(
        self, eye: NDArray[np.float64], ends: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Voxels of samples along the rays from ``eye`` to each of ``ends`` (M, 3), from
        where a ray enters the map to one voxel short of its end, every ``0.75 voxel``:
        (M, S, 3) voxel indices and an (M, S) mask of the samples that count."""
        d = ends - eye
        length = np.linalg.norm(d, axis=1)
        d = d / np.maximum(length, 1e-9)[:, None]
        lo, hi = self.origin, self.origin + np.array(self.shape) * self.voxel
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo, t_hi = (lo - eye) / d, (hi - eye) / d
        enter = np.nan_to_num(np.minimum(t_lo, t_hi), nan=-np.inf).max(axis=1)
        start = np.clip(enter, 0.0, None)
        stop = length - self.voxel
        step = 0.75 * self.voxel
        n = max(1, math.ceil(float(np.max(stop - start, initial=0.0)) / step) + 1)
        t = start[:, None] + np.arange(n)[None, :] * step
        samples = eye + d[:, None, :] * t[..., None]
        idx, inside = self._voxels(samples)
        return idx, inside & (t < stop[:, None])

    def integrate(self, points_cam: NDArray[np.floating], world_T_cam: NDArray[np.float64]) -> None:
        """Fuse one view's flagged points (camera frame) seen from ``world_T_cam``."""
        pts = np.asarray(points_cam, dtype=np.float64)
        pts = pts[pts[:, 2] > 0]
        if not len(pts):
            return
        ends = geo.transform_points(world_T_cam, pts[:, :3])
        idx, ok = self._march(world_T_cam[:3, 3], ends)
        idx = idx[ok]
        free = self.state[idx[:, 0], idx[:, 1], idx[:, 2]] == UNKNOWN
        f = idx[free]
        self.state[f[:, 0], f[:, 1], f[:, 2]] = FREE
        end_idx, end_in = self._voxels(ends)
        e = end_idx[end_in]
        self.state[e[:, 0], e[:, 1], e[:, 2]] = OCCUPIED
        on = pts[end_in, 3] > 0
        self.target[e[on, 0], e[on, 1], e[on, 2]] = True

    def region(self) -> NDArray[np.int64]:
        """(K, 3) unknown voxels of the target region (empty when no target is mapped)."""
        hit = np.argwhere(self.target)
        if not len(hit):
            return np.zeros((0, 3), dtype=np.int64)
        pad = math.ceil(self.margin / self.voxel)
        lo = np.maximum(hit.min(0) - pad, 0)
        hi = np.minimum(hit.max(0) + pad + 1, np.array(self.shape))
        lo[2] = 0  # down to the table
        box = self.state[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        return np.argwhere(box == UNKNOWN) + lo

    def gains(self, views: NDArray[np.int64]) -> NDArray[np.float64]:
        """Unknown region voxels each grid view in ``views`` would see (free line of sight);
        a region larger than ``max_rays`` voxels is subsampled (seeded) and the count
        scaled back up."""
        region = self.region()
        if not len(region):
            return np.zeros(len(views))
        scale = 1.0
        if len(region) > self.max_rays:
            scale = len(region) / self.max_rays
            region = region[self.rng.choice(len(region), self.max_rays, replace=False)]
        centres = (region + 0.5) * self.voxel + self.origin  # (K, 3)
        occupied = (self.state == OCCUPIED).ravel()
        strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1])
        out = np.zeros(len(views))
        for i, v in enumerate(views):
            idx, ok = self._march(_CENTRES[v], centres)
            flat = np.where(ok, idx @ strides, 0)
            hit = occupied[flat] & ok
            out[i] = scale * float((~hit.any(axis=1)).sum())
        return out

    # ------------------------------------------------------------------ acting

    def act(self, observation: Observation) -> int:
        t0 = time.perf_counter()
        try:
            return self._act(observation)
        finally:
            self.seconds += time.perf_counter() - t0
            self.steps += 1

    def _act(self, observation: Observation) -> int:
        ctx = self._require_context()
        vp = ctx.viewpoint
        here = geo.viewpoint_index(vp.elevation_deg, vp.azimuth_deg)
        self.integrate(np.asarray(observation["points"]), _POSES[here])
        if self.stop == "psi-or-gain" and ctx.psi > self.delta:
            return int(Action.GRASP)
        cands = _neighbourhood(here, self.radius)
        g = self.gains(np.append(cands, here))
        g, at_here = g[:-1], g[-1]
        best = float(np.max(g)) if len(g) else 0.0
        # the map's holes (points are a sparse sample of the view) keep some unknown voxels
        # in sight from anywhere: a view must reveal clearly more than staying here does
        if best < self.min_gain or best <= self.here_ratio * at_here:
            return int(Action.GRASP)
        ties = cands[g == best]
        goal = int(ties[int(self.rng.integers(0, len(ties)))])
        return _toward(here, goal)


@POLICIES.register
class InfoGainBlindPolicy(InfoGainPolicy):
    """``info-gain`` that stops on a small gain alone (no privileged psi)."""

    name: ClassVar[str] = "info-gain-blind"
    uses_privileged_information: ClassVar[bool] = False
    stop: ClassVar[str] = "gain"
    default_here_ratio: ClassVar[float] = 1.5


POLICIES.register(InfoGainPolicy)


def _neighbourhood(view: int, radius: int) -> NDArray[np.int64]:
    """Grid views within ``radius`` moves of ``view`` (itself excluded)."""
    e0, a0 = divmod(view, _N_AZ)
    out = []
    for de in range(-radius, radius + 1):
        e = e0 + de
        if not 0 <= e < len(geo.ELEVATIONS_DEG):
            continue
        for da in range(-(radius - abs(de)), radius - abs(de) + 1):
            if de == 0 and da == 0:
                continue
            out.append(e * _N_AZ + (a0 + da) % _N_AZ)
    return np.array(out, dtype=np.int64)


def _toward(view: int, goal: int) -> int:
    """The move that brings ``view`` one step closer to ``goal`` (elevation first)."""
    e0, a0 = divmod(view, _N_AZ)
    e1, a1 = divmod(goal, _N_AZ)
    if e1 != e0:
        return int(Action.UP if e1 > e0 else Action.DOWN)
    diff = (a1 - a0) % _N_AZ
    return int(Action.RIGHT if diff <= _N_AZ // 2 else Action.LEFT)
