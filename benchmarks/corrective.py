"""What does a corrective retry recover that a plain retry does not? Misses, retried once.

    python benchmarks/corrective.py [--seeds 10] [--persist 1.0 0.25] [--workers 2] [--json]

For each action that can miss (push, pick_place, put_in_container, stack_tower), `--seeds` episodes are asked
for a miss; at every `--persist` (the probability that the fault is there again on the retry:
`EnvConfig.fault_persist_prob`), each episode is run three times from the same seed, retried once the oracle
sees the miss (so detection is perfect, and only the retry differs): a plain retry (a fresh perception), a
corrective retry by what the head camera saw (`look()["offset"]`, as `CorrectiveRule` corrects), and one by
where the object really stood (the oracle's `true_offset`). Prints the task success of each, and how far the
camera's offset lies from the true one (mm). The ground truth is PyBullet's; the camera's path reads none.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np

ACTIONS = ("push", "pick_place", "put_in_container", "stack_tower")
MODES = ("plain", "camera", "truth")


def episode(job: tuple[str, int, float, str]) -> dict:
    from policies.baselines import correction_for
    from policies.env import CONTINUE, RETRY, BaxterRecoveryEnv
    from policies.env_config import env_action

    action, seed, persist, mode = job
    env = BaxterRecoveryEnv(corrective=True, sensors="rgbd", fault_persist_prob=persist, max_retries=1)
    try:
        env.reset(seed=seed, options={"action": action, "intended": "miss"})
        error_mm, retried, info = None, False, {}
        while "episode" not in info:
            decision, correction = CONTINUE, None
            evidence = env.peek()
            if not retried and evidence["missed"] and evidence["can_retry"]:
                view, retried = env.look(), True
                truth = np.asarray(evidence["true_offset"])
                if view["seen"] is not None:
                    error_mm = 1000 * float(np.hypot(*(np.asarray(view["offset"][:2]) - truth[:2])))
                offset = {"plain": None, "camera": view["offset"], "truth": truth}[mode]
                decision = RETRY
                correction = None if offset is None else correction_for(action, "miss", offset, view["plan"])
            *_, info = env.step(env_action(decision, correction, corrective=True))
        return {
            "action": action,
            "seed": seed,
            "persist": persist,
            "mode": mode,
            "retried": retried,
            "success": bool(info["success"]),
            "offset_error_mm": error_mm,
            "cause": info["episode"][0]["cause"],
        }
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10, help="miss episodes per action")
    parser.add_argument("--persist", type=float, nargs="+", default=[1.0, 0.25])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true", help="one JSON object, not a table")
    args = parser.parse_args()
    jobs = [(a, s, p, m) for p in args.persist for a in ACTIONS for s in range(args.seeds) for m in MODES]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(episode, jobs))
    table = []
    for persist in args.persist:
        for action in (*ACTIONS, "all"):
            chosen = [r for r in rows if r["persist"] == persist and action in ("all", r["action"])]
            retried = [r for r in chosen if r["mode"] == "plain" and r["retried"]]
            cells = {m: sum(r["success"] for r in chosen if r["mode"] == m) for m in MODES}
            errors = [
                r["offset_error_mm"] for r in chosen if r["mode"] == "camera" and r["offset_error_mm"] is not None
            ]
            table.append(
                {"persist": persist, "action": action, "episodes": len(chosen) // len(MODES), "retried": len(retried)}
                | cells
                | {"offset_error_mm_median": round(float(np.median(errors)), 1) if errors else None}
            )
    if args.json:
        print(json.dumps({"benchmark": "corrective", "rows": table, "episodes": rows}))
        return
    print("| persist | action | episodes | retried | plain | camera | truth | camera offset error, median (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in table:
        print(
            f"| {r['persist']:g} | {r['action']} | {r['episodes']} | {r['retried']} | {r['plain']} | {r['camera']} | "
            f"{r['truth']} | {r['offset_error_mm_median']} |"
        )


if __name__ == "__main__":
    main()
