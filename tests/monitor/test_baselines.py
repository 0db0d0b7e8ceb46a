import json

import numpy as np
import pytest
from conftest import TINY

from monitor.ablate import AblateConfig, ablate
from monitor.baselines import frame_change, majority, mfcc_stats, run_baselines
from monitor.cache import FeatureCache
from monitor.features import FeatureConfig
from monitor.recordings import load_records
from monitor.splits import apply_split, load_split, make_split


def test_majority_predicts_the_most_frequent_training_class():
    m = majority([0, 1, 1, 1], [1, 0, 1], ("success", "failure"))
    assert m["predicts"] == "failure" and m["accuracy"] == 2 / 3


def test_mfcc_svm_baseline_hears_the_classes(native_dir, tmp_path):
    recset = load_records(native_dir)
    parts = apply_split(recset, make_split(recset.records, seed=0))
    cache = FeatureCache(tmp_path / "cache", FeatureConfig(image_size=16, audio_windows=64))
    assert mfcc_stats(cache.features(parts["train"][0]).mfcc).shape == (40,)
    scores = run_baselines(parts, "classify", cache, seed=0)
    assert scores["mfcc_svm"]["f1"] > 0.9 > scores["majority"]["f1"]  # each class has its own pitch
    assert scores["change_trees"]["f1"] > 0.9  # ... and its own patch colour, shown in the retreat only


def test_ablate_config_names_an_unknown_variant_or_task(tmp_path):
    with pytest.raises(ValueError, match="AblateConfig.modalities: unknown \\['sonar'\\]"):
        AblateConfig(data=tmp_path, modalities=("rgb", "sonar"))
    with pytest.raises(ValueError, match="AblateConfig.tasks: unknown \\['cascade'\\]"):
        AblateConfig(data=tmp_path, tasks=("cascade",))


def test_frame_change_statistics_see_what_changed():
    first = np.zeros((4, 8, 8), np.float32)
    first[3] = 0.4  # 1.2 m at depth_max 3 m
    last = first.copy()
    last[0, 2:4, 2:4] = 1.0  # a red 2x2 patch appears ...
    last[3, 2:4, 2:4] = 0.39  # ... 3 cm nearer
    stats = frame_change(first, last, depth_max_m=3.0)
    assert stats[:3].tolist() == [4 / 64] * 3 and stats[3] == 0  # a mean change of 1/3: past 0.06, 0.12, 0.24, not 0.4
    assert stats[4:7].tolist() == [0, 0, 0] and stats[7:10].tolist() == [4 / 64, 4 / 64, 0]  # nearer by 1 and 2 cm
    assert stats[12] == 1.0 and stats[13] == stats[14] == 0  # the change is red
    assert not frame_change(first, first, 3.0)[:10].any()


def test_ablate_writes_table_iii_beside_the_paper(native_dir, tmp_path):
    table = ablate(
        AblateConfig(
            data=native_dir,
            out=tmp_path / "ablate",
            epochs=1,
            samplings=2,
            modalities=("depth", "rgbda"),
            model_overrides=TINY,
            progress=False,
        )
    )
    md = (tmp_path / "ablate" / "table3.md").read_text()
    assert "| FINO-Net-RGB-D-A |" in md and "0.8656" in md and "0.7959" in md and "MFCC statistics + SVM" in md
    on_disk = json.loads((tmp_path / "ablate" / "table3.json").read_text())
    assert on_disk["paper"]["audio"]["detect"]["f1"] == 0.6640
    assert set(on_disk["ours"]) == {"depth", "rgbda", "majority", "mfcc_svm", "change_trees"}
    assert 0.0 <= table["ours"]["rgbda"]["classify"]["as_detection_f1"] <= 1.0
    assert "as_detection_f1" not in table["ours"]["rgbda"]["detect"]  # a detector is scored as such already
    row = next(line for line in md.splitlines() if line.startswith("| FINO-Net-RGB-D-A |"))
    assert "| Cls. read as Det. F1 |" in md and row.endswith(
        f"| {table['ours']['rgbda']['classify']['as_detection_f1']:.4f} |"
    )
    for task in ("detect", "classify"):
        assert 0.0 <= table["ours"]["rgbda"][task]["f1"] <= 1.0
        assert (tmp_path / "ablate" / f"{task}-depth" / "metrics.json").exists()
    assert (
        json.loads((tmp_path / "ablate" / "detect-depth" / "train_config.json").read_text())["class_weights"]
        == "balanced"
    )
    split = load_split(tmp_path / "ablate" / "split.json")
    assert all(
        load_split(tmp_path / "ablate" / f"{t}-{m}" / "split.json") == split
        for t in ("detect", "classify")
        for m in ("depth", "rgbda")
    )
