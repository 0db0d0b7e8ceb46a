"""What things sound like: per-material modal and scrape parameters, and which body is made of what.

Modal synthesis in the manner of ThreeDWorld's PyImpact: a struck object rings as a sum of
damped sinusoids ("modes"), each with a frequency, a relative power and a decay time. Every
impact draws a fresh set of modes around the material's mean values (log-normal spread on
frequency and decay, normal spread on power in dB), so that two drops of the same box never
sound sample-identical, just as in a real recording.

The numbers below are hand-tuned to the character of each material (wood: low, short,
knocky; ceramic and glass: high, ringing; metal: inharmonic and long; cardboard and rubber:
dull and dead; grain: tiny, high and very short) at a reference object size. Size shifts
frequencies: geometrically similar objects ring at frequencies proportional to 1 / size, so a
mode at f for the reference size is at f x (reference_size / size) for another size, with the
factor clipped to `SIZE_FACTOR_LIMITS` (a table is not a scaled-up cup: it is a thin plate
whose modes stay audible).

Scraping uses two parameters per material: `roughness` (the level of the surface's slope
profile) and `scrape_tilt_db_per_octave` (its spectral tilt: negative is duller).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from twin.robot import Baxter
    from twin.world import World

MATERIAL_NAMES = ("wood", "plastic", "ceramic", "glass", "metal", "cardboard", "rubber", "grain")
SIZE_FACTOR_LIMITS = (0.5, 2.0)
"""Bounds of the size-driven frequency factor reference_size / size."""


@dataclass(frozen=True)
class Material:
    """The acoustic description of one material (mean modes at `reference_size_m`)."""

    name: str
    frequencies_hz: tuple[float, ...]
    """Mode centre frequencies at the reference size, Hz."""
    powers_db: tuple[float, ...]
    """Relative power of each mode, dB (0 = the loudest)."""
    decays_s: tuple[float, ...]
    """Time for each mode to decay by 60 dB (RT60), s."""
    reference_size_m: float
    """Object size (largest extent) the frequencies belong to."""
    contact_time_s: float
    """Duration of the contact force pulse (Hertzian contact): soft materials excite only low modes."""
    roughness: float
    """Relative level of the scrape noise this surface makes."""
    scrape_tilt_db_per_octave: float
    """Spectral tilt of the surface's slope profile (0: white, negative: duller)."""
    frequency_spread: float = 0.04
    """Standard deviation of log(frequency) drawn per impact (0.04: about +-4%)."""
    power_spread_db: float = 2.0
    """Standard deviation of each mode's power per impact, dB."""
    decay_spread: float = 0.15
    """Standard deviation of log(decay time) drawn per impact."""

    def __post_init__(self) -> None:
        n = len(self.frequencies_hz)
        if n == 0 or len(self.powers_db) != n or len(self.decays_s) != n:
            raise ValueError(
                f"material {self.name!r}: frequencies_hz, powers_db and decays_s need the same "
                f"non-zero length, got {n}, {len(self.powers_db)}, {len(self.decays_s)}"
            )
        if min(self.frequencies_hz) <= 0 or min(self.decays_s) <= 0:
            raise ValueError(f"material {self.name!r}: frequencies and decay times must be positive")
        if self.reference_size_m <= 0 or self.contact_time_s <= 0 or self.roughness < 0:
            raise ValueError(
                f"material {self.name!r}: reference_size_m and contact_time_s must be positive, roughness non-negative"
            )


@dataclass(frozen=True)
class Modes:
    """One draw of an object's modes, ready to synthesise."""

    frequencies_hz: np.ndarray
    amplitudes: np.ndarray
    """Linear amplitudes, summing to 1 (the loudness comes from the impact, not the material)."""
    decays_s: np.ndarray


MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material(
            "wood",
            (180, 420, 760, 1150, 1700, 2400, 3300),
            (0, -3, -6, -8, -11, -14, -18),
            (0.09, 0.07, 0.05, 0.04, 0.03, 0.02, 0.015),
            0.1,
            0.4e-3,
            1.0,
            -3.0,
        ),
        Material(
            "plastic",
            (350, 820, 1450, 2200, 3100, 4300),
            (0, -2, -5, -8, -12, -16),
            (0.05, 0.04, 0.03, 0.022, 0.015, 0.01),
            0.1,
            0.35e-3,
            0.5,
            -2.0,
        ),
        Material(
            "ceramic",
            (900, 1900, 3100, 4400, 5800),
            (0, -2, -5, -9, -13),
            (0.45, 0.35, 0.25, 0.15, 0.1),
            0.1,
            0.12e-3,
            0.6,
            -1.5,
        ),
        Material(
            "glass",
            (1200, 2600, 3900, 5200, 6600),
            (0, -3, -5, -8, -12),
            (0.6, 0.45, 0.3, 0.2, 0.12),
            0.1,
            0.1e-3,
            0.25,
            -1.0,
        ),
        Material(
            "metal",
            (520, 1380, 2460, 3700, 5100, 6400),
            (0, -1, -4, -6, -9, -12),
            (1.2, 0.9, 0.6, 0.45, 0.3, 0.2),
            0.1,
            0.08e-3,
            0.5,
            -1.0,
        ),
        Material(
            "cardboard",
            (140, 330, 620, 980, 1500),
            (0, -4, -8, -12, -16),
            (0.03, 0.025, 0.018, 0.012, 0.008),
            0.1,
            1.0e-3,
            1.2,
            -4.5,
        ),
        Material("rubber", (90, 230, 480, 900), (0, -6, -12, -18), (0.02, 0.015, 0.01, 0.006), 0.1, 2.5e-3, 0.8, -6.0),
        Material("grain", (2800, 4300, 5900), (0, -3, -6), (0.008, 0.006, 0.004), 0.01, 0.1e-3, 1.5, -2.0),
    )
}


def material(name: str) -> Material:
    try:
        return MATERIALS[name]
    except KeyError:
        raise ValueError(f"unknown material {name!r}; valid: {MATERIAL_NAMES}") from None


def size_factor(mat: Material, size_m: float) -> float:
    """Frequency multiplier for an object of `size_m` (smaller -> higher), clipped to SIZE_FACTOR_LIMITS."""
    if size_m <= 0:
        return SIZE_FACTOR_LIMITS[1]
    return float(np.clip(mat.reference_size_m / size_m, *SIZE_FACTOR_LIMITS))


def sample_modes(mat: Material, size_m: float, rng: np.random.Generator, max_frequency_hz: float) -> Modes:
    """Draw this impact's modes; those above `max_frequency_hz` (near Nyquist) are dropped."""
    n = len(mat.frequencies_hz)
    freqs = (
        np.asarray(mat.frequencies_hz)
        * size_factor(mat, size_m)
        * np.exp(mat.frequency_spread * rng.standard_normal(n))
    )
    powers = np.asarray(mat.powers_db) + mat.power_spread_db * rng.standard_normal(n)
    decays = np.asarray(mat.decays_s) * np.exp(mat.decay_spread * rng.standard_normal(n))
    keep = freqs < max_frequency_hz
    if not keep.any():  # a tiny object: keep its lowest mode just under the limit
        keep = freqs == freqs.min()
        freqs = np.minimum(freqs, 0.95 * max_frequency_hz)
    amps = 10.0 ** (powers[keep] / 20.0)
    return Modes(freqs[keep], amps / amps.sum(), decays[keep])


class MaterialMap:
    """`material_of(body_id, link) -> name` for a World: materials assigned by body name and link name.

    Look-up order: the link's own entry, its body's entry, `fallback(body_id)` (e.g. a built
    scene's `material_of`, which also knows its unnamed particles), then `default`; with none of
    them it raises, naming the body.
    """

    def __init__(
        self,
        world: "World",
        bodies: dict[str, str] | None = None,
        default: str | None = None,
        fallback: Callable[[int], str] | None = None,
    ) -> None:
        self.world = world
        self.default = None if default is None else material(default).name
        self.fallback = fallback
        self._by_body: dict[str, str] = {}
        self._by_link: dict[tuple[str, int], str] = {}
        for name, mat in (bodies or {}).items():
            self.assign(name, mat)

    def assign(self, body: str, mat: str, link: str | None = None) -> None:
        """Make `body` (or one of its links, by name) of material `mat`."""
        mat = material(mat).name
        self.world.body(body)  # raises, naming the body, if it does not exist
        if link is None:
            self._by_body[body] = mat
        else:
            self._by_link[(body, self.world.link(body, link))] = mat

    def assign_robot(
        self, robot: "Baxter", body_material: str = "metal", finger_material: str = "rubber"
    ) -> "MaterialMap":
        """Baxter is metal, its finger pads rubber; returns self for chaining."""
        self.assign(robot.name, body_material)
        for side in robot.sides:
            for link in robot.finger_links(side):
                self._by_link[(robot.name, link)] = material(finger_material).name
        return self

    def __call__(self, body_id: int, link: int) -> str:
        name = self.world.body_name(body_id)
        if name is not None:
            if (name, link) in self._by_link:
                return self._by_link[(name, link)]
            if name in self._by_body:
                return self._by_body[name]
        if self.fallback is not None:
            try:
                return self.fallback(body_id)
            except KeyError:
                pass
        if self.default is not None:
            return self.default
        raise KeyError(
            f"no material for body {name or body_id!r} (link {link}); assign one with "
            f"MaterialMap.assign or give a default"
        )
