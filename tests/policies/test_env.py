"""The recovery env: gymnasium's checks, seeding, and what each action does to the simulated robot."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import policies.env  # noqa: F401  (registers the ids)
from policies.action_run import held_object
from policies.env import CONTINUE, RETRY, STOP, BaxterRecoveryEnv, EnvConfig, make_env


def run_episode(env, actions, seed, options=None):
    """Step `actions` (then continue) to the end; every observation, reward and the last info."""
    obs, info = env.reset(seed=seed, options=options)
    trace = [obs]
    rewards = []
    for k in range(1000):
        obs, reward, terminated, truncated, info = env.step(actions[k] if k < len(actions) else CONTINUE)
        trace.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            return trace, rewards, info
    raise AssertionError("the episode did not end")


def test_check_env_with_sensors_and_monitor(tiny_monitor, fast):
    env = BaxterRecoveryEnv(
        monitor=str(tiny_monitor), obs_mode="sensors", render_mode="rgb_array", render_size=(40, 30), **fast
    )
    check_env(env, skip_close_check=True)
    obs, _ = env.reset(seed=3)
    assert obs["rgb"].shape == (16, 16, 3) and obs["depth"].shape == (16, 16)
    assert obs["audio"].shape == (8000,)
    frame = env.render()
    assert frame.shape == (30, 40, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_registered_ids_build_through_gymnasium():
    env = gym.make("fino_twin/BaxterRecovery-v0", task="push", sensors="rgbd")
    assert env.unwrapped.config.task == "push" and isinstance(env.observation_space, gym.spaces.Dict)
    env.close()


def test_compound_task_moves_on_to_the_next_action():
    from twin.labels import ACTIONS

    env = gym.make("fino_twin/BaxterCompound-v0", sensors="rgbd", randomise_domain=False, camera_size=16)
    obs, info = env.reset(seed=4)
    assert ACTIONS[obs["action_id"]] == "pour" and info["action"] == "pour"
    obs, reward, terminated, truncated, info = env.step(STOP)  # give up the pour: the sequence goes on
    assert not terminated and ACTIONS[obs["action_id"]] == "put_in_container" and obs["progress"][0] == 0.0
    runs = env.unwrapped.runs
    assert [r.action for r in runs] == ["pour", "put_in_container"] and runs[0].ended and not runs[0].success
    env.close()


def test_whole_episode_is_seeded(tiny_monitor, fast):
    env = BaxterRecoveryEnv(monitor=str(tiny_monitor), **fast)
    a_trace, a_rewards, a_info = run_episode(env, [], seed=11)
    b_trace, b_rewards, b_info = run_episode(env, [], seed=11)
    assert len(a_trace) == len(b_trace) > 5
    for a, b in zip(a_trace, b_trace):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert a_rewards == b_rewards
    assert a_info["episode"] == b_info["episode"]
    assert any(o["probs"][0] < 1.0 for o in a_trace)  # the monitor's verdicts are in the observations
    env.reset(seed=12)
    assert env.runs[-1].seed != a_info["episode"][0]["seed"]  # another seed, another scene and fault
    env.close()


def test_stop_aborts_into_a_safe_retreat_at_ready(fast):
    env = BaxterRecoveryEnv(sensors="rgbd", **fast)
    env.reset(seed=5, options={"intended": "success"})
    for _ in range(6):  # 3 s: the arm is on its way
        env.step(CONTINUE)
    execution = env.unwrapped.runs[-1].execution
    moving_from = execution.robot.arm_state("right")[0]
    obs, reward, terminated, truncated, info = env.step(STOP)
    assert terminated and not truncated and info["stopped"]
    assert execution.primitive.stopped and execution.primitive.done
    q, dq = execution.robot.arm_state("right")
    ready = np.asarray(execution.config.baxter.ready["right"])
    assert np.abs(q - ready).max() < 0.02 and np.abs(q - moving_from).max() > 0.05
    assert np.abs(dq).max() < 0.05  # at rest
    assert info["episode"][0]["duration_s"] < 9.0  # shorter than a whole push
    assert obs["phase"] == 3  # idle
    with pytest.raises(RuntimeError, match="reset"):
        env.step(CONTINUE)
    env.close()


def test_retry_executes_the_action_again(fast):
    env = BaxterRecoveryEnv(sensors="rgbd", fault_persist_prob=0.0, **fast)
    env.reset(seed=5, options={"intended": "miss"})
    for _ in range(4):
        env.step(CONTINUE)
    run = env.unwrapped.runs[-1]
    first = run.execution.primitive
    first_approach = first.phases["approach"][0]
    obs, reward, terminated, truncated, info = env.step(RETRY)
    assert not terminated and first.stopped and first.done
    second = run.execution.primitive
    assert second is not first and obs["retries"] == 1 and info["retries"] == 1 and obs["phase"] == 0
    assert reward < -env.unwrapped.config.retry_cost + 1e-9
    _, _, info = run_episode_from(env)
    assert second.phases["approach"][0] > first.phases["retreat"][0] > first_approach  # a second approach
    assert "manipulate" in second.phases
    # The fault did not persist: the second push perceived the object where it is and got it to the goal.
    assert info["success"] and info["episode"][0]["retries"] == 1 and info["episode"][0]["cause"] != "none"
    env.close()


def test_a_retried_missed_grasp_can_succeed():
    """The retry starts with the gripper still closed on nothing: that is the old attempt's miss, not the new one's."""
    env = BaxterRecoveryEnv(
        task="pick_place", sensors="rgbd", randomise_domain=False, camera_size=16, fault_persist_prob=0.0
    )
    env.reset(seed=0, options={"intended": "miss"})
    while not env.unwrapped.peek()["missed"]:
        env.step(CONTINUE)
    env.step(RETRY)
    _, _, info = run_episode_from(env)
    assert info["episode"][0]["label"] == "miss" and info["episode"][0]["retries"] == 1  # the first attempt's
    assert info["success"]  # the second grasp lifted the object and placed it
    env.close()


def test_a_push_that_ended_short_of_its_goal_is_missed_and_can_be_retried():
    """A glancing stroke moves the object a little: the stroke is over, the object short of the goal (the
    oracle's fallback miss). The oracle's view says so while the arm retreats, so that a retry can mend it."""
    env = BaxterRecoveryEnv(task="push", sensors="rgbd", randomise_domain=False, camera_size=16, fault_persist_prob=0.0)
    env.reset(seed=3, options={"intended": "miss"})  # a scene whose second stroke reaches the goal (not every one does)
    terminated = False
    while not env.unwrapped.peek()["missed"] and not terminated:
        _, _, terminated, _, _ = env.step(CONTINUE)
    assert not terminated and env.unwrapped.peek()["phase"] == "retreat"
    assert env.unwrapped.runs[-1].attempt_oracle.robot_touched_primary is not None  # touched, yet missed
    env.step(RETRY)
    _, _, info = run_episode_from(env)
    assert info["episode"][0]["retries"] == 1 and info["success"]  # the second stroke got it to the goal
    env.close()


def run_episode_from(env):
    while True:
        obs, reward, terminated, truncated, info = env.step(CONTINUE)
        if terminated or truncated:
            return obs, reward, info


def test_retry_puts_a_held_object_back_first():
    env = BaxterRecoveryEnv(task="pick_place", sensors="rgbd", randomise_domain=False, camera_size=16)
    env.reset(seed=2, options={"intended": "success"})
    run = env.unwrapped.runs[-1]
    while held_object(run) is None:  # until the object is lifted
        env.step(CONTINUE)
    name = run.execution.scene.primary
    start = run.attempt_oracle.start[name][0]
    obs, *_ = env.step(RETRY)
    assert obs["retries"] == 1 and obs["can_retry"] == 1
    assert held_object(run) is None
    position = run.execution.world.pose(name)[0]
    assert np.hypot(*(position[:2] - start[:2])) < 0.02 and abs(position[2] - start[2]) < 0.01  # back where it stood
    assert run.execution.targets.object_position[2] == pytest.approx(start[2], abs=0.01)  # perceived there again
    env.close()


@pytest.mark.slow
def test_vector_env_runs_in_subprocesses():
    envs = gym.vector.AsyncVectorEnv(
        [
            lambda: gym.make(
                "fino_twin/BaxterRecovery-v0", task="push", sensors="rgbd", camera_size=16, decision_interval_s=1.0
            )
        ]
        * 2
    )
    obs, info = envs.reset(seed=[1, 2])
    assert obs["probs"].shape == (2, 6)
    for _ in range(2):
        obs, reward, terminated, truncated, info = envs.step(np.array([CONTINUE, CONTINUE]))
    assert reward.shape == (2,) and np.all(obs["progress"] > 0)
    envs.close()


def test_the_camera_renders_the_frame_size_the_monitor_was_trained_from(make_checkpoint, tmp_path, fast):
    # a 16 px network trained on 32 px frames: the env renders 32 px and the monitor resizes them, as in training
    ckpt = make_checkpoint(tmp_path / "from32.pt", source_size=32)
    env = BaxterRecoveryEnv(monitor=str(ckpt), **{**fast, "camera_size": None}, obs_mode="sensors")
    assert env.camera_config.size == (32, 32)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(CONTINUE)
    assert obs["rgb"].shape[:2] == (32, 32) and np.isclose(obs["probs"].sum(), 1.0, atol=1e-5)
    env.close()
    with pytest.raises(ValueError, match=r"from32\.pt was trained on 32x32 frames.*16x16"):
        BaxterRecoveryEnv(monitor=str(ckpt), camera_size=16)


def test_bad_input_is_named(tiny_monitor, make_checkpoint, tmp_path):
    with pytest.raises(ValueError, match="BaxterRecovery-v0"):
        make_env("fino_twin/Nope-v0")
    with pytest.raises(ValueError, match=r"tiny\.pt.*needs audio.*rgbd"):
        BaxterRecoveryEnv(monitor=str(tiny_monitor), sensors="rgbd")
    with pytest.raises(ValueError, match=r"tiny\.pt was trained on 16x16 frames.*32x32.*camera_size"):
        BaxterRecoveryEnv(monitor=str(tiny_monitor), camera_size=32)
    cascade = make_checkpoint(tmp_path / "cascade.pt", task="cascade")
    with pytest.raises(ValueError, match="cascade"):
        BaxterRecoveryEnv(monitor=str(cascade))
    with pytest.raises(ValueError, match="unknown EnvConfig field.*'taks'"):
        BaxterRecoveryEnv(taks="push")
    with pytest.raises(ValueError, match="EnvConfig.task 'poke'"):
        BaxterRecoveryEnv(task="poke")
    with pytest.raises(ValueError, match=r"decision_interval_s 0.101 is not a multiple of the physics step"):
        BaxterRecoveryEnv(decision_interval_s=0.101)
    with pytest.raises(ValueError, match=r"decision_interval_s 0.05 is shorter than the camera's period \(0.1 s"):
        BaxterRecoveryEnv(decision_interval_s=0.05)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        BaxterRecoveryEnv(monitor=str(tmp_path / "missing.pt"))
    env = BaxterRecoveryEnv(sensors="rgbd", task="push", camera_size=16)
    with pytest.raises(ValueError, match="push cannot be asked for 'spill'"):
        env.reset(seed=0, options={"intended": "spill"})
    env.reset(seed=0)
    with pytest.raises(AssertionError, match="invalid"):
        env.step(3)
    env.close()


def test_damage_is_priced_by_the_reward_weights():
    """One price for the env's reward and the evaluation's figures (`EnvConfig.damage_cost`)."""
    config = EnvConfig(spill_cost=2.0, displaced_cost=0.5, tipped_cost=0.3, collision_cost=0.25)
    damage = {"spilled_fraction": 0.25, "displaced": 2.0, "tipped": 1.0, "collisions": 3.0}
    assert config.damage_cost(damage) == pytest.approx(2.0 * 0.25 + 0.5 * 2 + 0.3 + 0.25 * 3)


def test_reflex_stops_the_arm_and_shows_in_obs_and_info(tmp_path, fast) -> None:
    from twin.labels import ACTIONS
    from twin.reflex import ReflexConfig, Thresholds

    table = {f"{p}/*/torque": 0.0 for p in ("approach", "manipulate")}  # every tick is over: it triggers at once
    path = tmp_path / "reflex.json"
    Thresholds(ReflexConfig(signals=("torque",)), {a: dict(table) for a in ACTIONS}).save(path)
    env = BaxterRecoveryEnv(reflex=True, reflex_calibration=str(path), **fast)
    assert env.observation_space["reflex"].n == 2
    obs, info = env.reset(seed=1)
    assert obs["reflex"] == 0 and info["reflex"] == []
    obs, _, _, _, info = env.step(CONTINUE)
    assert obs["reflex"] == 1
    (event,) = info["reflex"]
    assert event["signal"] == "torque" and event["phase"] == "approach" and event["t"] < 0.1
    assert env.runs[-1].execution.primitive.stopped  # the reflex, not the policy, stopped it
    obs, _, _, _, info = env.step(RETRY)  # a retry re-arms it, and it triggers again in the new attempt
    assert obs["retries"] == 1 and obs["reflex"] == 0
    obs, _, _, _, info = env.step(CONTINUE)
    assert obs["reflex"] == 1 and len(info["reflex"]) == 2
    env.close()


def test_reflex_that_listens_needs_the_microphone(tmp_path, fast) -> None:
    with pytest.raises(ValueError, match="the reflex listens .* EnvConfig.sensors is 'rgbd'"):
        BaxterRecoveryEnv(reflex=True, sensors="rgbd", **fast)


def corrective_retry_after_a_miss(seed: int, correct: bool):
    """A pick-and-place whose miss persists on every retry, retried once the grasp has missed: with the
    correction the robot's own look measured, or with none (a plain retry). The env and the last info."""
    env = BaxterRecoveryEnv(
        task="pick_place",
        sensors="rgbd",
        randomise_domain=False,
        camera_size=16,
        fault_persist_prob=1.0,
        corrective=True,
        max_retries=1,
    )
    env.reset(seed=seed, options={"intended": "miss"})
    keep_going = {"decision": CONTINUE, "correction": np.zeros(3)}
    while not env.peek()["missed"]:
        env.step(keep_going)
    look, truth = env.look(), env.peek()["true_offset"]
    correction = np.array(look["offset"]) if correct else np.zeros(3)
    obs, *_, info = env.step({"decision": RETRY, "correction": correction})
    while not info.get("episode"):
        obs, _, _, _, info = env.step(keep_going)
    env.close()
    return look, truth, info


def test_a_corrective_retry_moves_a_persistent_miss_onto_the_object_the_camera_saw():
    look, truth, plain = corrective_retry_after_a_miss(0, correct=False)
    assert not plain["success"] and plain["corrections"][0]["corrective"] is False  # the same plan misses again
    look, truth, corrected = corrective_retry_after_a_miss(0, correct=True)
    assert look["seen"] is not None and look["grip"] is not None
    assert np.hypot(*np.subtract(look["offset"][:2], truth[:2])) < 0.015  # the camera's measure, near the truth
    assert np.hypot(*look["offset"][:2]) > 0.03  # a miss by more than the grasp tolerates
    (record,) = corrected["corrections"]
    assert (
        record["corrective"] and not record["clipped"] and record["applied"] == pytest.approx(look["offset"], abs=1e-4)
    )
    assert corrected["success"] and corrected["episode"][0]["retries"] == 1


def test_corrective_actions_are_checked_and_clipped(fast):
    env = BaxterRecoveryEnv(corrective=True, **fast)
    check_env(env, skip_render_check=True)  # gymnasium's contract holds for the Dict action too
    assert set(env.action_space.spaces) == {"decision", "correction"}
    assert env.observation_space["seen_offset"].shape == (3,)
    env.reset(seed=0, options={"action": "push", "intended": "success"})
    with pytest.raises(AssertionError, match="the corrective env takes"):
        env.step(CONTINUE)
    with pytest.raises(AssertionError, match="three finite numbers"):
        env.step({"decision": RETRY, "correction": [0.0, np.nan, 0.0]})
    bound = np.array(env.config.correction_bound_m)
    obs, *_, info = env.step({"decision": RETRY, "correction": [1.0, -1.0, 0.0]})
    record = info["corrections"][-1]
    assert record["clipped"] and record["asked"] == [1.0, -1.0, 0.0]
    assert record["applied"] == pytest.approx([bound[0], -bound[1], 0.0])  # clipped, and said so
    assert obs["retries"] == 1
    obs, *_, info = env.step({"decision": RETRY, "correction": [0.001, 0.0, -0.001]})
    assert info["corrections"][-1]["corrective"] is False  # under the least correction: a plain retry
    env.close()
    with pytest.raises(ValueError, match="correction_bound_m"):
        EnvConfig(corrective=True, correction_bound_m=(0.1, 0.0, 0.1)).check()


def test_the_incremental_verdict_decides_in_the_loop(tiny_monitor, fast):
    sampled, incremental = (
        BaxterRecoveryEnv(monitor=str(tiny_monitor), decision_interval_s=0.1, monitor_verdict=v, **fast)
        for v in ("sampled", "incremental")
    )
    verdicts = []
    for env in (sampled, incremental):
        env.reset(seed=0)
        probs = [env.step(CONTINUE)[0]["probs"] for _ in range(40)]
        assert all(np.isclose(p.sum(), 1.0, atol=1e-5) for p in probs)
        verdicts.append(np.array(probs))
        env.close()
    assert not np.allclose(verdicts[0], verdicts[1], atol=1e-4)  # the same execution, other frames decide
    with pytest.raises(ValueError, match="monitor_verdict 'streamed' is not one of sampled, incremental"):
        EnvConfig(monitor_verdict="streamed").check()
