"""Shared fixtures: a tiny FINO-Net checkpoint (16 px frames, audio) so that the monitor runs in the loop
cheaply, and fast env settings (push, the shortest action)."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

TINY = dict(
    image_size=16,
    filters=(4, 8, 8),
    padded=True,
    pooled=True,
    audio_windows=64,
    audio_filters=8,
    audio_kernel=4,
    fc=32,
    audio_fc=16,
    block_dropout=0.0,
    dropout=0.0,
)
"""A model small enough that a decision costs about a millisecond."""


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def save_tiny_checkpoint(
    path, modalities: str = "rgbda", task: str = "classify", image_size: int = 16, source_size: int | None = None
):
    from monitor.architecture import preset
    from monitor.checkpoint import save_checkpoint
    from monitor.features import FeatureConfig
    from monitor.labels import task_labels
    from monitor.model import FinoNet

    labels = task_labels(task)
    config = replace(preset("compact", modalities, len(labels)), **{**TINY, "image_size": image_size})
    torch.manual_seed(0)
    model = FinoNet(config)
    save_checkpoint(
        path,
        model,
        task=task,
        labels=labels,
        features=FeatureConfig.from_model(config, source_size=source_size).to_dict(),
        seed=0,
    )
    return path


@pytest.fixture(scope="session")
def tiny_monitor(tmp_path_factory):
    """An (untrained, seeded) RGB-D-A classification checkpoint on 16x16 frames."""
    return save_tiny_checkpoint(tmp_path_factory.mktemp("monitor") / "tiny.pt")


@pytest.fixture
def make_checkpoint():
    """save_tiny_checkpoint, for tests that need another kind of checkpoint."""
    return save_tiny_checkpoint


@pytest.fixture
def fast():
    """EnvConfig fields of a quick push episode (16 px frames render in a millisecond)."""
    return {"task": "push", "randomise_domain": False, "camera_size": 16}
