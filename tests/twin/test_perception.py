"""The perception step: where the head camera sees an object, from its depth alone; corrected plans."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from twin.camera import CameraConfig, HeadCamera
from twin.execution import Execution, corrected_plan
from twin.perception import PointCloud, locate, look
from twin.primitives import ActionParams


@pytest.fixture(scope="module")
def scene():
    execution = Execution("stack_tower", 1)
    yield execution
    execution.close()


def camera(execution, **calibration) -> HeadCamera:
    config = CameraConfig(size=(16, 16), **calibration)
    return HeadCamera(execution.world, execution.robot, config, np.random.default_rng(0))


def test_the_camera_finds_the_object_near_where_the_robot_expects_it(scene):
    cam = camera(scene, calibration_residual_mm=0.0, calibration_residual_deg=0.0)
    truth = scene.true_targets
    centre = np.asarray(truth.object_position)
    others = [np.asarray(o["position"])[:2] for o in truth.obstacles + truth.extra] + [truth.goal_position[:2]]
    seen = locate(look(cam), centre[:2] + [0.03, -0.02], scene.context.table_z, exclude_xy=others)
    assert seen is not None
    assert np.hypot(*(seen.position - centre[:2])) < 0.008  # the top's centre, not the camera-facing side
    assert seen.top_z == pytest.approx(centre[2] + truth.object_size[2] / 2, abs=0.008)
    empty = locate(look(cam), [centre[0], centre[1] + 0.6], scene.context.table_z)  # bare table, or beyond it
    assert empty is None


def test_a_calibration_error_moves_what_the_camera_sees(scene):
    exact = camera(scene, calibration_residual_mm=0.0, calibration_residual_deg=0.0)
    np.testing.assert_allclose(exact.believed_pose()[0], exact.pose()[0], atol=1e-12)
    off = camera(scene, calibration_residual_mm=5.0, calibration_residual_deg=1.0)
    assert np.linalg.norm(off.believed_pose()[0] - off.pose()[0]) > 1e-4
    assert np.array_equal(off.believed_pose()[1], off.believed_pose()[1])  # drawn once per camera
    # the residual is drawn apart from the noise stream: the frames are the same whether it was drawn or not
    plain = camera(scene, calibration_residual_mm=5.0, calibration_residual_deg=1.0)
    np.testing.assert_array_equal(off.capture().depth, plain.capture().depth)


def test_a_point_cloud_puts_each_pixel_back_where_it_was_seen(scene):
    cam = camera(scene, calibration_residual_mm=0.0, calibration_residual_deg=0.0)
    cfg = cam.config
    point = np.asarray(scene.true_targets.object_position)
    (uv,), (z,) = cam.project(point[None])
    region = (int(uv[0]) - 1, int(uv[1]) - 1, int(uv[0]) + 2, int(uv[1]) + 2)  # 3x3 px around it
    depth = np.full((3, 3), round(z * 1000), np.uint16)
    cloud = PointCloud.from_frame(depth, region, cfg.focal_px, cfg.principal_point, cam.pose())
    assert np.linalg.norm(cloud.points[1, 1] - point) < 0.003  # a pixel's width and a mm of depth away


def test_a_corrected_plan_moves_the_aim_and_the_grasp_height():
    execution = Execution("pick_place", 0)
    try:
        targets, params = execution.targets, execution.params
        moved, same = corrected_plan("pick_place", targets, params, (0.02, -0.01, -0.03))
        np.testing.assert_allclose(moved.object_position[:2], np.asarray(targets.object_position[:2]) + [0.02, -0.01])
        bottom = lambda t: t.object_position[2] - t.object_size[2] / 2  # noqa: E731
        assert bottom(moved) == pytest.approx(bottom(targets))  # the object still stands on the table
        assert moved.object_size[2] == pytest.approx(targets.object_size[2] - 0.03)  # its top 3 cm lower
        assert same == params and moved is not targets  # a copy; the grasp's parameters as they were
        _, pushed = corrected_plan("push", targets, replace(ActionParams(), push_contact_height_m=0.05), (0, 0, -0.03))
        assert pushed.push_contact_height_m == pytest.approx(0.02)  # a push's dz moves its contact
    finally:
        execution.close()
