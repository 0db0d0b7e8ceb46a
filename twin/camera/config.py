"""What the head camera is: its mount, optics, stored crop and rate (`CameraConfig`), and its depth noise model
(`DepthNoiseConfig`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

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
    calibration_residual_mm: float = 1.0
    """What the robot's extrinsic calibration gets wrong of the mount's position, per axis (sigma, mm): a careful
    hand-eye calibration's residual (a perception step reads the pose through it; the domain's mount jitter is
    what the calibration found)."""
    calibration_residual_deg: float = 0.1
    """... and of its orientation, per axis (sigma, deg); each 0.1 deg moves what it sees by ~3 mm at the table
    (`benchmarks/perception.py`)."""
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
    hand_window_px: int = 0
    """Side, in full-image pixels, of a second square window centred on the gripper's end point as forward
    kinematics puts it (the robot knows where its hand is: no task knowledge), rendered beside the crop at
    `hand_size` from the same camera: resolution where the action is (72 px, ~14 cm at the table). 0: none."""
    hand_size: int = 48
    """Stored side of the hand window, px."""
    hand_side: str = "right"
    """Arm whose gripper centres the hand window."""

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
        if not 0 <= self.hand_window_px <= min(self.width, self.height) or self.hand_size < 1:
            raise ValueError(
                f"CameraConfig.hand_window_px must be in [0, {min(self.width, self.height)}] and hand_size >= 1, "
                f"got {self.hand_window_px} and {self.hand_size}"
            )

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

    def hand_region(self, centre_px: tuple[float, float]) -> tuple[int, int, int, int]:
        """The hand window around full-image pixel `centre_px`, shifted to lie inside the image."""
        side = self.hand_window_px
        x0 = min(max(round(centre_px[0] - side / 2), 0), self.width - side)
        y0 = min(max(round(centre_px[1] - side / 2), 0), self.height - side)
        return x0, y0, x0 + side, y0 + side

    @property
    def render_region(self) -> tuple[int, int, int, int]:
        return (0, 0, self.width, self.height) if self.full_frame else tuple(self.region)

    @property
    def render_size(self) -> tuple[int, int]:
        return (self.width, self.height) if self.full_frame else tuple(self.size)
