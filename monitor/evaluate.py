"""Evaluating a trained run on its test split, the paper's way and then some.

Writes into the run folder (or `out`):

    metrics.json               weighted precision/recall/F1, per-class report, confusion matrix, calibration,
                               F1 against the fraction of the execution observed, and the spread over
                               random frame samplings (the paper's Table IV); a classifier is also
                               scored as a detector (`as_detection`: failure when p(success) < 0.5);
                               `by_action`: each action's F1, accuracy and confusion matrix
    confusion_matrix.png       on the full executions, evenly spaced frames
    f1_vs_fraction.png         8 frames sampled from the first 10 %, 20 %, ... 100 % of each execution
    sampling.png               weighted F1 of each of `samplings` random frame samplings, mean +/- std
    reliability.png            reliability diagram with the expected calibration error

On binary-labelled data (the real FAILURE release's annotation files carry only success/failure) a classifier
is scored as that detector (`scored_as`: detect); a cascade run is refused there.

Another split file's test part may be evaluated instead (`split`: several monitors on the very same
recordings); one that the run trained or validated on is refused, as far as its own split.json tells.

A cascade run (failure type given failure) evaluated with a detection run (`detector`) also reports the
cascade as a whole: the detector decides success/failure, the cascade model names the failure.

The per-frame part of the network (`frame_stem`) is computed once per recording and frame, and reused for
every sampling and fraction, as the streaming monitor does.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from monitor.cache import EpisodeFeatures, FeatureCache
from monitor.checkpoint import Checkpoint, load_checkpoint
from monitor.dataset import audio_input, audio_windows_heard, frame_indices, observed_label, until_fraction
from monitor.features import FeatureConfig
from monitor.fileio import atomic_write
from monitor.labels import ANY_FAILURE, CLASSES, DETECT, UNTYPED_FAILURE, in_task, task_target
from monitor.plots import write_plots
from monitor.recordings import Recording, RecordSet
from monitor.runs import read_train_config, resolve_device, resolve_run, run_data
from monitor.splits import apply_split, load_split

FRACTIONS = tuple(round(0.1 * i, 1) for i in range(1, 11))


@dataclass
class EvalConfig:
    """One evaluation (`fino-twin evaluate`)."""

    run: Path
    """A run folder (its best.pt, else last.pt) or a checkpoint file inside one."""
    data: Path | None = None
    """Data folder; default the run's training data. A folder that holds none of the run's test split
    (another data set) is evaluated whole."""
    split: Path | None = None
    """A split file whose test part is evaluated instead of the run's split.json (e.g. to compare monitors on
    the same recordings); refused when the run's split.json puts any of them in its training or validation."""
    out: Path | None = None
    """Folder for metrics.json and the plots; default the run folder."""
    detector: Path | None = None
    """For a cascade run: the detection run whose verdict gates it (same split)."""
    samplings: int = 50
    """Random frame samplings per test recording for the mean +/- std (the paper: 50)."""
    seed: int = 0
    """Seed of those random samplings."""
    use_cache: bool = True
    """Reuse the run's feature cache."""
    threads: int | None = None
    """torch CPU threads (None: torch's default; 1 is often faster on a busy machine)."""
    device: str = "auto"
    """torch device: "auto" (CUDA when available, else CPU), "cpu", "cuda", ..."""
    progress: bool = True
    """A progress bar over the test recordings."""


class SequencePredictor:
    """Class probabilities of one checkpoint for many input sequences of a recording, sharing frame stems."""

    def __init__(self, ckpt: Checkpoint, chunk: int = 64):
        self.ckpt, self.model, self.mcfg = ckpt, ckpt.model.eval(), ckpt.config
        self.device = next(self.model.parameters()).device
        self.features = FeatureConfig.from_dict(ckpt.features)
        self.chunk = chunk

    @torch.no_grad()
    def predict(
        self,
        feat: EpisodeFeatures,
        requests: list[tuple[float | None, np.random.Generator | None]],
        name: str = "recording",
    ) -> np.ndarray:
        """requests: (until, rng) per sequence (until None: the whole execution; rng None: evenly spaced
        frames) -> (len(requests), num_classes) probabilities. Requests that come to the same frames and
        the same audio are computed once."""
        R = len(requests)
        idx = np.zeros((R, 0), np.int64)
        if self.mcfg.uses_vision:
            try:
                idx = np.stack([frame_indices(feat, self.features, until=u, rng=r) for u, r in requests])
            except ValueError as exc:
                raise ValueError(f"{name}: {exc}") from exc
        heard = np.zeros((R, 1), np.int64)
        if self.mcfg.uses_audio:
            heard[:, 0] = [audio_windows_heard(feat, self.features, until=u) for u, _ in requests]
        _, first, inverse = np.unique(np.hstack([idx, heard]), axis=0, return_index=True, return_inverse=True)
        stems = mfcc = None
        if self.mcfg.uses_vision:
            rows = idx[first]  # (U, T) frames of each distinct sequence
            # a stem depends on its frame and, with frame_delta, on its sequence's first frame
            refs = np.repeat(rows[:, :1], rows.shape[1], axis=1) if self.mcfg.frame_delta else np.zeros_like(rows)
            needed, position = np.unique(np.stack([rows.ravel(), refs.ravel()], axis=1), axis=0, return_inverse=True)

            def frames_of(rows: np.ndarray) -> torch.Tensor:
                return torch.from_numpy(np.asarray(feat.frames[rows], np.float32))[:, self.mcfg.input_channels].to(
                    self.device
                )

            per_frame = []
            for start in range(0, len(needed), self.chunk):
                chunk = needed[start : start + self.chunk]
                ref = frames_of(chunk[:, 1]) if self.mcfg.frame_delta else None  # read only when used
                per_frame.append(self.model.frame_stem(frames_of(chunk[:, 0]), ref))
            stems = torch.cat(per_frame)[torch.from_numpy(position.reshape(rows.shape))]  # (U, T, *stem_shape)
        if self.mcfg.uses_audio:
            mfcc = torch.from_numpy(
                np.stack([audio_input(feat, self.features, until=requests[i][0], name=name) for i in first])
            ).to(self.device)
        logits = []
        for start in range(0, len(first), self.chunk):
            part = slice(start, start + self.chunk)
            logits.append(
                self.model.forward_from_stem(
                    None if stems is None else stems[part], None if mfcc is None else mfcc[part]
                )
            )
        return torch.softmax(torch.cat(logits), dim=1).cpu().numpy()[inverse.reshape(-1)]


def summary(y_true, y_pred, labels: tuple[str, ...]) -> dict:
    """Weighted precision/recall/F1 (by class support, as the paper), accuracy, per-class report, confusion."""
    from sklearn.metrics import accuracy_score, classification_report, confusion_matrix, precision_recall_fscore_support

    ids = list(range(len(labels)))
    p, r, f, _ = precision_recall_fscore_support(y_true, y_pred, labels=ids, average="weighted", zero_division=0)
    return {
        "precision": float(p),
        "recall": float(r),
        "f1": float(f),
        "accuracy": float(accuracy_score(y_true, y_pred)),
        "n": int(len(y_true)),
        "report": classification_report(
            y_true, y_pred, labels=ids, target_names=list(labels), output_dict=True, zero_division=0
        ),
        "confusion_matrix": confusion_matrix(y_true, y_pred, labels=ids).tolist(),
    }


def calibration(probs: np.ndarray, y_true: np.ndarray, bins: int = 10) -> dict:
    """Expected calibration error of the top-class probability and the reliability diagram's bins."""
    confidence, correct = probs.max(axis=1), (probs.argmax(axis=1) == y_true)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(confidence, edges[1:-1], right=True), 0, bins - 1)
    table, ece = [], 0.0
    for b in range(bins):
        inside = which == b
        if inside.any():
            conf, acc = float(confidence[inside].mean()), float(correct[inside].mean())
            ece += inside.mean() * abs(acc - conf)
            table.append(
                {
                    "low": float(edges[b]),
                    "high": float(edges[b + 1]),
                    "count": int(inside.sum()),
                    "confidence": conf,
                    "accuracy": acc,
                }
            )
    return {"ece": float(ece), "bins": table}


def evaluate(
    run: Path,
    data: Path | None = None,
    *,
    split: Path | None = None,
    out: Path | None = None,
    detector: Path | None = None,
    samplings: int = 50,
    seed: int = 0,
    use_cache: bool = True,
    threads: int | None = None,
    device: str = "auto",
    progress: bool = True,
) -> dict:
    """Evaluate a run on its test split (see the module docstring and EvalConfig); returns what
    metrics.json holds. `progress`: a progress bar over the test recordings."""
    if threads:
        torch.set_num_threads(threads)
    if samplings < 1:
        raise ValueError(f"samplings must be >= 1, got {samplings}")
    run_dir, ckpt_path = resolve_run(run)
    device = resolve_device(device)
    ckpt = load_checkpoint(ckpt_path, map_location=device)
    predictor = SequencePredictor(ckpt)
    gate = None
    if detector is not None:
        if ckpt.task != "cascade":
            raise ValueError(f"--detector gates a cascade run, but {ckpt_path} is a {ckpt.task!r} run")
        gate_dir, gate_path = resolve_run(detector)
        gate = SequencePredictor(load_checkpoint(gate_path, map_location=device))
        if gate.ckpt.task != "detect":
            raise ValueError(f"detector {gate_path} is a {gate.ckpt.task!r} run, not a detection run")
        if split is None:
            _same_test_split(run_dir, gate_dir)

    need_audio = predictor.mcfg.uses_audio or (gate is not None and gate.mcfg.uses_audio)
    data, recset, cache_root = run_data(run_dir, data, need_audio=need_audio, use_cache=use_cache)
    test, test_source = _test_records(run_dir, recset, split, also_unseen_by=None if gate is None else gate_dir)
    records = [r for r in test if gate is not None or in_task(ckpt.task, r.label)]
    if not records:
        raise ValueError(f"the test set of {run_dir} on {data} has no recording for task {ckpt.task!r}")
    cache = FeatureCache(cache_root, predictor.features)

    rows = _predict_all(predictor, cache, records, samplings, seed, progress)
    # Binary labels (the real FAILURE release's annotations carry only success/failure): a classifier is scored
    # as the detector the recovery loop reads it as, failure when p(success) < 0.5.
    untyped = any(r.label == UNTYPED_FAILURE for r in records)
    if untyped and ckpt.task == "cascade":
        raise ValueError(
            f"{data} labels its failures only as failures (no failure type): a cascade run, which names the type, "
            "cannot be scored on it; evaluate a detect or classify run"
        )
    scored_as = "detect" if untyped and ckpt.task == "classify" else ckpt.task
    if scored_as != ckpt.task:
        rows = {k: (as_detection(v) if k in ("full", "fractions", "samplings") else v) for k, v in rows.items()}
    task_mask = np.array([in_task(scored_as, r.label) for r in records])
    y_true = np.array([task_target(scored_as, r.label) for r in np.array(records, dtype=object)[task_mask]])
    labels = DETECT if scored_as == "detect" else ckpt.labels
    full = rows["full"][task_mask]
    metrics = {
        "run": str(run_dir),
        "checkpoint": str(ckpt_path),
        "task": ckpt.task,
        "scored_as": scored_as,
        "modalities": ckpt.config.modalities,
        "labels": list(labels),
        "data": str(data),
        "test_set": {
            "source": test_source,
            "n": int(task_mask.sum()),
            "skipped_no_audio": len(recset.skipped_no_audio),
        },
        **summary(y_true, full.argmax(1), labels),
        "calibration": calibration(full, y_true),
        "temperature": float(ckpt.model.temperature),
    }
    metrics["ece"] = metrics["calibration"]["ece"]
    actions = np.array([r.action for r in records])[task_mask]
    metrics["by_action"] = {  # where the monitor errs: each action's own F1 and confusion over the same labels
        action: {
            k: v
            for k, v in summary(y_true[actions == action], full[actions == action].argmax(1), labels).items()
            if k in ("f1", "accuracy", "n", "confusion_matrix")
        }
        for action in sorted(set(actions))
    }
    if scored_as == "classify":  # the verdict as the recovery loop reads it: failure when p(success) < 0.5
        metrics["as_detection"] = summary((y_true != 0).astype(int), (full[:, 0] < 0.5).astype(int), DETECT)
    metrics["fraction_curve"] = [
        {
            "fraction": f,
            **{
                k: v
                for k, v in summary(y_true, rows["fractions"][i][task_mask].argmax(1), labels).items()
                if k in ("precision", "recall", "f1", "accuracy")
            },
        }
        for i, f in enumerate(FRACTIONS)
    ]
    if ckpt.task != "cascade":  # against what had happened by then: the verdict a recovery policy acts on
        horizon = (read_train_config(run_dir) or {}).get("anticipation_s", 0.0)
        targets = {"f1_so_far": 0.0, **({"f1_anticipated": horizon} if horizon > 0 else {})}
        for i, point in enumerate(metrics["fraction_curve"]):
            for key, ahead in targets.items():  # f1_anticipated: against what happened by then + the run's horizon
                expected = [
                    task_target(scored_as, observed_label(r.label, r.onset_s, until, ahead))
                    for r, until in zip(records, rows["untils"][:, i])
                ]
                point[key] = summary(np.array(expected), rows["fractions"][i].argmax(1), labels)["f1"]
        if horizon > 0:
            metrics["anticipation_s"] = horizon
    per_sampling = [summary(y_true, rows["samplings"][s][task_mask].argmax(1), labels) for s in range(samplings)]
    metrics["sampling"] = {
        "n": samplings,
        "seed": seed,
        **{
            k: {
                "mean": float(np.mean([m[k] for m in per_sampling])),
                "std": float(np.std([m[k] for m in per_sampling])),
            }
            for k in ("precision", "recall", "f1")
        },
    }
    onsets = rows["onset_fraction"][task_mask]
    onsets = onsets[np.isfinite(onsets)]
    if onsets.size:  # where in the execution the failures' evidence appeared (native onset_s, FAILURE `start`)
        metrics["onset_fraction"] = {"median": float(np.median(onsets)), "n": int(onsets.size)}
    if gate is not None:
        gate_rows = _predict_all(gate, FeatureCache(cache_root, gate.features), records, 0, seed, progress)
        failed = gate_rows["full"].argmax(1) == 1
        predicted = np.where(failed, 1 + rows["full"].argmax(1), 0)  # CLASSES = ("success", *FAILURES)
        truth = np.array([task_target("classify", r.label) for r in records])
        metrics["cascade_pipeline"] = {"detector": str(gate_dir), **summary(truth, predicted, CLASSES)}

    out_dir = run_dir if out is None else Path(out)
    metrics["plots"] = write_plots(out_dir, metrics, per_sampling)
    atomic_write(out_dir / "metrics.json", json.dumps(metrics, indent=1))
    return metrics


def as_detection(probs: np.ndarray) -> np.ndarray:
    """Class probabilities (..., 6) as (p(success), p(failure)) (..., 2)."""
    return np.stack([probs[..., 0], 1.0 - probs[..., 0]], axis=-1)


def scored_view(probs: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Probabilities and targets as they can be scored: a detector's where some targets are failures of unknown
    type (`ANY_FAILURE`), the classes' otherwise."""
    targets = np.asarray(targets)
    if (targets == ANY_FAILURE).any():
        return as_detection(probs), (targets != 0).astype(int)
    return probs, targets


def _predict_all(
    predictor: SequencePredictor,
    cache: FeatureCache,
    records: list[Recording],
    samplings: int,
    seed: int,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """full (N, C); fractions (len(FRACTIONS), N, C); samplings (samplings, N, C); onset_fraction (N,) (NaN:
    unknown); untils (N, len(FRACTIONS)): the sim time each fraction was observed up to."""
    from tqdm import tqdm

    full, fractions, sampled, onsets, untils = [], [], [], [], []
    for i, rec in enumerate(tqdm(records, desc="evaluating", unit="rec", leave=False, disable=not progress)):
        feat = cache.features(rec)
        span = feat.frame_t[-1] - feat.frame_t[0]
        onsets.append(np.nan if rec.onset_s is None or span <= 0 else (rec.onset_s - feat.frame_t[0]) / span)
        untils.append([until_fraction(feat, f) for f in FRACTIONS])
        # 100% is the whole recording: its sound goes on past the last frame, where `until` would cut it
        requests = [(None, None)] + [(None if f == 1.0 else until, None) for f, until in zip(FRACTIONS, untils[-1])]
        requests += [(None, np.random.default_rng([seed, s, i])) for s in range(samplings)]
        probs = predictor.predict(feat, requests, name=rec.id)
        full.append(probs[0])
        fractions.append(probs[1 : 1 + len(FRACTIONS)])
        sampled.append(probs[1 + len(FRACTIONS) :])
    return {
        "full": np.stack(full),
        "fractions": np.stack(fractions, axis=1),
        "samplings": np.stack(sampled, axis=1),
        "onset_fraction": np.array(onsets, np.float64),
        "untils": np.array(untils, np.float64),
    }


def _test_records(
    run_dir: Path, recset: RecordSet, split_path: Path | None = None, also_unseen_by: Path | None = None
) -> tuple[list[Recording], str]:
    """The run's test split in this data folder; the whole folder if it holds none of it (another data set).
    With `split_path`, that file's test part, which neither the run nor `also_unseen_by` (a gating
    detector's run) may have trained or validated on."""
    if split_path is not None:
        split = load_split(split_path)
        runs = filter(None, (run_dir, also_unseen_by))
        unchecked = [str(d) for d in runs if not _refuse_seen(d, split["test"], split_path)]
        note = f" (not checked against the training of {', '.join(unchecked)}: no split.json)" if unchecked else ""
        return apply_split(recset, split, split_path)["test"], f"test split of {split_path}{note}"
    split_path = run_dir / "split.json"
    if not split_path.exists():
        return recset.records, f"all of {recset.root} (the run has no split.json)"
    split = load_split(split_path)
    known = set(recset.by_id()) | set(recset.skipped_no_audio)
    if not any(i in known for i in split["test"]):
        return recset.records, f"all of {recset.root} (none of the run's split is in it)"
    return apply_split(recset, split, split_path)["test"], f"test split of {split_path}"


def _refuse_seen(run_dir: Path, test_ids: list[str], split_path: Path) -> bool:
    """Refuse test recordings that the run trained or validated on; False when its split is unknown (e.g. a
    checkpoint copied out of its run folder)."""
    own = run_dir / "split.json"
    if not own.exists():
        return False
    seen = {i for part in ("train", "val") for i in load_split(own)[part]}
    leaked = [i for i in test_ids if i in seen]
    if leaked:
        raise ValueError(
            f"{len(leaked)} of the test recordings of {split_path} are in the training or validation "
            f"part of {own}, e.g. {leaked[:3]}: the score would flatter {run_dir}"
        )
    return True


def _same_test_split(run_dir: Path, gate_dir: Path) -> None:
    a, b = run_dir / "split.json", gate_dir / "split.json"
    if a.exists() and b.exists() and set(load_split(a)["test"]) != set(load_split(b)["test"]):
        raise ValueError(
            f"{run_dir} and its detector {gate_dir} have different test splits; train the cascade with --split {b}"
        )


def print_summary(metrics: dict) -> None:
    """A short human-readable summary of evaluate()'s result."""
    print(
        f"{metrics['task']} / {metrics['modalities']} on {metrics['test_set']['n']} test recordings "
        f"({metrics['test_set']['source']})"
    )
    if metrics.get("scored_as", metrics["task"]) != metrics["task"]:
        print("  scored as a detector (failure when p(success) < 0.5): the data's labels are only success/failure")
    print(
        f"  weighted precision {metrics['precision']:.4f}  recall {metrics['recall']:.4f}  F1 {metrics['f1']:.4f}  "
        f"accuracy {metrics['accuracy']:.4f}  ECE {metrics['ece']:.4f} (temperature {metrics['temperature']:.3g})"
    )
    print("  F1 by action: " + "  ".join(f"{a} {m['f1']:.3f} (n={m['n']})" for a, m in metrics["by_action"].items()))
    s = metrics["sampling"]
    print(f"  {s['n']} random samplings: F1 {s['f1']['mean']:.4f} +/- {s['f1']['std']:.4f}")
    curve = metrics["fraction_curve"]
    print("  F1 by execution observed: " + "  ".join(f"{int(100 * c['fraction'])}% {c['f1']:.3f}" for c in curve))
    if "f1_so_far" in curve[0]:
        print(
            "  ... against what had happened by then: "
            + "  ".join(f"{int(100 * c['fraction'])}% {c['f1_so_far']:.3f}" for c in curve)
        )
    if "f1_anticipated" in curve[0]:
        print(
            f"  ... or would within {metrics['anticipation_s']:g} s: "
            + "  ".join(f"{int(100 * c['fraction'])}% {c['f1_anticipated']:.3f}" for c in curve)
        )
    if "as_detection" in metrics:
        d = metrics["as_detection"]
        print(
            f"  read as detection (failure when p(success) < 0.5): weighted F1 {d['f1']:.4f}  accuracy {d['accuracy']:.4f}"
        )
    if "cascade_pipeline" in metrics:
        print(f"  cascade (detector + type): weighted F1 {metrics['cascade_pipeline']['f1']:.4f}")
    for name, path in metrics["plots"].items():
        print(f"  {name}: {path}")
