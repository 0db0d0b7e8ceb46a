"""Batch generation of a twin data set: a seeded plan of episode requests, run by parallel workers, stored
in the native format, resumable.

The plan is a function of (mix, actions, seed) alone, and the plan for N + M episodes starts with the
plan for N: request i asks for one (action, intended outcome) pair and has the episode seed
`seed * 1_000_000 + i`, so its id (`episode_id`) is fixed. A run makes the planned ids the data set
does not hold yet, so re-running the same command resumes: finished episodes are kept, missing or
damaged ones are made, nothing is duplicated, and asking for more episodes extends the set.

Workers (processes on this machine, or Ray tasks on a cluster) record and encode an episode and send
back the file's bytes; only this process writes files and the manifest, so a data set has a single
writer (it holds a lock on the folder) and a killed worker leaves nothing behind. Ctrl-C stops
submitting, cancels what has not started, keeps what finished, and returns the summary. An episode
whose recording fails (e.g. a physics blow-up) is reported and counted, not fatal.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin import pool
from twin.dataset import Dataset, PackedEpisode, pack_episode
from twin.domain import load_domain_config
from twin.episode import episode_id
from twin.export import export_failure
from twin.labels import ACTIONS, TABLE_II, check_action, possible_labels
from twin.recording import EpisodeConfig, record_episode

MIXES = ("paper", "balanced")
BACKENDS = ("process", "ray")
FORMATS = ("native", "failure")
SEED_STRIDE = 1_000_000
"""Episode seeds of a run are `seed * SEED_STRIDE + index`: a plan holds at most this many requests."""
FAILURE_EXPORT_DIR = "failure"
"""Where `--format failure` puts the FAILURE-layout export, inside the native data set folder."""


@dataclass
class GenerateConfig:
    out: Path
    """Data set folder (created if missing; an existing data set is resumed)."""
    episodes: int = 100
    """Episodes the plan asks for (a resumed run makes only those the folder lacks)."""
    mix: str = "paper"
    """`paper`: Table II's proportions over (action, label); `balanced`: every (action, label) pair of Table II
    equally."""
    actions: tuple[str, ...] = ACTIONS
    """Actions to draw from (the mix is restricted to them)."""
    seed: int = 0
    """Seed of the plan; request i gets episode seed `seed * 1_000_000 + i`."""
    workers: int | None = None
    """Parallel workers; None = os.cpu_count()."""
    backend: str = "process"
    """`process`: a local process pool; `ray`: Ray tasks (a local Ray instance, or the cluster at $RAY_ADDRESS)."""
    format: str = "native"
    """`native` only, or `failure`: also export the FAILURE layout to `<out>/failure`."""
    domain: Path | None = None
    """JSON/TOML file overriding ranges of the domain randomisation (twin.domain.DomainConfig)."""
    camera_size: int | None = None
    """Stored frame size, px (square, of the FINO-Net crop); None = the sensors' default."""
    progress: bool = True
    """Show a progress bar on stderr."""


@dataclass(frozen=True)
class Request:
    """One planned episode."""

    index: int
    action: str
    intended: str
    """The outcome asked for: `success` or one of the action's failure types in Table II."""
    seed: int
    id: str


# -- the plan ----------------------------------------------------------------------------------------


def mix_weights(mix: str, actions: tuple[str, ...] = ACTIONS) -> dict[tuple[str, str], float]:
    """Share of each (action, label) pair in a mix, over the selected actions (sums to 1)."""
    if mix not in MIXES:
        raise ValueError(f"unknown mix {mix!r}; choose one of {', '.join(MIXES)}")
    if not actions:
        raise ValueError("no action selected")
    pairs = [(a, label) for a in dict.fromkeys(check_action(a) for a in actions) for label in possible_labels(a)]
    raw = np.array([TABLE_II[a][label] if mix == "paper" else 1.0 for a, label in pairs], float)
    return dict(zip(pairs, (raw / raw.sum()).tolist()))


def plan(episodes: int, mix: str = "paper", actions: tuple[str, ...] = ACTIONS, seed: int = 0) -> list[Request]:
    """The first `episodes` requests of the plan for (mix, actions, seed).

    Request i goes to the pair furthest behind its share after i + 1 requests, so every prefix of the
    plan holds each pair's share to within one episode; the seed orders the pairs for ties.
    """
    if not 0 <= episodes <= SEED_STRIDE:
        raise ValueError(f"episodes must be between 0 and {SEED_STRIDE}, got {episodes}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    weights = mix_weights(mix, actions)
    pairs, shares = list(weights), np.array(list(weights.values()))
    tie_rank = np.random.default_rng(seed).permutation(len(pairs))
    counts = np.zeros(len(pairs))
    requests = []
    for i in range(episodes):
        deficit = shares * (i + 1) - counts
        k = max(range(len(pairs)), key=lambda j: (round(deficit[j], 9), -tie_rank[j]))
        counts[k] += 1
        action, intended = pairs[k]
        episode_seed = seed * SEED_STRIDE + i
        requests.append(Request(i, action, intended, episode_seed, episode_id(action, episode_seed, intended)))
    return requests


# -- workers -------------------------------------------------------------------------------------------


@dataclass
class EpisodeFailure:
    """A request whose recording raised (what the worker sends back instead of an episode)."""

    id: str
    error: str
    traceback: str = field(repr=False, default="")


def make_episode(request: Request, config) -> PackedEpisode | EpisodeFailure:
    """Record one requested episode and encode its file (runs in a worker)."""
    try:
        episode = record_episode(request.action, request.seed, request.intended, config, request.id)
        pool.fault_point(request.id)  # a test may kill the worker here, between recording and sending back
        return pack_episode(episode)
    except Exception as exc:  # one bad episode (PhysicsError, an unreachable pose...) must not end the run
        return EpisodeFailure(request.id, f"{type(exc).__name__}: {exc}", traceback.format_exc())


def make_backend(name: str, workers: int) -> pool.Backend:
    """The pool backend that records episodes: `submit(request, config)` runs `make_episode`."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    return pool.make_backend(name, workers, make_episode)


# -- a run ---------------------------------------------------------------------------------------------


def episode_config(cfg: GenerateConfig):
    """The EpisodeConfig a run records with (domain file and camera size applied)."""
    config = EpisodeConfig()
    if cfg.domain is not None:
        config.domain = load_domain_config(cfg.domain)
    if cfg.camera_size is not None:
        if cfg.camera_size < 8:
            raise ValueError(f"camera size must be at least 8 px, got {cfg.camera_size}")
        camera = dataclasses.replace(config.sensors.camera, size=(cfg.camera_size, cfg.camera_size))
        config.sensors = dataclasses.replace(config.sensors, camera=camera)
    return config


def generation_settings(cfg: GenerateConfig, config) -> dict:
    """What decides a data set's content (stored in dataset.json; a resumed run must match it)."""
    return {
        "mix": cfg.mix,
        "actions": list(cfg.actions),
        "seed": cfg.seed,
        "camera_size": list(config.sensors.camera.size),
        "domain": dataclasses.asdict(config.domain),
    }


def check_config(cfg: GenerateConfig) -> None:
    for name, value, allowed in (
        ("mix", cfg.mix, MIXES),
        ("backend", cfg.backend, BACKENDS),
        ("format", cfg.format, FORMATS),
    ):
        if value not in allowed:
            raise ValueError(f"unknown {name} {value!r}; choose one of {', '.join(allowed)}")
    for action in cfg.actions:
        check_action(action)
    if cfg.workers is not None and cfg.workers < 1:
        raise ValueError(f"workers must be >= 1, got {cfg.workers}")


def generate(cfg: GenerateConfig) -> dict:
    """Make the planned episodes the data set at `cfg.out` lacks; returns the run's summary:
    out, episodes (in the data set after the run), new (made by this run), planned, counts
    ({"action/label": n} over the data set), agreement ({intended: {label: n}} over the data set),
    errors ([{id, error}] of requests whose recording raised), damaged (ids whose file was missing or
    corrupt, dropped from the manifest and made again if planned), interrupted, backend, workers,
    failure_export (with format "failure"), seconds."""
    start = time.perf_counter()
    check_config(cfg)
    if cfg.backend == "ray":
        pool.check_ray_address()  # before the folder is made: an unreachable cluster leaves nothing behind
    requests = plan(cfg.episodes, cfg.mix, tuple(cfg.actions), cfg.seed)
    config = episode_config(cfg)
    settings = generation_settings(cfg, config)
    Dataset(cfg.out, create=True, settings=settings).check_settings(settings)
    workers = cfg.workers or os.cpu_count() or 1
    with Dataset(cfg.out).lock():
        dataset = Dataset(cfg.out)  # read under the lock: what the last writer left
        dataset.remove_stale_temporaries()
        damaged = dataset.drop_damaged()
        for problem in damaged.values():
            print(f"{problem}: dropped from the manifest (made again when planned)", file=sys.stderr)
        todo = [r for r in requests if r.id not in dataset.entries]
        new, errors, interrupted = _run(
            todo, config, dataset, cfg.backend, min(workers, max(1, len(todo))), cfg.progress
        )
    summary = {
        "out": str(cfg.out),
        "episodes": len(dataset.entries),
        "new": len(new),
        "planned": len(requests),
        "counts": dataset.counts(),
        "agreement": dataset.agreement(),
        "errors": errors,
        "damaged": sorted(damaged),
        "interrupted": interrupted,
        "backend": cfg.backend,
        "workers": workers,
    }
    if cfg.format == "failure" and not interrupted:
        summary["failure_export"] = export_failure(cfg.out, Path(cfg.out) / FAILURE_EXPORT_DIR)["out"]
    summary["seconds"] = round(time.perf_counter() - start, 3)
    return summary


def _run(
    todo: list[Request], config, dataset: Dataset, backend_name: str, workers: int, progress: bool
) -> tuple[list[str], list[dict], bool]:
    """Run the requests on a backend; store each episode as it arrives. Returns (new ids, errors, interrupted)."""
    from tqdm import tqdm

    new, errors = [], []
    if not todo:
        return new, errors, False
    bar = tqdm(total=len(todo), desc="episodes", unit="ep", file=sys.stderr, disable=not progress, dynamic_ncols=True)

    def store(done: pool.Done[Request]) -> None:
        """Store a finished request's episode or error."""
        result = done.result
        if done.broken:
            result = EpisodeFailure(done.job.id, f"a worker died while this episode ran ({done.error})")
        elif done.error is not None:
            raise done.error
        if isinstance(result, EpisodeFailure):
            errors.append({"id": result.id, "error": result.error})
            bar.write(f"episode {result.id} failed: {result.error}", file=sys.stderr)
        else:
            dataset.write(result)
            new.append(done.job.id)
        bar.update(1)
        bar.set_postfix(failed=len(errors), refresh=False)

    try:
        with pool.Pool(lambda: make_backend(backend_name, workers)) as runs:
            for done in runs.run(todo, lambda request: (request, config)):
                store(done)
            if runs.interrupted:
                bar.write(f"interrupted: kept {len(new)} new episode(s); {runs.lost} in flight lost", file=sys.stderr)
    finally:
        bar.close()
    return new, errors, runs.interrupted
