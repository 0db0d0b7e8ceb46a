import numpy as np
import pytest

from monitor.cache import FeatureCache
from monitor.dataset import SequenceDataset, frame_indices, observed_label
from monitor.features import FeatureConfig
from monitor.labels import task_target
from monitor.recordings import load_records

CFG = FeatureConfig(image_size=16, audio_windows=64)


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
