"""The training loss of every task, with failures of unknown type: binary-labelled data (the real FAILURE
release's annotations say only success or failure) trains a classifier by asking p(success) alone to be low."""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812  (torch's own convention)
from torch import Tensor

from monitor.labels import ANY_FAILURE


def partial_cross_entropy(logits: Tensor, target: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean cross-entropy of `logits` (N, C) against `target` (N,), where a target of `ANY_FAILURE` asks only
    for the failure classes (1..C-1) together: its loss is -log(1 - p(success)). Batches of typed targets get
    exactly `F.cross_entropy`'s value (weighted mean with `weight`); an untyped item counts with weight 1."""
    untyped = target == ANY_FAILURE
    if not bool(untyped.any()):
        return F.cross_entropy(logits, target, weight=weight)
    typed = ~untyped
    total = -(torch.logsumexp(logits[untyped, 1:], dim=1) - torch.logsumexp(logits[untyped], dim=1)).sum()
    count = logits.new_tensor(float(untyped.sum()))
    if bool(typed.any()):
        total = total + F.cross_entropy(logits[typed], target[typed], weight=weight, reduction="sum")
        count = count + (weight[target[typed]].sum() if weight is not None else typed.sum())
    return total / count
