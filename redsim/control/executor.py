"""Physical grasp execution: turntable, pre-grasp, straight approach, close, lift, hold.

``execute(physics, grasp) -> GraspOutcome`` runs one grasp in the MuJoCo scene of
a :class:`~redsim.control.physics.ScenePhysics`:

1. *plan* (:func:`plan`): IK for every pose before anything moves (a hover pose above the
   pre-grasp, the pre-grasp ``pregrasp_distance_m`` back along the approach axis,
   1 cm waypoints of the straight approach and of the 15 cm lift). When the planner
   checked the grasp turned 180 degrees about its approach too (the fingers are
   symmetric, the wrist camera is not: ``Grasp.flip_checked``), the one of the two
   with less joint motion is used. An unreachable
   pose (reach, joint limits, the robot hitting itself, the table or the turntable)
   raises :class:`~redsim.errors.IKUnreachable` (``execute`` reports it as
   ``ik_unreachable``);
2. *turntable*: if ``turntable_angle_rad`` is given, the table turns there (the
   grasp turns with it: it is attached to the objects);
3. *pre-grasp*: joint move to the hover pose, opening the gripper to
   ``grasp.width_m``, then straight down to the pre-grasp;
4. *approach*: straight Cartesian line to the grasp pose;
5. *close*: squeeze with the force limit until the fingers stop;
6. *lift*: straight up by ``lift_height_m``;
7. *hold*: ``hold_s`` in the air, optionally shaking wrists 1 and 3.

Until the fingers close, a robot contact with the floor, table, turntable or a
non-target object above ``collision_force_n`` stops the execution (a protective
stop) with ``collision_before_grasp``. Fingers closing on nothing stop it with
``empty_grasp``. A NaN state or a MuJoCo instability warning is ``sim_unstable``.

Each stage after planning is a phase function (:func:`_turn_table`,
:func:`_approach`, :func:`_close`, :func:`_lift`, :func:`_hold`, :func:`_judge`)
over one :class:`_Execution` state; a phase that must stop raises
:class:`_Stop` with the failure reason.

Success, judged at the end of the hold: the target's centre of mass is at least
``success_height_m`` above its start, it touches both fingers, and no other
object rose more than ``other_lift_m``. Otherwise, in this order: another object
lifted, or the fingers closed on other objects only: ``wrong_object``; the
target was up after the lift: ``dropped_during_hold``; it was between both
fingers at closing: ``slipped_during_lift``; else ``empty_grasp``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from redsim import geometry as geo
from redsim.control import trajectory as tr
from redsim.control.ik import IKResult, IKSolver
from redsim.control.physics import RobotContact, ScenePhysics
from redsim.errors import IKUnreachable, InvalidValueError
from redsim.grasping.base import TURN_ABOUT_APPROACH, Grasp

FloatArray = NDArray[np.float64]


class FailureReason(str, enum.Enum):
    """Why a grasp failed (a fixed set)."""

    IK_UNREACHABLE = "ik_unreachable"
    """A pose of the plan has no collision-free IK solution."""
    COLLISION_BEFORE_GRASP = "collision_before_grasp"
    """The robot hit the table, the turntable or another object before closing."""
    EMPTY_GRASP = "empty_grasp"
    """The fingers closed on nothing."""
    SLIPPED_DURING_LIFT = "slipped_during_lift"
    """The target was between the fingers at closing but did not come up."""
    DROPPED_DURING_HOLD = "dropped_during_hold"
    """The target came up but was lost during the hold."""
    WRONG_OBJECT = "wrong_object"
    """Another object was grasped or lifted (instead of or with the target)."""
    SIM_UNSTABLE = "sim_unstable"
    """The simulation diverged (NaN or MuJoCo instability warning)."""


FAILURE_REASONS: tuple[str, ...] = tuple(r.value for r in FailureReason)


@dataclasses.dataclass(frozen=True)
class ExecutionSettings:
    """Motions, timings and success thresholds of :func:`execute`."""

    pregrasp_distance_m: float = 0.10
    """Pre-grasp distance back along the approach axis [m]."""
    hover_height_m: float = 0.30
    """The pre-grasp is reached from above: the hover pose is raised to at least this
    height above the turntable top [m]."""
    lift_height_m: float = 0.15
    """How far the tcp goes up after closing [m]."""
    hold_s: float = 2.0
    """Time in the air before judging [s]."""
    shake: bool = False
    """Shake the wrist during the hold."""
    shake_amplitude_rad: float = 0.2
    """Shake amplitude on wrist 1 and wrist 3 [rad]."""
    shake_frequency_hz: float = 1.5
    """Shake frequency [Hz]."""
    max_joint_speed_rad_s: float = 1.5
    """Peak joint speed of free moves [rad/s] (the UR5e allows 3.14)."""
    approach_speed_m_s: float = 0.15
    """Peak tcp speed along the approach and the lift [m/s]."""
    waypoint_spacing_m: float = 0.01
    """IK waypoint spacing on straight lines [m]."""
    max_waypoint_jump_rad: float = 0.25
    """Largest joint change between neighbouring waypoints; more means the IK jumped to
    another branch [rad]."""
    turntable_speed_rad_s: float = 1.0
    """Peak turntable speed [rad/s] (RED spins at 0.25 pi)."""
    settle_s: float = 0.15
    """Pause after each move so the PID settles [s]."""
    close_s: float = 1.0
    """Longest closing time [s]."""
    close_min_s: float = 0.25
    """Shortest closing time before the fingers may be judged at rest [s]."""
    grasp_force_n: float | None = None
    """Squeeze force [N]; the physics' gripper settings when None."""
    success_height_m: float = 0.10
    """The target must end at least this far above its start [m]."""
    other_lift_m: float = 0.03
    """Another object raised more than this counts as lifted with it [m]."""
    collision_force_n: float = 1.0
    """Before closing, robot contacts above this normal force are recorded
    (:attr:`GraspOutcome.contacts_before_close`) [N]."""
    abort_force_n: float = 20.0
    """Before closing, a robot contact with a non-target object above this normal force
    stops the execution (a protective stop: ``collision_before_grasp``) [N]. Lighter
    brushes are recorded, not failed (docs/protocol.md)."""
    abort_on_world_contact: bool = True
    """Before closing, any robot contact with the floor, the table or the turntable stops
    the execution, whatever its force."""
    abort_on_collision: bool = True
    """Stop at the first collision before the grasp (False: record and go on)."""
    passengers_fail: bool = False
    """Count objects lifted together with the target as ``wrong_object`` (the protocol
    before docs/protocol.md); by default they are recorded as passengers."""
    one_finger_slip: bool = True
    """A target touched by one finger at the close that does not come up slipped (False:
    only a target between both fingers slipped, the rest is ``wrong_object``)."""
    close_settle_s: float = 0.1
    """The fingers count as closed once their speed stays below 2 mm/s for this long [s]
    (0: at the first slow sample)."""
    empty_width_m: float = 0.002
    """Pads closed to less than this have nothing between them: an ``empty_grasp``, even
    when a finger touches something from outside [m] (with ``one_finger_slip``; the first
    protocol judged such a close by the contacts alone)."""
    hold_throughout: bool = True
    """The target must stay ``success_height_m`` up during the whole hold (sampled), not
    only at its end."""
    allow_flip: bool = True
    """Use the grasp turned 180 deg about its approach axis when that moves less, if its
    planner checked that side too (:attr:`Grasp.flip_checked`)."""
    monitor_every: int = 10
    """Check contacts and stability every this many physics steps."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class GraspOutcome:
    """What happened when a grasp was executed."""

    success: bool
    reason: str | None
    """One of :data:`FAILURE_REASONS`, None on success."""
    target_instance: int | None
    """The object the grasp was for (1..N)."""
    lift_height_m: float
    """Rise of the target's centre of mass at the end [m] (0 when nothing moved)."""
    contacts: dict[str, list[int]]
    """Objects touching the ``left``/``right`` finger at the end and ``*_at_close``."""
    sim_seconds: float
    """Simulated time of the execution [s]."""
    wall_seconds: float
    """Wall time of the execution, planning included [s]."""
    phases: dict[str, float] = dataclasses.field(default_factory=dict)
    """Simulated seconds per phase."""
    detail: str = ""
    """A human-readable note on the reason (e.g. which geoms collided)."""
    info: dict[str, Any] = dataclasses.field(default_factory=dict)
    contacts_before_close: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Robot contacts above ``collision_force_n`` before the close: ``robot`` geom,
    ``other`` geom, its ``instance`` (0: the world), ``peak_force_n`` and the ``phase``
    where the peak was seen."""
    passengers: list[int] = dataclasses.field(default_factory=list)
    """Other objects that rose more than ``other_lift_m`` with the target."""
    disturbance_mm: dict[str, float] = dataclasses.field(default_factory=dict)
    """Displacement of every other object (not the passengers) on the turntable from
    its pose before the execution to its pose at the end [mm], by instance id."""
    close: dict[str, Any] = dataclasses.field(default_factory=dict)
    """How the close ended: ``width_m`` between the pads, ``settled`` (the fingers
    stopped within the longest closing time) and ``seconds`` of squeezing."""

    @property
    def max_disturbance_mm(self) -> float:
        """The largest displacement of a neighbour [mm] (0 alone on the table)."""
        return max(self.disturbance_mm.values(), default=0.0)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class GraspPlan:
    """The joint-space plan of one grasp (all IK done)."""

    world_T_tcp: FloatArray
    """The grasp pose actually used (after the turntable turn and the flip)."""
    turntable_angle_rad: float | None
    width_m: float
    hover_q: FloatArray
    """(6,) hover configuration."""
    descent: FloatArray
    """(P, 6) hover -> pre-grasp waypoints (just the hover when they coincide)."""
    approach: FloatArray
    """(A, 6) pre-grasp -> grasp waypoints."""
    lift: FloatArray
    """(L, 6) grasp -> lifted waypoints."""
    flipped: bool
    ik_seconds: float
    ik_solves: int


def validate_grasp(grasp: Grasp, max_width_m: float = 0.085) -> FloatArray:
    """The grasp pose as a checked 4x4 (raises :class:`InvalidValueError`)."""
    if not isinstance(grasp, Grasp):
        raise InvalidValueError(f"expected a redsim.grasping.Grasp, got {type(grasp).__name__}")
    pose = geo.check_transform(grasp.world_T_tcp, "grasp pose world_T_tcp", rigid=True)
    if not (math.isfinite(grasp.width_m) and 0.0 <= grasp.width_m <= max_width_m):
        raise InvalidValueError(
            f"grasp width {grasp.width_m!r} m is out of range; valid: 0..{max_width_m} m"
        )
    return pose.copy()


def _turn_about_turntable(physics: ScenePhysics, pose: FloatArray, delta_rad: float) -> FloatArray:
    """``pose`` carried along by a turn of the turntable by ``delta_rad``."""
    centre = physics.turntable_pose()[:3, 3]
    turn = geo.make_transform(
        geo.rotation_z(delta_rad), centre - geo.rotation_z(delta_rad) @ centre
    )
    return turn @ pose


def _line_ik(
    ik: IKSolver,
    start_q: FloatArray,
    start_T: FloatArray,
    end_T: FloatArray,
    settings: ExecutionSettings,
    width_m: float,
    name: str,
) -> tuple[FloatArray, int]:
    """IK along a straight line: ((P, 6) path incl. ``start_q``, IK solves); raises
    :class:`IKUnreachable` (``"<name> waypoint: ..."``) at the first unreachable waypoint."""
    path = [start_q]
    q = start_q
    solves = 0
    for pose in tr.cartesian_line(start_T, end_T, settings.waypoint_spacing_m):
        res = ik.solve(pose, q, gripper_width_m=width_m)
        solves += 1
        if not res.success:
            raise IKUnreachable(f"{name} waypoint: {res.reason}", solves=solves)
        if np.abs(res.q - q).max() > settings.max_waypoint_jump_rad:
            raise IKUnreachable(f"{name} waypoint: IK jumped to another branch", solves=solves)
        q = res.q
        path.append(q)
    return np.asarray(path), solves


def plan(
    physics: ScenePhysics,
    grasp: Grasp,
    *,
    turntable_angle_rad: float | None = None,
    settings: ExecutionSettings | None = None,
    ik: IKSolver | None = None,
) -> GraspPlan:
    """IK for the whole grasp from the current state (see the module docstring).

    Raises:
      IKUnreachable: no pose sequence of the grasp (or of its 180 degree turn) is
        reachable; the message lists why.
      InvalidValueError: a malformed grasp.
    """
    s = settings or ExecutionSettings()
    ik = ik or IKSolver()
    pose = validate_grasp(grasp, physics.gripper.max_width_m)
    if turntable_angle_rad is not None:
        target_angle = physics.turntable_target(float(turntable_angle_rad))
        pose = _turn_about_turntable(physics, pose, target_angle - physics.turntable_angle())
    open_width = min(grasp.width_m, physics.gripper.max_width_m)
    q_now = physics.arm_qpos()
    candidates = [(pose, False)]
    if s.allow_flip and grasp.flip_checked:
        candidates.append((pose @ TURN_ABOUT_APPROACH, True))
    best: tuple[float, GraspPlan] | None = None
    reasons = []
    t0 = time.perf_counter()
    solves = 0
    for cand, flipped in candidates:
        try:
            p, n = _plan_pose(physics, cand, q_now, open_width, s, ik)
        except IKUnreachable as exc:
            reasons.append(str(exc))
            solves += exc.solves
            continue
        solves += n
        p = dataclasses.replace(
            p,
            turntable_angle_rad=turntable_angle_rad,
            width_m=float(grasp.width_m),
            flipped=flipped,
        )
        cost = float(np.abs(p.hover_q - q_now).max())
        if best is None or cost < best[0]:
            best = (cost, p)
    if best is None:
        raise IKUnreachable("; ".join(dict.fromkeys(reasons)))
    return dataclasses.replace(best[1], ik_seconds=time.perf_counter() - t0, ik_solves=solves)


def _plan_pose(
    physics: ScenePhysics,
    pose: FloatArray,
    q_now: FloatArray,
    open_width: float,
    s: ExecutionSettings,
    ik: IKSolver,
) -> tuple[GraspPlan, int]:
    """The hover, descent, approach and lift of one tcp pose; (plan, IK solves)."""
    pre = pose.copy()
    pre[:3, 3] -= s.pregrasp_distance_m * pose[:3, 2]
    hover = pre.copy()
    hover[2, 3] = max(pre[2, 3], float(physics.turntable_pose()[2, 3]) + s.hover_height_m)
    sols: list[IKResult] = []
    solves = 0
    for seed in (ik.ready_seed(pose[:3, 3]), q_now):
        res = ik.solve(hover, seed, gripper_width_m=open_width)
        solves += 1
        if res.success:
            sols.append(res)
    if not sols:
        raise IKUnreachable(f"hover: {res.reason}", solves=solves)
    hover_q = min(sols, key=lambda r: float(np.abs(r.q - q_now).max())).q
    lifted = pose.copy()
    lifted[2, 3] += s.lift_height_m
    paths = []
    start = hover_q
    for name, a, b, width in (
        ("descent", hover, pre, open_width),
        ("approach", pre, pose, open_width),
        ("lift", pose, lifted, 0.0),
    ):
        try:
            path, n = _line_ik(ik, start, a, b, s, width, name)
        except IKUnreachable as exc:
            raise IKUnreachable(str(exc), solves=solves + exc.solves) from None
        solves += n
        paths.append(path)
        start = path[-1]
    descent, approach, lift = paths
    grasp_plan = GraspPlan(
        world_T_tcp=pose,
        turntable_angle_rad=None,
        width_m=open_width,
        hover_q=hover_q,
        descent=descent,
        approach=approach,
        lift=lift,
        flipped=False,
        ik_seconds=0.0,
        ik_solves=0,
    )
    return grasp_plan, solves


def _infer_target(physics: ScenePhysics, grasp: Grasp, target: int | None) -> int | None:
    if target is not None:
        physics._body(target)  # validates
        return int(target)
    inst = grasp.info.get("instance") if isinstance(grasp.info, dict) else None
    if isinstance(inst, int | np.integer) and 1 <= inst <= physics.num_objects:
        return int(inst)
    if physics.num_objects == 0:
        return None
    centres = physics.data.xipos[physics.scene_model.object_body_ids]
    dist = np.linalg.norm(centres - grasp.world_T_tcp[:3, 3], axis=1)
    return int(np.argmin(dist)) + 1


def first_collision(
    contacts: list[RobotContact], target: int | None, settings: ExecutionSettings
) -> RobotContact | None:
    """The first of a sample's robot contacts that is a collision under the protocol: one
    with the world (any force, with ``abort_on_world_contact``) or with another object
    above ``abort_force_n``. Contacts with the target never are."""
    for c in contacts:
        if c.instance == target:
            continue
        if (
            c.instance == 0 and settings.abort_on_world_contact
        ) or c.force_n > settings.abort_force_n:
            return c
    return None


class _Stop(Exception):
    """A phase ends the execution early with ``reason``."""

    def __init__(self, reason: FailureReason, detail: str | None = None) -> None:
        super().__init__(reason.value)
        self.reason = reason
        self.detail = detail


@dataclasses.dataclass
class _Execution:
    """The state one execution's phases share."""

    physics: ScenePhysics
    settings: ExecutionSettings
    ik: IKSolver
    target: int | None
    wall0: float
    sim0: float
    heights0: FloatArray
    phases: dict[str, float] = dataclasses.field(default_factory=dict)
    contacts: dict[str, list[int]] = dataclasses.field(
        default_factory=lambda: {"left": [], "right": [], "left_at_close": [], "right_at_close": []}
    )
    poses0: FloatArray = dataclasses.field(default_factory=lambda: np.zeros((0, 4, 4)))
    """Object poses on the turntable at the start (for the disturbance)."""
    info: dict[str, Any] = dataclasses.field(default_factory=dict)
    collisions: list[str] = dataclasses.field(default_factory=list)
    touched: dict[tuple[str, str], dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Robot contacts before the close, by (robot geom, other geom)."""
    phase: str = ""
    close: dict[str, Any] = dataclasses.field(default_factory=dict)
    target_held_at_close: bool = False
    target_touched_at_close: bool = False
    up_after_lift: bool = False
    min_hold_rise_m: float = math.inf

    @property
    def settle_steps(self) -> int:
        return max(1, round(self.settings.settle_s / self.physics.timestep_s))

    def watch_before_grasp(self) -> str | None:
        """Monitor until the fingers close: instability; every robot contact above
        ``collision_force_n`` is recorded; one with the world, or with another object
        above ``abort_force_n``, is a collision (docs/protocol.md)."""
        if not self.physics.is_stable():
            return FailureReason.SIM_UNSTABLE.value
        s = self.settings
        contacts = self.physics.robot_contacts()
        for c in contacts:
            if c.force_n > s.collision_force_n or (c.instance == 0 and s.abort_on_world_contact):
                self._record(c)
        hit = first_collision(contacts, self.target, s)
        if hit is None:
            return None
        self.collisions.append(f"{hit.robot} / {hit.other} ({hit.force_n:.1f} N)")
        return FailureReason.COLLISION_BEFORE_GRASP.value if s.abort_on_collision else None

    def _record(self, c: RobotContact) -> None:
        key = (c.robot, c.other)
        seen = self.touched.get(key)
        if seen is None or c.force_n > seen["peak_force_n"]:
            self.touched[key] = {
                "robot": c.robot,
                "other": c.other,
                "instance": c.instance,
                "peak_force_n": round(c.force_n, 3),
                "phase": self.phase,
            }

    def watch_hold(self) -> str | None:
        """Monitor the hold: stability, and the target's lowest rise."""
        if self.target is not None and self.physics.is_stable():
            rise = float(self.physics.object_height(self.target) - self.heights0[self.target - 1])
            self.min_hold_rise_m = min(self.min_hold_rise_m, rise)
        return self.watch_stable()

    def watch_stable(self) -> str | None:
        return None if self.physics.is_stable() else FailureReason.SIM_UNSTABLE.value

    def run(self, name: str, traj: tr.JointTrajectory | None, monitor: Any, **kw: Any) -> None:
        """Run one motion of phase ``name``; a monitor's stop becomes :class:`_Stop`."""
        t = self.physics.time_s
        self.phase = name
        why = self.physics.run(traj, monitor=monitor, every=self.settings.monitor_every, **kw)
        self.phases[name] = self.phases.get(name, 0.0) + self.physics.time_s - t
        if why:
            raise _Stop(FailureReason(why))

    def rise(self) -> FloatArray:
        """Rise of every object since the start [m]."""
        return self.physics.object_heights() - self.heights0

    def outcome(self, reason: FailureReason | None, detail: str = "") -> GraspOutcome:
        physics, tgt = self.physics, self.target
        lift = 0.0
        if tgt is not None and physics.is_stable():
            lift = float(physics.object_height(tgt) - self.heights0[tgt - 1])
        disturbance: dict[str, float] = {}
        passengers: list[int] = self.info.get("others_lifted", [])
        if physics.is_stable():
            left, right = physics.finger_contacts()
            self.contacts["left"], self.contacts["right"] = sorted(left), sorted(right)
            moved = np.linalg.norm(
                physics.object_poses_on_turntable()[:, :3, 3] - self.poses0[:, :3, 3], axis=1
            )
            disturbance = {
                str(i + 1): round(float(d) * 1000.0, 2)
                for i, d in enumerate(moved)
                if i + 1 != tgt and i + 1 not in passengers
            }
        return GraspOutcome(
            success=reason is None,
            reason=None if reason is None else reason.value,
            target_instance=tgt,
            lift_height_m=lift,
            contacts=dict(self.contacts),
            sim_seconds=physics.time_s - self.sim0,
            wall_seconds=time.perf_counter() - self.wall0,
            phases=self.phases,
            detail=detail,
            info=self.info,
            contacts_before_close=sorted(
                self.touched.values(), key=lambda c: (-c["peak_force_n"], c["robot"], c["other"])
            ),
            passengers=[] if reason is not None else list(passengers),
            disturbance_mm=disturbance,
            close=dict(self.close),
        )


def _turn_table(ex: _Execution, gp: GraspPlan) -> None:
    """Turn the table to the plan's angle (the grasp turns with it)."""
    if gp.turntable_angle_rad is None:
        return
    physics, s = ex.physics, ex.settings
    a0, a1 = physics.turntable_angle(), float(gp.turntable_angle_rad)
    dur = tr.path_duration(np.array([[a0], [a1]]), s.turntable_speed_rad_s)
    ref = tr.along_path(np.array([[a0], [a1]]), dur, physics.timestep_s).q[:, 0]
    ref = np.concatenate([ref, np.full(ex.settle_steps, a1)])
    ex.run("turntable", None, ex.watch_before_grasp, steps=len(ref), turntable=ref)


def _approach(ex: _Execution, gp: GraspPlan) -> None:
    """Open, move to the hover pose, descend to the pre-grasp, then go straight in."""
    physics, s, dt = ex.physics, ex.settings, ex.physics.timestep_s
    physics.gripper.open(gp.width_m)
    path = np.stack([physics.arm_qpos(), gp.hover_q])
    traj = tr.along_path(
        path, tr.path_duration(path, s.max_joint_speed_rad_s, min_duration_s=0.6), dt
    )
    ex.run("pregrasp", traj, ex.watch_before_grasp)
    if len(gp.descent) > 1:
        fk = ex.ik.forward
        length = float(np.linalg.norm(fk(gp.descent[0])[:3, 3] - fk(gp.descent[-1])[:3, 3]))
        dur = tr.path_duration(
            gp.descent,
            s.max_joint_speed_rad_s,
            cartesian_length_m=length,
            max_cartesian_speed_m_s=2 * s.approach_speed_m_s,
        )
        ex.run("pregrasp", tr.along_path(gp.descent, dur, dt), ex.watch_before_grasp)
    ex.run("pregrasp", None, ex.watch_before_grasp, steps=ex.settle_steps)
    dur = tr.path_duration(
        gp.approach,
        s.max_joint_speed_rad_s,
        cartesian_length_m=s.pregrasp_distance_m,
        max_cartesian_speed_m_s=s.approach_speed_m_s,
    )
    ex.run("approach", tr.along_path(gp.approach, dur, dt), ex.watch_before_grasp)
    ex.run("approach", None, ex.watch_before_grasp, steps=ex.settle_steps)


def _close(ex: _Execution, gp: GraspPlan) -> None:
    """Squeeze until the fingers have stopped for ``close_settle_s``; closing on nothing is
    an ``empty_grasp``."""
    physics, s, dt = ex.physics, ex.settings, ex.physics.timestep_s
    physics.gripper.close(s.grasp_force_n)
    min_steps = max(1, round(s.close_min_s / dt))
    max_steps = max(min_steps, round(s.close_s / dt))
    settle_steps = round(s.close_settle_s / dt)
    k = still = 0
    while k < max_steps:
        chunk = min_steps if k == 0 else s.monitor_every
        ex.run("close", None, ex.watch_stable, steps=chunk)
        k += chunk
        if abs(physics.gripper.finger_speed(physics.data)) >= 2e-3:
            still = 0
            continue
        if still >= settle_steps:
            break
        still += chunk
    left, right = physics.finger_contacts()
    ex.contacts["left_at_close"], ex.contacts["right_at_close"] = sorted(left), sorted(right)
    ex.info["width_at_close_m"] = physics.gripper_width()
    ex.close = {
        "width_m": round(physics.gripper_width(), 5),
        "settled": bool(
            still >= settle_steps and abs(physics.gripper.finger_speed(physics.data)) < 2e-3
        ),
        "seconds": round(k * dt, 4),
    }
    if not left and not right:
        raise _Stop(FailureReason.EMPTY_GRASP, "the fingers closed on nothing")
    if s.one_finger_slip and physics.gripper_width() < s.empty_width_m:
        # closed to nothing between the pads; what they touch, they touch from outside
        raise _Stop(FailureReason.EMPTY_GRASP, "the pads closed on each other")
    tgt = ex.target
    ex.target_held_at_close = tgt is not None and tgt in left and tgt in right
    ex.target_touched_at_close = tgt is not None and (tgt in left or tgt in right)


def _lift(ex: _Execution, gp: GraspPlan) -> None:
    """Straight up by ``lift_height_m``."""
    s, tgt = ex.settings, ex.target
    dur = tr.path_duration(
        gp.lift,
        s.max_joint_speed_rad_s,
        cartesian_length_m=s.lift_height_m,
        max_cartesian_speed_m_s=s.approach_speed_m_s,
    )
    ex.run("lift", tr.along_path(gp.lift, dur, ex.physics.timestep_s), ex.watch_stable)
    rise = ex.rise()
    ex.up_after_lift = bool(tgt is not None and rise[tgt - 1] >= s.success_height_m)
    ex.info["lift_after_lift_m"] = (
        float(ex.physics.object_height(tgt) - ex.heights0[tgt - 1]) if tgt is not None else 0.0
    )


def _hold(ex: _Execution, gp: GraspPlan) -> None:
    """``hold_s`` in the air, optionally shaking wrists 1 and 3."""
    s, dt = ex.settings, ex.physics.timestep_s
    q_hold = gp.lift[-1]
    if s.shake:
        amp = np.zeros(6)
        amp[3] = amp[5] = s.shake_amplitude_rad
        traj = tr.shake(q_hold, s.hold_s, dt, amp, s.shake_frequency_hz)
    else:
        traj = tr.hold(q_hold, max(1, round(s.hold_s / dt)) * dt, dt)
    ex.run("hold", traj, ex.watch_hold)


def _judge(ex: _Execution) -> GraspOutcome:
    """Success, or the failure label (docs/protocol.md)."""
    s, tgt = ex.settings, ex.target
    rise = ex.rise()
    others = [int(i) + 1 for i in np.flatnonzero(rise > s.other_lift_m) if i + 1 != tgt]
    held_up = ex.min_hold_rise_m if s.hold_throughout else rise[tgt - 1] if tgt else 0.0
    up = tgt is not None and min(float(held_up), float(rise[tgt - 1])) >= s.success_height_m
    left, right = ex.physics.finger_contacts()
    in_hand = tgt is not None and tgt in left and tgt in right
    ex.info["others_lifted"] = others
    if up and in_hand and not (others and s.passengers_fail):
        return ex.outcome(None)
    if others:  # lifted without the target held, or as passengers under the old protocol
        return ex.outcome(FailureReason.WRONG_OBJECT, f"objects {others} were lifted")
    if ex.up_after_lift:
        return ex.outcome(FailureReason.DROPPED_DURING_HOLD)
    if ex.target_touched_at_close if s.one_finger_slip else ex.target_held_at_close:
        return ex.outcome(FailureReason.SLIPPED_DURING_LIFT)
    closed_on = set(ex.contacts["left_at_close"]) | set(ex.contacts["right_at_close"])
    if closed_on:
        return ex.outcome(FailureReason.WRONG_OBJECT, f"closed on {sorted(closed_on)}")
    return ex.outcome(FailureReason.EMPTY_GRASP)


def execute(
    physics: ScenePhysics,
    grasp: Grasp,
    *,
    target: int | None = None,
    turntable_angle_rad: float | None = None,
    settings: ExecutionSettings | None = None,
    ik: IKSolver | None = None,
    grasp_plan: GraspPlan | None = None,
) -> GraspOutcome:
    """Execute ``grasp`` physically and judge it (see the module docstring).

    Args:
      physics: the scene; it is stepped from its current state and left where the
        execution ended.
      grasp: the tcp pose in the world frame (at the current turntable angle), width, score.
      target: instance id (1..N) of the object to grasp; else ``grasp.info["instance"]``,
        else the object whose centre of mass is nearest the grasp point.
      turntable_angle_rad: turn the table to this angle first [rad] (the grasp turns with it).
      settings: motion and success settings.
      ik: a solver to reuse (one is built when None).
      grasp_plan: the result of :func:`plan` for this grasp and state, to skip planning.

    Raises:
      InvalidValueError: a malformed grasp (non-finite pose, bad rotation, width out of
        range), an unknown target or a turntable angle out of range, before anything moves.
    """
    wall0 = time.perf_counter()
    s = settings or ExecutionSettings()
    validate_grasp(grasp, physics.gripper.max_width_m)
    tgt = _infer_target(physics, grasp, target)
    ik = ik or IKSolver()
    ex = _Execution(
        physics=physics,
        settings=s,
        ik=ik,
        target=tgt,
        wall0=wall0,
        sim0=physics.time_s,
        heights0=physics.object_heights(),
        poses0=physics.object_poses_on_turntable(),
        info={"settings": s.to_dict()},
    )
    try:
        gp = grasp_plan or plan(
            physics, grasp, turntable_angle_rad=turntable_angle_rad, settings=s, ik=ik
        )
    except IKUnreachable as exc:
        return ex.outcome(FailureReason.IK_UNREACHABLE, str(exc))
    ex.info.update(
        flipped=gp.flipped,
        ik_seconds=gp.ik_seconds,
        ik_solves=gp.ik_solves,
        world_T_tcp=gp.world_T_tcp.tolist(),
    )
    try:
        for phase in (_turn_table, _approach, _close, _lift, _hold):
            phase(ex, gp)
    except _Stop as stop:
        detail = stop.detail if stop.detail is not None else "; ".join(ex.collisions)
        return ex.outcome(stop.reason, detail)
    return _judge(ex)
