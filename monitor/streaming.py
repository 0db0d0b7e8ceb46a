"""On-demand online failure monitoring: feed sensor data as it arrives, ask for a verdict at any moment.

Per update the cost is constant: the one new frame is preprocessed and, unless the arm occludes it, run
through the network's per-frame stem (`FinoNet.frame_stem`, block 1's convs and pool; with `frame_delta`
beside its difference from the first visible frame, the first frame of every evaluation sequence) and cached; the MFCC
grows by the windows the new audio completes. `predict()` samples the cached stems exactly as the batch
pipeline samples frames for the execution seen so far (evenly spaced, 4 approach + 4 retreat) and runs only
the recurrent rest of the network (`forward_from_stem`), so its answer equals the batch model's on the same
frames and audio: the paper's decision, for evaluation.

`predict_incremental()` is the decision at camera rate: the ConvLSTMs' state is carried from frame to frame
instead (`FinoNet.recurrent_step`), committing a frame every `stride_s` of the execution (the spacing the
sampled frames had in training, where a whole execution gave 8), and a decision costs one step on the latest
frame from that state, not the 8-frame recurrence. Its frames are not the sampled decision's, so its verdict
differs from it (`benchmarks/incremental_verdict.py` measures both).

    monitor = StreamingMonitor("runs/detect-rgbda-compact-s0/best.pt")
    monitor.reset(phases=planned_phases)          # optional approach/retreat times of this execution
    for rgb, depth, chunk, t in sensor_stream:    # chunk: audio samples since the previous update
        monitor.update(rgb, depth, chunk, t)
        p = monitor.predict()                     # {"success": 0.93, "failure": 0.07}
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from monitor import features
from monitor.checkpoint import Checkpoint, load_checkpoint

INCREMENTAL_STRIDE_S = 1.5
"""The incremental verdict's default spacing of committed frames: 8 sampled frames over a 12 s execution."""


class StreamingMonitor:
    """A trained FINO-Net fed one frame (and the audio since the last frame) at a time.

    Frames: rgb (H, W, 3) uint8 and depth (H, W) (uint16 mm or float m) covering `region` of the 640x480
    head-camera image (default: the FINO-Net crop itself, as the twin stores it). Audio chunks: mono (or
    multi-channel, mixed down) float samples at the checkpoint's `features.sample_rate` (16 kHz), contiguous.
    """

    def __init__(self, checkpoint: Checkpoint | str | Path, *, region: tuple[int, int, int, int] | None = None):
        self.ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
        self.model = self.ckpt.model.eval()
        self.mcfg = self.ckpt.config
        self.features = features.FeatureConfig.from_dict(self.ckpt.features)
        self.region = tuple(region) if region is not None else self.features.region
        self.labels = self.ckpt.labels
        self.reset()

    def reset(self, phases: dict | None = None, stride_s: float = INCREMENTAL_STRIDE_S) -> None:
        """Forget everything seen; start a new execution, optionally with its approach/retreat times
        ({"approach": [t0, t1], "retreat": [t0, t1]}, sim seconds) for the phase-based frame sampling, and the
        incremental verdict's spacing of committed frames (`stride_s`: e.g. the action's expected duration / 8)."""
        if not stride_s > 0:
            raise ValueError(f"stride_s must be positive, got {stride_s}")
        self.phases = phases
        self.stride_s = float(stride_s)
        self._state = None  # the incremental verdict's recurrent state, over the committed frames
        self._committed: int | None = None  # the last frame it committed
        self._next_commit_t = -np.inf
        self._scanned = 0  # visible frames the incremental verdict has considered
        self._times: list[float] = []
        self._visible: list[bool] = []
        self._frames: dict[
            int, torch.Tensor
        ] = {}  # frame number -> (1, C, S, S) input of each visible frame (frame_delta)
        self._stems: dict[tuple[int, int], torch.Tensor] = {}  # (frame, reference frame) -> (stem C, H, W)
        self._pending = np.zeros(0, np.float32)  # audio samples not yet part of a complete window
        self._windows: list[np.ndarray] = []  # normalised MFCC windows so far (at most audio_windows)
        self._n_windows = 0

    @property
    def frames_seen(self) -> int:
        return len(self._times)

    @torch.no_grad()
    def update(
        self,
        rgb: np.ndarray | None,
        depth: np.ndarray | None,
        audio_chunk: np.ndarray | None,
        t: float,
        hand: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Add the frame taken at sim time t (s) and the audio recorded since the previous update. `hand`: the
        (rgb, depth) of the window around the gripper at that instant, for a monitor that reads one (without
        it, whole-crop mode: the crop stands in for the window)."""
        if self._times and t <= self._times[-1]:
            raise ValueError(f"update times must increase: got t={t} after t={self._times[-1]}")
        if self.mcfg.uses_vision:
            if rgb is None or depth is None:
                raise ValueError(f"FinoNet-{self.mcfg.modalities} needs rgb and depth in every update")
            hand_rgb, hand_depth = (
                (None, None) if hand is None else (np.asarray(hand[0])[None], np.asarray(hand[1])[None])
            )
            frame = features.preprocess_views(
                np.asarray(rgb)[None], np.asarray(depth)[None], self.features, self.region, hand_rgb, hand_depth
            )
            seen = bool(features.visible(features.mean_depth_m(frame, self.features), self.features)[0])
            if seen:
                i = len(self._times)
                self._frames[i] = torch.from_numpy(frame)[:, self.mcfg.input_channels]
                self._stem(
                    i, min(self._frames)
                )  # now, so that a decision costs little (the first frame is the usual reference)
                if not self.mcfg.frame_delta:
                    del self._frames[i]  # its stem is all a decision needs
        else:
            seen = True
        self._times.append(float(t))
        self._visible.append(seen)
        if self.mcfg.uses_audio and audio_chunk is not None and len(audio_chunk):
            self._extend_audio(features.mono(audio_chunk, "audio_chunk"))

    def _stem(self, i: int, reference: int) -> torch.Tensor:
        """Stem of visible frame i in a sequence that begins with frame `reference` (cached)."""
        key = (i, reference if self.mcfg.frame_delta else i)
        if key not in self._stems:
            ref = self._frames[reference] if self.mcfg.frame_delta else None
            self._stems[key] = self.model.frame_stem(self._frames[i], ref)[0]
        return self._stems[key]

    def _extend_audio(self, chunk: np.ndarray) -> None:
        cfg = self.features
        self._pending = np.concatenate([self._pending, chunk])
        complete = features.windows_until(self._pending.size, cfg)
        if complete == 0:
            return
        if self._n_windows < cfg.audio_windows:  # beyond that the batch pipeline clips too
            used = self._pending[: (complete - 1) * cfg.hop_length + cfg.n_fft]
            self._windows.append(features.normalize_mfcc(features.mfcc_windows(used, cfg.sample_rate, cfg), cfg))
        self._n_windows += complete
        self._pending = self._pending[complete * cfg.hop_length :]

    @torch.no_grad()
    def predict(self) -> dict[str, float]:
        """Class probabilities from what has been seen so far."""
        stem = None
        if self.mcfg.uses_vision:
            if not any(self._visible):
                raise ValueError(f"no visible frame yet ({self.frames_seen} updates, all occluded or none)")
            idx = features.sample_indices(
                np.array(self._times),
                np.array(self._visible),
                self.features.n_frames,
                phases=self.phases,
                until=self._times[-1],
            )
            stem = torch.stack([self._stem(int(i), int(idx[0])) for i in idx])[None]
        probs = torch.softmax(self.model.forward_from_stem(stem, self._mfcc()), dim=1)[0]
        return dict(zip(self.labels, probs.tolist()))

    @torch.no_grad()
    def predict_incremental(self) -> dict[str, float]:
        """Class probabilities from the carried recurrent state and the latest visible frame (see the module)."""
        if not self.mcfg.uses_vision:
            return self.predict()  # audio alone: nothing recurrent to carry, the decision is cheap
        visible = np.flatnonzero(self._visible)
        if visible.size == 0:
            raise ValueError(f"no visible frame yet ({self.frames_seen} updates, all occluded or none)")
        reference = int(visible[0])
        for i in visible[self._scanned :]:  # commit the first frame, then one at or past every stride mark
            t = self._times[i]
            if t >= self._next_commit_t - 1e-9:
                self._state = self.model.recurrent_step(self._stem(int(i), reference), self._state)
                self._committed = int(i)
                t0 = self._times[reference]
                self._next_commit_t = t0 + (np.floor((t - t0) / self.stride_s + 1e-9) + 1) * self.stride_s
        self._scanned = visible.size
        latest = int(visible[-1])
        stem = self._stem(latest, reference)
        state = self._state if latest == self._committed else self.model.recurrent_step(stem, self._state)
        probs = torch.softmax(self.model.forward_from_state(state, stem, self._mfcc()), dim=1)[0]
        return dict(zip(self.labels, probs.tolist()))

    def _mfcc(self) -> torch.Tensor | None:
        """(1, audio_windows, n_mfcc) of the audio so far, fitted as the batch pipeline fits it (None: no audio)."""
        if not self.mcfg.uses_audio:
            return None
        if not self._windows and self._pending.size == 0:
            raise ValueError("no audio yet: an audio model needs the audio chunks in update()")
        windows = np.concatenate(self._windows) if self._windows else np.zeros((0, self.features.n_mfcc), np.float32)
        return torch.from_numpy(features.fit_windows(windows, self.features.audio_windows))[None]
