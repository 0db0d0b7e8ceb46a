"""FINO-Net training throughput on this machine, for the compact and the paper configurations.

Measures, for the RGB-D-A classifier (6 classes):
  model_sequences_per_s   optimizer steps (forward, backward, Adam; monitor.train.train_step) on random
                          input tensors of the right shapes, after warm-up steps
  data_sequences_per_s    the input pipeline of training (one thread, compact frame size): cached
                          preprocessed frames -> random 4 approach + 4 retreat sampling -> augmentation ->
                          MFCC pad/normalise, on a small synthetic native data set in a temporary folder
  sequences_per_s         the two together (1 / (1/model + 1/data)): what one training process achieves
for each torch thread count asked for, with the load average (the machine may be shared). Prints one
JSON object.

    python benchmarks/monitor_training.py [--threads 1 2] [--steps 10] [--paper-steps 1] [--seed 0]

(from the repository root, with the project installed or PYTHONPATH=.)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

from monitor.architecture import preset
from monitor.model import FinoNet
from monitor.train import seed_everything, train_step


def model_throughput(name: str, batch_size: int, steps: int, warmup: int, seed: int) -> dict:
    seed_everything(seed)
    cfg = preset(name, "rgbda", 6)
    model = FinoNet(cfg).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    S = cfg.image_size
    frames = torch.rand(batch_size, cfg.n_frames, cfg.vision_channels, S, S)
    mfcc = torch.randn(batch_size, cfg.audio_windows, cfg.n_mfcc)
    target = torch.randint(0, cfg.num_classes, (batch_size,))
    loss_fn = nn.CrossEntropyLoss()
    for _ in range(warmup):
        train_step(model, optimizer, loss_fn, frames, mfcc, target)
    start = time.perf_counter()
    for _ in range(steps):
        train_step(model, optimizer, loss_fn, frames, mfcc, target)
    seconds = time.perf_counter() - start
    return {
        "batch_size": batch_size,
        "steps": steps,
        "seconds_per_step": round(seconds / steps, 4),
        "model_sequences_per_s": round(batch_size * steps / seconds, 3),
    }


def data_throughput(items: int, seed: int) -> float:
    """Training items per second from a warm feature cache (decoding happens once, before timing)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "monitor"))
    from conftest import balanced, write_native  # the synthetic episodes of the tests

    from monitor.cache import FeatureCache
    from monitor.dataset import SequenceDataset
    from monitor.features import FeatureConfig
    from monitor.labels import CLASSES
    from monitor.recordings import load_records

    with tempfile.TemporaryDirectory() as tmp:
        root = write_native(Path(tmp) / "data", balanced(CLASSES, 2), seed=seed)
        recset = load_records(root)
        features = FeatureConfig.from_model(preset("compact", "rgbda", 6))
        features.mfcc_mean, features.mfcc_std = (0.0,) * 20, (1.0,) * 20
        ds = SequenceDataset(
            recset.records, "classify", "rgbda", FeatureCache(Path(tmp) / "cache", features), train=True, seed=seed
        )
        for i in range(len(ds)):  # fill the cache
            ds[i]
        start = time.perf_counter()
        for k in range(items):
            ds.epoch = 1 + k // len(ds)
            ds[k % len(ds)]
        return items / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--threads",
        type=int,
        nargs="+",
        default=[1, os.cpu_count() or 1],
        help="torch thread counts to measure (a busy shared machine can favour 1)",
    )
    parser.add_argument("--steps", type=int, default=10, help="timed optimizer steps, compact (batch 8)")
    parser.add_argument(
        "--paper-steps", type=int, default=1, help="timed optimizer steps, paper (batch 1; slow on CPU)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "torch": torch.__version__,
            "load_average_before": list(os.getloadavg()),
        }
    }
    torch.set_num_threads(1)
    data_rate = data_throughput(items=200, seed=args.seed)
    out["data_sequences_per_s"] = round(data_rate, 1)
    for name, batch, steps in (("compact", 8, args.steps), ("paper", 1, args.paper_steps)):
        out[name] = {}
        for threads in args.threads:
            torch.set_num_threads(threads)
            r = model_throughput(name, batch_size=batch, steps=steps, warmup=1, seed=args.seed)
            r["sequences_per_s"] = round(1 / (1 / r["model_sequences_per_s"] + 1 / data_rate), 3)
            out[name][f"threads_{threads}"] = r
    out["machine"]["load_average_after"] = list(os.getloadavg())
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
