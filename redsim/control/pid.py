"""Joint-space PID for the six UR5e torque motors, run at the physics rate.

The arm's actuators are torque ``motor``s limited to the UR5e's 150 Nm (base,
shoulder, elbow) and 28 Nm (wrists) (``assets/ur5e/ur5e.xml``). Each physics step
the controller computes, per joint,

    tau = g(q) + b * qd_ref + kp * (q_ref - q) + kd * (qd_ref - qd) + ki * integral(q_ref - q)

and clips it to the torque limit. ``g(q)`` is MuJoCo's ``qfrc_bias`` (gravity plus
Coriolis and centrifugal terms of the arm's own links): UR's controllers compensate
gravity from the arm model, so this is the same information a real UR controller
has; ``b * qd_ref`` feeds the joints' viscous damping forward. A payload (a grasped object) is *not* in ``qfrc_bias``: the integral term
takes it up. The integral is clamped (anti-windup) and frozen while a joint is
saturated.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from redsim.errors import InvalidValueError

FloatArray = NDArray[np.float64]

UR5E_TORQUE_LIMITS_NM: tuple[float, ...] = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
"""UR5e joint torque limits [Nm], base to wrist 3 (UR5e datasheet)."""


@dataclasses.dataclass(frozen=True)
class PIDGains:
    """Per-joint PID gains, ordered shoulder_pan .. wrist_3.

    Tuned on the redsim UR5e (joint inertias about 0.8-1.7 kg m^2 at the big joints
    and 0.05-0.1 kg m^2 at the wrists, armature included) for a closed-loop
    bandwidth of about 40 rad/s at the big joints and 45 rad/s at the wrists,
    critically damped; the settled tcp error is far below 1 mm
    (tests/test_control.py).
    """

    kp: tuple[float, ...] = (2500.0, 2500.0, 2000.0, 200.0, 200.0, 120.0)
    """Proportional gains [Nm/rad]."""
    kd: tuple[float, ...] = (120.0, 140.0, 100.0, 9.0, 8.0, 5.0)
    """Derivative gains on the velocity error [Nm s/rad]."""
    ki: tuple[float, ...] = (20000.0, 20000.0, 16000.0, 1600.0, 1600.0, 960.0)
    """Integral gains [Nm/(rad s)]."""
    integral_limit_nm: tuple[float, ...] = (30.0, 30.0, 30.0, 6.0, 6.0, 6.0)
    """Bound on the integral term's torque |ki * integral| [Nm] (anti-windup)."""
    gravity_feedforward: bool = True
    """Add MuJoCo's ``qfrc_bias`` (the arm's gravity and velocity terms) to the torque."""

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "ki", "integral_limit_nm"):
            values = getattr(self, name)
            if len(values) != 6 or not all(np.isfinite(v) and v >= 0 for v in values):
                raise InvalidValueError(
                    f"PIDGains.{name} needs 6 finite non-negative values, got {values!r}"
                )


class JointPID:
    """PID state (the integral) for the six arm joints.

    Args:
      gains: the gains.
      torque_limits_nm: (6,) symmetric torque limits [Nm] (the motors' ctrlrange).
      dt_s: control period [s] (the physics timestep).
      viscous_nm_s: (6,) the joints' viscous damping [Nm s/rad]; when given, ``damping *
        qd_ref`` is fed forward (the controller knows its own joint friction model).
    """

    def __init__(
        self,
        gains: PIDGains,
        torque_limits_nm: ArrayLike,
        dt_s: float,
        viscous_nm_s: ArrayLike | None = None,
    ) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise InvalidValueError(f"PID period {dt_s!r} s must be positive")
        self.gains = gains
        self.dt_s = float(dt_s)
        self.kp = np.asarray(gains.kp, dtype=np.float64)
        self.kd = np.asarray(gains.kd, dtype=np.float64)
        self.ki = np.asarray(gains.ki, dtype=np.float64)
        self.limit = np.asarray(torque_limits_nm, dtype=np.float64)
        if self.limit.shape != (6,) or np.any(self.limit <= 0):
            raise InvalidValueError(f"torque limits must be 6 positive values, got {self.limit}")
        ilim = np.asarray(gains.integral_limit_nm, dtype=np.float64)
        self._integral_max = np.divide(ilim, self.ki, out=np.zeros(6), where=self.ki > 0)
        self.viscous = None if viscous_nm_s is None else np.asarray(viscous_nm_s, dtype=np.float64)
        self.integral = np.zeros(6)
        self._tau = np.zeros(6)

    def reset(self) -> None:
        """Forget the integral (call when the reference jumps)."""
        self.integral[:] = 0.0

    def torque(
        self,
        q: FloatArray,
        qd: FloatArray,
        q_ref: FloatArray,
        qd_ref: FloatArray,
        bias: FloatArray | None,
    ) -> FloatArray:
        """Joint torques [Nm] for one control period (the returned array is reused)."""
        err = q_ref - q
        tau = self._tau
        np.multiply(self.kp, err, out=tau)
        tau += self.kd * (qd_ref - qd)
        if self.viscous is not None:
            tau += self.viscous * qd_ref
        if bias is not None and self.gains.gravity_feedforward:
            tau += bias
        # integrate only joints that are not saturated (conditional anti-windup)
        free = np.abs(tau) < self.limit
        self.integral[free] += err[free] * self.dt_s
        np.clip(self.integral, -self._integral_max, self._integral_max, out=self.integral)
        tau += self.ki * self.integral
        np.clip(tau, -self.limit, self.limit, out=tau)
        return tau
