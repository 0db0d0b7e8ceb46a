"""Physics real-time factor per action: simulated seconds per wall second on one core.

    python benchmarks/physics.py [--seeds 5] [--json-only]

Prints one JSON object: per action, the real-time factor of the whole execution (control,
IK and physics; scene building excluded and reported separately) and the nominal success
rate over the seeds. Goals of the physics twin: >= 20 for the rigid-object actions, >= 5 for pour.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from twin.execution import Execution  # noqa: E402
from twin.labels import ACTIONS  # noqa: E402


def measure(action: str, seeds: list[int]) -> dict:
    sim = wall = setup = 0.0
    successes = 0
    for seed in seeds:
        t0 = time.perf_counter()
        execution = Execution(action, seed)
        t1 = time.perf_counter()
        start = execution.world.time_s
        while execution.step():
            pass
        t2 = time.perf_counter()
        successes += execution.result().success
        sim += execution.world.time_s - start
        wall += t2 - t1
        setup += t1 - t0
        execution.close()
    return {
        "real_time_factor": round(sim / wall, 2),
        "sim_s_per_episode": round(sim / len(seeds), 2),
        "wall_s_per_episode": round(wall / len(seeds), 3),
        "setup_s_per_episode": round(setup / len(seeds), 3),
        "nominal_success": f"{successes}/{len(seeds)}",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5, help="episodes per action (seeds 0..N-1)")
    parser.add_argument("--actions", nargs="*", default=list(ACTIONS))
    args = parser.parse_args()
    measure(args.actions[0], [0])  # warm-up: the first episode of a process pays one-off import and cache costs
    results = {action: measure(action, list(range(args.seeds))) for action in args.actions}
    goals = {a: (5.0 if a == "pour" else 20.0) for a in args.actions}
    print(
        json.dumps(
            {
                "benchmark": "physics_real_time_factor",
                "per_action": results,
                "goal_met": {a: results[a]["real_time_factor"] >= goals[a] for a in args.actions},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
