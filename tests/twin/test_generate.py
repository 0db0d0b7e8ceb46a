"""Batch generation: the plan (determinism, Table II proportions, extension), the run loop (errors counted,
Ctrl-C keeps what finished, settings guarded), and real runs: killed and interrupted runs resumed without
duplicates, damaged files made again bit for bit, and the Ray backend on the same code path."""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from test_dataset import fake_episode

from monitor import recordings
from twin import fileio, pool
from twin import generate as gen
from twin.dataset import Dataset, DatasetError, pack_episode
from twin.fileio import file_sha256
from twin.generate import EpisodeFailure, GenerateConfig, generate, make_episode, plan
from twin.labels import ACTIONS, TABLE_II

REPO = Path(__file__).resolve().parents[2]
REAL = dict(episodes=4, actions=("push",), camera_size=16, workers=2, progress=False)
"""Real runs: four push episodes (~2 s of CPU each at 16 px)."""


# -- the plan ---------------------------------------------------------------------------------------


def test_plan_is_deterministic_extends_and_has_unique_ids():
    first = plan(60, "paper", ACTIONS, seed=3)
    assert first == plan(60, "paper", ACTIONS, seed=3)
    assert plan(100, "paper", ACTIONS, seed=3)[:60] == first
    assert len({r.id for r in first}) == 60 and [r.seed for r in first] == [3_000_000 + i for i in range(60)]
    other = plan(60, "paper", ACTIONS, seed=4)
    assert [(r.action, r.intended) for r in other] != [(r.action, r.intended) for r in first]
    assert not {r.id for r in other} & {r.id for r in first}


def test_paper_mix_follows_table_ii_and_balanced_is_even():
    total = sum(sum(row.values()) for row in TABLE_II.values())  # 324 executions in the paper
    for n in (total, 2 * total, 137):
        counts = Counter((r.action, r.intended) for r in plan(n, "paper"))
        for action, row in TABLE_II.items():
            for label, paper in row.items():
                assert abs(counts[(action, label)] - paper * n / total) < 1.0, (n, action, label)
    counts = Counter((r.action, r.intended) for r in plan(90, "balanced", ("pour", "push")))
    assert set(counts) == {
        ("pour", "success"),
        ("pour", "overflow"),
        ("pour", "spill"),
        ("push", "success"),
        ("push", "collision"),
        ("push", "miss"),
        ("push", "overturn"),
    }
    assert max(counts.values()) - min(counts.values()) <= 1


def test_bad_plan_arguments_are_named():
    with pytest.raises(ValueError, match="unknown mix 'even'"):
        plan(3, "even")
    with pytest.raises(ValueError, match="unknown action 'wipe'"):
        plan(3, "paper", ("wipe",))
    with pytest.raises(ValueError, match="seed must be >= 0"):
        plan(3, seed=-1)


def test_a_failure_type_the_action_cannot_show_quotes_table_ii():
    failure = make_episode(gen.Request(0, "push", "overflow", 0, "push-overflow-000000"), None)
    assert isinstance(failure, EpisodeFailure) and "Table II" in failure.error and "push" in failure.error


# -- the run loop, with an in-process backend of fake episodes ------------------------------------


class FakeBackend:
    """Finishes each request at once: a small fake episode, a recording error, or a Ctrl-C."""

    def __init__(self, fail: set[int] = frozenset(), interrupt_at: int | None = None):
        self.fail, self.interrupt_at, self.submitted, self.closed = fail, interrupt_at, [], None
        self.capacity = 1

    def __call__(self, name, workers):
        return self

    def submit(self, request, config) -> cf.Future:
        if request.index == self.interrupt_at:
            raise KeyboardInterrupt
        self.submitted.append(request.index)
        future = cf.Future()
        if request.index in self.fail:
            future.set_result(EpisodeFailure(request.id, "PhysicsError: the scene blew up"))
        else:
            ep = fake_episode(request.action, request.seed, request.intended)
            ep.label = "success" if request.index % 3 == 0 else request.intended  # the oracle disagrees now and then
            future.set_result(pack_episode(ep))
        return future

    def close(self, abort=False):
        self.closed = abort


def test_run_counts_errors_resumes_and_summarises(tmp_path, monkeypatch):
    cfg = GenerateConfig(out=tmp_path / "set", episodes=12, camera_size=16, progress=False)
    backend = FakeBackend(fail={4})
    monkeypatch.setattr(gen, "make_backend", backend)
    summary = generate(cfg)
    planned = plan(12)
    assert (summary["episodes"], summary["new"], summary["interrupted"]) == (11, 11, False)
    assert summary["errors"] == [{"id": planned[4].id, "error": "PhysicsError: the scene blew up"}]
    assert sum(summary["counts"].values()) == 11
    expected: dict[str, Counter] = {}
    for r in planned[:4] + planned[5:]:
        expected.setdefault(r.intended, Counter())["success" if r.index % 3 == 0 else r.intended] += 1
    assert summary["agreement"] == {k: dict(v) for k, v in expected.items()}
    assert any(label != intended for intended, row in summary["agreement"].items() for label in row)

    backend.fail, backend.submitted = set(), []
    summary = generate(cfg)  # resume: only the failed request again
    assert backend.submitted == [4] and (summary["episodes"], summary["new"]) == (12, 1)
    assert sorted(Dataset(cfg.out).finished_ids()) == sorted(r.id for r in planned)

    with pytest.raises(DatasetError, match=r"other settings \(camera_size: folder has \[16, 16\], asked \[32, 32\]"):
        generate(GenerateConfig(out=cfg.out, episodes=12, camera_size=32, progress=False))


def test_domain_file_and_failure_format(tmp_path, monkeypatch):
    monkeypatch.setattr(gen, "make_backend", FakeBackend())
    domain = tmp_path / "domain.json"
    domain.write_text(json.dumps({"audio_snr_db": [5.0, 10.0]}))
    out = tmp_path / "set"
    summary = generate(GenerateConfig(out=out, episodes=5, domain=domain, format="failure", progress=False))
    assert json.loads((out / "dataset.json").read_text())["domain"]["audio_snr_db"] == [5.0, 10.0]
    exported = recordings.load_records(Path(summary["failure_export"]))
    assert exported.kind == "failure" and len(exported.records) == 5

    domain.write_text(json.dumps({"audio_snr_db": [30.0, 40.0]}))
    with pytest.raises(DatasetError, match=r"domain.audio_snr_db: folder has \[5.0, 10.0\], asked \[30.0, 40.0\]"):
        generate(GenerateConfig(out=out, episodes=5, domain=domain, progress=False))
    domain.write_text(json.dumps({"audio_snr": 3}))
    with pytest.raises(ValueError, match=f"domain config {domain}: unknown field"):
        generate(GenerateConfig(out=out, episodes=5, domain=domain, progress=False))


def test_disk_full_stops_the_run_with_the_folder_named(tmp_path, monkeypatch):
    monkeypatch.setattr(gen, "make_backend", FakeBackend())
    out = tmp_path / "set"
    generate(GenerateConfig(out=out, episodes=2, progress=False))
    real_fsync = fileio.fsync

    def full_after_one_more(path):  # the 4th file is renamed into place, then its folder cannot be synced
        if str(path).endswith("episodes") and len(list((out / "episodes").glob("*.npz"))) >= 4:
            raise OSError(28, "No space left on device")
        real_fsync(path)

    monkeypatch.setattr(fileio, "fsync", full_after_one_more)
    with pytest.raises(DatasetError, match=f"cannot write to output folder {out}/episodes: the disk is full"):
        generate(GenerateConfig(out=out, episodes=6, progress=False))
    monkeypatch.setattr(fileio, "fsync", real_fsync)
    data = Dataset(out)
    assert len(data.entries) == 3 and not data.problems() and not list((out / "episodes").glob(".tmp-*"))
    assert sorted(p.name for p in (out / "episodes").iterdir()) == sorted(f"{i}.npz" for i in data.entries)


@pytest.mark.slow
def test_ctrl_c_keeps_what_finished(tmp_path, monkeypatch):
    backend = FakeBackend(interrupt_at=5)
    monkeypatch.setattr(gen, "make_backend", backend)
    summary = generate(GenerateConfig(out=tmp_path, episodes=9, workers=1, progress=False))
    assert summary["interrupted"] and summary["new"] == summary["episodes"] == 5 and backend.closed is not None
    assert sorted(Dataset(tmp_path).finished_ids()) == sorted(r.id for r in plan(5))


# -- real runs --------------------------------------------------------------------------------------


def _cli(out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "policies.cli",
        "generate",
        "--out",
        str(out),
        "--episodes",
        str(REAL["episodes"]),
        "--actions",
        *REAL["actions"],
        "--camera-size",
        str(REAL["camera_size"]),
        "--workers",
        "1",
        "--json",
        "--no-progress",
    ]  # one in flight: each signal lands mid-episode


def _start_and_stop(out: Path, sig: int, after_lines: int, timeout_s: float = 90.0) -> subprocess.Popen:
    """Run `fino-twin generate` and send `sig` once the manifest holds `after_lines` lines."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        _cli(out), cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    manifest, deadline = out / "manifest.jsonl", time.monotonic() + timeout_s
    while not (manifest.exists() and len(manifest.read_text().splitlines()) >= after_lines):
        assert proc.poll() is None, f"generate ended early: {proc.communicate()}"
        assert time.monotonic() < deadline, "generate made no episode in time"
        time.sleep(0.05)
    if sig == signal.SIGKILL:
        os.killpg(proc.pid, sig)  # the whole run dies at once, workers included, as on a crash
    else:
        proc.send_signal(sig)  # Ctrl-C to the generator
    return proc


@pytest.fixture(scope="module")
def resumed(tmp_path_factory) -> dict:
    """A data set made by a killed run, an interrupted run and a finishing run that also finds one of the
    earlier files truncated: {"out", "summary" (the last run's), "damaged" id, "sha256" it had}."""
    out = tmp_path_factory.mktemp("generate") / "set"
    killed = _start_and_stop(out, signal.SIGKILL, after_lines=1)
    killed.wait(30)
    for entry in Dataset(out).entries.values():  # every line the kill left names a whole file
        assert file_sha256(out / entry["file"]) == entry["sha256"]
    after_kill = len(Dataset(out).entries)

    interrupted = _start_and_stop(out, signal.SIGINT, after_lines=after_kill + 1)
    stdout, stderr = interrupted.communicate(timeout=30)
    assert interrupted.returncode == 130, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])  # --json: the last line is the summary
    assert summary["interrupted"] and summary["new"] >= 1 and summary["episodes"] == after_kill + summary["new"]
    assert not list((out / "episodes").glob(".tmp-*"))

    damaged, entry = next(iter(Dataset(out).entries.items()))
    path = out / entry["file"]
    path.write_bytes(path.read_bytes()[:1000])
    summary = generate(GenerateConfig(out=out, **REAL))
    return {"out": out, "summary": summary, "damaged": damaged, "sha256": entry["sha256"]}


@pytest.mark.slow
def test_killed_and_interrupted_runs_resume_without_duplicates(resumed):
    out, summary = resumed["out"], resumed["summary"]
    ids = [json.loads(line)["id"] for line in (out / "manifest.jsonl").read_text().splitlines()]
    assert sorted(ids) == sorted(r.id for r in plan(REAL["episodes"], actions=REAL["actions"]))  # all, once
    assert summary["episodes"] == REAL["episodes"] and not summary["errors"] and not summary["interrupted"]
    assert sum(summary["counts"].values()) == REAL["episodes"]
    records = recordings.load_records(out)
    assert len(records.records) == REAL["episodes"] and {r.action for r in records.records} == {"push"}


@pytest.mark.slow
def test_a_damaged_file_is_made_again_bit_for_bit(resumed):
    out, summary, damaged = resumed["out"], resumed["summary"], resumed["damaged"]
    assert summary["damaged"] == [damaged] and summary["new"] >= 1
    entry = Dataset(out).entries[damaged]  # same seed and config, another process: the same bytes
    assert entry["sha256"] == resumed["sha256"] == file_sha256(out / entry["file"])


@pytest.mark.slow
def test_ray_and_process_backends_make_the_same_bytes_and_resume_each_other(resumed, tmp_path):
    pytest.importorskip("ray")
    reference = {i: e["sha256"] for i, e in Dataset(resumed["out"]).entries.items()}
    for first, then in (("ray", "process"), ("process", "ray")):
        out = tmp_path / f"{first}-then-{then}"
        begun = generate(GenerateConfig(out=out, backend=first, **{**REAL, "episodes": 2}))
        ended = generate(GenerateConfig(out=out, backend=then, **REAL))
        assert (begun["new"], ended["new"], begun["errors"], ended["errors"]) == (2, 2, [], [])
        assert {i: e["sha256"] for i, e in Dataset(out).entries.items()} == reference


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["process", "ray"])
def test_a_killed_worker_loses_no_finished_episode_and_leaves_no_partial_file(backend, resumed, tmp_path, monkeypatch):
    if backend == "ray":
        pytest.importorskip("ray")
    requests = plan(REAL["episodes"], "paper", REAL["actions"])
    killed = requests[1].id
    monkeypatch.setenv(pool.FAULT_ENV, f"exit:{killed}")  # that episode's worker exits before sending it back
    out = tmp_path / backend
    summary = generate(GenerateConfig(out=out, backend=backend, **{**REAL, "workers": 1}))
    lost = {e["id"] for e in summary["errors"]}
    assert killed in lost and all("worker died" in e["error"] for e in summary["errors"])
    kept = Dataset(out).entries
    assert requests[0].id in kept and not lost & set(kept) and len(kept) + len(lost) == len(requests)
    for entry in kept.values():  # every finished episode whole, nothing else in the folder
        assert file_sha256(out / entry["file"]) == entry["sha256"]
    assert sorted(p.name for p in (out / "episodes").iterdir()) == sorted(Path(e["file"]).name for e in kept.values())
    monkeypatch.delenv(pool.FAULT_ENV)
    again = generate(GenerateConfig(out=out, backend=backend, **REAL))  # the lost ones made, as they would have been
    reference = Dataset(resumed["out"]).entries
    assert again["new"] == len(lost) and not again["errors"]
    assert {i: e["sha256"] for i, e in Dataset(out).entries.items()} == {i: e["sha256"] for i, e in reference.items()}


def test_an_unreachable_ray_address_is_refused_in_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    from policies.cli import main

    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    start = time.perf_counter()
    assert main(["generate", "--out", str(tmp_path / "set"), "--episodes", "1", "--backend", "ray"]) == 2
    assert time.perf_counter() - start < pool.RAY_CONNECT_TIMEOUT_S + 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"RAY_ADDRESS '127.0.0.1:{port}' is unreachable" in err[0]
    assert not (tmp_path / "set").exists()
    with socket.socket() as silent:  # accepts connections and never answers, as a firewall or a dead head may
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        monkeypatch.setenv("RAY_ADDRESS", "ray://127.0.0.1:%d" % silent.getsockname()[1])
        start = time.perf_counter()
        with pytest.raises(ValueError, match="unreachable .*waited 0.5 s"):
            pool.check_ray_address(timeout_s=0.5)
        assert time.perf_counter() - start < 1.5
    monkeypatch.setenv("RAY_ADDRESS", "no-port")
    with pytest.raises(ValueError, match="not host:port"):
        pool.check_ray_address()
