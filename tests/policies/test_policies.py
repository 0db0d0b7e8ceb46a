"""Recovery policies: the oracle's upper bound in the twin, the rule's mapping, the Q-table, the statistics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policies.baselines import Oracle, Rule, RuleConfig, correction_for
from policies.env import CONTINUE, PHASES, RETRY, STOP, BaxterRecoveryEnv
from policies.factory import make_policy
from policies.learned import QPolicy, learned_with, state_key
from policies.stats import bootstrap_mean, wilson
from twin.labels import ACTIONS, LABELS


def play(env, policy, seed, options):
    policy.reset(seed)
    obs, info = env.reset(seed=seed, options=options)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        total += reward
        if terminated or truncated:
            return total, info


@pytest.mark.slow
def test_oracle_beats_open_loop_on_faulty_pushes(fast):
    env = BaxterRecoveryEnv(sensors="rgbd", fault_persist_prob=0.0, **fast)
    open_loop, oracle = make_policy("open_loop"), make_policy("oracle", env)
    results = {"open_loop": [], "oracle": []}
    for seed in (1, 5):
        for name, policy in (("open_loop", open_loop), ("oracle", oracle)):
            results[name].append(play(env, policy, seed, {"intended": "miss"}))
    env.close()
    success = {name: sum(info["success"] for _, info in r) for name, r in results.items()}
    reward = {name: sum(total for total, _ in r) for name, r in results.items()}
    assert success["oracle"] > success["open_loop"], results
    assert reward["oracle"] > reward["open_loop"] + 0.5
    assert all(info["retries"] >= 1 for _, info in results["oracle"] if info["success"])


def obs_with(action: str, can_retry: int = 1, progress: float = 0.5, phase: str = "manipulate", **probs) -> dict:
    p = np.zeros(len(LABELS), np.float32)
    for label, value in probs.items():
        p[LABELS.index(label)] = value
    p[0] = 1.0 - p[1:].sum()
    return {
        "probs": p,
        "action_id": ACTIONS.index(action),
        "phase": PHASES.index(phase),
        "progress": np.array([progress], np.float32),
        "retries": 0,
        "can_retry": can_retry,
    }


def test_rule_maps_each_failure_type_to_its_recovery():
    rule = Rule(RuleConfig(pour_stop=0.5, failure=0.5, patience=1, min_progress=0.0))  # react at once
    assert rule.act(obs_with("pour", spill=0.3, overflow=0.3)) == STOP
    assert rule.act(obs_with("pour", collision=0.9)) == CONTINUE  # a pour cannot collide (Table II): not a pour alarm
    assert rule.act(obs_with("pick_place", miss=0.7)) == RETRY
    assert rule.act(obs_with("stack_tower", collision=0.6)) == RETRY
    assert rule.act(obs_with("push", overturn=0.8, can_retry=0)) == STOP
    assert rule.act(obs_with("push", overturn=0.3)) == CONTINUE
    patient = Rule(RuleConfig(failure=0.5, patience=2, min_progress=0.2))
    assert patient.act(obs_with("push", miss=0.9, progress=0.1)) == CONTINUE  # too early to trust
    assert patient.act(obs_with("push", miss=0.9)) == CONTINUE
    assert patient.act(obs_with("push", miss=0.9)) == RETRY
    patient.reset(0)
    assert patient.act(obs_with("push", miss=0.9)) == CONTINUE


def test_no_policy_stops_an_arm_that_is_already_retreating():
    # A stop aborts the manipulation into a retreat: once the arm retreats it changes nothing but the record (a
    # nominal pour called spill at its end was one such "false stop"). A retry there still re-executes.
    rule = Rule(RuleConfig(pour_stop=0.5, failure=0.5, patience=1, min_progress=0.0))
    assert rule.act(obs_with("pour", spill=0.9, phase="retreat")) == CONTINUE
    assert rule.act(obs_with("push", overturn=0.9, can_retry=0, phase="retreat")) == CONTINUE
    assert rule.act(obs_with("push", miss=0.9, phase="retreat")) == RETRY
    assert rule.act(obs_with("pour", spill=0.9, phase="manipulate")) == STOP
    evidence = {
        "action": "pour",
        "phase": "retreat",
        "hit": [],
        "tilting": [],
        "tipped": [],
        "missed": False,
        "spilled": 3,
        "spilling": 0,
        "in_target": 10,
        "particles": 13,
        "target_full": False,
        "filling": False,
        "holding": True,
        "can_retry": False,
    }
    oracle = Oracle(lambda: evidence)
    assert oracle.act({}) == CONTINUE
    evidence["phase"] = "manipulate"
    assert oracle.act({}) == STOP


def test_oracle_reads_the_live_evidence():
    evidence = {
        "action": "pour",
        "phase": "manipulate",
        "hit": [],
        "tilting": [],
        "tipped": [],
        "missed": False,
        "spilled": 0,
        "spilling": 0,
        "in_target": 10,
        "particles": 20,
        "target_full": False,
        "filling": False,
        "holding": True,
        "can_retry": False,
    }
    oracle = Oracle(lambda: evidence)
    assert oracle.act({}) == CONTINUE
    evidence["filling"] = True  # what falls into the target will fill it: stop before it overflows
    assert oracle.act({}) == STOP
    evidence.update(filling=False, target_full=True)  # the target can take no more
    assert oracle.act({}) == STOP
    evidence.update(action="pick_place", target_full=False, missed=True, can_retry=True)
    assert oracle.act({}) == RETRY
    evidence.update(missed=False, tipped=["object"])
    assert oracle.act({}) == STOP


def test_monte_carlo_table_and_file(tmp_path):
    obs = obs_with("push", miss=0.9)
    key = state_key(obs)
    assert key == "push|manipulate|4|miss|1"
    policy = QPolicy()
    policy.update([("start", CONTINUE, -0.01), (key, RETRY, -0.1), ("again", CONTINUE, 1.0)], gamma=1.0)
    policy.update([("start", CONTINUE, -0.01), (key, CONTINUE, -0.5)], gamma=1.0)
    assert policy.q["start"][CONTINUE] == pytest.approx((0.89 - 0.51) / 2)  # the mean of the returns that followed
    assert policy.q[key][RETRY] == pytest.approx(0.9) and policy.q[key][CONTINUE] == pytest.approx(-0.5)
    assert policy.n[key] == [1, 0, 1] and policy.n["start"] == [2, 0, 0]
    assert policy.act(obs) == RETRY and policy.act(obs_with("pour")) == CONTINUE  # unseen -> continue
    # An untried action's initial 0 does not beat a tried continue that costs time.
    policy.update([("slow", CONTINUE, -0.01)], gamma=1.0)
    assert policy.q["slow"] == [-0.01, 0.0, 0.0] and policy.best("slow") == CONTINUE
    path = tmp_path / "q.json"
    policy.save(path)
    loaded = QPolicy.load(path)
    assert loaded.q.keys() == policy.q.keys() and loaded.q[key] == pytest.approx(policy.q[key], abs=1e-6)
    assert loaded.n == policy.n and loaded.act(obs) == RETRY
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="bad.json is not a learned recovery policy"):
        QPolicy.load(bad)
    with pytest.raises(FileNotFoundError, match="nothing.json"):
        QPolicy.load(tmp_path / "nothing.json")


def test_a_rule_based_table_follows_the_rule_until_it_knows_better(tmp_path):
    obs = obs_with("push", miss=0.9)
    policy = QPolicy(meta={"base": "rule", "min_visits": 2})
    policy.reset(0)
    assert [policy.act(obs) for _ in range(2)] == [CONTINUE, RETRY]  # the rule's patience of 2, then its retry
    key = state_key(obs, RETRY)  # the rule's proposal is part of the state
    assert policy.state == key == "push|manipulate|4|miss|1|retry"
    policy.update([(key, RETRY, -0.5)] * 2 + [(key, STOP, 0.0)], gamma=1.0)
    policy.reset(0)
    assert [policy.act(obs) for _ in range(2)] == [CONTINUE, RETRY]  # one stop is not evidence enough
    policy.update([(key, STOP, 0.0)], gamma=1.0)
    policy.reset(0)
    # the rule's retry is overruled; its continue (a state never visited) is followed
    assert policy.best(key, RETRY) == STOP and [policy.act(obs) for _ in range(2)] == [CONTINUE, STOP]
    path = tmp_path / "q.json"
    policy.save(path)
    assert QPolicy.load(path).base is not None and QPolicy.load(path).min_visits == 2
    with pytest.raises(ValueError, match="base 'magic' unknown"):
        QPolicy(meta={"base": "magic"})


def test_a_confident_table_overrules_its_base_only_on_consistent_returns(tmp_path):
    key = state_key(obs_with("push", miss=0.9), RETRY)
    policy = QPolicy(meta={"base": "rule", "min_visits": 2, "confidence": 1.0})
    for action, ret in [(RETRY, -0.5), (RETRY, -0.5), (STOP, 1.0), (STOP, -1.0)]:  # one episode each
        policy.update([(key, action, ret)], gamma=1.0)
    assert policy.q[key][STOP] == pytest.approx(0.0) and policy.m2[key][STOP] == pytest.approx(2.0)
    # stop's mean beats retry's by 0.5, but one standard error of the difference is 1.0: the rule stands
    assert policy.best(key, RETRY) == RETRY and QPolicy(policy.q, policy.n, {"base": "rule"}).best(key, RETRY) == STOP
    for _ in range(6):
        policy.update([(key, STOP, 0.0)], gamma=1.0)  # the same mean, now with a standard error of 0.19
    assert policy.best(key, RETRY) == STOP
    path = tmp_path / "q.json"
    policy.save(path)
    loaded = QPolicy.load(path)
    assert (
        loaded.confidence == 1.0 and loaded.m2[key] == pytest.approx(policy.m2[key]) and loaded.best(key, RETRY) == STOP
    )
    old = json.loads(path.read_text())
    old["version"] = 1
    path.write_text(json.dumps(old))
    with pytest.raises(ValueError, match="version 1.*train it again"):
        QPolicy.load(path)


def test_confidence_intervals():
    rate = wilson(8, 10)
    assert rate["value"] == 0.8 and 0.4 < rate["low"] < 0.8 < rate["high"] < 1.0
    assert wilson(0, 0)["value"] is None
    mean = bootstrap_mean([1.0, 2.0, 3.0, None, 4.0], seed=0)
    assert mean["value"] == 2.5 and mean["n"] == 4 and 1.0 <= mean["low"] < 2.5 < mean["high"] <= 4.0
    assert bootstrap_mean([2.0, 2.0]) == {"value": 2.0, "low": 2.0, "high": 2.0, "n": 2}
    assert bootstrap_mean([1.0, 5.0], seed=3) == bootstrap_mean([1.0, 5.0], seed=3)


def test_make_policy_names_the_valid_ones():
    with pytest.raises(ValueError, match="open_loop, rule, oracle, learned"):
        make_policy("greedy")
    with pytest.raises(ValueError, match="env"):
        make_policy("oracle")


def test_the_shipped_learned_policy_was_learned_with_the_shipped_monitor():
    import hashlib

    from policies.env import DEFAULT_LEARNED, DEFAULT_MONITOR

    table = QPolicy.load(DEFAULT_LEARNED)
    assert table.q and table.meta["monitor"] == {
        "file": DEFAULT_MONITOR.name,
        "sha256": hashlib.sha256(DEFAULT_MONITOR.read_bytes()).hexdigest(),
    }
    assert learned_with(table, DEFAULT_MONITOR) is True and learned_with(QPolicy(), DEFAULT_MONITOR) is None


def _summary(success: int, false_stops: int, damage: float = 0.3) -> dict:
    return {
        "success": wilson(success, 100),
        "damage": {"value": damage},
        "false_stops": wilson(false_stops, 40),
        "false_stops_on_successes": wilson(false_stops, 40),
    }


@pytest.mark.parametrize(
    "ppo, passes",
    [((68, 0), True), ((66, 0), False), ((70, 1), False)],
    ids=["within-3-points", "4-points-short", "more-false-stops"],
)
def test_the_ppo_goal_is_the_rule_within_3_points_at_no_more_false_stops(ppo, passes):
    from policies.report import goal_checks

    summary = {"open_loop": _summary(46, 0), "rule": _summary(70, 0), "oracle": _summary(73, 0), "ppo": _summary(*ppo)}
    (name, _, met), *_ = [c for c in goal_checks({"summary": summary}) if c[0].startswith("ppo")]
    assert met is passes


def test_the_closed_loop_goals_are_judged_at_their_stated_bounds():
    from policies.report import goal_checks

    def met(rule: int, damage: float) -> dict[str, bool]:  # open loop: 46% success, damage 0.3
        summary = {"open_loop": _summary(46, 0), "rule": _summary(rule, 2, damage), "oracle": _summary(84, 0)}
        return {name: ok for name, _, ok in goal_checks({"summary": summary})}

    assert met(81, 0.15) == {
        "rule success >= open_loop + 35 points": True,
        "rule success within 5 points of oracle": True,
        "rule damage <= 50% of open_loop's": True,
        "rule false stops on successful executions <= 5%": True,
        "moonshot: rule success >= 90%": False,
    }
    assert not any(
        met(80, 0.16)[name] for name in ("rule success >= open_loop + 35 points", "rule damage <= 50% of open_loop's")
    )


def test_a_corrective_retry_moves_a_miss_and_lowers_a_tipping_push():
    plan = {"push_contact_height_m": 0.012}
    moved = correction_for("pick_place", "miss", [0.03, -0.02, -0.004], plan)
    np.testing.assert_allclose(moved, [0.03, -0.02, 0.0], atol=1e-7)  # a top seen 4 mm low is the still's bias
    np.testing.assert_allclose(correction_for("pick_place", "miss", [0.0, 0.01, -0.07], plan), [0.0, 0.01, -0.07])
    np.testing.assert_allclose(correction_for("push", "miss", [0.05, 0.0, 0.03], plan), [0.05, 0.0, 0.0])
    lowered = correction_for("push", "overturn", [0.0, 0.0, 0.0], {"push_contact_height_m": 0.2})
    np.testing.assert_allclose(lowered, [0.0, 0.0, 0.012 - 0.2], atol=1e-7)  # down to the nominal contact
    assert correction_for("push", "overturn", [0.0, 0.0, 0.0], plan) is None  # already low: a plain retry
    assert correction_for("stack_tower", "collision", [0.04, 0.0, 0.0], plan) is None  # a fresh route instead
    assert correction_for("pick_place", "miss", [0.0, 0.0, 0.0], plan) is None  # nothing seen: a fresh look
