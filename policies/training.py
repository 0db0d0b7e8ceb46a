"""Learning the recovery policy (`fino-twin train-policy`): every-visit Monte Carlo control of the learned
policy's table (`policies.learned.QPolicy`) on the recovery env with the monitor in the loop, in rounds of
parallel episodes whose returns update the table in episode order (the same seed and workers: the same table).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from monitor.train import seed_everything
from policies.evaluate import EvalConfig
from policies.learned import QPolicy, monitor_record
from policies.rollout import check_env_builds, env_for, worker_pool


@dataclass
class TrainPolicyConfig:
    """Learning the recovery policy (`fino-twin train-policy`)."""

    out: Path
    """The policy file to write (JSON)."""
    monitor: Path
    """The monitor checkpoint in the loop (the policy learns its verdicts)."""
    episodes: int = 200
    """Training episodes."""
    mix: str = "paper"
    task: str = "mix"
    seed: int = 1
    """Episode i has reset seed `seed * 1_000_000 + i`: keep it apart from the evaluation's seed."""
    workers: int | None = None
    """Episodes run in parallel; the table is updated after each round of `workers` episodes, in episode order
    (so the same seed and number of workers give the same table)."""
    gamma: float = 0.99
    """Discount per decision."""
    epsilon_start: float = 0.08
    """Exploration rate (a uniformly random action per decision) at the first episode ..."""
    epsilon_end: float = 0.0
    """... falling linearly to this at the last."""
    base: str = "rule"
    """Followed where the table knows too little, and so the behaviour explored around: "rule" (the rule
    policy with its default thresholds) or "none" (continue)."""
    min_visits: int = 3
    """Tries of an action in a state before its learned value may overrule the base."""
    confidence: float = 1.0
    """Standard errors by which an action's mean return must beat the base's action to overrule it (0: plain
    greedy, which overrules a good base on a few lucky returns)."""
    env: dict = field(default_factory=dict)
    """EnvConfig fields to override."""
    progress: bool = True
    backend: str = "process"
    """Where the episodes run: "process" (local worker processes) or "ray" (a local Ray, or $RAY_ADDRESS's)."""


def collect(job) -> dict:
    """One training episode in a worker: its [(state, action, reward)] and whether it succeeded."""
    q, n, m2, meta, epsilon, seed, options, overrides = job
    seed_everything(seed)
    env = env_for(overrides)
    policy = QPolicy(q, n, meta, epsilon=epsilon, seed=seed, m2=m2)
    policy.reset(seed)
    obs, info = env.reset(seed=seed, options=options or None)
    transitions = []
    while True:
        action = policy.act(obs)
        key = policy.state
        obs, reward, terminated, truncated, info = env.step(action)
        transitions.append((key, action, reward))
        if terminated or truncated:
            return {"transitions": transitions, "success": bool(info["success"])}


def train_policy(cfg: TrainPolicyConfig) -> dict:
    """Learn the table on the env with the monitor in the loop (rounds of `workers` episodes, each played with the
    table as it stood at the round's start); write it to `cfg.out`; a summary."""
    started = time.perf_counter()
    seed_everything(cfg.seed)
    # the episodes and env of an evaluation of a policy that acts on the monitor (the table is not written yet)
    ev = EvalConfig(
        policies=("rule",),
        monitor=cfg.monitor,
        episodes=cfg.episodes,
        mix=cfg.mix,
        task=cfg.task,
        seed=cfg.seed,
        workers=cfg.workers,
        env=cfg.env,
        backend=cfg.backend,
    )
    ev.check()  # an unknown backend or an unreachable Ray address named here, before any episode runs
    overrides = ev.env_overrides()
    check_env_builds(overrides)
    episodes = ev.episode_plan()
    workers = max(1, min(cfg.workers or os.cpu_count() or 1, len(episodes)))
    if cfg.min_visits < 1:
        raise ValueError(f"TrainPolicyConfig.min_visits must be >= 1, got {cfg.min_visits}")
    if cfg.confidence < 0:
        raise ValueError(f"TrainPolicyConfig.confidence must be >= 0, got {cfg.confidence}")
    learner = QPolicy(
        meta={"base": cfg.base, "min_visits": cfg.min_visits, "confidence": cfg.confidence}
    )  # an unknown base is named here
    successes = []
    bar = tqdm(total=len(episodes), desc="training", unit="ep", file=sys.stderr, disable=not cfg.progress)
    try:
        with worker_pool(collect, workers, workers > 1, cfg.backend) as pool:
            for start in range(0, len(episodes), workers):
                jobs = []
                for i in range(start, min(start + workers, len(episodes))):
                    fraction = i / max(1, len(episodes) - 1)
                    epsilon = cfg.epsilon_start + fraction * (cfg.epsilon_end - cfg.epsilon_start)
                    seed, options = episodes[i]
                    jobs.append(
                        (i, (learner.q, learner.n, learner.m2, learner.meta, epsilon, seed, options, overrides))
                    )
                results = {}
                for done in pool.run(jobs, lambda job: (job[1],)):
                    if done.error is not None:
                        raise done.error
                    results[done.job[0]] = done.result
                if pool.interrupted:
                    raise KeyboardInterrupt
                for i in sorted(results):  # in episode order: the same table whatever the timing
                    learner.update(results[i]["transitions"], cfg.gamma)
                    successes.append(results[i]["success"])
                bar.update(len(jobs))
                bar.set_postfix(states=len(learner.q), success=f"{np.mean(successes[-50:]):.2f}")
    finally:
        bar.close()
    meta = {k: v for k, v in asdict(cfg).items() if k not in ("progress", "out", "monitor")}
    meta["monitor"] = monitor_record(cfg.monitor)
    meta.update(
        seconds=round(time.perf_counter() - started, 1),
        states=len(learner.q),
        success_while_exploring=float(np.mean(successes)) if successes else None,
    )
    learner.meta = meta
    learner.save(cfg.out)
    return {"out": str(cfg.out), **meta}
