import argparse
import json
from pathlib import Path

import pytest

from monitor import cli


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fino-twin")
    cli.add_commands(p.add_subparsers(dest="command", required=True))
    return p


def test_help_names_every_flag(capsys):
    for command, flags in {
        "train": [
            "--data",
            "--task",
            "--modalities",
            "--config",
            "--epochs",
            "--out",
            "--seed",
            "--prefixes",
            "--anticipate",
            "--init",
            "--no-calibrate",
        ],
        "evaluate": ["--run", "--data", "--split", "--out", "--json"],
        "calibrate": ["--run", "--data", "--cuts", "--json"],
        "split": ["--data", "--out", "--extend", "--seed", "--json"],
        "ensemble": ["--runs", "--out", "--no-calibrate"],
        "ablate": ["--data", "--out", "--epochs", "--modalities", "--tasks", "--class-weights"],
        "export": ["--run", "--out"],
    }.items():
        with pytest.raises(SystemExit):
            parser().parse_args([command, "--help"])
        text = capsys.readouterr().out
        assert all(f in text for f in flags), command


def test_train_parses_into_a_train_config(monkeypatch):
    seen = {}
    monkeypatch.setattr("monitor.train.train", lambda cfg: seen.setdefault("cfg", cfg) and Path("runs/x"))
    args = parser().parse_args(
        [
            "train",
            "--data",
            "d",
            "--task",
            "cascade",
            "--modalities",
            "audio",
            "--epochs",
            "3",
            "--seed",
            "4",
            "--config",
            "paper",
            "--out",
            "r",
        ]
    )
    assert args.func(args) == 0
    cfg = seen["cfg"]
    assert (cfg.data, cfg.task, cfg.modalities, cfg.epochs, cfg.seed, cfg.config, cfg.out) == (
        Path("d"),
        "cascade",
        "audio",
        3,
        4,
        "paper",
        Path("r"),
    )
    assert cfg.learning_rate == 1e-5  # the paper's
    with pytest.raises(SystemExit):
        parser().parse_args(["train", "--data", "d", "--task", "segment", "--modalities", "audio"])


def test_ablate_parses_its_variants_and_tasks(monkeypatch, capsys):
    seen = {}
    monkeypatch.setattr("monitor.ablate.ablate", lambda cfg: seen.update(cfg=cfg))
    args = parser().parse_args(["ablate", "--data", "d", "--modalities", "audio, rgbda", "--tasks", "classify"])
    assert args.func(args) == 0
    cfg = seen["cfg"]
    assert (cfg.modalities, cfg.tasks, cfg.class_weights) == (("audio", "rgbda"), ("classify",), "balanced")
    args = parser().parse_args(["ablate", "--data", "d"])
    args.func(args)
    assert seen["cfg"].modalities == ("rgb", "depth", "rgbd", "audio", "rgbda")  # the whole table by default
    for flag, value, named in (
        ("--modalities", "rgb,sonar", "unknown variant sonar"),
        ("--tasks", "segment", "unknown task segment"),
    ):
        with pytest.raises(SystemExit):
            parser().parse_args(["ablate", "--data", "d", flag, value])
        assert named in capsys.readouterr().err


def test_evaluate_json_prints_the_metrics_last(trained_run, capsys):
    args = parser().parse_args(["evaluate", "--run", str(trained_run), "--json", "--samplings", "2", "--quiet"])
    assert args.func(args) == 0
    captured = capsys.readouterr()
    assert "evaluating" not in captured.err  # --quiet: no progress bar
    lines = captured.out.strip().splitlines()
    metrics = json.loads(lines[-1])
    assert metrics["task"] == "classify" and metrics == json.loads((trained_run / "metrics.json").read_text())
    summary = lines.index(
        next(line for line in lines if line.startswith("classify / rgbda"))
    )  # the summary comes first
    assert any(line.startswith("  read as detection") for line in lines[summary:-1])


def test_evaluate_on_a_folder_of_another_kind(trained_run, failure_dir, capsys):
    # a model trained on native episodes, scored on a FAILURE-layout folder (told apart by its contents)
    args = parser().parse_args(
        ["evaluate", "--run", str(trained_run), "--data", str(failure_dir), "--samplings", "1", "--json"]
    )
    args.func(args)
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert metrics["test_set"]["n"] == 6 and metrics["test_set"]["skipped_no_audio"] == 2
    assert "none of the run's split" in metrics["test_set"]["source"]


def test_calibrate_json_prints_the_fit_last_and_writes_the_checkpoint(trained_run, tmp_path, capsys):
    import shutil

    from monitor.checkpoint import load_checkpoint

    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    args = parser().parse_args(["calibrate", "--run", str(run), "--cuts", "0.5", "--json"])
    assert args.func(args) == 0
    fit = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert fit["cuts"] == [0.5] and fit["items"] > fit["recordings"]
    assert float(load_checkpoint(run / "best.pt").model.temperature) == pytest.approx(fit["temperature"])
