"""Ensembles: the mean of the members' probabilities through every path a checkpoint is used (batch forward,
cached stems, checkpoint round trip, the `ensemble` command and its run folder), and clear refusals."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch
from conftest import TINY, tiny_train_config

from monitor.architecture import preset
from monitor.checkpoint import load_checkpoint, save_checkpoint
from monitor.cli import add_commands
from monitor.ensemble import build_ensemble, combine
from monitor.evaluate import evaluate
from monitor.model import FinoNet, FinoNetEnsemble

LABELS = ("success", "collision", "miss", "overflow", "spill", "overturn")


def random_ensemble(members: int = 3) -> FinoNetEnsemble:
    torch.manual_seed(0)
    ensemble = FinoNetEnsemble(dataclasses.replace(preset("compact", "rgbda", 6), **TINY), members).eval()
    for i, member in enumerate(ensemble.members):
        member.temperature.fill_(0.5 + i)  # each member keeps its own calibration
    return ensemble


def inputs(config, batch: int = 4):
    g = torch.Generator().manual_seed(1)
    S = config.image_size
    return (
        torch.rand(batch, config.n_frames, config.vision_channels, S, S, generator=g),
        torch.randn(batch, config.audio_windows, config.n_mfcc, generator=g),
    )


@torch.no_grad()
def test_an_ensemble_predicts_the_mean_of_its_members_probabilities():
    ensemble = random_ensemble()
    frames, mfcc = inputs(ensemble.config)
    mean = torch.stack([torch.softmax(m(frames, mfcc), dim=1) for m in ensemble.members]).mean(0)
    torch.testing.assert_close(torch.softmax(ensemble(frames, mfcc), dim=1), mean)
    assert not torch.allclose(mean, torch.softmax(ensemble.members[0](frames, mfcc), dim=1))

    # cached stems, as the streaming monitor and the evaluation use them, give the same answer
    B, T = frames.shape[:2]
    reference = frames[:, :1].expand_as(frames).flatten(0, 1)
    stems = ensemble.frame_stem(frames.flatten(0, 1), reference).unflatten(0, (B, T))
    assert stems.shape[2] == 3 * ensemble.members[0].frame_stem(frames[:, 0], frames[:, 0]).shape[1]
    torch.testing.assert_close(ensemble.forward_from_stem(stems, mfcc), ensemble(frames, mfcc))

    ensemble.temperature.fill_(2.0)  # the ensemble's own temperature divides the log of the mean
    torch.testing.assert_close(torch.softmax(ensemble(frames, mfcc), dim=1), torch.softmax(mean.log() / 2.0, dim=1))
    with pytest.raises(ValueError, match="at least 2 members"):
        FinoNetEnsemble(ensemble.config, 1)


def test_an_ensemble_checkpoint_round_trips_and_a_single_network_keeps_format_1(tmp_path):
    ensemble = random_ensemble(2)
    ensemble.temperature.fill_(1.5)
    save_checkpoint(tmp_path / "ens.pt", ensemble, task="classify", labels=LABELS, features={}, seed=3)
    ckpt = load_checkpoint(tmp_path / "ens.pt")
    assert isinstance(ckpt.model, FinoNetEnsemble) and len(ckpt.model.members) == 2
    frames, mfcc = inputs(ensemble.config)
    with torch.no_grad():
        torch.testing.assert_close(ckpt.model(frames, mfcc), ensemble(frames, mfcc))
    assert torch.load(tmp_path / "ens.pt", weights_only=True)["version"] == 2

    save_checkpoint(tmp_path / "one.pt", ensemble.members[0], task="classify", labels=LABELS, features={}, seed=3)
    payload = torch.load(tmp_path / "one.pt", weights_only=True)
    assert payload["version"] == 1 and "members" not in payload
    assert type(load_checkpoint(tmp_path / "one.pt").model) is FinoNet

    payload = torch.load(tmp_path / "ens.pt", weights_only=True)
    torch.save({**payload, "members": 1}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="bad.pt is an ensemble .* without a valid number of members: 1"):
        load_checkpoint(tmp_path / "bad.pt")


@pytest.fixture(scope="module")
def second_run(trained_run, native_dir, tmp_path_factory):
    """Another tiny classifier on trained_run's split, from another seed."""
    from monitor.train import train

    out = tmp_path_factory.mktemp("runs") / "classify-rgbda-s1"
    return train(tiny_train_config(native_dir, out, seed=1, split=trained_run / "split.json"))


def test_the_ensemble_command_writes_a_run_that_evaluates_and_calibrates(trained_run, second_run, tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers(dest="command"))
    out = tmp_path / "ensemble"
    args = parser.parse_args(["ensemble", "--runs", str(trained_run), str(second_run), "--out", str(out)])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "ensemble of 2 networks" in printed and "calibrated: temperature" in printed

    ckpt = load_checkpoint(out / "best.pt")
    members = [load_checkpoint(run / "best.pt") for run in (trained_run, second_run)]
    assert [m["seed"] for m in ckpt.extra["members"]] == [0, 1] and "calibration" in ckpt.extra
    assert (out / "split.json").read_text() == (trained_run / "split.json").read_text()
    assert json.loads((out / "train_config.json").read_text())["members"] == [
        str(trained_run / "best.pt"),
        str(second_run / "best.pt"),
    ]
    frames, mfcc = inputs(ckpt.config, 3)
    with torch.no_grad():
        ckpt.model.temperature.fill_(1.0)
        mean = np.mean([torch.softmax(m.model(frames, mfcc), dim=1).numpy() for m in members], axis=0)
        np.testing.assert_allclose(torch.softmax(ckpt.model(frames, mfcc), dim=1).numpy(), mean, atol=1e-6)

    metrics = evaluate(out, samplings=2, progress=False)
    assert metrics["task"] == "classify" and metrics["test_set"]["source"].startswith("test split of")
    assert metrics["test_set"]["n"] == len(json.loads((out / "split.json").read_text())["test"])


def test_the_ensemble_command_refuses_runs_that_do_not_belong_together(trained_run, second_run, tmp_path):
    with pytest.raises(ValueError, match="at least two runs"):
        build_ensemble([trained_run], tmp_path / "e")
    with pytest.raises(ValueError, match="is the folder of the member"):
        build_ensemble([trained_run, second_run], second_run)

    other = tmp_path / "other-split"
    shutil.copytree(second_run, other)
    split = json.loads((other / "split.json").read_text())
    split["test"], split["train"] = split["train"][:1], split["train"][1:] + split["test"]
    (other / "split.json").write_text(json.dumps(split))
    with pytest.raises(ValueError, match="other-split and .* were trained on different splits"):
        build_ensemble([trained_run, other], tmp_path / "e")
    assert not (tmp_path / "e").exists()  # nothing written

    other = tmp_path / "other-settings"
    shutil.copytree(second_run, other)
    settings = json.loads((other / "train_config.json").read_text())
    (other / "train_config.json").write_text(json.dumps({**settings, "prefixes": 0.5}))
    with pytest.raises(ValueError, match=r"other-settings and .* were trained with different prefixes \(0.5 vs 0.0\)"):
        build_ensemble([trained_run, other], tmp_path / "e")


def test_members_of_another_architecture_or_label_set_are_named(trained_run):
    ckpt = load_checkpoint(trained_run / "best.pt")
    wider = dataclasses.replace(ckpt.config, fc=ckpt.config.fc * 2)
    with pytest.raises(ValueError, match=r"b.pt and a.pt differ in their config \(fc\)"):
        combine([ckpt, dataclasses.replace(ckpt, config=wider, model=FinoNet(wider))], ["a.pt", "b.pt"])
    with pytest.raises(ValueError, match="b.pt and a.pt differ in their labels"):
        combine([ckpt, dataclasses.replace(ckpt, labels=ckpt.labels[::-1])], ["a.pt", "b.pt"])
    restandardised = {**ckpt.features, "mfcc_mean": tuple(m + 1.0 for m in ckpt.features["mfcc_mean"])}
    with pytest.raises(ValueError, match=r"differ in their features \(mfcc_mean\): .* keeps its init's feature"):
        combine([ckpt, dataclasses.replace(ckpt, features=restandardised)], ["a.pt", "b.pt"])
