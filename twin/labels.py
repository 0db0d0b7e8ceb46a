"""The paper's vocabulary: actions, outcome labels, and which action can show which failure (Table II)."""

from __future__ import annotations

ACTIONS = ("push", "pick_place", "pour", "put_in_container", "stack_tower")
LABELS = ("success", "collision", "miss", "overflow", "spill", "overturn")
FAILURES = LABELS[1:]

# Table II of the paper: executions per (failure type, action) in the extended FAILURE data set.
TABLE_II: dict[str, dict[str, int]] = {
    "put_in_container": {"success": 44, "collision": 33, "miss": 7},
    "pour": {"success": 50, "overflow": 25, "spill": 20},
    "push": {"success": 30, "collision": 2, "miss": 6, "overturn": 23},
    "pick_place": {"success": 15, "collision": 23, "miss": 7, "overturn": 2},
    "stack_tower": {"success": 13, "collision": 19, "miss": 2, "overturn": 3},
}


def check_action(action: str) -> str:
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; valid actions: {', '.join(ACTIONS)}")
    return action


def possible_labels(action: str) -> tuple[str, ...]:
    """Labels the paper's Table II shows for `action`, in LABELS order."""
    shown = TABLE_II[check_action(action)]
    return tuple(label for label in LABELS if label in shown)


def check_failure(action: str, failure: str) -> str:
    """Reject a failure type the action cannot show, quoting Table II."""
    if failure not in LABELS:
        raise ValueError(f"unknown failure type {failure!r}; valid: {', '.join(LABELS)}")
    if failure not in TABLE_II[check_action(action)]:
        row = ", ".join(f"{k} {v}" for k, v in TABLE_II[action].items())
        raise ValueError(f"{action} cannot show {failure!r}: the paper's Table II has for {action}: {row}")
    return failure


def detection_label(label: str) -> str:
    return "success" if label == "success" else "failure"
