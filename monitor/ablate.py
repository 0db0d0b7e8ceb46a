"""The paper's Table III on a data folder: the five modality variants for detection and classification,
with the majority-class and MFCC-SVM baselines, beside the published numbers.

All variants use one split, made over the recordings that have audio (so that every row is scored on the
same test recordings), saved as <out>/split.json. Each variant is an ordinary run folder
<out>/<task>-<modalities>/ (resumable, evaluable on its own); the table goes to <out>/table3.md and
<out>/table3.json.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from monitor.baselines import run_baselines
from monitor.cache import FeatureCache, default_cache_root
from monitor.evaluate import evaluate
from monitor.features import FeatureConfig
from monitor.fileio import atomic_write
from monitor.labels import MODALITIES, TABLE_TASKS
from monitor.recordings import load_records
from monitor.splits import apply_split, load_split, make_split, save_split
from monitor.train import TrainConfig, model_config, train

PAPER_TABLE_III = {
    # Inceoglu et al., Table III (extended FAILURE data set, test split): (Pr, Re, F1)
    "rgb": {"detect": (0.7667, 0.7567, 0.7617), "classify": (0.6924, 0.6216, 0.6551)},
    "depth": {"detect": (0.6898, 0.6756, 0.6826), "classify": (0.7302, 0.6486, 0.6869)},
    "rgbd": {"detect": (0.7817, 0.7567, 0.7690), "classify": (0.6846, 0.6756, 0.6801)},
    "audio": {"detect": (0.6801, 0.6486, 0.6640), "classify": (0.7475, 0.6216, 0.6788)},
    "rgbda": {"detect": (0.8665, 0.8648, 0.8656), "classify": (0.8085, 0.7837, 0.7959)},
}
ROW_NAMES = {
    "rgb": "FINO-Net-RGB",
    "depth": "FINO-Net-D",
    "rgbd": "FINO-Net-RGB-D",
    "audio": "FINO-Net-A",
    "rgbda": "FINO-Net-RGB-D-A",
    "majority": "Majority class",
    "mfcc_svm": "MFCC statistics + SVM",
    "change_trees": "Frame change + MFCC trees (not in the paper)",
}


@dataclass
class AblateConfig:
    """One ablation (`fino-twin ablate`)."""

    data: Path
    """A native or FAILURE-layout data folder."""
    out: Path = Path("runs/ablate")
    """Folder of the variant runs, the shared split and the table."""
    epochs: int = 40
    """Most epochs per variant (early stopping on validation F1 may end sooner)."""
    seed: int = 0
    """Seed of the split, of every run and of the evaluation's samplings."""
    config: str = "compact"
    """Model preset of every variant: "compact" or "paper"."""
    patience: int = 10
    """Early-stopping patience, epochs."""
    batch_size: int = 8
    """Sequences per optimizer step."""
    samplings: int = 50
    """Random frame samplings in each evaluation (Table IV)."""
    modalities: tuple[str, ...] = MODALITIES
    """Variants to train (all five for the full table)."""
    tasks: tuple[str, ...] = TABLE_TASKS
    """Tasks to train each variant for (both for the full table)."""
    class_weights: str = "balanced"
    """Loss weighting of every variant (`TrainConfig.class_weights`). Balanced, because without it a detector
    on the twin's mixes (70% failures) settles on answering "failure" (see docs/experiments.md)."""
    model_overrides: dict = field(default_factory=dict)
    """FinoNetConfig fields to change from the preset in every variant."""
    threads: int | None = None
    """torch CPU threads (None: torch's default)."""
    device: str = "auto"
    """torch device of training and evaluation ("auto": CUDA when available)."""
    progress: bool = True
    """Show progress bars."""

    def __post_init__(self) -> None:
        for name, given, valid in (("modalities", self.modalities, MODALITIES), ("tasks", self.tasks, TABLE_TASKS)):
            unknown = [v for v in given if v not in valid]
            if unknown or not given:
                raise ValueError(f"AblateConfig.{name}: unknown {unknown or 'none given'}; valid: {', '.join(valid)}")


def ablate(cfg: AblateConfig) -> dict:
    """Train and evaluate every variant (resuming finished ones), run the baselines, write Table III."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    recset = load_records(cfg.data, need_audio=True)
    if recset.skipped_no_audio:
        print(f"{len(recset.skipped_no_audio)} recording(s) without audio left out of every variant")
    split_path = out / "split.json"
    if not split_path.exists():
        save_split(split_path, make_split(recset.records, cfg.seed), seed=cfg.seed, data=cfg.data)
    parts = apply_split(recset, load_split(split_path), split_path)

    results: dict[str, dict[str, dict]] = {}
    for task in cfg.tasks:
        for modalities in cfg.modalities:
            tcfg = TrainConfig(
                data=cfg.data,
                task=task,
                modalities=modalities,
                config=cfg.config,
                epochs=cfg.epochs,
                out=out / f"{task}-{modalities}",
                seed=cfg.seed,
                batch_size=cfg.batch_size,
                patience=cfg.patience,
                split=split_path,
                class_weights=cfg.class_weights,
                model_overrides=cfg.model_overrides,
                threads=cfg.threads,
                device=cfg.device,
                progress=cfg.progress,
            )
            print(f"== {task} / {modalities} ==")
            m = evaluate(
                train(tcfg),
                samplings=cfg.samplings,
                seed=cfg.seed,
                threads=cfg.threads,
                device=cfg.device,
                progress=cfg.progress,
            )
            results.setdefault(modalities, {})[task] = (
                _scores(m)
                | {"sampling_f1": m["sampling"]["f1"], "ece": m["ece"], "run": m["run"]}
                | ({"as_detection_f1": m["as_detection"]["f1"]} if "as_detection" in m else {})
            )
        cache = FeatureCache(default_cache_root(cfg.data), _features(cfg))
        for name, scores in run_baselines(parts, task, cache, cfg.seed).items():
            results.setdefault(name, {})[task] = _scores(scores)

    table = {
        "data": str(cfg.data),
        "config": cfg.config,
        "seed": cfg.seed,
        "split": str(split_path),
        "test_recordings": len(parts["test"]),
        "skipped_no_audio": len(recset.skipped_no_audio),
        "ours": results,
        "paper": {
            m: {t: dict(zip(("precision", "recall", "f1"), v)) for t, v in row.items()}
            for m, row in PAPER_TABLE_III.items()
        },
        "fusion_beats_single_modalities": {
            t: all(results["rgbda"][t]["f1"] > results[m][t]["f1"] for m in ("rgb", "depth", "rgbd", "audio"))
            for t in cfg.tasks
            if all(m in results for m in ("rgb", "depth", "rgbd", "audio", "rgbda"))
        },
    }
    atomic_write(out / "table3.json", json.dumps(table, indent=1))
    atomic_write(out / "table3.md", table3_markdown(table))
    print(table3_markdown(table))
    return table


def _scores(m: dict) -> dict:
    return {k: m[k] for k in ("precision", "recall", "f1")}


def _features(cfg: AblateConfig):
    """The preprocessing settings of the runs (the baselines share their MFCC cache)."""
    return FeatureConfig.from_model(
        model_config(
            TrainConfig(
                data=cfg.data, task="detect", modalities="audio", config=cfg.config, model_overrides=cfg.model_overrides
            )
        )
    )


def table3_markdown(table: dict) -> str:
    """Our Pr/Re/F1 per variant and task, each beside the paper's."""
    lines = [
        f"Table III on `{table['data']}` ({table['config']} model, seed {table['seed']}, "
        f"{table['test_recordings']} test recordings); paper: Inceoglu et al., extended FAILURE data set.",
        "",
        "| Network | Det. Pr | Det. Re | Det. F1 | paper Det. F1 | Cls. Pr | Cls. Re | Cls. F1 | paper Cls. F1 "
        "| Cls. read as Det. F1 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in [*MODALITIES, "majority", "mfcc_svm", "change_trees"]:
        if row not in table["ours"]:
            continue
        cells = [ROW_NAMES[row]]
        for task in TABLE_TASKS:
            ours = table["ours"][row].get(task)
            cells += [f"{ours[k]:.4f}" for k in ("precision", "recall", "f1")] if ours else ["-"] * 3
            paper = table["paper"].get(row, {}).get(task)
            cells.append(f"{paper['f1']:.4f}" if paper else "-")
        as_detection = table["ours"][row].get("classify", {}).get("as_detection_f1")
        cells.append(f"{as_detection:.4f}" if as_detection is not None else "-")
        lines.append("| " + " | ".join(cells) + " |")
    fusion = table["fusion_beats_single_modalities"]
    if fusion:
        lines += [
            "",
            "RGB-D-A beats every single modality: "
            + ", ".join(f"{t} {'yes' if v else 'no'}" for t, v in fusion.items()),
        ]
    lines += ["", "Cls. read as Det.: the classifier's verdict scored as detection (failure when p(success) < 0.5)."]
    return "\n".join(lines) + "\n"
