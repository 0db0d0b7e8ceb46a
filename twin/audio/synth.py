"""Contact-sound synthesis in plain numpy: modal rings, contact pulses, surface slope profiles, coloured noise;
nothing here touches the simulator, so it can be tested on its own."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import signal as sps

from twin.materials import Material, Modes, sample_modes


def modal_ring(modes: Modes, sample_rate: int, max_duration_s: float) -> np.ndarray:
    """Impulse response of the modes: sum of a_k exp(-6.9 t / T60_k) sin(2 pi f_k t), cut at its RT60."""
    n = max(1, math.ceil(min(float(modes.decays_s.max()), max_duration_s) * sample_rate))
    t = np.arange(n) / sample_rate
    out = np.zeros(n)
    for f, a, d in zip(modes.frequencies_hz, modes.amplitudes, modes.decays_s):
        m = min(n, math.ceil(d * sample_rate))  # each mode only as long as it rings
        out[:m] += a * np.exp(-t[:m] * (math.log(1000.0) / d)) * np.sin(2 * math.pi * f * t[:m])
    return out


def contact_pulse(contact_time_s: float, sample_rate: int) -> np.ndarray:
    """Half-sine force pulse of unit area: the low-pass that makes soft contacts dull."""
    m = max(1, round(contact_time_s * sample_rate))
    pulse = np.sin(np.pi * (np.arange(m) + 0.5) / m)
    return pulse / pulse.sum()


def struck_pair(
    a: "Part", b: "Part", rng: np.random.Generator, sample_rate: int, max_duration_s: float, weight_b: float = 1.0
) -> np.ndarray:
    """Both bodies ring (b scaled by `weight_b`), excited by the softer one's contact pulse."""
    limit = 0.45 * sample_rate
    ring_a = modal_ring(sample_modes(a.material, a.size_m, rng, limit), sample_rate, max_duration_s)
    ring_b = weight_b * modal_ring(sample_modes(b.material, b.size_m, rng, limit), sample_rate, max_duration_s)
    if len(ring_a) < len(ring_b):
        ring_a, ring_b = ring_b, ring_a
    ring_a[: len(ring_b)] += ring_b
    pulse = contact_pulse(max(a.material.contact_time_s, b.material.contact_time_s), sample_rate)
    return np.convolve(ring_a, pulse)[: len(ring_a)]


def slope_profile(rng: np.random.Generator, n: int, tilt_db_per_octave: float) -> np.ndarray:
    """A periodic random surface slope profile of unit RMS whose spectrum changes by `tilt` dB per octave (< 0: duller)."""
    spectrum = rng.standard_normal(n // 2 + 1) + 1j * rng.standard_normal(n // 2 + 1)
    k = np.arange(n // 2 + 1, dtype=float)
    k[0] = 1.0
    spectrum *= k ** (tilt_db_per_octave / (20 * math.log10(2)))
    spectrum[0] = 0.0
    profile = np.fft.irfft(spectrum, n)
    return profile / profile.std()


def power_law_sos(exponent: float, sample_rate: int, low_hz: float = 20.0, per_decade: int = 2) -> np.ndarray:
    """A filter whose power response falls as 1/f^exponent above `low_hz` (flat below it).

    First-order sections with poles log-spaced R = 10^(1/per_decade) apart, each with its zero
    R^(exponent/2) above its pole: every section falls 20 dB/decade between the two, so the
    cascade averages 10 x exponent dB/decade (within 10% up to ~4 kHz at 16 kHz).
    """
    n = math.ceil(math.log10(0.5 * sample_rate / low_hz) * per_decade)
    poles_hz = low_hz * 10.0 ** (np.arange(n) / per_decade)
    zeros_hz = np.minimum(poles_hz * 10.0 ** (exponent / (2 * per_decade)), 0.49 * sample_rate)
    return sps.zpk2sos(np.exp(-2 * np.pi * zeros_hz / sample_rate), np.exp(-2 * np.pi * poles_hz / sample_rate), 1.0)


@lru_cache(maxsize=64)
def _unit_rms_scale(sos_bytes: bytes, sections: int) -> float:
    """1 / the RMS gain of a filter (second-order sections, as bytes): its impulse response's energy over 2^15
    samples. Cached: each episode's microphone makes the same few filters, and each costs ~15 ms."""
    impulse = np.zeros(1 << 15)
    impulse[0] = 1.0
    response = sps.sosfilt(np.frombuffer(sos_bytes).reshape(sections, 6).copy(), impulse)
    return 1.0 / math.sqrt(float(np.sum(response**2)))


class FilteredNoise:
    """Streaming Gaussian noise through a filter, scaled to unit RMS; successive draws join seamlessly."""

    def __init__(self, sos: np.ndarray, rng: np.random.Generator) -> None:
        self.sos = sos
        self.rng = rng
        self.scale = _unit_rms_scale(np.ascontiguousarray(sos, dtype=float).tobytes(), sos.shape[0])
        self.state = np.zeros((sos.shape[0], 2))

    def draw(self, n: int) -> np.ndarray:
        out, self.state = sps.sosfilt(self.sos, self.rng.standard_normal(n), zi=self.state)
        return self.scale * out


@dataclass
class Part:
    """A body link as the microphone hears it."""

    material: Material
    size_m: float
    """Largest extent of the link's bounding box when first heard."""
    mass_kg: float
    """Mass of the whole body; infinite for static and fixed-base bodies (the robot)."""
    moves: bool = True
    """False for the base of a static or fixed-base body (its velocity is zero)."""

    @property
    def driven(self) -> bool:
        """A moving link of a fixed-base body: the robot, pushed by its motors."""
        return self.moves and math.isinf(self.mass_kg)

    @property
    def grain(self) -> bool:
        return self.material.name == "grain"
