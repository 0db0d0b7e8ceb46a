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

import concurrent.futures as cf
import dataclasses
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.dataset import Dataset, PackedEpisode, pack_episode
from twin.labels import ACTIONS, TABLE_II, check_action, possible_labels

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
    from twin.episode import episode_id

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
    from twin.episode import record_episode

    try:
        episode = record_episode(request.action, request.seed, request.intended, config, request.id)
        return pack_episode(episode)
    except Exception as exc:  # one bad episode (PhysicsError, an unreachable pose...) must not end the run
        return EpisodeFailure(request.id, f"{type(exc).__name__}: {exc}", traceback.format_exc())


def _init_worker() -> None:
    """Worker initializer: the workers' chatter (URDF parsers print to stdout) goes to stderr, so the
    parent's stdout holds only its own output; Ctrl-C is the parent's to handle (it ends the workers); one
    BLAS/OpenMP thread per worker (they fill the cores)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.stdout.flush()
    os.dup2(2, 1)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover
        pass


class ProcessBackend:
    """A local pool of worker processes (spawned: no inherited PyBullet or thread state)."""

    def __init__(self, workers: int):
        import multiprocessing

        self.capacity = workers
        """Episodes that can run at once."""
        self.pool = cf.ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker
        )

    def submit(self, request: Request, config) -> cf.Future:
        return self.pool.submit(make_episode, request, config)

    def close(self, abort: bool = False) -> None:
        if not abort:
            self.pool.shutdown(wait=True)
            return
        self.pool.shutdown(wait=False, cancel_futures=True)
        # Episodes in flight are lost either way; end them now rather than wait for them.
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            process.terminate()
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            process.join(5)


class RayBackend:
    """Ray tasks: a local Ray instance with `workers` CPUs, or the running cluster named by $RAY_ADDRESS."""

    def __init__(self, workers: int):
        try:
            import ray
        except ImportError:
            raise ValueError("--backend ray needs Ray: pip install 'fino-twin[ray]' (or pip install ray)") from None
        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            # Local workers must import this checkout's packages even when it is not installed.
            env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
            if os.environ.get("RAY_ADDRESS"):
                ray.init(runtime_env=env, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, runtime_env=env, log_to_driver=False, include_dashboard=False)
        self.capacity = max(1, int(ray.cluster_resources().get("CPU", workers)))
        """Episodes that can run at once: the CPUs of the local instance, or of the whole cluster."""
        self.task = ray.remote(num_cpus=1, max_retries=0)(make_episode)
        self.refs: dict[cf.Future, object] = {}
        """Refs of the tasks not finished yet (a finished one is let go: its episode is in the object store)."""

    def submit(self, request: Request, config) -> cf.Future:
        ref = self.task.remote(request, config)
        future = ref.future()
        self.refs[future] = ref
        future.add_done_callback(lambda f: self.refs.pop(f, None))
        return future

    def close(self, abort: bool = False) -> None:
        if abort:
            for ref in list(self.refs.values()):
                try:
                    self.ray.cancel(ref, force=True)
                except Exception:  # already finished
                    pass
        if self.started:
            self.ray.shutdown()


def make_backend(name: str, workers: int):
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    return ProcessBackend(workers) if name == "process" else RayBackend(workers)


# -- a run ---------------------------------------------------------------------------------------------


def episode_config(cfg: GenerateConfig):
    """The EpisodeConfig a run records with (domain file and camera size applied)."""
    from twin.domain import load_domain_config
    from twin.episode import EpisodeConfig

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
    requests = plan(cfg.episodes, cfg.mix, tuple(cfg.actions), cfg.seed)
    config = episode_config(cfg)
    settings = generation_settings(cfg, config)
    Dataset(cfg.out, create=True, settings=settings).check_settings(settings)
    workers = cfg.workers or os.cpu_count() or 1
    with Dataset(cfg.out).lock():
        dataset = Dataset(cfg.out)  # read under the lock: what the last writer left
        dataset.remove_stale_temporaries()
        damaged = dataset.drop_damaged()
        for episode_id, problem in damaged.items():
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
        from twin.export import export_failure

        summary["failure_export"] = export_failure(cfg.out, Path(cfg.out) / FAILURE_EXPORT_DIR)["out"]
    summary["seconds"] = round(time.perf_counter() - start, 3)
    return summary


class CtrlC:
    """While active, the first Ctrl-C (SIGINT) only sets `pressed`: the run loop stops between two results,
    so no episode is half stored; a second Ctrl-C interrupts at once."""

    def __enter__(self) -> "CtrlC":
        self.pressed, self.previous = False, None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.pressed:
            raise KeyboardInterrupt
        self.pressed = True

    def __exit__(self, *exc) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


def _run(
    todo: list[Request], config, dataset: Dataset, backend_name: str, workers: int, progress: bool
) -> tuple[list[str], list[dict], bool]:
    """Run the requests on a backend; store each episode as it arrives. Returns (new ids, errors, interrupted)."""
    from tqdm import tqdm

    new, errors, interrupted = [], [], False
    if not todo:
        return new, errors, interrupted
    backend = make_backend(backend_name, workers)
    queue = iter(todo)
    in_flight: dict[cf.Future, Request] = {}
    bar = tqdm(total=len(todo), desc="episodes", unit="ep", file=sys.stderr, disable=not progress, dynamic_ncols=True)

    def submit_more() -> None:
        # A short queue: Ctrl-C then has little to cancel, and finished work is stored promptly.
        while len(in_flight) < 2 * backend.capacity:
            request = next(queue, None)
            if request is None:
                return
            in_flight[backend.submit(request, config)] = request

    def store(future: cf.Future) -> bool:
        """Store a finished request's episode or error; False when its worker pool broke."""
        request, broken = in_flight.pop(future), False
        try:
            result = future.result()
        except cf.process.BrokenProcessPool as exc:  # a worker died (segfault, OOM kill): the pool is gone
            result, broken = EpisodeFailure(request.id, f"a worker process died while this episode ran ({exc})"), True
        if isinstance(result, EpisodeFailure):
            errors.append({"id": result.id, "error": result.error})
            bar.write(f"episode {result.id} failed: {result.error}", file=sys.stderr)
        else:
            dataset.write(result)
            new.append(request.id)
        bar.update(1)
        bar.set_postfix(failed=len(errors), refresh=False)
        return not broken

    with CtrlC() as ctrl_c:
        try:
            submit_more()
            while in_flight and not ctrl_c.pressed:
                done, _ = cf.wait(in_flight, timeout=0.2, return_when=cf.FIRST_COMPLETED)
                if not all([store(future) for future in done]):
                    for future in list(in_flight):  # every episode of the broken pool is lost; go on with a new one
                        store(future)
                    backend.close(abort=True)
                    backend = make_backend(backend_name, workers)
                if not ctrl_c.pressed:
                    submit_more()
        except KeyboardInterrupt:  # Ctrl-C where the handler is not installed (not the main thread), or a second one
            ctrl_c.pressed = True
        finally:
            interrupted = ctrl_c.pressed
            try:
                if interrupted:
                    for future in [f for f in in_flight if f.done() and not f.cancelled() and f.exception() is None]:
                        store(future)  # finished before the interrupt: keep it
                    bar.write(
                        f"interrupted: kept {len(new)} new episode(s); {len(in_flight)} in flight lost", file=sys.stderr
                    )
            finally:
                bar.close()
                backend.close(abort=bool(in_flight))
    return new, errors, interrupted
