"""ONNX export of a trained FINO-Net checkpoint, and its parity check against PyTorch with onnxruntime.

The graph takes the inputs its variant uses, by name: `frames` (B, T, C, S, S) and/or `mfcc` (B, W, n_mfcc),
float32, and returns `logits` (B, num_classes). The batch axis is dynamic (torch.export's symbol for it is the
exporter's choice of name). The ConvLSTM is unrolled over the fixed T = config.n_frames steps. The file's
metadata carries the task, the labels (JSON) and the model config (JSON), so the ONNX file alone says what its
outputs mean. Uses the dynamo-based exporter (`torch.onnx.export(..., dynamo=True)`, which needs onnxscript).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict
from pathlib import Path

import torch

from monitor.architecture import FinoNetConfig
from monitor.checkpoint import load_checkpoint
from monitor.fileio import atomic_path

EXPORT_BATCH = 2  # example batch for tracing; the parity check runs another size to prove the axis is dynamic
CHECK_BATCH = 3


def input_names(config: FinoNetConfig) -> list[str]:
    """Names of the ONNX graph's inputs for this variant, in order."""
    return [name for name, used in (("frames", config.uses_vision), ("mfcc", config.uses_audio)) if used]


def example_inputs(config: FinoNetConfig, batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """Seeded random inputs of the model's shapes: frames uniform in [0, 1), MFCCs standard normal."""
    g = torch.Generator().manual_seed(seed)
    S = config.image_size
    shapes = {
        "frames": (batch, config.n_frames, config.vision_channels, S, S),
        "mfcc": (batch, config.audio_windows, config.n_mfcc),
    }
    make = {"frames": torch.rand, "mfcc": torch.randn}
    return {name: make[name](shapes[name], generator=g) for name in input_names(config)}


def export_onnx(ckpt_path: str | os.PathLike, out_path: str | os.PathLike | None = None) -> Path:
    """Export the checkpoint's model to ONNX at `out_path` (default: the checkpoint's path with .onnx), atomically."""
    try:
        import onnxscript  # noqa: F401  (the dynamo exporter's translator)
    except ImportError:
        raise ImportError("ONNX export needs the onnxscript package: pip install onnxscript") from None
    ckpt = load_checkpoint(ckpt_path)
    out = Path(out_path) if out_path is not None else Path(ckpt_path).with_suffix(".onnx")
    config = ckpt.config
    inputs = example_inputs(config, EXPORT_BATCH)
    batch = torch.export.Dim("batch", min=1, max=4096)
    args = (inputs.get("frames"), inputs.get("mfcc"))  # an unused modality is None: not a graph input
    dynamic = {name: ({0: batch} if name in inputs else None) for name in ("frames", "mfcc")}
    with warnings.catch_warnings():
        # torch's exporter warns about its own internals (naming of the batch axis, a deprecated pytree API)
        for message in (".*dynamic axes will not be renamed", ".*axis name: batch will not be used", ".*LeafSpec"):
            warnings.filterwarnings("ignore", message=message)
        program = torch.onnx.export(
            ckpt.model,
            args,
            input_names=list(inputs),
            output_names=["logits"],
            dynamic_shapes=dynamic,
            dynamo=True,
            verbose=False,
        )
    program.model.metadata_props.update(
        {
            "fino_twin.task": ckpt.task,
            "fino_twin.labels": json.dumps(list(ckpt.labels)),
            "fino_twin.config": json.dumps(asdict(config)),
        }
    )
    # one self-contained file (the paper model is ~0.3 GB, under protobuf's 2 GB limit)
    with atomic_path(out) as tmp:
        program.save(tmp, external_data=False)
    return out


def check_onnx(ckpt_path: str | os.PathLike, onnx_path: str | os.PathLike, atol: float = 1e-4, seed: int = 0) -> float:
    """Max abs difference between onnxruntime's and PyTorch's logits on seeded random inputs (batch CHECK_BATCH);
    raises ValueError if it exceeds `atol` or if the ONNX file's inputs do not fit the checkpoint's model."""
    import numpy as np
    import onnxruntime as ort

    onnx_path = Path(onnx_path)
    if not onnx_path.is_file():
        raise FileNotFoundError(f"ONNX file {onnx_path} does not exist")
    ckpt = load_checkpoint(ckpt_path)
    inputs = example_inputs(ckpt.config, CHECK_BATCH, seed)
    try:
        session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    except Exception as e:
        raise ValueError(f"{onnx_path} is not a loadable ONNX model ({type(e).__name__}: {e})") from None
    graph_inputs = {i.name: i.shape for i in session.get_inputs()}
    expected = {name: list(t.shape[1:]) for name, t in inputs.items()}
    if sorted(graph_inputs) != sorted(expected) or any(graph_inputs[n][1:] != expected[n] for n in expected):
        raise ValueError(
            f"{onnx_path} does not fit checkpoint {ckpt_path}: ONNX inputs {graph_inputs}, "
            f"the model takes {{name: [batch, *shape]}} = {expected}"
        )
    with torch.no_grad():
        reference = ckpt.model(inputs.get("frames"), inputs.get("mfcc")).numpy()
    (logits,) = session.run(["logits"], {name: t.numpy() for name, t in inputs.items()})
    diff = float(np.abs(logits - reference).max())
    if not diff <= atol:  # also catches NaN
        raise ValueError(
            f"{onnx_path} disagrees with checkpoint {ckpt_path}: max |logit diff| {diff:.3g} > atol {atol}"
        )
    return diff


__all__ = ["check_onnx", "example_inputs", "export_onnx", "input_names"]
