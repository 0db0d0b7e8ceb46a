"""FINO-Net checkpoints: the weights together with everything needed to predict from them alone
(the model config, the task and its label order, the feature parameters and the seed).

A checkpoint is a `torch.save`d dict read back with `weights_only=True`, so loading one never runs pickled code;
that is why `features` and `extra` must hold plain Python values (numpy scalars and arrays are converted).
A single network is written as format version 1; an ensemble (`FinoNetEnsemble`, made by `fino-twin ensemble`) as
version 2, which adds its number of `members`, so that code which predates ensembles refuses it by its version.
"""

from __future__ import annotations

import os
import re
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from monitor.architecture import FinoNetConfig
from monitor.fileio import atomic_path
from monitor.model import FinoNet, FinoNetEnsemble

FORMAT = "fino-twin/finonet-checkpoint"
VERSION = 1
ENSEMBLE_VERSION = 2
TASKS = ("detect", "classify", "cascade")
_KEYS = ("config", "state_dict", "task", "labels", "features", "seed", "extra")


@dataclass
class Checkpoint:
    model: FinoNet | FinoNetEnsemble
    """The network (or ensemble of networks) with its trained weights, in eval mode."""
    config: FinoNetConfig
    """The architecture it was built with."""
    task: str
    """"detect" | "classify" | "cascade"."""
    labels: tuple[str, ...]
    """Class names in the index order of the logits."""
    features: dict
    """monitor.features.FeatureConfig as a dict (rebuild it with FeatureConfig(**features))."""
    seed: int
    """Seed of the run that produced the weights."""
    extra: dict
    """Anything else the trainer recorded (epoch, metrics, ...)."""


def save_checkpoint(
    path: str | os.PathLike,
    model: FinoNet | FinoNetEnsemble,
    *,
    task: str,
    labels,
    features: dict,
    seed: int,
    extra: dict | None = None,
) -> None:
    """Write `model` and its metadata to `path` atomically (a crash never leaves a half-written checkpoint)."""
    path = Path(path)
    labels = tuple(labels)
    _check_task_labels(task, labels, model.config.num_classes, f"save_checkpoint({path})")
    members = len(model.members) if isinstance(model, FinoNetEnsemble) else 0
    payload = {
        "format": FORMAT,
        "version": ENSEMBLE_VERSION if members else VERSION,
        **({"members": members} if members else {}),
        "config": asdict(model.config),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "task": task,
        "labels": labels,
        "features": _plain(dict(features), "features"),
        "seed": int(seed),
        "extra": _plain(dict(extra or {}), "extra"),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(
    path: str | os.PathLike, map_location: str | torch.device = "cpu", *, expected: FinoNetConfig | None = None
) -> Checkpoint:
    """Read a checkpoint written by `save_checkpoint`; the model comes back in eval mode on `map_location`.

    With `expected`, a checkpoint trained with another config is refused with the differing fields named.
    Every problem raises an error that names the file: FileNotFoundError if it is missing, IsADirectoryError
    for a folder, ValueError otherwise.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"checkpoint {path} is a folder: give its checkpoint file (a run folder's is best.pt)")
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds (zip, pickle, unpickler) for a file that is not a checkpoint
        # torch's first sentence, without its C++ source location: what follows is advice for trusted files
        reason = re.sub(r"^\[enforce fail at [^\]]*\]\s*\.?\s*", "", str(e).strip()).split("\n")[0].split(". ")[0]
        raise ValueError(
            f"{path} is not a FINO-Net checkpoint: torch.load failed ({type(e).__name__}: {reason})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not a FINO-Net checkpoint (no format tag {FORMAT!r}; a bare state_dict?)")
    if payload.get("version") not in (VERSION, ENSEMBLE_VERSION):
        raise ValueError(
            f"checkpoint {path} has format version {payload.get('version')}; "
            f"this code reads {VERSION} and {ENSEMBLE_VERSION}"
        )
    ensemble = payload["version"] == ENSEMBLE_VERSION
    members = payload.get("members") if ensemble else 0
    if ensemble and not (isinstance(members, int) and members >= 2):
        raise ValueError(
            f"checkpoint {path} is an ensemble (version {ENSEMBLE_VERSION}) without a valid "
            f"number of members: {payload.get('members')!r}"
        )
    missing = [k for k in _KEYS if k not in payload]
    if missing:
        raise ValueError(f"checkpoint {path} lacks the fields {missing}")

    config = _config_from_dict(payload["config"], path)
    if expected is not None and expected != config:
        diff = [
            f"{f.name} {getattr(config, f.name)!r} (file) vs {getattr(expected, f.name)!r} (expected)"
            for f in fields(FinoNetConfig)
            if getattr(config, f.name) != getattr(expected, f.name)
        ]
        raise ValueError(f"checkpoint {path} was trained with another config: " + "; ".join(diff))
    labels = tuple(payload["labels"])
    _check_task_labels(payload["task"], labels, config.num_classes, f"checkpoint {path}")

    # Checkpoints written before temperature scaling hold no temperature: theirs was 1.
    state = {"temperature": torch.ones(()), **payload["state_dict"]}
    with torch.device("meta"):  # no memory, no init: every tensor is replaced by the file's below
        model = FinoNetEnsemble(config, members) if members else FinoNet(config)
    _check_state_matches(model, state, config, path)
    model.load_state_dict(state, assign=True)
    return Checkpoint(
        model=model.to(map_location).eval(),
        config=config,
        task=payload["task"],
        labels=labels,
        features=payload["features"],
        seed=payload["seed"],
        extra=payload["extra"],
    )


def _config_from_dict(d: Any, path: Path) -> FinoNetConfig:
    if not isinstance(d, dict):
        raise ValueError(f"checkpoint {path}: config must be a dict, got {type(d).__name__}")
    unknown = sorted(set(d) - {f.name for f in fields(FinoNetConfig)})
    if unknown:
        raise ValueError(f"checkpoint {path}: config has fields this version of FinoNetConfig does not know: {unknown}")
    try:
        return FinoNetConfig(**d)
    except (TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {path}: invalid config ({e})") from None


def _check_state_matches(model: FinoNet | FinoNetEnsemble, state: dict, config: FinoNetConfig, path: Path) -> None:
    """Name the mismatch between the file's weights and its config, instead of load_state_dict's shape dump."""
    want = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in state.items()}
    problems = [f"{k} missing" for k in want if k not in have]
    problems += [f"{k} unexpected" for k in have if k not in want]
    problems += [
        f"{k} {have[k]} in the file vs {want[k]} for the config" for k in want if k in have and have[k] != want[k]
    ]
    if problems:
        shown = "; ".join(problems[:3]) + (f"; and {len(problems) - 3} more" if len(problems) > 3 else "")
        raise ValueError(
            f"checkpoint {path}: its weights do not match its config (modalities={config.modalities}, "
            f"image_size={config.image_size}, filters={config.filters}, num_classes={config.num_classes}); "
            f"it was saved from another model configuration: {shown}"
        )


def _check_task_labels(task: str, labels: tuple, num_classes: int, where: str) -> None:
    if task not in TASKS:
        raise ValueError(f"{where}: task must be one of {TASKS}, got {task!r}")
    if len(labels) != num_classes or not all(isinstance(x, str) for x in labels):
        raise ValueError(f"{where}: labels must be {num_classes} class names (one per logit), got {labels!r}")


def _plain(value: Any, where: str) -> Any:
    """`value` as the plain Python types (and tensors) a weights_only load accepts; anything else is refused."""
    if isinstance(value, (np.generic, np.ndarray)):  # before float: np.float64 subclasses float
        return value.tolist()
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return value
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError(f"checkpoint {where} must have str keys, got {list(value)}")
        return {k: _plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(
        f"checkpoint {where} is a {type(value).__name__}, which a checkpoint cannot store; use plain Python values"
    )


__all__ = ["Checkpoint", "TASKS", "load_checkpoint", "save_checkpoint"]
