import json

from conftest import TINY

from monitor import data as D
from monitor.ablate import AblateConfig, ablate
from monitor.baselines import majority, mfcc_stats, run_baselines
from monitor.features import FeatureConfig


def test_majority_predicts_the_most_frequent_training_class():
    m = majority([0, 1, 1, 1], [1, 0, 1], ("success", "failure"))
    assert m["predicts"] == "failure" and m["accuracy"] == 2 / 3


def test_mfcc_svm_baseline_hears_the_classes(native_dir, tmp_path):
    recset = D.load_records(native_dir)
    parts = D.apply_split(recset, D.make_split(recset.records, seed=0))
    cache = D.FeatureCache(tmp_path / "cache", FeatureConfig(image_size=16, audio_windows=64))
    assert mfcc_stats(cache.features(parts["train"][0]).mfcc).shape == (40,)
    scores = run_baselines(parts, "classify", cache, seed=0)
    assert scores["mfcc_svm"]["f1"] > 0.9 > scores["majority"]["f1"]  # each class has its own pitch


def test_ablate_writes_table_iii_beside_the_paper(native_dir, tmp_path):
    table = ablate(AblateConfig(data=native_dir, out=tmp_path / "ablate", epochs=1, samplings=2,
                                modalities=("depth", "rgbda"), model_overrides=TINY, progress=False))
    md = (tmp_path / "ablate" / "table3.md").read_text()
    assert "| FINO-Net-RGB-D-A |" in md and "0.8656" in md and "0.7959" in md and "MFCC statistics + SVM" in md
    on_disk = json.loads((tmp_path / "ablate" / "table3.json").read_text())
    assert on_disk["paper"]["audio"]["detect"]["f1"] == 0.6640
    assert set(on_disk["ours"]) == {"depth", "rgbda", "majority", "mfcc_svm"}
    for task in ("detect", "classify"):
        assert 0.0 <= table["ours"]["rgbda"][task]["f1"] <= 1.0
        assert (tmp_path / "ablate" / f"{task}-depth" / "metrics.json").exists()
    split = D.load_split(tmp_path / "ablate" / "split.json")
    assert all(D.load_split(tmp_path / "ablate" / f"{t}-{m}" / "split.json") == split
               for t in ("detect", "classify") for m in ("depth", "rgbda"))
