"""Two reference points for the FINO-Net numbers, on the same split:

- the majority class of the training set;
- the authors' earlier approach (Inceoglu et al. 2018): MFCC statistics (mean and standard deviation of
  each coefficient over the clip) classified by a support vector machine (scikit-learn, RBF kernel).
"""

from __future__ import annotations

import numpy as np

from monitor import data as D
from monitor.evaluate import summary
from monitor.labels import in_task, task_labels, task_target


def mfcc_stats(windows: np.ndarray) -> np.ndarray:
    """(W, n_mfcc) raw MFCC windows of a clip -> (2 * n_mfcc,) per-coefficient mean then std."""
    if windows is None or len(windows) == 0:
        raise ValueError("a clip without a complete MFCC window has no statistics")
    return np.concatenate([windows.mean(axis=0), windows.std(axis=0)])


def majority(train_targets: list[int], test_targets: list[int], labels: tuple[str, ...]) -> dict:
    """Predict the training set's most frequent class for every test recording."""
    most = int(np.bincount(train_targets, minlength=len(labels)).argmax())
    return {"predicts": labels[most], **summary(test_targets, [most] * len(test_targets), labels)}


def mfcc_svm(train_x: np.ndarray, train_y: list[int], test_x: np.ndarray, test_y: list[int],
             labels: tuple[str, ...], seed: int = 0) -> dict:
    """Standardised MFCC statistics into an RBF SVM."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    model = make_pipeline(StandardScaler(), SVC(kernel="rbf", C=1.0, gamma="scale", random_state=seed))
    model.fit(train_x, train_y)
    return summary(test_y, model.predict(test_x).tolist(), labels)


def run_baselines(parts: dict[str, list[D.Recording]], task: str, cache: D.FeatureCache, seed: int = 0) -> dict:
    """Both baselines for a task on a split (train + val to fit, test to score)."""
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
    return out


def _mfcc_of(cache: D.FeatureCache, rec: D.Recording) -> np.ndarray:
    windows = cache.features(rec).mfcc
    if windows is None:
        raise ValueError(f"{rec.id} has no audio; the MFCC-SVM baseline needs it")
    if len(windows) == 0:
        raise ValueError(f"{rec.id}: audio shorter than one MFCC window")
    return windows
