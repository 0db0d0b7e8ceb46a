"""FINO-Net model: shape arithmetic, every variant x task, the ConvLSTM's equations, stem equivalence,
dropout only in training, and clear errors on bad input."""

from dataclasses import replace

import pytest
import torch
from torch import nn

from monitor.architecture import MODALITIES, PRESETS, FinoNetConfig, preset
from monitor.model import ConvLSTM, FinoNet, estimate_macs

torch.set_num_threads(1)
TASK_CLASSES = {"detect": 2, "classify": 6, "cascade": 5}


def inputs(cfg: FinoNetConfig, batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    S = cfg.image_size
    frames = torch.rand(batch, cfg.n_frames, cfg.vision_channels, S, S, generator=g) if cfg.uses_vision else None
    mfcc = torch.randn(batch, cfg.audio_windows, cfg.n_mfcc, generator=g) if cfg.uses_audio else None
    return frames, mfcc


def test_paper_shape_arithmetic():
    # 224 -(2 unpadded convs)-> 220 -(pool)-> 110 -> 106 -> 53 -> 49 -> 24; ConvLSTMs keep the size
    cfg = preset("paper", "rgbda", 2)
    assert cfg.block_sizes == (110, 53, 24)
    assert cfg.stem_shape == (64, 110, 110)
    assert cfg.vision_features == 128 * 24 * 24 == 73728
    assert cfg.audio_features == 64
    assert preset("paper", "audio", 2).vision_features == 0
    compact = preset("compact", "rgbd", 2)
    assert compact.block_sizes == (16, 8, 4)
    assert compact.vision_features == 64 + 2 * 32  # padded, pooled; the last stem's mean and max beside it


@pytest.mark.parametrize("task", TASK_CLASSES)
@pytest.mark.parametrize("modalities", MODALITIES)
@pytest.mark.parametrize("name", PRESETS)
def test_every_variant_and_task(name, modalities, task):
    cfg = preset(name, modalities, TASK_CLASSES[task])
    if name == "paper":
        # ~100 GMAC per sequence: check the shapes on meta tensors (no memory, no compute)
        with torch.device("meta"):
            model = FinoNet(cfg).eval()
            frames, mfcc = inputs(cfg, 1)
    else:
        model = FinoNet(cfg).eval()
        frames, mfcc = inputs(cfg, 2)
    assert model.head[0].in_features == cfg.vision_features + cfg.audio_features
    # the A-only model ends in one FC of 64 (the paper); every other one in the fusion FC
    assert model.head[0].out_features == (64 if modalities == "audio" else cfg.fc)
    assert hasattr(model, "blocks") == cfg.uses_vision and hasattr(model, "audio") == cfg.uses_audio
    with torch.no_grad():
        logits = model(frames, mfcc)
    assert logits.shape == (1 if name == "paper" else 2, TASK_CLASSES[task])
    if name == "compact":
        assert torch.isfinite(logits).all()


def test_paper_runs_for_real_once():
    # One real run at 224x224 (the only one in the suite), batch 1, on 2 frames instead of 8 to keep it cheap:
    # T does not enter the spatial arithmetic; the flattened 128x24x24 step must fit the head exactly.
    cfg = replace(preset("paper", "rgbda", 6), n_frames=2)
    model = FinoNet(cfg).eval()
    seen = {}
    model.head.register_forward_hook(lambda m, args, out: seen.update(features=args[0].shape))
    frames, mfcc = inputs(cfg, 1)
    with torch.no_grad():
        stem = model.frame_stem(frames[:, 0])
        logits = model.forward_from_stem(torch.stack([stem, model.frame_stem(frames[:, 1])], dim=1), mfcc)
    assert stem.shape == (1, 64, 110, 110)
    assert seen["features"] == (1, 73728 + 64)
    assert logits.shape == (1, 6) and torch.isfinite(logits).all()


def test_paper_dropout_placement():
    # dropout 0.4 after every conv and ConvLSTM except block 1's first conv and block 3's ConvLSTM
    with torch.device("meta"):
        model = FinoNet(preset("paper", "rgbda", 2))
    b1, b2, b3 = model.blocks

    def rates(block):
        c = block.convs
        return [getattr(c[3], "p", 0.0), getattr(c[7], "p", 0.0), getattr(block.lstm_dropout, "p", 0.0)]

    assert rates(b1) == [0.0, 0.4, 0.4] and rates(b2) == [0.4, 0.4, 0.4] and rates(b3) == [0.4, 0.4, 0.0]
    assert [m.p for m in model.audio if isinstance(m, nn.Dropout)] == [0.4, 0.4]
    assert [m.p for m in model.head if isinstance(m, nn.Dropout)] == [0.4]
    assert not any(isinstance(m, (nn.Dropout1d, nn.Dropout2d)) for m in model.modules())  # element-wise, as the paper
    with torch.device("meta"):
        compact = FinoNet(preset("compact", "rgbda", 2))
    # compact drops whole feature maps (cheap on a CPU); the fusion dropout stays element-wise
    kinds = [type(m).__name__ for m in compact.modules() if "Dropout" in type(m).__name__]
    assert kinds == ["Dropout2d"] * 7 + ["Dropout1d"] * 2 + ["Dropout"]


def test_convlstm_is_an_lstm_per_pixel():
    # With 1x1 kernels on 1x1 maps a ConvLSTM is exactly torch's LSTM: map the weights over and compare.
    torch.manual_seed(0)
    cell = ConvLSTM(3, 5, kernel_size=1)
    lstm = nn.LSTM(3, 5, batch_first=True)
    i, f, o, g = (w for w in cell.input_conv.weight[:, :, 0, 0].detach().chunk(4))
    hi, hf, ho, hg = (w for w in cell.hidden_conv.weight[:, :, 0, 0].detach().chunk(4))
    bi, bf, bo, bg = cell.input_conv.bias.detach().chunk(4)
    with torch.no_grad():  # torch orders the gates i, f, g, o
        lstm.weight_ih_l0.copy_(torch.cat([i, f, g, o]))
        lstm.weight_hh_l0.copy_(torch.cat([hi, hf, hg, ho]))
        lstm.bias_ih_l0.copy_(torch.cat([bi, bf, bg, bo]))
        lstm.bias_hh_l0.zero_()
    x = torch.randn(2, 6, 3)
    ours = cell(x[:, :, :, None, None])[:, :, :, 0, 0]
    theirs, _ = lstm(x)
    torch.testing.assert_close(ours, theirs, atol=1e-6, rtol=1e-5)
    # with 3x3 kernels the state spreads: a change in one pixel at t=0 reaches its neighbour later
    cell3 = ConvLSTM(1, 2)
    x = torch.zeros(1, 3, 1, 7, 7)
    bumped = x.clone()
    bumped[0, 0, 0, 3, 3] = 1.0
    diff = (cell3(bumped) - cell3(x)).abs()[0, :, 0]  # (T, H, W)
    assert diff[0, 2, 2] > 0  # one pixel away: reached by the input conv at once
    assert diff[0, 0, 0] == 0 and diff[1, 0, 0] == 0 and diff[2, 0, 0] > 0  # three away: one more per step


@pytest.mark.parametrize("modalities, views", [("rgb", 1), ("rgbda", 1), ("rgbda", 2)])
def test_forward_equals_forward_from_stem(modalities, views):
    cfg = preset("compact", modalities, 6, views)
    model = FinoNet(cfg).eval()
    frames, mfcc = inputs(cfg, 3)
    with torch.no_grad():
        first = frames[:, :1].expand_as(frames)  # each frame's reference: its sequence's first frame
        stem = model.frame_stem(frames.flatten(0, 1), first.flatten(0, 1)).unflatten(0, (3, cfg.n_frames))
        # a stem computed frame by frame (as the streaming monitor does) is the same
        one_by_one = torch.stack([model.frame_stem(frames[:, t], frames[:, 0]) for t in range(cfg.n_frames)], dim=1)
        torch.testing.assert_close(one_by_one, stem, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(model.forward_from_stem(stem, mfcc), model(frames, mfcc), atol=1e-6, rtol=1e-5)
    assert stem.shape == (3, cfg.n_frames, *cfg.stem_shape)


def test_each_view_is_read_by_the_same_encoder_and_its_features_kept_apart():
    one = preset("compact", "rgbd", 6)
    two = replace(one, views=2)
    assert two.vision_channels == 8 and two.input_channels == [0, 1, 2, 3, 4, 5, 6, 7]
    assert replace(one, modalities="rgb", views=2).input_channels == [0, 1, 2, 4, 5, 6]
    assert two.vision_features == 2 * one.vision_features and two.stem_shape[0] == 2 * one.stem_shape[0]
    model = FinoNet(two).eval()
    assert sum(p.numel() for p in model.blocks.parameters()) == sum(p.numel() for p in FinoNet(one).blocks.parameters())
    frames, _ = inputs(two, 2)
    fused = []
    model.head[0].register_forward_hook(lambda module, args, out: fused.append(args[0]))
    with torch.no_grad():
        model(frames, None)
        crop, hand = fused[0].chunk(2, dim=1)
        changed = frames.clone()
        changed[:, :, 4:] = torch.rand_like(changed[:, :, 4:])  # another hand window
        model(changed, None)
        swapped = torch.cat([frames[:, :, 4:], frames[:, :, :4]], dim=2)
        model(swapped, None)
    torch.testing.assert_close(fused[1][:, : one.vision_features], crop)  # the crop's features are its own
    assert not torch.allclose(fused[1][:, one.vision_features :], hand)  # the window's are the window's
    torch.testing.assert_close(fused[2], torch.cat([hand, crop], dim=1), atol=1e-6, rtol=1e-5)  # one encoder


def test_stem_shortcut_feeds_the_last_frames_pooled_stem_to_the_fusion():
    cfg = preset("compact", "rgbda", 6)
    assert cfg.stem_shortcut and cfg.input_norm
    model = FinoNet(cfg).eval()
    frames, mfcc = inputs(cfg, 2)
    fused = []
    model.head[0].register_forward_hook(lambda module, args, out: fused.append(args[0]))
    with torch.no_grad():
        model(frames, mfcc)
        stem = model.frame_stem(frames[:, -1], frames[:, 0])  # (B, f1, s1, s1) of the last frame
    f1 = cfg.filters[0]
    shortcut = fused[0][:, cfg.filters[2] : cfg.filters[2] + 2 * f1]  # after the recurrent features, before audio
    torch.testing.assert_close(shortcut, torch.cat([stem.mean(dim=(2, 3)), stem.amax(dim=(2, 3))], dim=1))
    plain = replace(cfg, stem_shortcut=False, input_norm=False)
    assert plain.vision_features == cfg.vision_features - 2 * f1
    assert isinstance(model.input_norm, nn.BatchNorm2d) and model.input_norm.num_features == cfg.stem_channels
    assert isinstance(FinoNet(plain).input_norm, nn.Identity)


def test_a_strided_stem_reads_twice_the_side_at_the_same_cost():
    base = preset("compact", "rgbda", 6)
    strided = replace(base, image_size=2 * base.image_size, stem_stride=2)
    assert strided.block_sizes == base.block_sizes and strided.stem_shape == base.stem_shape
    assert estimate_macs(strided) == estimate_macs(base)
    assert FinoNetConfig(modalities="rgbd", num_classes=2, image_size=224, stem_stride=2).block_sizes == (54, 25, 10)
    model = FinoNet(strided).eval()
    frames, mfcc = inputs(strided, 1)
    detail = frames.clone()
    detail[0, -1, 1, 33, 33] += 1.0  # one pixel of one frame: a grain on the table
    with torch.no_grad():
        assert model(frames, mfcc).shape == (1, 6)
        moved = model.frame_stem(detail[:, -1], frames[:, 0]) - model.frame_stem(frames[:, -1], frames[:, 0])
    rows, cols = torch.nonzero(moved.abs().sum(dim=1)[0], as_tuple=True)
    assert len(rows) > 0  # seen, and only near it (the stem's receptive field: 3x3 cells around pixel 33 / 4)
    assert rows.min() >= 7 and rows.max() <= 9 and cols.min() >= 7 and cols.max() <= 9


def test_dropout_only_in_training():
    cfg = preset("compact", "rgbda", 6)
    torch.manual_seed(0)
    model = FinoNet(cfg)
    frames, mfcc = inputs(cfg, 4)
    with torch.no_grad():
        model.train()
        assert not torch.equal(model(frames, mfcc), model(frames, mfcc))  # dropout draws differ
        model.eval()
        assert torch.equal(model(frames, mfcc), model(frames, mfcc))
    # without dropout, training mode is deterministic too: the randomness above was the dropout
    torch.manual_seed(0)
    no_drop = FinoNet(replace(cfg, dropout=0.0, block_dropout=0.0)).train()
    with torch.no_grad():
        assert torch.equal(no_drop(frames, mfcc), no_drop(frames, mfcc))


def test_training_step_reaches_every_branch():
    cfg = preset("compact", "rgbda", 2)
    model = FinoNet(cfg).train()
    frames, mfcc = inputs(cfg, 2)
    nn.functional.cross_entropy(model(frames, mfcc), torch.tensor([0, 1])).backward()
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert no_grad == []


def test_bad_inputs_are_named():
    cfg = preset("compact", "rgbda", 6)
    model = FinoNet(cfg).eval()
    frames, mfcc = inputs(cfg, 1)
    bad = [
        ((torch.rand(1, 8, 4, 64, 64), mfcc), r"frames must be \(B, 8, 4, 32, 32\), got \(1, 8, 4, 64, 64\)"),
        ((frames[:, :, :3], mfcc), r"frames must be \(B, 8, 4, 32, 32\), got \(1, 8, 3, 32, 32\)"),
        ((frames[:, :5], mfcc), r"frames must be \(B, 8, 4, 32, 32\), got \(1, 5, 4, 32, 32\)"),
        ((frames, mfcc[:, :100]), r"mfcc must be \(B, 512, 20\), got \(1, 100, 20\)"),
        ((frames.double(), mfcc), r"frames must be float32, got torch.float64"),
        ((None, mfcc), r"FinoNet-rgbda needs frames, got NoneType"),
        ((frames, None), r"FinoNet-rgbda needs mfcc, got NoneType"),
        ((frames, torch.cat([mfcc, mfcc])), r"batch size: 1 vs 2"),
    ]
    for args, message in bad:
        with pytest.raises(ValueError, match=message):
            model(*args)
    nan_depth = frames.clone()
    nan_depth[0, 3, 3, 10, 10] = float("nan")
    with pytest.raises(ValueError, match="frames contains NaN or inf"):
        model(nan_depth, mfcc)
    with pytest.raises(ValueError, match="mfcc contains NaN or inf"):
        model(frames, torch.full_like(mfcc, float("inf")))
    with pytest.raises(ValueError, match=r"stem must be \(B, 8, 32, 16, 16\), got \(1, 8, 32, 15, 15\)"):
        model.forward_from_stem(torch.zeros(1, 8, 32, 15, 15), mfcc)
    with pytest.raises(ValueError, match=r"frames must be \(B, 4, 32, 32\), got \(1, 8, 4, 32, 32\)"):
        model.frame_stem(frames)
    with pytest.raises(ValueError, match="needs the sequence's first frame"):
        model.frame_stem(frames[:, 0])
    with pytest.raises(ValueError, match=r"reference must be \(B, 4, 32, 32\)"):
        model.frame_stem(frames[:, 0], frames[:, 0, :3])

    audio = FinoNet(preset("compact", "audio", 2)).eval()
    with pytest.raises(ValueError, match="FinoNet-audio takes no frames; pass None"):
        audio(frames, mfcc)
    with pytest.raises(ValueError, match="FinoNet-audio has no vision branch"):
        audio.frame_stem(frames[:, 0])
    depth = FinoNet(preset("compact", "depth", 2)).eval()
    with pytest.raises(ValueError, match="FinoNet-depth takes no mfcc; pass None"):
        depth(frames[:, :, 3:], mfcc)


def test_bad_configs_are_named():
    with pytest.raises(ValueError, match=r"unknown FinoNet preset 'huge'; choose one of \('paper', 'compact'\)"):
        preset("huge", "rgbd", 2)
    with pytest.raises(ValueError, match="modalities must be one of"):
        FinoNetConfig(modalities="rgb-d", num_classes=2)
    with pytest.raises(ValueError, match="image_size 12 is too small"):
        FinoNetConfig(modalities="rgbd", num_classes=2, image_size=12)
    with pytest.raises(ValueError, match=r"audio_windows must be >= 2 \* audio_kernel - 1 = 63"):
        FinoNetConfig(modalities="audio", num_classes=2, audio_windows=40)
    with pytest.raises(ValueError, match="num_classes must be >= 2"):
        FinoNetConfig(modalities="audio", num_classes=1)
    with pytest.raises(ValueError, match="stem_stride must be >= 1"):
        FinoNetConfig(modalities="rgb", num_classes=2, stem_stride=0)
    assert FinoNetConfig(modalities="rgb", num_classes=2, filters=[8, 8, 8]).filters == (8, 8, 8)  # JSON lists
