import json
from collections import Counter

import pytest
from conftest import write_failure, write_native

from monitor.cache import episode_features
from monitor.dataset import frame_indices
from monitor.features import FeatureConfig
from monitor.labels import CLASSES, UNTYPED_FAILURE
from monitor.recordings import detect_kind, load_records, read_episode

CFG = FeatureConfig(image_size=16, audio_windows=64)


def test_native_folder_is_read_through_its_manifest(native_dir):
    recset = load_records(native_dir)
    assert recset.kind == "native" and len(recset.records) == 60
    assert Counter(r.label for r in recset.records) == {c: 10 for c in CLASSES}
    feat = episode_features(recset.records[0], CFG)
    assert feat.frames.shape == (12, 4, 16, 16) and feat.phases["retreat"] == [1.4, 2.0]
    assert feat.mfcc.shape == (62, 20)  # 2 s at 16 kHz, 32 ms windows
    # the arm's frames (0.3 m) are the occluded ones
    assert (feat.mean_depth < 0.6).sum() == 4
    assert not (feat.mean_depth[frame_indices(feat, CFG)] < 0.6).any()


def test_a_corrupt_native_episode_is_named(tmp_path):
    root = write_native(tmp_path / "ds", ["success", "miss"])
    rec = load_records(root).records[0]
    rec.path.write_bytes(rec.path.read_bytes()[:-10])
    with pytest.raises(ValueError, match=rec.path.name):
        read_episode(rec)
    (root / "manifest.jsonl").write_text(
        '{"id": "x", "file": "episodes/none.npz", "action": "push", "label": "miss"}\n'
    )
    with pytest.raises(ValueError, match="none.npz"):
        load_records(root)


def test_failure_layout_with_extra_columns_and_a_missing_wav(failure_dir):
    recset = load_records(failure_dir)
    assert recset.kind == "failure" and len(recset.records) == 8
    by_id = recset.by_id()
    assert by_id["pour/rec_b"].label == "overflow" and by_id["pour/rec_b"].action == "pour"
    assert by_id["push/rec_d"].label == "overturn" and by_id["push/rec_a"].label == "success"
    assert by_id["push/rec_b"].onset_s == 0.8 and by_id["push/rec_a"].onset_s is None  # the `start` column
    assert by_id["pour/rec_c"].wav is None
    with_audio = load_records(failure_dir, need_audio=True)
    assert len(with_audio.records) == 6 and sorted(with_audio.skipped_no_audio) == ["pour/rec_c", "push/rec_c"]
    # full 640x480 frames are cropped to the FINO-Net region; ROS timestamps start at 0
    feat = episode_features(by_id["push/rec_b"], CFG)
    assert feat.frames.shape == (6, 4, 16, 16) and feat.frame_t[0] == 0.0 and feat.frame_t[-1] == pytest.approx(1.95)
    # a stereo 44.1 kHz wav is mixed down and resampled: 2 s -> 62 windows like the 16 kHz ones
    assert feat.mfcc.shape == (62, 20)
    assert episode_features(by_id["push/rec_a"], CFG).mfcc.shape == (62, 20)


def test_failure_annotation_without_type_column_gives_detection_labels(tmp_path):
    root = write_failure(tmp_path / "f", {"put_in": [("a", "success"), ("b", "miss")]}, header="name,label", n_frames=2)
    labels = {r.id: (r.label, r.action) for r in load_records(root).records}
    assert labels == {"put_in/a": ("success", "put_in_container"), "put_in/b": (UNTYPED_FAILURE, "put_in_container")}


def test_bad_annotation_files_are_named(tmp_path):
    root = write_failure(tmp_path / "f", {"push": [("a", "success"), ("b", "miss")]}, n_frames=2)
    annotation = root / "push_annotation.txt"
    good = annotation.read_text()
    annotation.write_text(good.replace("start", "colour"))
    with pytest.raises(ValueError, match=r"push_annotation.txt: unknown column\(s\) \['colour'\]"):
        load_records(root)
    annotation.write_text(good.replace("name,", "id,"))
    with pytest.raises(ValueError, match="push_annotation.txt"):
        load_records(root)
    annotation.write_text(good.replace("miss", "explosion"))
    with pytest.raises(ValueError, match="push_annotation.txt line 3: unknown failure type"):
        load_records(root)
    annotation.write_text(good + "ghost,1,miss,0.5\n")
    with pytest.raises(ValueError, match="ghost"):
        load_records(root)
    annotation.write_text(good)
    (root / "push_annotation.txt").rename(root / "throw_annotation.txt")
    with pytest.raises(ValueError, match="throw_annotation.txt: unknown action folder"):
        load_records(root)


def test_kind_is_told_from_the_contents(tmp_path, native_dir, failure_dir):
    assert detect_kind(native_dir) == "native" and detect_kind(failure_dir) == "failure"
    (tmp_path / "x.txt").write_text("nothing")
    with pytest.raises(ValueError, match="neither a fino-twin native data set"):
        detect_kind(tmp_path)
    (tmp_path / "dataset.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ValueError, match="something-else"):
        detect_kind(tmp_path)
