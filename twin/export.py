"""Export a native twin data set to the real FAILURE data set's layout, so that tools written for the
real recordings read twin episodes unchanged:

```
<out>/rgb_imgs/<action>/<id>/frame0000000.png   (+ frame0000000.txt: the frame's time, s)
<out>/depth_imgs/<action>/<id>/frame0000000.tiff   uint16 millimetres, 0 = no reading
<out>/audio/<action>/<id>.wav                    16 kHz mono PCM16
<out>/<action>_annotation.txt                    csv: name,label,type,start
```

Action folders are the real release's names (`place`, `pour`, `push`, `put_in`, `put_on`). The
annotation's `label` is 0 for a success and 1 for a failure; the extra columns `type` (the twin's
label: success, collision, ...) and `start` (failure onset, s, empty for none) are those newer
annotation files carry.

Frames: the real frames are whole 640x480 head-camera images (FINO-Net crops (220,160)-(444,384) of
them), while the twin stores only `meta.camera.region`, possibly at a lower resolution
(`meta.camera.size`). Each exported frame is therefore a 640x480 canvas with the stored region
resized back to its true pixel size (224x224 for the default crop) and pasted where it belongs;
the rest is black in colour and 0 (no reading) in depth.

Times: every stream is written on the clock of the first frame (frame 0 at t = 0): the frame
.txt files, the `start` onset, and the wav, whose first sample is moved (padded with silence or
trimmed) to the first frame's instant, as the real recordings start both streams together.

Each recording is written into a temporary folder and renamed into place, and the annotation files
atomically, so an interrupted export leaves no half recording; re-exporting skips recordings whose
source file is unchanged (`.export.json` holds their sha256).
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from twin.dataset import Dataset, DatasetError, read_episode, to_json
from twin.episode import Episode
from twin.fileio import atomic_write

FAILURE_FOLDERS = {
    "pick_place": "place",
    "pour": "pour",
    "push": "push",
    "put_in_container": "put_in",
    "stack_tower": "put_on",
}
"""The twin's action -> the real release's action folder."""
FULL_SIZE = (640, 480)
"""(W, H) of the head camera's whole image."""
SAMPLE_RATE = 16_000
"""The FAILURE recordings' audio rate, Hz."""
STATE_FILE = ".export.json"


def export_failure(native_root: str | os.PathLike, out_root: str | os.PathLike) -> dict:
    """Write every episode of the native data set at `native_root` to the FAILURE layout under `out_root`.
    Returns {"out", "recordings", "written"}."""
    dataset, out = Dataset(native_root), Path(out_root)
    state_path = out / STATE_FILE
    exported: dict[str, dict] = {}  # id -> {"sha256": source file, "frame0_s": time of its first frame}
    written = 0
    try:
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob("*_imgs/*/.tmp-*"):  # recordings a killed export left half-written
            shutil.rmtree(stale, ignore_errors=True)
        if state_path.exists():
            exported = json.loads(state_path.read_text())
        rows: dict[str, list[list]] = {folder: [] for folder in FAILURE_FOLDERS.values()}
        for episode_id, entry in sorted(dataset.entries.items()):  # by id: the manifest's order is the workers'
            folder = FAILURE_FOLDERS[entry["action"]]
            done = exported.get(episode_id, {})
            if done.get("sha256") != entry["sha256"] or not (out / "rgb_imgs" / folder / episode_id).is_dir():
                episode = read_episode(dataset.path_of(episode_id), entry["sha256"])
                write_recording(out, folder, episode)
                done = exported[episode_id] = {"sha256": entry["sha256"], "frame0_s": float(episode.frame_t[0])}
                written += 1
            onset = entry["onset_s"]
            rows[folder].append(
                [
                    episode_id,
                    int(entry["label"] != "success"),
                    entry["label"],
                    "" if onset is None else f"{onset - done['frame0_s']:.4f}",
                ]
            )
        for folder, folder_rows in rows.items():
            if folder_rows:
                atomic_write(out / f"{folder}_annotation.txt", _csv([["name", "label", "type", "start"], *folder_rows]))
    except OSError as exc:
        raise DatasetError(f"cannot write the FAILURE export to {out}: {exc}") from exc
    finally:
        if written:
            atomic_write(state_path, to_json(exported).encode())
    return {"out": str(out), "recordings": len(dataset.entries), "written": written}


def write_recording(out: Path, folder: str, episode: Episode) -> None:
    """One episode's frames, depth images and wav in the FAILURE layout (each folder renamed into place)."""
    import cv2
    import soundfile

    region = tuple(episode.meta["camera"]["region"])
    times = episode.frame_t - episode.frame_t[0]
    for kind in ("rgb_imgs", "depth_imgs"):
        final = out / kind / folder / episode.id
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".tmp-{episode.id}."))
        try:
            for i, t in enumerate(times):
                name = f"frame{i:07d}"
                if kind == "rgb_imgs":
                    image = cv2.cvtColor(full_frame(episode.rgb[i], region, cv2.INTER_LINEAR), cv2.COLOR_RGB2BGR)
                    _imwrite(tmp / f"{name}.png", image)
                    (tmp / f"{name}.txt").write_text(f"{t:.6f}\n")
                else:
                    _imwrite(tmp / f"{name}.tiff", full_frame(episode.depth[i], region, cv2.INTER_NEAREST))
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    wav = out / "audio" / folder / f"{episode.id}.wav"
    wav.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    soundfile.write(buffer, aligned_audio(episode), SAMPLE_RATE, subtype="PCM_16", format="WAV")
    atomic_write(wav, buffer.getvalue())


def full_frame(image: np.ndarray, region: tuple[int, int, int, int], interpolation: int) -> np.ndarray:
    """A 640x480 canvas (zeros) with `image`, the stored frames of `region`, resized to the region's true
    pixel size and pasted in place."""
    import cv2

    x0, y0, x1, y1 = region
    canvas = np.zeros((FULL_SIZE[1], FULL_SIZE[0], *image.shape[2:]), image.dtype)
    canvas[y0:y1, x0:x1] = cv2.resize(image, (x1 - x0, y1 - y0), interpolation=interpolation).reshape(
        y1 - y0, x1 - x0, *image.shape[2:]
    )
    return canvas


def aligned_audio(episode: Episode) -> np.ndarray:
    """The microphone at 16 kHz with sample 0 at the first frame's instant."""
    rate = int(episode.meta["audio"]["sample_rate"])
    audio = np.asarray(episode.audio, np.float32)
    if rate != SAMPLE_RATE:
        import librosa

        audio = librosa.resample(audio, orig_sr=rate, target_sr=SAMPLE_RATE)
    shift = int(round((episode.audio_t0 - episode.frame_t[0]) * SAMPLE_RATE))
    audio = np.concatenate([np.zeros(shift, np.float32), audio]) if shift > 0 else audio[-shift:]
    return np.clip(audio, -1.0, 1.0)


def _imwrite(path: Path, image: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), image):
        raise OSError(f"cv2.imwrite could not write {path}")


def _csv(rows: list[list]) -> bytes:
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows(rows)
    return text.getvalue().encode()
