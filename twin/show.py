"""Look at an episode before training on it: a contact sheet PNG (colour and depth frames sampled across
the execution with their time and phase, the audio waveform and spectrogram with the phase bands and the
failure onset, the label in the title), and optionally an animated GIF or an MP4 of the frames with the
time, phase and label drawn on them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from twin.dataset import Dataset, DatasetError, read_episode
from twin.episode import Episode
from twin.fileio import atomic_path

PHASE_COLOURS = {"approach": "tab:blue", "manipulate": "tab:orange", "retreat": "tab:green"}
SHEET_FRAMES = 8
"""Frames on the contact sheet, evenly spaced over the execution."""
MOVIE_HEIGHT_PX = 256
"""Height each view is scaled to in the GIF/MP4."""


def load_episode(episode: str | os.PathLike, episode_id: str | None = None) -> Episode:
    """An episode from an `.npz` path, or from a data set folder and an id."""
    path = Path(episode)
    if path.is_dir():
        dataset = Dataset(path)
        if episode_id is None:
            some = ", ".join(list(dataset.entries)[:5])
            raise DatasetError(
                f"{path} is a data set: name an episode id too (it has {len(dataset.entries)}: {some}, ...)"
            )
        return dataset.read(episode_id)
    return read_episode(path)


def phase_at(t: float, phases: dict[str, list[float]]) -> str:
    """Name of the phase whose [start, end) holds `t` ("-" outside every phase)."""
    for name, (start, end) in phases.items():
        if start <= t < end:
            return name
    last = max(phases.items(), key=lambda kv: kv[1][1], default=None)
    return last[0] if last and t == last[1][1] else "-"


def show(
    episode: Episode | str | os.PathLike,
    out_png: str | os.PathLike,
    gif: str | os.PathLike | None = None,
    mp4: str | os.PathLike | None = None,
    frames: int = SHEET_FRAMES,
) -> dict:
    """Write the contact sheet (and a GIF / MP4 if asked); returns {"png", "gif", "mp4"} paths written."""
    if not isinstance(episode, Episode):
        episode = load_episode(episode)
    written = {"png": str(contact_sheet(episode, Path(out_png), frames))}
    if gif is not None:
        written["gif"] = str(write_movie(episode, Path(gif)))
    if mp4 is not None:
        written["mp4"] = str(write_movie(episode, Path(mp4)))
    return written


def title_of(ep: Episode) -> str:
    onset = "none" if ep.onset_s is None else f"{ep.onset_s:.2f} s"
    return (
        f"{ep.id}: {ep.action} -> {ep.label.upper()}  (intended {ep.intended}, cause {ep.cause}, "
        f"onset {onset}, seed {ep.seed}, {ep.duration_s:.1f} s)"
    )


def contact_sheet(ep: Episode, out_png: Path, n_frames: int = SHEET_FRAMES) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = np.unique(np.linspace(0, len(ep.frame_t) - 1, min(n_frames, len(ep.frame_t))).round().astype(int))
    depth_valid = ep.depth[ep.depth > 0]
    depth_range = (np.percentile(depth_valid, 1), np.percentile(depth_valid, 99)) if depth_valid.size else (0, 1)
    hand = ep.hand_rgb is not None  # the window around the gripper, a row of its own
    fig = plt.figure(figsize=(2.0 * len(picks), 11.5 if hand else 9.5), layout="constrained")
    grid = fig.add_gridspec(4 + hand, len(picks), height_ratios=[1, 1, *([1] * hand), 0.8, 1.0])
    for col, i in enumerate(picks):
        t = ep.frame_t[i]
        ax = fig.add_subplot(grid[0, col])
        ax.imshow(ep.rgb[i])
        ax.set_title(
            f"t={t:.2f} s\n{phase_at(t, ep.phases)}",
            fontsize=9,
            color=PHASE_COLOURS.get(phase_at(t, ep.phases), "black"),
        )
        ax.axis("off")
        ax = fig.add_subplot(grid[1, col])
        depth = np.ma.masked_equal(ep.depth[i], 0)  # 0 = no reading: shown as the background colour
        im = ax.imshow(
            depth,
            cmap=matplotlib.colormaps["viridis"].with_extremes(bad="black"),
            vmin=depth_range[0],
            vmax=depth_range[1],
        )
        ax.axis("off")
        if hand:
            ax = fig.add_subplot(grid[2, col])
            ax.imshow(ep.hand_rgb[i])
            ax.set_title("around the gripper" if col == 0 else "", fontsize=8)
            ax.axis("off")
    fig.colorbar(im, ax=fig.axes[-2 if hand else -1], label="depth, mm", shrink=0.8)
    rate = int(ep.meta["audio"]["sample_rate"])
    audio_t = ep.audio_t0 + np.arange(len(ep.audio)) / rate
    wave = fig.add_subplot(grid[2 + hand, :])
    wave.plot(audio_t, ep.audio, lw=0.4, color="black")
    wave.set_ylabel("audio")
    wave.vlines(ep.frame_t[picks], *wave.get_ylim(), colors="grey", lw=0.6, linestyles=":")
    spec = fig.add_subplot(grid[3 + hand, :], sharex=wave)
    if len(ep.audio) >= 512:
        spec.specgram(ep.audio, NFFT=512, Fs=rate, noverlap=384, xextent=(audio_t[0], audio_t[-1]), cmap="magma")
    spec.set_ylabel("frequency, Hz")
    spec.set_xlabel("simulation time since the start of the execution, s")
    for ax in (wave, spec):
        for name, (start, end) in ep.phases.items():
            ax.axvspan(start, end, color=PHASE_COLOURS.get(name, "grey"), alpha=0.12, lw=0, label=name)
        if ep.onset_s is not None:
            ax.axvline(ep.onset_s, color="red", lw=1.5, label=f"{ep.label} onset")
    wave.legend(loc="upper right", fontsize=8, ncol=4)
    wave.set_xlim(min(0.0, audio_t[0] if len(audio_t) else 0.0), ep.duration_s)
    fig.suptitle(title_of(ep), fontsize=11, color="black" if ep.label == "success" else "darkred")
    out_png.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return out_png


def movie_frames(ep: Episode) -> list[np.ndarray]:
    """RGB | depth side by side, scaled up, with time, phase and label drawn on each frame."""
    import cv2

    valid = ep.depth[ep.depth > 0]
    lo, hi = (np.percentile(valid, 1), np.percentile(valid, 99)) if valid.size else (0, 1)
    h, w = ep.rgb.shape[1:3]
    size = (round(w * MOVIE_HEIGHT_PX / h), MOVIE_HEIGHT_PX)
    frames = []
    for rgb, depth, t in zip(ep.rgb, ep.depth, ep.frame_t):
        scaled = np.clip((depth.astype(np.float32) - lo) / max(hi - lo, 1.0) * 255, 0, 255).astype(np.uint8)
        depth_rgb = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
        depth_rgb[depth == 0] = 0
        view = np.concatenate(
            [
                cv2.resize(rgb, size, interpolation=cv2.INTER_NEAREST),
                cv2.resize(depth_rgb, size, interpolation=cv2.INTER_NEAREST),
            ],
            axis=1,
        )
        failed = ep.onset_s is not None and t >= ep.onset_s
        lines = [f"t={t:5.2f}s {phase_at(t, ep.phases)}", f"{ep.action}: {ep.label}" + (" (now)" if failed else "")]
        for k, text in enumerate(lines):
            for colour, thickness in (((0, 0, 0), 3), ((255, 80, 80) if failed and k == 1 else (255, 255, 255), 1)):
                cv2.putText(
                    view, text, (6, 20 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.55, colour, thickness, cv2.LINE_AA
                )
        frames.append(view)
    return frames


def write_movie(ep: Episode, path: Path) -> Path:
    """An animated GIF (imageio) or an MP4 (OpenCV) of the episode at its camera rate."""
    frames = movie_frames(ep)
    fps = 1.0 / float(np.median(np.diff(ep.frame_t))) if len(ep.frame_t) > 1 else 10.0
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        import imageio.v3 as iio

        with atomic_path(path) as tmp:
            iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=round(1000.0 / fps), loop=0)
    elif suffix == ".mp4":
        import cv2

        h, w = frames[0].shape[:2]
        with atomic_path(path, suffix=".mp4") as tmp:
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            if not writer.isOpened():
                raise DatasetError(f"OpenCV cannot write MP4 video to {path}")
            for frame in frames:
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            writer.release()
    else:
        raise ValueError(f"movie {path}: unknown type {suffix!r}; use .gif or .mp4")
    return path
