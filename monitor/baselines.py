"""Three reference points for the FINO-Net numbers, on the same split:

- the majority class of the training set;
- the authors' earlier approach (Inceoglu et al. 2018): MFCC statistics (mean and standard deviation of
  each coefficient over the clip) classified by a support vector machine (scikit-learn, RBF kernel);
- frame change + MFCC trees: how much, where and in which colour the view changed between the first and
  the last frame of the network's own evaluation sequence, with the MFCC statistics, classified by
  gradient-boosted trees (scikit-learn). Not from the paper: a measure of how much of the answer a few
  engineered numbers already hold, so that a network below it is known to be short of data or capacity.
"""

from __future__ import annotations

import numpy as np

from monitor.cache import FeatureCache
from monitor.dataset import frame_indices
from monitor.evaluate import summary
from monitor.labels import in_task, task_labels, task_target
from monitor.recordings import Recording


def mfcc_stats(windows: np.ndarray) -> np.ndarray:
    """(W, n_mfcc) raw MFCC windows of a clip -> (2 * n_mfcc,) per-coefficient mean then std."""
    if windows is None or len(windows) == 0:
        raise ValueError("a clip without a complete MFCC window has no statistics")
    return np.concatenate([windows.mean(axis=0), windows.std(axis=0)])


CHANGE_LEVELS = (0.06, 0.12, 0.24, 0.4)
"""Colour change thresholds (mean |delta| over R, G, B, in [0, 1]) of the frame-change statistics."""
DEPTH_LEVELS_M = (0.01, 0.02, 0.04)
"""Depth change thresholds (m, either sign) of the frame-change statistics."""


def frame_change(first: np.ndarray, last: np.ndarray, depth_max_m: float) -> np.ndarray:
    """Two preprocessed frames (4, S, S: R, G, B in [0, 1], depth / depth_max_m) -> (19,) change statistics:
    the fraction of pixels whose colour changed past each of CHANGE_LEVELS, whose depth rose or fell past
    each of DEPTH_LEVELS_M (where both frames have a reading), the spread (row and column std / S) of the
    changed pixels, and their mean signed colour change per channel."""
    first, last = np.asarray(first, np.float32), np.asarray(last, np.float32)
    colour = last[:3] - first[:3]
    change = np.abs(colour).mean(axis=0)
    valid = (first[3] > 0) & (last[3] > 0)
    depth = np.where(valid, (last[3] - first[3]) * depth_max_m, 0.0)
    moved = change > CHANGE_LEVELS[1]
    rows, cols = np.nonzero(moved)
    side = change.shape[0]
    return np.array(
        [
            *((change > t).mean() for t in CHANGE_LEVELS),
            *((depth > t).mean() for t in DEPTH_LEVELS_M),
            *((depth < -t).mean() for t in DEPTH_LEVELS_M),
            rows.std() / side if rows.size else 0.0,
            cols.std() / side if cols.size else 0.0,
            *(colour[:, moved].mean(axis=1) if moved.any() else np.zeros(3)),
            *(np.abs(colour).mean(axis=(1, 2))),
            float(valid.mean()),
        ],
        dtype=np.float64,
    )


def frame_change_trees(
    train_x: np.ndarray,
    train_y: list[int],
    test_x: np.ndarray,
    test_y: list[int],
    labels: tuple[str, ...],
    seed: int = 0,
) -> dict:
    """Frame-change and MFCC statistics into gradient-boosted trees."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    model = HistGradientBoostingClassifier(max_iter=200, learning_rate=0.05, random_state=seed)
    model.fit(train_x, train_y)
    return summary(test_y, model.predict(test_x).tolist(), labels)


def majority(train_targets: list[int], test_targets: list[int], labels: tuple[str, ...]) -> dict:
    """Predict the training set's most frequent class for every test recording."""
    most = int(np.bincount(train_targets, minlength=len(labels)).argmax())
    return {"predicts": labels[most], **summary(test_targets, [most] * len(test_targets), labels)}


def mfcc_svm(
    train_x: np.ndarray,
    train_y: list[int],
    test_x: np.ndarray,
    test_y: list[int],
    labels: tuple[str, ...],
    seed: int = 0,
) -> dict:
    """Standardised MFCC statistics into an RBF SVM."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    model = make_pipeline(StandardScaler(), SVC(kernel="rbf", C=1.0, gamma="scale", random_state=seed))
    model.fit(train_x, train_y)
    return summary(test_y, model.predict(test_x).tolist(), labels)


def run_baselines(parts: dict[str, list[Recording]], task: str, cache: FeatureCache, seed: int = 0) -> dict:
    """The baselines for a task on a split (train + val to fit, test to score)."""
    labels = task_labels(task)
    fit = [r for r in parts["train"] + parts["val"] if in_task(task, r.label)]
    test = [r for r in parts["test"] if in_task(task, r.label)]
    if not fit or not test:
        raise ValueError(f"the split has no {'training' if not fit else 'test'} recording for task {task!r}")
    fit_y, test_y = [task_target(task, r.label) for r in fit], [task_target(task, r.label) for r in test]
    out = {"majority": majority(fit_y, test_y, labels)}
    if len(set(fit_y)) < 2:
        raise ValueError(f"the SVM baseline needs two classes in the training split of task {task!r}")

    def stats(records):
        return np.stack([mfcc_stats(_mfcc_of(cache, r)) for r in records])

    out["mfcc_svm"] = mfcc_svm(stats(fit), fit_y, stats(test), test_y, labels, seed)

    def change(records):
        rows = []
        for r in records:
            feat = cache.features(r)
            idx = frame_indices(feat, cache.cfg)  # the network's evaluation sequence
            rows.append(frame_change(feat.frames[idx[0]], feat.frames[idx[-1]], cache.cfg.depth_max_m))
        return np.stack(rows)

    out["change_trees"] = frame_change_trees(
        np.hstack([change(fit), stats(fit)]), fit_y, np.hstack([change(test), stats(test)]), test_y, labels, seed
    )
    return out


def _mfcc_of(cache: FeatureCache, rec: Recording) -> np.ndarray:
    windows = cache.features(rec).mfcc
    if windows is None:
        raise ValueError(f"{rec.id} has no audio; the MFCC-SVM baseline needs it")
    if len(windows) == 0:
        raise ValueError(f"{rec.id}: audio shorter than one MFCC window")
    return windows
