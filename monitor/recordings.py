"""Recordings on disk: the twin's native episodes and the real FAILURE layout, listed and decoded.

Two kinds of `--data` folder, told apart by their contents (`detect_kind`):

- native (docs/native-format.md): `dataset.json` with format "fino-twin-native", `manifest.jsonl`,
  `episodes/<id>.npz`; read with numpy and json alone (no twin import).
- FAILURE (shared/DESIGN.md): `<action>_annotation.txt` csv files (read by header name) beside
  `rgb_imgs/`, `depth_imgs/` and `audio/`.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from monitor.features import FULL_FRAME, crop_box
from monitor.fileio import file_sha256
from monitor.labels import ACTIONS, AUDIO_MODALITIES, CLASSES, FAILURE_ACTIONS, FAILURES, UNTYPED_FAILURE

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
    hand_rgb: np.ndarray | None = None
    """(T, h, h, 3) uint8 window around the gripper of each frame (native episodes whose camera rendered
    one), None otherwise."""
    hand_depth: np.ndarray | None = None
    """(T, h, h) depth of the hand window, like `depth`."""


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
            hand = {k: npz[k] for k in ("hand_rgb", "hand_depth") if k in npz.files}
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
    if hand and (len(hand) != 2 or hand["hand_rgb"].shape[:3] != hand["hand_depth"].shape[:3]):
        raise ValueError(f"{rec.path}: hand_rgb and hand_depth are not a pair of (T, h, h) frames")
    if hand and len(hand["hand_rgb"]) != len(frame_t):
        raise ValueError(f"{rec.path}: {len(hand['hand_rgb'])} hand windows for {len(frame_t)} frames")
    return Episode(
        arrays["rgb"],
        arrays["depth"],
        frame_t,
        region,
        arrays["audio"],
        sample_rate,
        float(arrays["audio_t0"]),
        phases,
        hand.get("hand_rgb"),
        hand.get("hand_depth"),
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


def hand_geometry(rec: Recording) -> tuple[int, int] | None:
    """(window side in full-image px, stored side px) of a recording's hand windows, None when it has none
    (FAILURE recordings, native ones whose camera rendered no window). Decodes the recording."""
    if rec.source != "native":
        return None
    with np.load(rec.path, allow_pickle=False) as npz:
        if "hand_rgb" not in npz.files:
            return None
        camera = json.loads(str(npz["meta"]))["camera"]
    return int(camera["hand_window_px"]), int(camera["hand_size"])


def _stamp(*paths: Path) -> str:
    """Size and mtime of files/folders: changes when a recording is rewritten."""
    parts = []
    for p in paths:
        if p.exists():
            st = p.stat()
            parts.append(f"{st.st_size}:{st.st_mtime_ns}")
    return "|".join(parts)
