"""redsim.control: IK, PID, gripper, executor and camera motion, on real MuJoCo physics."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from redsim import geometry as geo
from redsim import render, scene
from redsim.assets import robot
from redsim.control import trajectory as tr
from redsim.control.camera_motion import move_camera_to, turntable_angle_for
from redsim.control.executor import (
    FAILURE_REASONS,
    ExecutionSettings,
    GraspOutcome,
    execute,
    plan,
)
from redsim.control.ik import READY_QPOS, IKSolver, pose_error
from redsim.control.physics import ScenePhysics
from redsim.control.pid import UR5E_TORQUE_LIMITS_NM, JointPID, PIDGains
from redsim.episode.grasp import execute_ranked
from redsim.errors import IKUnreachable, InvalidValueError, RedsimError
from redsim.grasping.base import Grasp, PlanRequest
from redsim.grasping.oracle import OraclePlanner
from tests.conftest import assert_no_warnings

DOWN = np.diag([1.0, -1.0, -1.0])  # tcp z (approach) pointing down


@pytest.fixture(scope="module")
def ik() -> IKSolver:
    return IKSolver()


@pytest.fixture(scope="module")
def cube_scene() -> scene.Scene:
    return scene.sample_scene(0, names=["cube"])


def oracle_grasps(physics: ScenePhysics, target: int = 1, seed: int = 0) -> list[Grasp]:
    request = PlanRequest.without_view(physics.scene_model, physics.data, target, seed)
    return OraclePlanner().plan(request).grasps


@pytest.fixture(scope="module")
def cube_run(cube_scene: scene.Scene, ik: IKSolver) -> tuple[ScenePhysics, GraspOutcome]:
    physics = ScenePhysics.from_scene(cube_scene)
    outcome = execute_ranked(physics, oracle_grasps(physics), target=1, ik=ik).outcome
    return physics, outcome


# --------------------------------------------------------------------------- IK


def test_ik_reaches_random_reachable_poses(ik: IKSolver, rng: np.random.Generator) -> None:
    """From `home`, IK reaches 50 random collision-free poses (FK of random joints) within 1 mm and
    1 deg, inside the joint limits."""
    targets = []
    while len(targets) < 50:
        q = np.asarray(READY_QPOS) + rng.uniform(-0.7, 0.7, size=6)
        pose = ik.forward(q)
        if ik.collision(q) is None and pose[2, 3] > 0.8:
            targets.append(pose)
    for pose in targets:
        res = ik.solve(pose, ik.home_q)
        assert res.success, res.reason
        assert np.all(np.isfinite(res.q))
        assert np.all(res.q >= ik.lower) and np.all(res.q <= ik.upper)  # configuration limits
        pos, ang = pose_error(ik.forward(res.q), pose)
        assert pos < 1e-3 and math.degrees(ang) < 1.0


def test_ik_model_matches_the_scene_model(ik: IKSolver, rng: np.random.Generator) -> None:
    """The IK's kinematic copy puts the tcp where the composed scene model does (1e-9 m)."""
    sm = scene.build_model(None, with_robot=True)
    data = sm.make_data()
    adr = [sm.model.joint(j).qposadr[0] for j in robot.ARM_JOINTS]
    site = sm.model.site(robot.TCP_SITE).id
    for _ in range(10):
        q = rng.uniform(-3, 3, size=6)
        data.qpos[adr] = q
        mujoco.mj_kinematics(sm.model, data)
        ref = geo.make_transform(data.site_xmat[site].reshape(3, 3), data.site_xpos[site])
        np.testing.assert_allclose(ik.forward(q), ref, atol=1e-9)


def test_ik_unreachable_pose_is_a_result(ik: IKSolver) -> None:
    """Out of reach, inside the table, or non-finite: a failed IKResult with a reason and finite q, never an exception."""
    far = geo.make_transform(DOWN, [1.5, 0.0, 1.0])
    res = ik.solve(far, ik.home_q)
    assert not res.success and res.reason is not None and res.reason.startswith("unreachable")
    assert np.all(np.isfinite(res.q)) and res.position_error_m > 0.1
    under_table = geo.make_transform(DOWN, [-0.3, 0.0, 0.60])
    res = ik.solve(under_table, np.asarray(READY_QPOS))
    assert not res.success and res.reason is not None
    for bad in (np.full((4, 4), np.nan), np.eye(3)):
        res = ik.solve(bad, ik.home_q)
        assert not res.success and res.reason == "invalid target"
        assert np.all(np.isfinite(res.q))


def test_ik_reports_collisions(ik: IKSolver) -> None:
    """A reachable pose that puts the fingers into the turntable is rejected as a collision."""
    centre = scene.turntable_top_pose()[:3, 3]
    pose = geo.make_transform(
        DOWN, centre + np.array([0.0, 0.0, 0.01])
    )  # fingertips 1 cm below the top
    res = ik.solve(pose, ik.ready_seed(pose[:3, 3]))
    assert not res.success
    assert res.reason is not None and res.reason.startswith("collision")
    assert res.position_error_m < 1e-3  # it was reachable


# --------------------------------------------------------------------------- PID


def test_pid_holds_home_under_gravity(cube_scene: scene.Scene) -> None:
    """With the PID (and gravity feed-forward) the arm stays at `home` for 2 s: tcp within 1 mm, torques within the UR5e limits."""
    physics = ScenePhysics.from_scene(cube_scene)
    tcp0 = physics.tcp_pose()
    q0 = physics.arm_qpos()
    max_tau = np.zeros(6)
    for _ in range(20):
        physics.run(steps=50)
        max_tau = np.maximum(max_tau, np.abs(physics.arm_torque()))
    assert_no_warnings(physics.data)
    pos, ang = pose_error(tcp0, physics.tcp_pose())
    assert pos < 1e-3 and math.degrees(ang) < 0.1
    assert np.abs(physics.arm_qpos() - q0).max() < 1e-3
    assert np.all(max_tau <= np.asarray(UR5E_TORQUE_LIMITS_NM) + 1e-9)
    assert max_tau[1] > 10  # the shoulder is actually carrying the arm


def test_pid_settles_within_a_millimetre_after_a_move(
    cube_scene: scene.Scene, ik: IKSolver
) -> None:
    """After a 1.5 s min-jerk move to the ready pose and 0.3 s of settling, the tcp is within 1 mm of the FK target."""
    physics = ScenePhysics.from_scene(cube_scene)
    goal = np.asarray(READY_QPOS)
    path = np.stack([physics.arm_qpos(), goal])
    physics.run(tr.along_path(path, 1.5, physics.timestep_s))
    physics.run(steps=150)
    pos, ang = pose_error(ik.forward(goal), physics.tcp_pose())
    assert pos < 1e-3 and math.degrees(ang) < 0.1


def test_pid_clips_to_the_torque_limits() -> None:
    """A huge error saturates each joint at its UR5e torque limit (150 Nm base/shoulder/elbow, 28 Nm wrists)."""
    limits = np.asarray(UR5E_TORQUE_LIMITS_NM)
    pid = JointPID(PIDGains(), limits, 0.002)
    tau = pid.torque(np.zeros(6), np.zeros(6), np.full(6, 10.0), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(tau, limits)
    tau = pid.torque(np.zeros(6), np.zeros(6), np.full(6, -10.0), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(tau, -limits)
    with pytest.raises(InvalidValueError):
        PIDGains(kp=(1.0, 2.0))


# --------------------------------------------------------------------------- gripper


def test_gripper_opens_closes_and_reads_width() -> None:
    """In free air the gripper opens to 85 mm and closes to 0; the width readout is the pad opening."""
    physics = ScenePhysics.from_scene(None)
    physics.gripper.open()
    physics.run(steps=300)
    assert physics.gripper_width() == pytest.approx(0.085, abs=1e-3)
    physics.gripper.command_width(0.04)
    physics.run(steps=300)
    assert physics.gripper_width() == pytest.approx(0.04, abs=1e-3)
    physics.gripper.close()
    physics.run(steps=300)
    assert physics.gripper_width() < 1e-3


def test_gripper_closes_on_the_cube_and_reports_its_width(
    cube_run: tuple[ScenePhysics, GraspOutcome],
) -> None:
    """Closing on the 50 mm cube stops at 50 mm (pads on its faces), squeezing with the force limit."""
    physics, outcome = cube_run
    assert outcome.info["width_at_close_m"] == pytest.approx(0.050, abs=1.5e-3)
    assert physics.gripper_width() == pytest.approx(0.050, abs=1.5e-3)
    assert physics.gripper.squeeze_force(physics.data) == pytest.approx(
        physics.gripper.settings.grasp_force_n, rel=0.1
    )


def test_force_limited_squeeze_is_steady(ik: IKSolver) -> None:
    """Holding the 0.53 kg juice carton from the side, the squeeze neither chatters nor drifts:
    over 0.5 s the opening varies < 0.2 mm and the force stays at its limit (60 N)."""
    physics = ScenePhysics.from_scene(scene.sample_scene(8, names=["juice"]))
    outcome = execute_ranked(physics, oracle_grasps(physics, seed=8), target=1, ik=ik).outcome
    assert outcome.success, outcome
    widths, forces = [], []
    for _ in range(25):
        physics.run(steps=10)
        widths.append(physics.gripper_width())
        forces.append(physics.gripper.squeeze_force(physics.data))
    assert np.ptp(widths) < 2e-4
    assert np.allclose(forces, physics.gripper.settings.grasp_force_n, rtol=0.05)


# --------------------------------------------------------------------------- executor


def test_failure_reasons_are_the_fixed_set() -> None:
    """The outcome taxonomy is exactly the issue's seven reasons."""
    assert set(FAILURE_REASONS) == {
        "ik_unreachable",
        "collision_before_grasp",
        "empty_grasp",
        "slipped_during_lift",
        "dropped_during_hold",
        "wrong_object",
        "sim_unstable",
    }


def test_oracle_grasp_of_the_cube_succeeds(cube_run: tuple[ScenePhysics, GraspOutcome]) -> None:
    """The oracle grasp lifts the cube >= 10 cm and holds it 2 s between both fingers; the close
    settled (the fingers stopped) on the cube's 5 cm width, and alone on the turntable nothing
    else was disturbed or lifted."""
    physics, outcome = cube_run
    assert outcome.success and outcome.reason is None, outcome
    assert outcome.close["settled"] and 0.04 < outcome.close["width_m"] < 0.06, outcome.close
    assert outcome.disturbance_mm == {} and outcome.passengers == []
    assert outcome.lift_height_m > 0.10
    assert outcome.contacts["left"] == [1] and outcome.contacts["right"] == [1]
    assert outcome.phases["hold"] == pytest.approx(2.0, abs=0.01)
    assert outcome.sim_seconds == pytest.approx(sum(outcome.phases.values()), abs=1e-6)
    assert outcome.wall_seconds > 0
    assert physics.is_stable()
    assert json.loads(json.dumps(outcome.to_dict()))["success"] is True


def test_oracle_grasp_of_the_cola_succeeds(ik: IKSolver) -> None:
    """The oracle grasp of the cola can lifts it and holds it, with a wrist shake during the hold."""
    physics = ScenePhysics.from_scene(scene.sample_scene(1, names=["cola"]))
    z0 = physics.object_height(1)
    outcome = execute_ranked(
        physics,
        oracle_grasps(physics, seed=1),
        target=1,
        ik=ik,
        settings=ExecutionSettings(shake=True),
    ).outcome
    assert outcome.success, outcome
    assert physics.object_height(1) - z0 > 0.10


def test_execution_is_deterministic(cube_scene: scene.Scene, ik: IKSolver) -> None:
    """The same scene and grasp give the same physical outcome twice."""
    results = []
    for _ in range(2):
        physics = ScenePhysics.from_scene(cube_scene)
        grasp = oracle_grasps(physics)[0]
        out = execute(physics, grasp, target=1, ik=ik)
        results.append(
            (out.success, out.reason, out.lift_height_m, physics.object_pose(1).tobytes())
        )
    assert results[0] == results[1]


def test_grasp_at_empty_air_is_an_empty_grasp(cube_scene: scene.Scene, ik: IKSolver) -> None:
    """A top-down grasp 8 cm above an empty spot of the turntable closes on nothing: `empty_grasp`."""
    physics = ScenePhysics.from_scene(cube_scene)
    cube = physics.object_pose(1)[:3, 3]
    centre = physics.turntable_pose()[:3, 3]
    spot = centre - 0.1 * (cube - centre) / np.linalg.norm(cube - centre)
    grasp = Grasp(geo.make_transform(DOWN, spot + np.array([0.0, 0.0, 0.08])), width_m=0.06)
    out = execute(physics, grasp, target=1, ik=ik)
    assert not out.success and out.reason == "empty_grasp"
    assert physics.gripper_width() < 1e-3
    assert abs(out.lift_height_m) < 1e-3


def test_non_finite_grasp_raises_before_anything_moves(
    cube_scene: scene.Scene, ik: IKSolver
) -> None:
    """A NaN/Inf grasp pose (or width) raises a RedsimError and the simulation does not advance."""
    with pytest.raises(RedsimError):
        Grasp(np.full((4, 4), np.nan), width_m=0.05)
    physics = ScenePhysics.from_scene(cube_scene)
    grasp = Grasp(geo.make_transform(DOWN, [0.0, 0.0, 0.8]), width_m=0.05)
    qpos0 = physics.data.qpos.copy()
    for bad in (np.nan, np.inf):
        grasp.world_T_tcp[0, 3] = bad  # corrupted after construction
        with pytest.raises(RedsimError):
            execute(physics, grasp, ik=ik)
        assert physics.time_s == 0.0
        np.testing.assert_array_equal(physics.data.qpos, qpos0)
    with pytest.raises(RedsimError):
        execute(physics, grasp, ik=ik, target=7)  # unknown instance


def test_unreachable_grasp_is_ik_unreachable_and_nothing_moves(
    cube_scene: scene.Scene, ik: IKSolver
) -> None:
    """A grasp 1.2 m beyond the turntable returns `ik_unreachable` without stepping the simulation."""
    physics = ScenePhysics.from_scene(cube_scene)
    out = execute(physics, Grasp(geo.make_transform(DOWN, [1.2, 0.0, 0.8]), 0.05), ik=ik)
    assert out.reason == "ik_unreachable" and not out.success
    assert out.sim_seconds == 0.0 and physics.time_s == 0.0


def _cube_and_box_onto_box() -> tuple[ScenePhysics, Grasp]:
    """A cube and a box, and a grasp that drives the fingers 5 mm above the box's top
    (into it once they reach their length)."""
    physics = ScenePhysics.from_scene(scene.sample_scene(2, names=["cube", "box"]))
    box = physics.object_pose(2)
    top = max(
        physics.data.geom_xpos[g][2]
        for g in np.flatnonzero(physics.scene_model.instance_of_geom == 2)
    )
    rot = DOWN @ geo.rotation_z(0.3)
    return physics, Grasp(
        geo.make_transform(rot, [box[0, 3], box[1, 3], top + 0.005]), width_m=0.02
    )


def test_fingers_landing_on_another_object_is_a_collision(ik: IKSolver) -> None:
    """Fingers driven onto a non-target object during the approach give `collision_before_grasp`."""
    physics, grasp = _cube_and_box_onto_box()
    out = execute(physics, grasp, target=1, ik=ik)
    assert out.reason == "collision_before_grasp", out
    assert "finger" in out.detail or "pad" in out.detail
    hit = out.contacts_before_close[0]
    assert hit["instance"] == 2 and hit["peak_force_n"] > 20.0 and hit["phase"] == "approach"


def test_contacts_below_the_abort_force_are_recorded_and_the_run_goes_on(ik: IKSolver) -> None:
    """The same fingers-on-the-box motion with the protective stop raised out of reach: nothing
    aborts, every contact before the close is recorded with its geoms, the object's instance,
    the peak force and the phase, and the pushed box's displacement on the turntable is
    measured (the target's own is not)."""
    sc = scene.sample_scene(2, names=["cube", "box"])
    physics = ScenePhysics.from_scene(sc)
    box = physics.object_pose(2)
    top = max(
        physics.data.geom_xpos[g][2]
        for g in np.flatnonzero(physics.scene_model.instance_of_geom == 2)
    )
    rot = DOWN @ geo.rotation_z(0.3)
    grasp = Grasp(geo.make_transform(rot, [box[0, 3], box[1, 3], top + 0.005]), width_m=0.02)
    out = execute(physics, grasp, target=1, ik=ik, settings=ExecutionSettings(abort_force_n=1e9))
    assert out.reason != "collision_before_grasp", out
    assert "lift" in out.phases
    on_box = [c for c in out.contacts_before_close if c["instance"] == 2]
    assert on_box and {"robot", "other", "peak_force_n", "phase"} <= set(on_box[0])
    assert all(c["peak_force_n"] > 1.0 for c in on_box)
    assert set(out.disturbance_mm) == {"2"} and out.disturbance_mm["2"] >= 0.0


def test_plan_collision_sees_the_arm_meet_an_object_in_the_true_scene(
    cube_scene: scene.Scene, ik: IKSolver
) -> None:
    """The privileged path check passes the oracle's first reachable grasp of a lone cube
    (fingers may touch the target) and names the finger that a plan driving the fingers into
    a neighbouring box would push 1.5 cm into it, before anything moves."""
    from redsim.control.collision import plan_collision

    physics = ScenePhysics.from_scene(cube_scene)
    grasp = next(g for g in oracle_grasps(physics) if _reachable(physics, g, 0.0, ik))
    assert plan_collision(physics, plan(physics, grasp, turntable_angle_rad=0.0, ik=ik), 1) is None
    physics, onto_box = _cube_and_box_onto_box()
    qpos0 = physics.data.qpos.copy()
    hit = plan_collision(physics, plan(physics, onto_box, ik=ik), target=1)
    assert hit is not None and "obj2_box" in hit and ("finger" in hit or "pad" in hit)
    np.testing.assert_array_equal(physics.data.qpos, qpos0)  # a scratch copy: nothing moved


def test_the_protocol_stops_on_world_contacts_and_heavy_pushes_only() -> None:
    """first_collision: a brush of another object below abort_force_n is no collision, a push
    above it is; any world contact is one (unless the old protocol is asked for); the target
    never is."""
    from redsim.control.executor import first_collision
    from redsim.control.physics import RobotContact

    s = ExecutionSettings()
    brush = RobotContact("camera_collision", "obj2_box_collision_00", 2, 8.0)
    push = RobotContact("left_pad", "obj3_cola_collision_00", 3, 35.0)
    table = RobotContact("right_finger_collision", "turntable_platter", 0, 0.2)
    target = RobotContact("left_pad", "obj1_cube_collision_00", 1, 80.0)
    assert first_collision([brush, target], 1, s) is None
    assert first_collision([brush, push], 1, s) == push
    assert first_collision([table], 1, s) == table
    old = ExecutionSettings(abort_force_n=1.0, abort_on_world_contact=False)
    assert first_collision([table], 1, old) is None
    assert first_collision([brush], 1, old) == brush


def test_lifting_the_wrong_object_is_wrong_object(ik: IKSolver) -> None:
    """A good grasp of the box, judged with the cube as target, is `wrong_object`."""
    sc = scene.sample_scene(2, names=["cube", "box"])
    physics = ScenePhysics.from_scene(sc)
    out = execute_ranked(physics, oracle_grasps(physics, target=2), target=1, ik=ik).outcome
    assert out.reason == "wrong_object", out
    assert physics.object_height(2) - sc.objects[1].pos[2] > 0.1


def _reachable(physics: ScenePhysics, grasp: Grasp, angle: float, ik: IKSolver) -> bool:
    try:
        plan(physics, grasp, turntable_angle_rad=angle, ik=ik)
    except IKUnreachable:
        return False
    return True


def test_execute_turns_the_turntable_with_the_grasp(cube_scene: scene.Scene, ik: IKSolver) -> None:
    """Asked to turn the table by 0.6 rad first, the executor carries the grasp along and still succeeds."""
    physics = ScenePhysics.from_scene(cube_scene)
    target = physics.turntable_angle() + 0.6
    grasp = next(g for g in oracle_grasps(physics) if _reachable(physics, g, target, ik))
    out = execute(physics, grasp, target=1, turntable_angle_rad=target, ik=ik)
    assert out.success, out
    assert physics.turntable_angle() == pytest.approx(target, abs=0.01)
    assert out.phases["turntable"] > 0.5


# --------------------------------------------------------------------------- camera


def test_move_camera_to_matches_the_hemisphere_viewpoint(ik: IKSolver) -> None:
    """move_camera_to turns the table and moves the arm so the wrist camera is within 5 mm and 1 deg of
    render.viewpoint_pose(turntable, viewpoint); the objects ride the table without sliding."""
    physics = ScenePhysics.from_scene(scene.sample_scene(4, names=["cola", "box"]))
    tt_T_obj0 = geo.invert_transform(physics.turntable_pose()) @ physics.object_pose(1)
    for el, az in [(30.0, 0.0), (70.0, 90.0), (50.0, 225.0), (40.0, 180.0)]:
        move = move_camera_to(physics, el, az, ik=ik)
        assert move.reached, move
        vp = geo.Viewpoint(el, az)
        target = render.viewpoint_pose(physics.turntable_pose(), vp)
        pos, ang = pose_error(target, physics.wrist_camera_pose())
        assert pos < 5e-3 and math.degrees(ang) < 1.0, (el, az, pos, math.degrees(ang))
        assert (math.degrees(move.turntable_angle_rad) + az - 180.0 + 0.5) % 360.0 < 1.0
    tt_T_obj = geo.invert_transform(physics.turntable_pose()) @ physics.object_pose(1)
    assert np.linalg.norm(tt_T_obj[:3, 3] - tt_T_obj0[:3, 3]) < 0.005
    assert_no_warnings(physics.data)


def test_move_camera_rejects_viewpoints_off_the_hemisphere(ik: IKSolver) -> None:
    """An elevation outside (0, 89] deg or a NaN azimuth raises InvalidValueError before moving."""
    physics = ScenePhysics.from_scene(None)
    for el, az in [(95.0, 0.0), (-10.0, 0.0), (50.0, math.nan)]:
        with pytest.raises(InvalidValueError):
            move_camera_to(physics, el, az, ik=ik)
    assert physics.time_s == 0.0


def test_turntable_angle_for_puts_the_azimuth_on_the_arc() -> None:
    """The turntable angle satisfies a + theta = 180 deg (mod 360), nearest the current angle, within range."""
    for az in range(0, 360, 30):
        for current in (-5.0, 0.0, 2.0, 5.5):
            theta = turntable_angle_for(float(az), current, 2 * math.pi)
            assert abs(theta) <= 2 * math.pi
            assert (az + math.degrees(theta) - 180.0 + 1e-6) % 360.0 < 1e-5
            assert abs(theta - current) <= math.pi + 1e-9 or abs(current) > math.pi


# --------------------------------------------------------------------------- trajectories


def test_min_jerk_path_velocity_is_the_derivative_of_position() -> None:
    """along_path ends at rest on its last point, passes through the middle one, and qd matches
    finite differences of q (a smooth two-point move; a corner only changes direction)."""
    traj = tr.along_path(np.array([[0.0, 0.0], [1.0, -0.4]]), 1.0, 0.002)
    np.testing.assert_allclose(traj.q[-1], [1.0, -0.4], atol=1e-12)
    assert np.abs(traj.qd[-1]).max() < 1e-9
    fd = np.diff(traj.q, axis=0) / 0.002
    mid = 0.5 * (traj.qd[1:] + traj.qd[:-1])
    assert np.abs(fd - mid).max() < 1e-4
    assert np.abs(traj.qd).max() == pytest.approx(1.875 * 1.0, rel=1e-3)  # min-jerk peak speed
    assert traj.duration_s == pytest.approx(1.0)
    corner = tr.along_path(np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5]]), 1.0, 0.002)
    assert np.min(np.linalg.norm(corner.q - [0.5, 0.0], axis=1)) < 1e-3


def test_plan_cloud_collision_sees_the_arm_links_meet_seen_points(
    cube_scene: scene.Scene, ik: IKSolver
) -> None:
    """The cloud path check: no cloud or only support points pass; a blob of seen points
    where wrist 1 will be at the grasp is named, turned with the turntable to the plan's
    angle; the hand itself is not this check's business (the planners test it)."""
    import mujoco

    from redsim.control.collision import arm_link_geoms, plan_cloud_collision

    physics = ScenePhysics.from_scene(cube_scene)
    grasp = next(g for g in oracle_grasps(physics) if _reachable(physics, g, 0.0, ik))
    gp = plan(physics, grasp, turntable_angle_rad=0.5, ik=ik)
    names = {physics.model.geom(g).name for g in arm_link_geoms(physics)}
    assert "wrist_1_collision" in names and "forearm_tube_collision" in names
    assert not names & {"wrist_3_collision", "housing_collision", "left_pad"}
    assert plan_cloud_collision(physics, gp, np.zeros((0, 3))) is None
    top = physics.turntable_pose()[2, 3]
    support = np.array([[0.0, 0.0, top + 0.002], [0.05, 0.02, top + 0.004]])
    assert plan_cloud_collision(physics, gp, support) is None
    # where wrist 1 is at the grasp (after the turn), carried back to the current angle
    data = mujoco.MjData(physics.model)
    data.qpos[:] = physics.data.qpos
    data.qpos[physics.arm_qpos_adr] = gp.approach[-1]
    mujoco.mj_kinematics(physics.model, data)
    at_grasp = data.geom_xpos[physics.model.geom("wrist_1_collision").id].copy()
    assert at_grasp[2] > top + 0.02
    centre = physics.turntable_pose()[:3, 3]
    back = geo.rotation_z(-(0.5 - physics.turntable_angle()))
    blob = (
        (at_grasp - centre) @ back.T + centre + np.random.default_rng(0).normal(0, 0.003, (20, 3))
    )
    hit = plan_cloud_collision(physics, gp, blob)
    assert hit is not None and hit.startswith("wrist_1_collision / cloud")
    # the same blob below the support band is the support: ignored
    low = blob.copy()
    low[:, 2] = top + 0.005
    assert plan_cloud_collision(physics, gp, low) is None
