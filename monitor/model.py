"""FINO-Net: multimodal failure detection and classification (Inceoglu et al.), in PyTorch.

The network's modules: the ConvLSTM (torch has none), the network and an ensemble of networks; their
config and presets are `monitor.architecture`'s (re-exported here).

Vision branch, on T frames of C channels (R, G, B, D early-fused by stacking) of each view (the crop, and the
window around the gripper when `views` is 2, through the same weights):
    3 blocks of  conv3x3-BN-ReLU, conv3x3-BN-ReLU, maxpool 2, ConvLSTM 3x3  (filters 64/128/128),
    then the last ConvLSTM step, flattened (paper: 128x24x24) or global-average-pooled (compact).
Audio branch, on MFCCs (time-major):
    conv (audio_kernel x n_mfcc) - BN - ReLU, conv (audio_kernel x 1) - BN - ReLU, max over time.
Late fusion: concatenate, FC, ReLU, dropout, FC to the classes.

`frame_stem` is the part of the vision branch that has no time dependence (block 1's convs and pool),
so an online monitor computes it once per arriving frame and later runs `forward_from_stem` on cached stems.
`FinoNetEnsemble` averages the probabilities of several FinoNets behind the same interface.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from monitor.architecture import FinoNetConfig


def _dropout(p: float, spatial: bool = False, kind: type[nn.Module] = nn.Dropout2d) -> nn.Module:
    if p == 0:
        return nn.Identity()
    return kind(p) if spatial else nn.Dropout(p)


def _channels_last(x: Tensor) -> Tensor:
    # CPU convs and max pooling run faster on channels-last (NHWC) tensors than on NCHW ones (docs/experiments.md).
    return x.contiguous(memory_format=torch.channels_last)


def _conv_bn_relu(c_in: int, c_out: int, padded: bool, stride: int = 1) -> list[nn.Module]:
    # bias is redundant before BatchNorm
    return [
        nn.Conv2d(c_in, c_out, 3, stride=stride, padding=int(padded), bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    ]


class ConvLSTM(nn.Module):
    """One ConvLSTM layer (Shi et al. 2015) with "same"-padded k x k gate convolutions and zero initial state.

    The gate pre-activations are conv_x(x_t) + conv_h(h_{t-1}); the input part is one batched conv over all T
    steps (cheaper than T small ones), only the recurrent part runs step by step.
    """

    def __init__(self, in_channels: int, hidden_channels: int, kernel_size: int = 3):
        super().__init__()
        self.hidden_channels = hidden_channels
        self.input_conv = nn.Conv2d(in_channels, 4 * hidden_channels, kernel_size, padding=kernel_size // 2)
        self.hidden_conv = nn.Conv2d(
            hidden_channels, 4 * hidden_channels, kernel_size, padding=kernel_size // 2, bias=False
        )

    def forward(self, x: Tensor) -> Tensor:
        # x: (B, T, C_in, H, W) -> hidden states of every step (B, T, C_hid, H, W)
        B, T = x.shape[:2]
        # The batched input conv runs fastest channels-last; the per-step recurrence on NCHW-contiguous tensors,
        # where each gate's chunk is one contiguous block (elementwise ops on strided chunks are much slower).
        gates_x = self.input_conv(_channels_last(x.flatten(0, 1))).contiguous()
        gates_x = gates_x.unflatten(0, (B, T))  # (B, T, 4*C_hid, H, W)
        state = None
        outputs = []
        for t in range(T):
            state = self._cell(gates_x[:, t], state)
            outputs.append(state[0])
        return torch.stack(outputs, dim=1)

    def step(self, x: Tensor, state: tuple[Tensor, Tensor] | None) -> tuple[Tensor, Tensor]:
        """One time step: x (B, C_in, H, W) from `state` (h, c) (None: the zero initial state) -> (h, c)."""
        return self._cell(self.input_conv(x), state)

    def _cell(self, gates_x: Tensor, state: tuple[Tensor, Tensor] | None) -> tuple[Tensor, Tensor]:
        # h_0 = c_0 = 0: the recurrent conv and the forget term are skipped at the first step
        gates = gates_x if state is None else gates_x + self.hidden_conv(state[0])
        i, f, o, g = gates.chunk(4, dim=1)  # each (B, C_hid, H, W)
        i, f, o, g = torch.sigmoid(i), torch.sigmoid(f), torch.sigmoid(o), torch.tanh(g)
        c = i * g if state is None else f * state[1] + i * g
        return o * torch.tanh(c), c


class VisionBlock(nn.Module):
    """conv-BN-ReLU, conv-BN-ReLU, maxpool 2 (per frame), then a ConvLSTM over the sequence."""

    def __init__(
        self,
        c_in: int,
        c_out: int,
        *,
        padded: bool,
        first_drop: float,
        lstm_drop: float,
        drop: float,
        spatial: bool,
        stride: int = 1,
    ):
        super().__init__()
        self.convs = nn.Sequential(  # (N, c_in, H, W) -> (N, c_out, H', W')
            *_conv_bn_relu(c_in, c_out, padded, stride),
            _dropout(first_drop, spatial),
            *_conv_bn_relu(c_out, c_out, padded),
            _dropout(drop, spatial),
            nn.MaxPool2d(2),
        )
        self.lstm = ConvLSTM(c_out, c_out)
        self.lstm_dropout = _dropout(lstm_drop, spatial)

    def recur(self, x: Tensor) -> Tensor:
        # (B, T, c_out, H', W') -> (B, T, c_out, H', W'); dropout per frame
        B, T = x.shape[:2]
        return self.lstm_dropout(self.lstm(x).flatten(0, 1)).unflatten(0, (B, T))


def _expect(name: str, x: Tensor | None, shape: tuple, what: str) -> Tensor:
    """Raise a clear ValueError unless x is a float32 tensor of `shape` (None = any size) with finite values."""
    if not isinstance(x, Tensor):
        raise ValueError(f"{what} needs {name}, got {type(x).__name__}")
    want = "(" + ", ".join("B" if s is None else str(s) for s in shape) + ")"
    if x.dim() != len(shape) or any(s is not None and d != s for d, s in zip(x.shape, shape)):
        raise ValueError(f"{name} must be {want}, got {tuple(x.shape)}")
    if x.dtype != torch.float32:
        raise ValueError(f"{name} must be float32, got {x.dtype}")
    # Value checks need concrete data: skip them while exporting/tracing and on meta tensors (shape-only runs).
    tracing = torch.jit.is_tracing() or torch.compiler.is_compiling() or torch.onnx.is_in_onnx_export()
    if not tracing and x.device.type != "meta" and not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contains NaN or inf values")
    return x


class FinoNet(nn.Module):
    """FINO-Net for one modality variant; outputs logits (B, num_classes), divided by its `temperature` buffer."""

    def __init__(self, config: FinoNetConfig):
        super().__init__()
        self.config = cfg = config
        f1, f2, f3 = cfg.filters
        drop, spatial = cfg.block_dropout, cfg.spatial_dropout
        common = dict(padded=cfg.padded, drop=drop, spatial=spatial)
        if cfg.uses_vision:
            self.input_norm = nn.BatchNorm2d(cfg.stem_channels) if cfg.input_norm else nn.Identity()
            self.blocks = nn.ModuleList(
                [
                    # the paper: no dropout after block 1's first conv, none after block 3's ConvLSTM
                    VisionBlock(
                        cfg.stem_channels, f1, first_drop=0.0, lstm_drop=drop, stride=cfg.stem_stride, **common
                    ),
                    VisionBlock(f1, f2, first_drop=drop, lstm_drop=drop, **common),
                    VisionBlock(f2, f3, first_drop=drop, lstm_drop=0.0, **common),
                ]
            )
        if cfg.uses_audio:
            k, a = cfg.audio_kernel, cfg.audio_filters
            # A conv of k x n_mfcc over the (time, coefficient) image is a 1-D conv over time with the
            # coefficients as channels; the second conv (k x 1) is likewise a 1-D conv.
            self.audio = nn.Sequential(  # (B, n_mfcc, W) -> (B, a, W - 2(k-1))
                nn.Conv1d(cfg.n_mfcc, a, k, bias=False),
                nn.BatchNorm1d(a),
                nn.ReLU(inplace=True),
                _dropout(drop, spatial, nn.Dropout1d),
                nn.Conv1d(a, a, k, bias=False),
                nn.BatchNorm1d(a),
                nn.ReLU(inplace=True),
                _dropout(drop, spatial, nn.Dropout1d),
            )
        hidden = cfg.fc if cfg.uses_vision else cfg.audio_fc
        self.head = nn.Sequential(
            nn.Linear(cfg.vision_features + cfg.audio_features, hidden),
            nn.ReLU(inplace=True),
            _dropout(cfg.dropout),
            nn.Linear(hidden, cfg.num_classes),
        )
        # Temperature scaling (monitor.calibrate): the logits are divided by it, which leaves their argmax
        # alone and makes the softmax's confidence match held-out accuracy. 1 while training.
        self.register_buffer("temperature", torch.ones(()))

    # -- public API ---------------------------------------------------------------------------------------------
    def forward(self, frames: Tensor | None, mfcc: Tensor | None) -> Tensor:
        """frames (B, T, C, S, S) float32 (channels R, G, B, D of this variant), mfcc (B, W, n_mfcc) float32
        -> logits (B, num_classes). Pass None for a modality the variant does not use."""
        cfg = self.config
        stem = None
        if cfg.uses_vision:
            C, S = cfg.vision_channels, cfg.image_size
            frames = _expect("frames", frames, (None, cfg.n_frames, C, S, S), f"FinoNet-{cfg.modalities}")
            B, T = frames.shape[:2]
            # frame_delta: each frame's reference is its sequence's first (a copy the size of frames: only then)
            reference = frames[:, :1].expand_as(frames).flatten(0, 1) if cfg.frame_delta else None
            stem = self._stem(frames.flatten(0, 1), reference).unflatten(0, (B, T))
        else:
            self._refuse("frames", frames)
        return self._from_stem(stem, mfcc)

    def frame_stem(self, x: Tensor, reference: Tensor | None = None) -> Tensor:
        """(N, C, S, S) independent frames -> (N, *config.stem_shape): block 1's convs and pool. With
        `frame_delta`, `reference` (N or 1, C, S, S) is the first frame of each frame's sequence."""
        cfg = self.config
        if not cfg.uses_vision:
            raise ValueError(f"FinoNet-{cfg.modalities} has no vision branch, hence no frame_stem")
        S = cfg.image_size
        x = _expect("frames", x, (None, cfg.vision_channels, S, S), "frame_stem")
        if cfg.frame_delta:
            if reference is None:
                raise ValueError("FinoNet with frame_delta needs the sequence's first frame as frame_stem's reference")
            reference = _expect("reference", reference, (None, cfg.vision_channels, S, S), "frame_stem")
        elif reference is not None:
            raise ValueError("frame_stem takes a reference only with frame_delta")
        return self._stem(x, reference)

    def forward_from_stem(self, stem: Tensor | None, mfcc: Tensor | None) -> Tensor:
        """stem (B, T, *config.stem_shape) from `frame_stem`, mfcc (B, W, n_mfcc) -> logits (B, num_classes)."""
        cfg = self.config
        if cfg.uses_vision:
            _expect("stem", stem, (None, cfg.n_frames, *cfg.stem_shape), f"FinoNet-{cfg.modalities}")
        else:
            self._refuse("stem", stem)
        return self._from_stem(stem, mfcc)

    def recurrent_step(self, stem: Tensor, state: list | None) -> list[tuple[Tensor, Tensor]]:
        """One frame's stem (*config.stem_shape) through the ConvLSTMs, from `state` (per block the (h, c) of the
        views as a batch; None: the start) -> the new state: a verdict carried from frame to frame."""
        x = stem.unflatten(0, (self.config.views, -1))  # (views, f1, s1, s1)
        new = []
        for k, block in enumerate(self.blocks):
            if k:
                x = block.convs(_channels_last(x))
            new.append(block.lstm.step(x, None if state is None else state[k]))
            x = new[-1][0]
        return new

    def forward_from_state(self, state: list, stem: Tensor, mfcc: Tensor | None) -> Tensor:
        """Logits (1, num_classes) from a carried `state` (`recurrent_step`), the latest frame's `stem` (the
        shortcut's) and the mfcc (1, W, n_mfcc): what `forward_from_stem` gives on the frames the state saw."""
        cfg = self.config
        if cfg.uses_audio:
            mfcc = _expect("mfcc", mfcc, (1, cfg.audio_windows, cfg.n_mfcc), f"FinoNet-{cfg.modalities}")
        else:
            self._refuse("mfcc", mfcc)
        last = state[-1][0]  # (views, f3, s3, s3)
        features = last.mean(dim=(2, 3)) if cfg.pooled else last.flatten(1)
        if cfg.stem_shortcut:
            views = stem.unflatten(0, (cfg.views, -1))
            features = torch.cat([features, views.mean(dim=(2, 3)), views.amax(dim=(2, 3))], dim=1)
        return self._classify(features.flatten()[None], mfcc)

    # -- internals ----------------------------------------------------------------------------------------------
    def _refuse(self, name: str, x: Tensor | None) -> None:
        if x is not None:
            raise ValueError(f"FinoNet-{self.config.modalities} takes no {name}; pass None")

    def _stem(self, x: Tensor, reference: Tensor | None) -> Tensor:
        # (N, views * C, S, S) -> (N, views * f1, s1, s1): every view through the same convs, as a batch
        N, V = x.shape[0], self.config.views
        x = x.unflatten(1, (V, -1)).flatten(0, 1)
        if self.config.frame_delta:
            reference = reference.expand(N, *reference.shape[1:]).unflatten(1, (V, -1)).flatten(0, 1)
            x = torch.cat([x, x - reference], dim=1)
        return self.blocks[0].convs(_channels_last(self.input_norm(x))).unflatten(0, (N, V)).flatten(1, 2)

    def _from_stem(self, stem: Tensor | None, mfcc: Tensor | None) -> Tensor:
        cfg = self.config
        if cfg.uses_audio:  # validate before any compute
            mfcc = _expect("mfcc", mfcc, (None, cfg.audio_windows, cfg.n_mfcc), f"FinoNet-{cfg.modalities}")
            if stem is not None and mfcc.shape[0] != stem.shape[0]:
                raise ValueError(f"frames and mfcc disagree on the batch size: {stem.shape[0]} vs {mfcc.shape[0]}")
        else:
            self._refuse("mfcc", mfcc)
        return self._classify(self._vision(stem) if cfg.uses_vision else None, mfcc)

    def _classify(self, vision: Tensor | None, mfcc: Tensor | None) -> Tensor:
        # vision (B, vision_features) and/or mfcc -> logits / temperature
        cfg = self.config
        features = []  # (B, vision_features) and/or (B, audio_features)
        if vision is not None:
            features.append(vision)
        if cfg.uses_audio:
            features.append(self._audio(mfcc))
        return self.head(torch.cat(features, dim=1) if len(features) > 1 else features[0]) / self.temperature

    def _vision(self, stem: Tensor) -> Tensor:
        # stem (B, T, views * f1, s1, s1) -> (B, vision_features): the views as a batch, their features side by side
        B, V = stem.shape[0], self.config.views
        return (
            self._view_features(stem.unflatten(2, (V, -1)).transpose(1, 2).flatten(0, 1))
            .unflatten(0, (B, V))
            .flatten(1)
        )

    def _view_features(self, stem: Tensor) -> Tensor:
        # stem (B, T, f1, s1, s1) of one view -> (B, vision_features / views)
        B, T = stem.shape[:2]
        x = self.blocks[0].recur(stem)
        for block in self.blocks[1:]:
            x = block.recur(block.convs(_channels_last(x.flatten(0, 1))).unflatten(0, (B, T)))  # (B, T, f_i, s_i, s_i)
        last = x[:, -1]  # the ConvLSTM's last step (B, f3, s3, s3)
        features = last.mean(dim=(2, 3)) if self.config.pooled else last.flatten(1)
        if not self.config.stem_shortcut:
            return features
        return torch.cat([features, stem[:, -1].mean(dim=(2, 3)), stem[:, -1].amax(dim=(2, 3))], dim=1)

    def _audio(self, mfcc: Tensor) -> Tensor:
        # mfcc (B, W, n_mfcc) -> (B, audio_filters): max over time of the second conv
        return self.audio(mfcc.transpose(1, 2)).amax(dim=2)


class FinoNetEnsemble(nn.Module):
    """Several FinoNets of one config as one network (a deep ensemble, Lakshminarayanan et al., NeurIPS 2017):
    the mean of the members' probabilities, returned as its log, divided by the ensemble's own `temperature`,
    so that softmax(output) is that mean while the temperature is 1. Each member keeps its own temperature.

    The interface is FinoNet's (`forward`, `frame_stem`, `forward_from_stem`, `config`), so every consumer of
    a checkpoint (evaluation, calibration, the streaming monitor, ONNX export) takes either. Its stem is the
    members' stems stacked on the channel axis: (N, members * C, H, W).
    """

    def __init__(self, config: FinoNetConfig, members: int):
        super().__init__()
        if members < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {members}")
        self.config = config
        self.members = nn.ModuleList(FinoNet(config) for _ in range(members))
        self.register_buffer("temperature", torch.ones(()))

    def forward(self, frames: Tensor | None, mfcc: Tensor | None) -> Tensor:
        """As FinoNet.forward: -> (B, num_classes), log of the members' mean probabilities / temperature."""
        return self._mean([member(frames, mfcc) for member in self.members])

    def frame_stem(self, x: Tensor, reference: Tensor | None = None) -> Tensor:
        """As FinoNet.frame_stem, every member's: -> (N, members * C, H, W)."""
        return torch.cat([member.frame_stem(x, reference) for member in self.members], dim=1)

    def forward_from_stem(self, stem: Tensor | None, mfcc: Tensor | None) -> Tensor:
        """stem (B, T, members * C, H, W) from `frame_stem` (None without vision), mfcc -> as `forward`."""
        stems = stem.chunk(len(self.members), dim=2) if stem is not None else [None] * len(self.members)
        return self._mean([member.forward_from_stem(s, mfcc) for member, s in zip(self.members, stems)])

    def recurrent_step(self, stem: Tensor, state: list | None) -> list:
        """As FinoNet.recurrent_step, every member's on its part of the stem: -> one state per member."""
        stems = stem.chunk(len(self.members), dim=0)
        states = state or [None] * len(self.members)
        return [member.recurrent_step(s, st) for member, s, st in zip(self.members, stems, states)]

    def forward_from_state(self, state: list, stem: Tensor, mfcc: Tensor | None) -> Tensor:
        """As FinoNet.forward_from_state, from `recurrent_step`'s member states."""
        stems = stem.chunk(len(self.members), dim=0)
        return self._mean([member.forward_from_state(st, s, mfcc) for member, st, s in zip(self.members, state, stems)])

    def _mean(self, logits: list[Tensor]) -> Tensor:
        log_probs = torch.stack([torch.log_softmax(z, dim=1) for z in logits])  # (members, B, classes)
        return (torch.logsumexp(log_probs, dim=0) - math.log(len(logits))) / self.temperature


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def estimate_macs(config: FinoNetConfig) -> dict[str, int]:
    """Multiply-accumulates of one frame_stem (one frame) and of one full forward (batch 1), counted by
    torch's FlopCounterMode on meta tensors (no memory, no compute)."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        model = FinoNet(config).eval()
        frames = torch.zeros(1, config.n_frames, config.vision_channels, config.image_size, config.image_size)
        mfcc = torch.zeros(1, config.audio_windows, config.n_mfcc)
    out = {}
    with torch.no_grad():
        if config.uses_vision:
            with FlopCounterMode(display=False) as counter:
                model.frame_stem(frames[:, 0], frames[:, 0] if config.frame_delta else None)
            out["frame_stem"] = counter.get_total_flops() // 2
        with FlopCounterMode(display=False) as counter:
            model(frames if config.uses_vision else None, mfcc if config.uses_audio else None)
        out["forward"] = counter.get_total_flops() // 2
    return out
