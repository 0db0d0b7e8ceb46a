"""A soak: long runs of `generate` and `recover`, and the resident memory of their workers as they go.

    python benchmarks/soak.py [--episodes 1000] [--recover-episodes 200] [--workers 2] [--seed 0] [--every 100]

Runs `fino-twin generate` of the paper mix (`--episodes`, into a temporary folder) and then `fino-twin recover
--policy rule` with the shipped monitor (`--recover-episodes`), each in one call, so its workers live through
the whole run. A sampling thread reads every worker process's resident set size (Linux's /proc) and prints a
line every `--every` finished episodes. Prints one JSON object: per run, the samples (episodes done, RSS per worker in
MiB), the growth of each worker's RSS from the first sample to the last (goal: within 10%), the errors
(`generate`'s `errors`: unreachable plans), the wall seconds, and `cpu_reference_s` before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from reference import DEFAULT as REFERENCE  # noqa: E402
from reference import cpu_reference_s  # noqa: E402

from policies.env_config import DEFAULT_MONITOR  # noqa: E402
from policies.evaluate import EvalConfig, evaluate  # noqa: E402
from twin.generate import GenerateConfig, generate  # noqa: E402

PAGE_MIB = os.sysconf("SC_PAGE_SIZE") / 2**20


def descendants(pid: int) -> list[int]:
    """Every live process below `pid` (worker pools, and Ray's workers, spawn below their driver)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def rss_mib(pid: int) -> float | None:
    try:
        return round(int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE_MIB, 1)
    except (OSError, IndexError, ValueError):
        return None


class Sampler(threading.Thread):
    """Every second: how many episodes are done (`count()`); at each multiple of `every`, every worker's RSS."""

    def __init__(self, name: str, count, every: int) -> None:
        super().__init__(daemon=True)
        self.name_, self.count, self.every, self.samples, self.stop = name, count, every, [], threading.Event()

    def sample(self, done: int) -> None:
        workers = {pid: rss_mib(pid) for pid in descendants(os.getpid())}
        workers = {pid: v for pid, v in workers.items() if v is not None and v > 50}  # Python workers, not shells
        self.samples.append({"episodes": done, "rss_mib": workers, "driver_mib": rss_mib(os.getpid())})
        print(f"{self.name_}: {done} episodes, worker RSS MiB {sorted(workers.values())}", file=sys.stderr)

    def run(self) -> None:
        last = 0
        while not self.stop.wait(1.0):
            done = self.count()
            if done // self.every > last // self.every:
                self.sample(done)
            last = done


def growth(samples: list[dict]) -> dict:
    """Per worker seen in the first and the last sample: (last - first) / first."""
    if len(samples) < 2:
        return {}
    first, last = samples[0]["rss_mib"], samples[-1]["rss_mib"]
    return {str(pid): round(last[pid] / first[pid] - 1.0, 3) for pid in first if pid in last}


def soak_generate(episodes: int, workers: int, seed: int, root: Path, every: int) -> dict:
    out = root / "data"
    manifest = out / "manifest.jsonl"

    def count() -> int:
        try:
            return sum(1 for _ in open(manifest))
        except OSError:
            return 0

    sampler = Sampler("generate", count, every)
    sampler.start()
    start = time.perf_counter()
    summary = generate(
        GenerateConfig(out=out, episodes=episodes, mix="paper", seed=seed, workers=workers, progress=False)
    )
    sampler.stop.set()
    sampler.join()
    return {
        "episodes": summary["episodes"],
        "errors": summary["errors"],
        "seconds": round(time.perf_counter() - start, 1),
        "samples": sampler.samples,
        "growth": growth(sampler.samples),
    }


def soak_recover(episodes: int, workers: int, seed: int, every: int) -> dict:
    import policies.evaluate as evaluation

    done = [0]
    bar = evaluation.tqdm

    class Counting(bar):  # the evaluation's progress bar, counted
        def update(self, n=1):
            done[0] += n
            return super().update(n)

    evaluation.tqdm = Counting
    sampler = Sampler("recover", lambda: done[0], every)
    sampler.start()
    start = time.perf_counter()
    try:
        result = evaluate(
            EvalConfig(policies=("rule",), monitor=DEFAULT_MONITOR, episodes=episodes, seed=seed, workers=workers)
        )
    finally:
        evaluation.tqdm = bar
        sampler.stop.set()
        sampler.join()
    errors = [r["error"] for r in result["records"]["rule"] if "error" in r]
    return {
        "episodes": len(result["records"]["rule"]),
        "errors": errors,
        "seconds": round(time.perf_counter() - start, 1),
        "samples": sampler.samples,
        "growth": growth(sampler.samples),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1000, help="paper-mix episodes through generate")
    parser.add_argument("--recover-episodes", type=int, default=200, help="episodes through recover (0: none)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=100, help="episodes between memory samples")
    args = parser.parse_args()
    before = cpu_reference_s(REFERENCE)
    with tempfile.TemporaryDirectory() as tmp:
        result = {"generate": soak_generate(args.episodes, args.workers, args.seed, Path(tmp), args.every)}
    if args.recover_episodes:
        result["recover"] = soak_recover(args.recover_episodes, args.workers, args.seed, args.every)
    result["cpu_reference_s"] = [before, cpu_reference_s(REFERENCE)]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
