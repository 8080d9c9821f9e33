"""Joint-space reference trajectories sampled at the physics rate.

A move follows a path of joint configurations (two for a point-to-point move, or
the IK solutions along a straight Cartesian line) with a minimum-jerk time scaling
``s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5``: it starts and ends at rest with zero
acceleration, and its peak speed is 1.875 times the mean. Between the path's
configurations the reference is linear in joint space (IK points are about 1 cm
apart, so this stays on the Cartesian line to well under a millimetre).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from redsim.errors import InvalidValueError

FloatArray = NDArray[np.float64]

MIN_JERK_PEAK_SPEED = 1.875
"""Peak of ds/dtau of the minimum-jerk profile (mean speed 1)."""


@dataclasses.dataclass(frozen=True)
class JointTrajectory:
    """A reference sampled every physics step: ``q[k]``, ``qd[k]`` at time ``k * dt_s``."""

    q: FloatArray
    """(K, 6) joint positions [rad]."""
    qd: FloatArray
    """(K, 6) joint velocities [rad/s]."""
    dt_s: float
    """Sampling period [s]."""

    @property
    def duration_s(self) -> float:
        return len(self.q) * self.dt_s

    def __len__(self) -> int:
        return len(self.q)


def min_jerk(tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Minimum-jerk scaling ``s(tau)`` and ``ds/dtau`` for tau in [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t * t)
    ds = 30.0 * t * t * (1.0 - t) ** 2
    return s, ds


def path_duration(
    path: FloatArray,
    max_joint_speed_rad_s: float,
    *,
    cartesian_length_m: float = 0.0,
    max_cartesian_speed_m_s: float = math.inf,
    min_duration_s: float = 0.2,
) -> float:
    """Duration [s] keeping the peak joint speed and the peak tcp speed under their limits."""
    if not (max_joint_speed_rad_s > 0 and max_cartesian_speed_m_s > 0):
        raise InvalidValueError("speed limits must be positive")
    joint_length = float(np.abs(np.diff(path, axis=0)).sum(axis=0).max()) if len(path) > 1 else 0.0
    t_joint = MIN_JERK_PEAK_SPEED * joint_length / max_joint_speed_rad_s
    t_cart = MIN_JERK_PEAK_SPEED * cartesian_length_m / max_cartesian_speed_m_s
    return max(min_duration_s, t_joint, t_cart)


def along_path(path: ArrayLike, duration_s: float, dt_s: float) -> JointTrajectory:
    """Follow ``path`` ((P, 6) configurations, P >= 1) in ``duration_s`` [s], min-jerk in time.

    The path parameter is its cumulative joint-space length, so the speed along it
    is continuous; the last sample is the last configuration.
    """
    p = np.asarray(path, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 1 or not np.all(np.isfinite(p)):
        raise InvalidValueError(f"a path needs (P, n) finite configurations, got shape {p.shape}")
    if not (duration_s > 0 and dt_s > 0):
        raise InvalidValueError("duration and period must be positive")
    steps = max(1, math.ceil(duration_s / dt_s))
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    total = float(seg.sum())
    if p.shape[0] == 1 or total < 1e-12:
        q = np.repeat(p[-1:], steps, axis=0)
        return JointTrajectory(q, np.zeros_like(q), dt_s)
    knots = np.concatenate([[0.0], np.cumsum(seg)]) / total
    tau = np.arange(1, steps + 1) / steps
    s, ds = min_jerk(tau)
    idx = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - knots[idx]) / np.maximum(knots[idx + 1] - knots[idx], 1e-15)
    q = p[idx] + frac[:, None] * (p[idx + 1] - p[idx])
    dq_ds = (p[idx + 1] - p[idx]) / np.maximum(knots[idx + 1] - knots[idx], 1e-15)[:, None]
    qd = dq_ds * (ds / (steps * dt_s))[:, None]
    return JointTrajectory(q, qd, dt_s)


def hold(q: ArrayLike, duration_s: float, dt_s: float) -> JointTrajectory:
    """Stay at ``q`` for ``duration_s`` [s]."""
    return along_path(np.asarray(q, dtype=np.float64)[None], duration_s, dt_s)


def shake(
    q: ArrayLike,
    duration_s: float,
    dt_s: float,
    amplitude_rad: ArrayLike,
    frequency_hz: float,
) -> JointTrajectory:
    """Oscillate about ``q``: ``a sin(2 pi f t)`` per joint under a smooth on/off envelope."""
    q0 = np.asarray(q, dtype=np.float64)
    amp = np.broadcast_to(np.asarray(amplitude_rad, dtype=np.float64), q0.shape)
    steps = max(1, math.ceil(duration_s / dt_s))
    t = np.arange(1, steps + 1) * dt_s
    w = 2.0 * math.pi * frequency_hz
    env = np.sin(math.pi * t / (steps * dt_s)) ** 2  # 0 at both ends
    denv = math.pi / (steps * dt_s) * np.sin(2.0 * math.pi * t / (steps * dt_s))
    wave, dwave = np.sin(w * t), w * np.cos(w * t)
    qs = q0 + (env * wave)[:, None] * amp
    qds = (denv * wave + env * dwave)[:, None] * amp
    return JointTrajectory(qs, qds, dt_s)


def cartesian_line(start_T: FloatArray, end_T: FloatArray, spacing_m: float) -> list[FloatArray]:
    """Poses from ``start_T`` to ``end_T`` along a straight line, same orientation as ``end_T``
    after the first (orientation interpolated linearly in the rotation's axis-angle)."""
    a = np.asarray(start_T, dtype=np.float64)
    b = np.asarray(end_T, dtype=np.float64)
    length = float(np.linalg.norm(b[:3, 3] - a[:3, 3]))
    n = max(1, math.ceil(length / spacing_m))
    rel = a[:3, :3].T @ b[:3, :3]
    angle = math.acos(float(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    norm = float(np.linalg.norm(axis))
    out = []
    for i in range(1, n + 1):
        f = i / n
        pose = np.eye(4)
        pose[:3, 3] = a[:3, 3] + f * (b[:3, 3] - a[:3, 3])
        if angle < 1e-9 or norm < 1e-12:
            pose[:3, :3] = b[:3, :3] if i == n else a[:3, :3]
        else:
            k = axis / norm
            kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            th = f * angle
            r = np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * (kx @ kx)
            pose[:3, :3] = a[:3, :3] @ r
        out.append(pose)
    return out
