import json
from pathlib import Path

import numpy as np
import pytest
from conftest import tiny_train_config, write_failure

from monitor.evaluate import FRACTIONS, evaluate
from monitor.train import train

PLOTS = ("confusion_matrix", "f1_vs_fraction", "sampling", "reliability")


def test_evaluate_writes_metrics_and_plots(trained_run):
    m = evaluate(trained_run, samplings=5)
    on_disk = json.loads((trained_run / "metrics.json").read_text())
    assert on_disk["f1"] == m["f1"] and m["test_set"]["source"].startswith("test split")
    assert m["test_set"]["n"] == 12 and m["labels"][0] == "success"
    assert m["f1"] >= 0.75  # the synthetic classes are visible and audible
    assert sum(map(sum, m["confusion_matrix"])) == 12 and set(m["report"]) >= {"success", "spill", "weighted avg"}
    assert [c["fraction"] for c in m["fraction_curve"]] == list(FRACTIONS)
    assert m["fraction_curve"][-1]["f1"] == m["f1"]  # 100 % observed is the full execution
    assert m["fraction_curve"][0]["f1"] < m["f1"]  # the class patch appears only in the retreat
    assert m["fraction_curve"][-1]["f1_so_far"] == m["f1"]  # by the end every onset (0.8 s) has passed
    assert "f1_anticipated" not in m["fraction_curve"][0] and "anticipation_s" not in m  # trained without a horizon
    assert m["sampling"]["n"] == 5 and 0 <= m["sampling"]["f1"]["std"] <= m["sampling"]["f1"]["mean"]
    assert m["onset_fraction"]["median"] == pytest.approx(0.8 / 1.95)  # manifest onset_s on the frames' clock
    assert 0.0 <= m["ece"] <= 1.0 and sum(b["count"] for b in m["calibration"]["bins"]) == 12
    detection = m["as_detection"]  # the six-way verdict read as success / failure
    assert detection["n"] == 12 and sum(detection["confusion_matrix"][0]) == m["report"]["success"]["support"]
    assert detection["f1"] >= 0.75
    by_action = m["by_action"]  # the test set split by action: the counts and confusions add up to the whole
    assert sum(a["n"] for a in by_action.values()) == 12 and len(by_action) > 1
    assert (sum(np.array(a["confusion_matrix"]) for a in by_action.values()) == np.array(m["confusion_matrix"])).all()
    manifest = {e["id"]: e for e in map(json.loads, (Path(m["data"]) / "manifest.jsonl").read_text().splitlines())}
    test_ids = json.loads((trained_run / "split.json").read_text())["test"]
    for action, part in by_action.items():  # each action's rows hold that action's test recordings, by true label
        truth = [
            sum(manifest[i]["action"] == action and manifest[i]["label"] == label for i in test_ids)
            for label in m["labels"]
        ]
        assert np.array(part["confusion_matrix"]).sum(axis=1).tolist() == truth
    for name in PLOTS:
        path = trained_run / f"{name}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and m["plots"][name] == str(path)


def test_cascade_is_evaluated_with_its_detector(native_dir, trained_run, tmp_path):
    split = trained_run / "split.json"
    detector = train(
        tiny_train_config(native_dir, tmp_path / "det", task="detect", modalities="audio", epochs=2, split=split)
    )
    cascade = train(
        tiny_train_config(native_dir, tmp_path / "cas", task="cascade", modalities="audio", epochs=2, split=split)
    )
    m = evaluate(cascade, detector=detector, samplings=1)
    assert m["labels"] == ["collision", "miss", "overflow", "spill", "overturn"] and m["test_set"]["n"] == 10
    pipeline = m["cascade_pipeline"]
    assert pipeline["n"] == 12 and len(pipeline["confusion_matrix"]) == 6
    assert (cascade / "cascade_confusion_matrix.png").exists()
    with pytest.raises(ValueError, match="not a detection run"):
        evaluate(cascade, detector=cascade, samplings=1)


def test_an_anticipating_run_is_also_scored_against_its_horizon(native_dir, tmp_path):
    run = train(tiny_train_config(native_dir, tmp_path / "ahead", epochs=1, prefixes=0.5, anticipation_s=0.5))
    m = evaluate(run, samplings=1)
    assert m["anticipation_s"] == 0.5
    curve = m["fraction_curve"]
    assert all(0.0 <= c["f1_anticipated"] <= 1.0 for c in curve)
    assert curve[-1]["f1_anticipated"] == curve[-1]["f1_so_far"] == m["f1"]  # at the end every onset has passed


def test_another_split_is_evaluated_into_another_folder(trained_run, tmp_path):
    """Monitors are compared on the very same test recordings: `split` names them, `out` keeps the run's own
    metrics as they were; a split whose test part the run trained or validated on is refused."""
    own = json.loads((trained_run / "split.json").read_text())
    subset = {"train": own["train"], "val": own["val"], "test": own["test"][:5]}
    (tmp_path / "subset.json").write_text(json.dumps(subset))
    before = {p.name: p.stat().st_mtime_ns for p in trained_run.iterdir()}
    m = evaluate(trained_run, split=tmp_path / "subset.json", out=tmp_path / "eval", samplings=1)
    assert m["test_set"]["n"] == 5 and m["test_set"]["source"] == f"test split of {tmp_path / 'subset.json'}"
    assert json.loads((tmp_path / "eval" / "metrics.json").read_text())["test_set"]["n"] == 5
    assert all((tmp_path / "eval" / f"{name}.png").exists() for name in PLOTS)
    assert {p.name: p.stat().st_mtime_ns for p in trained_run.iterdir()} == before
    leaky = {"train": [], "val": [], "test": own["test"][:3] + own["train"][:2]}
    (tmp_path / "leaky.json").write_text(json.dumps(leaky))
    with pytest.raises(ValueError, match=r"2 of the test recordings of .*leaky.json are in the training or validation"):
        evaluate(trained_run, split=tmp_path / "leaky.json", out=tmp_path / "eval2", samplings=1)
    assert not (tmp_path / "eval2").exists()


def test_a_checkpoint_without_its_split_is_evaluated_on_a_split_with_a_caveat(trained_run, tmp_path):
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "best.pt").write_bytes((trained_run / "best.pt").read_bytes())
    m = evaluate(
        alone / "best.pt",
        data=json.loads((trained_run / "train_config.json").read_text())["data"],
        split=trained_run / "split.json",
        out=tmp_path / "eval",
        samplings=1,
    )
    assert m["test_set"]["n"] == 12 and "not checked against the training of" in m["test_set"]["source"]
    assert not (alone / "metrics.json").exists()


def test_all_of_the_execution_observed_is_the_whole_recording(trained_run, tmp_path, monkeypatch):
    """The sound goes on past the last frame: the curve's 100% point hears it, as the headline F1 does."""
    from monitor.evaluate import SequencePredictor

    asked, predict = [], SequencePredictor.predict

    def spy(self, feat, requests, name):
        asked.append((feat, requests))
        return predict(self, feat, requests, name=name)

    monkeypatch.setattr(SequencePredictor, "predict", spy)
    m = evaluate(trained_run, out=tmp_path, samplings=1)
    feat, requests = asked[0]
    assert requests[len(FRACTIONS)] == (None, None) and requests[len(FRACTIONS) - 1][0] < feat.frame_t[-1]
    assert m["fraction_curve"][-1]["f1"] == m["f1"]


def test_a_classifier_is_scored_as_a_detector_on_binary_labels(trained_run, tmp_path):
    """The real FAILURE release's annotation files carry only success/failure (no type column)."""
    rows = {
        "pour": [("a", "success"), ("b", "overflow"), ("c", "spill"), ("d", "success")],
        "push": [("a", "success"), ("b", "collision"), ("c", "miss"), ("d", "overturn")],
    }
    data = write_failure(tmp_path / "real", rows, header="name,label")
    metrics = evaluate(trained_run, data, out=tmp_path / "eval", samplings=2, progress=False)
    assert metrics["task"] == "classify" and metrics["scored_as"] == "detect"
    assert metrics["labels"] == ["success", "failure"] and metrics["test_set"]["n"] == 8
    typed = write_failure(tmp_path / "typed", rows)  # the same recordings with their failure types
    as_classifier = evaluate(trained_run, typed, out=tmp_path / "typed-eval", samplings=2, progress=False)
    assert as_classifier["scored_as"] == "classify"
    assert metrics["f1"] == pytest.approx(as_classifier["as_detection"]["f1"])
    assert (tmp_path / "eval" / "metrics.json").is_file()
