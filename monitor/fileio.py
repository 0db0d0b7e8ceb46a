"""Durable, all-or-nothing file writes and file hashes: a leaf that every writer of the package shares.

A file is written under a temporary name beside its target, fsynced, renamed over the target and its folder
fsynced, so a reader sees the old file or the new one, never half of one, even after a crash. The copy of
`twin.fileio` that monitor keeps, since it never imports twin; a test pins the two to the same behaviour.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TMP_PREFIX = ".tmp-"
"""Prefix of the temporary files; a folder's stray ones (a killed writer's) can be found and removed by it."""


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary file beside `path` (its folder created if missing) to write to; when the block ends
    without error the file is fsynced and renamed to `path`, otherwise removed (`path` is left as it was)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX + path.name + ".", suffix=suffix)
    try:
        os.fchmod(fd, file_mode())  # mkstemp makes 0600; outputs are meant to be shared like any other file
        os.close(fd)
        yield Path(tmp)
        fsync(tmp)
        os.replace(tmp, path)
        tmp = None
        fsync(path.parent)
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write bytes, or text as UTF-8, to `path` atomically (see `atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)


def atomic_write_json(path: str | os.PathLike, value, indent: int | None = 1) -> None:
    """Write `value` as a JSON file atomically, with a final newline."""
    atomic_write(path, json.dumps(value, indent=indent) + "\n")


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, read in blocks (checkpoints and episode files run to MBs)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_mode() -> int:
    """Permissions of a new file under the process umask (what open() would give)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def fsync(path: str | os.PathLike) -> None:
    """fsync a file or a folder (the rename of a new file is durable once its folder is synced)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
