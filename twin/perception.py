"""A small perception step on the head camera: where an object now stands, from one depth frame.

It reads the camera's depth and nothing of the simulator: the frame is back-projected through the camera
pose the robot believes (its kinematics and the nominal mount, never the domain's mount jitter), the points
above the table are split into connected blobs, and the blob nearest where the robot expects the object is
measured: where its top's centre is, and how high it stands. What the mount's calibration gets wrong
(`CameraConfig.calibration_residual_*`) moves every measurement (docs/experiments.md measures how far).

    cloud = look(camera)                                  # a full-resolution still, in world points
    seen = locate(cloud, near_xy=belief[:2], table_z=ctx.table_z)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class PerceptionConfig:
    min_height_m: float = 0.008
    """A point this far above the table belongs to an object (the depth noise is ~2 mm at the table)."""
    search_radius_m: float = 0.08
    """The blob measured is the one with points nearest the expected position, within this distance."""
    top_band_m: float = 0.01
    """Points within this of a blob's highest are its top, whose centre is the object's position."""
    table_band_m: float = 0.02
    """Points this near the table's known height are the table's (for its height as seen)."""
    min_pixels: int = 12
    """Fewer points than this are noise, not an object."""


@dataclass(frozen=True)
class Seen:
    """An object as the camera sees it (world frame, m)."""

    position: np.ndarray
    """(x, y) of its top's centre."""
    top_z: float
    """Height of its highest points."""
    pixels: int

    def to_dict(self) -> dict:
        return {"position": np.round(self.position, 5).tolist(), "top_z": round(self.top_z, 5), "pixels": self.pixels}


@dataclass(frozen=True)
class PointCloud:
    """(H, W, 3) world points of a depth frame (NaN where there is no reading)."""

    points: np.ndarray

    @classmethod
    def from_frame(
        cls,
        depth_mm: np.ndarray,
        region: tuple[int, int, int, int],
        focal_px: float,
        principal_point: tuple[float, float],
        pose: tuple[np.ndarray, np.ndarray],
    ) -> "PointCloud":
        """Back-project a depth frame (uint16 mm, 0 = none) covering `region` (x0, y0, x1, y1) of the full image,
        seen from `pose` (optical centre, rotation whose columns are the optical x, y, z)."""
        h, w = depth_mm.shape
        x0, y0, x1, y1 = region
        u = x0 + (np.arange(w) + 0.5) * (x1 - x0) / w  # pixel centres in full-image coordinates
        v = y0 + (np.arange(h) + 0.5) * (y1 - y0) / h
        z = np.where(depth_mm > 0, depth_mm.astype(np.float64) / 1000.0, np.nan)
        cx, cy = principal_point
        local = np.stack(
            [(u[None, :] - cx) / focal_px * z, (v[:, None] - cy) / focal_px * z, z], axis=-1
        )  # optical frame: x right, y down, z forward
        position, rotation = pose
        return cls(local @ np.asarray(rotation).T + np.asarray(position))


def table_height(cloud: PointCloud, table_z: float, config: PerceptionConfig = PerceptionConfig()) -> float:
    """The table's height as the camera sees it: the median of the points near the height the robot knows
    (most of the view is table), which takes a calibration's vertical error out of every object's height."""
    z = cloud.points[..., 2]
    near = z[np.abs(np.nan_to_num(z, nan=np.inf) - table_z) < config.table_band_m]
    return float(np.median(near)) if near.size else table_z


def look(camera) -> PointCloud:
    """A full-resolution still of the head camera's stored region (`HeadCamera.still`), as world points seen
    through the pose the robot believes."""
    view, config = camera.still(), camera.config
    return PointCloud.from_frame(
        view.depth, view.region, config.focal_px, config.principal_point, camera.believed_pose()
    )


def blobs(cloud: PointCloud, table_z: float, config: PerceptionConfig = PerceptionConfig()) -> list[np.ndarray]:
    """The points (N, 3) of every connected region of the image standing above the table."""
    z = cloud.points[..., 2]
    above = np.nan_to_num(z, nan=-np.inf) > table_height(cloud, table_z, config) + config.min_height_m
    labels, count = ndimage.label(above)
    found = []
    for k in range(1, count + 1):
        points = cloud.points[labels == k]
        if len(points) >= config.min_pixels:
            found.append(points)
    return found


def measure(points: np.ndarray, config: PerceptionConfig = PerceptionConfig()) -> Seen:
    """A blob's top: the middle of the extent (robust: 2nd to 98th percentile) of its points within
    `top_band_m` of its highest. The side faces the camera sees add points on the top's near edge, not beyond
    it, so the extent's middle is the top's centre, where a mean would lean towards the camera."""
    top = float(np.percentile(points[:, 2], 98))
    upper = points[points[:, 2] >= top - config.top_band_m][:, :2]
    low, high = np.percentile(upper, [2, 98], axis=0)
    return Seen(0.5 * (low + high), top, len(points))


def locate(
    cloud: PointCloud,
    near_xy,
    table_z: float,
    config: PerceptionConfig = PerceptionConfig(),
    exclude_xy: list | tuple = (),
) -> Seen | None:
    """The object standing nearest `near_xy` (its blob's closest point within `search_radius_m`), or None.
    `exclude_xy`: positions of objects that are not the one sought (a blob whose top lies nearer one of them
    is theirs)."""
    near = np.asarray(near_xy, float)[:2]
    best, best_distance = None, config.search_radius_m
    for points in blobs(cloud, table_z, config):
        distance = float(np.min(np.hypot(*(points[:, :2] - near).T)))
        if distance >= best_distance:
            continue
        seen = measure(points, config)
        own = float(np.hypot(*(seen.position - near)))
        if any(own > float(np.hypot(*(seen.position - np.asarray(o, float)[:2]))) for o in exclude_xy):
            continue
        best, best_distance = seen, distance
    return best
