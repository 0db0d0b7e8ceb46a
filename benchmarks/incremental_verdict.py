"""The monitor's two decisions side by side in the loop: the paper's (8 sampled frames) and the incremental one.

    python benchmarks/incremental_verdict.py [--episodes 40] [--interval 0.1] [--seed 7] [--workers 2] [--json]

Runs `--episodes` paper-mix episodes with the shipped monitor in the loop, the open-loop policy and one torch
thread per process, deciding every `--interval` s; at every decision it asks the streaming monitor for both
verdicts (`StreamingMonitor.predict` and `.predict_incremental`) and times each. Prints, for each: the
decision's latency (median, ms), its accuracy at the end of the execution against the oracle's label (the
paper's evaluation), its accuracy over every decision against the label so far (a failure counts from its
onset on), its detection rate (p(failure) >= 0.5 by the end, over the failed executions) and its false alarms
(ever p(failure) >= 0.5 in a successful one); and how often the two agree.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

VERDICTS = ("sampled", "incremental")


def episode(job: tuple[int, dict, float]) -> dict:
    import torch

    from policies.env import CONTINUE, DEFAULT_MONITOR, BaxterRecoveryEnv

    torch.set_num_threads(1)
    seed, options, interval = job
    env = BaxterRecoveryEnv(monitor=str(DEFAULT_MONITOR), decision_interval_s=interval, monitor_verdict="incremental")
    try:
        env.reset(seed=seed, options=options)
        stream, decisions, info = env.monitor.stream, [], {}
        while "episode" not in info:
            *_, info = env.step(CONTINUE)
            row = {"t": info["time_s"]}
            for verdict in VERDICTS:
                start = time.perf_counter()
                try:
                    p = stream.predict() if verdict == "sampled" else stream.predict_incremental()
                except ValueError:  # no visible frame yet
                    p = None
                row[verdict] = {"ms": 1000 * (time.perf_counter() - start), "p": p}
            decisions.append(row)
        (action,) = info["episode"]
        return {"seed": seed, "label": action["label"], "onset_s": action["onset_s"], "decisions": decisions}
    finally:
        env.close()


def figures(episodes: list[dict]) -> dict:
    out = {}
    for verdict in VERDICTS:
        ms, final, so_far, detected, false_alarm = [], [], [], [], []
        for e in episodes:
            rows = [d for d in e["decisions"] if d[verdict]["p"] is not None]
            if not rows:
                continue
            ms += [d[verdict]["ms"] for d in rows]
            argmax = [max(d[verdict]["p"], key=d[verdict]["p"].get) for d in rows]
            final.append(argmax[-1] == e["label"])
            for d, guess in zip(rows, argmax):
                failed = e["onset_s"] is not None and d["t"] >= e["onset_s"]
                so_far.append(guess == (e["label"] if failed else "success"))
            alarms = [1.0 - d[verdict]["p"]["success"] >= 0.5 for d in rows]
            (detected if e["label"] != "success" else false_alarm).append(any(alarms))
        out[verdict] = {
            "latency_ms_median": round(float(np.median(ms)), 2),
            "accuracy_at_end": round(float(np.mean(final)), 3),
            "accuracy_so_far": round(float(np.mean(so_far)), 3),
            "detected": round(float(np.mean(detected)), 3) if detected else None,
            "false_alarms": round(float(np.mean(false_alarm)), 3) if false_alarm else None,
        }
    both = [d for e in episodes for d in e["decisions"] if all(d[v]["p"] is not None for v in VERDICTS)]
    agree = [
        max(d["sampled"]["p"], key=d["sampled"]["p"].get) == max(d["incremental"]["p"], key=d["incremental"]["p"].get)
        for d in both
    ]
    gap = [abs(d["sampled"]["p"]["success"] - d["incremental"]["p"]["success"]) for d in both]
    out["agreement"] = {
        "same_class": round(float(np.mean(agree)), 3),
        "p_success_gap_median": round(float(np.median(gap)), 3),
    }
    out["executions"] = {"total": len(episodes), "failed": sum(e["label"] != "success" for e in episodes)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--interval", type=float, default=0.1, help="decision interval, s")
    parser.add_argument("--seed", type=int, default=7, help="the episodes `recover --seed` would run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true", help="also every episode's decisions")
    args = parser.parse_args()
    from policies.rollout import episode_options  # the episodes `recover --seed` runs

    jobs = [(s, options, args.interval) for s, options in episode_options(args.episodes, "paper", "mix", args.seed)]
    with ProcessPoolExecutor(args.workers) as pool:
        episodes = list(pool.map(episode, jobs))
    result = {"benchmark": "incremental_verdict", "interval_s": args.interval, "seed": args.seed} | figures(episodes)
    if args.json:
        result["episodes"] = episodes
    print(json.dumps(result, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
