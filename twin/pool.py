"""One worker pool for every batch job of the package: jobs run on a backend (this process, local worker
processes, or Ray tasks) and come back as they finish.

It lives in twin, below policies, so that the data generator and the closed loop share it. A run keeps a
short queue (twice the backend's capacity): finished work comes back promptly and Ctrl-C has little to
cancel. While a run is active the first Ctrl-C only stops it between two results (what finished is kept, what
is in flight is cancelled); a second one interrupts at once. A worker process that dies breaks its pool: its
jobs come back with the error and the run goes on with a fresh backend; a Ray worker that dies loses its one
task.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

BACKENDS = ("inline", "process", "ray")
J = TypeVar("J")

RAY_CONNECT_TIMEOUT_S = 5.0
"""How long `check_ray_address` waits for the cluster named by $RAY_ADDRESS to answer (Ray itself waits minutes)."""
FAULT_ENV = "FINO_TWIN_FAULT"
"""A test hook: `exit:<job key>` makes the worker that runs that job exit at once, as a killed one would
(`fault_point`); it reaches Ray's workers too."""
_RAY_LOST = {"WorkerCrashedError", "NodeDiedError", "LocalRayletDiedError", "OutOfMemoryError"}
"""Ray's errors for a task whose worker or node died under it."""


def fault_point(key: str) -> None:
    """Where a job may be killed on purpose ($FINO_TWIN_FAULT = `exit:<key>`): the worker process ends here."""
    if os.environ.get(FAULT_ENV) == f"exit:{key}":
        os._exit(70)


def worker_lost(error: BaseException | None) -> bool:
    """Whether a job's error means its worker died under it (a kill, a segfault, an OOM kill), not that it failed."""
    if isinstance(error, BrokenProcessPool):
        return True
    return type(error).__module__.startswith("ray.") and type(error).__name__ in _RAY_LOST


def check_ray_address(timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Refuse a $RAY_ADDRESS (`host:port` or `ray://host:port`) whose server does not answer within `timeout_s`,
    before anything is written: Ray itself would retry for minutes. Ray's head speaks gRPC, so the probe sends
    the HTTP/2 client preface and waits for the server's SETTINGS frame (a port that accepts and stays silent,
    as a firewall or proxy may, is no cluster)."""
    import socket

    address = os.environ.get("RAY_ADDRESS", "").strip()
    if not address or address in ("auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"RAY_ADDRESS {address!r} is not host:port or ray://host:port")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s) as connection:
            connection.settimeout(timeout_s)
            connection.sendall(_HTTP2_PREFACE)
            answer = connection.recv(9)
    except OSError as exc:
        raise ValueError(
            f"RAY_ADDRESS {address!r} is unreachable ({exc or 'no answer'}; waited {timeout_s:g} s)"
        ) from None
    if len(answer) < 4 or answer[3] != _HTTP2_SETTINGS:
        raise ValueError(f"RAY_ADDRESS {address!r} answers, but not as a Ray (gRPC) server")


_HTTP2_SETTINGS = 0x4
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, _HTTP2_SETTINGS, 0, 0, 0, 0, 0])
"""The HTTP/2 client preface and an empty SETTINGS frame: a gRPC server answers with its own SETTINGS frame."""


def init_worker() -> None:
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


class Backend(Protocol):
    """Where jobs run: `submit(*args)` starts `fn(*args)` and returns its future."""

    capacity: int
    """Jobs that can run at once."""

    def submit(self, *args: Any) -> cf.Future: ...

    def close(self, abort: bool = False) -> None: ...


class InlineBackend:
    """Runs each job in this process when it is submitted (one worker: no process to spawn)."""

    capacity = 1

    def __init__(self, fn: Callable) -> None:
        self.fn = fn

    def submit(self, *args: Any) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(self.fn(*args))
        except Exception as exc:
            future.set_exception(exc)
        return future

    def close(self, abort: bool = False) -> None:
        pass


class ProcessBackend:
    """A local pool of worker processes (spawned: no inherited PyBullet or thread state)."""

    def __init__(self, fn: Callable, workers: int, initializer: Callable[[], None] | None = init_worker) -> None:
        import multiprocessing

        self.fn = fn
        self.capacity = workers
        self.pool = cf.ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("spawn"), initializer=initializer
        )

    def submit(self, *args: Any) -> cf.Future:
        return self.pool.submit(self.fn, *args)

    def close(self, abort: bool = False) -> None:
        if not abort:
            self.pool.shutdown(wait=True)
            return
        self.pool.shutdown(wait=False, cancel_futures=True)
        # Jobs in flight are lost either way; end them now rather than wait for them.
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            process.terminate()
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            process.join(5)


class RayBackend:
    """Ray tasks: a local Ray instance with `workers` CPUs, or the running cluster named by $RAY_ADDRESS."""

    def __init__(self, fn: Callable, workers: int) -> None:
        try:
            import ray
        except ImportError:
            raise ValueError("--backend ray needs Ray: pip install 'fino-twin[ray]' (or pip install ray)") from None
        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            # Local workers must import this checkout's packages even when it is not installed.
            env_vars = {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
            if FAULT_ENV in os.environ:
                env_vars[FAULT_ENV] = os.environ[FAULT_ENV]
            env = {"env_vars": env_vars}
            if os.environ.get("RAY_ADDRESS"):
                ray.init(runtime_env=env, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, runtime_env=env, log_to_driver=False, include_dashboard=False)
        self.capacity = max(1, int(ray.cluster_resources().get("CPU", workers)))
        """The CPUs of the local instance, or of the whole cluster."""
        self.task = ray.remote(num_cpus=1, max_retries=0)(fn)
        self.refs: dict[cf.Future, object] = {}
        """Refs of the tasks not finished yet (a finished one is let go: its result is in the object store)."""

    def submit(self, *args: Any) -> cf.Future:
        ref = self.task.remote(*args)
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


def make_backend(
    name: str, workers: int, fn: Callable, initializer: Callable[[], None] | None = init_worker
) -> Backend:
    """The backend `name` (one of BACKENDS) running `fn`; `initializer` runs in each local worker process."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "inline":
        return InlineBackend(fn)
    return ProcessBackend(fn, workers, initializer) if name == "process" else RayBackend(fn, workers)


class CtrlC:
    """While active, the first Ctrl-C (SIGINT) only sets `pressed`: the run loop stops between two results,
    so no result is half handled; a second Ctrl-C interrupts at once."""

    def __enter__(self) -> CtrlC:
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


@dataclass
class Done(Generic[J]):
    """A finished job: its result, or the exception its future raised."""

    job: J
    result: Any = None
    error: BaseException | None = None

    @property
    def broken(self) -> bool:
        """Whether the job was lost with its worker (a kill, a segfault, an OOM kill)."""
        return worker_lost(self.error)


class Pool:
    """`with Pool(make) as pool: for done in pool.run(jobs): ...`: jobs on the backend `make()` builds (again
    after a worker died), results as they finish. After a run, `interrupted` tells whether Ctrl-C ended it and
    `lost` how many jobs were in flight then."""

    def __init__(self, make: Callable[[], Backend]) -> None:
        self.make = make
        self.backend: Backend | None = None
        self.interrupted = False
        self.lost = 0
        self._in_flight: dict[cf.Future, Any] = {}

    def __enter__(self) -> Pool:
        self.backend = self.make()
        self._ctrl_c = CtrlC().__enter__()
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._ctrl_c.__exit__(*exc)
        finally:
            self.backend.close(abort=bool(self._in_flight))

    def run(self, jobs: Iterable[J], args: Callable[[J], tuple] = lambda job: (job,)) -> Iterator[Done[J]]:
        """Submit `fn(*args(job))` for each job, a short queue at a time; yield each as it finishes. Stops at the
        first Ctrl-C, yielding the jobs that had finished by then."""
        queue, in_flight, ctrl_c = iter(jobs), self._in_flight, self._ctrl_c
        self.interrupted, self.lost = False, 0

        def submit_more() -> None:
            while len(in_flight) < 2 * self.backend.capacity:
                job = next(queue, None)
                if job is None:
                    return
                in_flight[self.backend.submit(*args(job))] = job

        def take(future: cf.Future) -> Done[J]:
            job = in_flight.pop(future)
            error = future.exception()
            return Done(job, None if error is not None else future.result(), error)

        try:
            submit_more()
            while in_flight and not ctrl_c.pressed:
                done, _ = cf.wait(in_flight, timeout=0.2, return_when=cf.FIRST_COMPLETED)
                finished = [take(future) for future in done]
                if any(isinstance(d.error, BrokenProcessPool) for d in finished):
                    # every job of the broken process pool is lost; go on with a new one (a Ray task dies alone)
                    finished += [take(future) for future in list(in_flight)]
                    self.backend.close(abort=True)
                    self.backend = self.make()
                yield from finished
                if not ctrl_c.pressed:
                    submit_more()
        except KeyboardInterrupt:  # Ctrl-C where the handler is not installed (not the main thread), or a second one
            ctrl_c.pressed = True
        if ctrl_c.pressed:
            self.interrupted = True
            for future in [f for f in in_flight if f.done() and not f.cancelled() and f.exception() is None]:
                yield take(future)  # finished before the interrupt: keep it
            self.lost = len(in_flight)
