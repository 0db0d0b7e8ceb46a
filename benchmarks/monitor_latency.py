"""FINO-Net decision latency on one CPU thread, for the compact and the paper configurations.

Measures (median over repeats, batch 1, eval mode, no grad):
  frame_stem_ms      the per-frame update: frame_stem of one new frame (what the streaming monitor runs per frame)
  decision_ms        an on-demand decision: forward_from_stem on 8 cached stems + the MFCCs
  forward_ms         the same decision from raw frames (8 frame stems + the rest)
each as median wall-clock ms and as median CPU ms of the compute thread (steadier on a shared machine), and
the parameter count and MACs (torch FlopCounterMode). Goals of the real-time monitor (compact): frame_stem <= 10 ms,
decision <= 30 ms (judged on wall time). `--members N` times an ensemble of N networks (`FinoNetEnsemble`, as
`fino-twin ensemble` makes; the shipped monitor is one). `--views 2`: the crop and the window around the
gripper per frame (the shipped monitor's input). Prints one JSON object.

    python benchmarks/monitor_latency.py [--presets compact paper] [--modalities rgbda] [--views 1] [--members 1]
        [--repeats 25]

(from the repository root, with the project installed or PYTHONPATH=.)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import time

import numpy as np
import torch

from monitor.architecture import MODALITIES, PRESETS, preset
from monitor.model import FinoNet, FinoNetEnsemble, count_parameters, estimate_macs

GOALS_MS = {"frame_stem_ms": 10.0, "decision_ms": 30.0}


def median_ms(fn, repeats: int, warmup: int) -> tuple[float, float]:
    """Median wall-clock and thread-CPU milliseconds per call. On a shared machine the wall time includes waiting
    for a core; the CPU time of this (only) compute thread does not, so it is the steadier of the two."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - c)
        wall.append(time.perf_counter() - w)
    return round(1000 * statistics.median(wall), 3), round(1000 * statistics.median(cpu), 3)


def measure(
    name: str, modalities: str, num_classes: int, repeats: int, seed: int, members: int = 1, views: int = 1
) -> dict:
    torch.manual_seed(seed)
    cfg = preset(name, modalities, num_classes, views)
    model = (FinoNet(cfg) if members == 1 else FinoNetEnsemble(cfg, members)).eval()
    S, T = cfg.image_size, cfg.n_frames
    frames = torch.rand(1, T, cfg.vision_channels, S, S) if cfg.uses_vision else None
    mfcc = torch.randn(1, cfg.audio_windows, cfg.n_mfcc) if cfg.uses_audio else None
    macs = {key: members * n for key, n in estimate_macs(cfg).items()}  # one network's, times the members
    warmup = 2 if name == "compact" else 1
    result = {
        "config": {
            "image_size": S,
            "filters": list(cfg.filters),
            "padded": cfg.padded,
            "pooled": cfg.pooled,
            "audio_filters": cfg.audio_filters,
            "audio_kernel": cfg.audio_kernel,
            "fc": cfg.fc,
            "frame_delta": cfg.frame_delta,
            "views": cfg.views,
        },
        "members": members,
        "parameters": count_parameters(model),
        "repeats": repeats,
    }
    with torch.no_grad():
        if cfg.uses_vision:
            reference = frames[0, :1].expand_as(frames[0]) if cfg.frame_delta else None  # the sequence's first frame
            stems = model.frame_stem(frames[0], reference).unsqueeze(0)  # (1, T, *stem_shape), as a monitor caches them
            timed = {
                "frame_stem": lambda: model.frame_stem(frames[:, 0], frames[:, 0] if cfg.frame_delta else None),
                "decision": lambda: model.forward_from_stem(stems, mfcc),
            }
            result["macs_frame_stem"] = macs["frame_stem"]
            result["macs_decision"] = macs["forward"] - T * macs["frame_stem"]
        else:  # the audio-only model has no stem: its decision is the full forward
            timed = {}
        timed["forward"] = lambda: model(frames, mfcc)
        result["macs_forward"] = macs["forward"]
        for key, fn in timed.items():
            result[f"{key}_ms"], result[f"{key}_cpu_ms"] = median_ms(fn, repeats, warmup)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", choices=PRESETS, default=["compact", "paper"])
    parser.add_argument("--modalities", choices=MODALITIES, default="rgbda")
    parser.add_argument("--num-classes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=25, help="timed repeats for compact (paper: a fifth, >= 3)")
    parser.add_argument("--members", type=int, default=1, help="networks in the timed model (>= 2: an ensemble)")
    parser.add_argument("--views", type=int, choices=(1, 2), default=1, help="2: crop and hand window per frame")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.members < 1:
        parser.error(f"--members must be at least 1, got {args.members}")

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    report = {
        "benchmark": "monitor_latency",
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "machine": platform.machine(),
        "modalities": args.modalities,
        "num_classes": args.num_classes,
        "goals_ms": GOALS_MS,
        "loadavg_1min_before": round(os.getloadavg()[0], 2),
    }
    for name in args.presets:
        repeats = args.repeats if name == "compact" else max(3, args.repeats // 5)
        report[name] = measure(name, args.modalities, args.num_classes, repeats, args.seed, args.members, args.views)
    report["loadavg_1min_after"] = round(os.getloadavg()[0], 2)  # > 1 on this 2-core box: wall times inflated
    if "compact" in report and "frame_stem_ms" in report["compact"]:
        report["compact_meets_goals"] = all(report["compact"][k] <= goal for k, goal in GOALS_MS.items())
    print(json.dumps(report))


if __name__ == "__main__":
    main()
