"""Temperature scaling of a trained monitor (Guo et al., "On Calibration of Modern Neural Networks", ICML 2017).

The recovery loop acts on the monitor's probabilities (the rule policy stops when p(failure) passes a
threshold), so they should mean what they say. One scalar T > 0 divides the logits; it is fitted on the
run's validation split by minimising the negative log-likelihood, and stored in the checkpoint as the
network's `temperature` buffer, so every consumer of the checkpoint (evaluation, the streaming monitor,
ONNX export) uses it. Dividing the logits leaves their argmax, hence every F1, as it was.

A monitor trained with prefixes (`train --prefixes`) is asked mid-action in the loop, so it is calibrated
on what it will see there: each validation recording whole and cut at `cuts` of the way from its first
visible frame to its end, each cut labelled with what had happened by then (or, for a monitor trained to
anticipate, within its horizon after).

    fino-twin calibrate --run RUN [--data DIR] [--cuts 0.25 0.5 0.75]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import minimize_scalar

from monitor.cache import FeatureCache
from monitor.checkpoint import load_checkpoint, save_checkpoint
from monitor.dataset import SequenceDataset
from monitor.evaluate import calibration, scored_view
from monitor.features import FeatureConfig
from monitor.losses import partial_cross_entropy
from monitor.runs import predict_logits, read_train_config, resolve_device, resolve_run, run_data
from monitor.splits import apply_split, load_split

PREFIX_CUTS = (0.25, 0.5, 0.75)
"""Where a prefix-trained monitor's validation recordings are also cut (share of the visible execution)."""

TEMPERATURE_RANGE = (0.05, 20.0)
"""The fit's bounds: far beyond any temperature a trained network needs."""


@dataclass
class CalibrateConfig:
    """One calibration (`fino-twin calibrate`)."""

    run: Path
    """A run folder (its best.pt, else last.pt) or a checkpoint file inside one; rewritten in place."""
    data: Path | None = None
    """Data folder; default the run's training data (it must hold the run's validation split)."""
    cuts: tuple[float, ...] | None = None
    """Fractions at which validation recordings are also cut; None: `PREFIX_CUTS` when the run was trained
    with prefixes, else none (the paper's monitor is asked about whole executions)."""
    batch_size: int = 16
    use_cache: bool = True
    """Reuse the run's feature cache."""
    threads: int | None = None
    device: str = "auto"


def fit_temperature(logits, targets) -> float:
    """The T in `TEMPERATURE_RANGE` that minimises the mean negative log-likelihood of softmax(logits / T)."""
    logits = torch.as_tensor(np.asarray(logits), dtype=torch.float64)
    targets = torch.as_tensor(np.asarray(targets), dtype=torch.long)
    if logits.ndim != 2 or len(logits) != len(targets) or len(targets) == 0:
        raise ValueError(
            f"fit_temperature needs (N, C) logits and N targets, N > 0; got {tuple(logits.shape)} "
            f"and {tuple(targets.shape)}"
        )
    if not torch.isfinite(logits).all():
        raise ValueError("fit_temperature: the logits hold NaN or inf values")

    low, high = (math.log(t) for t in TEMPERATURE_RANGE)
    fit = minimize_scalar(
        lambda log_t: _nll(logits, targets, math.exp(log_t)),
        bounds=(low, high),
        method="bounded",
        options={"xatol": 1e-4},
    )
    return float(math.exp(fit.x))


def _nll(logits: torch.Tensor, targets: torch.Tensor, temperature: float) -> float:
    """Mean negative log-likelihood of softmax(logits / temperature) (of p(failure) for a failure of unknown type)."""
    return float(partial_cross_entropy(logits / temperature, targets))


def calibration_items(dataset: SequenceDataset, cuts: tuple[float, ...]) -> list[dict]:
    """Every item of `dataset` whole, and, where its label by then is known, cut at each of `cuts`."""
    for cut in cuts:
        if not 0.0 < cut < 1.0:
            raise ValueError(f"calibration cuts must lie in (0, 1), got {cut}")
    items = []
    for i, rec in enumerate(dataset.records):
        items.append(dataset[i])
        if cuts and dataset.cuttable(rec):
            feat = dataset.cache.features(rec)
            start, end = dataset.cut_range(feat)
            items += [dataset.prefix_item(i, start + cut * (end - start), feat=feat) for cut in cuts]
    return items


def calibrate(
    run: Path,
    data: Path | None = None,
    *,
    cuts: tuple[float, ...] | None = None,
    batch_size: int = 16,
    use_cache: bool = True,
    threads: int | None = None,
    device: str = "auto",
) -> dict:
    """Fit the temperature of a run's checkpoint on its validation split and write it into the checkpoint
    (atomically). Returns what is also stored in the checkpoint's extra["calibration"]: temperature, the
    negative log-likelihood and expected calibration error before and after, the number of items, the cuts,
    and `at_bound` (the fit stopped at an end of `TEMPERATURE_RANGE`: too few validation errors to tell)."""
    if threads:
        torch.set_num_threads(threads)
    run_dir, ckpt_path = resolve_run(run)
    ckpt = load_checkpoint(ckpt_path, map_location=resolve_device(device))
    split_path = run_dir / "split.json"
    if not split_path.exists():
        raise FileNotFoundError(f"{run_dir} has no split.json: its validation split is unknown")
    trained = read_train_config(run_dir) or {}
    if cuts is None:
        cuts = PREFIX_CUTS if trained.get("prefixes", 0.0) > 0 else ()
    data, recset, cache_root = run_data(run_dir, data, need_audio=ckpt.config.uses_audio, use_cache=use_cache)
    val = apply_split(recset, load_split(split_path), split_path)["val"]
    dataset = SequenceDataset(
        val,
        ckpt.task,
        ckpt.config.modalities,  # cuts labelled as the run learned them
        FeatureCache(cache_root, FeatureConfig.from_dict(ckpt.features)),
        anticipation_s=trained.get("anticipation_s", 0.0),
    )
    if len(dataset) == 0:
        raise ValueError(f"the validation split of {run_dir} on {data} has no recording for task {ckpt.task!r}")
    items = calibration_items(dataset, tuple(cuts))
    targets = torch.tensor([item["target"] for item in items], dtype=torch.long)

    model = ckpt.model
    model.temperature.fill_(1.0)
    logits = predict_logits(model, items, batch_size).double()
    temperature = fit_temperature(logits, targets)

    def scores(t: float) -> dict:
        return {
            "nll": _nll(logits, targets, t),
            "ece": calibration(*scored_view(torch.softmax(logits / t, dim=1).numpy(), targets.numpy()))["ece"],
        }

    # At a bound the validation split is too small or too easy to say (every item right: the NLL falls as T -> 0).
    at_bound = not TEMPERATURE_RANGE[0] * 1.01 < temperature < TEMPERATURE_RANGE[1] / 1.01
    result = {
        "temperature": temperature,
        "at_bound": at_bound,
        "before": scores(1.0),
        "after": scores(temperature),
        "items": len(items),
        "recordings": len(dataset),
        "cuts": list(cuts),
    }
    model.temperature.fill_(temperature)
    save_checkpoint(
        ckpt_path,
        model,
        task=ckpt.task,
        labels=ckpt.labels,
        features=ckpt.features,
        seed=ckpt.seed,
        extra={**ckpt.extra, "calibration": result},
    )
    return result


def describe(fit: dict) -> str:
    """One line on a `calibrate` result, for people."""
    line = (
        f"temperature {fit['temperature']:.4f} on {fit['items']} validation items ({fit['recordings']} recordings, "
        f"cuts {fit['cuts']}): NLL {fit['before']['nll']:.4f} -> {fit['after']['nll']:.4f}, "
        f"ECE {fit['before']['ece']:.4f} -> {fit['after']['ece']:.4f}"
    )
    if fit["at_bound"]:
        line += " (at the bound of the search: too few validation errors to calibrate on)"
    return line
