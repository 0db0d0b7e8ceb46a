"""Training a FINO-Net: Adam, early stopping on validation weighted F1, seeded, resumable.

A run folder holds everything about one training:

    train_config.json   the TrainConfig it was started with
    split.json          the 70/10/20 split (reused by `evaluate`, and by a resumed run)
    last.pt, best.pt    checkpoints (monitor.checkpoint) after the last epoch and at the best validation F1
    last_state.pt       optimizer state, epoch counters and the early-stopping state beside last.pt
    metrics.jsonl       one JSON object per finished epoch

Starting `train` again on the same folder resumes after the last finished epoch; the randomness of every
epoch derives from (seed, epoch) alone, so a resumed run ends where an unbroken one would.
"""

from __future__ import annotations

import json
import math
import random
import time
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch

from monitor.architecture import FinoNetConfig, preset
from monitor.cache import FeatureCache, default_cache_root
from monitor.calibrate import calibrate, describe
from monitor.checkpoint import load_checkpoint, save_checkpoint
from monitor.dataset import SequenceDataset
from monitor.evaluate import scored_view
from monitor.features import HAND_VIEWS, FeatureConfig
from monitor.fileio import atomic_path, atomic_write
from monitor.labels import ANY_FAILURE, MODALITIES, TASKS, task_labels
from monitor.losses import partial_cross_entropy
from monitor.model import FinoNet
from monitor.recordings import Recording, RecordSet, crop_side, hand_geometry, load_records, needs_audio
from monitor.runs import batches, collate, predict_proba, resolve_device
from monitor.splits import apply_split, load_split, make_split, save_split

LR_SCHEDULES = ("plateau", "cosine")


@dataclass
class TrainConfig:
    """One training run (`fino-twin train`)."""

    data: Path
    """A native or FAILURE-layout data folder."""
    task: str = "detect"
    """"detect" (2 classes), "classify" (6 classes) or "cascade" (failure type, trained on failures only)."""
    modalities: str = "rgbda"
    """"rgb" | "depth" | "rgbd" | "audio" | "rgbda"."""
    config: str = "compact"
    """Model preset: "compact" (CPU default) or "paper" (the published network, GPU scale)."""
    epochs: int = 40
    """Most epochs to train (a resumed run may raise it)."""
    out: Path | None = None
    """Run folder; default runs/<task>-<modalities>-<config>-s<seed>."""
    seed: int = 0
    """Seeds random, numpy and torch, the split and every epoch's sampling and augmentation."""
    batch_size: int = 8
    """Sequences per optimizer step."""
    lr: float | None = None
    """Adam learning rate; default 1e-3 for compact, the paper's 1e-5 for paper."""
    patience: int = 10
    """Stop after this many epochs without a better validation weighted F1 ..."""
    min_epochs: int = 10
    """... but never before this many epochs (a small validation set can make epoch 1 look best)."""
    lr_schedule: str = "plateau"
    """"plateau": cut the rate by `lr_decay` when validation F1 stalls (ReduceLROnPlateau); "cosine": anneal it
    from `lr` to `lr` / 100 over `epochs` (`cosine_factor`; a resumed run with more epochs keeps the curve it
    began on and trains on at the floor), for runs whose validation F1 rises too steadily for a plateau to
    ever cut the rate."""
    lr_patience: int = 4
    """Multiply the learning rate by `lr_decay` after this many epochs without a better validation F1
    (ReduceLROnPlateau): the later epochs then refine rather than wander."""
    lr_decay: float = 0.5
    """Factor of each learning-rate reduction (1 = a constant rate)."""
    class_weights: str = "none"
    """"none", or "balanced": the loss weighs each class by the inverse of its share of the training
    set (a detector on a mix with 28% successes otherwise settles on always answering "failure")."""
    prefixes: float = 0.0
    """Share of training items that are a random first part of an execution, labelled with what had
    happened by then (`SequenceDataset`): 0 trains on whole executions as the paper; ~0.5 makes the
    streaming verdict mid-action mean "failed so far", what a recovery policy acts on."""
    anticipation_s: float = 0.0
    """With `prefixes`: a cut item is labelled with a failure whose onset comes within this many seconds
    after the cut (`observed_label`'s horizon), so that the streaming verdict warns before the failure
    happens (the paper's future work: a pour stopped before it overflows). 0: what had happened by then."""
    hand_view: str = "auto"
    """Whether the network also reads the window around the gripper (`FeatureConfig.hand_window_px`): "auto"
    when the training data carries one (with `init`: as the checkpoint does), "on" (refused on data without),
    or "off"."""
    init: Path | None = None
    """Start from this checkpoint's weights and feature parameters instead of a fresh network (its model
    config must be this run's): fine-tuning, e.g. with other labels. Ignored when the run resumes."""
    calibrate: bool = True
    """When training ends, fit best.pt's temperature on the validation split (`monitor.calibrate`), so its
    probabilities match its accuracy; the argmax, hence the F1, stays as it was."""
    split: Path | None = None
    """An existing split.json to use (e.g. a detection run's, for a cascade); default <out>/split.json,
    made on the first start."""
    cache: Path | None = None
    """Feature cache folder; default <data>/.monitor_cache (a per-user folder if data is read-only)."""
    use_cache: bool = True
    """Cache decoded, preprocessed recordings (decoding is slower than a training step)."""
    threads: int | None = None
    """torch CPU threads (None: torch's default)."""
    device: str = "auto"
    """torch device: "auto" (CUDA when available, else CPU), "cpu", "cuda", "cuda:1", ..."""
    workers: int = 0
    """Data-loading processes (0: load in the training process; more helps a GPU run that decodes
    large frames)."""
    model_overrides: dict = field(default_factory=dict)
    """FinoNetConfig fields to change from the preset (e.g. a tiny model in tests)."""
    feature_overrides: dict = field(default_factory=dict)
    """FeatureConfig fields to change (e.g. occlusion_depth_m)."""
    progress: bool = True
    """Show a tqdm progress bar."""

    def __post_init__(self) -> None:
        self.data = Path(self.data)
        if self.task not in TASKS:
            raise ValueError(f"TrainConfig.task must be one of {TASKS}, got {self.task!r}")
        if self.modalities not in MODALITIES:
            raise ValueError(f"TrainConfig.modalities must be one of {MODALITIES}, got {self.modalities!r}")
        if self.epochs < 1 or self.batch_size < 1 or self.patience < 1 or self.lr_patience < 1:
            raise ValueError("TrainConfig.epochs, batch_size, patience and lr_patience must be >= 1")
        if self.seed < 0:
            raise ValueError(f"TrainConfig.seed must be >= 0, got {self.seed}")
        if self.class_weights not in ("none", "balanced"):
            raise ValueError(f"TrainConfig.class_weights must be 'none' or 'balanced', got {self.class_weights!r}")
        if not 0.0 <= self.prefixes <= 1.0:
            raise ValueError(f"TrainConfig.prefixes must be a share in [0, 1], got {self.prefixes}")
        if not 0.0 <= self.anticipation_s < math.inf:
            raise ValueError(f"TrainConfig.anticipation_s must be finite and >= 0 s, got {self.anticipation_s}")
        if self.anticipation_s > 0 and self.prefixes == 0:
            raise ValueError("TrainConfig.anticipation_s labels cut items: it needs prefixes > 0")
        if self.hand_view not in HAND_VIEWS:
            raise ValueError(f"TrainConfig.hand_view must be one of {HAND_VIEWS}, got {self.hand_view!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"TrainConfig.lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if not 0 < self.lr_decay <= 1:
            raise ValueError(f"TrainConfig.lr_decay must be in (0, 1], got {self.lr_decay}")
        if self.out is None:
            self.out = Path("runs") / f"{self.task}-{self.modalities}-{self.config}-s{self.seed}"
        self.out = Path(self.out)
        self.split = None if self.split is None else Path(self.split)
        self.init = None if self.init is None else Path(self.init)
        self.cache = None if self.cache is None else Path(self.cache)

    @property
    def learning_rate(self) -> float:
        return self.lr if self.lr is not None else (1e-5 if self.config == "paper" else 1e-3)

    def to_json(self) -> dict:
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}


# What may change when a run is resumed; anything else would make a different run.
_RESUMABLE = {
    "epochs",
    "patience",
    "min_epochs",
    "threads",
    "workers",
    "device",
    "progress",
    "cache",
    "use_cache",
    "data",
    "out",
    "calibrate",
}


def seed_everything(seed: int) -> None:
    """cleanrl-style explicit seeding of every generator a run touches."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def model_config(cfg: TrainConfig, views: int = 1) -> FinoNetConfig:
    base = preset(cfg.config, cfg.modalities, len(task_labels(cfg.task)), views)
    try:
        return replace(base, **cfg.model_overrides)
    except TypeError as exc:
        raise ValueError(f"TrainConfig.model_overrides has a field FinoNetConfig lacks: {exc}") from exc


def validation_f1(targets, probs: np.ndarray) -> float:
    """Weighted F1 of the predictions; where some targets are failures of unknown type (`ANY_FAILURE`), of the
    verdict as a detector (failure when p(success) < 0.5), the one score such labels allow."""
    probs, targets = scored_view(probs, targets)
    return weighted_f1(targets, probs.argmax(1), probs.shape[1])


def weighted_f1(y_true, y_pred, num_classes: int) -> float:
    from sklearn.metrics import f1_score

    return float(f1_score(y_true, y_pred, labels=list(range(num_classes)), average="weighted", zero_division=0))


def mfcc_statistics(records: list[Recording], cache: FeatureCache) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Per-coefficient mean and deviation of the raw MFCC windows of the training recordings."""
    windows = [w for r in records if (w := cache.features(r).mfcc) is not None and len(w)]
    if not windows:
        raise ValueError("no training recording has audio; an audio model cannot be trained")
    stacked = np.concatenate(windows).astype(np.float64)
    return tuple(stacked.mean(axis=0).tolist()), tuple(np.maximum(stacked.std(axis=0), 1e-3).tolist())


@dataclass
class RunData:
    """The recordings of a run and its split."""

    recset: RecordSet
    parts: dict[str, list[Recording]]
    """train/val/test recordings."""


def prepare_data(cfg: TrainConfig) -> RunData:
    """Load the recordings, and make (or reuse) the split saved in the run folder."""
    recset = load_records(cfg.data, need_audio=needs_audio(cfg.modalities))
    if recset.skipped_no_audio:
        print(f"{len(recset.skipped_no_audio)} recording(s) without audio skipped (the model needs audio)")
    own = cfg.out / "split.json"
    if cfg.split is not None:
        split = load_split(cfg.split)
        if not own.exists():  # keep a copy beside the run, so that evaluate finds its test set
            atomic_write(own, cfg.split.read_text())
        elif load_split(own) != split:
            raise ValueError(f"{own} (the run's split) differs from --split {cfg.split}; choose another --out")
    elif own.exists():
        split = load_split(own)
    else:
        split = make_split(recset.records, cfg.seed)
        save_split(own, split, seed=cfg.seed, data=cfg.data)
    parts = apply_split(recset, split, cfg.split or own)
    unused = len(recset.records) - sum(map(len, parts.values()))
    if unused:  # e.g. the data set grew after the split was made
        print(
            f"{unused} recording(s) of {cfg.data} are in no part of {cfg.split or own} and are not used "
            f"(`fino-twin split --extend` deals them into it)"
        )
    return RunData(recset, parts)


def feature_cache(cfg: TrainConfig, features: FeatureConfig) -> FeatureCache:
    root = None if not cfg.use_cache else (cfg.cache or default_cache_root(cfg.data))
    return FeatureCache(root, features)


def hand_window(cfg: TrainConfig, run: RunData) -> tuple[int, int] | bool:
    """The hand window the network reads: (side in full-image px, stored side) from the training data, True for
    a fine-tuned checkpoint that reads one (it keeps its own), False for none."""
    if cfg.hand_view == "off" or cfg.modalities == "audio":
        return False
    if cfg.init is not None and cfg.hand_view == "auto":
        return load_checkpoint(cfg.init, map_location="cpu").config.views == 2
    geometry = hand_geometry(run.parts["train"][0])
    if cfg.hand_view == "on" and geometry is None:
        raise ValueError(f"--hand-view on, but the training recordings of {cfg.data} carry no hand window")
    return geometry or False


def train(cfg: TrainConfig) -> Path:
    """Train (or resume) the run `cfg.out`; returns the run folder. best.pt is the early-stopping choice."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    _check_resume(cfg)
    atomic_write(out / "train_config.json", json.dumps(cfg.to_json(), indent=1))
    seed_everything(cfg.seed)
    run = prepare_data(cfg)
    hand = hand_window(cfg, run)
    mcfg = model_config(cfg, 2 if hand else 1)
    labels = task_labels(cfg.task)
    device = resolve_device(cfg.device)

    state_path, last_path = out / "last_state.pt", out / "last.pt"
    resumed = last_path.exists() and state_path.exists()
    if resumed:
        ckpt = load_checkpoint(last_path, map_location=device, expected=mcfg)
        model, features = ckpt.model, FeatureConfig.from_dict(ckpt.features)
        state = torch.load(state_path, weights_only=True)
    else:
        if cfg.init is not None:  # its weights were trained with its feature parameters: keep both
            init = load_checkpoint(cfg.init, map_location=device, expected=mcfg)
            model, features = init.model, FeatureConfig.from_dict(init.features)
            model.temperature.fill_(1.0)  # the loss wants raw logits; calibration comes at the end
        else:
            features = FeatureConfig.from_model(mcfg, **cfg.feature_overrides)
            if isinstance(hand, tuple):  # before the MFCC statistics, which fill the feature cache
                features = replace(features, hand_window_px=hand[0], hand_source_size=hand[1])
            if mcfg.uses_audio:  # normalise MFCCs by the training set's statistics
                mean, std = mfcc_statistics(run.parts["train"], feature_cache(cfg, features))
                features = replace(features, mfcc_mean=mean, mfcc_std=std)
            if mcfg.uses_vision:  # what a live camera must render for the frames to be resized as here
                features = replace(features, source_size=crop_side(run.parts["train"][0], features.region))
            torch.manual_seed(cfg.seed)
            model = FinoNet(mcfg).to(device)
        state = {"epoch": 0, "best_f1": -1.0, "best_epoch": 0, "bad_epochs": 0, "optimizer": None}
    cache = feature_cache(cfg, features)
    train_set = SequenceDataset(
        run.parts["train"],
        cfg.task,
        cfg.modalities,
        cache,
        train=True,
        seed=cfg.seed,
        prefixes=cfg.prefixes,
        anticipation_s=cfg.anticipation_s,
    )
    val_set = SequenceDataset(run.parts["val"], cfg.task, cfg.modalities, cache)
    for name, ds in (("training", train_set), ("validation", val_set)):
        if len(ds) == 0:
            raise ValueError(
                f"the {name} split of {cfg.data} has no recording for task {cfg.task!r}; "
                f"{len(run.recset.records)} recordings are not enough"
            )

    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    if cfg.lr_schedule == "cosine":
        horizon = state.setdefault("lr_horizon", cfg.epochs)  # a resumed run keeps the curve it began on
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda done: cosine_factor(done, horizon))
    else:
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="max", factor=cfg.lr_decay, patience=cfg.lr_patience - 1
        )
    if state["optimizer"] is not None:
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
    history = _read_metrics(out / "metrics.jsonl", upto=state["epoch"])
    if _stops(state, cfg):
        print(f"{out}: already stopped early at epoch {state['epoch']} (best epoch {state['best_epoch']})")
        return out
    if resumed and state["epoch"] < cfg.epochs:
        print(f"{out}: resuming after epoch {state['epoch']}")

    weight = class_weights(train_set.targets, len(labels), device) if cfg.class_weights == "balanced" else None

    def loss_fn(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return partial_cross_entropy(logits, target, weight)

    for epoch in range(state["epoch"] + 1, cfg.epochs + 1):
        started = time.perf_counter()
        seed_everything(cfg.seed * 100_003 + epoch)  # dropout and shuffling of this epoch, independent of resumes
        train_set.epoch = epoch
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(train_set))
        model.train()
        total_loss, correct = 0.0, 0
        progress = _progress(cfg, epoch, len(train_set))
        for items in batches(train_set, cfg.batch_size, order, cfg.workers):
            loss, hits = train_step(model, optimizer, loss_fn, *collate(items, mcfg, device))
            total_loss += loss * len(items)
            correct += hits
            progress.update(len(items))
            progress.set_postfix(loss=f"{loss:.3f}")
        progress.close()
        val_probs = predict_proba(model, val_set, cfg.batch_size)
        val_f1 = validation_f1(val_set.targets, val_probs)
        improved = val_f1 > state["best_f1"]
        state.update(epoch=epoch, bad_epochs=0 if improved else state["bad_epochs"] + 1)
        if improved:
            state.update(best_f1=val_f1, best_epoch=epoch)
        entry = {
            "epoch": epoch,
            "train_loss": total_loss / len(train_set),
            "train_accuracy": correct / len(train_set),
            "val_f1": val_f1,
            "best_val_f1": state["best_f1"],
            "lr": optimizer.param_groups[0]["lr"],
            "seconds": time.perf_counter() - started,
        }
        if cfg.lr_schedule == "plateau":
            scheduler.step(val_f1)
        else:
            scheduler.step()
        extra = {"epoch": epoch, "val_f1": val_f1, "train_config": cfg.to_json()}
        if improved:
            save_checkpoint(
                out / "best.pt",
                model,
                task=cfg.task,
                labels=labels,
                features=features.to_dict(),
                seed=cfg.seed,
                extra=extra,
            )
        save_checkpoint(
            last_path, model, task=cfg.task, labels=labels, features=features.to_dict(), seed=cfg.seed, extra=extra
        )
        resume = {**state, "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict()}
        with atomic_path(state_path) as tmp:
            torch.save(resume, tmp)
        history.append(entry)
        atomic_write(out / "metrics.jsonl", "".join(json.dumps(h) + "\n" for h in history))
        if cfg.progress:
            print(
                f"epoch {epoch}: loss {entry['train_loss']:.4f}  train acc {entry['train_accuracy']:.3f}  "
                f"val F1 {val_f1:.4f}  (best {state['best_f1']:.4f} @ {state['best_epoch']})"
            )
        if _stops(state, cfg):
            print(f"early stop: no better validation F1 for {cfg.patience} epochs")
            break
    if cfg.calibrate:
        fit = calibrate(
            out / "best.pt", cfg.data, batch_size=cfg.batch_size, use_cache=cfg.use_cache, device=cfg.device
        )
        if cfg.progress:
            print(f"calibrated best.pt: {describe(fit)}")
    return out


def cosine_factor(epochs_done: int, horizon: int) -> float:
    """The cosine schedule's share of the initial rate after `epochs_done` epochs: 1 down to 1/100 at `horizon`."""
    return 0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * min(epochs_done, horizon) / horizon))


def class_weights(targets, num_classes: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """Inverse-frequency class weights (scikit-learn's "balanced": n / (classes x count)); absent classes weigh 0."""
    targets = np.asarray(targets, dtype=int)
    targets = targets[targets >= 0]  # failures of unknown type weigh 1 (monitor.losses)
    counts = np.bincount(targets, minlength=num_classes).astype(np.float64)
    weights = np.divide(len(targets), num_classes * counts, out=np.zeros(num_classes), where=counts > 0)
    return torch.tensor(weights, dtype=torch.float32, device=device)


def _stops(state: dict, cfg: TrainConfig) -> bool:
    """Early stopping: `patience` epochs without a better validation F1, and `min_epochs` done."""
    return state["bad_epochs"] >= cfg.patience and state["epoch"] >= cfg.min_epochs


def train_step(
    model: FinoNet,
    optimizer: torch.optim.Optimizer,
    loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    frames: torch.Tensor | None,
    mfcc: torch.Tensor | None,
    target: torch.Tensor,
) -> tuple[float, int]:
    """One Adam step on a batch -> (mean loss, correct predictions)."""
    logits = model(frames, mfcc)
    loss = loss_fn(logits, target)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    predicted = logits.argmax(1)
    right = (predicted == target) | ((target == ANY_FAILURE) & (predicted != 0))
    return loss.item(), int(right.sum())


def _check_resume(cfg: TrainConfig) -> None:
    previous = cfg.out / "train_config.json"
    if not previous.exists():
        return
    old, new = json.loads(previous.read_text()), json.loads(json.dumps(cfg.to_json()))  # tuples as JSON lists
    # A field the run's file lacks was added later: the run had its default (what older code did).
    defaults = {f.name: f.default for f in fields(TrainConfig) if f.default is not MISSING}
    old = {**json.loads(json.dumps({k: v for k, v in defaults.items() if k in new})), **old}
    changed = [k for k in new if k not in _RESUMABLE and old.get(k) != new[k]]
    if changed:
        raise ValueError(
            f"{cfg.out} holds a run with other settings ({', '.join(f'{k}: {old.get(k)!r} -> {new[k]!r}' for k in changed)}); "
            "choose another --out or the same settings to resume it"
        )


def _read_metrics(path: Path, upto: int) -> list[dict]:
    """The epoch log up to the last checkpointed epoch (a crash may have logged no further)."""
    if not path.exists():
        return []
    return [e for line in path.read_text().splitlines() if line.strip() and (e := json.loads(line))["epoch"] <= upto]


def _progress(cfg: TrainConfig, epoch: int, total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc=f"epoch {epoch}/{cfg.epochs}", unit="seq", disable=not cfg.progress, leave=False)
