"""Data-set generation throughput and where its time goes.

    python benchmarks/generate.py [--episodes 100] [--workers 2 1] [--profile-episodes 10] [--seed 0]

Prints one JSON object:
- `throughput`: per worker count, `fino-twin generate` of the paper mix with all sensors at their
  default settings (the whole run: pool start-up, recording, encoding, storing): wall seconds,
  episodes per minute and episodes per core-minute (per minute / workers), and the minutes that
  1000 episodes would take at that rate. The default 100 episodes hold the paper mix's action shares
  and make the pool's start-up and its last, lone episodes a small part of the run. The machine's speed
  drifts within an hour (docs/experiments.md), so compare only figures from runs made back to back.
- `split`: one process recording the first episodes of the same plan, with the wall time divided
  between physics (`World.step`, less the microphone's per-tick callback), rendering
  (`HeadCamera.capture`: render + sensor noise), audio (the microphone's per-tick callback and its
  final `read_all` synthesis), encoding (`pack_episode`: npz compression) and the rest (scene
  building, control, IK, the oracle).
- `agreement`: the oracle-agreement matrix (intended x label) of the largest run.
Goal of data generation: 1000 episodes of the paper mix in 10 minutes on a 2-core machine (no less than 1000 in 30).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from twin import audio, camera, dataset, world  # noqa: E402
from twin.generate import GenerateConfig, episode_config, generate, plan  # noqa: E402
from twin.recording import record_episode  # noqa: E402


def throughput(episodes: int, workers: int, seed: int, root: Path) -> dict:
    summary = generate(
        GenerateConfig(out=root / f"w{workers}", episodes=episodes, workers=workers, seed=seed, progress=False)
    )
    made, wall = summary["new"], summary["seconds"]
    per_minute = made / wall * 60
    return {
        "workers": workers,
        "episodes": made,
        "errors": len(summary["errors"]),
        "wall_s": round(wall, 1),
        "episodes_per_minute": round(per_minute, 2),
        "episodes_per_core_minute": round(per_minute / workers, 2),
        "minutes_for_1000": round(1000 / per_minute, 1),
        "agreement": summary["agreement"],
    }


@contextmanager
def timed(owner, name: str, totals: dict[str, float]):
    """Accumulate the wall time of every call of `owner.name` into totals[name]."""
    original = getattr(owner, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - start

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, original)


def split(episodes: int, seed: int) -> dict:
    config = episode_config(GenerateConfig(out=Path(".")))
    totals: dict[str, float] = defaultdict(float)
    wall, sim, recorded, errors = 0.0, 0.0, 0, []
    with (
        timed(world.World, "step", totals),
        timed(camera.HeadCamera, "capture", totals),
        timed(audio.Microphone, "_on_step", totals),
        timed(audio.Microphone, "read_all", totals),
        timed(dataset, "pack_episode", totals),
    ):
        for request in plan(episodes, seed=seed):
            before, start = dict(totals), time.perf_counter()
            try:
                episode = record_episode(request.action, request.seed, request.intended, config, request.id)
            except Exception as exc:  # as in generate: reported, counted, left out of the split
                errors.append(f"{request.id}: {type(exc).__name__}")
                totals.clear()
                totals.update(before)
                continue
            dataset.pack_episode(episode)
            wall += time.perf_counter() - start
            sim += episode.duration_s
            recorded += 1
    parts = {
        "physics": totals["step"] - totals["_on_step"],
        "rendering": totals["capture"],
        "audio": totals["_on_step"] + totals["read_all"],
        "encoding": totals["pack_episode"],
    }
    parts["other"] = wall - sum(parts.values())
    return {
        "episodes": recorded,
        "errors": errors,
        "wall_s_per_episode": round(wall / recorded, 3),
        "sim_s_per_episode": round(sim / recorded, 2),
        "seconds_per_episode": {k: round(v / recorded, 3) for k, v in parts.items()},
        "fraction": {k: round(v / wall, 3) for k, v in parts.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100, help="episodes per throughput run (0: no throughput run)")
    parser.add_argument("--workers", type=int, nargs="+", default=[2, 1], help="worker counts to measure")
    parser.add_argument(
        "--profile-episodes", type=int, default=10, help="episodes of the single-process time split (0: no split)"
    )
    parser.add_argument("--seed", type=int, default=0, help="plan seed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-generate-") as tmp:
        runs = [throughput(args.episodes, k, args.seed, Path(tmp)) for k in args.workers] if args.episodes > 0 else []
    agreement = max(runs, key=lambda r: r["episodes"])["agreement"] if runs else None
    for run in runs:
        del run["agreement"]
    result = {
        "mix": "paper",
        "cpu_count": os.cpu_count(),
        "throughput": runs,
        "split": split(args.profile_episodes, args.seed) if args.profile_episodes > 0 else None,
        "agreement": agreement,
        "goal": "1000 episodes in 10 min on 2 cores (>= 1000 in 30 min)",
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
