"""The feature cache: each recording's preprocessed frames and raw MFCCs, computed once per feature setting.

Decoding a recording (hundreds of PNG/TIFF files, or a compressed npz) is slow compared with a training
step, so what follows from it is stored once under a hash of the preprocessing settings (`FeatureCache`).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from monitor.features import FeatureConfig, mean_depth_m, mfcc_windows, preprocess_views
from monitor.fileio import TMP_PREFIX
from monitor.recordings import Episode, Recording, read_episode


@dataclass
class EpisodeFeatures:
    """A recording after the expensive steps (what the cache holds)."""

    frames: np.ndarray
    """(T, 4 x views, S, S) preprocessed frames (float16 when read from the cache)."""
    frame_t: np.ndarray
    """(T,) frame times, s."""
    mean_depth: np.ndarray
    """(T,) mean crop depth, m (for the occlusion test)."""
    mfcc: np.ndarray | None
    """(W, n_mfcc) raw MFCCs of every complete window, None without audio."""
    audio_t0: float
    phases: dict | None


def episode_features(rec: Recording, cfg: FeatureConfig, episode: Episode | None = None) -> EpisodeFeatures:
    """Decode and preprocess one recording (no cache)."""
    ep = read_episode(rec) if episode is None else episode
    try:
        frames = preprocess_views(ep.rgb, ep.depth, cfg, ep.region, ep.hand_rgb, ep.hand_depth)
        mfcc = None if ep.audio is None else mfcc_windows(ep.audio, ep.sample_rate, cfg, name=f"audio of {rec.id}")
    except ValueError as exc:
        raise ValueError(f"{rec.id} ({rec.path}): {exc}") from exc
    return EpisodeFeatures(frames, ep.frame_t, mean_depth_m(frames, cfg), mfcc, ep.audio_t0, ep.phases)


_CACHE_FIELDS = (
    "region",
    "hand_window_px",
    "image_size",
    "depth_max_m",
    "sample_rate",
    "n_mfcc",
    "n_mels",
    "window_s",
    "hop_s",
)


class FeatureCache:
    """Preprocessed frames (float16 .npy, read memory-mapped) and raw MFCCs per recording, under
    `root/<hash of the preprocessing settings>/`. root None: nothing is stored (every access decodes)."""

    def __init__(self, root: Path | None, cfg: FeatureConfig):
        self.cfg = cfg
        settings = {k: getattr(cfg, k) for k in _CACHE_FIELDS if getattr(cfg, k) is not None}  # None: as before it
        key = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()
        self.dir = None if root is None else Path(root) / key[:16]

    def features(self, rec: Recording) -> EpisodeFeatures:
        if self.dir is None:
            return episode_features(rec, self.cfg)
        entry = self.dir / (
            re.sub(r"[^A-Za-z0-9_.-]", "_", rec.id)
            + "-"
            + hashlib.sha1(f"{rec.id}|{rec.digest}".encode()).hexdigest()[:12]
        )
        if not (entry / "meta.json").exists():
            self._store(entry, episode_features(rec, self.cfg))
        meta = json.loads((entry / "meta.json").read_text())
        with np.load(entry / "arrays.npz") as small:
            frame_t, mean_depth, mfcc = small["frame_t"], small["mean_depth"], small["mfcc"]
        return EpisodeFeatures(
            frames=np.load(entry / "frames.npy", mmap_mode="r"),
            frame_t=frame_t,
            mean_depth=mean_depth,
            mfcc=mfcc if meta["has_audio"] else None,
            audio_t0=meta["audio_t0"],
            phases=meta["phases"],
        )

    @staticmethod
    def _store(entry: Path, feat: EpisodeFeatures) -> None:
        entry.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=entry.parent, prefix=TMP_PREFIX))
        np.save(tmp / "frames.npy", feat.frames.astype(np.float16))
        mfcc = np.zeros((0, 0), np.float32) if feat.mfcc is None else feat.mfcc
        np.savez(tmp / "arrays.npz", frame_t=feat.frame_t, mean_depth=feat.mean_depth, mfcc=mfcc)
        (tmp / "meta.json").write_text(
            json.dumps({"has_audio": feat.mfcc is not None, "audio_t0": feat.audio_t0, "phases": feat.phases})
        )
        try:
            os.replace(tmp, entry)  # atomic: a reader sees the whole entry or none
        except OSError:  # another process stored it first
            shutil.rmtree(tmp, ignore_errors=True)


def default_cache_root(data: Path) -> Path:
    """`<data>/.monitor_cache` when the data folder is writable, else a per-user cache folder."""
    data = Path(data).resolve()
    if os.access(data, os.W_OK):
        return data / ".monitor_cache"
    return Path.home() / ".cache" / "fino-twin" / hashlib.sha1(str(data).encode()).hexdigest()[:16]
