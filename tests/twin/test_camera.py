"""The head camera sees the table top-down where the geometry says, and its depth behaves like an Xtion's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import ndimage

from twin.bullet import pybullet
from twin.camera import (
    CameraConfig,
    DepthNoiseConfig,
    HeadCamera,
    SensorClock,
    axial_sigma,
    boxes_outside_view,
    pixel_normal,
    sense_depth,
    sense_rgb,
)
from twin.domain import Domain
from twin.robot import READY_RIGHT, Baxter, BaxterConfig
from twin.world import World

TABLE_TOP = 0.626
CENTRE = np.array([0.65, -0.20, TABLE_TOP])
# The left arm folded to its side (the default tuck crosses in front of the head camera).
LEFT_CLEAR = (0.5, -1.0, -1.19, 1.94, 0.67, 1.03, -0.50)
IDEAL = dict(noise=None, rgb_noise_std=0.0)


class Scene:
    """Baxter at a table with a tall red box on the workspace centre, a flat blue block and a green marker."""

    def __init__(self) -> None:
        self.world = World()
        self.robot = Baxter(self.world, BaxterConfig(ready={"right": READY_RIGHT, "left": LEFT_CLEAR}))
        self.table = self.box("table", (0.40, 0.60, 0.02), (0.85, -0.20, TABLE_TOP - 0.02), (0.62, 0.47, 0.32))
        self.tower = self.box("tower", (0.03, 0.03, 0.075), CENTRE + (0, 0, 0.075), (0.85, 0.1, 0.1))
        self.block = self.box("block", (0.04, 0.04, 0.02), (0.56, -0.08, TABLE_TOP + 0.02), (0.1, 0.2, 0.9))
        self.marker_top = np.array([0.74, -0.33, TABLE_TOP + 0.002])
        self.marker = self.box("marker", (0.01, 0.01, 0.001), self.marker_top - (0, 0, 0.001), (0.1, 0.9, 0.1))

    def box(self, name: str, half, position, rgb) -> int:
        c = self.world.client
        visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=list(half), rgbaColor=[*rgb, 1.0])
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(half))
        return self.world.add_body(name, c.createMultiBody(0.0, shape, visual, list(position)))

    def camera(self, rng: int = 0, domain: Domain | None = None, **config) -> HeadCamera:
        return HeadCamera(self.world, self.robot, CameraConfig(**config), rng=rng, domain=domain)


@pytest.fixture(scope="module")
def scene():
    s = Scene()
    yield s
    s.world.close()


@pytest.fixture(scope="module")
def full_frame(scene):
    """Ideal full 640x480 rendering with segmentation: (rgb, depth m, segmentation)."""
    return scene.camera(full_frame=True, segmentation=True, **IDEAL).render()


def crop_of(image: np.ndarray, region=(220, 160, 444, 384)) -> np.ndarray:
    x0, y0, x1, y1 = region
    return image[y0:y1, x0:x1]


# --- geometry --------------------------------------------------------------------------------
def test_workspace_centre_projects_to_the_centre_of_the_fino_crop(scene):
    uv, z = scene.camera().project(CENTRE[None])
    assert np.allclose(uv[0], (332, 272), atol=3.0), uv
    assert 1.0 < z[0] < 1.5  # about 1.2 m from the head


def test_a_marker_appears_at_its_projected_pixel(scene, full_frame):
    _, _, seg = full_frame
    rows, cols = np.nonzero(seg == scene.marker)
    assert len(rows) > 10
    seen = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres in image coordinates
    uv, _ = scene.camera().project(scene.marker_top[None])
    assert np.linalg.norm(seen - uv[0]) < 1.0, (seen, uv[0])


def test_the_view_is_top_down_with_the_robot_side_at_the_top(scene):
    cam = scene.camera()
    _, rotation = cam.pose()
    assert rotation[2, 2] < -0.9  # the optical axis points steeply down
    (near_u, near_v), (far_u, far_v) = cam.project(np.array([[0.5, -0.2, TABLE_TOP], [0.9, -0.2, TABLE_TOP]]))[0]
    assert near_v < far_v  # the table edge at the robot is higher in the image than the far side


def test_crop_rendering_equals_the_crop_of_the_full_frame(scene, full_frame):
    rgb_full, depth_full, _ = full_frame
    rgb, depth, _ = scene.camera(**IDEAL).render()
    assert rgb.shape == (224, 224, 3)
    assert np.mean(np.any(rgb != crop_of(rgb_full), axis=-1)) < 1e-3
    finite = np.isfinite(depth)
    assert np.array_equal(finite, np.isfinite(crop_of(depth_full)))
    assert np.allclose(depth[finite], crop_of(depth_full)[finite], atol=1e-4)


def test_a_lower_resolution_crop_is_the_resampled_full_crop(scene, full_frame):
    rgb, depth, _ = scene.camera(size=(112, 112), **IDEAL).render()
    full = crop_of(full_frame[0]).astype(float).reshape(112, 2, 112, 2, 3).mean(axis=(1, 3))
    error = np.abs(rgb - full).max(axis=-1)
    assert np.median(error) <= 2.0
    assert np.mean(error < 20) > 0.95  # the rest are object edges, sampled at other points


def test_the_box_on_the_workspace_centre_is_in_the_crop_and_nearer_than_the_table(scene):
    cam = scene.camera(segmentation=True, size=(112, 112))
    frame = cam.capture()
    assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (112, 112, 3)
    assert frame.depth.dtype == np.uint16 and frame.depth.shape == (112, 112)
    tower = frame.segmentation == scene.tower
    table = (frame.segmentation == scene.table) & (frame.depth > 0)
    assert tower.sum() > 100 and table.sum() > 1000
    rows, cols = np.nonzero(tower)
    assert 20 < rows.mean() < 92 and 20 < cols.mean() < 92  # well inside the crop
    tower_mm = np.median(frame.depth[tower & (frame.depth > 0)])
    assert tower_mm < np.median(frame.depth[table]) - 80  # its top is 15 cm nearer the camera


def test_depth_is_the_true_distance_within_the_noise(scene):
    cam = scene.camera(rng=3)
    frame, (_, ideal, seg) = cam.capture(), scene.camera(segmentation=True, **IDEAL).render()
    position, rotation = cam.pose()
    # Ground truth: where each pixel's ray (through its centre) meets the table-top plane.
    rng = np.random.default_rng(0)
    finite = np.where(np.isfinite(ideal), ideal, 10.0)
    flat = ndimage.maximum_filter(finite, 5) - ndimage.minimum_filter(finite, 5) < 0.01  # top, not front face
    rows, cols = np.nonzero(ndimage.binary_erosion(seg == scene.table, iterations=3) & flat)
    pick = rng.choice(len(rows), 400, replace=False)
    rows, cols = rows[pick], cols[pick]
    f, (cx, cy) = cam.config.focal_px, cam.config.principal_point
    x0, y0 = cam.config.region[:2]
    rays = np.stack([(x0 + cols + 0.5 - cx) / f, (y0 + rows + 0.5 - cy) / f, np.ones(len(rows))], 1) @ rotation.T
    true_z = (TABLE_TOP - position[2]) / rays[:, 2]  # the rays have unit optical-axis component
    assert np.allclose(ideal[rows, cols], true_z, atol=1e-3)  # TinyRenderer's float rasteriser: ~0.4 mm here
    measured = frame.depth[rows, cols] / 1000.0
    valid = measured > 0
    assert valid.mean() > 0.97
    noise = cam.config.noise
    step = true_z**2 * noise.disparity_step_px / (cam.config.focal_px * noise.baseline_m)
    error = np.abs(measured - true_z)[valid]
    assert np.mean(error < 4 * axial_sigma(true_z, noise)[valid] + step[valid] + 1e-3) > 0.98
    assert abs(np.mean(measured[valid] - true_z[valid])) < 1e-3  # unbiased


# --- the noise model ---------------------------------------------------------------------------
def test_depth_noise_grows_with_range_as_the_model_says():
    config, rng = CameraConfig(), np.random.default_rng(1)
    spreads = []
    for z in (0.8, 1.5, 2.5, 3.3):
        reading = sense_depth(np.full((128, 128), z), config, rng) / 1000.0
        valid = reading[reading > 0]
        step = z**2 * config.noise.disparity_step_px / (config.focal_px * config.noise.baseline_m)
        expected = np.sqrt(axial_sigma(z, config.noise) ** 2 + step**2 / 12)
        assert 0.6 * expected < valid.std() < 1.5 * expected, (z, valid.std(), expected)
        spreads.append(valid.std())
    assert np.all(np.diff(spreads) > 0)


def test_depth_is_quantised_in_disparity_steps_that_grow_as_z_squared():
    config = dataclasses.replace(CameraConfig(), noise=DepthNoiseConfig(axial_sigma_m=0.02, axial_sigma_quadratic=0.0))
    for z in (1.0, 3.0):
        values = np.unique(sense_depth(np.full((64, 64), z), config, np.random.default_rng(2)))
        gaps = np.diff(values[values > 0]).astype(float)
        step_mm = 1000 * z**2 * config.noise.disparity_step_px / (config.focal_px * config.noise.baseline_m)
        assert abs(np.median(gaps) - step_mm) <= max(1.0, 0.1 * step_mm), (z, np.median(gaps), step_mm)


def test_nothing_is_read_outside_the_sensor_range():
    config = CameraConfig()
    z = np.array([[0.2, 0.39, 0.5, 3.4, 3.6, np.inf]])
    for noise in (None, DepthNoiseConfig(edge_dropout=0.0, dropout=0.0)):
        reading = sense_depth(z, dataclasses.replace(config, noise=noise), np.random.default_rng(0))
        assert reading[0, 0] == reading[0, 1] == reading[0, 4] == reading[0, 5] == 0
        assert abs(int(reading[0, 2]) - 500) < 10 and abs(int(reading[0, 3]) - 3400) < 200


def test_pixels_go_missing_at_object_edges(scene):
    cam = scene.camera(rng=4)
    frame, ideal = cam.capture(), scene.camera(**IDEAL).render()[1]
    finite = np.where(np.isfinite(ideal), ideal, 10.0)
    spread = ndimage.maximum_filter(finite, 3) - ndimage.minimum_filter(finite, 3)
    edges, flat = spread > 0.02, (spread < 0.005) & np.isfinite(ideal)
    assert edges.sum() > 200
    missing = frame.depth == 0
    assert missing[edges].mean() > 0.5
    assert missing[flat].mean() < 0.01


# --- determinism and timing ----------------------------------------------------------------------
def test_same_seed_gives_identical_frames_and_another_seed_does_not(scene):
    a, b, c = (scene.camera(rng=seed, size=(64, 64)) for seed in (5, 5, 6))
    frames_a, frames_b = [a.capture() for _ in range(2)], [b.capture() for _ in range(2)]
    for fa, fb in zip(frames_a, frames_b):
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.depth, fb.depth)
    assert not np.array_equal(frames_a[0].depth, frames_a[1].depth)  # fresh noise every frame
    assert not np.array_equal(c.capture().depth, frames_a[0].depth)


def test_frames_are_taken_at_the_configured_rate_on_the_simulation_clock(scene):
    world = scene.world
    for rate in (10.0, 7.0):
        cam = scene.camera(size=(8, 8), rate_hz=rate)
        cam.start_clock()
        t0, frames = world.time_s, []
        poll = lambda w: frames.append(cam.poll())  # noqa: E731
        poll(world)
        world.on_step(poll)
        world.step(240)
        world.remove_on_step(poll)
        times = np.array([f.t for f in frames if f is not None]) - t0
        expected = np.arange(len(times)) / rate
        assert len(times) == int(rate) + 1
        assert np.all(times >= expected - 1e-9) and np.all(times - expected < world.config.timestep_s)
        if rate == 10.0:
            assert np.allclose(times, expected, atol=1e-9)  # 24 ticks per frame: exact


def test_the_clock_skips_instants_missed_between_polls():
    clock = SensorClock(10.0, t0=1.0)
    assert clock.due(1.0) and not clock.due(0.99)
    clock.tick(1.35)  # polled late: 1.1, 1.2 and 1.3 are gone
    assert clock.next_time == pytest.approx(1.4)


# --- rendering only what is seen ---------------------------------------------------------------
def test_culling_robot_shapes_never_changes_the_image_and_restores_colours(scene):
    world, robot = scene.world, scene.robot
    culled, plain = scene.camera(size=(64, 64), **IDEAL), scene.camera(size=(64, 64), cull_robot_links=False, **IDEAL)
    single = [v[1] for v in world.client.getVisualShapeData(robot.id)]
    single = [link for link in set(single) if single.count(link) == 1]
    before = {v[1]: v[7] for v in world.client.getVisualShapeData(robot.id) if v[1] in single}
    rng = np.random.default_rng(7)
    hidden = never_seen = 0
    try:
        for _ in range(3):
            for side in robot.sides:
                for joint, q in zip(robot.arm_ids[side], rng.uniform(robot.lower[side], robot.upper[side])):
                    world.client.resetJointState(robot.id, joint, q)
            hidden += len(culled._culler.outside(*culled.pose(), culled.config))
            (rgb_a, depth_a, _), (rgb_b, depth_b, _) = culled.render(), plain.render()
            assert np.array_equal(rgb_a, rgb_b) and np.array_equal(depth_a, depth_b)
            never_seen += len(culled._culler._never_seen)
    finally:
        robot.reset()
    assert hidden > 0 and never_seen > 0  # the test did exercise both kinds of culling
    after = {v[1]: v[7] for v in world.client.getVisualShapeData(robot.id) if v[1] in single}
    assert after == before


def test_box_culling_geometry():
    config = CameraConfig()
    cube = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=float) * 0.1 - 0.05
    ahead = cube + (0.0, 0.05, 1.0)  # on the optical axis, 1 m ahead: in the crop
    left = cube + (-0.5, 0.0, 1.0)  # 27 deg off to the side: outside the crop
    behind = cube + (0.0, 0.0, -1.0)
    around = cube * 20  # the camera inside a 2 m box
    out = boxes_outside_view(np.stack([ahead, left, behind, around]), config)
    assert out.tolist() == [False, True, True, False]


# --- the domain's share: lighting and mount jitter --------------------------------------------------
def test_domain_lighting_and_mount_jitter_reach_the_camera(scene):
    nominal = scene.camera(size=(32, 32), **IDEAL)
    dim = scene.camera(size=(32, 32), domain=Domain(light_ambient=0.2, light_diffuse=0.2), **IDEAL)
    assert dim.render()[0].mean() < 0.7 * nominal.render()[0].mean()
    moved = scene.camera(domain=Domain(camera_offset_m=(0.0, 0.0, 0.01), camera_rotation_deg=(0.0, 1.0, 0.0)))
    (p0, r0), (p1, r1) = nominal.pose(), moved.pose()
    assert np.linalg.norm(p1 - p0) == pytest.approx(0.01, abs=1e-6)
    assert np.degrees(np.arccos(np.clip(r0[:, 2] @ r1[:, 2], -1, 1))) == pytest.approx(1.0, abs=1e-3)


def test_the_config_round_trips_through_the_episode_meta():
    import json

    config = CameraConfig(size=(64, 64), rate_hz=5.0, noise=DepthNoiseConfig(dropout=0.01))
    meta = json.loads(json.dumps(config.to_meta()))
    assert meta["region"] == [220, 160, 444, 384] and meta["size"] == [64, 64]
    assert CameraConfig.from_meta(meta) == config
    assert CameraConfig(full_frame=True).to_meta()["size"] == [640, 480]
    with pytest.raises(ValueError, match="zoom"):
        CameraConfig.from_meta({**meta, "zoom": 2})


def test_bad_configuration_is_named(scene):
    with pytest.raises(ValueError, match="region"):
        CameraConfig(region=(600, 160, 700, 384))
    with pytest.raises(ValueError, match="clip_near_m"):
        CameraConfig(min_range_m=0.01)
    with pytest.raises(KeyError, match="no_such_link"):
        scene.camera(mount_link="no_such_link")


def test_pixel_noise_is_standard_normal_and_colour_noise_has_its_deviation():
    rng = np.random.default_rng(0)
    z = pixel_normal(rng, (400, 500)).astype(np.float64)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs(np.mean(np.abs(z) > 1.96) - 0.05) < 0.003  # Gaussian tails, not merely unit variance
    grey = np.full((200, 200, 3), 128, np.uint8)
    noisy = sense_rgb(grey, 2.0, rng).astype(np.float64) - 128
    assert abs(noisy.mean()) < 0.02 and abs(noisy.std() - np.sqrt(4 + 1 / 12)) < 0.05  # plus rounding's 1/12
    assert sense_rgb(grey, 0.0, rng) is grey
    dark = sense_rgb(np.zeros((50, 50, 3), np.uint8), 2.0, rng)
    assert dark.min() == 0 and dark.max() < 20 and dark.dtype == np.uint8  # clipped, not wrapped around


# --- the hand window -------------------------------------------------------------------------
def test_the_hand_window_is_the_full_image_around_the_gripper(scene):
    # the full frame of this instant (other tests step the world after the module's `full_frame` is drawn)
    full_frame = scene.camera(full_frame=True, **IDEAL).render()
    cam = scene.camera(hand_window_px=72, hand_size=72, **IDEAL)
    uv, _ = cam.project(scene.robot.gripper_pose("right")[0][None])
    region, rgb, depth = cam.render_hand()
    x0, y0, x1, y1 = region
    assert (x1 - x0, y1 - y0) == (72, 72) and rgb.shape == (72, 72, 3)
    inside = 36 <= uv[0, 0] <= 640 - 36 and 36 <= uv[0, 1] <= 480 - 36
    if inside:  # centred on the gripper's end point (else shifted into the image)
        assert np.allclose(((x0 + x1) / 2, (y0 + y1) / 2), uv[0], atol=1.0)
    assert np.mean(np.any(rgb != crop_of(full_frame[0], region), axis=-1)) < 1e-3
    finite = np.isfinite(depth)
    assert np.allclose(depth[finite], crop_of(full_frame[1], region)[finite], atol=1e-4)
    frame = cam.capture()
    assert frame.hand.region == region and frame.hand.depth.dtype == np.uint16
    assert scene.camera().capture().hand is None  # none unless asked for


def test_the_hand_window_is_shifted_to_lie_inside_the_image():
    config = CameraConfig(hand_window_px=72)
    assert config.hand_region((10.0, 470.0)) == (0, 408, 72, 480)
    assert config.hand_region((700.0, -5.0)) == (568, 0, 640, 72)
    assert config.hand_region((320.4, 240.6)) == (284, 205, 356, 277)
    with pytest.raises(ValueError, match="hand_window_px"):
        CameraConfig(hand_window_px=500)
