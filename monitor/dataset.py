"""Network inputs from cached features: a recording's frame sequence and MFCC windows, up to a time if
asked, and the map-style `SequenceDataset` that training, calibration and evaluation read."""

from __future__ import annotations

import math

import numpy as np

from monitor.cache import EpisodeFeatures, FeatureCache
from monitor.features import (
    FeatureConfig,
    augment,
    fit_windows,
    normalize_mfcc,
    observed_until,
    sample_indices,
    samples_until,
    visible,
    windows_until,
)
from monitor.labels import in_task, task_target
from monitor.recordings import Recording, needs_audio


def frame_indices(
    feat: EpisodeFeatures, cfg: FeatureConfig, *, until: float | None = None, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Which frames of a recording form its input sequence (occlusion drop, then phase sampling)."""
    return sample_indices(
        feat.frame_t, visible(feat.mean_depth, cfg), cfg.n_frames, phases=feat.phases, until=until, rng=rng
    )


def audio_windows_heard(
    feat: EpisodeFeatures, cfg: FeatureConfig, *, until: float | None = None, name: str = "recording"
) -> int:
    """Complete MFCC windows of a recording's audio up to `until` (default: all of it)."""
    if feat.mfcc is None:
        raise ValueError(f"{name} has no audio, but the model needs it")
    if until is None:
        return len(feat.mfcc)
    return min(len(feat.mfcc), windows_until(samples_until(until, feat.audio_t0, cfg.sample_rate), cfg))


def audio_input(
    feat: EpisodeFeatures, cfg: FeatureConfig, *, until: float | None = None, name: str = "recording"
) -> np.ndarray:
    """(audio_windows, n_mfcc) network input from the audio heard up to `until` (default: all of it)."""
    windows = feat.mfcc[: audio_windows_heard(feat, cfg, until=until, name=name)]
    return fit_windows(normalize_mfcc(windows, cfg), cfg.audio_windows)


def until_fraction(feat: EpisodeFeatures, fraction: float) -> float:
    return observed_until(feat.frame_t, fraction)


def observed_label(label: str, onset_s: float | None, until: float, horizon_s: float = 0.0) -> str:
    """The label of an execution seen up to sim time `until`: its outcome once the failure's evidence has
    appeared (onset at or before `until`, or unknown), else success (nothing has gone wrong yet). With a
    `horizon_s`, a failure whose onset comes within that much after `until` counts already: the label of
    a monitor that anticipates failures (stopping a filling pour before it overflows)."""
    if label == "success" or onset_s is None or until + horizon_s >= onset_s:
        return label
    return "success"


class SequenceDataset:
    """Map-style dataset of (frames, mfcc, target) for one task and modality variant.

    Items are dicts: "frames" (n_frames, 4, S, S) float32 or None, "mfcc" (audio_windows, n_mfcc) float32
    or None, "target" int, "until" float or None (where a prefix item was cut). With train=True frames
    are sampled at random and augmented; the randomness of item i in epoch e comes from (seed, e, i)
    alone, so a resumed run sees the same data as an unbroken one.

    `prefixes` (training only): the share of items that are a random first part of their execution, cut
    anywhere after its first visible frame, labelled with what had happened by the cut (`observed_label`):
    a failure whose onset lies after the cut is still a success. A streaming monitor asked mid-action then
    answers "nothing has failed yet" instead of guessing the end from the first frames. Recordings whose
    failure onset is unknown, and the cascade task (failures only), always use the whole execution.
    `anticipation_s`: a cut labels a failure whose onset comes within this many seconds after it already
    (`observed_label`'s horizon), so that the monitor learns to warn before the failure happens.
    """

    def __init__(
        self,
        records: list[Recording],
        task: str,
        modalities: str,
        cache: FeatureCache,
        *,
        train: bool = False,
        seed: int = 0,
        prefixes: float = 0.0,
        anticipation_s: float = 0.0,
    ):
        if not 0.0 <= prefixes <= 1.0:
            raise ValueError(f"SequenceDataset prefixes must be a share in [0, 1], got {prefixes}")
        if not 0.0 <= anticipation_s < math.inf:
            raise ValueError(f"SequenceDataset anticipation_s must be finite and >= 0 s, got {anticipation_s}")
        self.anticipation_s = anticipation_s
        self.records = [r for r in records if in_task(task, r.label)]
        self.targets = [task_target(task, r.label) for r in self.records]
        self.task, self.cache, self.cfg = task, cache, cache.cfg
        self.vision = modalities != "audio"
        self.audio = needs_audio(modalities)
        self.train, self.seed, self.epoch = train, seed, 0
        self.prefixes = prefixes if train and task != "cascade" else 0.0

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> dict:
        rec = self.records[i]
        feat = self.cache.features(rec)
        if not self.train:
            return {**self.inputs(feat, rec), "target": self.targets[i], "until": None}
        rng = np.random.default_rng([self.seed, self.epoch, i])
        whole = not self.prefixes or rng.random() >= self.prefixes  # no draw at 0: older runs stay as they were
        if whole or not self.cuttable(rec):
            return {**self.inputs(feat, rec, rng=rng), "target": self.targets[i], "until": None}
        return self.prefix_item(i, float(rng.uniform(*self.cut_range(feat))), rng=rng, feat=feat)

    def cuttable(self, rec: Recording) -> bool:
        """Whether a prefix of `rec` has a known label: a success, or a failure whose onset is recorded
        (and the task is not the cascade's, whose classes are failures only)."""
        return self.task != "cascade" and (rec.label == "success" or rec.onset_s is not None)

    def cut_range(self, feat: EpisodeFeatures) -> tuple[float, float]:
        """Sim times between which a prefix may end: the first visible frame and the last frame."""
        seen = feat.frame_t[visible(feat.mean_depth, self.cfg)] if self.vision else feat.frame_t
        return float(seen[0]) if seen.size else float(feat.frame_t[0]), float(feat.frame_t[-1])

    def prefix_item(
        self, i: int, until: float, rng: np.random.Generator | None = None, feat: EpisodeFeatures | None = None
    ) -> dict:
        """Item `i` observed up to sim time `until`, labelled with what had happened by then (or within
        `anticipation_s` after); frames evenly spaced and not augmented unless `rng` is given. `cuttable`
        must hold for its recording; `feat`: its features, when already read."""
        rec = self.records[i]
        feat = self.cache.features(rec) if feat is None else feat
        target = task_target(self.task, observed_label(rec.label, rec.onset_s, until, self.anticipation_s))
        return {**self.inputs(feat, rec, until=until, rng=rng), "target": target, "until": until}

    def inputs(
        self,
        feat: EpisodeFeatures,
        rec: Recording,
        *,
        until: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> dict:
        frames = mfcc = None
        if self.vision:
            try:
                idx = frame_indices(feat, self.cfg, until=until, rng=rng)
            except ValueError as exc:
                raise ValueError(f"{rec.id}: {exc}") from exc
            frames = np.asarray(feat.frames[idx], np.float32)
            if rng is not None:
                frames = augment(frames, rng)
        if self.audio:
            mfcc = audio_input(feat, self.cfg, until=until, name=rec.id)
        return {"frames": frames, "mfcc": mfcc}
