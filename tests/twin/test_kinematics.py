"""Pinocchio kinematics of the Baxter arm: FK agrees with PyBullet, IK reaches, fails loudly, respects limits."""

import numpy as np
import pinocchio as pin
import pytest

from twin.assets import baxter_urdf
from twin.kinematics import ArmKinematics, IKError, rest_configuration
from twin.robot import TUCKED_LEFT, Baxter, BaxterConfig
from twin.world import World


@pytest.fixture(scope="module")
def robot():
    with World() as world:
        yield Baxter(world, BaxterConfig(active_sides=("right", "left")))


@pytest.fixture(scope="module", params=["right", "left"])
def arm(request, robot):
    return ArmKinematics(robot.urdf, side=request.param, base_position=robot.config.base_position)


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle between two (x, y, z, w) quaternions (PyBullet's are float32-normalised)."""
    ra, rb = (pin.Quaternion(*(q / np.linalg.norm(q))[[3, 0, 1, 2]]).toRotationMatrix() for q in (a, b))
    return float(np.linalg.norm(pin.log3(ra.T @ rb)))


def test_fk_matches_pybullet(robot, arm):
    rng = np.random.default_rng(0)
    client, side = robot.world.client, arm.side
    for _ in range(20):
        q = rng.uniform(arm.lower, arm.upper)
        for joint, value in zip(robot.arm_ids[side], q):
            client.resetJointState(robot.id, joint, value)
        position, quat = robot.world.link_pose("baxter", f"{side}_gripper")
        fk_position, fk_quat = arm.fk(q)
        assert np.abs(fk_position - position).max() < 1e-6
        assert quat_angle(fk_quat, quat) < 1e-6
    robot.reset()


def test_a_frozen_arm_stays_where_kinematics_puts_it():
    """The default twin freezes the idle left arm in the physics model: its frames are where FK says."""
    with World() as world:
        robot = Baxter(world)
        assert robot.sides == ("right",)
        left = ArmKinematics(robot.urdf, side="left", base_position=robot.config.base_position)
        world.step(240)
        position, quat = world.link_pose("baxter", "left_gripper")
        fk_position, fk_quat = left.fk(np.array(TUCKED_LEFT))
        assert np.abs(fk_position - position).max() < 1e-6 and quat_angle(fk_quat, quat) < 1e-6
        np.testing.assert_array_equal(robot.arm_state("left")[0], TUCKED_LEFT)
        with pytest.raises(ValueError, match="left arm is frozen.*active_sides"):
            robot.command_arm("left", np.array(TUCKED_LEFT))


@pytest.mark.parametrize("detail, coarse", [("auto", True), ("coarse", True), ("fine", False)])
def test_visual_detail_picks_the_visual_meshes_only(detail, coarse):
    with World() as world:  # headless: auto means coarse
        robot = Baxter(world, BaxterConfig(visual_detail=detail))
        text = robot.physics_urdf.read_text()
    assert ("meshes_coarse/" in text) == coarse
    assert "meshes/torso/base_link_collision.obj" in text  # collisions always keep the fine meshes


def test_limits_match_pybullet(robot, arm):
    np.testing.assert_allclose(arm.lower, robot.lower[arm.side])
    np.testing.assert_allclose(arm.upper, robot.upper[arm.side])
    np.testing.assert_allclose(arm.velocity_limits, robot.velocity_limits[arm.side])


def test_ik_reaches_random_targets_within_limits(arm):
    rng = np.random.default_rng(1)
    q0 = rest_configuration(arm.side)
    errors = []
    for _ in range(20):
        q_goal = rng.uniform(arm.lower, arm.upper)
        position, quat = arm.fk(q_goal)
        q = arm.ik(position, quat, q0, rng=rng)
        assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
        reached_position, reached_quat = arm.fk(q)
        assert np.linalg.norm(reached_position - position) <= 1e-3
        assert quat_angle(reached_quat, quat) <= np.deg2rad(1.0)
        errors.append(arm.pose_error(q, position, quat))
    pos_err, rot_err = np.median(errors, axis=0)
    assert pos_err < 1e-5 and rot_err < 1e-4  # iterates to ~1e-5, not just to the acceptance bound


def test_ik_warm_start_stays_near_the_current_configuration(arm):
    """A small target change from the current pose moves the joints a little, not to another branch."""
    q0 = rest_configuration(arm.side)
    position, quat = arm.fk(q0)
    q = arm.ik(position + np.array([0.01, -0.01, 0.01]), quat, q0)
    assert np.abs(q - q0).max() < 0.1


def test_ik_free_yaw_and_position_only():
    arm = ArmKinematics(baxter_urdf())
    q0 = rest_configuration("right")
    down = np.array([1.0, 0.0, 0.0, 0.0])  # x-axis half turn: gripper z points down
    q = arm.ik([0.65, -0.2, 0.75], down, q0, free_yaw=True)
    position, quat = arm.fk(q)
    assert np.linalg.norm(position - [0.65, -0.2, 0.75]) < 1e-4
    z = arm.placement(q).rotation[:, 2]
    assert np.arccos(np.clip(-z[2], -1, 1)) < np.deg2rad(0.1)
    q = arm.ik([0.6, -0.3, 0.9], None, q0)
    assert np.linalg.norm(arm.fk(q)[0] - [0.6, -0.3, 0.9]) < 1e-4


def test_unreachable_target_raises_with_best_error():
    arm = ArmKinematics(baxter_urdf())
    q0 = rest_configuration("right")
    with pytest.raises(IKError, match="mm") as info:
        arm.ik([2.5, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], q0)
    err = info.value
    assert err.position_error_m > 1.0  # the arm reaches ~1.3 m from the shoulder; 2.5 m stays > 1 m off
    assert err.orientation_error_rad >= 0.0
    assert err.q_best.shape == (7,)
    assert np.all(err.q_best >= arm.lower) and np.all(err.q_best <= arm.upper)
    np.testing.assert_allclose(arm.pose_error(err.q_best, [2.5, 0.0, 1.0], [0, 0, 0, 1])[0], err.position_error_m)


def test_bad_inputs_name_the_argument():
    arm = ArmKinematics(baxter_urdf())
    q0 = rest_configuration("right")
    with pytest.raises(ValueError, match="position"):
        arm.ik([0.6, 0.0], [0, 0, 0, 1], q0)
    with pytest.raises(ValueError, match="quaternion"):
        arm.ik([0.6, 0.0, 0.8], [0, 0, 0, 0], q0)
    with pytest.raises(ValueError, match="q0"):
        arm.ik([0.6, 0.0, 0.8], [0, 0, 0, 1], q0[:6])
    with pytest.raises(ValueError, match="side"):
        ArmKinematics(baxter_urdf(), side="middle")
    with pytest.raises(FileNotFoundError, match="nowhere.urdf"):
        ArmKinematics("nowhere.urdf")
