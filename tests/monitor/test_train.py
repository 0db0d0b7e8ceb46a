import json

import numpy as np
import pytest
import torch
from conftest import TINY, balanced, tiny_train_config, write_failure, write_native

from monitor.cache import FeatureCache
from monitor.checkpoint import load_checkpoint
from monitor.dataset import SequenceDataset
from monitor.evaluate import evaluate
from monitor.features import FeatureConfig
from monitor.labels import ANY_FAILURE, CLASSES, FAILURES
from monitor.losses import partial_cross_entropy
from monitor.recordings import load_records
from monitor.runs import predict_proba
from monitor.splits import apply_split, load_split, make_split, save_split
from monitor.train import train


def read_metrics(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def small_dir(tmp_path_factory):
    """24 episodes (4 per class): small enough to memorise in a few seconds."""
    return write_native(tmp_path_factory.mktemp("small"), balanced(CLASSES, 4), seed=7)


def test_a_tiny_model_overfits_a_tiny_set(small_dir, tmp_path):
    run = train(tiny_train_config(small_dir, tmp_path / "run", epochs=15, patience=15, batch_size=4))
    log = read_metrics(run)
    assert log[-1]["train_loss"] < 0.5 * log[0]["train_loss"]
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt.labels == CLASSES and ckpt.task == "classify" and ckpt.features["mfcc_mean"] is not None
    # the crop's side in the 24 px training frames, which a live camera must render for the same resize
    assert ckpt.features["source_size"] == 24 and ckpt.features["image_size"] == TINY["image_size"] != 24
    split = load_split(run / "split.json")
    recset = load_records(small_dir)
    cache = FeatureCache(tmp_path / "cache", FeatureConfig.from_dict(ckpt.features))
    train_set = SequenceDataset(apply_split(recset, split)["train"], "classify", "rgbda", cache)
    probs = predict_proba(ckpt.model, train_set)
    assert (probs.argmax(1) == np.array(train_set.targets)).mean() == 1.0  # train accuracy 1.0


def test_resume_continues_from_the_last_epoch_and_ends_as_an_unbroken_run(small_dir, tmp_path):
    unbroken = train(tiny_train_config(small_dir, tmp_path / "unbroken", epochs=3, task="detect", modalities="rgbd"))
    first = train(tiny_train_config(small_dir, tmp_path / "resumed", epochs=2, task="detect", modalities="rgbd"))
    assert [e["epoch"] for e in read_metrics(first)] == [1, 2]
    saved = json.loads((first / "train_config.json").read_text())  # as a run of older code wrote it: no newer fields
    for key in ("anticipation_s", "init", "calibrate"):
        del saved[key]
    (first / "train_config.json").write_text(json.dumps(saved))
    resumed = train(tiny_train_config(small_dir, tmp_path / "resumed", epochs=3, task="detect", modalities="rgbd"))
    log, ref = read_metrics(resumed), read_metrics(unbroken)
    assert [e["epoch"] for e in log] == [1, 2, 3]
    for a, b in zip(log, ref):
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=1e-5) and a["val_f1"] == b["val_f1"]
    wa, wb = (load_checkpoint(r / "last.pt").model.state_dict() for r in (resumed, unbroken))
    assert all(torch.allclose(wa[k].float(), wb[k].float(), atol=1e-5) for k in wa)
    with pytest.raises(ValueError, match="other settings"):
        train(tiny_train_config(small_dir, tmp_path / "resumed", epochs=4, task="detect", modalities="rgb"))


def test_the_hand_window_is_read_when_the_data_carries_one(hand_dir, tmp_path):
    # the evidence is in the hand windows only (and the audio, left out): a network that reads them learns it
    scores = {}
    for view in ("auto", "off"):
        run = train(
            tiny_train_config(hand_dir, tmp_path / view, epochs=12, patience=12, modalities="rgbd", hand_view=view)
        )
        ckpt = load_checkpoint(run / "best.pt")
        scores[view] = evaluate_f1(run)
        assert ckpt.config.views == (2 if view == "auto" else 1)
        assert ckpt.features["hand_window_px"] == (72 if view == "auto" else None)
    assert ckpt.features["hand_source_size"] is None
    assert load_checkpoint(tmp_path / "auto" / "best.pt").features["hand_source_size"] == 24
    assert scores["auto"] >= 0.7 and scores["off"] < scores["auto"] - 0.4, scores


def test_a_hand_window_asked_of_data_without_one_is_refused(small_dir, tmp_path):
    with pytest.raises(ValueError, match="carry no hand window"):
        train(tiny_train_config(small_dir, tmp_path / "run", hand_view="on"))


def evaluate_f1(run) -> float:
    return evaluate(run, samplings=1, progress=False)["f1"]


def test_cascade_trains_on_failures_only(small_dir, tmp_path):
    run = train(tiny_train_config(small_dir, tmp_path / "cascade", epochs=1, task="cascade", modalities="audio"))
    ckpt = load_checkpoint(run / "best.pt")
    assert ckpt.labels == FAILURES and ckpt.config.num_classes == 5 and ckpt.config.modalities == "audio"
    split = load_split(run / "split.json")  # the split covers every recording; the task filters them
    assert any(i.startswith("push") for i in split["train"])


def test_training_needs_data_that_holds_the_task(tmp_path):
    root = write_native(tmp_path / "one", ["success", "miss"])
    with pytest.raises(ValueError, match="split"):
        train(tiny_train_config(root, tmp_path / "run", epochs=1))


def test_recordings_outside_a_given_split_are_reported_and_left_out(small_dir, tmp_path, capsys):
    from monitor.train import prepare_data

    records = load_records(small_dir).records
    split_path = tmp_path / "part.json"
    save_split(split_path, make_split(records[:20], seed=0), seed=0, data=small_dir)
    run = prepare_data(tiny_train_config(small_dir, tmp_path / "run", split=split_path))
    assert sum(map(len, run.parts.values())) == 20
    assert f"4 recording(s) of {small_dir} are in no part of {split_path}" in capsys.readouterr().out


def test_a_stalled_run_cuts_its_learning_rate_and_stops_only_after_min_epochs(small_dir, tmp_path):
    # A learning rate this small changes no prediction: validation F1 never improves after epoch 1 (in the
    # model without the input BatchNorm and the stem shortcut, through which the batch statistics, still
    # settling, would move the predictions).
    run = train(
        tiny_train_config(
            small_dir,
            tmp_path / "stalled",
            epochs=12,
            lr=1e-7,
            patience=2,
            min_epochs=5,
            lr_patience=2,
            lr_decay=0.5,
            task="detect",
            modalities="rgbd",
            model_overrides={**TINY, "input_norm": False, "stem_shortcut": False},
        )
    )
    log = read_metrics(run)
    assert [e["epoch"] for e in log] == [1, 2, 3, 4, 5]  # 2 epochs without progress, but min_epochs is 5
    rates = [e["lr"] for e in log]
    assert rates[:3] == [1e-7] * 3 and rates[3] == pytest.approx(5e-8)  # cut after 2 epochs without progress
    assert all(b <= a for a, b in zip(rates, rates[1:]))


def test_a_cosine_run_anneals_its_rate_over_its_epochs_and_resumes_on_the_same_curve(small_dir, tmp_path):
    import math

    settings = dict(
        lr=1e-3, lr_schedule="cosine", patience=10, min_epochs=1, task="detect", modalities="rgbd", calibrate=False
    )
    train(tiny_train_config(small_dir, tmp_path / "cosine", epochs=2, **settings))
    run = train(tiny_train_config(small_dir, tmp_path / "cosine", epochs=4, **settings))  # resumed, raised
    rates = [e["lr"] for e in read_metrics(run)]
    # the rate an epoch trained with: from 1e-3 down to 1e-5 over the 2 epochs the run began with, then 1e-5
    assert rates == pytest.approx([1e-3, 1e-5 + (1e-3 - 1e-5) * (1 + math.cos(math.pi / 2)) / 2, 1e-5, 1e-5])
    with pytest.raises(ValueError, match="lr_schedule"):
        tiny_train_config(small_dir, tmp_path / "bad", lr_schedule="step")
    with pytest.raises(ValueError, match="TrainConfig.seed must be >= 0, got -1"):  # numpy would not name it
        tiny_train_config(small_dir, tmp_path / "bad", seed=-1)


def test_balanced_class_weights_are_inverse_frequencies():
    from monitor.train import class_weights

    # n / (classes x count): 4 / (3 x 3) and 4 / (3 x 1); a class absent from the training set weighs 0
    np.testing.assert_allclose(class_weights([0, 0, 0, 1], 3).numpy(), [4 / 9, 4 / 3, 0.0], rtol=1e-6)


def test_prefix_training_teaches_the_verdict_so_far(small_dir, tmp_path):
    # The synthetic classes show only after the onset (0.8 s of 2 s): cut there, an execution has not failed
    # yet. A monitor trained on whole executions guesses the outcome from the first 30%; one trained with
    # prefixes answers success, which is what had happened by then.
    scores = {}
    for share in (0.0, 1.0):
        run = train(tiny_train_config(small_dir, tmp_path / f"p{share}", epochs=8, prefixes=share, task="detect"))
        scores[share] = next(c for c in evaluate(run, samplings=1)["fraction_curve"] if c["fraction"] == 0.3)
    assert scores[1.0]["f1_so_far"] > scores[0.0]["f1_so_far"] + 0.2, scores
    with pytest.raises(ValueError, match="prefixes"):
        tiny_train_config(small_dir, tmp_path / "bad", prefixes=1.5)


def test_init_starts_from_a_checkpoints_weights_and_features(small_dir, tmp_path):
    base = train(tiny_train_config(small_dir, tmp_path / "base", epochs=2, task="detect", modalities="rgbd"))
    start = load_checkpoint(base / "best.pt")
    tuned = train(
        tiny_train_config(
            small_dir,
            tmp_path / "tuned",
            epochs=1,
            task="detect",
            modalities="rgbd",
            init=base / "best.pt",
            lr=1e-12,
            calibrate=False,
        )
    )
    after = load_checkpoint(tuned / "last.pt")
    assert after.features == start.features
    weights, ref = after.model.state_dict(), start.model.state_dict()
    learned = [k for k in ref if "running" not in k and "num_batches" not in k and k != "temperature"]
    assert all(torch.allclose(weights[k], ref[k], atol=1e-6) for k in learned)  # lr ~0: the init's weights
    assert float(after.model.temperature) == 1.0  # trained on raw logits, whatever the init's temperature
    with pytest.raises(ValueError, match="another config"):
        train(
            tiny_train_config(
                small_dir, tmp_path / "wrong", epochs=1, task="detect", modalities="rgb", init=base / "best.pt"
            )
        )
    with pytest.raises(ValueError, match="prefixes"):
        tiny_train_config(small_dir, tmp_path / "ahead", anticipation_s=1.0)


def test_the_loss_of_an_untyped_failure_asks_only_p_success_to_be_low():
    logits = torch.tensor([[2.0, 0.5, -1.0, 0.0, 0.3, -0.2], [0.1, 1.5, 0.2, -0.3, 0.0, 0.4]], requires_grad=True)
    typed = torch.tensor([0, 3])
    weight = torch.tensor([1.0, 2.0, 0.5, 1.5, 1.0, 1.0])
    for w in (None, weight):  # typed batches: exactly torch's weighted mean
        assert partial_cross_entropy(logits, typed, w).item() == pytest.approx(
            torch.nn.functional.cross_entropy(logits, typed, weight=w).item()
        )
    untyped = torch.tensor([ANY_FAILURE, ANY_FAILURE])
    p_success = torch.softmax(logits, dim=1)[:, 0]
    assert partial_cross_entropy(logits, untyped).item() == pytest.approx(-torch.log(1 - p_success).mean().item())
    partial_cross_entropy(logits, untyped).backward()
    grad = logits.grad
    assert (grad[:, 0] > 0).all()  # descending it lowers the success logit ...
    failure_share = torch.softmax(logits[:, 1:], dim=1)
    assert torch.allclose(-grad[:, 1:], failure_share * grad[:, :1], atol=1e-6)  # ... and keeps the types' odds


@pytest.mark.parametrize("twin", ["small_dir", "hand_dir"])
def test_a_classifier_fine_tunes_on_binary_labels(twin, request, tmp_path):
    """The real data's annotations carry only success/failure: `--init` fine-tunes a twin-trained classifier
    (one that reads a hand window keeps it, in whole-crop mode: real recordings have none)."""
    base = train(tiny_train_config(request.getfixturevalue(twin), tmp_path / "twin", epochs=2))
    views = load_checkpoint(base / "best.pt").config.views
    assert views == (2 if twin == "hand_dir" else 1)
    rows = {
        folder: [(f"rec_{i}", label) for i, label in enumerate(balanced(("success", *failures), 3))]
        for folder, failures in (("pour", ("overflow", "spill")), ("push", ("collision", "overturn")))
    }
    real = write_failure(tmp_path / "real", rows, header="name,label")
    assert {r.label for r in load_records(real).records} == {"success", "failure"}
    run = train(tiny_train_config(real, tmp_path / "fine-tuned", epochs=2, init=base / "best.pt"))
    ckpt = load_checkpoint(run / "best.pt")
    assert ckpt.task == "classify" and ckpt.labels == CLASSES  # still names the failure types
    assert ckpt.config.views == views
    history = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(history) == 2 and all(0.0 <= e["val_f1"] <= 1.0 and np.isfinite(e["train_loss"]) for e in history)
    assert evaluate(run, real, samplings=1, progress=False)["scored_as"] == "detect"
