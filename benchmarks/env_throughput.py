"""Recovery env throughput: decisions per second per core, the monitor in the loop, in gymnasium vector envs.

    python benchmarks/env_throughput.py [--decisions 40] [--workers 1 2] [--modes state sensors] [--interval 0.5]

Each setting runs `fino_twin/BaxterRecovery-v0` (the shipped monitor watching, the paper mix, the open-loop
action every decision, episodes reset as they end) in a gymnasium `AsyncVectorEnv` of `workers` env
processes, each with one torch and one BLAS thread, for `--decisions` decisions per env after one warm-up
reset. Prints one JSON object: per observation mode and worker count the decisions, the wall seconds,
decisions per second, per second per core (divided by the workers, at most the machine's cores) and the
simulated seconds per wall second per core; with `cpu_reference_s`, the reference workload's seconds
before and after. Goal of the RL loop: >= 16 decisions per second per core in the state mode at a 0.5 s
decision interval. Where the time goes within an episode: `benchmarks/closed_loop.py`.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from reference import DEFAULT as REFERENCE  # noqa: E402
from reference import cpu_reference_s  # noqa: E402

import policies.env  # noqa: E402,F401  (registers the env ids)
from policies.env_config import CONTINUE, DEFAULT_MONITOR  # noqa: E402

GOAL = 16.0


def _make(mode: str, interval: float):
    def make():
        return gym.make(
            "fino_twin/BaxterRecovery-v0", monitor=str(DEFAULT_MONITOR), obs_mode=mode, decision_interval_s=interval
        )

    return make


def measure(mode: str, workers: int, decisions: int, interval: float, seed: int) -> dict:
    envs = gym.vector.AsyncVectorEnv([_make(mode, interval) for _ in range(workers)])
    try:
        envs.reset(seed=seed)
        actions = np.full(workers, CONTINUE)
        started = time.perf_counter()
        for _ in range(decisions):
            envs.step(actions)
        wall = time.perf_counter() - started
    finally:
        envs.close()
    total = decisions * workers
    cores = min(workers, os.cpu_count() or 1)
    return {
        "mode": mode,
        "workers": workers,
        "decisions": total,
        "wall_s": round(wall, 2),
        "decisions_per_s": round(total / wall, 2),
        "decisions_per_s_per_core": round(total / wall / cores, 2),
        "sim_s_per_wall_s_per_core": round(total * interval / wall / cores, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--decisions", type=int, default=40, help="decisions per env and setting")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="vector env worker counts")
    parser.add_argument("--modes", nargs="+", choices=("state", "sensors"), default=["state", "sensors"])
    parser.add_argument("--interval", type=float, default=0.5, help="decision interval, s of simulated time")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reference", type=Path, default=REFERENCE)
    args = parser.parse_args()
    if args.decisions < 1 or any(w < 1 for w in args.workers):
        parser.error("--decisions and every --workers must be >= 1")
    if not DEFAULT_MONITOR.is_file():
        parser.error(f"the shipped monitor {DEFAULT_MONITOR} is missing")
    reference = [cpu_reference_s(args.reference)]
    runs = [measure(m, w, args.decisions, args.interval, args.seed) for m in args.modes for w in args.workers]
    reference.append(cpu_reference_s(args.reference))
    state = [r["decisions_per_s_per_core"] for r in runs if r["mode"] == "state"]
    print(
        json.dumps(
            {
                "interval_s": args.interval,
                "runs": runs,
                "goal_decisions_per_s_per_core": GOAL,
                "goal_met": bool(state) and args.interval == 0.5 and min(state) >= GOAL,
                "cpu_reference_s": reference,
            }
        )
    )


if __name__ == "__main__":
    main()
