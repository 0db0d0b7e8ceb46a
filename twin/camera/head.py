"""The head RGB-D camera: an Asus Xtion Pro-like sensor on Baxter's head, looking down at the table.

The camera renders headless with PyBullet's TinyRenderer and only what is stored: by default
the FINO-Net crop (220,160)-(444,384) of the 640x480 image, rendered directly through an
off-centre frustum (the projection matrix of that sub-window), at the stored resolution.
Robot visual shapes outside the view frustum are hidden while rendering (the image is unchanged;
the decimated Baxter is most of the triangles). Depth is the optical-axis distance (like the
Xtion's), converted to uint16 millimetres with a Kinect/Xtion-like noise model
(`DepthNoiseConfig`). `SensorClock` keeps frames on the simulation clock: frame i at t0 + i/rate.

Frames: optical frame x right, y down, z forward (ROS convention); pixel (u, v) has its
centre at (u + 0.5, v + 0.5) in continuous image coordinates of the full 640x480 image.
"""

from __future__ import annotations

import dataclasses
import math
from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from twin.bullet import pybullet
from twin.camera.config import CameraConfig
from twin.camera.culling import ShapeCuller
from twin.camera.noise import sense_depth, sense_rgb
from twin.domain import Domain
from twin.robot import Baxter, gripper_frame
from twin.world import World


@dataclass
class Frame:
    """One head-camera frame."""

    t: float
    """Simulation time of the capture, s."""
    rgb: np.ndarray
    """(H, W, 3) uint8 colour."""
    depth: np.ndarray
    """(H, W) uint16 depth along the optical axis, mm; 0 = no reading."""
    segmentation: np.ndarray | None = None
    """(H, W) int32 PyBullet segmentation (body unique id per pixel, -1 = background), when asked for."""
    hand: View | None = None
    """The hand-centred window, when the camera renders one (`CameraConfig.hand_window_px`)."""


@dataclass
class View:
    """A window of the head camera's image: the one around the gripper, rendered beside the crop at the same
    instant, or a perception step's full-resolution still."""

    region: tuple[int, int, int, int]
    """(x0, y0, x1, y1) of the 640x480 image it covers (the hand's: placed by forward kinematics)."""
    rgb: np.ndarray
    """(h, h, 3) uint8 colour."""
    depth: np.ndarray
    """(h, h) uint16 depth, mm; 0 = no reading."""


_CLOCK_SLACK_S = 1e-9  # steps x timestep and t0 + i / rate differ by float rounding only


@dataclass
class SensorClock:
    """Sampling instants of a sensor on the simulation clock: sample i is due at t0 + i / rate_hz.

    Poll `due(t)` at t0 and after every physics tick; with a rate that divides the physics rate
    (10 Hz of 240 Hz) every sample lands exactly on its instant, otherwise on the first tick after it.
    """

    rate_hz: float
    t0: float = 0.0
    count: int = 0
    """Index of the next sample."""

    @property
    def next_time(self) -> float:
        return self.t0 + self.count / self.rate_hz

    def due(self, t: float) -> bool:
        """True once `t` reaches the next sampling instant (within float rounding of the physics clock)."""
        return t + _CLOCK_SLACK_S >= self.next_time

    def tick(self, t: float) -> None:
        """A sample was taken at `t`: the next one is the first instant after `t` (missed instants are skipped)."""
        self.count = max(self.count + 1, math.floor((t + _CLOCK_SLACK_S - self.t0) * self.rate_hz) + 1)


def frustum_matrix(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    """OpenGL's glFrustum matrix (row-major 4x4): an off-centre perspective projection."""
    return np.array(
        [
            [2 * near / (right - left), 0, (right + left) / (right - left), 0],
            [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
            [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0, 0, -1, 0],
        ]
    )


def linearise_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] -> eye-space depth, m (inf where nothing was drawn)."""
    buffer = np.asarray(buffer, dtype=np.float64)
    with np.errstate(divide="ignore"):
        z = far * near / (far - buffer * (far - near))
    z[buffer >= 1.0] = np.inf
    return z


class HeadCamera:
    """Baxter's head RGB-D camera in a World; `capture()` renders one noisy `Frame`.

    `rng` (a numpy Generator or a seed) drives the sensor noise only: same seed, same frames.
    `domain` supplies the lighting and the mount jitter (nominal when None).
    """

    def __init__(
        self,
        world: World,
        robot: Baxter,
        config: CameraConfig | None = None,
        rng: np.random.Generator | int = 0,
        domain: Domain | None = None,
    ) -> None:
        self.world = world
        self.robot = robot
        self.config = config or CameraConfig()
        self.rng = np.random.default_rng(rng)
        self.domain = domain or Domain()
        self.clock = SensorClock(self.config.rate_hz, world.time_s)
        world.link_pose(robot.name, self.config.mount_link)  # fail early, naming the valid links
        self._mount_xyz = np.asarray(self.config.mount_xyz, float) + np.asarray(self.domain.camera_offset_m, float)
        rpy = np.radians(np.asarray(self.config.mount_rpy_deg, float) + np.asarray(self.domain.camera_rotation_deg))
        # Optical axes in a frame with x forward, z up: image right = -y, image down = -z, forward = x.
        optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        self._mount_rotation = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix() @ optical
        self._calibration: tuple[np.ndarray, np.ndarray] | None = None
        cfg = self.config
        self._culler = ShapeCuller(world, robot.name) if cfg.cull_robot_links and not cfg.shadows else None
        if cfg.hand_window_px:
            world.link_pose(robot.name, gripper_frame(cfg.hand_side))  # fail early on an unknown side

    # --- geometry ----------------------------------------------------------------------------
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) of the optical centre and rotation (3, 3) whose columns are the optical x, y, z."""
        link_pos, link_orn = self.world.link_pose(self.robot.name, self.config.mount_link)
        link_rot = Rotation.from_quat(link_orn).as_matrix()
        return link_pos + link_rot @ self._mount_xyz, link_rot @ self._mount_rotation

    def believed_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """`pose()` as the robot's extrinsic calibration has it: the mount as it is, off by the calibration's
        residual (`CameraConfig.calibration_residual_*`, drawn once per camera, apart from the noise stream)."""
        if self._calibration is None:
            rng = self.rng.spawn(1)[0]  # spawning leaves the frames' noise stream as it was
            cfg = self.config
            offset = rng.normal(0.0, cfg.calibration_residual_mm / 1000.0, 3)
            turn = Rotation.from_rotvec(np.radians(rng.normal(0.0, cfg.calibration_residual_deg, 3))).as_matrix()
            self._calibration = offset, turn
        offset, turn = self._calibration
        link_pos, link_orn = self.world.link_pose(self.robot.name, self.config.mount_link)
        link_rot = Rotation.from_quat(link_orn).as_matrix()
        return link_pos + link_rot @ (self._mount_xyz + offset), link_rot @ turn @ self._mount_rotation

    def project(
        self, points: np.ndarray, pose: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> continuous full-image pixel coordinates (N, 2) and optical depth (N,), m, from
        the camera's `pose` (default: where it is now)."""
        position, rotation = pose or self.pose()
        local = (np.atleast_2d(points) - position) @ rotation
        f, (cx, cy) = self.config.focal_px, self.config.principal_point
        return np.stack([cx + f * local[:, 0] / local[:, 2], cy + f * local[:, 1] / local[:, 2]], 1), local[:, 2]

    def view_matrix(self, pose: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """OpenGL view matrix (row-major 4x4): world -> eye, the eye looking down -z with y up."""
        position, rotation = pose or self.pose()
        gl = rotation * np.array([1.0, -1.0, -1.0])
        view = np.eye(4)
        view[:3, :3] = gl.T
        view[:3, 3] = -gl.T @ position
        return view

    def projection_matrix(self, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Projection of the sub-window `region` (x0, y0, x1, y1) of the full image (default: what is rendered)."""
        x0, y0, x1, y1 = region or self.config.render_region
        n, f = self.config.clip_near_m, self.config.clip_far_m
        focal, (cx, cy) = self.config.focal_px, self.config.principal_point
        return frustum_matrix(
            n * (x0 - cx) / focal, n * (x1 - cx) / focal, n * (cy - y1) / focal, n * (cy - y0) / focal, n, f
        )

    # --- rendering ---------------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Ideal (noise-free) rgb (H, W, 3) uint8, depth (H, W) in m (inf = nothing) and segmentation."""
        pose = self.pose()
        hidden: list[int] = []
        if self._culler:
            hidden = self._culler.outside(*pose, self.config)
            hidden += self._culler.never_seen(*pose, self.config, lambda shapes: self._draw(pose, shapes)[:2])
        return self._draw(pose, hidden)

    def hand_region(self, pose: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[int, int, int, int]:
        """The full-image window the hand view covers now: centred on the gripper's end point."""
        uv, _ = self.project(self.robot.gripper_pose(self.config.hand_side)[0], pose)
        return self.config.hand_region(tuple(uv[0]))

    def render_hand(self) -> tuple[tuple[int, int, int, int], np.ndarray, np.ndarray]:
        """(region, ideal rgb (h, h, 3) uint8, depth (h, h) m) of the hand window."""
        pose = self.pose()  # once a frame: the window's place and its render share it
        region = self.hand_region(pose)
        side = self.config.hand_size
        rgb, depth = self._render_window(pose, region, (side, side))
        return region, rgb, depth

    def _render_window(
        self, pose: tuple[np.ndarray, np.ndarray], region: tuple[int, int, int, int], size: tuple[int, int]
    ) -> tuple[np.ndarray, np.ndarray]:
        window = dataclasses.replace(self.config, region=region, size=size, full_frame=False)
        hidden = self._culler.outside(*pose, window) if self._culler else []
        return self._draw(pose, hidden, window)[:2]

    def still(self) -> View:
        """A noisy frame of the stored region at the sensor's own resolution (one full-image pixel per pixel),
        for a perception step between frames; it leaves the frame clock and the stored stream alone."""
        region = self.config.render_region
        rgb, depth = self._render_window(self.pose(), region, (region[2] - region[0], region[3] - region[1]))
        return View(
            region, sense_rgb(rgb, self.config.rgb_noise_std, self.rng), sense_depth(depth, self.config, self.rng)
        )

    def _draw(
        self, pose: tuple[np.ndarray, np.ndarray], hidden: list[int], view: CameraConfig | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """One TinyRenderer image of `view`'s region (default: the stored one) from `pose`, with the culler's
        shapes `hidden` transparent."""
        cfg, d = view or self.config, self.domain
        width, height = cfg.render_size
        with self._culler.hidden(hidden) if self._culler else nullcontext():
            _, _, rgba, buffer, seg = self.world.client.getCameraImage(
                width,
                height,
                self.view_matrix(pose).T.ravel().tolist(),
                self.projection_matrix(cfg.render_region).T.ravel().tolist(),
                lightDirection=list(d.light_direction),
                lightColor=list(d.light_color),
                lightAmbientCoeff=d.light_ambient,
                lightDiffuseCoeff=d.light_diffuse,
                lightSpecularCoeff=d.light_specular,
                shadow=int(cfg.shadows),
                renderer=pybullet.ER_TINY_RENDERER,
                flags=0 if cfg.segmentation else pybullet.ER_NO_SEGMENTATION_MASK,
            )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]
        depth = linearise_depth(np.asarray(buffer).reshape(height, width), cfg.clip_near_m, cfg.clip_far_m)
        return rgb, depth, np.asarray(seg).reshape(height, width) if cfg.segmentation else None

    def capture(self) -> Frame:
        """Render a frame with sensor noise at the current simulation time and advance the clock."""
        rgb, depth, seg = self.render()
        frame = Frame(
            t=self.world.time_s,
            rgb=sense_rgb(rgb, self.config.rgb_noise_std, self.rng),
            depth=sense_depth(depth, self.config, self.rng),
            segmentation=seg,
        )
        if self.config.hand_window_px:
            region, rgb, depth = self.render_hand()
            frame.hand = View(
                region, sense_rgb(rgb, self.config.rgb_noise_std, self.rng), sense_depth(depth, self.config, self.rng)
            )
        self.clock.tick(frame.t)
        return frame

    # --- timing ------------------------------------------------------------------------------
    def start_clock(self, t0: float | None = None) -> None:
        """Restart the frame schedule at `t0` (default: now), e.g. when the recorded execution begins."""
        self.clock = SensorClock(self.config.rate_hz, self.world.time_s if t0 is None else t0)

    @property
    def next_time(self) -> float:
        """Simulation time at which the next frame is due."""
        return self.clock.next_time

    def due(self, t: float | None = None) -> bool:
        """Whether a frame is due at simulation time `t` (default: the world's clock)."""
        return self.clock.due(self.world.time_s if t is None else t)

    def poll(self) -> Frame | None:
        """Capture if a frame is due now (call once at the start and after every physics tick, e.g. `World.on_step`)."""
        return self.capture() if self.due() else None
