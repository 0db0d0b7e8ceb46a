"""`make_policy`: any recovery policy by name (policies.POLICIES), above the modules that define them."""

from __future__ import annotations

from pathlib import Path

from policies import POLICIES
from policies.baselines import CorrectiveOracle, CorrectiveRule, OpenLoop, Oracle, Policy, Rule, RuleConfig
from policies.learned import QPolicy


def make_policy(
    name: str,
    env=None,
    *,
    rule: RuleConfig | None = None,
    learned_path: str | Path | None = None,
    ppo_path: str | Path | None = None,
) -> Policy:
    """The policy called `name`; the oracle needs the (unwrapped) env it peeks into, `learned` and `ppo` their
    files (and `ppo` the env, whose monitor and spaces its checkpoint must match). In the corrective env
    (`EnvConfig.corrective`) the rule and the oracle are their corrective variants."""
    corrective = env is not None and env.unwrapped.config.corrective
    if name == "open_loop":
        return OpenLoop()
    if name == "rule":
        return CorrectiveRule(env.unwrapped.look, rule) if corrective else Rule(rule)
    if name == "oracle":
        if env is None:
            raise ValueError("the oracle policy needs the env whose evidence it reads")
        if corrective:
            return CorrectiveOracle(env.unwrapped.peek, env.unwrapped.look)
        return Oracle(env.unwrapped.peek)
    if name == "learned":
        if learned_path is None:
            raise ValueError("the learned policy needs its file (fino-twin train-policy writes one)")
        return QPolicy.load(learned_path)
    if name == "ppo":
        if ppo_path is None or env is None:
            raise ValueError("the ppo policy needs its checkpoint (ppo:FILE, written by train-policy --algo ppo)")
        from policies.ppo import PPOPolicy  # stable-baselines3: the [rl] extra

        return PPOPolicy.cached(ppo_path, env.unwrapped)
    raise ValueError(f"unknown policy {name!r}; valid: {', '.join(POLICIES)}")
