"""Failure injection and recorded episodes: every Table II pair on demand, determinism, one clock, sound at contacts."""

from __future__ import annotations

import numpy as np
import pytest

from twin.camera import CameraConfig
from twin.failures import CAUSES, FailureSpec, causes_for, sample_failure
from twin.labels import TABLE_II, check_failure
from twin.recording import EpisodeConfig, SensorConfig, record_episode


def small() -> EpisodeConfig:
    return EpisodeConfig(sensors=SensorConfig(camera=CameraConfig(size=(32, 32), hand_window_px=72, hand_size=16)))


PAIRS = [(action, label) for action, row in TABLE_II.items() for label in row if label != "success"]


@pytest.mark.slow
@pytest.mark.parametrize("action, failure", PAIRS)
def test_every_table_ii_pair_can_be_produced(action: str, failure: str) -> None:
    labels = []
    for seed in range(3):
        episode = record_episode(action, seed, failure, small())
        labels.append((episode.label, episode.cause))
        assert episode.cause in {c.name for c in causes_for(action, failure)}
        if episode.label == failure:
            assert episode.onset_s is not None and 0.0 <= episode.onset_s <= episode.duration_s
            return
    pytest.fail(f"{action}/{failure} was asked for 3 times and the oracle saw {labels}")


def test_a_failure_the_action_cannot_show_quotes_table_ii() -> None:
    with pytest.raises(ValueError, match="Table II has for push: success 30, collision 2, miss 6, overturn 23"):
        check_failure("push", "overflow")
    with pytest.raises(ValueError, match="Table II"):
        record_episode("push", 0, "overflow", small())


def test_every_cause_documents_its_ranges_and_round_trips() -> None:
    rng = np.random.default_rng(0)
    for cause in CAUSES.values():
        assert cause.summary and cause.ranges
        for action in cause.actions:
            spec = sample_failure(action, cause.produces, rng)
            for name, value in spec.parameters.items():
                lo, hi = CAUSES[spec.cause].ranges[name]
                assert lo <= value <= hi
            assert FailureSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValueError, match="unknown failure cause"):
        FailureSpec.from_dict({"cause": "gremlins", "intended": "miss", "parameters": {}})


def test_same_seed_gives_identical_episode_arrays() -> None:
    a = record_episode("push", 5, "miss", small())
    b = record_episode("push", 5, "miss", small())
    for name in ("rgb", "depth", "frame_t", "audio", "joint_q", "hand_rgb", "hand_region"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.label, a.cause, a.onset_s, a.meta["failure"]) == (b.label, b.cause, b.onset_s, b.meta["failure"])
    c = record_episode("push", 6, "miss", small())
    assert not np.array_equal(a.audio[: len(c.audio)], c.audio[: len(a.audio)])


def test_streams_share_one_clock_and_sound_rises_at_contacts() -> None:
    episode = record_episode("pick_place", 2, "success", small())
    rate = episode.meta["audio"]["sample_rate"]
    assert episode.rgb.shape[1:] == (32, 32, 3) and episode.depth.dtype == np.uint16
    assert episode.hand_rgb.shape == (len(episode.rgb), 16, 16, 3) and episode.hand_region.shape == (
        len(episode.rgb),
        4,
    )
    assert SensorConfig().camera.hand_window_px > 0  # the default data carries the window around the gripper
    np.testing.assert_allclose(np.diff(episode.frame_t), 0.1, atol=1.0 / 240)  # 10 Hz on the sim clock
    assert abs(episode.audio_t0 + len(episode.audio) / rate - episode.duration_s) < 0.05
    assert episode.joint_t[0] <= episode.frame_t[0] and episode.joint_t[-1] >= episode.frame_t[-1] - 0.05
    for t0, t1 in episode.phases.values():
        assert 0.0 <= t0 <= t1 <= episode.duration_s
    # The put-down (the end of the manipulation) rings out over the recording's usual level: the motors' hum.
    envelope = np.sqrt(np.convolve(episode.audio.astype(float) ** 2, np.ones(160) / 160, mode="same"))
    t = episode.audio_t0 + np.arange(len(envelope)) / rate
    put_down = episode.phases["manipulate"][1]
    assert envelope[(t >= put_down - 0.6) & (t <= put_down + 0.2)].max() > 3 * np.median(envelope)
