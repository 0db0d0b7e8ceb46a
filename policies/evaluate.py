"""Closed-loop evaluation: recovery policies run episodes of the recovery env in parallel processes, and the
figures of issue 5 come out with 95% confidence intervals (Wilson for rates, bootstrap for means).

The episodes of an evaluation are a function of (task, mix, episodes, seed) alone: for one action at a time
they follow the generator's plan (`twin.generate.plan`: every prefix holds the mix's shares to within one
episode), and episode i is reset with seed `seed * 1_000_000 + i`, so every policy of a comparison meets
the very same executions, faults and scenes.

Figures (per policy):
- success: share of episodes whose task succeeded (the oracle's judgement of the final attempt);
- damage: mean damage cost per episode (the env's weights: spilled fraction, displaced and tipped objects,
  objects hit), and each damage term;
- time to detection: failure onset -> the monitor's first confident verdict (failure probability >=
  `detect_threshold`), s, over the episodes that have both (negative: the verdict came first); with the
  share of failures detected at all;
- false stops: share of the nominal executions (no fault injected) that the policy stopped or retried; in a
  comparison with open_loop also the exact figure, over the episodes the open loop got right;
- retries: mean retries per episode; reward: mean return.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import multiprocessing
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from policies import ENV_IDS
from policies import POLICIES as POLICY_NAMES

SEED_STRIDE = 1_000_000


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
    rule: dict = field(default_factory=dict)
    """RuleConfig fields to override."""
    gifs: int = 0
    """Episodes per policy (the first ones) saved as GIFs with the monitor's verdict drawn on the frames."""
    out: Path | None = None
    """Report folder (GIFs are written there by the workers)."""
    progress: bool = True
    """Show a progress bar on stderr."""

    def check(self) -> None:
        from policies.env import env_config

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
        from policies.baselines import RuleConfig

        RuleConfig(**self.rule)  # its thresholds checked before any episode runs, not in every worker
        if "learned" in self.policies and self.learned is None:
            raise ValueError("policy 'learned' needs its file (--learned FILE, written by fino-twin train-policy)")
        if "learned" in self.policies:
            from policies.learned import QPolicy, learned_with

            table = QPolicy.load(self.learned)  # a missing or foreign file is named before any episode runs
            if self.monitor is not None and learned_with(table, self.monitor) is False:
                print(
                    f"note: the learned policy {self.learned} was learned with another monitor than {self.monitor} "
                    f"({table.meta['monitor']['file']}); its table may not fit this monitor's verdicts",
                    file=sys.stderr,
                )
        if self.monitor is None and any(p in ("rule", "learned") for p in self.policies):
            raise ValueError("the rule and learned policies act on the monitor's verdict: give a monitor checkpoint")
        if self.gifs and self.out is None:
            raise ValueError("GIFs need a report folder (out)")
        env_config(**self.env_overrides())  # names a bad field or value before any episode runs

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


# --- the episodes -------------------------------------------------------------------------------------------


def episode_options(cfg: EvalConfig) -> list[tuple[int, dict]]:
    """(reset seed, reset options) of every episode of the evaluation."""
    from twin.generate import plan

    seeds = [cfg.seed * SEED_STRIDE + i for i in range(cfg.episodes)]
    task = cfg.env_overrides().get("task", "mix")
    if task == "compound":
        return [(s, {}) for s in seeds]
    actions = None if task == "mix" else (task,)
    requests = plan(cfg.episodes, cfg.mix, actions or _all_actions(), cfg.seed)
    return [(s, {"action": r.action, "intended": r.intended}) for s, r in zip(seeds, requests)]


def _all_actions() -> tuple[str, ...]:
    from twin.labels import ACTIONS

    return ACTIONS


_ENVS: dict = {}  # one env per worker process and configuration: the monitor is loaded once


def _env_for(overrides: dict):
    from policies.env import BaxterRecoveryEnv

    key = repr(sorted(overrides.items()))
    if key not in _ENVS:
        for env in _ENVS.values():
            env.close()
        _ENVS.clear()
        _ENVS[key] = BaxterRecoveryEnv(**overrides)
    return _ENVS[key]


def run_episode(job: Job) -> dict:
    """Run one episode (in a worker); the record of what happened, or of the error that stopped it."""
    from monitor.train import seed_everything
    from policies.baselines import RuleConfig, make_policy

    started = time.perf_counter()
    try:
        seed_everything(job.seed)  # random, numpy and torch (cleanrl-style), whatever the policy draws
        env = _env_for(job.env)
        env.config.record = job.gif is not None  # only the GIF episodes keep their frames
        policy = make_policy(job.policy, env, rule=RuleConfig(**job.rule), learned_path=job.learned)
        policy.reset(job.seed)
        obs, info = env.reset(seed=job.seed, options=job.options or None)
        total, decisions = 0.0, []
        while True:
            action = int(policy.act(obs))
            decisions.append((round(info["time_s"], 3), action, round(1.0 - float(obs["probs"][0]), 4)))
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            if terminated or truncated:
                break
        record = episode_record(job, info, total, decisions, truncated, env.config.damage_cost(info["damage"]))
        if job.gif is not None:
            from policies.report import write_episode_gif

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
        "failure_onset": any(o is not None for o in onsets),
        "detected": any(o is not None and a is not None for o, a in zip(onsets, alarms)),
        "time_to_detection_s": float(np.mean(detection)) if detection else None,
        "decisions": decisions,
        "actions": actions,  # decisions: (episode time, action, monitor's p(failure))
    }


# --- running -------------------------------------------------------------------------------------------------


def _init_worker() -> None:
    from twin.generate import _init_worker as quiet_single_threaded

    quiet_single_threaded()


def evaluate(cfg: EvalConfig) -> dict:
    """Run every policy of `cfg` on the evaluation's episodes; {"records": {policy: [...]}, "summary": ...}."""
    cfg.check()
    started = time.perf_counter()
    overrides = cfg.env_overrides()
    _check_env_builds(overrides)  # a bad checkpoint is refused here, before any episode runs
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
        )
        for policy in cfg.policies
        for i, (seed, options) in enumerate(episode_options(cfg))
    ]
    records = _run_jobs(jobs, cfg.workers or os.cpu_count() or 1, cfg.progress)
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


def _check_env_builds(overrides: dict) -> None:
    from policies.env import BaxterRecoveryEnv

    BaxterRecoveryEnv(**overrides).close()


def _run_jobs(jobs: list[Job], workers: int, progress: bool) -> list[dict]:
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", file=sys.stderr, disable=not progress, dynamic_ncols=True)
    try:
        if workers == 1:
            out = []
            for job in jobs:
                out.append(run_episode(job))
                bar.update(1)
            return out
        out = []
        with cf.ProcessPoolExecutor(
            min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker
        ) as pool:
            for record in pool.map(run_episode, jobs, chunksize=1):
                out.append(record)
                bar.update(1)
        return out
    finally:
        bar.close()


def _config_json(cfg: EvalConfig) -> dict:
    return {
        k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
        for k, v in dataclasses.asdict(cfg).items()
    }


# --- statistics ----------------------------------------------------------------------------------------------


def wilson(successes: int, n: int, confidence: float = 0.95) -> dict:
    """A rate with its Wilson score interval."""
    if n == 0:
        return {"value": None, "low": None, "high": None, "n": 0}
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return {"value": successes / n, "low": float(ci.low), "high": float(ci.high), "n": n}


def bootstrap_mean(values, seed: int = 0, confidence: float = 0.95, resamples: int = 2000) -> dict:
    """A mean with its percentile bootstrap interval (a single value, or all equal: the value itself)."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return {"value": None, "low": None, "high": None, "n": 0}
    mean = float(x.mean())
    if x.size == 1 or np.ptp(x) == 0:
        return {"value": mean, "low": mean, "high": mean, "n": int(x.size)}
    from scipy.stats import bootstrap

    ci = bootstrap(
        (x,),
        np.mean,
        confidence_level=confidence,
        n_resamples=resamples,
        method="percentile",
        random_state=np.random.default_rng(seed),
    ).confidence_interval
    return {"value": mean, "low": float(ci.low), "high": float(ci.high), "n": int(x.size)}


def summarise(records: list[dict], seed: int = 0) -> dict:
    """The figures of one policy's episodes (records with an error are counted, not used)."""
    ok = [r for r in records if "error" not in r]
    failures = [r for r in ok if r["failure_onset"]]
    nominal = [r for r in ok if r["nominal"]]
    terms = {
        k: bootstrap_mean([r["damage"][k] for r in ok], seed)
        for k in ("spilled_fraction", "displaced", "tipped", "collisions")
    }
    return {
        "episodes": len(ok),
        "errors": len(records) - len(ok),
        "success": wilson(sum(r["success"] for r in ok), len(ok)),
        "damage": bootstrap_mean([r["damage_cost"] for r in ok], seed),
        "damage_terms": terms,
        "time_to_detection_s": bootstrap_mean([r["time_to_detection_s"] for r in ok], seed),
        "detected": wilson(sum(r["detected"] for r in failures), len(failures)),
        "false_stops": wilson(sum(r["intervened"] for r in nominal), len(nominal)),
        "retries": bootstrap_mean([r["retries"] for r in ok], seed),
        "reward": bootstrap_mean([r["reward"] for r in ok], seed),
        "sim_s": bootstrap_mean([r["time_s"] for r in ok], seed),
        "truncated": sum(r["truncated"] for r in ok),
    }


def by_fault(records: dict[str, list[dict]]) -> dict[str, dict[str, dict]]:
    """Task (action:outcome asked for, `+` between the actions of a compound task) -> policy -> episodes, successes
    and mean damage cost: which faults each policy turns into a success. Episodes with an error are left out."""
    table: dict[str, dict[str, dict]] = {}
    for policy, rows in records.items():
        for r in rows:
            if "error" in r:
                continue
            cell = table.setdefault(r["tasks"], {}).setdefault(policy, {"episodes": 0, "successes": 0, "damage": 0.0})
            cell["episodes"] += 1
            cell["successes"] += int(r["success"])
            cell["damage"] += r["damage_cost"]
    for cells in table.values():
        for cell in cells.values():
            cell["damage"] = round(cell["damage"] / cell["episodes"], 4)
    return dict(sorted(table.items()))


def headline(result: dict) -> dict:
    """The one JSON object `recover --json` prints last: per policy the figures (value, low, high)."""

    def brief(stat: dict) -> dict:
        return {k: (None if stat[k] is None else round(stat[k], 4)) for k in ("value", "low", "high")} | {
            "n": stat["n"]
        }

    keys = ("success", "damage", "time_to_detection_s", "detected", "false_stops", "retries", "reward")
    out = {
        p: {k: brief(s[k]) for k in keys} | {"episodes": s["episodes"], "errors": s["errors"]}
        for p, s in result["summary"].items()
    }
    return {"policies": out, "by_fault": result["by_fault"], "seconds": result["seconds"], "config": result["config"]}


def fmt(stat: dict, percent: bool = False, digits: int = 2) -> str:
    """`value [low, high]` of a statistic (percent for rates), or n/a."""
    if stat["value"] is None:
        return "n/a"
    k = 100.0 if percent else 1.0
    unit = "%" if percent else ""
    d = 0 if percent else digits
    if math.isclose(stat["low"], stat["high"]) and math.isclose(stat["low"], stat["value"]):
        return f"{k * stat['value']:.{d}f}{unit}"
    return f"{k * stat['value']:.{d}f}{unit} [{k * stat['low']:.{d}f}, {k * stat['high']:.{d}f}]"
