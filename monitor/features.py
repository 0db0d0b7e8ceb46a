"""Model inputs from raw recordings: frame crop/resize (and the hand window beside the crop), occlusion drop,
frame sampling, MFCCs, augmentation.

Everything here works on numpy arrays (no torch), so the data loader, the evaluation and the streaming
monitor share one definition of what the network sees.

Frames: a (T, H, W, 3) uint8 colour stream and a (T, H, W) depth stream (integer millimetres, or float
metres as some TIFF exports hold) covering `region` of the 640x480 head-camera image. The FINO-Net crop
`FeatureConfig.region` is cut from it, resized to `image_size` and stacked to (T, 4, S, S) float32 with
channels R, G, B in [0, 1] and D = metres / depth_max_m clipped to [0, 1].

Audio: 20 MFCCs of mono 16 kHz audio over 32 ms windows with a 32 ms hop, computed by librosa frame by frame
(no centre padding, no clip-wide dB floor), so the MFCC of a prefix of a clip is a prefix of the clip's
MFCC: partial executions and the streaming monitor need nothing recomputed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

HAND_VIEWS = ("auto", "on", "off")
"""Choices of whether a network reads the hand window (`TrainConfig.hand_view`)."""

FULL_FRAME = (0, 0, 640, 480)
"""The head camera's full image, in the coordinates every region is given in."""


@dataclass
class FeatureConfig:
    """How raw recordings become network inputs; saved in every checkpoint (`to_dict` / `from_dict`)."""

    region: tuple[int, int, int, int] = (220, 160, 444, 384)
    """The FINO-Net crop [x0, y0, x1, y1] in the 640x480 head-camera image."""
    image_size: int = 224
    """Side of the square frames fed to the network, pixels."""
    source_size: int | None = None
    """Side, in pixels, of the crop in the frames the network was trained from (set by training: a native data
    set's camera size, 224 in FAILURE frames), which preprocessing resized to `image_size` by area averaging. A
    camera that feeds the network live (the recovery env) renders the crop at this size, so that its frames are
    resized as in training: a crop rendered at `image_size` directly is point-sampled, not averaged. None: the
    same as `image_size`."""
    hand_window_px: int | None = None
    """Side, in full-image pixels, of the window around the gripper the network also reads (set by training
    from data whose camera rendered one): resolution where the action is, since a grain or a 1 cm shift is
    under a pixel of the whole crop at a CPU network's input size. Its frames follow the crop's channels
    (R, G, B, D of the crop, then of the window). A recording without hand windows (a real FAILURE one: it
    has no joint states to place one) is read in whole-crop mode: the crop stands in for the window. None:
    the crop only."""
    hand_source_size: int | None = None
    """Stored side of the hand window in the training data, px: a live camera renders it at this size."""
    depth_max_m: float = 3.0
    """Depth normalisation: metres / depth_max_m, clipped to [0, 1] (0 stays "no reading")."""
    occlusion_depth_m: float = 0.6
    """A frame whose mean crop depth (no-reading pixels count as 0) is nearer than this is taken as
    occluded by the arm and dropped before sampling: between the crop's mean depth with the arm away and with
    the arm under the camera (measured in docs/experiments.md)."""
    n_frames: int = 8
    """Frames per sequence: half from the approach part of the execution, half from the retreat part."""
    sample_rate: int = 16000
    """Audio rate the MFCCs are computed at, Hz (other rates are resampled)."""
    n_mfcc: int = 20
    """MFCC coefficients per window."""
    n_mels: int = 40
    """Mel bands behind the MFCCs (a 512-point FFT at 16 kHz leaves higher counts with empty bands)."""
    window_s: float = 0.032
    """Length of one audio window, s."""
    hop_s: float = 0.032
    """Hop between audio windows, s."""
    audio_windows: int = 512
    """MFCC windows after padding (zeros at the end) or clipping (the end is dropped)."""
    mfcc_mean: tuple[float, ...] | None = None
    """Per-coefficient mean of the training set's MFCCs (set by training); subtracted before padding."""
    mfcc_std: tuple[float, ...] | None = None
    """Per-coefficient standard deviation of the training set's MFCCs; divided by after the mean."""

    def __post_init__(self) -> None:
        # a config read back from JSON holds lists
        self.region = tuple(int(v) for v in self.region)
        for name in ("mfcc_mean", "mfcc_std"):
            value = getattr(self, name)
            if value is not None:
                value = tuple(float(v) for v in value)
                if len(value) != self.n_mfcc:
                    raise ValueError(f"FeatureConfig.{name} needs {self.n_mfcc} values, got {len(value)}")
                setattr(self, name, value)
        if len(self.region) != 4 or self.region[2] <= self.region[0] or self.region[3] <= self.region[1]:
            raise ValueError(f"FeatureConfig.region must be [x0, y0, x1, y1] with x1 > x0, y1 > y0, got {self.region}")
        if self.n_frames < 2 or self.n_frames % 2:
            raise ValueError(f"FeatureConfig.n_frames must be even and >= 2, got {self.n_frames}")
        for name in ("image_size", "sample_rate", "n_mfcc", "n_mels", "audio_windows"):
            if getattr(self, name) < 1:
                raise ValueError(f"FeatureConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("hand_window_px", "hand_source_size"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"FeatureConfig.{name} must be >= 1 or None, got {getattr(self, name)}")
        if self.source_size is not None and self.source_size < 1:
            raise ValueError(f"FeatureConfig.source_size must be >= 1 or None, got {self.source_size}")
        if self.hop_length < 1 or self.n_fft < 1:
            raise ValueError(f"FeatureConfig window_s/hop_s are too short at {self.sample_rate} Hz")

    @property
    def hop_length(self) -> int:
        """Hop in samples (512 at 16 kHz)."""
        return round(self.hop_s * self.sample_rate)

    @property
    def n_fft(self) -> int:
        """Window in samples (512 at 16 kHz)."""
        return round(self.window_s * self.sample_rate)

    @classmethod
    def from_model(cls, model_config, **overrides) -> FeatureConfig:
        """The features a FinoNetConfig expects (its image size, frame count, MFCC size and window count)."""
        return cls(
            **{
                "image_size": model_config.image_size,
                "n_frames": model_config.n_frames,
                "n_mfcc": model_config.n_mfcc,
                "audio_windows": model_config.audio_windows,
                **overrides,
            }
        )

    @property
    def views(self) -> int:
        """Images per frame: the crop, and the hand window when there is one."""
        return 2 if self.hand_window_px else 1

    @property
    def camera_size(self) -> int:
        """Side at which a live camera should render the crop (see `source_size`)."""
        return self.source_size or self.image_size

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FeatureConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown FeatureConfig fields {unknown}; known: {sorted(known)}")
        return cls(**d)


# -- frames -----------------------------------------------------------------------------------------------------


def crop_box(region: tuple, stored_region: tuple, stored_size: tuple[int, int]) -> tuple[int, int, int, int]:
    """Pixel box [x0, y0, x1, y1] of `region` (head-camera coordinates) inside a stored frame of
    `stored_size` (W, H) that covers `stored_region` of the head-camera image."""
    sx0, sy0, sx1, sy1 = stored_region
    rx0, ry0, rx1, ry1 = region
    if rx0 < sx0 or ry0 < sy0 or rx1 > sx1 or ry1 > sy1:
        raise ValueError(
            f"the crop region {tuple(region)} lies outside the stored frames' region {tuple(stored_region)}"
        )
    w, h = stored_size
    kx, ky = w / (sx1 - sx0), h / (sy1 - sy0)
    box = (round((rx0 - sx0) * kx), round((ry0 - sy0) * ky), round((rx1 - sx0) * kx), round((ry1 - sy0) * ky))
    if box[2] <= box[0] or box[3] <= box[1]:
        raise ValueError(f"the crop region {tuple(region)} is empty in stored frames of size {tuple(stored_size)}")
    return box


def preprocess_frames(
    rgb: np.ndarray, depth: np.ndarray, cfg: FeatureConfig, region: tuple | None = None
) -> np.ndarray:
    """(T, H, W, 3) uint8 colour + (T, H, W) depth covering `region` (default: cfg.region, i.e. frames stored
    as the crop; FULL_FRAME for 640x480 frames) -> (T, 4, S, S) float32, channels R, G, B, D."""
    import cv2

    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be (T, H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    if depth.shape != rgb.shape[:3]:
        raise ValueError(f"depth must be (T, H, W) = {rgb.shape[:3]} like rgb, got {depth.shape}")
    depth_m = depth_metres(depth)
    T, H, W = depth.shape
    x0, y0, x1, y1 = crop_box(cfg.region, cfg.region if region is None else region, (W, H))
    S = cfg.image_size
    out = np.empty((T, 4, S, S), np.float32)
    for t in range(T):  # INTER_AREA: the mean depth (occlusion test) survives the resize
        out[t, :3] = cv2.resize(rgb[t, y0:y1, x0:x1], (S, S), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
        out[t, 3] = cv2.resize(depth_m[t, y0:y1, x0:x1], (S, S), interpolation=cv2.INTER_AREA)
    out[:, :3] *= 1.0 / 255.0
    np.clip(out[:, 3] / cfg.depth_max_m, 0.0, 1.0, out=out[:, 3])
    return out


def preprocess_views(
    rgb: np.ndarray,
    depth: np.ndarray,
    cfg: FeatureConfig,
    region: tuple | None = None,
    hand_rgb: np.ndarray | None = None,
    hand_depth: np.ndarray | None = None,
) -> np.ndarray:
    """Frames as the network reads them: `preprocess_frames` of the crop, then, when `cfg` reads the hand
    window, the window's frames (T, h, h, 3) and (T, h, h) resized whole, or the crop again where there are
    none (whole-crop mode) -> (T, 4 x cfg.views, S, S)."""
    crop = preprocess_frames(rgb, depth, cfg, region)
    if cfg.views == 1:
        return crop
    if hand_rgb is None or hand_depth is None:
        return np.concatenate([crop, crop], axis=1)
    hand_rgb = np.asarray(hand_rgb)
    side = hand_rgb.shape[2]
    hand = preprocess_frames(hand_rgb, hand_depth, replace(cfg, region=(0, 0, side, hand_rgb.shape[1])))
    if len(hand) != len(crop):
        raise ValueError(f"{len(hand)} hand windows for {len(crop)} frames")
    return np.concatenate([crop, hand], axis=1)


def depth_metres(depth: np.ndarray) -> np.ndarray:
    """Depth as float32 metres: integer arrays are millimetres, float arrays already metres."""
    depth = np.asarray(depth)
    if np.issubdtype(depth.dtype, np.integer):
        return depth.astype(np.float32) * np.float32(1e-3)
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be integer millimetres or float metres, got {depth.dtype}")
    if np.isnan(depth).any():
        raise ValueError(f"depth contains NaN values ({int(np.isnan(depth).sum())} pixels)")
    return depth.astype(np.float32)


def mean_depth_m(frames: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """(T, 4, S, S) preprocessed frames -> (T,) mean crop depth in metres."""
    return frames[:, 3].mean(axis=(1, 2), dtype=np.float64) * cfg.depth_max_m


def visible(mean_depth: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """(T,) mean crop depths, metres -> (T,) bool, False where the arm occludes the view."""
    return np.asarray(mean_depth) >= cfg.occlusion_depth_m


# -- frame sampling ---------------------------------------------------------------------------------------------


def observed_until(times: np.ndarray, fraction: float) -> float:
    """Sim time up to which the first `fraction` (0, 1] of an execution spanning `times` has been seen."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction of the execution must be in (0, 1], got {fraction}")
    times = np.asarray(times, np.float64)
    return float(times[0] + fraction * (times[-1] - times[0])) if fraction < 1.0 else float(times[-1])


def sample_indices(
    times: np.ndarray,
    visible_mask: np.ndarray,
    n_frames: int = 8,
    *,
    phases: dict | None = None,
    until: float | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Indices of `n_frames` frames: half from the approach part, half from the retreat part of what has
    been seen up to `until` (default: the whole execution), among the visible (non-occluded) frames.

    The parts are the episode's `phases` ("approach" and "retreat" [t0, t1] in sim seconds) when both hold
    a visible observed frame, else the two time halves of the observed span [times[0], until]. A part with
    no frame borrows the other's. `rng` None: evenly spaced (evaluation); else random (training). A part
    with fewer frames than needed repeats frames. Returned in chronological order.
    """
    times, visible_mask = np.asarray(times, np.float64), np.asarray(visible_mask, bool)
    if times.ndim != 1 or times.shape != visible_mask.shape or times.size == 0:
        raise ValueError(
            f"times and visible_mask must be equal non-empty (T,) arrays, got {times.shape}, {visible_mask.shape}"
        )
    until = float(times[-1]) if until is None else float(until)
    seen = np.flatnonzero(visible_mask & (times <= until + 1e-9))
    if seen.size == 0:
        raise ValueError(
            f"no visible frame up to t={until:.3f} s ({visible_mask.sum()} of {times.size} frames visible)"
        )
    first, second = _phase_parts(times, seen, phases) or _time_halves(times, seen, until)
    first, second = (first if first.size else second), (second if second.size else first)
    half = n_frames // 2
    return np.concatenate([_pick(first, half, rng), _pick(second, half, rng)])


def _phase_parts(times: np.ndarray, seen: np.ndarray, phases: dict | None) -> tuple[np.ndarray, np.ndarray] | None:
    if not phases or "approach" not in phases or "retreat" not in phases:
        return None
    parts = []
    for name in ("approach", "retreat"):
        t0, t1 = phases[name]
        parts.append(seen[(times[seen] >= t0 - 1e-9) & (times[seen] <= t1 + 1e-9)])
    return tuple(parts) if all(p.size for p in parts) else None


def _time_halves(times: np.ndarray, seen: np.ndarray, until: float) -> tuple[np.ndarray, np.ndarray]:
    middle = 0.5 * (times[0] + until)
    return seen[times[seen] < middle], seen[times[seen] >= middle]


def _pick(part: np.ndarray, k: int, rng: np.random.Generator | None) -> np.ndarray:
    if rng is None:
        return part[np.round(np.linspace(0, part.size - 1, k)).astype(int)]
    return np.sort(rng.choice(part, size=k, replace=part.size < k))


# -- audio ------------------------------------------------------------------------------------------------------


def mono(audio: np.ndarray, name: str = "audio") -> np.ndarray:
    """A 1-D float32 clip; a 2-D clip (samples x channels or channels x samples) is mixed down."""
    audio = np.asarray(audio)
    if audio.ndim == 2:
        audio = audio.mean(axis=int(np.argmin(audio.shape)))  # the short axis holds the channels
    if audio.ndim != 1:
        raise ValueError(f"{name} must be a 1-D (mono) or 2-D (multi-channel) array, got shape {audio.shape}")
    if not np.issubdtype(audio.dtype, np.floating):
        raise ValueError(f"{name} must hold float samples in [-1, 1], got {audio.dtype}")
    audio = audio.astype(np.float32, copy=False)
    if not np.isfinite(audio).all():
        raise ValueError(f"{name} contains NaN or inf samples")
    return audio


def mfcc_windows(audio: np.ndarray, sample_rate: int, cfg: FeatureConfig, name: str = "audio") -> np.ndarray:
    """Every complete window of a clip -> (W, n_mfcc) float32 raw MFCCs (no normalisation, no padding).

    Resampled to cfg.sample_rate and mixed down to mono first. An empty clip is an error (an audio model
    cannot run on it); a clip shorter than one window gives (0, n_mfcc).
    """
    import librosa

    audio = mono(audio, name)
    if audio.size == 0:
        raise ValueError(f"{name} is empty (0 samples): an audio model needs sound")
    if sample_rate != cfg.sample_rate:
        audio = librosa.resample(audio, orig_sr=sample_rate, target_sr=cfg.sample_rate)
    if audio.size < cfg.n_fft:
        return np.zeros((0, cfg.n_mfcc), np.float32)
    power = librosa.feature.melspectrogram(
        y=audio,
        sr=cfg.sample_rate,
        n_fft=cfg.n_fft,
        hop_length=cfg.hop_length,
        center=False,
        n_mels=cfg.n_mels,
    )
    # no top_db floor: it depends on the loudest window of the whole clip, so a prefix would differ
    log_power = librosa.power_to_db(power, top_db=None)
    return librosa.feature.mfcc(S=log_power, n_mfcc=cfg.n_mfcc).T.astype(np.float32)


def windows_until(n_samples: int, cfg: FeatureConfig) -> int:
    """Number of complete MFCC windows in the first n_samples samples (at cfg.sample_rate)."""
    return 0 if n_samples < cfg.n_fft else 1 + (n_samples - cfg.n_fft) // cfg.hop_length


def samples_until(until: float, audio_t0: float, sample_rate: int) -> int:
    """Number of audio samples recorded up to sim time `until` for a clip starting at `audio_t0`."""
    return max(0, math.floor((until - audio_t0) * sample_rate + 1e-6) + 1)


def normalize_mfcc(windows: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """Subtract the training set's per-coefficient mean and divide by its deviation (when set)."""
    if cfg.mfcc_mean is None or cfg.mfcc_std is None:
        return windows.astype(np.float32, copy=False)
    return ((windows - np.asarray(cfg.mfcc_mean, np.float32)) / np.asarray(cfg.mfcc_std, np.float32)).astype(np.float32)


def fit_windows(windows: np.ndarray, n: int) -> np.ndarray:
    """(W, n_mfcc) -> (n, n_mfcc): clip the end or pad zeros at the end."""
    if windows.shape[0] >= n:
        return np.ascontiguousarray(windows[:n], np.float32)
    return np.pad(windows, ((0, n - windows.shape[0]), (0, 0))).astype(np.float32)


def mfcc(audio: np.ndarray, sample_rate: int, cfg: FeatureConfig) -> np.ndarray:
    """A clip -> the network's audio input (audio_windows, n_mfcc) float32."""
    return fit_windows(normalize_mfcc(mfcc_windows(audio, sample_rate, cfg), cfg), cfg.audio_windows)


# -- augmentation -----------------------------------------------------------------------------------------------


def augment(frames: np.ndarray, rng: np.random.Generator, jitter_p: float = 0.2, flip_p: float = 0.5) -> np.ndarray:
    """The paper's augmentation of one (T, 4 x views, S, S) sequence, the same for every frame, every view and
    for RGB and depth: with probability jitter_p a colour jitter (brightness, contrast, saturation +-20 %, hue
    +-0.05 turn) of the RGB channels; with probability flip_p a vertical flip (as the paper) of all channels."""
    frames = np.array(frames, np.float32, copy=True)
    if rng.random() < jitter_p:
        brightness, contrast, saturation = rng.uniform(0.8, 1.2, size=3)
        hue = rng.uniform(-0.05, 0.05)
        for c in range(0, frames.shape[1], 4):
            frames[:, c : c + 3] = _jitter(frames[:, c : c + 3], brightness, contrast, saturation, hue)
    if rng.random() < flip_p:
        frames = np.ascontiguousarray(frames[:, :, ::-1, :])
    return frames


def _jitter(rgb: np.ndarray, brightness: float, contrast: float, saturation: float, hue: float) -> np.ndarray:
    import cv2

    T, _, S, _ = rgb.shape
    rgb = np.clip(rgb * brightness, 0.0, 1.0)
    gray = (0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2])[:, None]
    rgb = np.clip(
        (rgb - gray.mean(axis=(2, 3), keepdims=True)) * contrast + gray.mean(axis=(2, 3), keepdims=True), 0, 1
    )
    gray = (0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2])[:, None]
    rgb = np.clip(gray + (rgb - gray) * saturation, 0.0, 1.0).astype(np.float32)
    hsv = cv2.cvtColor(rgb.transpose(0, 2, 3, 1).reshape(T * S, S, 3), cv2.COLOR_RGB2HSV)  # float: H in [0, 360)
    hsv[..., 0] = (hsv[..., 0] + 360.0 * hue) % 360.0
    back = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(T, S, S, 3).transpose(0, 3, 1, 2)
    return np.clip(back, 0.0, 1.0)
