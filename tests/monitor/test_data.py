import argparse
import json
from collections import Counter

import numpy as np
import pytest
from conftest import balanced, write_failure, write_native

from monitor.cache import FeatureCache, episode_features
from monitor.data import atomic_write_text, write_atomic
from monitor.dataset import SequenceDataset, frame_indices, observed_label
from monitor.features import FeatureConfig
from monitor.labels import CLASSES, UNTYPED_FAILURE, task_target
from monitor.recordings import Recording, detect_kind, load_records, read_episode
from monitor.splits import SPLITS, extend_split, load_split, make_split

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


def test_split_is_stratified_seeded_and_70_10_20():
    records = [
        Recording(id=f"{a}-{label}-{i}", action=a, label=label, source="native", path=None)
        for a, label, n in (
            ("push", "success", 40),
            ("push", "miss", 20),
            ("pour", "spill", 30),
            ("pour", "success", 10),
        )
        for i in range(n)
    ]
    split = make_split(records, seed=3)
    assert sorted(sum(split.values(), [])) == sorted(r.id for r in records)
    assert [len(split[s]) for s in SPLITS] == [70, 10, 20]
    stratum = {r.id: (r.action, r.label) for r in records}
    for key, n in Counter(stratum.values()).items():
        test = sum(stratum[i] == key for i in split["test"])
        assert abs(test - 0.2 * n) <= 1, key
    assert make_split(records, seed=3) == split and make_split(records, seed=4) != split


def test_an_extended_split_keeps_every_part_and_deals_only_the_new_recordings():
    def recs(action, label, start, n):
        return [
            Recording(id=f"{action}-{label}-{i}", action=action, label=label, source="native", path=None)
            for i in range(start, start + n)
        ]

    old_records = recs("push", "success", 0, 40) + recs("pour", "spill", 0, 30)
    new_records = recs("push", "success", 40, 20) + recs("pour", "spill", 30, 10) + recs("pour", "success", 0, 30)
    old = make_split(old_records, seed=1)
    grown = extend_split(old, old_records + new_records, seed=5)
    dealt = make_split(new_records, seed=5)
    for name in SPLITS:  # the old parts untouched, then the new recordings dealt as a split of their own
        assert grown[name] == old[name] + dealt[name]
    assert [len(grown[s]) - len(old[s]) for s in SPLITS] == [42, 6, 12]
    assert sorted(sum(grown.values(), [])) == sorted(r.id for r in old_records + new_records)
    assert extend_split(grown, old_records + new_records, seed=5) == grown  # nothing new: nothing moves


def test_split_command_writes_extends_and_refuses(tmp_path, capsys):
    from monitor import cli

    labels = balanced(CLASSES, 4)
    small = write_native(tmp_path / "small", labels)
    grown = write_native(tmp_path / "grown", labels + balanced(CLASSES, 2))  # the same 24 ids, then 12 more
    parser = argparse.ArgumentParser(prog="fino-twin")
    cli.add_commands(parser.add_subparsers(dest="command", required=True))

    def run(*argv):
        args = parser.parse_args(list(argv))
        return args.func(args)

    assert run("split", "--data", str(small), "--out", str(tmp_path / "a.json")) == 0
    first = load_split(tmp_path / "a.json")
    assert sorted(sum(first.values(), [])) == sorted(r.id for r in load_records(small).records)
    capsys.readouterr()
    assert (
        run(
            "split",
            "--data",
            str(grown),
            "--extend",
            str(tmp_path / "a.json"),
            "--out",
            str(tmp_path / "b.json"),
            "--json",
        )
        == 0
    )
    counts = json.loads(capsys.readouterr().out.splitlines()[-1])
    old_ids = {r.id for r in load_records(small).records}
    new_records = [r for r in load_records(grown).records if r.id not in old_ids]
    assert counts["added"] == {name: len(ids) for name, ids in make_split(new_records, seed=0).items()}
    assert sum(counts["added"].values()) == 12 and counts["test"] == len(first["test"]) + counts["added"]["test"]
    second = load_split(tmp_path / "b.json")
    assert all(set(first[name]) <= set(second[name]) for name in SPLITS)
    assert json.loads((tmp_path / "b.json").read_text())["extends"] == str(tmp_path / "a.json")
    with pytest.raises(ValueError, match="a.json exists"):
        run("split", "--data", str(small), "--out", str(tmp_path / "a.json"))
    with pytest.raises(ValueError, match="lacks"):  # the grown split names recordings the small folder lacks
        run("split", "--data", str(small), "--extend", str(tmp_path / "b.json"), "--out", str(tmp_path / "c.json"))
    assert not (tmp_path / "c.json").exists()


def test_cache_returns_what_decoding_gives(tmp_path, native_dir):
    rec = load_records(native_dir).records[5]
    cache = FeatureCache(tmp_path / "cache", CFG)
    first, again = cache.features(rec), cache.features(rec)
    direct = episode_features(rec, CFG)
    np.testing.assert_allclose(np.asarray(again.frames, np.float32), direct.frames, atol=2e-3)  # float16 storage
    np.testing.assert_array_equal(first.mfcc, direct.mfcc)
    assert again.phases == direct.phases and np.array_equal(again.mean_depth, direct.mean_depth)


def test_atomic_writes_leave_a_shared_file_or_nothing(tmp_path):
    target = tmp_path / "out" / "table.json"
    atomic_write_text(target, "{}\n")
    assert target.read_text() == "{}\n" and target.stat().st_mode & 0o777 == 0o644  # mkstemp's 0600 is not kept

    def fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(target, fail)
    assert target.read_text() == "{}\n" and [p.name for p in target.parent.iterdir()] == ["table.json"]


def test_observed_label_is_the_outcome_only_once_its_evidence_has_appeared():
    assert observed_label("collision", 0.8, 0.5) == "success"  # cut before the onset: nothing failed yet
    assert observed_label("collision", 0.8, 0.8) == "collision"
    assert observed_label("collision", None, 0.1) == "collision"  # onset unknown: the outcome, as the paper
    assert observed_label("success", None, 0.1) == "success"
    # anticipation: a failure within the horizon after the cut counts already
    assert observed_label("overflow", 0.8, 0.5, horizon_s=0.3) == "overflow"
    assert observed_label("overflow", 0.8, 0.4, horizon_s=0.3) == "success"
    assert observed_label("success", 0.8, 0.5, horizon_s=10.0) == "success"


def test_anticipating_prefix_items_name_a_failure_before_its_onset(tmp_path, native_dir):
    records = load_records(native_dir).records
    cache = FeatureCache(tmp_path / "cache", CFG)
    plain = SequenceDataset(records, "classify", "rgbda", cache, train=True, seed=1, prefixes=1.0)
    ahead = SequenceDataset(records, "classify", "rgbda", cache, train=True, seed=1, prefixes=1.0, anticipation_s=0.5)
    warned = 0
    for i, rec in enumerate(ahead.records):
        a, b = ahead[i], plain[i]
        assert a["until"] == b["until"]  # the same cut; only the label looks ahead
        np.testing.assert_array_equal(a["frames"], b["frames"])
        assert a["target"] == task_target("classify", observed_label(rec.label, rec.onset_s, a["until"], 0.5))
        warned += a["target"] != b["target"]  # cut within 0.5 s before the onset: the failure already
    assert warned > 0
    with pytest.raises(ValueError, match="anticipation_s"):
        SequenceDataset(records, "classify", "rgbda", cache, anticipation_s=-1.0)


def test_prefix_items_are_cut_and_labelled_with_what_had_happened(tmp_path, native_dir):
    records = load_records(native_dir).records
    cache = FeatureCache(tmp_path / "cache", CFG)
    whole = SequenceDataset(records, "classify", "rgbda", cache, train=True, seed=1)
    cut = SequenceDataset(records, "classify", "rgbda", cache, train=True, seed=1, prefixes=1.0)
    early = late = 0
    for i, rec in enumerate(cut.records):
        item = cut[i]
        assert item["until"] is not None and 0.0 <= item["until"] <= 2.0
        assert item["target"] == task_target("classify", observed_label(rec.label, rec.onset_s, item["until"]))
        if rec.label != "success":
            early += item["target"] == 0
            late += item["target"] != 0
        np.testing.assert_array_equal(cut[i]["frames"], item["frames"])  # seeded: the same item again
        # the frames and audio are those of the execution up to the cut, drawn from the item's own generator
        rng = np.random.default_rng([1, 0, i])
        rng.random(), rng.uniform()  # the share draw and the cut
        again = cut.inputs(cache.features(rec), rec, until=item["until"], rng=rng)
        np.testing.assert_array_equal(again["frames"], item["frames"])
        np.testing.assert_array_equal(again["mfcc"], item["mfcc"])
        idx = frame_indices(cache.features(rec), CFG, until=item["until"], rng=np.random.default_rng())
        assert idx.size == CFG.n_frames and cache.features(rec).frame_t[idx].max() <= item["until"]
        assert np.abs(item["mfcc"]).sum() < np.abs(whole[i]["mfcc"]).sum() or item["until"] > 1.9
    assert early > 5 and late > 5  # onsets at 0.8 s of 2 s: failures cut before and after them
    assert all(whole[i]["until"] is None and whole[i]["target"] == whole.targets[i] for i in range(len(whole)))
    cascade = SequenceDataset(records, "cascade", "rgbda", cache, train=True, prefixes=1.0)
    assert cascade[0]["until"] is None  # failures only: a cut before the onset has no label in the task
    with pytest.raises(ValueError, match="prefixes"):
        SequenceDataset(records, "classify", "rgbda", cache, prefixes=1.5)
