"""Tiny synthetic data sets in both on-disk forms, built so that the label is visible and audible:

- frames: a patch whose colour and depth depend on the class appears in the retreat phase; during the
  manipulate phase the "arm" fills the view at 0.3 m (occluded frames, dropped by the sampler);
- audio: a tone whose pitch depends on the class sounds during the manipulate phase.

So a working pipeline (sampling, features, training) learns them quickly, and a broken one does not.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from monitor.labels import CLASSES

SR = 16000
DURATION_S = 2.0
PHASES = {"approach": [0.0, 0.6], "manipulate": [0.6, 1.4], "retreat": [1.4, DURATION_S]}
ACTION_OF = {
    "success": "push",
    "collision": "pick_place",
    "miss": "push",
    "overflow": "pour",
    "spill": "pour",
    "overturn": "stack_tower",
}
TINY = dict(
    image_size=16,
    filters=(4, 8, 8),
    padded=True,
    pooled=True,
    audio_windows=64,
    audio_filters=8,
    audio_kernel=4,
    fc=32,
    audio_fc=16,
    block_dropout=0.0,
    dropout=0.0,
)
"""A model small enough to train in a second on one thread."""
PATCH_RGB = [(40, 200, 40), (220, 30, 30), (30, 30, 220), (230, 230, 20), (220, 20, 220), (20, 220, 220)]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def synth_episode(
    label: str, rng: np.random.Generator, *, n_frames: int = 12, size: tuple[int, int] = (24, 24)
) -> dict:
    """Frames (T, H, W, 3) uint8, depth (T, H, W) uint16 mm, frame_t, audio (N,) float32 of one execution."""
    k = CLASSES.index(label)
    w, h = size
    t = np.linspace(0.0, DURATION_S - 0.05, n_frames)
    rgb = np.clip(100 + rng.normal(0, 8, (n_frames, h, w, 3)), 0, 255).astype(np.uint8)
    depth = (1300 + rng.normal(0, 5, (n_frames, h, w))).astype(np.uint16)
    for i, ti in enumerate(t):
        if PHASES["manipulate"][0] < ti < PHASES["manipulate"][1]:  # the arm in front of the camera
            rgb[i] = 30
            depth[i] = 300
        elif ti >= PHASES["retreat"][0]:
            px, py = w // 4 + rng.integers(0, 3), h // 4 + rng.integers(0, 3)
            rgb[i, py : py + h // 2, px : px + w // 2] = PATCH_RGB[k]
            depth[i, py : py + h // 2, px : px + w // 2] = 1250 - 150 * k
    n = int(DURATION_S * SR)
    ts = np.arange(n) / SR
    tone = (
        0.3 * np.sin(2 * np.pi * 300 * (k + 1) * ts) * ((ts > PHASES["manipulate"][0]) & (ts < PHASES["manipulate"][1]))
    )
    audio = (tone + 0.01 * rng.standard_normal(n)).astype(np.float32)
    return {"rgb": rgb, "depth": depth, "frame_t": t, "audio": audio}


def full_frames(ep: dict) -> dict:
    """The episode as 640x480 head-camera frames: its (small) frames scaled into the FINO-Net crop."""
    import cv2

    x0, y0, x1, y1 = 220, 160, 444, 384
    T = len(ep["frame_t"])
    rgb, depth = np.full((T, 480, 640, 3), 100, np.uint8), np.full((T, 480, 640), 1300, np.uint16)
    for i in range(T):
        rgb[i, y0:y1, x0:x1] = cv2.resize(ep["rgb"][i], (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
        depth[i, y0:y1, x0:x1] = cv2.resize(ep["depth"][i], (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
    return {**ep, "rgb": rgb, "depth": depth}


def hand_only(ep: dict) -> dict:
    """The episode with its evidence moved into a hand window: the crop keeps the arm's occlusion but shows
    no patch (every unoccluded frame is the first one); the window holds the frames with the patch."""
    rgb, depth = ep["rgb"].copy(), ep["depth"].copy()
    plain = ep["frame_t"] >= PHASES["retreat"][0]
    rgb[plain], depth[plain] = rgb[0], depth[0]
    T = len(ep["frame_t"])
    return {
        **ep,
        "rgb": rgb,
        "depth": depth,
        "hand_rgb": ep["rgb"],
        "hand_depth": ep["depth"],
        "hand_region": np.tile(np.array([300, 300, 372, 372], np.int32), (T, 1)),
    }


def write_native(root: Path, labels: list[str], seed: int = 0, hand: bool = False) -> Path:
    """A native data set (docs/native-format.md) with one episode per entry of `labels`; with `hand`, the
    evidence is in the hand windows only (`hand_only`)."""
    rng = np.random.default_rng(seed)
    (root / "episodes").mkdir(parents=True, exist_ok=True)
    (root / "dataset.json").write_text(json.dumps({"format": "fino-twin-native", "version": 1}))
    lines = []
    for i, label in enumerate(labels):
        ep = synth_episode(label, rng)
        ep = hand_only(ep) if hand else ep
        ep_id = f"{ACTION_OF[label]}-{i:04d}"
        camera = {"hand_window_px": 72, "hand_size": 24} if hand else {}
        meta = {
            "camera": {"region": [220, 160, 444, 384], "size": [24, 24], **camera},
            "audio": {"sample_rate": SR},
            "label": label,
            "seed": i,
        }
        path = root / "episodes" / f"{ep_id}.npz"
        np.savez_compressed(
            path,
            rgb=ep["rgb"],
            depth=ep["depth"],
            frame_t=ep["frame_t"],
            audio=ep["audio"],
            audio_t0=np.float64(0.0),
            joint_t=np.zeros(0),
            joint_q=np.zeros((0, 7), np.float32),
            phases=np.array(json.dumps(PHASES)),
            meta=np.array(json.dumps(meta)),
            **{k: ep[k] for k in ("hand_rgb", "hand_depth", "hand_region") if k in ep},
        )
        lines.append(
            json.dumps(
                {
                    "id": ep_id,
                    "file": f"episodes/{ep_id}.npz",
                    "action": ACTION_OF[label],
                    "label": label,
                    "cause": "none" if label == "success" else label,
                    "intended": label,
                    "seed": i,
                    "onset_s": None if label == "success" else 0.8,
                    "duration_s": DURATION_S,
                    "n_frames": len(ep["frame_t"]),
                    "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                }
            )
        )
    (root / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    return root


def write_failure(
    root: Path,
    rows: dict[str, list[tuple[str, str]]],
    *,
    header: str = "name,label,type,start",
    no_wav: tuple[str, ...] = (),
    stereo_44k: tuple[str, ...] = (),
    n_frames: int = 6,
    seed: int = 0,
) -> Path:
    """A FAILURE-layout folder: rows[action folder] = [(name, class label), ...], 640x480 frames with the
    class patch inside the FINO-Net crop, ROS-style timestamps, wavs (some stereo at 44.1 kHz, some missing)."""
    import cv2
    import soundfile

    rng = np.random.default_rng(seed)
    columns = header.split(",")
    for folder, recordings in rows.items():
        lines = [header]
        for name, label in recordings:
            ep = full_frames(synth_episode(label, rng, n_frames=n_frames))
            rgb_dir, depth_dir = root / "rgb_imgs" / folder / name, root / "depth_imgs" / folder / name
            rgb_dir.mkdir(parents=True)
            depth_dir.mkdir(parents=True)
            for i in range(n_frames):
                cv2.imwrite(
                    str(rgb_dir / f"frame{i:07d}.png"),
                    cv2.cvtColor(ep["rgb"][i], cv2.COLOR_RGB2BGR),
                    [cv2.IMWRITE_PNG_COMPRESSION, 0],
                )
                cv2.imwrite(str(depth_dir / f"frame{i:07d}.tiff"), ep["depth"][i], [cv2.IMWRITE_TIFF_COMPRESSION, 1])
                (rgb_dir / f"frame{i:07d}.txt").write_text(f"{1_600_000_000 + ep['frame_t'][i]:.6f}\n")
            if name not in no_wav:
                (root / "audio" / folder).mkdir(parents=True, exist_ok=True)
                audio, sr = ep["audio"], SR
                if name in stereo_44k:
                    import librosa

                    audio = librosa.resample(audio, orig_sr=SR, target_sr=44100)
                    audio, sr = np.stack([audio, audio], axis=1), 44100
                soundfile.write(root / "audio" / folder / f"{name}.wav", audio, sr)
            values = {
                "name": name,
                "label": "0" if label == "success" else "1",
                "type": "" if label == "success" else label,
                "failure_type": "" if label == "success" else label,
                "start": "" if label == "success" else "0.8",
            }
            lines.append(",".join(values.get(c, "x") for c in columns))
        (root / f"{folder}_annotation.txt").write_text("\n".join(lines) + "\n")
    return root


def balanced(classes, per_class: int) -> list[str]:
    return [c for c in classes for _ in range(per_class)]


@pytest.fixture(scope="session")
def native_dir(tmp_path_factory) -> Path:
    """60 native episodes, 10 per class."""
    return write_native(tmp_path_factory.mktemp("native"), balanced(CLASSES, 10))


@pytest.fixture(scope="session")
def hand_dir(tmp_path_factory) -> Path:
    """60 native episodes, 10 per class, whose evidence only the hand windows show."""
    return write_native(tmp_path_factory.mktemp("hand"), balanced(CLASSES, 10), hand=True)


@pytest.fixture(scope="session")
def failure_dir(tmp_path_factory) -> Path:
    """A FAILURE-layout folder: 2 actions, extra columns in a shuffled order, one recording without wav,
    one stereo 44.1 kHz wav."""
    rows = {
        "pour": [("rec_a", "success"), ("rec_b", "overflow"), ("rec_c", "spill"), ("rec_d", "success")],
        "push": [("rec_a", "success"), ("rec_b", "collision"), ("rec_c", "miss"), ("rec_d", "overturn")],
    }
    return write_failure(
        tmp_path_factory.mktemp("failure"),
        rows,
        header="label,start,name,type",
        no_wav=("rec_c",),
        stereo_44k=("rec_b",),
    )


def tiny_train_config(data: Path, out: Path, **kw):
    """A TrainConfig of the tiny model (quiet; the data folder's default feature cache, shared by the tests)."""
    from monitor.train import TrainConfig

    settings = dict(
        task="classify", modalities="rgbda", epochs=6, lr=3e-3, batch_size=8, progress=False, model_overrides=TINY
    )
    return TrainConfig(data=data, out=out, **{**settings, **kw})


@pytest.fixture(scope="session")
def trained_run(native_dir, tmp_path_factory) -> Path:
    """A tiny RGB-D-A classifier trained on native_dir (shared by the evaluation and streaming tests)."""
    from monitor.train import train

    torch.set_num_threads(1)
    return train(tiny_train_config(native_dir, tmp_path_factory.mktemp("runs") / "classify-rgbda"))
