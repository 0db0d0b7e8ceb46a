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
import weakref
from collections.abc import Callable
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
from scipy.spatial.transform import Rotation
from scipy.special import ndtri

from twin.bullet import pybullet
from twin.domain import Domain
from twin.robot import Baxter
from twin.world import World

FINO_CROP = (220, 160, 444, 384)
"""FINO-Net's crop of the 640x480 head-camera image: (x0, y0, x1, y1), x1/y1 exclusive."""


@dataclass
class DepthNoiseConfig:
    """Depth error of a structured-light sensor (Kinect v1 / Xtion Pro, same PrimeSense design)."""

    axial_sigma_m: float = 0.0012
    """Axial noise at the reference range. Nguyen, Izadi, Lovell (3DIMPVT 2012):
    sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2 m, fitted for surfaces facing the sensor."""
    axial_sigma_quadratic: float = 0.0019
    """Growth of the axial noise with range, m per m^2 of (z - reference)^2 (Nguyen et al.)."""
    axial_reference_m: float = 0.4
    """Range at which the axial noise is `axial_sigma_m` (Nguyen et al.'s offset)."""
    baseline_m: float = 0.075
    """Projector-to-IR-camera baseline; with the focal length it sets the depth quantisation."""
    disparity_step_px: float = 1.0 / 8.0
    """Sub-pixel resolution of the disparity; depth step = z^2 x step / (focal x baseline), ~3 mm at 1 m."""
    edge_jump_m: float = 0.02
    """A pixel whose 3x3 neighbourhood spans more depth than this sits on a discontinuity."""
    edge_dropout: float = 0.7
    """Probability that a discontinuity pixel reads 0 (the sensor loses the pattern at object edges)."""
    dropout: float = 0.002
    """Probability that any pixel reads 0 (speckle, specular spots)."""


@dataclass
class CameraConfig:
    """An Asus Xtion Pro on Baxter's head; the defaults frame the right arm's workspace from above."""

    width: int = 640
    """Full image width, px."""
    height: int = 480
    """Full image height, px."""
    hfov_deg: float = 58.0
    """Horizontal field of view (Xtion Pro: 58 deg H, 45 deg V); square pixels, principal point at the centre."""
    min_range_m: float = 0.4
    """Nearer surfaces read 0 (no depth): the near limit of the structured-light sensor."""
    max_range_m: float = 3.5
    """Farther surfaces read 0: the Xtion Pro's specified far limit."""
    rate_hz: float = 10.0
    """Frame rate on the simulation clock (frames at t0 + i / rate_hz)."""
    mount_link: str = "head"
    """Robot link the camera is fixed to. Its frame has x forward and z up while the head pan is 0."""
    mount_xyz: tuple[float, float, float] = (0.18, 0.0, 0.145)
    """Optical centre in the mount link's frame, m: on a bracket above and in front of the head's
    screen (the URDF's own `head_camera_link` sits behind the screen, whose top edge would block the view)."""
    mount_rpy_deg: tuple[float, float, float] = (180.0, 71.3, -29.2)
    """Orientation relative to the mount link, deg: roll about the optical axis, pitch down, yaw left
    (applied yaw, then pitch, then roll, starting from the optical axis along the link's x). The default
    puts the workspace centre (0.65, -0.20, 0.626) at the centre of the FINO-Net crop. Roll 180 makes
    the image upright for someone facing the robot across the table: the robot side is at the top, so
    the gripper, which descends into the workspace from above, enters from the bottom of the image
    (as in the FAILURE frames); with roll 0 the robot side is at the bottom and the gripper enters from the top."""
    region: tuple[int, int, int, int] = FINO_CROP
    """Part of the full image that is rendered and stored: (x0, y0, x1, y1) px, x1/y1 exclusive."""
    size: tuple[int, int] = (224, 224)
    """Stored (W, H) of `region`; lower (112, 64) renders faster."""
    full_frame: bool = False
    """Render and store the whole width x height image instead of `region` / `size`."""
    clip_near_m: float = 0.05
    """Near clip plane of the render (nearer than `min_range_m`, so close surfaces occlude and read 0)."""
    clip_far_m: float = 6.0
    """Far clip plane of the render (beyond `max_range_m`)."""
    rgb_noise_std: float = 2.0
    """Gaussian sensor noise of the colour image, in 8-bit levels (0 = none)."""
    shadows: bool = False
    """TinyRenderer shadow map (slower; also turns culling off, since hidden links cast shadows)."""
    segmentation: bool = False
    """Also return the segmentation mask (PyBullet's body/link encoding)."""
    cull_robot_links: bool = True
    """Hide robot links whose bounding sphere is outside the view frustum while rendering."""
    noise: DepthNoiseConfig | None = field(default_factory=DepthNoiseConfig)
    """Depth noise model; None stores the ideal depth (still range-gated and quantised to mm)."""

    def __post_init__(self) -> None:
        x0, y0, x1, y1 = self.region
        if not (0 <= x0 < x1 <= self.width and 0 <= y0 < y1 <= self.height):
            raise ValueError(f"CameraConfig.region {self.region} must lie inside the {self.width}x{self.height} image")
        if min(self.size) < 1:
            raise ValueError(f"CameraConfig.size must be positive, got {self.size}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"CameraConfig.hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if not 0 < self.clip_near_m < self.min_range_m < self.max_range_m < self.clip_far_m:
            raise ValueError(
                "CameraConfig needs 0 < clip_near_m < min_range_m < max_range_m < clip_far_m, got "
                f"{self.clip_near_m}, {self.min_range_m}, {self.max_range_m}, {self.clip_far_m}"
            )
        if self.rate_hz <= 0:
            raise ValueError(f"CameraConfig.rate_hz must be positive, got {self.rate_hz}")

    def to_meta(self) -> dict:
        """JSON-ready fields for the episode meta; `region` and `size` are what the stored frames cover."""
        meta = dataclasses.asdict(self)
        meta.update(region=list(self.render_region), size=list(self.render_size))
        return meta

    @classmethod
    def from_meta(cls, meta: dict) -> "CameraConfig":
        """Inverse of `to_meta`."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(meta) - names)
        if unknown:
            raise ValueError(f"unknown CameraConfig field(s) {unknown}; valid: {sorted(names)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in meta.items()}
        if values.get("noise") is not None:
            values["noise"] = DepthNoiseConfig(**values["noise"])
        return cls(**values)

    @property
    def focal_px(self) -> float:
        """Focal length of the full image, px."""
        return 0.5 * self.width / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def principal_point(self) -> tuple[float, float]:
        return 0.5 * self.width, 0.5 * self.height

    @property
    def render_region(self) -> tuple[int, int, int, int]:
        return (0, 0, self.width, self.height) if self.full_frame else tuple(self.region)

    @property
    def render_size(self) -> tuple[int, int]:
        return (self.width, self.height) if self.full_frame else tuple(self.size)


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


def axial_sigma(z: np.ndarray, noise: DepthNoiseConfig) -> np.ndarray:
    """Standard deviation of the depth error at range z (Nguyen et al. 2012), m."""
    return noise.axial_sigma_m + noise.axial_sigma_quadratic * (np.asarray(z) - noise.axial_reference_m) ** 2


_NORMAL_QUANTILES = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
"""65536 equiprobable quantiles of the standard normal (the tails cut at 4.3 sigma)."""


def pixel_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal float32 noise for every pixel of an image, by looking 16-bit uniform draws up in
    `_NORMAL_QUANTILES`: ~5x cheaper than `rng.standard_normal` and as good for sensor noise (a pixel's
    noise only has to look Gaussian); a 224x224 frame's colour and depth noise went from ~10 ms to ~3 ms."""
    return _NORMAL_QUANTILES[rng.integers(0, 65536, shape, dtype=np.uint16)]


def sense_rgb(rgb: np.ndarray, noise_std: float, rng: np.random.Generator) -> np.ndarray:
    """Ideal colour (H, W, 3) uint8 -> with additive Gaussian read noise of `noise_std` levels, rounded."""
    if noise_std <= 0:
        return rgb
    noisy = pixel_normal(rng, rgb.shape)
    noisy *= noise_std
    noisy += rgb
    return np.clip(np.rint(noisy, out=noisy), 0, 255, out=noisy).astype(np.uint8)


_NEIGHBOURS = np.ones((3, 3), np.uint8)


def sense_depth(z: np.ndarray, config: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """Ideal depth (m, inf = nothing) -> what the sensor reports: uint16 mm, 0 = no reading.

    Order of the effects: missing pixels at discontinuities (found on the ideal depth), axial
    Gaussian noise, disparity quantisation, random dropout, and the range gate. float32 throughout
    (0.1 um at the table's range, far below the 1 mm output step).
    """
    noise = config.noise
    out = np.array(z, dtype=np.float32)
    missing = ~np.isfinite(out)
    if noise is not None:
        finite = np.where(missing, np.float32(config.clip_far_m), out)
        spread = cv2.dilate(finite, _NEIGHBOURS) - cv2.erode(finite, _NEIGHBOURS)  # 3x3 max - min
        missing |= (spread > noise.edge_jump_m) & (rng.random(out.shape, dtype=np.float32) < noise.edge_dropout)
        missing |= rng.random(out.shape, dtype=np.float32) < noise.dropout
        safe = np.where(missing, np.float32(1.0), out)
        noisy = safe + pixel_normal(rng, out.shape) * axial_sigma(safe, noise).astype(np.float32, copy=False)
        # Disparity d = f b / z is measured in steps of disparity_step_px: z snaps to f b / (k step).
        fb = np.float32(config.focal_px * noise.baseline_m)
        step = np.float32(noise.disparity_step_px)
        steps = np.maximum(np.rint(fb / (np.maximum(noisy, np.float32(1e-3)) * step)), np.float32(1.0))
        out = fb / (steps * step)
    out[missing | (out < config.min_range_m) | (out > config.max_range_m)] = 0.0
    return np.rint(out * np.float32(1000.0)).astype(np.uint16)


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
        cfg = self.config
        self._culler = _ShapeCuller(world, robot.name) if cfg.cull_robot_links and not cfg.shadows else None

    # --- geometry ----------------------------------------------------------------------------
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) of the optical centre and rotation (3, 3) whose columns are the optical x, y, z."""
        link_pos, link_orn = self.world.link_pose(self.robot.name, self.config.mount_link)
        link_rot = Rotation.from_quat(link_orn).as_matrix()
        return link_pos + link_rot @ self._mount_xyz, link_rot @ self._mount_rotation

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> continuous full-image pixel coordinates (N, 2) and optical depth (N,), m."""
        position, rotation = self.pose()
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

    def _draw(
        self, pose: tuple[np.ndarray, np.ndarray], hidden: list[int]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """One TinyRenderer image from `pose` with the culler's shapes `hidden` transparent."""
        cfg, d = self.config, self.domain
        width, height = cfg.render_size
        with self._culler.hidden(hidden) if self._culler else nullcontext():
            _, _, rgba, buffer, seg = self.world.client.getCameraImage(
                width,
                height,
                self.view_matrix(pose).T.ravel().tolist(),
                self.projection_matrix().T.ravel().tolist(),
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


class _ShapeCuller:
    """Hides a body's visual shapes that lie entirely outside the view frustum while a frame renders.

    TinyRenderer skips shapes with alpha 0, so hiding is a colour change that is undone right after
    the render. The true colours are read once per World: after a per-shape colour change PyBullet's
    getVisualShapeData reports one colour for all shapes of that link, so it cannot be re-read.
    (Robot colours must therefore not be changed after the first camera on a World is made.)
    """

    def __init__(self, world: World, body_name: str) -> None:
        self.world, self.body_name, self.body = world, body_name, world.body(body_name)
        c = world.client
        self.base_name = c.getBodyInfo(self.body)[0].decode()
        visuals = _original_visuals(world, self.body)
        counts: dict[int, int] = {}
        self.shapes: list[tuple[int, int]] = []  # (link, shape index within the link)
        self.colours: list[list[float]] = []
        boxes, owners = [], []
        for v in visuals:
            index = counts[v[1]] = counts.get(v[1], -1) + 1
            shape_boxes = _bounding_boxes(v)
            if shape_boxes is not None:  # shapes of unknown extent are always drawn
                owners += [len(self.shapes)] * len(shape_boxes)
                boxes.append(shape_boxes)
                self.shapes.append((v[1], index))
                self.colours.append(list(v[7]))
        self.corners = np.concatenate(boxes) if boxes else np.zeros((0, 8, 3))  # (B, 8, 3), link frames
        self.owner = np.array(owners, dtype=int)  # (B,) shape of each box; a shape's boxes are consecutive
        self.box_counts = np.bincount(self.owner, minlength=len(self.shapes))  # (S,)
        self.links = sorted({link for link, _ in self.shapes if link >= 0})
        frame_of = {-1: 0, **{link: i + 1 for i, link in enumerate(self.links)}}  # base, then the links
        self.box_frame = np.array([frame_of[self.shapes[i][0]] for i in owners], dtype=int)  # (B,)
        self.shape_frame = np.array([frame_of[link] for link, _ in self.shapes], dtype=int)  # (S,)
        # One box around each shape's boxes: most shapes lie wholly outside the view, and one test settles them.
        self.shape_corners = np.array(
            [_box_corners(b.reshape(-1, 3).min(0), b.reshape(-1, 3).max(0)) for b in boxes]
        ).reshape(-1, 8, 3)  # (S, 8, 3)
        self._never_seen_key: bytes | None = None
        self._never_seen: list[int] = []

    def _to_optical(self, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per frame (base, then links): the rotation (F, 3, 3) and offset (F, 3) taking link coordinates,
        as row vectors, to the camera's optical frame."""
        base = self.world.link_pose(self.body_name, self.base_name)
        states = self.world.client.getLinkStates(self.body, self.links, computeForwardKinematics=True)
        origins = np.array([base[0], *(s[4] for s in states)])
        rotations = Rotation.from_quat([base[1], *(s[5] for s in states)]).as_matrix()
        return np.swapaxes(rotations, 1, 2) @ rotation, (origins - position) @ rotation

    @staticmethod
    def _optical(corners: np.ndarray, frames: np.ndarray, transform: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(N, 8, 3) corners, given in the link frames `frames` (N,), in the optical frame."""
        to_optical, offsets = transform
        return corners @ to_optical[frames] + offsets[frames][:, None, :]

    def outside(self, position: np.ndarray, rotation: np.ndarray, config: CameraConfig) -> list[int]:
        """Indices (into `self.shapes`) of the shapes whose bounding boxes are all outside the rendered frustum."""
        if not self.shapes:
            return []
        transform = self._to_optical(position, rotation)
        maybe = ~boxes_outside_view(self._optical(self.shape_corners, self.shape_frame, transform), config)
        boxes = np.repeat(maybe, self.box_counts)  # the boxes of the shapes that may show
        out = boxes_outside_view(self._optical(self.corners[boxes], self.box_frame[boxes], transform), config)
        seen = np.bincount(self.owner[boxes], weights=(~out).astype(float), minlength=len(self.shapes))
        return np.flatnonzero(seen == 0).tolist()

    def never_seen(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        config: CameraConfig,
        draw: Callable[[list[int]], tuple[np.ndarray, np.ndarray]],
    ) -> list[int]:
        """Indices of base shapes inside the frustum that no frame from this camera pose can show.

        TinyRenderer pays for every shape it is given, most for triangles near or behind the eye: the head
        around the camera costs ~1.8 ms of a 9 ms 64x64 frame and never shows. A base shape is fixed to the
        camera while the head is (frozen by default), so this is decided once per camera pose on the base:
        a shape is never seen when, drawn with nothing else nearer than its farthest corner, it adds no
        pixel (with no occluder in front of it only its own geometry hides it, and that does not change).
        `draw(hidden)` renders (rgb, depth) with the shapes `hidden` transparent.
        """
        base_position, base_orientation = self.world.link_pose(self.body_name, self.base_name)
        base_rotation = Rotation.from_quat(base_orientation).as_matrix()
        key = np.round(
            np.concatenate([base_rotation.T @ (position - base_position), (base_rotation.T @ rotation).ravel()]), 9
        ).tobytes()
        if key != self._never_seen_key:
            self._never_seen_key, self._never_seen = key, []
            outside = set(self.outside(position, rotation, config))
            candidates = [i for i, (link, _) in enumerate(self.shapes) if link == -1 and i not in outside]
            farthest = np.full(len(self.shapes), -np.inf)
            corners = self._optical(self.corners, self.box_frame, self._to_optical(position, rotation))
            np.maximum.at(farthest, self.owner, corners[..., 2].max(axis=1))
            hidden = list(range(len(self.shapes)))  # the arm too: it moves, and it may be near the eye now
            rgb, depth = draw(hidden)
            for i in candidates:
                if farthest[i] < depth.min():
                    rgb_i, depth_i = draw([j for j in hidden if j != i])
                    if np.array_equal(rgb_i, rgb) and np.array_equal(depth_i, depth):
                        self._never_seen.append(i)
        return list(self._never_seen)

    @contextmanager
    def hidden(self, indices: list[int]):
        """Within the block, the shapes `indices` are transparent; afterwards they have their true colours."""
        c = self.world.client
        for i in indices:
            c.changeVisualShape(self.body, self.shapes[i][0], shapeIndex=self.shapes[i][1], rgbaColor=[1, 1, 1, 0])
        try:
            yield
        finally:
            for i in indices:
                c.changeVisualShape(
                    self.body, self.shapes[i][0], shapeIndex=self.shapes[i][1], rgbaColor=self.colours[i]
                )


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box lo..hi, corner k taking lo or hi by bits 2, 1, 0 of k (x, y, z)."""
    return np.array([[(lo, hi)[(k >> 2) & 1][0], (lo, hi)[(k >> 1) & 1][1], (lo, hi)[k & 1][2]] for k in range(8)])


# Corners are numbered as in `_box_corners`; edges join corners one bit apart.
_BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1])


def boxes_outside_view(corners: np.ndarray, config: CameraConfig) -> np.ndarray:
    """Which boxes (B, 8, 3), given by their corners in the optical frame, cannot appear in the rendered region.

    The part of a box in front of the near plane is the hull of its corners there and of the points
    where its edges cross that plane; the box is outside when that part is empty, lies beyond the far
    plane, or projects to a rectangle that misses the region (conservative: a box kept may still be
    unseen, a box reported outside is never seen).
    """
    near = config.clip_near_m
    a, b = corners[:, _BOX_EDGES[:, 0]], corners[:, _BOX_EDGES[:, 1]]  # (B, 12, 3) edge end points
    crossing = (a[..., 2] - near) * (b[..., 2] - near) < 0
    t = np.where(crossing, (near - a[..., 2]) / np.where(crossing, b[..., 2] - a[..., 2], 1.0), 0.0)
    points = np.concatenate([corners, a + t[..., None] * (b - a)], axis=1)  # (B, 20, 3)
    valid = np.concatenate([corners[..., 2] >= near, crossing], axis=1)
    depth = np.where(valid, points[..., 2], 1.0)
    f, (cx, cy) = config.focal_px, config.principal_point
    u, v = cx + f * points[..., 0] / depth, cy + f * points[..., 1] / depth
    x0, y0, x1, y1 = config.render_region
    u_min, v_min = (np.where(valid, w, np.inf).min(axis=1) for w in (u, v))
    u_max, v_max = (np.where(valid, w, -np.inf).max(axis=1) for w in (u, v))
    beyond = np.all(corners[..., 2] > config.clip_far_m, axis=1)
    return ~valid.any(axis=1) | beyond | (u_max < x0) | (u_min > x1) | (v_max < y0) | (v_min > y1)


_MESH_CELLS = 3  # grid cells per axis when boxing a mesh (more: tighter culling, more boxes to test)

_VISUALS: "weakref.WeakKeyDictionary[World, dict[int, list]]" = weakref.WeakKeyDictionary()


def _original_visuals(world: World, body: int) -> list:
    """getVisualShapeData of `body` as first seen in this World (before any camera changed a colour)."""
    per_world = _VISUALS.setdefault(world, {})
    if body not in per_world:
        per_world[body] = world.client.getVisualShapeData(body)
    return per_world[body]


def _bounding_boxes(visual) -> np.ndarray | None:
    """(K, 8, 3) corners, in the link frame, of boxes that together hold one visual shape (None: unknown extent).

    A mesh gets up to `_MESH_CELLS`^3 boxes: its triangles are grouped by the cell of a grid over its
    bounding box that holds their centroid, and each group gets the box of its vertices, which hugs
    long, curved or L-shaped links far better than one box does. Read-only: the boxes of a shape are
    computed once per process (every episode's camera asks for the same robot's; ~50 ms each time).
    """
    return _shape_boxes(visual[2], tuple(visual[3]), visual[4], tuple(visual[5]), tuple(visual[6]))


@lru_cache(maxsize=None)
def _shape_boxes(geometry: int, dims: tuple, filename: bytes, pos: tuple, orn: tuple) -> np.ndarray | None:
    """`_bounding_boxes` of a visual shape given by its geometry, dimensions, mesh file and frame in the link."""
    dims = np.asarray(dims)
    if geometry == pybullet.GEOM_MESH:
        vertices, faces = _obj_mesh(filename.decode())
        if len(faces) == 0:
            return None
        vertices = vertices * dims  # dims: the mesh scale
        lo, hi = vertices.min(0), vertices.max(0)
        cell = np.clip(
            ((vertices[faces].mean(1) - lo) / np.maximum(hi - lo, 1e-9) * _MESH_CELLS).astype(int), 0, _MESH_CELLS - 1
        ) @ np.array([_MESH_CELLS**2, _MESH_CELLS, 1])
        groups = [vertices[faces[cell == k]].reshape(-1, 3) for k in np.unique(cell)]
        ranges = [(group.min(0), group.max(0)) for group in groups]
    elif geometry == pybullet.GEOM_BOX:
        ranges = [(-dims / 2, dims / 2)]  # dims: full extents
    elif geometry == pybullet.GEOM_SPHERE:
        ranges = [(-np.full(3, dims[0]), np.full(3, dims[0]))]
    elif geometry in (pybullet.GEOM_CYLINDER, pybullet.GEOM_CAPSULE):
        half = np.array([dims[1], dims[1], dims[0] / 2 + dims[1]])  # dims: length, radius (axis z)
        ranges = [(-half, half)]
    else:
        return None
    rotation = Rotation.from_quat(orn)
    boxes = []
    for lo, hi in ranges:
        margin = 1e-3 + 0.01 * np.linalg.norm(hi - lo)  # float slack at the region's border
        lo, hi = lo - margin, hi + margin
        boxes.append(np.asarray(pos) + rotation.apply(_box_corners(lo, hi)))
    boxes = np.array(boxes)
    boxes.flags.writeable = False  # shared by every camera of this process
    return boxes


@lru_cache(maxsize=None)
def _obj_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (F, 3) of a Wavefront OBJ file (polygons fanned; empty if unreadable)."""
    vertices, faces = [], []
    try:
        with open(path) as f:
            for line in f:
                if line.startswith("v "):
                    vertices.append(line.split()[1:4])
                elif line.startswith("f "):
                    corners = [int(item.split("/")[0]) for item in line.split()[1:]]
                    corners = [c - 1 if c > 0 else len(vertices) + c for c in corners]  # 1-based or relative
                    faces += [(corners[0], corners[i], corners[i + 1]) for i in range(1, len(corners) - 1)]
    except (OSError, ValueError):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    return np.array(vertices, dtype=float).reshape(-1, 3), np.array(faces, dtype=int).reshape(-1, 3)
