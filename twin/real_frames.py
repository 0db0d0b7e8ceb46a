"""A twin episode's frames beside a real FAILURE recording's, in the same crop and at the same pixel size, for a
person to compare by eye (object sizes, colours, what a grain or a small displacement looks like).

A FAILURE-layout folder holds whole 640x480 head-camera frames (`rgb_imgs/<action>/<id>/frame*.png`); the
twin stores only its camera's region (`meta.camera.region`, FINO-Net's (220,160)-(444,384) crop by
default), possibly at a lower resolution. Both are shown at the region's true pixel size: the real frame
cropped to it, the twin's stored frame enlarged to it without smoothing, so its resolution shows. Reading the
real frames takes only their PNGs: the twin keeps no reader of the FAILURE layout beyond that (the monitor's
`recordings` is the full one, and twin may not import it).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from twin.dataset import DatasetError
from twin.episode import Episode
from twin.export import FAILURE_FOLDERS, FULL_SIZE
from twin.fileio import atomic_path

COMPARE_FRAMES = 4
"""Frames of each recording, evenly spaced over it."""


def real_recording(root: str | os.PathLike, action: str, recording: str | None = None) -> Path:
    """The frame folder of a recording of `action` in a FAILURE-layout folder: `recording`, or its first."""
    folder = Path(root) / "rgb_imgs" / FAILURE_FOLDERS[action]
    if not folder.is_dir():
        raise DatasetError(f"{root} has no {action} recordings (no folder {folder}): is it a FAILURE-layout folder?")
    names = sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    if recording is None:
        if not names:
            raise DatasetError(f"{folder} holds no recording")
        recording = names[0]
    if recording not in names:
        some = ", ".join(names[:5])
        raise DatasetError(f"{folder} has no recording {recording!r} (it has {len(names)}: {some}, ...)")
    return folder / recording


def comparison_frames(
    ep: Episode, real: str | os.PathLike, n_frames: int = COMPARE_FRAMES
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(twin views, real views): `n_frames` RGB frames of each, evenly spaced, at the twin region's pixel size."""
    import cv2

    x0, y0, x1, y1 = (int(v) for v in ep.meta["camera"]["region"])
    paths = sorted(Path(real).glob("frame*.png"))
    if not paths:
        raise DatasetError(f"{real} holds no frame*.png")
    real_views = []
    for i in _spread(len(paths), n_frames):
        image = cv2.imread(str(paths[i]), cv2.IMREAD_COLOR)
        if image is None or image.shape[:2] != (FULL_SIZE[1], FULL_SIZE[0]):
            found = "unreadable" if image is None else f"{image.shape[1]}x{image.shape[0]}"
            raise DatasetError(f"{paths[i]} is {found}, not a {FULL_SIZE[0]}x{FULL_SIZE[1]} head-camera frame")
        real_views.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB)[y0:y1, x0:x1])
    twin_views = [
        cv2.resize(ep.rgb[i], (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
        for i in _spread(len(ep.rgb), n_frames)
    ]
    return twin_views, real_views


def compare_with_real(
    ep: Episode,
    real_root: str | os.PathLike,
    out_png: str | os.PathLike,
    recording: str | None = None,
    n_frames: int = COMPARE_FRAMES,
) -> Path:
    """Write a PNG: the episode's frames over those of a real recording of the same action."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    real = real_recording(real_root, ep.action, recording)
    twin_views, real_views = comparison_frames(ep, real, n_frames)
    columns = max(len(twin_views), len(real_views))
    fig, axes = plt.subplots(2, columns, figsize=(2.6 * columns, 5.6), layout="constrained", squeeze=False)
    size = ep.rgb.shape[1:3]
    rows = (
        (twin_views, f"twin {ep.id} ({size[1]}x{size[0]} px stored)"),
        (real_views, f"real {real.parent.name}/{real.name}"),
    )
    for row, (views, label) in enumerate(rows):
        for col in range(columns):
            ax = axes[row, col]
            ax.axis("off")
            if col < len(views):
                ax.imshow(views[col])
        axes[row, 0].set_title(label, fontsize=9, loc="left")
    fig.suptitle(f"{ep.action}: the twin over the real set-up, the same crop at the same pixel size", fontsize=10)
    out_png = Path(out_png)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)
    return out_png


def _spread(count: int, n: int) -> list[int]:
    return sorted(set(np.linspace(0, count - 1, min(n, count)).round().astype(int).tolist()))
