"""What the microphone does (`AudioConfig`) and what it reports hearing (`SoundEvent`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple


@dataclass
class AudioConfig:
    """Everything the microphone does; levels are linear amplitudes at the microphone, before `output_gain`."""

    sample_rate: int = 16000
    """Output sample rate, Hz (FINO-Net's audio branch expects 16 kHz mono)."""
    mic_offset_m: tuple[float, float, float] = (0.2, 0.0, -0.4)
    """Microphone position in Baxter's torso frame: 0.2 m ahead of the torso, 0.4 m below it (pedestal top)."""
    reference_distance_m: float = 0.5
    """Distance at which a source is heard at its nominal level; gain = reference / r (1/r law)."""
    min_distance_m: float = 0.1
    """Closer sources are not amplified further (keeps 1/r finite)."""
    speed_of_sound_m_s: float = 343.0
    """Propagation delay r / c; 0 disables the delay."""
    block_s: float = 0.1
    """The continuous sources (scrape, grain, ego and room noise) are rendered every this many seconds."""
    # --- contacts ---------------------------------------------------------------------------
    touch_distance_m: float = 0.001
    """A contact point counts as touching when its signed distance is at most this."""
    min_impact_speed_m_s: float = 0.05
    """New contacts slower than this are silent (resting contacts that flicker off and on do not click)."""
    max_impact_speed_m_s: float = 10.0
    """Impact speeds are clipped here (guards against solver explosions)."""
    slide_speed_m_s: float = 0.01
    """A persistent contact whose tangential speed exceeds this is sliding."""
    # --- impacts ----------------------------------------------------------------------------
    impact_gain: float = 1.0
    """Scale of impacts: a reference impact (reference speed and mass, at the reference distance) peaks at about 0.75 x this."""
    reference_speed_m_s: float = 1.0
    """Impact amplitude is proportional to speed / reference speed."""
    reference_mass_kg: float = 0.1
    """... and to (effective mass / reference mass) ** impact_mass_exponent."""
    impact_mass_exponent: float = 0.5
    """0.5: amplitude ~ v sqrt(m), i.e. the square root of the kinetic energy of the impact."""
    max_mass_kg: float = 2.0
    """Effective masses (infinite for static or robot bodies) are clipped here."""
    max_ring_s: float = 1.5
    """Modal rings are cut after this long, even metal."""
    # --- scrape and grain ---------------------------------------------------------------------
    scrape_gain: float = 0.1
    """Scrape amplitude at the reference speed and force, for roughness 1."""
    scrape_resonance: float = 0.5
    """Share of the scrape's power heard through the bodies' modes (the rest is the raw rubbing noise)."""
    scrape_highpass_hz: float = 80.0
    """Rubbing below this is removed (long surface wavelengths are felt, not heard)."""
    reference_force_n: float = 1.0
    """Scrape level ~ sqrt(normal force / reference force)."""
    max_force_n: float = 100.0
    """Normal forces are clipped here for the scrape level."""
    grain_gain: float = 1.0
    """Scale of each grain click (the same speed and mass law as impacts: small masses are quiet)."""
    grain_surface_weight: float = 0.3
    """How much the struck surface's own modes ring under grain (relative to the grain's)."""
    # --- robot ego-noise ------------------------------------------------------------------------
    whine_base_hz: float = 180.0
    """Motor whine fundamental at zero joint speed."""
    whine_hz_per_rad_s: float = 90.0
    """Fundamental rise per rad/s of summed joint speed."""
    whine_harmonics: int = 6
    """Number of whine harmonics."""
    whine_rolloff_db: float = 4.0
    """Each harmonic is this much quieter than the one below."""
    whine_gain: float = 0.02
    """Amplitude of the whine's fundamental per rad/s of summed joint speed."""
    motor_noise_gain: float = 0.01
    """Broadband motor noise RMS per rad/s of summed joint speed."""
    motor_noise_band_hz: tuple[float, float] = (300.0, 3000.0)
    """Pass band of the broadband motor noise."""
    max_joint_speed_rad_s: float = 6.0
    """Summed joint speeds are clipped here for the ego-noise."""
    joint_speed_rate_hz: float = 60.0
    """The ego-noise follows the joint speeds read at this rate (and interpolated between): an arm's speed
    changes over tenths of a second, and reading the joint states every physics tick costs ~5% of an episode."""
    # --- room and output ------------------------------------------------------------------------
    room_noise_exponent: float = 1.0
    """Colour of the room noise: power spectrum ~ 1/f^exponent (0 white, 1 pink, 2 brown), in [-2, 4]."""
    reference_level_rms: float = 0.1
    """The level `snr_db` is measured from (a reference impact's first 50 ms has an RMS of 0.13-0.23)."""
    snr_db: float = 30.0
    """Room noise RMS = reference_level_rms x 10^(-snr_db / 20); a Domain draw may override it."""
    output_gain: float = 0.5
    """Fixed gain before the tanh soft clip to [-1, 1] (tanh is linear to 1% below 0.17)."""
    room_noise_dbfs: float | None = None
    """If set, the gain is instead the one that puts the room noise at this RMS level (dB full scale), the
    reference level then sitting `snr_db` above it: a per-episode microphone gain for domain randomisation."""

    def __post_init__(self) -> None:
        positive = (
            "sample_rate",
            "reference_distance_m",
            "min_distance_m",
            "block_s",
            "reference_speed_m_s",
            "reference_mass_kg",
            "max_mass_kg",
            "scrape_highpass_hz",
            "max_ring_s",
            "reference_force_n",
            "max_force_n",
            "max_impact_speed_m_s",
            "output_gain",
            "max_joint_speed_rad_s",
            "joint_speed_rate_hz",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"AudioConfig.{name} must be positive, got {getattr(self, name)!r}")
        non_negative = (
            "speed_of_sound_m_s",
            "min_impact_speed_m_s",
            "slide_speed_m_s",
            "impact_gain",
            "scrape_gain",
            "grain_gain",
            "grain_surface_weight",
            "whine_gain",
            "motor_noise_gain",
            "reference_level_rms",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f"AudioConfig.{name} must be non-negative, got {getattr(self, name)!r}")
        if self.whine_harmonics < 0:
            raise ValueError(f"AudioConfig.whine_harmonics must be non-negative, got {self.whine_harmonics!r}")
        if not 0.0 <= self.scrape_resonance <= 1.0:
            raise ValueError(f"AudioConfig.scrape_resonance must be in [0, 1], got {self.scrape_resonance!r}")
        if not -2.0 <= self.room_noise_exponent <= 4.0:
            raise ValueError(f"AudioConfig.room_noise_exponent must be in [-2, 4], got {self.room_noise_exponent!r}")
        if self.room_noise_dbfs is not None and not self.room_noise_dbfs < 0:
            raise ValueError(f"AudioConfig.room_noise_dbfs must be below 0 dBFS, got {self.room_noise_dbfs!r}")
        low, high = self.motor_noise_band_hz
        if not 0 < low < high < self.sample_rate / 2:
            raise ValueError(
                f"AudioConfig.motor_noise_band_hz {self.motor_noise_band_hz} must satisfy "
                f"0 < low < high < sample_rate / 2"
            )
        if len(self.mic_offset_m) != 3:
            raise ValueError(f"AudioConfig.mic_offset_m must have 3 components, got {self.mic_offset_m!r}")

    @property
    def room_noise_rms(self) -> float:
        """Room noise RMS at the microphone, before the gain."""
        return self.reference_level_rms * 10.0 ** (-self.snr_db / 20.0)

    @property
    def gain(self) -> float:
        """The gain before the tanh: `output_gain`, or the one set by `room_noise_dbfs`."""
        if self.room_noise_dbfs is None:
            return self.output_gain
        return 10.0 ** (self.room_noise_dbfs / 20.0) / self.room_noise_rms

    def with_domain(self, domain) -> "AudioConfig":
        """This config with a `twin.domain.Domain` draw's audio_snr_db, room_noise_dbfs and room_noise_exponent."""
        return dataclasses.replace(
            self,
            snr_db=float(domain.audio_snr_db),
            room_noise_dbfs=float(domain.room_noise_dbfs),
            room_noise_exponent=float(domain.room_noise_exponent),
        )


class SoundEvent(NamedTuple):
    """A sound the microphone made, for tests, the oracle and the contact sheet."""

    t: float
    """Sim time of the source (the middle of the tick it happened in), s."""
    kind: str
    """"impact", "scrape" (one per sliding tick) or "grain" (one per tick, merged)."""
    bodies: tuple[int, ...]
    """PyBullet body ids involved."""
    amplitude: float
    """Linear amplitude at the microphone, before the gain (scrape: level x speed; grain: RMS sum of the tick's clicks)."""
