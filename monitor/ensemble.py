"""Ensembles of trained runs: FINO-Nets of one config trained apart on one split (another seed, another
learning-rate schedule) combined into one run whose checkpoint averages their probabilities
(`monitor.model.FinoNetEnsemble`). Independently trained networks err on different recordings, so their mean
tends to beat each of them (Lakshminarayanan et al., NeurIPS 2017), at the cost of running each (measured on
the shipped monitor: docs/experiments.md).

    fino-twin ensemble --runs runs/classify runs/classify-s1 --out runs/ensemble

The folder written is an ordinary run for every other command (`evaluate`, `calibrate`, `export`, the recovery
env's `monitor`): best.pt (the ensemble; its own temperature fitted on the validation split unless told not
to), split.json (the members' common split) and train_config.json (the first member's, naming the `members`).
An ensemble given as a member contributes its networks one by one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

from monitor.calibrate import calibrate as calibrate_run
from monitor.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from monitor.fileio import atomic_write
from monitor.model import FinoNetEnsemble
from monitor.runs import read_train_config, resolve_run
from monitor.splits import load_split

AGREE = ("data", "task", "modalities", "prefixes", "anticipation_s")
"""Training settings the members must share: they decide which recordings a run is evaluated and calibrated
on and how their prefixes are labelled."""


@dataclass
class EnsembleConfig:
    """One ensemble (`fino-twin ensemble`)."""

    runs: tuple[Path, ...]
    """The members: run folders (their best.pt, else last.pt) or checkpoint files inside them; at least two."""
    out: Path
    """The ensemble's run folder (none of the members')."""
    calibrate: bool = True
    """Fit the ensemble's temperature on the validation split (`fino-twin calibrate`)."""
    threads: int | None = None
    device: str = "auto"


def combine(checkpoints: Sequence[Checkpoint], names: Sequence[str]) -> FinoNetEnsemble:
    """One ensemble of the checkpoints' networks, which must share config, task, labels and features;
    `names` (one per checkpoint) are what an error calls them."""
    first = checkpoints[0]
    for ckpt, name in zip(checkpoints[1:], names[1:]):
        for field in ("config", "task", "labels", "features"):
            if getattr(ckpt, field) != getattr(first, field):
                hint = (
                    " (a run fine-tuned with --init keeps its init's feature parameters)" if field == "features" else ""
                )
                raise ValueError(
                    f"{name} and {names[0]} differ in their {field} "
                    f"({_differences(getattr(ckpt, field), getattr(first, field))}): an ensemble's "
                    f"members must share it{hint}"
                )
    networks = [
        net
        for ckpt in checkpoints
        for net in (ckpt.model.members if isinstance(ckpt.model, FinoNetEnsemble) else [ckpt.model])
    ]
    ensemble = FinoNetEnsemble(first.config, len(networks))
    for member, network in zip(ensemble.members, networks):
        member.load_state_dict(network.state_dict())
    return ensemble.eval()


def _differences(a, b) -> str:
    """What differs between two values: the names of the differing fields of two records, else both values."""
    if is_dataclass(a) and is_dataclass(b):
        a, b = asdict(a), asdict(b)
    if isinstance(a, dict) and isinstance(b, dict):
        return ", ".join(k for k in dict.fromkeys([*a, *b]) if a.get(k) != b.get(k))
    return f"{a!r} vs {b!r}"


def build_ensemble(
    runs: Sequence[Path], out: Path, *, calibrate: bool = True, threads: int | None = None, device: str = "auto"
) -> Path:
    """Write the ensemble run of `runs` into `out` (see the module docstring) and return `out`. The runs must
    share a split and the `AGREE` settings, or a ValueError names the two that differ."""
    if len(runs) < 2:
        raise ValueError(f"an ensemble needs at least two runs, got {len(runs)}")
    out = Path(out)
    resolved = [resolve_run(run) for run in runs]
    for run_dir, _ in resolved:
        if run_dir.resolve() == out.resolve():
            raise ValueError(f"the ensemble's folder {out} is the folder of the member {run_dir}: choose another")
    names = [str(path) for _, path in resolved]
    splits, configs = [], []
    for run_dir, _ in resolved:
        split_path = run_dir / "split.json"
        if not split_path.is_file():
            raise FileNotFoundError(f"{run_dir} has no split.json: its members' common test split is unknown")
        splits.append(load_split(split_path))
        configs.append(read_train_config(run_dir) or {})
    for i in range(1, len(resolved)):
        if splits[i] != splits[0]:
            raise ValueError(
                f"{resolved[i][0]} and {resolved[0][0]} were trained on different splits: an ensemble "
                "of them would have seen part of its test set (train them with the same --split)"
            )
        differ = [k for k in AGREE if configs[i].get(k) != configs[0].get(k)]
        if differ:
            raise ValueError(
                f"{resolved[i][0]} and {resolved[0][0]} were trained with different "
                + ", ".join(f"{k} ({configs[i].get(k)!r} vs {configs[0].get(k)!r})" for k in differ)
            )

    checkpoints = [load_checkpoint(path) for _, path in resolved]
    ensemble = combine(checkpoints, names)
    members = [
        {
            "run": name,
            "seed": ckpt.seed,
            "epoch": ckpt.extra.get("epoch"),
            "val_f1": ckpt.extra.get("val_f1"),
            "temperature": float(ckpt.model.temperature),
        }
        for name, ckpt in zip(names, checkpoints)
    ]
    atomic_write(out / "split.json", (resolved[0][0] / "split.json").read_text())
    atomic_write(out / "train_config.json", json.dumps({**configs[0], "out": str(out), "members": names}, indent=1))
    first = checkpoints[0]
    save_checkpoint(
        out / "best.pt",
        ensemble,
        task=first.task,
        labels=first.labels,
        features=first.features,
        seed=first.seed,
        extra={"members": members},
    )
    if calibrate:
        calibrate_run(out / "best.pt", threads=threads, device=device)
    return out


__all__ = ["AGREE", "EnsembleConfig", "build_ensemble", "combine"]
