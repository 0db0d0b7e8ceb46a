"""Episode GIFs: the head-camera frames of a closed-loop episode, enlarged, with the monitor's verdict of each
moment and the policy's stops and retries drawn on them (written atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from monitor.fileio import atomic_path
from policies.env_config import ACTION_NAMES, CONTINUE
from twin.labels import LABELS

GIF_SCALE = 4
"""Head-camera frames are enlarged this many times in the GIFs (64 px -> 256 px)."""
GIF_FPS = 10


def verdict_text(probs: np.ndarray) -> tuple[str, tuple[int, int, int]]:
    """The monitor's verdict as one line, and its colour (green success, red failure)."""
    k = int(np.argmax(probs))
    colour = (60, 220, 60) if k == 0 else (240, 60, 60)
    return f"{LABELS[k]} {probs[k]:.2f}  p(fail) {1.0 - probs[0]:.2f}", colour


def annotate(rgb: np.ndarray, t: float, probs: np.ndarray, decision: str | None, title: str) -> np.ndarray:
    """An enlarged head-camera frame with the time, the verdict and the policy's last intervention."""
    import cv2

    frame = cv2.resize(rgb, (rgb.shape[1] * GIF_SCALE, rgb.shape[0] * GIF_SCALE), interpolation=cv2.INTER_NEAREST)
    banner = np.zeros((54, frame.shape[1], 3), np.uint8)
    text, colour = verdict_text(probs)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(banner, f"t {t:5.1f}s  {title}"[:44], (4, 16), font, 0.42, (230, 230, 230), 1, cv2.LINE_AA)
    cv2.putText(banner, text, (4, 34), font, 0.45, colour, 1, cv2.LINE_AA)
    if decision:
        cv2.putText(banner, decision.upper(), (4, 50), font, 0.45, (255, 200, 0), 1, cv2.LINE_AA)
    return np.concatenate([banner, frame], axis=0)


def write_episode_gif(path: Path, recording: list, decisions: list[tuple], title: str = "") -> None:
    """A GIF of an episode's head-camera frames with the verdict of each moment and the stops and retries."""
    import imageio.v3 as iio

    if not recording:
        raise ValueError(f"no frames recorded for {path} (the env needs record=True)")
    interventions = [(t, ACTION_NAMES[a]) for t, a, *_ in decisions if a != CONTINUE]
    frames = []
    for t, rgb, probs in recording:
        last = [name for when, name in interventions if when <= t + 1e-9]
        frames.append(annotate(rgb, t, probs, last[-1] if last else None, title))
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000 / GIF_FPS, loop=0)
