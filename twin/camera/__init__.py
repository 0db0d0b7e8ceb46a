"""The head RGB-D camera: its config (`config`), the sensor's noise (`noise`), view-frustum culling of robot
shapes (`culling`) and the camera itself on the simulation clock (`head`)."""

from __future__ import annotations

from twin.camera.config import FINO_CROP, CameraConfig, DepthNoiseConfig
from twin.camera.culling import boxes_outside_view
from twin.camera.head import Frame, HeadCamera, SensorClock, View, frustum_matrix, linearise_depth
from twin.camera.noise import axial_sigma, pixel_normal, sense_depth, sense_rgb

__all__ = [
    "FINO_CROP",
    "CameraConfig",
    "DepthNoiseConfig",
    "Frame",
    "View",
    "HeadCamera",
    "SensorClock",
    "axial_sigma",
    "boxes_outside_view",
    "frustum_matrix",
    "linearise_depth",
    "pixel_normal",
    "sense_depth",
    "sense_rgb",
]
