"""The microphone hears what the physics does: bursts at contacts, scrapes while sliding, grain, quiet otherwise."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from twin.audio import AudioConfig, Microphone
from twin.bullet import pybullet
from twin.materials import MATERIAL_NAMES, MaterialMap, material, sample_modes
from twin.robot import Baxter
from twin.world import World

TABLE_TOP = 0.626
SR = 16000
FRAME = 80  # 5 ms energy frames


class Scene:
    """A table (wood) and whatever the test drops, slides or pours on it; the microphone starts on `listen()`."""

    def __init__(self, robot: bool = False) -> None:
        self.world = World()
        self.materials = MaterialMap(self.world)
        c = self.world.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.4, 0.6, TABLE_TOP / 2])
        self.world.add_body("table", c.createMultiBody(0, shape, -1, [0.65, -0.2, TABLE_TOP / 2]))
        self.materials.assign("table", "wood")
        self.robot = Baxter(self.world) if robot else None
        if self.robot is not None:
            self.materials.assign_robot(self.robot)
        self.mic: Microphone | None = None

    def box(self, name: str, position, half: float = 0.03, mass: float = 0.2, mat: str = "plastic") -> int:
        c = self.world.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[half] * 3)
        body = self.world.add_body(name, c.createMultiBody(mass, shape, -1, list(position)))
        self.materials.assign(name, mat)
        return body

    def grains(self, n: int, centre=(0.65, -0.2), height: float = 0.12) -> None:
        """n 2 g spheres in a loose column above `centre`, falling together."""
        c = self.world.client
        shape = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.006)
        for i in range(n):
            layer, k = divmod(i, 16)
            xy = np.array(centre) + 0.016 * (np.array([k % 4, k // 4]) - 1.5)
            self.world.add_body(
                f"grain{i}", c.createMultiBody(0.002, shape, -1, [*xy, TABLE_TOP + height + 0.016 * layer])
            )
            self.materials.assign(f"grain{i}", "grain")

    def listen(self, seed: int = 0, **config) -> Microphone:
        self.mic = Microphone(
            self.world, self.robot, self.materials, AudioConfig(**config), np.random.default_rng(seed)
        )
        return self.mic

    def close(self) -> None:
        self.world.close()


@pytest.fixture
def scene():
    s = Scene()
    yield s
    s.close()


def envelope(audio: np.ndarray) -> np.ndarray:
    """RMS per 5 ms frame."""
    n = len(audio) // FRAME
    return np.sqrt(np.mean(audio[: n * FRAME].reshape(n, FRAME).astype(float) ** 2, axis=1))


def rms(audio: np.ndarray, mic: Microphone, t0: float, t1: float) -> float:
    segment = audio[round((t0 - mic.audio_t0) * SR) : round((t1 - mic.audio_t0) * SR)]
    return float(np.sqrt(np.mean(segment.astype(float) ** 2)))


def first_contact_time(scene: Scene, a: str, b: str, max_steps: int) -> float:
    """Step until bodies a and b touch (measured here, independently of the microphone)."""
    w = scene.world
    for _ in range(max_steps):
        w.step()
        points = w.client.getContactPoints(w.body(a), w.body(b))
        if any(p[8] <= 0.001 for p in points):
            return w.time_s
    raise AssertionError(f"{a} never touched {b}")


def drop(scene: Scene, height: float, xy=(0.65, -0.2), seed: int = 0) -> tuple[Microphone, float, np.ndarray]:
    scene.box("box", (*xy, TABLE_TOP + 0.03 + height))
    mic = scene.listen(seed)
    t_contact = first_contact_time(scene, "box", "table", 240)
    scene.world.step(60)
    return mic, t_contact, mic.read_all()


def settle(scene: Scene, seconds: float = 0.5) -> None:
    scene.world.step(round(seconds * 240))


# --- tests --------------------------------------------------------------------------------------
def test_silent_scene_is_quiet():
    scene = Scene(robot=True)
    try:
        scene.box("resting", (0.6, -0.3, TABLE_TOP + 0.03))
        scene.box("other", (0.7, -0.1, TABLE_TOP + 0.03), mat="ceramic")
        settle(scene)
        mic = scene.listen()
        scene.world.step(240)
        audio = mic.read_all()
        room = mic.config.gain * mic.config.room_noise_rms
        assert float(np.sqrt(np.mean(audio.astype(float) ** 2))) < 2 * room
        assert np.abs(audio).max() < 0.02
        assert [e for e in mic.events if e.kind != "grain"] == []
    finally:
        scene.close()


def test_snr_sets_the_room_noise_level():
    levels = []
    for snr_db in (30.0, 10.0):
        scene = Scene()
        try:
            mic = scene.listen(snr_db=snr_db)
            scene.world.step(120)
            levels.append(float(np.sqrt(np.mean(mic.read_all().astype(float) ** 2))))
        finally:
            scene.close()
    assert levels[1] / levels[0] == pytest.approx(10.0, rel=0.1)  # 20 dB apart
    assert levels[0] == pytest.approx(AudioConfig().gain * AudioConfig().room_noise_rms, rel=0.1)


class DomainDraw:  # the audio fields of a twin.domain.Domain
    audio_snr_db, room_noise_dbfs, room_noise_exponent = 20.0, -45.0, 2.0


def test_domain_sets_room_noise_level_and_colour(scene):
    config = AudioConfig().with_domain(DomainDraw())
    assert (config.snr_db, config.room_noise_dbfs, config.room_noise_exponent) == (20.0, -45.0, 2.0)
    mic = scene.listen(**{k: getattr(config, k) for k in ("snr_db", "room_noise_dbfs", "room_noise_exponent")})
    scene.world.step(240)
    audio = mic.read_all().astype(float)
    assert 20 * np.log10(np.sqrt(np.mean(audio**2))) == pytest.approx(-45.0, abs=1.5)
    # Brown noise: about 6 dB less power per octave.
    f, power = scipy.signal.welch(audio, fs=SR, nperseg=2048)

    def octave(lo):
        return power[(f >= lo) & (f < 2 * lo)].mean()

    slopes = [10 * np.log10(octave(2 * lo) / octave(lo)) for lo in (100, 200, 400, 800)]
    assert np.mean(slopes) == pytest.approx(-6.0, abs=1.5)


def test_drop_bursts_within_10_ms_of_first_contact(scene):
    mic, t_contact, audio = drop(scene, 0.2)
    impacts = [e for e in mic.events if e.kind == "impact"]
    assert impacts and abs(impacts[0].t - t_contact) <= 1 / 240
    env = envelope(audio)
    frame_t = mic.audio_t0 + (np.arange(len(env)) + 0.5) * FRAME / SR
    before = env[frame_t < t_contact - 0.02]
    loud = np.flatnonzero(env > 10 * np.median(before))
    assert loud.size and abs(frame_t[loud[0]] - t_contact) <= 0.010
    assert rms(audio, mic, t_contact - 0.005, t_contact + 0.010) >= 10 * rms(
        audio, mic, t_contact - 0.1, t_contact - 0.01
    )


def test_higher_drop_is_louder():
    burst = []
    for height in (0.03, 0.3):
        scene = Scene()
        try:
            mic, t_contact, audio = drop(scene, height)
            burst.append(rms(audio, mic, t_contact - 0.005, t_contact + 0.05))
        finally:
            scene.close()
    assert burst[1] > 2 * burst[0]


def test_collision_between_objects_is_audible(scene):
    # The target is static so that nothing slides after the hit: the burst must be the impact itself.
    target = scene.box("target", (0.65, -0.2, TABLE_TOP + 0.05), half=0.05, mass=0.0, mat="ceramic")
    mover = scene.box("mover", (0.55, -0.2, TABLE_TOP + 0.07), half=0.02, mat="wood")
    scene.world.client.resetBaseVelocity(mover, [1.5, 0, 0], [0, 0, 0])
    mic = scene.listen()
    t_contact = first_contact_time(scene, "mover", "target", 60)
    scene.world.step(12)
    audio = mic.read_all()
    assert any(e.kind == "impact" and set(e.bodies) == {mover, target} for e in mic.events)
    assert rms(audio, mic, t_contact - 0.005, t_contact + 0.010) >= 10 * rms(audio, mic, mic.audio_t0, t_contact - 0.01)


def test_sliding_scrapes_while_it_lasts(scene):
    body = scene.box("slider", (0.45, -0.2, TABLE_TOP + 0.03), half=0.04, mass=0.5, mat="wood")
    settle(scene)
    mic = scene.listen()
    scene.world.step(48)  # 0.2 s of quiet
    t_start = scene.world.time_s
    for _ in range(120):  # 0.5 s pushed at 0.2 m/s
        scene.world.client.resetBaseVelocity(body, [0.2, 0, 0], [0, 0, 0])
        scene.world.step()
    t_end = scene.world.time_s
    scene.world.step(96)
    audio = mic.read_all()
    quiet = rms(audio, mic, mic.audio_t0, t_start)
    windows = np.arange(t_start + 0.02, t_end - 0.05, 0.05)
    assert all(rms(audio, mic, t, t + 0.05) > 5 * quiet for t in windows)  # sustained, not one burst
    assert rms(audio, mic, t_end + 0.2, t_end + 0.4) < 2 * quiet
    scrape_t = [e.t for e in mic.events if e.kind == "scrape"]
    assert scrape_t and t_start <= min(scrape_t) and max(scrape_t) <= t_end + 0.1  # it coasts ~50 ms


def spectral_centroid(audio: np.ndarray) -> float:
    power = np.abs(np.fft.rfft(audio.astype(float))) ** 2
    return float(np.sum(np.fft.rfftfreq(len(audio), 1 / SR) * power) / np.sum(power))


def test_falling_particles_make_grain_sound(scene):
    scene.grains(48)
    mic = scene.listen()
    scene.world.step(120)
    audio = mic.read_all()
    grain = [e for e in mic.events if e.kind == "grain"]
    assert len(grain) >= 3
    first = grain[0].t
    assert rms(audio, mic, first, first + 0.1) >= 10 * rms(audio, mic, mic.audio_t0, first - 0.01)
    # Grain is high-pitched: brighter than a box dropped on the same table.
    box_scene = Scene()
    try:
        box_mic, t_contact, box_audio = drop(box_scene, 0.1)
    finally:
        box_scene.close()
    grain_segment = audio[round((first - mic.audio_t0) * SR) :][: SR // 5]
    box_segment = box_audio[round((t_contact - box_mic.audio_t0) * SR) :][: SR // 5]
    assert spectral_centroid(grain_segment) > 1.5 * spectral_centroid(box_segment)
    # ... and quiet: even merged over a tick, grains are softer than one box landing from a similar height.
    box_impact = next(e for e in box_mic.events if e.kind == "impact")
    assert max(e.amplitude for e in grain) < box_impact.amplitude


def test_farther_drop_is_quieter():
    heard = {}
    for xy in ((0.35, 0.0), (1.0, -0.7)):
        scene = Scene()
        try:
            mic, t_contact, audio = drop(scene, 0.1, xy)
            impact = next(e for e in mic.events if e.kind == "impact")
            distance = np.linalg.norm(np.array([*xy, TABLE_TOP]) - mic.position)
            heard[xy] = (distance, impact.amplitude, rms(audio, mic, t_contact - 0.005, t_contact + 0.05))
        finally:
            scene.close()
    (near_r, near_a, near_rms), (far_r, far_a, far_rms) = heard.values()
    assert far_r > 3 * near_r
    assert near_a / far_a == pytest.approx(min(far_r, 1e9) / max(near_r, 0.1), rel=0.15)  # 1/r
    assert near_rms > 2 * far_rms


def run_episode(seed: int, stream: bool = False) -> np.ndarray:
    """A drop, grain and a slide that stops and starts again; `stream` reads chunks all along."""
    scene = Scene()
    try:
        body = scene.box("box", (0.6, -0.2, TABLE_TOP + 0.13))
        scene.grains(16, centre=(0.75, -0.3))
        mic = scene.listen(seed)
        for tick in range(220):
            if 100 <= tick < 140 or 170 <= tick < 200:
                scene.world.client.resetBaseVelocity(body, [0.2, 0, 0], [0, 0, 0])
            scene.world.step()
            if stream and tick % 7 == 0:
                mic.read_chunk(mic.audio_t0, scene.world.time_s)
        assert {"impact", "scrape", "grain"} <= {e.kind for e in mic.events}
        return mic.read_all()
    finally:
        scene.close()


def test_same_seed_same_samples():
    a, b, c = run_episode(7), run_episode(7), run_episode(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # When the audio is read never changes what it is (only float rounding of block convolutions).
    np.testing.assert_allclose(run_episode(7, stream=True), a, atol=1e-6)


def test_samples_follow_the_simulation_clock(scene):
    scene.box("box", (0.65, -0.2, TABLE_TOP + 0.1))
    settle(scene, 0.1)
    mic = scene.listen()
    chunks, t = [], mic.audio_t0
    for ticks in (7, 1, 31, 53, 149):  # odd tick counts: 66.67 samples per tick
        scene.world.step(ticks)
        chunks.append(mic.read_chunk(t, scene.world.time_s))
        t = scene.world.time_s
    audio = mic.read_all()
    duration = scene.world.time_s - mic.audio_t0
    assert abs(len(audio) - duration * SR) <= 1
    assert audio.dtype == np.float32 and np.abs(audio).max() <= 1.0
    np.testing.assert_allclose(np.concatenate(chunks), audio, atol=1e-6)  # streaming reads what batch reads
    with pytest.raises(ValueError, match="outside the recorded span"):
        mic.read_chunk(t, t + 0.1)


def test_ego_noise_follows_joint_speed():
    levels = []
    for move in (False, True):
        scene = Scene(robot=True)
        try:
            settle(scene, 0.2)
            mic = scene.listen()
            q, _ = scene.robot.arm_state("right")
            if move:
                scene.robot.command_arm("right", q + np.array([0.4, -0.3, 0.0, 0.2, 0.0, 0.3, 0.0]))
            scene.world.step(120)
            assert [e for e in mic.events if e.kind == "impact"] == []
            levels.append(float(np.sqrt(np.mean(mic.read_all().astype(float) ** 2))))
        finally:
            scene.close()
    assert levels[1] > 5 * levels[0]


def test_smaller_objects_ring_higher():
    for name in MATERIAL_NAMES:
        mat = material(name)
        small = sample_modes(mat, 0.5 * mat.reference_size_m, np.random.default_rng(0), 1e6)
        large = sample_modes(mat, 2.0 * mat.reference_size_m, np.random.default_rng(0), 1e6)
        np.testing.assert_allclose(small.frequencies_hz, 4 * large.frequencies_hz)
        assert small.amplitudes.sum() == pytest.approx(1.0)


def test_bad_input_is_named(scene):
    with pytest.raises(ValueError, match="output_gain"):
        AudioConfig(output_gain=0.0)
    with pytest.raises(ValueError, match="room_noise_exponent"):
        AudioConfig(room_noise_exponent=9.0)
    with pytest.raises(ValueError, match="unknown material 'jelly'"):
        scene.materials.assign("table", "jelly")
    c = scene.world.client
    stray = c.createMultiBody(0.1, c.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.02), -1, [0.65, -0.2, 0.7])
    scene.listen()
    with pytest.raises(KeyError, match=f"no material for body {stray}"):
        scene.world.step(60)
