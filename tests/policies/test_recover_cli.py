"""`fino-twin recover` and `train-policy` end to end on a tiny setting, and their bad input."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from policies.cli import main


@pytest.mark.slow
def test_train_then_recover_writes_the_report(tiny_monitor, tmp_path, capsys):
    table = tmp_path / "q.json"
    assert (
        main(
            [
                "train-policy",
                "--out",
                str(table),
                "--monitor",
                str(tiny_monitor),
                "--task",
                "push",
                "--episodes",
                "1",
                "--workers",
                "1",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    trained = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert table.is_file() and trained["states"] >= 1
    out = tmp_path / "report"
    assert (
        main(
            [
                "recover",
                "--compare",
                "open_loop,rule,learned",
                "--monitor",
                str(tiny_monitor),
                "--learned",
                str(table),
                "--task",
                "push",
                "--episodes",
                "1",
                "--workers",
                "1",
                "--out",
                str(out),
                "--gifs",
                "1",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    assert set(figures["policies"]) == {"open_loop", "rule", "learned"}
    for name, f in figures["policies"].items():
        assert f["episodes"] == 1 and f["errors"] == 0, (name, f)
        assert (
            f["success"]["value"] in (0.0, 1.0) and f["success"]["low"] <= f["success"]["value"] <= f["success"]["high"]
        )
        assert set(f) >= {"damage", "time_to_detection_s", "false_stops", "retries", "reward"}
    assert any(line.startswith("| open_loop |") for line in lines)
    ((task, cells),) = figures["by_fault"].items()  # one push episode per policy
    assert task.startswith("push:") and set(cells) == {"open_loop", "rule", "learned"}
    for name, cell in cells.items():
        assert cell["episodes"] == 1 and cell["successes"] == figures["policies"][name]["success"]["value"]
        assert cell["damage"] == pytest.approx(figures["policies"][name]["damage"]["value"], abs=1e-4)
    summary = (out / "summary.md").read_text()
    assert f"| {task} | {cells['open_loop']['successes']}/1 (" in summary
    assert "| rule |" in summary and "success_damage.png" in summary
    for name in ("results.json", "episodes.jsonl", "success_damage.png"):
        assert (out / name).stat().st_size > 0
    gifs = sorted(p.name for p in (out / "gifs").iterdir())
    assert gifs == ["learned-0000.gif", "open_loop-0000.gif", "rule-0000.gif"]
    import imageio.v3 as iio

    frames = iio.imread(out / "gifs" / "rule-0000.gif")
    assert frames.shape[0] > 20 and frames.shape[2] == 16 * 4  # every frame, enlarged, under the verdict banner


def test_recover_refuses_bad_input(tiny_monitor, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["recover", "--policy", "greedy", "--monitor", "none"])
    assert "open_loop, rule, oracle, learned" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["recover", "--compare", "open_loop,greedy", "--monitor", "none"])
    assert "valid: open_loop, rule, oracle, learned" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["recover", "--policy", "rule", "--env", "fino_twin/Nope-v0"])
    assert "fino_twin/BaxterRecovery-v0" in capsys.readouterr().err

    def refused(argv: list[str], message: str) -> None:  # one line naming the fault, exit status 2
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("fino-twin recover: ") and re.search(message, err) and "Traceback" not in err

    refused(
        [
            "recover",
            "--policy",
            "rule",
            "--monitor",
            str(tiny_monitor),
            "--sensors",
            "rgbd",
            "--out",
            str(tmp_path / "never"),
        ],
        r"tiny\.pt is FinoNet-rgbda, which needs audio",
    )  # before any episode
    assert not (tmp_path / "never").exists()
    refused(["recover", "--policy", "rule", "--monitor", str(tmp_path / "missing.pt")], "missing.pt does not exist")
    refused(["recover", "--policy", "rule", "--monitor", "none"], "act on the monitor")
    refused(
        ["recover", "--policy", "rule", "--monitor", str(tiny_monitor), "--rule", "threshold=0.7"],
        "FIELD one of pour_stop, failure, patience, min_progress",
    )
    refused(
        ["recover", "--policy", "rule", "--monitor", str(tiny_monitor), "--rule", "failure=2"],
        r"RuleConfig.failure is a probability or a fraction in \[0, 1\], got 2.0",
    )
    run = tmp_path / "run"  # a run folder stands for its best.pt
    run.mkdir()
    shutil.copy(tiny_monitor, run / "best.pt")
    refused(
        ["recover", "--policy", "rule", "--monitor", str(run), "--sensors", "rgbd"],
        r"run/best\.pt is FinoNet-rgbda, which needs audio",
    )
    refused(
        ["recover", "--policy", "learned", "--monitor", str(tiny_monitor), "--learned", str(tmp_path / "missing.json")],
        "learned policy .*missing.json does not exist",
    )
    refused(  # the sweep's second interval is off the physics step: refused before the first setting runs
        [
            "recover",
            "--policy",
            "rule",
            "--monitor",
            str(tiny_monitor),
            "--interval",
            "0.5,0.101",
            "--out",
            str(tmp_path / "s"),
        ],
        "decision_interval_s 0.101 is not a multiple of the physics step",
    )
    assert not (tmp_path / "s").exists()
    with pytest.raises(SystemExit):
        main(["recover", "--policy", "rule", "--reflex", "on,maybe"])
    assert "expected off, on or off,on" in capsys.readouterr().err
    assert (
        main(["train-policy", "--out", str(tmp_path / "t.json"), "--monitor", str(tiny_monitor), "--corrective", "on"])
        == 2
    )
    assert "not a correction: train without --corrective" in capsys.readouterr().err
    assert not (tmp_path / "t.json").exists()


def test_every_command_names_bad_input_in_one_line(tmp_path, capsys, monkeypatch):
    for argv, message in (
        (
            ["train", "--data", str(tmp_path / "nowhere"), "--task", "classify", "--modalities", "rgbda"],
            "data folder .*nowhere does not exist",
        ),
        (["evaluate", "--run", str(tmp_path / "norun")], "norun is neither a checkpoint nor a run folder"),
        (["export-failure", "--data", str(tmp_path), "--out", str(tmp_path / "x")], "is not a fino-twin data set"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"fino-twin {argv[0]}: ") and re.search(message, err) and "Traceback" not in err
    monkeypatch.setenv("FINO_TWIN_TRACEBACK", "1")  # the traceback, for whoever debugs it
    with pytest.raises(FileNotFoundError, match="norun"):
        main(["evaluate", "--run", str(tmp_path / "norun")])


@pytest.mark.slow
def test_recover_on_ray_plays_the_same_episodes_as_on_processes(tiny_monitor):
    pytest.importorskip("ray")
    from policies.evaluate import EvalConfig, evaluate

    def records(backend: str) -> dict:
        cfg = EvalConfig(
            policies=("rule",),
            monitor=tiny_monitor,
            episodes=2,
            task="push",
            workers=2,
            env={"randomise_domain": False, "camera_size": 16},
            progress=False,
            backend=backend,
        )
        result = evaluate(cfg)["records"]
        return {p: [{k: v for k, v in r.items() if k != "wall_s"} for r in rs] for p, rs in result.items()}

    assert records("ray") == records("process")


def test_recover_refuses_an_unreachable_ray_address_before_anything_runs(tmp_path, monkeypatch, capsys):
    import socket

    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        address = "127.0.0.1:%d" % probe.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", address)
    args = ["recover", "--policy", "open_loop", "--monitor", "none", "--episodes", "1", "--backend", "ray"]
    assert main([*args, "--out", str(tmp_path / "report")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"RAY_ADDRESS '{address}' is unreachable" in err[0]
    assert not (tmp_path / "report").exists()


def test_recover_with_the_reflex_reports_its_triggers(tiny_monitor, tmp_path, capsys):
    from twin.labels import ACTIONS
    from twin.reflex import ReflexConfig, Thresholds

    table = {f"{p}/*/torque": 0.0 for p in ("approach", "manipulate")}  # every tick is over: it triggers at once
    calibration = tmp_path / "reflex.json"
    Thresholds(ReflexConfig(signals=("torque",)), {a: dict(table) for a in ACTIONS}).save(calibration)
    args = ["recover", "--policy", "rule", "--monitor", str(tiny_monitor), "--task", "push", "--episodes", "1"]
    args += ["--workers", "1", "--reflex", "on", "--reflex-calibration", str(calibration), "--no-progress", "--json"]
    assert main(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])["policies"]["rule"]
    assert figures["reflex_triggers"]["value"] >= 1 and figures["retries"]["value"] >= 1  # the rule retried after it
    assert lines[0].endswith("| reflex triggers | reflex on nominal |")


def test_recover_sweeps_intervals_and_the_reflex_on_the_same_episodes(tiny_monitor, tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["recover", "--policy", "open_loop", "--monitor", str(tiny_monitor), "--task", "push", "--episodes", "1"]
    args += ["--workers", "1", "--interval", "0.25,0.5", "--reflex", "off,on", "--out", str(out), "--no-progress"]
    assert main(args + ["--json"]) == 0
    sweep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["sweep"]
    assert [(s["interval"], s["reflex"]) for s in sweep] == [(0.25, "off"), (0.5, "off"), (0.25, "on"), (0.5, "on")]
    assert all(s["config"]["env"]["decision_interval_s"] == s["interval"] for s in sweep)
    assert ["reflex_triggers" in s["policies"]["open_loop"] for s in sweep] == [False, False, True, True]
    # the open loop never acts, so the interval changes only when it is asked: the same episode, the same outcome
    assert len({s["policies"]["open_loop"]["success"]["value"] for s in sweep[:2]}) == 1
    for name in ("interval-0.25s-reflex-off-corrective-off", "interval-0.5s-reflex-on-corrective-off"):
        assert (out / name / "summary.md").is_file()
    table = (out / "sweep.md").read_text()
    assert "| 0.25 | off | off | open_loop |" in table and "| 0.5 | on | off | open_loop |" in table
    assert (out / "damage_interval.png").stat().st_size > 0


def test_recover_with_corrective_retries_counts_them(tmp_path, capsys):
    from policies.rollout import episode_options

    seed = next(s for s in range(100) if episode_options(1, "balanced", "pick_place", s)[0][1]["intended"] == "miss")
    args = ["recover", "--policy", "oracle", "--monitor", "none", "--task", "pick_place", "--mix", "balanced"]
    args += ["--episodes", "1", "--seed", str(seed), "--fault-persist", "1", "--corrective", "on", "--workers", "1"]
    assert main([*args, "--no-progress", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])["policies"]["oracle"]
    assert figures["corrected_retries"]["value"] == 1  # the miss persisted, and the retry was corrected
    assert lines[0].endswith("| corrected retries |")
