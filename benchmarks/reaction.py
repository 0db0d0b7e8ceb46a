"""Reaction headroom: how much of a fault a stop prevents, as a function of how late it comes.

    python benchmarks/reaction.py [--episodes 3] [--delays 0 0.1 0.25 0.5] [--interval 0.05] [--workers 2]

Every failure pair of the paper's Table II (action: overflow, spill, overturn, collision, miss) is run
`--episodes` times (seeds `1000 * k + i`, the same scenes for every delay) open loop, and with the `oracle`
policy, which acts on the simulation's own evidence, reacting `delay` seconds after it first would (it
keeps continuing until then, then takes the action it chose). Decisions every `--interval` s of simulated
time (a multiple of it makes a delay exact), no monitor in the loop.

Prints one JSON object: per fault and per delay (and open loop) the episodes, task successes, the labels
the oracle saw, the mean damage cost (the env's reward weights), spilled fraction, displacement of secondaries
(cm) and peak tilt (deg); and `headroom` at each delay, over the faults: overflows prevented (the share of
open-loop overflows that end otherwise) and the cut in the spilled fraction of spills, the two figures the
real-scale twin's reaction goal bounds (>= 60% and >= 70% at 0.1 s).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter, defaultdict
from dataclasses import dataclass

from tqdm import tqdm

os.environ.setdefault("OMP_NUM_THREADS", "1")

from policies.baselines import Oracle  # noqa: E402
from policies.env import BaxterRecoveryEnv  # noqa: E402
from policies.env_config import CONTINUE  # noqa: E402
from twin.labels import FAILURES, TABLE_II  # noqa: E402
from twin.pool import Pool, make_backend  # noqa: E402

OPEN_LOOP = "open_loop"


class LateOracle(Oracle):
    """The oracle, reacting `delay_s` after it first would: until then it continues, then it takes that action."""

    def __init__(self, peek, delay_s: float, interval_s: float) -> None:
        super().__init__(peek)
        self.wait = round(delay_s / interval_s)
        self.pending: int | None = None
        self.left = 0

    def act(self, obs: dict) -> int:
        if self.pending is None:
            wanted = super().act(obs)
            if wanted == CONTINUE:
                return CONTINUE
            self.pending, self.left = wanted, self.wait
        if self.left > 0:
            self.left -= 1
            return CONTINUE
        action, self.pending = self.pending, None  # taken once; what the oracle wants next waits again
        return action


@dataclass(frozen=True)
class Job:
    action: str
    failure: str
    seed: int
    delay_s: float | None
    """None: open loop."""
    interval_s: float


_ENV: dict[float, BaxterRecoveryEnv] = {}


def run(job: Job) -> dict:
    """One episode in this worker's env; the figures of its outcome, or the error that ended it."""
    try:
        return _episode(job)
    except Exception as exc:  # one broken episode (a physics blow-up) is counted, not fatal
        return {"error": f"{type(exc).__name__}: {exc}"}


def _episode(job: Job) -> dict:
    env = _ENV.get(job.interval_s)
    if env is None:
        env = _ENV[job.interval_s] = BaxterRecoveryEnv(monitor=None, decision_interval_s=job.interval_s)
    policy = None if job.delay_s is None else LateOracle(env.peek, job.delay_s, job.interval_s)
    obs, info = env.reset(seed=job.seed, options={"action": job.action, "intended": job.failure})
    while True:
        action = CONTINUE if policy is None else policy.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    damage = info["damage"]
    return {
        "success": bool(info.get("success", False)),
        "label": info["label"],
        "damage_cost": env.config.damage_cost(damage),
        "spilled_fraction": damage["spilled_fraction"],
        "displacement_cm": damage["displacement_cm"],
        "peak_tilt_deg": damage["peak_tilt_deg"],
    }


def _mean(rows: list[dict], key: str) -> float:
    return round(sum(r[key] for r in rows) / len(rows), 4) if rows else 0.0


def _cell(rows: list[dict]) -> dict:
    errors = sum("error" in r for r in rows)
    rows = [r for r in rows if "error" not in r]
    return {
        "episodes": len(rows),
        "errors": errors,
        "successes": sum(r["success"] for r in rows),
        "labels": dict(sorted(Counter(r["label"] for r in rows).items())),
        **{k: _mean(rows, k) for k in ("damage_cost", "spilled_fraction", "displacement_cm", "peak_tilt_deg")},
    }


def headroom(results: dict[tuple, list[dict]], delays: list[float]) -> dict:
    """Per delay: the share of open-loop overflows that end otherwise, and the cut in the spills' spilled fraction."""
    out = {}
    for delay in delays:
        overflow_open = [
            (r, s)
            for (action, failure, d), rows in results.items()
            if failure == "overflow" and d is None
            for r, s in zip(rows, results[(action, failure, delay)])
            if "error" not in r and "error" not in s
        ]
        prevented = [s["label"] != "overflow" for r, s in overflow_open if r["label"] == "overflow"]
        spills = [
            (r["spilled_fraction"], s["spilled_fraction"])
            for (action, failure, d), rows in results.items()
            if failure == "spill" and d is None
            for r, s in zip(rows, results[(action, failure, delay)])
            if "error" not in r and "error" not in s and r["label"] == "spill"
        ]
        open_spilled = sum(o for o, _ in spills)
        out[str(delay)] = {
            "overflows_prevented": round(sum(prevented) / len(prevented), 3) if prevented else None,
            "open_loop_overflows": len(prevented),
            "spill_fraction_cut": round(1.0 - sum(s for _, s in spills) / open_spilled, 3) if open_spilled else None,
            "open_loop_spills": len(spills),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=3, help="episodes per failure pair")
    parser.add_argument("--delays", type=float, nargs="+", default=[0.0, 0.1, 0.25, 0.5])
    parser.add_argument("--interval", type=float, default=0.05, help="decision interval, s of simulated time")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    if args.episodes < 1 or args.interval <= 0 or any(d < 0 for d in args.delays):
        parser.error("--episodes must be >= 1, --interval > 0 and every delay >= 0")
    pairs = [(a, f) for a, row in TABLE_II.items() for f in row if f in FAILURES]
    jobs = [
        Job(action, failure, 1000 * k + i, delay, args.interval)
        for k, (action, failure) in enumerate(pairs)
        for i in range(args.episodes)
        for delay in [None, *args.delays]
    ]
    started = time.perf_counter()
    results: dict[tuple, list[dict]] = defaultdict(list)
    finished = {}
    backend = "process" if args.workers > 1 else "inline"
    with Pool(lambda: make_backend(backend, args.workers, run)) as pool, tqdm(total=len(jobs), unit="ep") as bar:
        for done in pool.run(jobs):
            if done.error is not None:
                raise done.error
            finished[done.job] = done.result
            bar.update()
    for job in jobs:  # in plan order, so that open loop and each delay line up episode by episode
        results[(job.action, job.failure, job.delay_s)].append(finished[job])
    faults = {
        f"{action}:{failure}": {
            (OPEN_LOOP if delay is None else f"oracle+{delay:g}s"): _cell(results[(action, failure, delay)])
            for delay in [None, *args.delays]
        }
        for action, failure in pairs
    }
    print(
        json.dumps(
            {
                "episodes_per_fault": args.episodes,
                "interval_s": args.interval,
                "faults": faults,
                "headroom": headroom(results, args.delays),
                "wall_s": round(time.perf_counter() - started, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
