"""Closed-loop throughput: simulated seconds per wall second (and per CPU second) on one core, with the
monitor in the loop, per action.

    python benchmarks/closed_loop.py [--monitor CKPT] [--seeds 2] [--actions push pour ...] [--interval 0.5]
                                     [--camera-rate 10]

Each episode runs the recovery env with the open-loop policy (the execution is the nominal one, so every
setting times the same work) in four settings: the twin with the camera only (rgbd, no monitor), with the
microphone too (rgbda, no monitor), and with the monitor in the loop, deciding the paper's way (8 sampled
frames) or incrementally (`EnvConfig.monitor_verdict`). One process, one torch thread, one
BLAS thread: the figure is per core. CPU time is this process's, so other load on the machine does not
count against it. Without --monitor the shipped checkpoint is used, or, if it is missing, an untrained
compact RGB-D-A classifier (its cost is the architecture's, not the weights'). Prints one JSON object.
Goals of the closed loop, per core with the monitor in the loop: >= 3x real time at the 0.5 s interval, >= 2x
at 0.1 s (decisions at camera rate).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

from policies.env import CONTINUE, DEFAULT_MONITOR, BaxterRecoveryEnv  # noqa: E402
from twin.labels import ACTIONS  # noqa: E402

GOALS = {0.1: 2.0, 0.5: 3.0}  # decision interval (s) -> real-time factor


def compact_checkpoint(folder: Path) -> Path:
    """An untrained compact RGB-D-A classifier (the CPU default architecture)."""
    from monitor.architecture import preset
    from monitor.checkpoint import save_checkpoint
    from monitor.features import FeatureConfig
    from monitor.labels import task_labels
    from monitor.model import FinoNet

    labels = task_labels("classify")
    config = preset("compact", "rgbda", len(labels))
    torch.manual_seed(0)
    path = folder / "compact-untrained.pt"
    save_checkpoint(
        path,
        FinoNet(config),
        task="classify",
        labels=labels,
        features=FeatureConfig.from_model(config).to_dict(),
        seed=0,
    )
    return path


def measure(env: BaxterRecoveryEnv, action: str, seeds: list[int]) -> dict:
    sim = wall = cpu = 0.0
    for seed in seeds:
        env.reset(seed=seed, options={"action": action, "intended": "success"})
        w0, c0 = time.perf_counter(), time.process_time()
        while True:
            _, _, terminated, truncated, info = env.step(CONTINUE)
            if terminated or truncated:
                break
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        sim += info["time_s"]
    return {
        "sim_per_wall": round(sim / wall, 2),
        "sim_per_cpu": round(sim / cpu, 2),
        "sim_s_per_episode": round(sim / len(seeds), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--monitor",
        type=Path,
        default=None,
        help="checkpoint (default: the shipped one, else an untrained compact classifier)",
    )
    parser.add_argument("--seeds", type=int, default=2, help="episodes per action and setting")
    parser.add_argument("--actions", nargs="*", default=list(ACTIONS))
    parser.add_argument("--interval", type=float, default=0.5, help="decision interval, s")
    parser.add_argument(
        "--camera-rate",
        type=float,
        default=10.0,
        help="head-camera frame rate, Hz (rendering is most of the cost; the monitor samples 8 frames)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.seeds))
    with tempfile.TemporaryDirectory() as tmp:
        monitor = args.monitor or (DEFAULT_MONITOR if DEFAULT_MONITOR.is_file() else compact_checkpoint(Path(tmp)))
        common = {"decision_interval_s": args.interval, "camera_rate_hz": args.camera_rate}
        settings = {
            "camera": BaxterRecoveryEnv(sensors="rgbd", **common),
            "camera+microphone": BaxterRecoveryEnv(sensors="rgbda", **common),
            "camera+microphone+monitor": BaxterRecoveryEnv(monitor=str(monitor), **common),
            "camera+microphone+monitor (incremental)": BaxterRecoveryEnv(
                monitor=str(monitor), monitor_verdict="incremental", **common
            ),
        }
        for (
            env
        ) in settings.values():  # first-use costs (librosa's lazy import, torch's first passes) are not throughput
            env.reset(seed=10_000)
            for _ in range(3):
                env.step(CONTINUE)
        results = {name: {a: measure(env, a, seeds) for a in args.actions} for name, env in settings.items()}
        for env in settings.values():
            env.close()
    overall = {}
    for verdict, name in (
        (v, "camera+microphone+monitor" + s) for v, s in (("sampled", ""), ("incremental", " (incremental)"))
    ):
        runs = results[name]
        total_sim = sum(r["sim_s_per_episode"] for r in runs.values())
        overall[verdict] = {
            key: round(total_sim / sum(r["sim_s_per_episode"] / r[key] for r in runs.values()), 2)
            for key in ("sim_per_wall", "sim_per_cpu")
        }
    goal = GOALS.get(args.interval)
    print(
        json.dumps(
            {
                "benchmark": "closed_loop_throughput",
                "monitor": str(args.monitor or ("shipped" if DEFAULT_MONITOR.is_file() else "untrained compact rgbda")),
                "decision_interval_s": args.interval,
                "camera_rate_hz": args.camera_rate,
                "seeds": args.seeds,
                "per_setting": results,
                "with_monitor_overall": overall,
                "goal_real_time_factor": goal,
                "goal_met_cpu": None if goal is None else {v: o["sim_per_cpu"] >= goal for v, o in overall.items()},
                "load_average_1min": round(os.getloadavg()[0], 2),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
