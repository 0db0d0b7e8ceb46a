"""One recorded episode as data: what the head camera, the torso microphone and the joint encoders perceived on
one simulation clock, and the oracle's label (`twin.recording` makes one; `twin.dataset` stores it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Episode:
    """Everything one execution produced (see docs/native-format.md for the on-disk form)."""

    id: str
    action: str
    seed: int
    label: str
    """What the oracle saw happen (the paper's classes)."""
    cause: str
    """The injected failure cause (`none` for a nominal run)."""
    intended: str
    """The failure type the generator asked for (`success` if none)."""
    onset_s: float | None
    """Sim time (from the start of the execution) at which the failure's evidence first appeared."""
    duration_s: float
    rgb: np.ndarray
    """(T, H, W, 3) uint8 head-camera colour frames."""
    depth: np.ndarray
    """(T, H, W) uint16 depth, mm, 0 = no reading."""
    frame_t: np.ndarray
    """(T,) float64 sim time of each frame, s (from the start of the execution)."""
    audio: np.ndarray
    """(N,) float32 microphone samples in [-1, 1] at `meta['audio']['sample_rate']`."""
    audio_t0: float
    """Sim time of audio[0], s (from the start of the execution)."""
    joint_t: np.ndarray
    """(J,) float64 sim time of each joint sample, s."""
    joint_q: np.ndarray
    """(J, 7) float32 right-arm joint positions, rad."""
    phases: dict[str, list[float]]
    """{phase: [start, end]} in sim seconds from the start of the execution."""
    meta: dict
    """Full config (scene spec, action params, failure, domain, sensors), outcome evidence, seed."""
    hand_rgb: np.ndarray | None = None
    """(T, h, h, 3) uint8 colour of the hand-centred window of each frame, when the camera renders one."""
    hand_depth: np.ndarray | None = None
    """(T, h, h) uint16 depth of the hand window, mm, 0 = no reading."""
    hand_region: np.ndarray | None = None
    """(T, 4) int32 (x0, y0, x1, y1) of the 640x480 image each hand window covers."""

    @property
    def detection_label(self) -> str:
        return "success" if self.label == "success" else "failure"


def episode_id(action: str, seed: int, intended: str = "success") -> str:
    return f"{action}-{intended}-{seed:06d}"
