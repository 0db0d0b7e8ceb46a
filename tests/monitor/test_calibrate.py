import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import tiny_train_config

from monitor.cache import FeatureCache
from monitor.calibrate import calibrate, calibration_items, fit_temperature
from monitor.checkpoint import load_checkpoint
from monitor.dataset import SequenceDataset, observed_label
from monitor.features import FeatureConfig
from monitor.labels import task_target
from monitor.recordings import load_records
from monitor.runs import predict_logits
from monitor.splits import apply_split, load_split
from monitor.train import train


@pytest.mark.parametrize("true_temperature", [0.5, 2.0])
def test_fit_temperature_recovers_the_temperature_that_made_the_labels(true_temperature):
    rng = np.random.default_rng(0)
    logits = rng.normal(0.0, 3.0, size=(20000, 4))
    probs = torch.softmax(torch.as_tensor(logits) / true_temperature, dim=1).numpy()
    targets = np.array([rng.choice(4, p=p) for p in probs])
    assert fit_temperature(logits, targets) == pytest.approx(true_temperature, rel=0.05)


def test_fit_temperature_names_bad_logits():
    with pytest.raises(ValueError, match="NaN"):
        fit_temperature(np.array([[0.0, np.nan]]), [0])
    with pytest.raises(ValueError, match="logits and N targets"):
        fit_temperature(np.zeros((3, 2)), [0, 1])


def test_calibrate_writes_a_temperature_that_keeps_the_argmax_and_lowers_the_nll(trained_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    before = load_checkpoint(run / "best.pt")  # training calibrated it already: calibrate starts from the raw logits
    before.model.temperature.fill_(1.0)
    fit = calibrate(run)
    after = load_checkpoint(run / "best.pt")
    assert float(after.model.temperature) == pytest.approx(fit["temperature"]) != 1.0
    assert after.extra["calibration"]["temperature"] == fit["temperature"]
    assert fit["after"]["nll"] <= fit["before"]["nll"] and fit["cuts"] == []  # trained without prefixes

    split = load_split(run / "split.json")
    recset = load_records(Path(after.extra["train_config"]["data"]))
    cache = FeatureCache(None, FeatureConfig.from_dict(after.features))
    val = SequenceDataset(apply_split(recset, split)["val"], after.task, after.config.modalities, cache)
    raw, scaled = predict_logits(before.model, val), predict_logits(after.model, val)
    assert torch.allclose(scaled, raw / fit["temperature"], atol=1e-5)  # every consumer sees the scaled logits
    assert (scaled.argmax(1) == raw.argmax(1)).all()
    assert calibrate(run)["temperature"] == pytest.approx(fit["temperature"])  # fitted from the raw logits again


def test_calibration_items_cut_each_recording_and_label_what_had_happened(native_dir):
    recset = load_records(native_dir)
    dataset = SequenceDataset(recset.records[:12], "classify", "rgbda", FeatureCache(None, FeatureConfig()))
    cuts = (0.25, 0.75)
    expected, early = [], 0  # (until, label): each recording whole, then its cuts
    for rec in dataset.records:
        expected.append((None, rec.label))
        if dataset.cuttable(rec):
            start, end = dataset.cut_range(dataset.cache.features(rec))
            for until in (start + c * (end - start) for c in cuts):
                expected.append((until, observed_label(rec.label, rec.onset_s, until)))
                early += rec.label != "success" and expected[-1][1] == "success"  # cut before its onset
    items = calibration_items(dataset, cuts)
    assert len(items) > len(dataset) and early > 0
    assert [item["until"] for item in items] == [until for until, _ in expected]
    assert [item["target"] for item in items] == [task_target("classify", label) for _, label in expected]
    with pytest.raises(ValueError, match="cuts"):
        calibration_items(dataset, (1.0,))


def test_training_ends_calibrated_unless_asked_not_to(native_dir, tmp_path):
    plain = train(tiny_train_config(native_dir, tmp_path / "plain", epochs=1, calibrate=False))
    assert float(load_checkpoint(plain / "best.pt").model.temperature) == 1.0
    run = train(tiny_train_config(native_dir, tmp_path / "calibrated", epochs=1, prefixes=0.5))
    ckpt = load_checkpoint(run / "best.pt")
    assert float(ckpt.model.temperature) == pytest.approx(ckpt.extra["calibration"]["temperature"])
    assert ckpt.extra["calibration"]["cuts"] == [0.25, 0.5, 0.75]  # a prefix-trained run: cut items too
