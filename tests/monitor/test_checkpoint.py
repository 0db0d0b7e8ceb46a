"""Checkpoints: an exact round trip, and clear errors for a missing file, a foreign file and a config mismatch."""

import numpy as np
import pytest
import torch

from monitor.architecture import preset
from monitor.checkpoint import load_checkpoint, save_checkpoint
from monitor.model import FinoNet

torch.set_num_threads(1)
LABELS = ("success", "collision", "miss", "overflow", "spill", "overturn")
FEATURES = {"region": (220, 160, 444, 384), "image_size": 32, "n_frames": 8, "hop_s": 0.032}


def trained_like(modalities: str = "rgbda", num_classes: int = 6) -> FinoNet:
    """A compact model whose BatchNorm statistics have moved off their initial values (so buffers count)."""
    torch.manual_seed(0)
    model = FinoNet(preset("compact", modalities, num_classes)).train()
    cfg = model.config
    with torch.no_grad():
        frames = torch.rand(2, 8, cfg.vision_channels, 32, 32) if cfg.uses_vision else None
        model(frames, torch.randn(2, 512, 20) * 3 + 1 if cfg.uses_audio else None)
    return model.eval()


def save(path, model, **overrides):
    kwargs = dict(task="classify", labels=LABELS, features=FEATURES, seed=7, extra={"epoch": 3})
    save_checkpoint(path, model, **{**kwargs, **overrides})


def test_round_trip_is_exact(tmp_path):
    model = trained_like()
    path = tmp_path / "run" / "best.pt"
    save(path, model, extra={"epoch": 3, "val_f1": np.float64(0.91), "confusion": np.eye(2, dtype=int)})
    assert [p.name for p in path.parent.iterdir()] == ["best.pt"]  # the temporary file is gone
    ckpt = load_checkpoint(path)
    assert not ckpt.model.training
    assert ckpt.config == model.config
    assert (ckpt.task, ckpt.labels, ckpt.seed) == ("classify", LABELS, 7)
    assert ckpt.features == FEATURES and isinstance(ckpt.features["region"], tuple)
    assert ckpt.extra == {"epoch": 3, "val_f1": 0.91, "confusion": [[1, 0], [0, 1]]}
    assert type(ckpt.extra["val_f1"]) is float
    frames, mfcc = torch.rand(3, 8, 4, 32, 32), torch.randn(3, 512, 20)
    with torch.no_grad():
        assert torch.equal(ckpt.model(frames, mfcc), model(frames, mfcc))
    for name, tensor in model.state_dict().items():
        assert torch.equal(ckpt.model.state_dict()[name], tensor), name
    # the loaded model still trains
    assert all(p.requires_grad for p in ckpt.model.parameters())


def test_overwrite_replaces_the_old_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    save(path, trained_like("audio", 2), task="detect", labels=("success", "failure"))
    save(path, trained_like("depth", 5), task="cascade", labels=LABELS[1:])
    ckpt = load_checkpoint(path)
    assert (ckpt.config.modalities, ckpt.task, ckpt.labels) == ("depth", "cascade", LABELS[1:])


def test_missing_and_foreign_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint .*nope.pt does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(IsADirectoryError, match="is a folder: give its checkpoint file"):
        load_checkpoint(tmp_path)
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="notes.pt is not a FINO-Net checkpoint: torch.load failed") as refused:
        load_checkpoint(text)
    assert "\n" not in str(refused.value) and "weights_only" not in str(refused.value)  # one line, not torch's advice
    bare = tmp_path / "bare.pt"
    torch.save(trained_like().state_dict(), bare)
    with pytest.raises(ValueError, match="bare.pt is not a FINO-Net checkpoint"):
        load_checkpoint(bare)


def test_weights_from_another_config_give_a_message(tmp_path):
    # a checkpoint whose stored config no longer matches its weights (e.g. edited, or from another version)
    path = tmp_path / "best.pt"
    save(path, trained_like())
    payload = torch.load(path, weights_only=True)
    payload["config"]["filters"] = (8, 16, 16)
    torch.save(payload, path)
    with pytest.raises(
        ValueError,
        match=r"best.pt: its weights do not match its config .*another model configuration: "
        r"blocks.0.convs.0.weight \(32, 8, 3, 3\) in the file vs \(8, 8, 3, 3\)",
    ):
        load_checkpoint(path)
    payload["config"]["width"] = 3
    torch.save(payload, path)
    with pytest.raises(ValueError, match=r"best.pt: config has fields .* does not know: \['width'\]"):
        load_checkpoint(path)


def test_expected_config_is_enforced(tmp_path):
    path = tmp_path / "best.pt"
    model = trained_like()
    save(path, model)
    assert load_checkpoint(path, expected=preset("compact", "rgbda", 6)).config == model.config
    with pytest.raises(ValueError, match=r"trained with another config: image_size 32 \(file\) vs 224 \(expected\)"):
        load_checkpoint(path, expected=preset("paper", "rgbda", 6))


def test_bad_metadata_is_refused_before_writing(tmp_path):
    path = tmp_path / "best.pt"
    model = trained_like()
    with pytest.raises(ValueError, match=r"labels must be 6 class names"):
        save(path, model, labels=("success", "failure"))
    with pytest.raises(ValueError, match="task must be one of"):
        save(path, model, task="segment")
    with pytest.raises(TypeError, match=r"checkpoint extra\['log'\] is a PosixPath"):
        save(path, model, extra={"log": tmp_path})
    assert not path.exists() and list(tmp_path.iterdir()) == []
