"""Closed-loop evaluation (`fino-twin recover`): recovery policies run episodes of the recovery env in parallel
processes, and their figures come out with 95% confidence intervals (`policies.stats`).

The episodes of an evaluation are a function of (task, mix, episodes, seed) alone (`policies.rollout.
episode_options`), so every policy of a comparison meets the very same executions, faults and scenes.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from monitor.train import seed_everything
from policies import ENV_IDS
from policies import POLICIES as POLICY_NAMES
from policies.baselines import RuleConfig
from policies.env_config import decision_of, env_action, env_config
from policies.factory import make_policy
from policies.gifs import write_episode_gif
from policies.learned import QPolicy, learned_with
from policies.rollout import check_env_builds, env_for, episode_options, worker_pool
from policies.stats import by_fault, summarise, wilson
from twin.pool import check_ray_address


@dataclass
class EvalConfig:
    """One closed-loop evaluation (`fino-twin recover`)."""

    policies: tuple[str, ...] = ("rule",)
    """Policies to run, each on the same episodes (one of POLICY_NAMES each)."""
    monitor: Path | None = None
    """FINO-Net checkpoint in the loop (None: no monitor; then only open_loop and oracle make sense)."""
    episodes: int = 20
    """Episodes per policy."""
    mix: str = "paper"
    """The generator's mix the faults are drawn from (paper | balanced)."""
    task: str = "mix"
    """The env's task: "mix", an action name, or "compound"."""
    seed: int = 0
    """Episode i is reset with seed `seed * 1_000_000 + i`."""
    workers: int | None = None
    """Parallel processes; None = os.cpu_count()."""
    env_id: str = "fino_twin/BaxterRecovery-v0"
    """A registered id of policies.ENV_IDS."""
    env: dict = field(default_factory=dict)
    """EnvConfig fields to override (e.g. fault_persist_prob, decision_interval_s)."""
    learned: Path | None = None
    """The learned policy's file (for policy "learned")."""
    ppo: Path | None = None
    """The PPO checkpoint (for policy "ppo"; `train-policy --algo ppo`)."""
    rule: dict = field(default_factory=dict)
    """RuleConfig fields to override."""
    gifs: int = 0
    """Episodes per policy (the first ones) saved as GIFs with the monitor's verdict drawn on the frames."""
    out: Path | None = None
    """Report folder (GIFs are written there by the workers)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    backend: str = "process"
    """Where the episodes run: "process" (local worker processes) or "ray" (a local Ray, or $RAY_ADDRESS's)."""

    def check(self) -> None:
        if self.backend not in ("process", "ray"):
            raise ValueError(f"unknown backend {self.backend!r}; choose one of process, ray")
        if self.backend == "ray":
            check_ray_address()  # before the env is built or a report written
        for name in self.policies:
            if name not in POLICY_NAMES:
                raise ValueError(f"unknown policy {name!r}; valid: {', '.join(POLICY_NAMES)}")
        if not self.policies:
            raise ValueError("no policy to evaluate")
        if self.env_id not in ENV_IDS:
            raise ValueError(f"unknown environment id {self.env_id!r}; valid: {', '.join(ENV_IDS)}")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        RuleConfig(**self.rule)  # its thresholds checked before any episode runs, not in every worker
        if "learned" in self.policies and self.learned is None:
            raise ValueError("policy 'learned' needs its file (--learned FILE, written by fino-twin train-policy)")
        if "learned" in self.policies:
            table = QPolicy.load(self.learned)  # a missing or foreign file is named before any episode runs
            if self.monitor is not None and learned_with(table, self.monitor) is False:
                print(
                    f"note: the learned policy {self.learned} was learned with another monitor than {self.monitor} "
                    f"({table.meta['monitor']['file']}); its table may not fit this monitor's verdicts",
                    file=sys.stderr,
                )
        if "ppo" in self.policies:
            if self.ppo is None:
                raise ValueError("policy 'ppo' needs its checkpoint: ppo:FILE (written by train-policy --algo ppo)")
            from policies.env import BaxterRecoveryEnv
            from policies.ppo import check_binding, read_meta

            env = BaxterRecoveryEnv(**self.env_overrides())  # its monitor and spaces, before any episode runs
            check_binding(Path(self.ppo), read_meta(self.ppo), env.config.monitor, env)
            env.close()
        if self.monitor is None and any(p in ("rule", "learned") for p in self.policies):
            raise ValueError("the rule and learned policies act on the monitor's verdict: give a monitor checkpoint")
        if self.gifs and self.out is None:
            raise ValueError("GIFs need a report folder (out)")
        env_config(**self.env_overrides())  # names a bad field or value before any episode runs

    def episode_plan(self) -> list[tuple[int, dict]]:
        """(reset seed, reset options) of each episode (`policies.rollout.episode_options`)."""
        return episode_options(self.episodes, self.mix, self.env_overrides().get("task", "mix"), self.seed)

    def env_overrides(self) -> dict:
        return {
            **ENV_IDS[self.env_id],
            **({"task": self.task} if self.task != "mix" else {}),
            "mix": self.mix,
            "monitor": None if self.monitor is None else str(self.monitor),
            **self.env,
        }


@dataclass(frozen=True)
class Job:
    """One episode under one policy (what a worker gets)."""

    policy: str
    index: int
    seed: int
    options: dict
    env: dict
    learned: str | None
    rule: dict
    gif: str | None
    ppo: str | None = None


# --- one episode --------------------------------------------------------------------------------------------


def run_episode(job: Job) -> dict:
    """Run one episode (in a worker); the record of what happened, or of the error that stopped it."""
    started = time.perf_counter()
    try:
        seed_everything(job.seed)  # random, numpy and torch (cleanrl-style), whatever the policy draws
        env = env_for(job.env)
        env.config.record = job.gif is not None  # only the GIF episodes keep their frames
        policy = make_policy(job.policy, env, rule=RuleConfig(**job.rule), learned_path=job.learned, ppo_path=job.ppo)
        policy.reset(job.seed)
        obs, info = env.reset(seed=job.seed, options=job.options or None)
        total, decisions = 0.0, []
        corrective = env.unwrapped.config.corrective
        while True:
            action = policy.act(obs)
            decision = decision_of(action)
            decisions.append((round(info["time_s"], 3), decision, round(1.0 - float(obs["probs"][0]), 4)))
            if not isinstance(action, dict):  # a policy without corrections, in the corrective env: plain retries
                action = env_action(decision, corrective=corrective)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            if terminated or truncated:
                break
        record = episode_record(job, info, total, decisions, truncated, env.config.damage_cost(info["damage"]))
        if job.gif is not None:
            write_episode_gif(Path(job.gif), env.recording, decisions, title=f"{job.policy} {record['tasks']}")
            record["gif"] = job.gif
    except Exception as exc:  # one broken episode (a physics blow-up) must not end the evaluation
        record = {
            "policy": job.policy,
            "index": job.index,
            "seed": job.seed,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
        }
    record["wall_s"] = round(time.perf_counter() - started, 3)
    return record


def episode_record(job: Job, info: dict, total: float, decisions: list, truncated: bool, damage_cost: float) -> dict:
    """The figures of one finished episode, from the env's final info (`damage_cost`: its damage as the env's reward
    prices it)."""
    actions = info["episode"]
    onsets = [a["onset_s"] for a in actions]
    alarms = [a["first_alarm_s"] for a in actions]
    detection = [alarm - onset for onset, alarm in zip(onsets, alarms) if onset is not None and alarm is not None]
    return {
        "policy": job.policy,
        "index": job.index,
        "seed": job.seed,
        "tasks": "+".join(f"{a['action']}:{a['intended']}" for a in actions),
        "causes": [a["cause"] for a in actions],
        "labels": [a["label"] for a in actions],
        "nominal": all(a["cause"] == "none" for a in actions),
        "success": bool(info["success"]),
        "truncated": bool(truncated),
        "reward": round(total, 6),
        "damage": info["damage"],
        "damage_cost": damage_cost,
        "time_s": round(info["time_s"], 4),
        "retries": int(info["retries"]),
        "intervened": bool(info["stopped"] or info["retries"]),
        "reflex_triggers": len(info["reflex"]) if "reflex" in info else None,
        "corrected_retries": sum(c["corrective"] for c in info["corrections"]) if "corrections" in info else None,
        "failure_onset": any(o is not None for o in onsets),
        "detected": any(o is not None and a is not None for o, a in zip(onsets, alarms)),
        "time_to_detection_s": float(np.mean(detection)) if detection else None,
        "decisions": decisions,
        "actions": actions,  # decisions: (episode time, action, monitor's p(failure))
    }


# --- running -------------------------------------------------------------------------------------------------


def evaluate(cfg: EvalConfig) -> dict:
    """Run every policy of `cfg` on the evaluation's episodes; {"records": {policy: [...]}, "summary": ...}."""
    cfg.check()
    started = time.perf_counter()
    overrides = cfg.env_overrides()
    check_env_builds(overrides)  # a bad checkpoint is refused here, before any episode runs
    episodes = cfg.episode_plan()
    gif_dir = None if cfg.out is None else Path(cfg.out) / "gifs"
    if gif_dir is not None and cfg.gifs:
        gif_dir.mkdir(parents=True, exist_ok=True)
    jobs = [
        Job(
            policy,
            i,
            seed,
            options,
            overrides,
            None if cfg.learned is None else str(cfg.learned),
            cfg.rule,
            str(gif_dir / f"{policy}-{i:04d}.gif") if gif_dir is not None and i < cfg.gifs else None,
            None if cfg.ppo is None else str(cfg.ppo),
        )
        for policy in cfg.policies
        for i, (seed, options) in enumerate(episodes)
    ]
    records = _run_jobs(jobs, cfg.workers or os.cpu_count() or 1, cfg.progress, cfg.backend)
    by_policy = {p: sorted((r for r in records if r["policy"] == p), key=lambda r: r["index"]) for p in cfg.policies}
    summary = {p: summarise(rs, seed=cfg.seed) for p, rs in by_policy.items()}
    if "open_loop" in by_policy:  # the exact count: executions the open loop got right that a policy interrupted
        succeeded = {r["index"] for r in by_policy["open_loop"] if r.get("success")}
        for p, rs in by_policy.items():
            paired = [r for r in rs if "error" not in r and r["index"] in succeeded]
            summary[p]["false_stops_on_successes"] = wilson(sum(r["intervened"] for r in paired), len(paired))
    return {
        "records": by_policy,
        "summary": summary,
        "by_fault": by_fault(by_policy),
        "seconds": round(time.perf_counter() - started, 2),
        "config": _config_json(cfg),
    }


def _run_jobs(jobs: list[Job], workers: int, progress: bool, backend: str = "process") -> list[dict]:
    """Every job's record (in the order they finish); one local worker runs them in this process."""
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", file=sys.stderr, disable=not progress, dynamic_ncols=True)
    out = []
    try:
        with worker_pool(run_episode, min(workers, len(jobs)), workers > 1, backend) as pool:
            for done in pool.run(jobs):
                if done.error is not None:
                    raise done.error
                out.append(done.result)
                bar.update(1)
            if pool.interrupted:
                raise KeyboardInterrupt
        return out
    finally:
        bar.close()


def _config_json(cfg: EvalConfig) -> dict:
    return {
        k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
        for k, v in dataclasses.asdict(cfg).items()
    }
