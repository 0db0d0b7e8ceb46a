"""PPO with stable-baselines3 (the [rl] extra): SB3's env checker, training that resumes, checkpoints bound to
their monitor and spaces, and `recover --policy ppo:FILE`."""

from __future__ import annotations

import json
import zipfile

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.env_checker import check_env  # noqa: E402

from policies.cli import main  # noqa: E402
from policies.env import BaxterRecoveryEnv  # noqa: E402
from policies.ppo import META, PPOConfig, learning_curve, read_meta, train_ppo  # noqa: E402


def test_sb3_check_env_passes_on_the_state_observation(tiny_monitor, fast):
    env = BaxterRecoveryEnv(monitor=str(tiny_monitor), obs_mode="state", **fast)
    try:
        check_env(env, warn=True, skip_render_check=True)
    finally:
        env.close()


def _config(tmp_path, monitor, fast, steps: int, **kw) -> PPOConfig:
    return PPOConfig(
        out=tmp_path / "ppo",
        monitor=monitor,
        steps=steps,
        workers=2,
        n_steps=8,
        batch_size=8,
        epochs=2,
        env={k: v for k, v in fast.items() if k != "task"},
        task=fast["task"],
        progress=False,
        **kw,
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_monitor):
    """A PPO run of 16 steps warm-started from two rule episodes, then resumed to 32."""
    fast = {"task": "push", "randomise_domain": False, "camera_size": 16}
    root = tmp_path_factory.mktemp("ppo")
    first = train_ppo(_config(root, tiny_monitor, fast, 16, bc_episodes=2, bc_epochs=2))
    rows_first = sum(len(p.read_text().splitlines()) for p in (root / "ppo" / "monitor").glob("*.csv"))
    second = train_ppo(_config(root, tiny_monitor, fast, 32, bc_episodes=2, bc_epochs=2))
    return root / "ppo", first, second, rows_first


def test_training_resumes_from_its_checkpoint_and_logs_its_curve(trained):
    out, first, second, rows_first = trained
    assert first["steps"] == 16 and second["steps"] == 32  # the second run went on from the first's 16
    assert second["behaviour_cloning"] == first["behaviour_cloning"]  # cloned once, not again on resume
    assert first["behaviour_cloning"]["decisions"] > 0
    assert read_meta(out / "checkpoints" / "cloned.zip")["num_timesteps"] == 0  # the warm start, kept
    meta = read_meta(out / "last.zip")
    assert meta["num_timesteps"] == 32
    rows = sum(len(p.read_text().splitlines()) for p in (out / "monitor").glob("*.csv"))
    assert rows > rows_first  # the monitor CSVs were appended to, not started again
    curve = learning_curve(out / "monitor", meta["behaviour_cloning"]["worker_episodes"])
    assert curve["steps"] == sorted(curve["steps"]) and curve["steps"][-1] <= 32 + 2 * 8
    assert (out / "learning_curve.png").stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 32


def test_a_checkpoint_records_its_monitor_and_spaces(trained, tiny_monitor):
    out = trained[0]
    meta = read_meta(out / "last.zip")
    assert meta["monitor"]["file"] == tiny_monitor.name and len(meta["monitor"]["sha256"]) == 64
    assert meta["observation_space"].startswith("Dict(") and meta["action_space"] == "Discrete(3)"
    assert meta["env"]["obs_mode"] == "state"


def _recover(checkpoint, monitor, *extra) -> list[str]:
    return [
        "recover",
        "--compare",
        f"open_loop,ppo:{checkpoint}",
        "--monitor",
        str(monitor),
        "--task",
        "push",
        "--episodes",
        "2",
        "--workers",
        "1",
        "--no-progress",
        "--json",
        *extra,
    ]


def test_recover_evaluates_ppo_beside_the_other_policies(trained, tiny_monitor, capsys):
    assert main(_recover(trained[0] / "last.zip", tiny_monitor)) == 0
    headline = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(headline["policies"]) >= {"open_loop", "ppo"}


def test_a_checkpoint_is_refused_against_another_monitor(trained, make_checkpoint, tmp_path, capsys):
    other = make_checkpoint(tmp_path / "other.pt", modalities="rgbd")
    assert main(_recover(trained[0] / "last.zip", other)) == 2
    err = capsys.readouterr().err
    assert "last.zip" in err and "tiny.pt" in err and "other.pt" in err


def test_a_checkpoint_is_refused_in_another_observation_space(trained, tiny_monitor, capsys):
    from policies.ppo import check_binding

    env = BaxterRecoveryEnv(monitor=str(tiny_monitor), obs_mode="sensors", task="push", camera_size=16)
    try:
        with pytest.raises(ValueError, match="last.zip was trained in another observation space"):
            check_binding(trained[0] / "last.zip", read_meta(trained[0] / "last.zip"), env.config.monitor, env)
    finally:
        env.close()


def test_bad_ppo_input_is_refused_by_name(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train-policy", "--algo", "sac", "--out", str(tmp_path / "x")])
    assert exit_.value.code == 2 and "invalid choice: 'sac'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["recover", "--policy", "ppo", "--episodes", "1"])
    assert exit_.value.code == 2 and "ppo:FILE" in capsys.readouterr().err
    plain = tmp_path / "plain.zip"
    with zipfile.ZipFile(plain, "w") as archive:
        archive.writestr("data", "{}")
    with pytest.raises(ValueError, match=f"plain.zip is not a fino-twin PPO checkpoint \\(no {META}"):
        read_meta(plain)
