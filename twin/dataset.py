"""A twin data set on disk in the native format (docs/native-format.md): one `.npz` per episode,
a `manifest.jsonl` line per finished episode, and `dataset.json` with the generation settings.

Writes are crash-safe: an episode file is written under a temporary name in its final folder,
fsynced and renamed into place, and only then is its manifest line appended (flushed and fsynced),
so every manifest line names a whole file and an interrupted run leaves at most a stray temporary
file (removed the next time the folder is opened for writing). Files are replaced by a rename, and the
manifest, the one file that grows in place, is copied first when it is hard-linked: so extending a copy
made with hard links (`cp -al`, a data set of GBs copied in a moment) leaves the original as it was.
Reading validates every array against the format and the file against the sha256 its manifest line
records; what fails is a `DatasetError` naming the file and the problem, and `Dataset.drop_damaged`
takes such lines out of the manifest so that a resumed run makes those episodes again.

Besides the fields the format lists, `meta` carries `meta["episode"]`: the Episode's own
scalars (id, label, onset and duration on the execution clock...), so that a file read on its
own, without its manifest, gives back the same `Episode`.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import io
import json
import os
import zipfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.episode import Episode
from twin.fileio import TMP_PREFIX, atomic_write, file_sha256

FORMAT = "fino-twin-native"
VERSION = 1
EPISODES_DIR = "episodes"
MANIFEST = "manifest.jsonl"
INFO = "dataset.json"

MANIFEST_FIELDS = (
    "id",
    "file",
    "action",
    "label",
    "cause",
    "intended",
    "seed",
    "onset_s",
    "duration_s",
    "n_frames",
    "sha256",
)
EPISODE_SCALARS = ("id", "action", "seed", "label", "cause", "intended", "onset_s", "duration_s")
"""Episode fields kept in `meta["episode"]` (the arrays have their own entries in the npz)."""

# name -> (dtype kind check, number of dimensions) of every array of an episode file.
ARRAYS: dict[str, tuple[str, int]] = {
    "rgb": ("uint8", 4),
    "depth": ("uint16", 3),
    "frame_t": ("float64", 1),
    "audio": ("float32", 1),
    "audio_t0": ("float64", 0),
    "joint_t": ("float64", 1),
    "joint_q": ("float32", 2),
    "phases": ("str", 0),
    "meta": ("str", 0),
}


OPTIONAL_ARRAYS: dict[str, tuple[str, int]] = {
    "hand_rgb": ("uint8", 4),
    "hand_depth": ("uint16", 3),
    "hand_region": ("int32", 2),
}
"""Arrays of the hand-centred window, stored when the camera renders one (all three or none)."""

_EPISODE_ARRAYS = ("rgb", "depth", "frame_t", "audio", "joint_t", "joint_q")
"""Arrays stored as the Episode holds them."""


class DatasetError(RuntimeError):
    """A data set folder or episode file that cannot be read or written; the message names it."""


# -- one episode file ---------------------------------------------------------------------------


@dataclass
class PackedEpisode:
    """An episode encoded as the bytes of its `.npz` file, with its manifest fields (less `file`/`sha256`).

    Worker processes pack (the compression is the expensive part); the one process that owns the
    manifest stores, so the manifest has a single writer even when the workers sit on other machines.
    """

    entry: dict
    data: bytes


def pack_episode(episode: Episode) -> PackedEpisode:
    """Validate an Episode and encode it as an npz in memory."""
    arrays = {
        **{k: getattr(episode, k) for k in _EPISODE_ARRAYS},
        **{k: getattr(episode, k) for k in OPTIONAL_ARRAYS if getattr(episode, k) is not None},
        "audio_t0": np.float64(episode.audio_t0),
        "phases": np.array(to_json(episode.phases)),
        "meta": np.array(to_json({**episode.meta, "episode": {k: getattr(episode, k) for k in EPISODE_SCALARS}})),
    }
    check_arrays(arrays, f"episode {episode.id}")
    buffer = io.BytesIO()
    # The npz layout of numpy.savez_compressed at deflate level 1: measured ~3x faster than its level 6
    # on twin episodes, for files ~5% larger. np.load reads either.
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
    entry = {k: getattr(episode, k) for k in EPISODE_SCALARS}
    entry["n_frames"] = int(len(episode.frame_t))
    return PackedEpisode(_plain(entry), buffer.getvalue())


def check_arrays(arrays: dict[str, np.ndarray], where: str) -> None:
    """Raise DatasetError unless `arrays` has every array of the format with its dtype and a consistent shape."""
    missing = [k for k in ARRAYS if k not in arrays]
    if missing:
        raise DatasetError(f"{where} lacks array(s) {missing}")
    for name, (dtype, ndim) in ARRAYS.items():
        a = np.asarray(arrays[name])
        kind_ok = a.dtype.kind == "U" if dtype == "str" else a.dtype == np.dtype(dtype)
        if not kind_ok or a.ndim != ndim:
            raise DatasetError(
                f"{where}: array {name!r} is {a.dtype} with shape {a.shape}, expected {dtype} with {ndim} dimension(s)"
            )
    rgb, depth, frame_t = arrays["rgb"], arrays["depth"], arrays["frame_t"]
    if rgb.shape[3] != 3 or depth.shape != rgb.shape[:3] or frame_t.shape != rgb.shape[:1]:
        raise DatasetError(
            f"{where}: rgb {rgb.shape}, depth {depth.shape} and frame_t {frame_t.shape} do not "
            "agree (expected (T, H, W, 3), (T, H, W), (T,))"
        )
    hand = [k for k in OPTIONAL_ARRAYS if k in arrays]
    if hand:
        _check_hand(arrays, hand, where)
    if arrays["joint_q"].shape[0] != arrays["joint_t"].shape[0]:
        raise DatasetError(
            f"{where}: joint_q {arrays['joint_q'].shape} and joint_t {arrays['joint_t'].shape} "
            "have different numbers of samples"
        )


def _check_hand(arrays: dict[str, np.ndarray], present: list[str], where: str) -> None:
    if len(present) != len(OPTIONAL_ARRAYS):
        missing = sorted(set(OPTIONAL_ARRAYS) - set(present))
        raise DatasetError(f"{where} has hand-window array(s) {present} but lacks {missing}")
    for name, (dtype, ndim) in OPTIONAL_ARRAYS.items():
        a = np.asarray(arrays[name])
        if a.dtype != np.dtype(dtype) or a.ndim != ndim:
            raise DatasetError(
                f"{where}: array {name!r} is {a.dtype} with shape {a.shape}, expected {dtype} with {ndim} dimension(s)"
            )
    rgb, depth, region, frames = arrays["hand_rgb"], arrays["hand_depth"], arrays["hand_region"], len(arrays["rgb"])
    if rgb.shape[3] != 3 or depth.shape != rgb.shape[:3] or region.shape != (frames, 4) or len(rgb) != frames:
        raise DatasetError(
            f"{where}: hand_rgb {rgb.shape}, hand_depth {depth.shape} and hand_region {region.shape} do not agree "
            f"with {frames} frames (expected (T, h, h, 3), (T, h, h), (T, 4))"
        )


def read_episode(path: str | os.PathLike, sha256: str | None = None) -> Episode:
    """Load and validate one episode file (against `sha256` when given, e.g. its manifest's)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"episode file {path} is missing")
    if sha256 is not None and file_sha256(path) != sha256:
        raise DatasetError(
            f"episode file {path} does not match the sha256 of its manifest line "
            "(truncated, corrupt or changed since it was written)"
        )
    try:
        with np.load(path, allow_pickle=False) as npz:
            present = set(npz.files)
            arrays = {k: npz[k] for k in (*ARRAYS, *OPTIONAL_ARRAYS) if k in present}
    except Exception as exc:  # zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError: all "unreadable"
        raise DatasetError(f"episode file {path} is not a readable npz ({type(exc).__name__}: {exc})") from exc
    check_arrays(arrays, f"episode file {path}")
    try:
        meta, phases = json.loads(str(arrays["meta"])), json.loads(str(arrays["phases"]))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"episode file {path}: meta or phases is not JSON ({exc})") from exc
    scalars = meta.pop("episode", None)
    if not isinstance(scalars, dict) or any(k not in scalars for k in EPISODE_SCALARS):
        raise DatasetError(f"episode file {path}: meta lacks the episode fields {list(EPISODE_SCALARS)}")
    return Episode(
        **{k: scalars[k] for k in EPISODE_SCALARS},
        **{k: arrays[k] for k in _EPISODE_ARRAYS},
        **{k: arrays[k] for k in OPTIONAL_ARRAYS if k in arrays},
        audio_t0=float(arrays["audio_t0"]),
        phases=phases,
        meta=meta,
    )


def write_episode(root: str | os.PathLike, episode: Episode | PackedEpisode) -> dict:
    """Store one episode in the data set at `root` (created if new): file, then manifest line. Returns the line."""
    return Dataset(root, create=True).write(episode)


# -- the folder -----------------------------------------------------------------------------------


class Dataset:
    """A native data set folder: its settings, its manifest, its episode files.

    Opening reads `dataset.json` and the manifest (a line that is not JSON, e.g. half-written when a
    machine died, is ignored and dropped by `drop_damaged`). `create=True` makes the folder if it is
    missing; `settings` are stored in `dataset.json` for a new folder (see `check_settings` to
    refuse mixing runs of different settings).
    """

    def __init__(self, root: str | os.PathLike, *, create: bool = False, settings: dict | None = None):
        self.root = Path(root)
        self.info_path, self.manifest_path = self.root / INFO, self.root / MANIFEST
        self.episodes_dir = self.root / EPISODES_DIR
        if not self.info_path.exists():
            if not create:
                raise DatasetError(f"{self.root} is not a fino-twin data set (no {INFO})")
            if self.root.is_dir() and any(self.root.iterdir()):
                raise DatasetError(
                    f"{self.root} is not empty and not a fino-twin data set (no {INFO}); "
                    "choose a new or empty output folder"
                )
            self._create(settings or {})
        self.info = self._read_info()
        self.entries: dict[str, dict] = {}
        """Valid-looking manifest lines by id, in manifest order (first line of an id wins)."""
        self.bad_lines: list[str] = []
        """Manifest lines that are not JSON objects with the manifest fields, or repeat an id."""
        self._read_manifest()

    # -- opening --------------------------------------------------------------------------------
    def _create(self, settings: dict) -> None:
        try:
            self.episodes_dir.mkdir(parents=True, exist_ok=True)
            atomic_write(
                self.info_path, (to_json({"format": FORMAT, "version": VERSION, **settings}, indent=1) + "\n").encode()
            )
            self.manifest_path.touch()
        except OSError as exc:
            raise _write_error(self.root, exc) from exc

    def _read_info(self) -> dict:
        try:
            info = json.loads(self.info_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{self.info_path} is not readable JSON: {exc}") from exc
        found = info.get("format") if isinstance(info, dict) else None
        if found != FORMAT:
            raise DatasetError(f"{self.info_path} has format {found!r}, expected {FORMAT!r}")
        if info.get("version") != VERSION:
            raise DatasetError(
                f"{self.info_path} is format version {info.get('version')!r}; this reader knows {VERSION}"
            )
        return info

    def _read_manifest(self) -> None:
        if not self.manifest_path.exists():
            return
        for line in self.manifest_path.read_text().splitlines():
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                entry = None
            if (
                not isinstance(entry, dict)
                or any(k not in entry for k in MANIFEST_FIELDS)
                or entry["id"] in self.entries
            ):
                self.bad_lines.append(line)
                continue
            self.entries[entry["id"]] = entry

    def check_settings(self, settings: dict) -> None:
        """Refuse to add episodes made with other settings than the folder's (they would not belong together)."""
        differing = {}
        for key, asked in _plain(settings).items():
            held = self.info.get(key)
            if isinstance(held, dict) and isinstance(asked, dict):  # name the fields, not two whole dicts
                differing.update(
                    {
                        f"{key}.{k}": (held.get(k), asked.get(k))
                        for k in sorted(set(held) | set(asked))
                        if held.get(k) != asked.get(k)
                    }
                )
            elif held != asked:
                differing[key] = (held, asked)
        if differing:
            detail = "; ".join(f"{k}: folder has {old!r}, asked {new!r}" for k, (old, new) in differing.items())
            raise DatasetError(
                f"{self.root} was generated with other settings ({detail}); "
                "use the same arguments to resume it, or another --out"
            )

    # -- reading --------------------------------------------------------------------------------
    def finished_ids(self) -> set[str]:
        return set(self.entries)

    def path_of(self, episode_id: str) -> Path:
        return self.root / self.entries[episode_id]["file"]

    def read(self, episode_id: str) -> Episode:
        if episode_id not in self.entries:
            raise DatasetError(f"{self.manifest_path} lists no episode {episode_id!r}")
        return read_episode(self.path_of(episode_id), self.entries[episode_id]["sha256"])

    def problems(self) -> dict[str, str]:
        """id -> what is wrong with its file (missing, or not the bytes the manifest recorded)."""
        found = {}
        for episode_id, entry in self.entries.items():
            path = self.root / entry["file"]
            if not path.is_file():
                found[episode_id] = f"episode file {path} is missing"
            elif file_sha256(path) != entry["sha256"]:
                found[episode_id] = f"episode file {path} does not match its manifest sha256"
        return found

    def counts(self) -> dict[str, int]:
        """Episodes per `action/label`, sorted by key."""
        return dict(sorted(Counter(f"{e['action']}/{e['label']}" for e in self.entries.values()).items()))

    def agreement(self) -> dict[str, dict[str, int]]:
        """The oracle-agreement matrix: {intended: {label: episodes}} over the data set."""
        matrix: dict[str, Counter] = {}
        for e in self.entries.values():
            matrix.setdefault(e["intended"], Counter())[e["label"]] += 1
        return {k: dict(sorted(v.items())) for k, v in sorted(matrix.items())}

    # -- writing --------------------------------------------------------------------------------
    def lock(self) -> "_FolderLock":
        """Exclusive hold on the folder for one writer (`with dataset.lock(): ...`)."""
        return _FolderLock(self.root / ".lock")

    def remove_stale_temporaries(self) -> int:
        """Delete temporary files a killed writer left (call while holding `lock`)."""
        stale = list(self.episodes_dir.glob(TMP_PREFIX + "*")) + list(self.root.glob(TMP_PREFIX + "*"))
        for p in stale:
            p.unlink(missing_ok=True)
        return len(stale)

    def drop_damaged(self) -> dict[str, str]:
        """Take the lines of missing or corrupt files (and unreadable lines) out of the manifest, so that a
        resumed run makes those episodes again. Returns {id: problem} of the dropped episodes."""
        damaged = self.problems()
        if damaged or self.bad_lines:
            for episode_id in damaged:
                del self.entries[episode_id]
            self.bad_lines = []
            text = "".join(to_json(e) + "\n" for e in self.entries.values())
            try:
                atomic_write(self.manifest_path, text.encode())
            except OSError as exc:
                raise _write_error(self.root, exc) from exc
        return damaged

    def write(self, episode: Episode | PackedEpisode) -> dict:
        """Store an episode: its file atomically, then its manifest line. Returns the manifest line."""
        packed = episode if isinstance(episode, PackedEpisode) else pack_episode(episode)
        episode_id = packed.entry["id"]
        if episode_id in self.entries:
            raise DatasetError(f"{self.manifest_path} already lists episode {episode_id!r}")
        path = self.episodes_dir / f"{episode_id}.npz"
        entry = {
            **packed.entry,
            "file": path.relative_to(self.root).as_posix(),
            "sha256": hashlib.sha256(packed.data).hexdigest(),
        }
        entry = {k: entry[k] for k in MANIFEST_FIELDS}
        # A file without its manifest line would only be made again: on any failure neither stays.
        try:
            self.episodes_dir.mkdir(parents=True, exist_ok=True)
            atomic_write(path, packed.data)
        except OSError as exc:
            path.unlink(missing_ok=True)  # renamed into place, but its folder could not be synced
            raise _write_error(self.episodes_dir, exc) from exc
        try:
            self._append_line(to_json(entry))
        except OSError as exc:
            path.unlink(missing_ok=True)
            raise _write_error(self.root, exc) from exc
        self.entries[episode_id] = entry
        return entry

    def _append_line(self, line: str) -> None:
        """Append one line; on failure the manifest is cut back to what it was (no half line stays)."""
        if self.manifest_path.stat().st_nlink > 1:  # shared with a copy of the folder (`cp -al`): make it ours
            atomic_write(self.manifest_path, self.manifest_path.read_bytes())
        with open(self.manifest_path, "ab") as fh:
            size = fh.tell()
            try:
                if size and _last_byte(self.manifest_path) != b"\n":  # a line cut off by a crash stays on its own
                    line = "\n" + line
                fh.write((line + "\n").encode())
                fh.flush()
                os.fsync(fh.fileno())
            except OSError:
                fh.truncate(size)
                raise


class _FolderLock:
    def __init__(self, path: Path):
        self.path = path

    def __enter__(self) -> "_FolderLock":
        try:
            self.fh = open(self.path, "a")
        except OSError as exc:
            raise _write_error(self.path.parent, exc) from exc
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.close()
            raise DatasetError(
                f"{self.path.parent} is being written by another process (it holds {self.path})"
            ) from None
        return self

    def __exit__(self, *exc) -> None:
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


# -- helpers --------------------------------------------------------------------------------------


def _last_byte(path: Path) -> bytes:
    with open(path, "rb") as fh:
        fh.seek(-1, os.SEEK_END)
        return fh.read(1)


def _write_error(folder: Path, exc: OSError) -> DatasetError:
    reason = {
        errno.ENOSPC: "the disk is full",
        errno.EDQUOT: "the disk quota is exhausted",
        errno.EACCES: "permission denied",
        errno.EROFS: "the file system is read-only",
        errno.ENOTDIR: "a path component is not a folder",
    }.get(exc.errno, exc.strerror or str(exc))
    return DatasetError(f"cannot write to output folder {folder}: {reason} ({type(exc).__name__}: {exc})")


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays -> Python, tuples -> lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def to_json(value, indent: int | None = None) -> str:
    return json.dumps(_plain(value), indent=indent)
