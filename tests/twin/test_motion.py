"""ruckig motion: limits hold (finite differences), goals are reached, lines stay straight, stops are smooth."""

import math

import numpy as np
import pytest

from twin.assets import baxter_urdf
from twin.kinematics import ArmKinematics, IKError
from twin.motion import ArmController, run
from twin.robot import READY_RIGHT, Baxter
from twin.trajectory import MotionLimits, plan_brake, plan_joint, plan_line, sample_trajectory
from twin.world import World

DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # gripper z pointing at the table
DT = 1e-3


@pytest.fixture()
def setup():
    with World() as world:
        robot = Baxter(world)
        kinematics = ArmKinematics(robot.urdf, base_position=robot.config.base_position)
        yield world, robot, kinematics, ArmController(world, robot, kinematics)


@pytest.fixture(scope="module")
def kinematics():
    return ArmKinematics(baxter_urdf())


def limits_of(kinematics) -> MotionLimits:
    return MotionLimits.from_urdf(kinematics.velocity_limits)


def assert_within_limits(q: np.ndarray, limits: MotionLimits, dt: float = DT) -> None:
    """Finite differences of sampled positions never exceed the velocity, acceleration and jerk limits."""
    velocity = np.diff(q, axis=0) / dt
    acceleration = np.diff(velocity, axis=0) / dt
    jerk = np.diff(acceleration, axis=0) / dt
    assert np.all(np.abs(velocity) <= limits.velocity * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(acceleration) <= limits.acceleration * (1 + 1e-3) + 1e-6)
    assert np.all(np.abs(jerk) <= limits.jerk * (1 + 1e-2) + 1e-3)
    assert np.abs(velocity).max() > 0.5 * limits.velocity.min() or np.abs(acceleration).max() > 0.1  # it moved


def test_joint_trajectories_respect_limits_and_reach_the_goal(kinematics):
    rng = np.random.default_rng(0)
    limits = limits_of(kinematics)
    for _ in range(5):
        q0, q1 = rng.uniform(kinematics.lower, kinematics.upper, size=(2, 7))
        dq0 = rng.uniform(-0.5, 0.5, size=7) * limits.velocity
        trajectory = plan_joint(q0, q1, limits, dq0=dq0)
        _, q, dq, _ = sample_trajectory(trajectory, DT)
        np.testing.assert_allclose(q[0], q0, atol=1e-12)
        np.testing.assert_allclose(dq[0], dq0, atol=1e-12)
        np.testing.assert_allclose(q[-1], q1, atol=1e-8)
        np.testing.assert_allclose(dq[-1], 0.0, atol=1e-8)
        assert_within_limits(q, limits)
        # time-optimal for its slowest joint: not padded beyond what the limits force
        slowest = np.max(np.abs(q1 - q0) / limits.velocity)
        assert trajectory.duration_s >= slowest


def test_speed_scale_slows_the_move(kinematics):
    limits = limits_of(kinematics)
    q0, q1 = np.zeros(7), np.full(7, 0.5)
    fast = plan_joint(q0, q1, limits).duration_s
    slow = plan_joint(q0, q1, limits.scaled(0.5)).duration_s
    assert slow == pytest.approx(2 * fast, rel=1e-6)
    with pytest.raises(ValueError, match="speed_scale"):
        limits.scaled(1.5)
    with pytest.raises(ValueError, match="acceleration_rad_s2"):
        MotionLimits(tuple(limits.velocity), acceleration_rad_s2=(1.0,) * 6)


def test_brake_reaches_rest_within_limits(kinematics):
    limits = limits_of(kinematics)
    dq0 = 0.9 * limits.velocity * np.array([1, -1, 1, -1, 1, -1, 1])
    trajectory = plan_brake(np.zeros(7), dq0, limits)
    _, q, dq, ddq = sample_trajectory(trajectory, DT)
    np.testing.assert_allclose(dq[-1], 0.0, atol=1e-8)
    np.testing.assert_allclose(ddq[-1], 0.0, atol=1e-8)
    assert_within_limits(q, limits)


def test_cartesian_line_is_straight_and_within_limits(kinematics):
    limits = limits_of(kinematics)
    q0 = kinematics.ik([0.6, -0.1, 0.85], DOWN, np.array(READY_RIGHT))
    start, quat = kinematics.fk(q0)
    goal = np.array([0.7, -0.3, 0.70])
    trajectory = plan_line(kinematics, q0, goal, None, limits, speed_m_s=0.15)
    _, q, dq, _ = sample_trajectory(trajectory, DT)
    assert_within_limits(q, limits)
    direction = (goal - start) / np.linalg.norm(goal - start)
    points = np.array([kinematics.fk(qi)[0] for qi in q[::10]])
    offsets = points - start
    deviation = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
    assert deviation.max() < 2e-4
    assert np.linalg.norm(kinematics.fk(q[-1])[0] - goal) < 1e-4
    rotations = [abs(kinematics.fk(qi)[1] @ quat) for qi in q[::50]]
    assert min(rotations) > np.cos(np.deg2rad(0.5) / 2)  # orientation held
    speeds = np.linalg.norm(np.diff(points, axis=0), axis=1) / (10 * DT)
    assert speeds.max() <= 0.15 * 1.01


def test_controller_tracks_a_line_in_simulation(setup):
    world, robot, kinematics, controller = setup
    run(controller.move_pose([0.6, -0.1, 0.85], DOWN, free_yaw=True))
    start = robot.gripper_pose("right")[0]
    goal = np.array([0.7, -0.3, 0.72])
    direction = (goal - start) / np.linalg.norm(goal - start)
    deviations = []
    motion = controller.move_line(goal, speed_m_s=0.2)
    for _ in motion:
        offset = robot.gripper_pose("right")[0] - start
        deviations.append(np.linalg.norm(offset - (offset @ direction) * direction))
    assert max(deviations) < 1e-3
    run(controller.hold(0.2))
    assert np.linalg.norm(robot.gripper_pose("right")[0] - goal) < 1e-3
    line = next(s for s in controller.motions if s.name == "move_line")
    assert line.ticks == math.ceil(len(deviations) / controller.config.measure_every)  # measured at 60 Hz
    assert 0 < line.max_cartesian_error_m < 2e-3 and 0 < line.rms_joint_error_rad <= line.max_joint_error_rad < 5e-3
    assert controller.stats.ticks == sum(s.ticks for s in controller.motions)
    assert set(controller.stats.summary()) >= {"max_joint_error_rad", "rms_cartesian_error_m"}


def test_interrupted_motion_stops_smoothly(setup):
    world, robot, kinematics, controller = setup
    q_goal = np.array(READY_RIGHT) + np.array([0.6, 0.4, -0.5, 0.5, 1.0, -0.6, 1.2])
    motion = controller.move_joints(q_goal)
    for _ in range(120):  # half a second: mid-move, at speed
        next(motion)
    motion.close()
    assert controller.moving and np.abs(robot.arm_state("right")[1]).max() > 0.2
    samples = []
    stop = controller.stop()
    for _ in stop:
        samples.append(robot.arm_state("right")[0])
    assert np.abs(robot.arm_state("right")[1]).max() < 1e-2
    assert not controller.moving
    q = np.array(samples)
    velocity = np.diff(q, axis=0) * 240
    acceleration = np.diff(velocity, axis=0) * 240
    assert np.all(np.abs(acceleration) <= controller.limits.acceleration * 1.1 + 0.05)  # measured: a smooth stop
    before = robot.arm_state("right")[0]
    run(controller.hold(0.5))
    assert np.abs(robot.arm_state("right")[0] - before).max() < 2e-3


def test_new_motion_continues_an_interrupted_one(setup):
    """A move started mid-motion blends from the moving reference instead of jerking to a stop."""
    world, robot, kinematics, controller = setup
    ready = np.array(READY_RIGHT)
    first = controller.move_joints(ready + 0.4)
    for _ in range(100):
        next(first)
    first.close()
    _, dq_before, _ = controller.reference()
    assert np.abs(dq_before).max() > 0.1
    stats = run(controller.move_joints(ready))
    assert stats.max_joint_error_rad < 5e-3
    np.testing.assert_allclose(robot.arm_state("right")[0], ready, atol=1e-3)


def test_bad_motion_requests_raise(setup):
    world, robot, kinematics, controller = setup
    with pytest.raises(ValueError, match="right_e1"):
        run(controller.move_joints(np.array([0, 0, 0, -1.0, 0, 0, 0])))
    with pytest.raises(ValueError, match="q_goal"):
        run(controller.move_joints(np.zeros(6)))
    with pytest.raises(IKError, match="reachable"):
        run(controller.move_line([1.8, -0.2, 0.8], DOWN))
    with pytest.raises(IKError):
        run(controller.move_pose([2.5, 0.0, 1.0], DOWN))
