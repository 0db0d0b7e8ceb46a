import librosa
import numpy as np
import pytest

from monitor import features
from monitor.features import FeatureConfig

CFG = FeatureConfig()


def known_signal(seconds: float = 3.0, sr: int = 16000) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    rng = np.random.default_rng(1)
    return (
        0.3 * np.sin(2 * np.pi * 440 * t)
        + 0.2 * np.sin(2 * np.pi * 2500 * t * (1 + t / 10))
        + 0.05 * rng.standard_normal(t.size)
    ).astype(np.float32)


def test_mfcc_matches_librosa_on_a_known_signal():
    y = known_signal()
    ours = features.mfcc_windows(y, 16000, CFG)
    ref = librosa.feature.mfcc(y=y, sr=16000, n_mfcc=20, n_fft=512, hop_length=512, center=False, n_mels=40).T
    assert ours.shape == (1 + (y.size - 512) // 512, 20) == ref.shape
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-3)


def test_mfcc_is_padded_or_clipped_to_the_window_count():
    y = known_signal()
    raw = features.mfcc_windows(y, 16000, CFG)
    short = features.mfcc(y, 16000, FeatureConfig(audio_windows=200))
    assert short.shape == (200, 20) and short.dtype == np.float32
    np.testing.assert_array_equal(short[: len(raw)], raw)
    assert not short[len(raw) :].any()  # zeros after the clip
    clipped = features.mfcc(y, 16000, FeatureConfig(audio_windows=10))
    np.testing.assert_array_equal(clipped, raw[:10])


def test_mfcc_of_a_prefix_is_a_prefix_of_the_mfcc():
    y = known_signal()
    full = features.mfcc_windows(y, 16000, CFG)
    n = 16000 + 123
    prefix = features.mfcc_windows(y[:n], 16000, CFG)
    assert len(prefix) == features.windows_until(n, CFG)
    np.testing.assert_allclose(prefix, full[: len(prefix)], rtol=1e-5, atol=1e-4)


def test_stereo_is_mixed_down_and_other_rates_resampled():
    y = known_signal()
    mono = features.mfcc_windows(y, 16000, CFG)
    for layout in (np.stack([y, y], axis=1), np.stack([y, y])):  # (samples, channels) and (channels, samples)
        np.testing.assert_allclose(features.mfcc_windows(layout, 16000, CFG), mono, rtol=1e-5, atol=1e-4)
    y44 = librosa.resample(y, orig_sr=16000, target_sr=44100)
    resampled = features.mfcc_windows(y44, 44100, CFG)
    assert abs(len(resampled) - len(mono)) <= 1
    n = min(len(resampled), len(mono))
    # the same sound: the coefficient trajectories agree closely (resampling is not bit-exact)
    corr = np.corrcoef(resampled[:n, 1:].ravel(), mono[:n, 1:].ravel())[0, 1]
    assert corr > 0.99


def test_bad_audio_is_an_explicit_error():
    with pytest.raises(ValueError, match="empty"):
        features.mfcc(np.zeros(0, np.float32), 16000, CFG)
    with pytest.raises(ValueError, match="NaN"):
        features.mfcc(np.full(1000, np.nan, np.float32), 16000, CFG)
    with pytest.raises(ValueError, match="float"):
        features.mfcc(np.zeros(1000, np.int16), 16000, CFG)


def test_sampling_takes_four_approach_and_four_retreat_frames():
    times = np.arange(100) * 0.1  # 0.0 .. 9.9 s
    phases = {"approach": [0.0, 3.0], "manipulate": [3.0, 7.0], "retreat": [7.0, 10.0]}
    seen = np.ones(100, bool)
    idx = features.sample_indices(times, seen, 8, phases=phases)
    assert idx.tolist() == [0, 10, 20, 30, 70, 80, 89, 99]  # evenly spaced over each phase, ends included
    rng = np.random.default_rng(0)
    draws = [features.sample_indices(times, seen, 8, phases=phases, rng=rng) for _ in range(20)]
    for d in draws:
        assert np.all(times[d[:4]] <= 3.0) and np.all(times[d[4:]] >= 7.0)
        assert np.all(np.diff(d) > 0)  # chronological, no repeats
    assert len({tuple(d) for d in draws}) > 10  # really random
    again = [features.sample_indices(times, seen, 8, phases=phases, rng=np.random.default_rng(0)) for _ in range(1)]
    np.testing.assert_array_equal(again[0], draws[0])  # same seed, same frames


def test_sampling_skips_occluded_frames_and_falls_back_to_time_halves():
    times = np.arange(100) * 0.1
    seen = np.ones(100, bool)
    seen[[0, 99]] = False  # the arm in front of the camera
    seen[40:60] = False
    idx = features.sample_indices(times, seen, 8)  # no phases: halves of [0, 9.9]
    assert seen[idx].all()
    assert np.all(times[idx[:4]] < 4.95) and np.all(times[idx[4:]] >= 4.95)
    assert idx[0] == 1 and idx[-1] == 98
    for _ in range(10):
        assert seen[features.sample_indices(times, seen, 8, rng=np.random.default_rng(_))].all()


def test_partial_execution_samples_only_the_observed_part():
    times = np.arange(100) * 0.1
    phases = {"approach": [0.0, 3.0], "retreat": [7.0, 10.0]}
    seen = np.ones(100, bool)
    until = features.observed_until(times, 0.5)
    assert until == pytest.approx(4.95)
    idx = features.sample_indices(times, seen, 8, phases=phases, until=until)  # retreat not reached yet: halves
    assert times[idx].max() <= until
    assert np.all(times[idx[:4]] < until / 2) and np.all(times[idx[4:]] >= until / 2)
    with pytest.raises(ValueError, match="no visible frame"):
        features.sample_indices(times, np.zeros(100, bool), 8)
    with pytest.raises(ValueError, match="fraction"):
        features.observed_until(times, 0.0)


def test_preprocess_crops_the_fino_region_of_a_full_frame():
    rgb = np.zeros((2, 480, 640, 3), np.uint8)
    depth = np.full((2, 480, 640), 2000, np.uint16)
    rgb[:, 160:384, 220:444] = (200, 100, 50)  # exactly the FINO-Net crop
    depth[:, 160:384, 220:444] = 1500
    out = features.preprocess_frames(rgb, depth, FeatureConfig(image_size=32), region=features.FULL_FRAME)
    assert out.shape == (2, 4, 32, 32) and out.dtype == np.float32
    np.testing.assert_allclose(out[0, :3, :, :].mean(axis=(1, 2)), np.array([200, 100, 50]) / 255, atol=1e-6)
    np.testing.assert_allclose(out[:, 3], 1.5 / 3.0, atol=1e-6)
    # frames stored as the crop itself (the twin's default) give the same input
    crop = features.preprocess_frames(
        rgb[:, 160:384, 220:444], depth[:, 160:384, 220:444], FeatureConfig(image_size=32)
    )
    np.testing.assert_allclose(crop, out, atol=1e-6)


def test_preprocess_rejects_bad_frames():
    rgb, depth = np.zeros((2, 24, 24, 3), np.uint8), np.zeros((2, 24, 24), np.uint16)
    with pytest.raises(ValueError, match="rgb must be"):
        features.preprocess_frames(rgb[..., :2], depth, CFG)
    with pytest.raises(ValueError, match="depth must be"):
        features.preprocess_frames(rgb, depth[:, :20], CFG)
    with pytest.raises(ValueError, match="NaN"):
        features.preprocess_frames(rgb, np.full((2, 24, 24), np.nan, np.float32), CFG)
    with pytest.raises(ValueError, match="outside"):
        features.preprocess_frames(rgb, depth, CFG, region=(0, 0, 100, 100))


def test_occlusion_by_mean_depth():
    frames = np.zeros((3, 4, 8, 8), np.float32)
    frames[:, 3] = np.array([1.2, 0.3, 0.9])[:, None, None] / CFG.depth_max_m
    assert features.visible(features.mean_depth_m(frames, CFG), CFG).tolist() == [True, False, True]


def test_augmentation_is_the_same_for_every_frame_and_for_rgb_and_depth():
    rng = np.random.default_rng(0)
    base = rng.random((1, 4, 16, 16)).astype(np.float32)
    seq = np.repeat(base, 8, axis=0)
    flips = jitters = 0
    for seed in range(40):
        out = features.augment(seq, np.random.default_rng(seed))
        assert np.allclose(out, out[:1])  # identical frames stay identical: one transform per sequence
        flipped = np.allclose(out[0, 3], base[0, 3, ::-1, :])
        assert flipped or np.allclose(out[0, 3], base[0, 3])  # depth is flipped or untouched, never jittered
        rgb_ref = base[0, :3, ::-1, :] if flipped else base[0, :3]
        flips += flipped
        jitters += not np.allclose(out[0, :3], rgb_ref, atol=1e-5)
    assert 10 <= flips <= 30 and 2 <= jitters <= 16  # p = 0.5 and p = 0.2
