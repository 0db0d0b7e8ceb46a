"""Train/validation/test splits: made 70/10/20 stratified by (action, label), extended, saved and applied."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from monitor.fileio import atomic_write
from monitor.recordings import Recording, RecordSet, load_records

SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.7, 0.1, 0.2)

_SLOTS = ("train", "test", "train", "train", "val", "train", "test", "train", "train", "train")
"""7 train, 1 val, 2 test in every 10 consecutive recordings of the stratum-ordered list."""


def make_split(records: list[Recording], seed: int) -> dict[str, list[str]]:
    """70/10/20 split stratified by (action, label), by seed.

    Recordings are shuffled within each stratum, the strata laid end to end, and consecutive recordings
    dealt to train/val/test by a fixed 7:1:2 pattern: every stratum and the whole set get their share to
    within one recording.
    """
    rng = np.random.default_rng(seed)
    strata: dict[tuple[str, str], list[str]] = {}
    for r in sorted(records, key=lambda r: r.id):
        strata.setdefault((r.action, r.label), []).append(r.id)
    ordered = [i for key in sorted(strata) for i in rng.permutation(strata[key]).tolist()]
    split = {name: [] for name in SPLITS}
    for position, rec_id in enumerate(ordered):
        split[_SLOTS[position % len(_SLOTS)]].append(rec_id)
    return split


def extend_split(split: dict[str, list[str]], records: list[Recording], seed: int) -> dict[str, list[str]]:
    """`split` with the recordings it does not name dealt 70/10/20 by `make_split`'s rule (seed over them
    alone). Every named recording stays in its part, so a model trained on `split` has seen none of the
    extended test part, and the test set of `split` is still inside it (e.g. after the data set has grown)."""
    named = {i for name in SPLITS for i in split[name]}
    new = make_split([r for r in records if r.id not in named], seed)
    return {name: list(split[name]) + new[name] for name in SPLITS}


def save_split(path: Path, split: dict[str, list[str]], *, seed: int, data: Path, **extra) -> None:
    """Write a split file: its seed, fractions and data folder, `extra` fields, then the three id lists."""
    atomic_write(
        path, json.dumps({"seed": seed, "fractions": SPLIT_FRACTIONS, "data": str(data), **extra, **split}, indent=1)
    )


def write_split(
    data: Path, out: Path, *, seed: int = 0, extend: Path | None = None
) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Split the recordings of `data` 70/10/20 into the split file `out` (which must not exist yet), or, with
    `extend`, keep that split's parts and deal the recordings it does not name (`extend_split`). Returns the
    split written and the recordings this call dealt into each part (all of them without `extend`)."""
    if out.exists():
        raise ValueError(f"{out} exists; a run may be using it as its split: choose another path")
    recset = load_records(data)
    old, extra = {name: [] for name in SPLITS}, {}
    if extend is not None:
        old, extra = load_split(extend), {"extends": str(extend)}
        apply_split(recset, old, extend)  # every id it names must be in the data
    split = extend_split(old, recset.records, seed)
    save_split(out, split, seed=seed, data=data, **extra)
    return split, {name: split[name][len(old[name]) :] for name in SPLITS}


def load_split(path: Path) -> dict[str, list[str]]:
    try:
        content = json.loads(Path(path).read_text())
        return {name: list(content[name]) for name in SPLITS}
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a split file with train/val/test id lists: {exc}") from exc


def apply_split(
    recset: RecordSet, split: dict[str, list[str]], split_path: Path | str = "the split"
) -> dict[str, list[Recording]]:
    """Recordings of each part of a split. An id that the data folder lacks is an error, unless the folder
    has it but it was skipped for missing audio."""
    by_id, skipped = recset.by_id(), set(recset.skipped_no_audio)
    parts = {}
    for name in SPLITS:
        missing = [i for i in split[name] if i not in by_id and i not in skipped]
        if missing:
            raise ValueError(
                f"{split_path} names {len(missing)} recording(s) that {recset.root} lacks, e.g. {missing[:3]}"
            )
        parts[name] = [by_id[i] for i in split[name] if i in by_id]
    return parts
