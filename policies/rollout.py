"""What every batch of closed-loop episodes shares (evaluation and training alike): the episodes' reset seeds
and options, one env per worker process and configuration, the build check before any episode runs, and the
worker pool they run on."""

from __future__ import annotations

from collections.abc import Callable

from policies.env import BaxterRecoveryEnv
from twin.generate import SEED_STRIDE, plan
from twin.labels import ACTIONS
from twin.pool import Pool, make_backend

_ENVS: dict[str, BaxterRecoveryEnv] = {}  # one env per worker process and configuration: the monitor is loaded once


def episode_options(episodes: int, mix: str, task: str, seed: int) -> list[tuple[int, dict]]:
    """(reset seed, reset options) of each of `episodes` episodes: episode i is reset with seed
    `seed * 1_000_000 + i` and, for one action at a time, follows the generator's plan of (mix, seed), so every
    policy of a comparison meets the very same executions, faults and scenes."""
    seeds = [seed * SEED_STRIDE + i for i in range(episodes)]
    if task == "compound":
        return [(s, {}) for s in seeds]
    actions = ACTIONS if task == "mix" else (task,)
    requests = plan(episodes, mix, actions, seed)
    return [(s, {"action": r.action, "intended": r.intended}) for s, r in zip(seeds, requests)]


def env_for(overrides: dict) -> BaxterRecoveryEnv:
    """This process's env for these EnvConfig overrides (built once; another configuration replaces it)."""
    key = repr(sorted(overrides.items()))
    if key not in _ENVS:
        for env in _ENVS.values():
            env.close()
        _ENVS.clear()
        _ENVS[key] = BaxterRecoveryEnv(**overrides)
    return _ENVS[key]


def check_env_builds(overrides: dict) -> None:
    """Build and close the env once, so that a bad checkpoint or field is refused before any episode runs."""
    BaxterRecoveryEnv(**overrides).close()


def worker_pool(fn: Callable, workers: int, processes: bool, backend: str = "process") -> Pool:
    """A pool running `fn` on `workers` worker processes (spawned, each single-threaded, Ctrl-C left to this
    process: `twin.pool.init_worker`) or Ray tasks (`backend` "ray": a local Ray, or $RAY_ADDRESS's cluster), or
    in this process when not `processes` (and not Ray)."""
    name = backend if processes or backend == "ray" else "inline"
    return Pool(lambda: make_backend(name, workers, fn))
