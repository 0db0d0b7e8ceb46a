"""The native data set on disk: round trip, crash safety, corrupt files, and the FAILURE-layout export,
all read back by the monitor's own loader (which never imports the twin)."""

from __future__ import annotations

import errno
import io
import json
import os

import numpy as np
import pytest

from monitor import recordings
from twin import dataset as ds
from twin import fileio
from twin.dataset import Dataset, DatasetError, read_episode, write_episode
from twin.episode import Episode
from twin.export import FAILURE_FOLDERS, export_failure

REGION = [220, 160, 444, 384]


def fake_episode(
    action: str = "push",
    seed: int = 0,
    label: str = "success",
    *,
    frames: int = 6,
    size: int = 8,
    onset_s: float | None = None,
    rng_seed: int | None = None,
) -> Episode:
    """A small episode of random arrays with the meta fields readers rely on."""
    rng = np.random.default_rng(seed if rng_seed is None else rng_seed)
    rate, duration = 16_000, frames / 10
    n_joints = int(duration * 50)
    return Episode(
        id=f"{action}-{label}-{seed:06d}",
        action=action,
        seed=seed,
        label=label,
        cause="none" if label == "success" else "misaligned_grasp",
        intended=label,
        onset_s=onset_s,
        duration_s=duration,
        rgb=rng.integers(0, 256, (frames, size, size, 3), dtype=np.uint8),
        depth=rng.integers(0, 2000, (frames, size, size), dtype=np.uint16),
        frame_t=np.arange(frames) / 10.0,
        audio=rng.uniform(-0.5, 0.5, int(duration * rate)).astype(np.float32),
        audio_t0=0.0,
        joint_t=np.arange(n_joints) / 50.0,
        joint_q=rng.normal(size=(n_joints, 7)).astype(np.float32),
        phases={
            "approach": [0.0, duration / 3],
            "manipulate": [duration / 3, 2 * duration / 3],
            "retreat": [2 * duration / 3, duration],
        },
        meta={
            "action": action,
            "seed": seed,
            "label": label,
            "camera": {"region": REGION, "size": [size, size]},
            "audio": {"sample_rate": rate},
            "scene": {"objects": [("cube", 0.05)]},
        },
    )


def same_episode(a: Episode, b: Episode) -> None:
    for name in ("rgb", "depth", "frame_t", "audio", "joint_t", "joint_q"):
        got, want = getattr(a, name), getattr(b, name)
        assert got.dtype == want.dtype and np.array_equal(got, want), name
    for name in ds.EPISODE_SCALARS + ("audio_t0", "phases"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.meta == json.loads(json.dumps(b.meta))  # JSON turns tuples into lists


def test_round_trip_and_the_monitor_reads_it(tmp_path):
    episodes = [fake_episode("push", 1), fake_episode("pour", 2, "spill", onset_s=0.31)]
    entries = [write_episode(tmp_path, ep) for ep in episodes]
    assert list(entries[1]) == list(ds.MANIFEST_FIELDS)
    assert entries[1]["sha256"] == ds.file_sha256(tmp_path / entries[1]["file"])
    assert (entries[1]["label"], entries[1]["onset_s"], entries[1]["n_frames"]) == ("spill", 0.31, 6)
    data = Dataset(tmp_path)
    for ep in episodes:
        same_episode(data.read(ep.id), ep)
        same_episode(read_episode(data.path_of(ep.id)), ep)  # a file alone gives the whole Episode back
    assert data.counts() == {"pour/spill": 1, "push/success": 1}
    assert data.agreement() == {"spill": {"spill": 1}, "success": {"success": 1}}
    info = json.loads((tmp_path / "dataset.json").read_text())
    assert (info["format"], info["version"]) == ("fino-twin-native", 1)

    records = recordings.load_records(tmp_path)
    assert records.kind == "native" and [r.id for r in records.records] == [ep.id for ep in episodes]
    loaded = recordings.read_episode(records.by_id()[episodes[1].id])
    assert np.array_equal(loaded.rgb, episodes[1].rgb) and loaded.region == tuple(REGION)
    assert loaded.sample_rate == 16_000 and loaded.phases == episodes[1].phases


def test_failure_between_write_and_rename_leaves_nothing(tmp_path, monkeypatch):
    write_episode(tmp_path, fake_episode("push", 1))
    manifest_before = (tmp_path / "manifest.jsonl").read_text()

    def no_rename(src, dst):
        raise OSError(errno.EIO, "injected I/O error")

    monkeypatch.setattr(ds.os, "replace", no_rename)
    with pytest.raises(DatasetError, match="episodes"):
        write_episode(tmp_path, fake_episode("push", 2))
    assert sorted(p.name for p in (tmp_path / "episodes").iterdir()) == ["push-success-000001.npz"]
    assert (tmp_path / "manifest.jsonl").read_text() == manifest_before


def test_disk_full_is_a_clear_error_and_leaves_no_partial_file(tmp_path, monkeypatch):
    data = Dataset(tmp_path / "set", create=True)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio, "fsync", full)
    with pytest.raises(DatasetError, match=r"output folder .*set/episodes: the disk is full"):
        data.write(fake_episode())
    assert list((tmp_path / "set" / "episodes").iterdir()) == []
    assert (tmp_path / "set" / "manifest.jsonl").read_text() == ""


def test_failed_manifest_append_removes_the_episode_file(tmp_path, monkeypatch):
    data = Dataset(tmp_path, create=True)
    data.write(fake_episode(seed=1))
    before = (tmp_path / "manifest.jsonl").read_bytes()
    real_fsync = os.fsync

    def fsync_fails_on_manifest(fd):
        if os.readlink(f"/proc/self/fd/{fd}").endswith("manifest.jsonl"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(ds.os, "fsync", fsync_fails_on_manifest)
    with pytest.raises(DatasetError, match="disk is full"):
        data.write(fake_episode(seed=2))
    assert (tmp_path / "manifest.jsonl").read_bytes() == before  # no half line
    assert not (tmp_path / "episodes" / "push-success-000002.npz").exists()


def test_unwritable_output_names_the_folder(tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(DatasetError, match=r"cannot write to output folder .*a_file/out"):
        Dataset(tmp_path / "a_file" / "out", create=True)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("someone's files")
    with pytest.raises(DatasetError, match="not empty and not a fino-twin data set"):
        Dataset(tmp_path / "busy", create=True)


def test_truncated_or_corrupt_file_is_named_and_dropped(tmp_path):
    for seed in (1, 2, 3):
        write_episode(tmp_path, fake_episode(seed=seed))
    data = Dataset(tmp_path)
    truncated, flipped, removed = (data.path_of(f"push-success-00000{s}") for s in (1, 2, 3))
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])
    raw = bytearray(flipped.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    flipped.write_bytes(bytes(raw))
    removed.unlink()

    with pytest.raises(DatasetError, match=f"{truncated}.*not a readable npz"):
        read_episode(truncated)
    with pytest.raises(DatasetError, match=f"{flipped}.*sha256"):
        data.read("push-success-000002")
    with pytest.raises(DatasetError, match=f"{removed} is missing"):
        data.read("push-success-000003")
    dropped = data.drop_damaged()
    assert sorted(dropped) == ["push-success-000001", "push-success-000002", "push-success-000003"]
    assert Dataset(tmp_path).finished_ids() == set()


def test_missing_array_or_wrong_dtype_is_named(tmp_path):
    arrays = dict(np.load(io.BytesIO(ds.pack_episode(fake_episode()).data)))
    np.savez(tmp_path / "no_audio.npz", **{k: v for k, v in arrays.items() if k != "audio"})
    with pytest.raises(DatasetError, match=r"no_audio.npz lacks array\(s\) \['audio'\]"):
        read_episode(tmp_path / "no_audio.npz")
    np.savez(tmp_path / "float_rgb.npz", **{**arrays, "rgb": arrays["rgb"].astype(np.float32)})
    with pytest.raises(DatasetError, match="float_rgb.npz: array 'rgb' is float32"):
        read_episode(tmp_path / "float_rgb.npz")
    np.savez(tmp_path / "short_t.npz", **{**arrays, "frame_t": arrays["frame_t"][:-1]})
    with pytest.raises(DatasetError, match="short_t.npz: rgb .* and frame_t .* do not agree"):
        read_episode(tmp_path / "short_t.npz")


def with_hand(ep: Episode, size: int = 5) -> Episode:
    rng = np.random.default_rng(3)
    T = len(ep.frame_t)
    ep.hand_rgb = rng.integers(0, 256, (T, size, size, 3), dtype=np.uint8)
    ep.hand_depth = rng.integers(0, 2000, (T, size, size), dtype=np.uint16)
    ep.hand_region = np.tile(np.array([100, 200, 172, 272], np.int32), (T, 1))
    return ep


def test_hand_windows_round_trip_and_come_as_a_whole(tmp_path):
    episode = with_hand(fake_episode("pour", 4))
    write_episode(tmp_path / "data", episode)
    back = Dataset(tmp_path / "data").read(episode.id)
    for name in ("hand_rgb", "hand_depth", "hand_region"):
        got, want = getattr(back, name), getattr(episode, name)
        assert got.dtype == want.dtype and np.array_equal(got, want), name
    assert (
        fake_episode().hand_rgb is None
        and read_episode(Dataset(tmp_path / "data").path_of(episode.id)).hand_rgb is not None
    )
    record = recordings.load_records(tmp_path / "data").records[0]
    assert np.array_equal(recordings.read_episode(record).hand_rgb, episode.hand_rgb)
    arrays = dict(np.load(io.BytesIO(ds.pack_episode(episode).data)))
    np.savez(tmp_path / "half.npz", **{k: v for k, v in arrays.items() if k != "hand_depth"})
    with pytest.raises(DatasetError, match=r"half.npz has hand-window array\(s\) .* but lacks \['hand_depth'\]"):
        read_episode(tmp_path / "half.npz")
    np.savez(tmp_path / "short.npz", **{**arrays, "hand_region": arrays["hand_region"][:-1]})
    with pytest.raises(DatasetError, match="short.npz: hand_rgb .* do not agree"):
        read_episode(tmp_path / "short.npz")


def test_a_half_written_manifest_line_is_ignored_and_repaired(tmp_path):
    write_episode(tmp_path, fake_episode(seed=1))
    with open(tmp_path / "manifest.jsonl", "a") as fh:
        fh.write('{"id": "push-success-000002", "file": "epis')  # the machine died mid-line
    data = Dataset(tmp_path)
    assert data.finished_ids() == {"push-success-000001"} and len(data.bad_lines) == 1
    data.write(fake_episode(seed=3))  # starts on a line of its own
    assert Dataset(tmp_path).finished_ids() == {"push-success-000001", "push-success-000003"}
    Dataset(tmp_path).drop_damaged()
    assert len((tmp_path / "manifest.jsonl").read_text().splitlines()) == 2
    assert len(recordings.load_records(tmp_path).records) == 2


def test_an_episode_is_stored_once(tmp_path):
    write_episode(tmp_path, fake_episode(seed=1))
    with pytest.raises(DatasetError, match="already lists episode 'push-success-000001'"):
        write_episode(tmp_path, fake_episode(seed=1))
    assert len((tmp_path / "manifest.jsonl").read_text().splitlines()) == 1


def test_a_copy_made_with_hard_links_is_extended_alone(tmp_path):
    """`cp -al` copies a data set of GBs in a moment; extending the copy must leave the original as it was."""
    original, copy = tmp_path / "a", tmp_path / "b"
    write_episode(original, fake_episode(seed=1))
    copy.mkdir()
    for name in ("dataset.json", "manifest.jsonl"):
        os.link(original / name, copy / name)
    (copy / "episodes").mkdir()
    os.link(original / "episodes" / "push-success-000001.npz", copy / "episodes" / "push-success-000001.npz")
    write_episode(copy, fake_episode(seed=2))
    assert Dataset(copy).finished_ids() == {"push-success-000001", "push-success-000002"}
    assert Dataset(original).finished_ids() == {"push-success-000001"}


def test_one_writer_at_a_time(tmp_path):
    data = Dataset(tmp_path, create=True)
    with data.lock():
        with pytest.raises(DatasetError, match="being written by another process"):
            with Dataset(tmp_path).lock():
                pass


def test_failure_export_is_read_back_by_the_monitor(tmp_path):
    native, out = tmp_path / "native", tmp_path / "failure"
    episodes = [
        fake_episode("pick_place", 1),
        fake_episode("pour", 2, "overflow", frames=5, onset_s=0.25),
        fake_episode("stack_tower", 3, "collision", frames=4, onset_s=0.1),
    ]
    episodes[1].audio_t0 = 0.05  # the microphone started after the first frame: the wav is padded to it
    for ep in episodes:
        write_episode(native, ep)
    assert export_failure(native, out) == {"out": str(out), "recordings": 3, "written": 3}

    records = recordings.load_records(out, need_audio=True)
    assert records.kind == "failure"
    by_id = records.by_id()
    for ep in episodes:
        rec = by_id[f"{FAILURE_FOLDERS[ep.action]}/{ep.id}"]
        assert (rec.action, rec.label, rec.onset_s) == (ep.action, ep.label, ep.onset_s)
        loaded = recordings.read_episode(rec)
        assert loaded.rgb.shape == (len(ep.frame_t), 480, 640, 3) and loaded.depth.dtype == np.uint16
        np.testing.assert_allclose(loaded.frame_t, ep.frame_t)
        assert loaded.sample_rate == 16_000
        shift = round(ep.audio_t0 * 16_000)
        assert len(loaded.audio) == len(ep.audio) + shift
        np.testing.assert_allclose(loaded.audio[shift:], ep.audio, atol=1 / 32768)
        x0, y0, x1, y1 = REGION  # the crop sits where the real tools cut it, nothing outside
        assert loaded.rgb[:, :y0].max() == 0 and loaded.depth[:, :, :x0].max() == 0
        block = (x1 - x0) // ep.rgb.shape[2]  # 8 px stored -> 28 px blocks (nearest for depth)
        assert np.array_equal(loaded.depth[:, y0:y1:block, x0:x1:block], ep.depth)
        corner = loaded.rgb[0, y0 : y0 + block // 2, x0 : x0 + block // 2]
        assert np.abs(corner.astype(int) - ep.rgb[0, 0, 0]).max() <= 1
    header = (out / "pour_annotation.txt").read_text().splitlines()
    assert header == ["name,label,type,start", "pour-overflow-000002,1,overflow,0.2500"]
    assert export_failure(native, out)["written"] == 0  # unchanged recordings are skipped


def test_the_export_does_not_depend_on_the_order_episodes_were_stored(tmp_path):
    """The generator's workers store episodes in the order they finish: the FAILURE export is sorted by id."""
    episodes = [fake_episode("push", seed) for seed in (3, 1, 2)]
    for name, order in (("a", episodes), ("b", episodes[::-1])):
        for ep in order:
            write_episode(tmp_path / name, ep)
        export_failure(tmp_path / name, tmp_path / f"{name}-failure")
    a, b = ((tmp_path / f"{n}-failure" / "push_annotation.txt").read_bytes() for n in ("a", "b"))
    assert a == b and a.decode().splitlines()[1].startswith("push-success-000001,")
