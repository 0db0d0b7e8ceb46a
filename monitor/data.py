"""Old home of monitor's data helpers, now in recordings, cache, dataset, splits and fileio: the names that
packages outside monitor still import from here, until they import those modules."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from monitor.cache import FeatureCache
from monitor.dataset import SequenceDataset
from monitor.fileio import atomic_path, atomic_write
from monitor.recordings import load_records, read_episode

__all__ = ["FeatureCache", "SequenceDataset", "atomic_write_text", "load_records", "read_episode", "write_atomic"]


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """`write(tmp)`, then rename tmp over `path` (policies/ uses this form; new code: `fileio.atomic_path`)."""
    with atomic_path(path) as tmp:
        write(tmp)


atomic_write_text = atomic_write
