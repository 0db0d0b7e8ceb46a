"""MonitorLink: a FINO-Net checkpoint as a live robot's executive feeds it, frame by frame, and reads it as
probabilities over the six classes; `check_monitor` refuses a checkpoint the sensors cannot feed.

Plain values describe the sensors (frame size, render region, sample rate), so the link runs with the twin's
camera or a real robot's alike (monitor never imports the simulator).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from monitor.features import FeatureConfig, crop_box
from monitor.labels import CLASSES
from monitor.streaming import StreamingMonitor


class MonitorLink:
    """A FINO-Net checkpoint checked against what the env senses, fed frame by frame, read as six-class
    probabilities. A detection checkpoint's failure probability is shared out evenly among the failure types
    the running action can show (Table II); a cascade checkpoint needs a detector and is refused.

    `frame_size`: (W, H) of the camera's frames; `render_region`: the (x0, y0, x1, y1) of the full image they
    cover; `render_size`: that full image's (W, H)."""

    def __init__(
        self,
        ckpt,
        path: str | Path,
        frame_size: tuple[int, int],
        render_region: tuple[int, int, int, int],
        render_size: tuple[int, int],
        has_audio: bool,
        sample_rate: int,
        threads: int | None = 1,
    ) -> None:
        if threads:
            torch.set_num_threads(threads)
        self.path = Path(path)
        check_monitor(ckpt, self.path, frame_size, render_region, render_size, has_audio, sample_rate)
        self.task, self.labels = ckpt.task, tuple(ckpt.labels)
        self.stream = StreamingMonitor(ckpt, region=render_region)

    def probs(self, failure_types: Sequence[str], incremental: bool = False) -> np.ndarray:
        """(6,) float32 probabilities over CLASSES from what was seen since the last reset; `failure_types`: the
        failures the running action can show (a detector's failure probability is spread over them);
        `incremental`: the verdict carried from frame to frame (`StreamingMonitor.predict_incremental`)."""
        p = self.stream.predict_incremental() if incremental else self.stream.predict()
        out = np.zeros(len(CLASSES), np.float32)
        if self.task == "classify":
            for label, value in p.items():
                out[CLASSES.index(label)] = value
        else:  # detect: the type of a failure is unknown; spread it over what this action can show
            out[0] = p["success"]
            for label in failure_types:
                out[CLASSES.index(label)] = p["failure"] / len(failure_types)
        return out


def check_monitor(
    ckpt,
    path: Path,
    frame_size: tuple[int, int],
    render_region: tuple[int, int, int, int],
    render_size: tuple[int, int],
    has_audio: bool,
    sample_rate: int,
) -> None:
    """Refuse a checkpoint the env cannot feed, naming the file and what differs."""
    cfg = ckpt.config
    if ckpt.task == "cascade":
        raise ValueError(
            f"monitor {path} is a cascade checkpoint (failure type given a failure); the env needs a "
            "detect or classify checkpoint"
        )
    if cfg.uses_audio and not has_audio:
        raise ValueError(
            f"monitor {path} is FinoNet-{cfg.modalities}, which needs audio, but the env senses "
            "rgbd only (EnvConfig.sensors); use sensors='rgbda' or a checkpoint without audio"
        )
    features = FeatureConfig.from_dict(ckpt.features)
    if cfg.uses_vision:
        size = (features.camera_size, features.camera_size)
        if tuple(frame_size) != size:
            raise ValueError(
                f"monitor {path} was trained on {size[0]}x{size[1]} frames, but the env's camera "
                f"renders {frame_size[0]}x{frame_size[1]} (EnvConfig.camera_size)"
            )
        try:
            crop_box(features.region, render_region, render_size)
        except ValueError as exc:
            raise ValueError(f"monitor {path}: {exc} (the env's camera region)") from None
    if cfg.uses_audio and features.sample_rate != sample_rate:
        raise ValueError(
            f"monitor {path} expects {features.sample_rate} Hz audio, the env's microphone records "
            f"{sample_rate} Hz (EnvConfig.audio.sample_rate)"
        )
