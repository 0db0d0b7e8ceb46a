import dataclasses

import numpy as np
import pytest
import torch
from conftest import CLASSES, PHASES, SR, hand_only, synth_episode, tiny_train_config

from monitor import features
from monitor.checkpoint import load_checkpoint
from monitor.ensemble import combine
from monitor.model import FinoNet
from monitor.streaming import StreamingMonitor


def batch_predict(ckpt, ep, upto: int, phases) -> np.ndarray:
    """What the batch pipeline predicts from frames 0..upto and the audio heard until then."""
    cfg = features.FeatureConfig.from_dict(ckpt.features)
    hand = [ep[k][: upto + 1] if k in ep else None for k in ("hand_rgb", "hand_depth")]
    frames = features.preprocess_views(ep["rgb"][: upto + 1], ep["depth"][: upto + 1], cfg, None, *hand)
    times = ep["frame_t"][: upto + 1]
    idx = features.sample_indices(
        times, features.visible(features.mean_depth_m(frames, cfg), cfg), cfg.n_frames, phases=phases, until=times[-1]
    )
    audio = ep["audio"][: features.samples_until(times[-1], 0.0, SR)]
    x = torch.from_numpy(frames[idx][None])[:, :, ckpt.config.input_channels]
    m = torch.from_numpy(features.mfcc(audio, SR, cfg)[None])
    with torch.no_grad():
        return torch.softmax(ckpt.model(x, m), dim=1)[0].numpy()


@pytest.mark.parametrize(
    "phases, frame_delta, ensemble",
    [(PHASES, True, False), (None, True, False), (PHASES, False, False), (PHASES, True, True)],
)
def test_streaming_predictions_equal_the_batch_model(trained_run, phases, frame_delta, ensemble):
    ckpt = load_checkpoint(trained_run / "best.pt")
    if not frame_delta:  # the paper's way: a frame's stem is its own (random weights: equality needs no training)
        torch.manual_seed(0)
        ckpt.config = dataclasses.replace(ckpt.config, frame_delta=False)
        ckpt.model = FinoNet(ckpt.config).eval()
    if ensemble:  # the trained network and a random one: their stems travel stacked, their probabilities averaged
        torch.manual_seed(0)
        ckpt.model = combine([ckpt, dataclasses.replace(ckpt, model=FinoNet(ckpt.config).eval())], ["a", "b"])
    ep = synth_episode("spill", np.random.default_rng(5))
    monitor = StreamingMonitor(ckpt)
    monitor.reset(phases=phases)
    stems = []
    original = ckpt.model.frame_stem
    ckpt.model.frame_stem = lambda x, reference=None: stems.append(x.shape[0]) or original(x, reference)
    heard = 0
    checked = 0
    for i, t in enumerate(ep["frame_t"]):
        n = features.samples_until(t, 0.0, SR)
        monitor.update(ep["rgb"][i], ep["depth"][i], ep["audio"][heard:n], t)
        heard = n
        if i >= 3:  # a visible frame exists from the first one on
            streamed = monitor.predict()
            assert list(streamed) == list(CLASSES)
            np.testing.assert_allclose(list(streamed.values()), batch_predict(ckpt, ep, i, phases), atol=1e-5)
            checked += 1
    assert checked == len(ep["frame_t"]) - 3
    assert set(stems) == {1} and len(stems) == int(
        (ep["depth"].mean(axis=(1, 2)) >= 600).sum()
    )  # one stem per visible frame


@pytest.mark.parametrize("with_hand", [True, False])
def test_streaming_with_a_hand_window_equals_the_batch_model(hand_dir, tmp_path, with_hand):
    from monitor.train import train

    ckpt = load_checkpoint(train(tiny_train_config(hand_dir, tmp_path / "run", epochs=1)) / "best.pt")
    assert ckpt.config.views == 2
    ep = hand_only(synth_episode("spill", np.random.default_rng(5)))
    if not with_hand:  # whole-crop mode: the crop stands in for the window
        ep = {k: v for k, v in ep.items() if not k.startswith("hand")}
    monitor = StreamingMonitor(ckpt)
    monitor.reset(phases=PHASES)
    heard = 0
    for i, t in enumerate(ep["frame_t"]):
        n = features.samples_until(t, 0.0, SR)
        hand = (ep["hand_rgb"][i], ep["hand_depth"][i]) if with_hand else None
        monitor.update(ep["rgb"][i], ep["depth"][i], ep["audio"][heard:n], t, hand)
        heard = n
    streamed = list(monitor.predict().values())
    np.testing.assert_allclose(streamed, batch_predict(ckpt, ep, len(ep["frame_t"]) - 1, PHASES), atol=1e-5)


def test_streaming_rejects_bad_input(trained_run):
    monitor = StreamingMonitor(trained_run / "best.pt")
    with pytest.raises(ValueError, match="no visible frame"):
        monitor.predict()
    ep = synth_episode("miss", np.random.default_rng(0))
    monitor.update(ep["rgb"][0], ep["depth"][0], ep["audio"][:800], 0.0)
    with pytest.raises(ValueError, match="times must increase"):
        monitor.update(ep["rgb"][1], ep["depth"][1], ep["audio"][800:1600], 0.0)
    with pytest.raises(ValueError, match="NaN"):
        monitor.update(ep["rgb"][1], np.full((24, 24), np.nan, np.float32), None, 0.1)
    with pytest.raises(ValueError, match="rgb must be"):
        monitor.update(ep["rgb"][1][..., :2], ep["depth"][1], None, 0.2)


def feed(monitor, ep, frames) -> None:
    """Update `monitor` with episode frames `frames` (indices, increasing), each with the audio since the last."""
    heard = 0
    for i in frames:
        n = features.samples_until(ep["frame_t"][i], 0.0, SR)
        monitor.update(ep["rgb"][i], ep["depth"][i], ep["audio"][heard:n], ep["frame_t"][i])
        heard = n


@pytest.mark.parametrize("ensemble", [False, True])
def test_the_incremental_verdict_carries_the_recurrence_the_sampled_one_reruns(trained_run, ensemble):
    ckpt = load_checkpoint(trained_run / "best.pt")
    if ensemble:
        torch.manual_seed(0)
        ckpt.model = combine([ckpt, dataclasses.replace(ckpt, model=FinoNet(ckpt.config).eval())], ["a", "b"])
    ep = synth_episode("spill", np.random.default_rng(5))
    ep["depth"][:] = 1300  # every frame visible: 8 of them are exactly what the sampled decision takes
    spacing = float(np.diff(ep["frame_t"])[0])
    every = StreamingMonitor(ckpt)
    every.reset(stride_s=0.999 * spacing)  # commits every frame
    feed(every, ep, range(8))
    np.testing.assert_allclose(list(every.predict_incremental().values()), list(every.predict().values()), atol=1e-5)
    # a longer stride commits frames 0, 2, 4, 6 and steps once on the latest, 7, without committing it:
    # the same as committing all five of them
    strided, subset = StreamingMonitor(ckpt), StreamingMonitor(ckpt)
    strided.reset(stride_s=1.999 * spacing)
    subset.reset(stride_s=1e-6)
    for monitor, frames in ((strided, range(8)), (subset, (0, 2, 4, 6, 7))):
        feed(monitor, ep, frames)
    first = list(strided.predict_incremental().values())
    np.testing.assert_allclose(first, list(subset.predict_incremental().values()), atol=1e-5)
    np.testing.assert_allclose(first, list(strided.predict_incremental().values()), atol=1e-6)  # no double commit
    with pytest.raises(ValueError, match="stride_s must be positive"):
        strided.reset(stride_s=0.0)
