"""The figures of an evaluation, drawn from its metrics (matplotlib, headless): confusion matrices, F1
against the share of the execution observed, the spread over frame samplings and the reliability diagram."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from monitor.fileio import atomic_path
from monitor.labels import CLASSES


def write_plots(out_dir: Path, metrics: dict, per_sampling: list[dict]) -> dict[str, str]:
    """Write the PNG figures of an `evaluate` result into `out_dir`; returns their paths by name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.metrics import ConfusionMatrixDisplay

    title = f"{metrics['task']} / {metrics['modalities']}"
    paths = {}

    fig, ax = plt.subplots(figsize=(5.5, 5))
    ConfusionMatrixDisplay(np.array(metrics["confusion_matrix"]), display_labels=metrics["labels"]).plot(
        ax=ax, colorbar=False, xticks_rotation=45
    )
    ax.set_title(f"{title}: weighted F1 {metrics['f1']:.3f}")
    paths["confusion_matrix"] = _save(fig, out_dir / "confusion_matrix.png")

    fig, ax = plt.subplots(figsize=(5.5, 4))
    curve = metrics["fraction_curve"]
    observed = [100 * c["fraction"] for c in curve]
    ax.plot(observed, [c["f1"] for c in curve], marker="o", label="weighted F1")
    ax.plot(observed, [c["precision"] for c in curve], ls="--", alpha=0.6, label="precision")
    ax.plot(observed, [c["recall"] for c in curve], ls=":", alpha=0.6, label="recall")
    so_far = {
        "f1_so_far": ("s", "weighted F1 against what had happened by then"),
        "f1_anticipated": ("^", f"... or would within {metrics.get('anticipation_s', 0):g} s (the run's horizon)"),
    }
    for key, (marker, label) in so_far.items():
        if key in curve[0]:
            ax.plot(observed, [c[key] for c in curve], marker=marker, alpha=0.8, label=label)
    if "onset_fraction" in metrics:
        ax.axvline(100 * metrics["onset_fraction"]["median"], color="tab:red", alpha=0.5, label="median failure onset")
    ax.set(xlabel="execution observed (%)", ylabel="score", ylim=(0, 1.02), title=f"{title}: on-demand prediction")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    paths["f1_vs_fraction"] = _save(fig, out_dir / "f1_vs_fraction.png")

    fig, ax = plt.subplots(figsize=(5.5, 4))
    f1s = [m["f1"] for m in per_sampling]
    mean, std = metrics["sampling"]["f1"]["mean"], metrics["sampling"]["f1"]["std"]
    ax.hist(f1s, bins=min(20, max(5, len(f1s) // 3)), color="tab:blue", alpha=0.7)
    ax.axvline(mean, color="k", label=f"mean {mean:.3f}")
    ax.axvspan(mean - std, mean + std, color="k", alpha=0.15, label=f"+/- std {std:.3f}")
    ax.set(xlabel="weighted F1", ylabel="samplings", title=f"{title}: {len(f1s)} random frame samplings")
    ax.legend()
    paths["sampling"] = _save(fig, out_dir / "sampling.png")

    fig, ax = plt.subplots(figsize=(5, 5))
    bins = metrics["calibration"]["bins"]
    ax.plot([0, 1], [0, 1], color="gray", ls="--", label="perfect calibration")
    ax.bar(
        [(b["low"] + b["high"]) / 2 for b in bins],
        [b["accuracy"] for b in bins],
        width=[b["high"] - b["low"] for b in bins],
        edgecolor="k",
        alpha=0.7,
        label="accuracy",
    )
    ax.plot(
        [b["confidence"] for b in bins], [b["accuracy"] for b in bins], "o", color="tab:red", label="mean confidence"
    )
    ax.set(
        xlabel="top-class probability",
        ylabel="accuracy",
        xlim=(0, 1),
        ylim=(0, 1),
        title=f"{title}: ECE {metrics['ece']:.3f}",
    )
    ax.legend(loc="upper left")
    paths["reliability"] = _save(fig, out_dir / "reliability.png")

    if "cascade_pipeline" in metrics:
        fig, ax = plt.subplots(figsize=(6, 5.5))
        ConfusionMatrixDisplay(np.array(metrics["cascade_pipeline"]["confusion_matrix"]), display_labels=CLASSES).plot(
            ax=ax, colorbar=False, xticks_rotation=45
        )
        ax.set_title(f"cascade (detector + failure type): F1 {metrics['cascade_pipeline']['f1']:.3f}")
        paths["cascade_confusion_matrix"] = _save(fig, out_dir / "cascade_confusion_matrix.png")
    return paths


def _save(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return str(path)
