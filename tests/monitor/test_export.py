"""ONNX export: onnxruntime reproduces PyTorch's logits for a compact model, on a batch size other than the
exported one, and the parity check notices a model that differs."""

import json

import pytest
import torch

ort = pytest.importorskip("onnxruntime", reason="onnxruntime is not installed: no runtime to check ONNX parity")

from monitor.architecture import preset  # noqa: E402
from monitor.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from monitor.export import CHECK_BATCH, EXPORT_BATCH, check_onnx, export_onnx  # noqa: E402
from monitor.model import FinoNet, FinoNetEnsemble  # noqa: E402

torch.set_num_threads(1)
LABELS = ("success", "failure")


def test_onnx_matches_pytorch(tmp_path):
    torch.manual_seed(0)
    model = FinoNet(preset("compact", "rgbda", 2)).train()
    with torch.no_grad():  # move BatchNorm statistics off their initial values
        model(torch.rand(4, 8, 4, 32, 32), torch.randn(4, 512, 20) * 3)
    ckpt = tmp_path / "best.pt"
    save_checkpoint(ckpt, model.eval(), task="detect", labels=LABELS, features={}, seed=0)

    out = export_onnx(ckpt, tmp_path / "onnx" / "model.onnx")
    assert out == tmp_path / "onnx" / "model.onnx" and [p.name for p in out.parent.iterdir()] == ["model.onnx"]
    assert CHECK_BATCH != EXPORT_BATCH  # the check below runs another batch size than the one traced
    assert check_onnx(ckpt, out) < 1e-4

    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    (frames, mfcc) = session.get_inputs()
    assert (frames.name, frames.shape[1:]) == ("frames", [8, 4, 32, 32])
    assert (mfcc.name, mfcc.shape[1:]) == ("mfcc", [512, 20])
    assert isinstance(frames.shape[0], str)  # a symbolic (dynamic) batch axis
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["fino_twin.task"] == "detect" and json.loads(meta["fino_twin.labels"]) == list(LABELS)
    assert json.loads(meta["fino_twin.config"])["image_size"] == 32

    # the same architecture with other weights must fail the parity check against this ONNX file
    other = load_checkpoint(ckpt).model
    with torch.no_grad():
        other.head[-1].bias += 0.01
    other_ckpt = tmp_path / "other.pt"
    save_checkpoint(other_ckpt, other, task="detect", labels=LABELS, features={}, seed=0)
    with pytest.raises(ValueError, match=r"model.onnx disagrees with checkpoint .*other.pt: max \|logit diff\|"):
        check_onnx(other_ckpt, out)

    # an ONNX file of another variant is refused by its inputs, before any comparison
    audio_ckpt = tmp_path / "audio.pt"
    save_checkpoint(
        audio_ckpt, FinoNet(preset("compact", "audio", 2)).eval(), task="detect", labels=LABELS, features={}, seed=0
    )
    with pytest.raises(ValueError, match="model.onnx does not fit checkpoint .*audio.pt"):
        check_onnx(audio_ckpt, out)


def test_an_ensemble_exports_as_one_graph_of_its_mean(tmp_path):
    torch.manual_seed(0)
    ensemble = FinoNetEnsemble(preset("compact", "rgbda", 2), 2).train()
    with torch.no_grad():
        ensemble(torch.rand(4, 8, 4, 32, 32), torch.randn(4, 512, 20) * 3)
    ensemble.eval().temperature.fill_(1.3)
    ckpt = tmp_path / "ensemble.pt"
    save_checkpoint(ckpt, ensemble, task="detect", labels=LABELS, features={}, seed=0)
    assert check_onnx(ckpt, export_onnx(ckpt)) < 1e-4
