"""What train, evaluate, calibrate and ensemble share about a run: its folder and checkpoint, its training
config and data, the torch device, and a network's predictions over a dataset. A leaf of the training modules,
so that they import it rather than each other."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from monitor.architecture import FinoNetConfig
from monitor.cache import default_cache_root
from monitor.dataset import SequenceDataset
from monitor.model import FinoNet
from monitor.recordings import RecordSet, load_records


def resolve_run(run: Path) -> tuple[Path, Path]:
    """(run folder, checkpoint file) of a run folder or a checkpoint path."""
    run = Path(run)
    if run.is_file():
        return run.parent, run
    for name in ("best.pt", "last.pt"):
        if (run / name).exists():
            return run, run / name
    raise FileNotFoundError(f"{run} is neither a checkpoint nor a run folder with best.pt or last.pt")


def read_train_config(run_dir: Path) -> dict | None:
    """The run's train_config.json as a dict (None when it has none)."""
    path = run_dir / "train_config.json"
    return json.loads(path.read_text()) if path.exists() else None


def run_data(
    run_dir: Path, data: Path | None, *, need_audio: bool, use_cache: bool = True
) -> tuple[Path, RecordSet, Path | None]:
    """(data folder, its recordings, feature cache root) for a run: `data`, default the run's training
    data, and the run's feature cache (None without `use_cache`)."""
    train_cfg = read_train_config(run_dir)
    data = Path(data) if data is not None else (Path(train_cfg["data"]) if train_cfg else None)
    if data is None:
        raise ValueError(f"{run_dir} has no train_config.json; pass the data folder")
    recset = load_records(data, need_audio=need_audio)
    cache_root = None
    if use_cache:
        cache_root = Path(train_cfg["cache"]) if train_cfg and train_cfg.get("cache") else default_cache_root(data)
    return data, recset, cache_root


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def collate(
    items: list[dict], mcfg: FinoNetConfig, device: torch.device | str = "cpu"
) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor]:
    """Dataset items -> (frames (B, T, C, S, S) of the variant's channels or None, mfcc (B, W, n) or None, targets)."""
    frames = mfcc = None
    if mcfg.uses_vision:
        frames = torch.from_numpy(np.stack([it["frames"] for it in items]))[:, :, mcfg.input_channels].to(device)
    if mcfg.uses_audio:
        mfcc = torch.from_numpy(np.stack([it["mfcc"] for it in items])).to(device)
    return frames, mfcc, torch.tensor([it["target"] for it in items], dtype=torch.long, device=device)


def batches(dataset: SequenceDataset, batch_size: int, order: np.ndarray | None = None, workers: int = 0):
    """Lists of dataset items, batch_size at a time, in `order` (default: dataset order)."""
    order = np.arange(len(dataset)) if order is None else order
    chunks = [order[start : start + batch_size].tolist() for start in range(0, len(order), batch_size)]
    if workers == 0:
        yield from ([dataset[i] for i in chunk] for chunk in chunks)
        return
    # an item's randomness depends on (seed, epoch, index) only, so worker processes change nothing
    yield from torch.utils.data.DataLoader(dataset, batch_sampler=chunks, collate_fn=list, num_workers=workers)


@torch.no_grad()
def predict_logits(model: FinoNet, dataset, batch_size: int = 16) -> torch.Tensor:
    """(N, num_classes) logits of every item of `dataset` (a SequenceDataset or a list of its items), in eval mode."""
    model.eval()
    device = next(model.parameters()).device
    out = [model(*collate(items, model.config, device)[:2]).cpu() for items in batches(dataset, batch_size)]
    return torch.cat(out) if out else torch.zeros((0, model.config.num_classes))


def predict_proba(model: FinoNet, dataset, batch_size: int = 16) -> np.ndarray:
    """(N, num_classes) class probabilities of every item, in eval mode (deterministic sampling)."""
    return torch.softmax(predict_logits(model, dataset, batch_size), dim=1).numpy()
