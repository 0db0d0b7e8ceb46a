"""Recordings on disk -> network inputs: the twin's native episodes and the real FAILURE layout, stratified
splits, a feature cache and the training/evaluation dataset.

Two kinds of `--data` folder, told apart by their contents (`detect_kind`):

- native (docs/native-format.md): `dataset.json` with format "fino-twin-native", `manifest.jsonl`,
  `episodes/<id>.npz`; read with numpy and json alone (no twin import).
- FAILURE (shared/DESIGN.md): `<action>_annotation.txt` csv files (read by header name) beside
  `rgb_imgs/`, `depth_imgs/` and `audio/`.

Decoding a recording (hundreds of PNG/TIFF files, or a compressed npz) is slow compared with a training
step, so its preprocessed frames and raw MFCCs are cached once per feature setting (`FeatureCache`).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from monitor.features import (
    FULL_FRAME,
    FeatureConfig,
    augment,
    crop_box,
    fit_windows,
    mean_depth_m,
    mfcc_windows,
    normalize_mfcc,
    observed_until,
    preprocess_frames,
    sample_indices,
    samples_until,
    visible,
    windows_until,
)
from monitor.fileio import TMP_PREFIX, atomic_path, atomic_write, file_sha256
from monitor.labels import (
    ACTIONS,
    AUDIO_MODALITIES,
    CLASSES,
    FAILURE_ACTIONS,
    FAILURES,
    UNTYPED_FAILURE,
    in_task,
    task_target,
)

SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.7, 0.1, 0.2)
FAILURE_FPS = 30.0
"""Frame rate assumed for a FAILURE recording that has no frame timestamp files at all."""
ANNOTATION_COLUMNS = {"name": "name", "label": "label", "failure_type": "type", "type": "type", "start": "start"}
"""Allowed annotation header names -> the field they fill (`failure_type` and `type` both name the failure type)."""


@dataclass(frozen=True)
class Recording:
    """One execution on disk and its labels."""

    id: str
    """Unique id: the manifest id (native) or `<action folder>/<name>` (FAILURE)."""
    action: str
    """One of labels.ACTIONS."""
    label: str
    """One of labels.CLASSES, or labels.UNTYPED_FAILURE (a failure of unknown type: detection only)."""
    source: str
    """"native" or "failure"."""
    path: Path
    """The episode .npz (native) or the recording's rgb_imgs folder (FAILURE)."""
    depth_dir: Path | None = None
    """FAILURE: the recording's depth_imgs folder."""
    wav: Path | None = None
    """FAILURE: the recording's wav file, None when there is none."""
    onset_s: float | None = None
    """When the failure's evidence first appeared, s (native `onset_s`, FAILURE `start` column), if known."""
    digest: str = ""
    """Content digest (native sha256) or size/mtime stamp (FAILURE), part of the cache key."""

    @property
    def has_audio(self) -> bool:
        return self.source == "native" or self.wav is not None


@dataclass
class RecordSet:
    """The recordings of one data folder."""

    root: Path
    kind: str
    """"native" or "failure"."""
    records: list[Recording]
    skipped_no_audio: list[str] = field(default_factory=list)
    """Ids of recordings left out because they have no wav and audio was needed."""

    def by_id(self) -> dict[str, Recording]:
        return {r.id: r for r in self.records}


@dataclass
class Episode:
    """A decoded recording, raw (before preprocessing)."""

    rgb: np.ndarray
    """(T, H, W, 3) uint8."""
    depth: np.ndarray
    """(T, H, W) integer millimetres or float metres."""
    frame_t: np.ndarray
    """(T,) float64 frame times, s."""
    region: tuple[int, int, int, int]
    """Part of the 640x480 head-camera image the frames cover."""
    audio: np.ndarray | None
    """Samples (mono or multi-channel), None if there is no recording."""
    sample_rate: int | None
    audio_t0: float
    """Time of the first audio sample on the frames' clock, s."""
    phases: dict | None
    """{"approach": [t0, t1], "manipulate": [...], "retreat": [...]} or None."""


@dataclass
class EpisodeFeatures:
    """A recording after the expensive steps (what the cache holds)."""

    frames: np.ndarray
    """(T, 4, S, S) preprocessed frames (float16 when read from the cache)."""
    frame_t: np.ndarray
    """(T,) frame times, s."""
    mean_depth: np.ndarray
    """(T,) mean crop depth, m (for the occlusion test)."""
    mfcc: np.ndarray | None
    """(W, n_mfcc) raw MFCCs of every complete window, None without audio."""
    audio_t0: float
    phases: dict | None


# -- telling the two kinds of folder apart ----------------------------------------------------------------------


def detect_kind(root: Path) -> str:
    """ "native" or "failure" from a folder's contents; ValueError when it is neither."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"data folder {root} does not exist")
    info = root / "dataset.json"
    if info.exists():
        try:
            fmt = json.loads(info.read_text()).get("format")
        except (json.JSONDecodeError, AttributeError) as exc:
            raise ValueError(f"{info} is not a JSON object: {exc}") from exc
        if fmt != "fino-twin-native":
            raise ValueError(f"{info} has format {fmt!r}, expected 'fino-twin-native'")
        return "native"
    if any(root.glob("*_annotation.txt")) and (root / "rgb_imgs").is_dir() and (root / "depth_imgs").is_dir():
        return "failure"
    raise ValueError(
        f"{root} is neither a fino-twin native data set (no dataset.json) nor a FAILURE-layout folder "
        "(*_annotation.txt files with rgb_imgs/ and depth_imgs/ folders)"
    )


def load_records(root: Path, *, need_audio: bool = False) -> RecordSet:
    """All recordings of a data folder of either kind. With need_audio, FAILURE recordings without a wav
    are left out and counted in `skipped_no_audio`."""
    root = Path(root)
    kind = detect_kind(root)
    records = _native_records(root) if kind == "native" else _failure_records(root)
    skipped = [r.id for r in records if need_audio and not r.has_audio]
    return RecordSet(root, kind, [r for r in records if not (need_audio and not r.has_audio)], skipped)


def needs_audio(modalities: str) -> bool:
    return modalities in AUDIO_MODALITIES


# -- native episodes --------------------------------------------------------------------------------------------

_MANIFEST_FIELDS = ("id", "file", "action", "label")


def _native_records(root: Path) -> list[Recording]:
    manifest = root / "manifest.jsonl"
    if not manifest.exists():
        raise ValueError(f"{manifest} is missing")
    records, seen = [], set()
    for line_no, line in enumerate(manifest.read_text().splitlines(), 1):
        if not line.strip():
            continue
        where = f"{manifest} line {line_no}"
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{where} is not JSON: {exc}") from exc
        missing = [k for k in _MANIFEST_FIELDS if k not in entry]
        if missing:
            raise ValueError(f"{where} lacks field(s) {missing}")
        if entry["action"] not in ACTIONS:
            raise ValueError(f"{where}: unknown action {entry['action']!r}; expected one of {ACTIONS}")
        if entry["label"] not in CLASSES:
            raise ValueError(f"{where}: unknown label {entry['label']!r}; expected one of {CLASSES}")
        if entry["id"] in seen:
            raise ValueError(f"{where}: duplicate episode id {entry['id']!r}")
        seen.add(entry["id"])
        path = root / entry["file"]
        if not path.exists():
            raise ValueError(f"{where}: episode file {path} is missing")
        records.append(
            Recording(
                id=entry["id"],
                action=entry["action"],
                label=entry["label"],
                source="native",
                path=path,
                onset_s=entry.get("onset_s"),
                digest=entry.get("sha256") or _stamp(path),
            )
        )
    if not records:
        raise ValueError(f"{manifest} lists no episode")
    return records


def _read_native(rec: Recording) -> Episode:
    if rec.digest and len(rec.digest) == 64 and file_sha256(rec.path) != rec.digest:
        raise ValueError(f"{rec.path} does not match the sha256 in its manifest (changed or corrupt file)")
    try:
        with np.load(rec.path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in ("rgb", "depth", "frame_t", "audio", "audio_t0", "phases", "meta")}
    except KeyError as exc:
        raise ValueError(f"{rec.path} lacks array {exc}") from exc
    except (OSError, ValueError) as exc:
        raise ValueError(f"{rec.path} is not a readable episode .npz: {exc}") from exc
    try:
        meta, phases = json.loads(str(arrays["meta"])), json.loads(str(arrays["phases"])) or None
        region = tuple(meta["camera"]["region"])
        sample_rate = int(meta["audio"]["sample_rate"])
    except json.JSONDecodeError as exc:
        raise ValueError(f"{rec.path}: meta or phases is not JSON ({exc})") from exc
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{rec.path}: meta lacks camera.region or audio.sample_rate ({exc})") from exc
    frame_t = np.asarray(arrays["frame_t"], np.float64)
    if frame_t.shape != arrays["rgb"].shape[:1]:
        raise ValueError(f"{rec.path}: frame_t {frame_t.shape} does not match rgb {arrays['rgb'].shape}")
    return Episode(
        arrays["rgb"], arrays["depth"], frame_t, region, arrays["audio"], sample_rate, float(arrays["audio_t0"]), phases
    )


# -- FAILURE layout ---------------------------------------------------------------------------------------------


def _failure_records(root: Path) -> list[Recording]:
    records = []
    for annotation in sorted(root.glob("*_annotation.txt")):
        folder = annotation.name[: -len("_annotation.txt")]
        action = FAILURE_ACTIONS.get(folder, folder if folder in ACTIONS else None)
        if action is None:
            raise ValueError(
                f"{annotation}: unknown action folder {folder!r}; expected one of "
                f"{sorted(FAILURE_ACTIONS)} (or {ACTIONS})"
            )
        for row, line_no in _annotation_rows(annotation):
            name, label = row["name"], _failure_label(row, annotation, line_no)
            rgb_dir = root / "rgb_imgs" / folder / name
            depth_dir = root / "depth_imgs" / folder / name
            for d in (rgb_dir, depth_dir):
                if not d.is_dir():
                    raise ValueError(f"{annotation} line {line_no} names recording {name!r}, but {d} is missing")
            wav = root / "audio" / folder / f"{name}.wav"
            start = row.get("start", "").strip()
            records.append(
                Recording(
                    id=f"{folder}/{name}",
                    action=action,
                    label=label,
                    source="failure",
                    path=rgb_dir,
                    depth_dir=depth_dir,
                    wav=wav if wav.exists() else None,
                    onset_s=float(start) if start else None,
                    digest=_stamp(rgb_dir, depth_dir, wav),
                )
            )
    return records


def _annotation_rows(annotation: Path):
    with open(annotation, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip().lower() for h in next(reader)]
        except StopIteration:
            raise ValueError(f"{annotation} is empty (expected a header line name,label,...)") from None
        unknown = [h for h in header if h not in ANNOTATION_COLUMNS]
        if unknown:
            raise ValueError(f"{annotation}: unknown column(s) {unknown}; allowed: {sorted(ANNOTATION_COLUMNS)}")
        missing = [h for h in ("name", "label") if h not in header]
        if missing:
            raise ValueError(f"{annotation}: missing required column(s) {missing} in header {header}")
        names = set()
        for line_no, values in enumerate(reader, 2):
            if not any(v.strip() for v in values):
                continue
            if len(values) != len(header):
                raise ValueError(f"{annotation} line {line_no} has {len(values)} fields, the header {len(header)}")
            row = {ANNOTATION_COLUMNS[h]: v.strip() for h, v in zip(header, values)}
            if row["name"] in names:
                raise ValueError(f"{annotation} line {line_no}: recording {row['name']!r} is listed twice")
            names.add(row["name"])
            yield row, line_no


def _failure_label(row: dict, annotation: Path, line_no: int) -> str:
    where = f"{annotation} line {line_no}"
    raw = row["label"].lower()
    if raw not in ("0", "1", "success", "failure"):
        raise ValueError(f"{where}: label {row['label']!r} is not 0 (success) or 1 (failure)")
    failed = raw in ("1", "failure")
    kind = re.sub(r"[\s-]+", "_", row.get("type", "").strip().lower())
    if kind in ("", "none", "success"):
        return UNTYPED_FAILURE if failed else "success"
    if kind not in FAILURES:
        raise ValueError(f"{where}: unknown failure type {row['type']!r}; expected one of {FAILURES}")
    if not failed:
        raise ValueError(f"{where}: label 0 (success) with failure type {row['type']!r}")
    return kind


def _read_failure(rec: Recording) -> Episode:
    import cv2

    stems = sorted(p.stem for p in rec.path.glob("frame*.png"))
    depth_stems = {p.stem for p in rec.depth_dir.glob("frame*.tiff")} | {
        p.stem for p in rec.depth_dir.glob("frame*.tif")
    }
    paired = [s for s in stems if s in depth_stems]  # a frame needs both images
    if not paired:
        raise ValueError(f"{rec.path} and {rec.depth_dir} share no frame (frame*.png with frame*.tiff)")
    rgb, depth = [], []
    for stem in paired:
        image = cv2.imread(str(rec.path / f"{stem}.png"), cv2.IMREAD_COLOR)
        tiff = rec.depth_dir / f"{stem}.tiff"
        d = cv2.imread(str(tiff if tiff.exists() else rec.depth_dir / f"{stem}.tif"), cv2.IMREAD_UNCHANGED)
        if image is None or d is None:
            raise ValueError(f"cannot read frame {stem} of {rec.id} ({rec.path}, {rec.depth_dir})")
        if d.ndim == 3:  # some exporters write depth as 3 identical channels
            d = d[..., 0]
        if d.dtype.kind == "f":  # ROS float depth (32FC1, metres) marks "no reading" with NaN (REP 118); ours is 0
            d = np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0)
        if d.shape != image.shape[:2]:
            raise ValueError(f"{rec.depth_dir / stem}: depth {d.shape} and colour {image.shape[:2]} sizes differ")
        rgb.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        depth.append(d)
    stamps = [rec.path / f"{s}.txt" for s in paired]
    if all(p.exists() for p in stamps):
        frame_t = np.array([float(p.read_text().split()[0]) for p in stamps])
        frame_t -= frame_t[0]  # recordings carry absolute (ROS) times
    elif not any(p.exists() for p in stamps):
        frame_t = np.arange(len(paired)) / FAILURE_FPS
    else:
        raise ValueError(f"{rec.path}: some frames have a timestamp .txt and others not")
    audio, sample_rate = None, None
    if rec.wav is not None:
        import soundfile

        try:
            audio, sample_rate = soundfile.read(rec.wav, dtype="float32")
        except RuntimeError as exc:
            raise ValueError(f"cannot read {rec.wav}: {exc}") from exc
    return Episode(np.stack(rgb), np.stack(depth), frame_t, FULL_FRAME, audio, sample_rate, 0.0, None)


def read_episode(rec: Recording) -> Episode:
    """Decode a recording from disk (slow; `FeatureCache.features` caches what follows from it)."""
    return _read_native(rec) if rec.source == "native" else _read_failure(rec)


def crop_side(rec: Recording, region: tuple) -> int:
    """Width in pixels of the crop `region` in a recording's stored frames (decodes the recording)."""
    ep = read_episode(rec)
    x0, _, x1, _ = crop_box(region, ep.region, (ep.rgb.shape[2], ep.rgb.shape[1]))
    return x1 - x0


def episode_features(rec: Recording, cfg: FeatureConfig, episode: Episode | None = None) -> EpisodeFeatures:
    """Decode and preprocess one recording (no cache)."""
    ep = read_episode(rec) if episode is None else episode
    try:
        frames = preprocess_frames(ep.rgb, ep.depth, cfg, region=ep.region)
        mfcc = None if ep.audio is None else mfcc_windows(ep.audio, ep.sample_rate, cfg, name=f"audio of {rec.id}")
    except ValueError as exc:
        raise ValueError(f"{rec.id} ({rec.path}): {exc}") from exc
    return EpisodeFeatures(frames, ep.frame_t, mean_depth_m(frames, cfg), mfcc, ep.audio_t0, ep.phases)


# -- feature cache ----------------------------------------------------------------------------------------------

_CACHE_FIELDS = ("region", "image_size", "depth_max_m", "sample_rate", "n_mfcc", "n_mels", "window_s", "hop_s")


class FeatureCache:
    """Preprocessed frames (float16 .npy, read memory-mapped) and raw MFCCs per recording, under
    `root/<hash of the preprocessing settings>/`. root None: nothing is stored (every access decodes)."""

    def __init__(self, root: Path | None, cfg: FeatureConfig):
        self.cfg = cfg
        key = hashlib.sha1(json.dumps({k: getattr(cfg, k) for k in _CACHE_FIELDS}, sort_keys=True).encode()).hexdigest()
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
            _rmtree(tmp)


def default_cache_root(data: Path) -> Path:
    """`<data>/.monitor_cache` when the data folder is writable, else a per-user cache folder."""
    data = Path(data).resolve()
    if os.access(data, os.W_OK):
        return data / ".monitor_cache"
    return Path.home() / ".cache" / "fino-twin" / hashlib.sha1(str(data).encode()).hexdigest()[:16]


# -- model inputs -----------------------------------------------------------------------------------------------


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


# -- splits -----------------------------------------------------------------------------------------------------

_SLOTS = ("train", "test", "train", "train", "val", "train", "test", "train", "train", "train")
"""7 train, 1 val, 2 test in every 10 consecutive recordings of the stratum-ordered list."""


def make_split(records: list[Recording], seed: int) -> dict[str, list[str]]:
    """70/10/20 split stratified by (action, label), by seed.

    Recordings are shuffled within each stratum, the strata laid end to end, and consecutive recordings
    dealt to train/val/test by a fixed 7:1:2 pattern: every stratum and the whole set get their share to
    within one recording.
    """
    rng = np.random.default_rng(seed)
    strata: dict[tuple[str, str], list[str]] = {}
    for r in sorted(records, key=lambda r: r.id):
        strata.setdefault((r.action, r.label), []).append(r.id)
    ordered = [i for key in sorted(strata) for i in rng.permutation(strata[key]).tolist()]
    split = {name: [] for name in SPLITS}
    for position, rec_id in enumerate(ordered):
        split[_SLOTS[position % len(_SLOTS)]].append(rec_id)
    return split


def extend_split(split: dict[str, list[str]], records: list[Recording], seed: int) -> dict[str, list[str]]:
    """`split` with the recordings it does not name dealt 70/10/20 by `make_split`'s rule (seed over them
    alone). Every named recording stays in its part, so a model trained on `split` has seen none of the
    extended test part, and the test set of `split` is still inside it (e.g. after the data set has grown)."""
    named = {i for name in SPLITS for i in split[name]}
    new = make_split([r for r in records if r.id not in named], seed)
    return {name: list(split[name]) + new[name] for name in SPLITS}


def save_split(path: Path, split: dict[str, list[str]], *, seed: int, data: Path, **extra) -> None:
    """Write a split file: its seed, fractions and data folder, `extra` fields, then the three id lists."""
    atomic_write(
        path, json.dumps({"seed": seed, "fractions": SPLIT_FRACTIONS, "data": str(data), **extra, **split}, indent=1)
    )


def write_split(
    data: Path, out: Path, *, seed: int = 0, extend: Path | None = None
) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Split the recordings of `data` 70/10/20 into the split file `out` (which must not exist yet), or, with
    `extend`, keep that split's parts and deal the recordings it does not name (`extend_split`). Returns the
    split written and the recordings this call dealt into each part (all of them without `extend`)."""
    if out.exists():
        raise ValueError(f"{out} exists; a run may be using it as its split: choose another path")
    recset = load_records(data)
    old, extra = {name: [] for name in SPLITS}, {}
    if extend is not None:
        old, extra = load_split(extend), {"extends": str(extend)}
        apply_split(recset, old, extend)  # every id it names must be in the data
    split = extend_split(old, recset.records, seed)
    save_split(out, split, seed=seed, data=data, **extra)
    return split, {name: split[name][len(old[name]) :] for name in SPLITS}


def load_split(path: Path) -> dict[str, list[str]]:
    try:
        content = json.loads(Path(path).read_text())
        return {name: list(content[name]) for name in SPLITS}
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a split file with train/val/test id lists: {exc}") from exc


def apply_split(
    recset: RecordSet, split: dict[str, list[str]], split_path: Path | str = "the split"
) -> dict[str, list[Recording]]:
    """Recordings of each part of a split. An id that the data folder lacks is an error, unless the folder
    has it but it was skipped for missing audio."""
    by_id, skipped = recset.by_id(), set(recset.skipped_no_audio)
    parts = {}
    for name in SPLITS:
        missing = [i for i in split[name] if i not in by_id and i not in skipped]
        if missing:
            raise ValueError(
                f"{split_path} names {len(missing)} recording(s) that {recset.root} lacks, e.g. {missing[:3]}"
            )
        parts[name] = [by_id[i] for i in split[name] if i in by_id]
    return parts


# -- small file helpers -----------------------------------------------------------------------------------------


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Old name kept for policies/ until it uses `monitor.fileio.atomic_path` directly."""
    with atomic_path(path) as tmp:
        write(tmp)


atomic_write_text = atomic_write  # old name kept for policies/ until it uses monitor.fileio.atomic_write


def _stamp(*paths: Path) -> str:
    """Size and mtime of files/folders: changes when a recording is rewritten."""
    parts = []
    for p in paths:
        if p.exists():
            st = p.stat()
            parts.append(f"{st.st_size}:{st.st_mtime_ns}")
    return "|".join(parts)


def _rmtree(path: Path) -> None:
    import shutil

    shutil.rmtree(path, ignore_errors=True)
