"""The label sets of the FINO-Net paper and the mapping of the FAILURE data set's action folders."""

from __future__ import annotations

ACTIONS = ("push", "pick_place", "pour", "put_in_container", "stack_tower")
CLASSES = ("success", "collision", "miss", "overflow", "spill", "overturn")
DETECT = ("success", "failure")
FAILURES = CLASSES[1:]
TASKS = ("detect", "classify", "cascade")
"""detect: success vs failure; classify: the 6 classes stand-alone; cascade: failure type given a failure."""
TABLE_TASKS = ("detect", "classify")  # the tasks of the paper's Table III
MODALITIES = ("rgb", "depth", "rgbd", "audio", "rgbda")
AUDIO_MODALITIES = ("audio", "rgbda")
UNTYPED_FAILURE = "failure"
"""Label of a recording known to fail but of unknown type (a FAILURE annotation without a failure-type
column): a detection target, and in the classify task the target `ANY_FAILURE`."""
ANY_FAILURE = -1
"""Classify target of a failure of unknown type: the loss asks only p(success) to be low (monitor.losses)."""

# Action folder names of the real FAILURE release -> the twin's action names.
FAILURE_ACTIONS = {
    "place": "pick_place",
    "pour": "pour",
    "push": "push",
    "put_in": "put_in_container",
    "put_on": "stack_tower",
}


def task_labels(task: str) -> tuple[str, ...]:
    """Class names of a task, in the index order of the model's logits."""
    table = {"detect": DETECT, "classify": CLASSES, "cascade": FAILURES}
    if task not in table:
        raise ValueError(f"unknown task {task!r}; choose one of {TASKS}")
    return table[task]


def task_target(task: str, label: str) -> int:
    """Index of an outcome label (one of CLASSES) among `task_labels(task)`; a failure of unknown type is
    detection's 1 and classify's `ANY_FAILURE`.

    A success has no index in the cascade task (it is trained on failures only): ValueError.
    """
    if label == UNTYPED_FAILURE and task in ("detect", "classify"):
        return 1 if task == "detect" else ANY_FAILURE
    if label == UNTYPED_FAILURE:
        raise ValueError(f"a failure of unknown type has no class in task {task!r} (it names failure types)")
    if label not in CLASSES:
        raise ValueError(f"unknown label {label!r}; expected one of {CLASSES}")
    if task == "detect":
        return int(label != "success")
    labels = task_labels(task)
    if label not in labels:
        raise ValueError(f"label {label!r} has no class in task {task!r} {labels}")
    return labels.index(label)


def in_task(task: str, label: str) -> bool:
    """Whether a recording with this outcome label belongs to a task's data (cascade: failures only)."""
    return task != "cascade" or label != "success"
