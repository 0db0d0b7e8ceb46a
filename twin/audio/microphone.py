"""The microphone: contact sounds synthesised from the physics, on the simulation clock.

After every physics tick the `Microphone` reads PyBullet's contact points and turns them into
sound sources (in the manner of ThreeDWorld's PyImpact):

- impact: a body/link pair that touches now and did not at the previous tick rings both
  bodies' modes (`twin.materials`), excited by a Hertzian force pulse; its amplitude is
  speed x sqrt(effective mass), the speed being the larger of the normal approach speed at the
  contact point and the velocity change the solver's impulse (normal force x dt / effective
  mass, less the weight's share) gave the pair; a robot link is driven by its motors, so for it
  only the approach speed counts;
- scrape: a pair that keeps touching while sliding faster than a threshold plays the pair's
  surface slope profile read at the sliding speed (so faster slides are louder and brighter),
  its level following the normal force;
- grain: new contacts of particles (bodies of material "grain") become tiny high clicks, merged
  per tick and per struck surface into one excitation track and rendered by one convolution;
- ego-noise: Baxter's motor whine (harmonics whose pitch and level follow the summed joint
  speed) and broadband motor noise;
- room noise: 1/f^exponent noise at `snr_db` below a reference level.

Every source except the robot's own noise is attenuated by 1/r from its contact point to the
microphone and delayed by r / speed of sound. Tick k (ending at world time t_k) describes the
interval (t_{k-1}, t_k]: its sounds start inside the samples of that interval, so sample k of
the output is at `audio_t0 + k / sample_rate` and a chunk once read never changes.

Contacts that exist when the microphone starts are not new. Start it once the scene has
settled: a body that was created overlapping another is heard as it is pushed out.

Impacts are synthesised as whole numpy vectors when they happen (they ring past the present
into a tail); the continuous sources are rendered in blocks. The output is
`tanh(gain x signal)` with the config's fixed gain (`output_gain`, or the one `room_noise_dbfs`
implies), never a data-dependent normalisation, so loud and quiet episodes stay comparable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import signal as sps

from twin.audio.config import AudioConfig, SoundEvent
from twin.audio.synth import FilteredNoise, Part, power_law_sos, slope_profile, struck_pair
from twin.materials import material
from twin.robot import Baxter, BaxterConfig
from twin.world import World


@dataclass
class _Contact:
    """One body/link pair's contact points this tick, summed."""

    force_n: float
    point: tuple[float, float, float]
    """Mean contact point (on the second part), world frame."""
    normal: tuple[float, float, float]
    """Unit mean of the points' normals, pointing from the pair's second part towards its first."""


@dataclass
class _Scrape:
    profile: np.ndarray
    """The pair's surface slope profile (periodic, unit RMS)."""
    ring: np.ndarray
    """The pair's modal response (unit energy): what the rubbing excites."""
    level: float
    """Roughness of the pair."""
    highpass_state: np.ndarray
    """State of the high-pass that removes the rumble of long surface wavelengths."""
    delay: int
    """Propagation delay in samples, fixed for the pair so that its track is contiguous (1 sample is 2 cm)."""
    position: float = 0.0
    """Distance slid so far along the profile, in profile samples."""
    next_sample: int = 0
    """First sample after the rendered part of the track (the high-pass runs on through silent gaps)."""


class Microphone:
    """A 16 kHz mono microphone on Baxter's lower torso, fed by the world's contacts after every tick.

    `material_of(body_id, link) -> str` names each part's material (see `twin.materials.MaterialMap`).
    `robot` may be None (no ego-noise; the microphone then sits where Baxter's torso would be).
    """

    PROFILE_SAMPLES = 1 << 15
    PROFILE_DX_M = 6.25e-6
    """Spatial step of the slope profiles: a 0.1 m/s slide reads them at 16 kHz (the profile's Nyquist maps to 8 kHz)."""

    def __init__(
        self,
        world: World,
        robot: Baxter | None,
        material_of: Callable[[int, int], str],
        config: AudioConfig | None = None,
        rng: np.random.Generator | int = 0,
    ) -> None:
        self.world = world
        self.robot = robot
        self.material_of = material_of
        self.config = config or AudioConfig()
        self.sample_rate = self.config.sample_rate
        self._gain = self.config.gain
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        # One stream per source, so that when a source renders never changes what another draws.
        self._rng_impact, self._rng_scrape, self._rng_grain, self._rng_ego, self._rng_room = rng.spawn(5)
        self.audio_t0 = world.time_s
        self._step0 = world.steps
        self._dt = world.config.timestep_s
        self._weight_impulse = abs(world.config.gravity) * self._dt  # per kg: what a resting contact gives each tick
        self.position = self._mic_position()
        self.events: list[SoundEvent] = []
        self._ticks = 0
        self._rendered = 0  # continuous sources are rendered up to this tick
        self._block_ticks = max(1, round(self.config.block_s / self._dt))
        self._buffer = np.zeros(self._sample(self._block_ticks) + self.sample_rate)
        self._parts: dict[tuple[int, int], Part] = {}
        self._pair_info: dict[tuple, tuple[Part, Part, bool]] = {}  # (part a, part b, either is grain)
        self._touching: set = set()
        self._kinematics: dict[tuple[int, int], tuple] = {}
        self._velocities: dict[tuple[int, int], tuple] = {}
        self._room = FilteredNoise(power_law_sos(self.config.room_noise_exponent, self.sample_rate), self._rng_room)
        # Ego-noise state: (tick, joint speed) read since the last render, whine phase, motor-noise filter.
        self._joint_every = max(1, round(1.0 / (self.config.joint_speed_rate_hz * self._dt)))
        self._joint_speeds: list[tuple[int, float]] = []
        self._last_joint_speed = 0.0
        self._whine_phase = 0.0
        band = sps.butter(2, self.config.motor_noise_band_hz, "bandpass", fs=self.sample_rate, output="sos")
        self._motor_noise = FilteredNoise(band, self._rng_ego)
        # Pending grain clicks: (struck part or None for grain on grain, sample index, amplitude).
        self._grain_hits: list[tuple[tuple[int, int] | None, int, float]] = []
        self._grain_kernels: dict[tuple[int, int] | None, np.ndarray] = {}
        # Pending scrape: pair -> list of (tick, speed m/s, level); per pair profile and filter state.
        self._scrape_ticks: dict[tuple, list[tuple[int, float, float]]] = {}
        self._scrapes: dict[tuple, _Scrape] = {}
        self._scrape_highpass = sps.butter(
            2, self.config.scrape_highpass_hz, "highpass", fs=self.sample_rate, output="sos"
        )
        self._touching = set(self._touching_points())  # what touches as the microphone starts is no new contact
        world.on_step(self._on_step)

    # --- clock --------------------------------------------------------------------------------------
    def _sample(self, tick):
        """Number of samples before the end of tick `tick` (ticks counted from the start; int or array).

        Sample k is at audio_t0 + k / sample_rate, so this is the count of sample times < t_tick.
        """
        index = np.ceil(np.asarray(tick) * (self._dt * self.sample_rate) - 1e-6).astype(np.int64)
        return int(index) if index.ndim == 0 else index

    @property
    def num_samples(self) -> int:
        """Samples recorded so far: the sim time since the microphone started x sample rate."""
        return self._sample(self._ticks)

    def _reserve(self, end: int) -> None:
        if end > len(self._buffer):
            grown = np.zeros(max(end, 2 * len(self._buffer)))
            grown[: len(self._buffer)] = self._buffer
            self._buffer = grown

    def _add(self, start: int, sound: np.ndarray) -> None:
        self._reserve(start + len(sound))
        self._buffer[start : start + len(sound)] += sound

    # --- geometry -----------------------------------------------------------------------------------
    def _mic_position(self) -> np.ndarray:
        if self.robot is None:
            torso, orientation = np.array(BaxterConfig().base_position), (0.0, 0.0, 0.0, 1.0)
        else:
            torso, orientation = self.world.pose(self.robot.name)
        rotation = np.array(self.world.client.getMatrixFromQuaternion(list(orientation))).reshape(3, 3)
        return torso + rotation @ np.asarray(self.config.mic_offset_m, dtype=float)

    def _propagation(self, point: tuple) -> tuple[float, int]:
        """Gain (1/r from the reference distance) and delay in samples from `point` to the microphone."""
        c = self.config
        r = math.dist(point, self.position)
        delay = round(r / c.speed_of_sound_m_s * self.sample_rate) if c.speed_of_sound_m_s > 0 else 0
        return c.reference_distance_m / max(r, c.min_distance_m), delay

    def _part(self, body: int, link: int) -> Part:
        key = (body, link)
        part = self._parts.get(key)
        if part is None:
            client = self.world.client
            name = self.material_of(body, link)
            try:
                mat = material(name)
            except ValueError as error:
                raise ValueError(
                    f"material_of(body {body} {self.world.body_name(body)!r}, link {link}): {error}"
                ) from None
            low, high = client.getAABB(body, link)
            fixed = client.getDynamicsInfo(body, -1)[0] == 0.0  # a static body, or a fixed base (the robot)
            mass = (
                math.inf
                if fixed
                else sum(client.getDynamicsInfo(body, j)[0] for j in range(-1, client.getNumJoints(body)))
            )
            part = self._parts[key] = Part(
                mat, float(np.max(np.subtract(high, low))), mass, moves=not (fixed and link == -1)
            )
        return part

    def _kinematics_of(self, body: int, link: int) -> tuple:
        """(centre of mass, linear velocity, angular velocity) of a moving part this tick, cached per tick."""
        key = (body, link)
        kin = self._kinematics.get(key)
        if kin is None:
            if link == -1:
                kin = (self.world.client.getBasePositionAndOrientation(body)[0], *self._velocity_of(body, link))
            else:
                state = self.world.client.getLinkState(body, link, computeLinkVelocity=1)
                kin = (state[0], state[6], state[7])
                self._velocities[key] = kin[1:]
            self._kinematics[key] = kin
        return kin

    def _velocity_of(self, body: int, link: int) -> tuple:
        """(linear velocity, angular velocity) of a moving part this tick, cached per tick (a body's
        velocity alone is one call: most parts' speed is only bounded, never needed at a point)."""
        key = (body, link)
        velocity = self._velocities.get(key)
        if velocity is None:
            velocity = self._velocities[key] = (
                self.world.client.getBaseVelocity(body) if link == -1 else self._kinematics_of(body, link)[1:]
            )
        return velocity

    def _speed_bound(self, body: int, link: int, part: Part) -> float:
        """An upper bound on the speed of any point of the part: |v| + |w| x its size."""
        if not part.moves:
            return 0.0
        v, w = self._velocity_of(body, link)
        return math.hypot(*v) + math.hypot(*w) * part.size_m

    def _velocity_at(self, body: int, link: int, part: Part, point: tuple) -> tuple[float, float, float]:
        """World velocity of the material point of (body, link) at `point`, this tick (plain floats: hot path)."""
        if not part.moves:
            return 0.0, 0.0, 0.0
        (cx, cy, cz), (vx, vy, vz), (wx, wy, wz) = self._kinematics_of(body, link)
        rx, ry, rz = point[0] - cx, point[1] - cy, point[2] - cz
        return vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx

    def _relative_velocity(self, key: tuple, a: Part, b: Part, point: tuple) -> tuple[float, float, float]:
        """Velocity of the pair's first part relative to its second, at `point`."""
        (body_a, link_a), (body_b, link_b) = key
        ax, ay, az = self._velocity_at(body_a, link_a, a, point)
        bx, by, bz = self._velocity_at(body_b, link_b, b, point)
        return ax - bx, ay - by, az - bz

    # --- listening ----------------------------------------------------------------------------------
    def _on_step(self, world: World) -> None:
        tick = world.steps - self._step0
        if tick != self._ticks + 1:
            raise RuntimeError(
                f"the world clock jumped from step {self._step0 + self._ticks} to {world.steps} "
                "(restore_state?); a Microphone follows one continuous run, make a new one"
            )
        self._ticks = tick
        self._kinematics.clear()
        self._velocities.clear()
        self._listen(tick)
        if self.robot is not None and tick % self._joint_every == 0:
            self._joint_speeds.append((tick, self.robot.joint_speed()))
        if tick - self._rendered >= self._block_ticks:
            self._render()

    def _touching_points(self) -> dict[tuple, list]:
        """This tick's touching contact points grouped by pair, keyed ((body, link), (body, link)) in sorted order."""
        touch = self.config.touch_distance_m
        raw: dict[tuple, list] = {}
        for cp in self.world.client.getContactPoints():  # every point of every tick: keep this loop lean
            if cp[8] <= touch:
                key = cp[1:5]  # (bodyA, bodyB, linkA, linkB) as PyBullet reports them
                group = raw.get(key)
                if group is None:
                    raw[key] = [cp]
                else:
                    group.append(cp)
        pairs: dict[tuple, list] = {}
        for (body_a, body_b, link_a, link_b), points in raw.items():
            a, b = (body_a, link_a), (body_b, link_b)
            key = (a, b) if a < b else (b, a)
            if key in pairs:
                pairs[key] += points
            else:
                pairs[key] = points
        return pairs

    @staticmethod
    def _summed(key: tuple, points: list) -> _Contact:
        """A pair's total normal force, mean point and mean normal (oriented second part -> first)."""
        force, px, py, pz, nx, ny, nz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for cp in points:
            sign = 1.0 if cp[1] == key[0][0] and cp[3] == key[0][1] else -1.0
            (x, y, z), (u, v, w) = cp[6], cp[7]
            force += cp[9]
            px, py, pz = px + x, py + y, pz + z
            nx, ny, nz = nx + sign * u, ny + sign * v, nz + sign * w
        n = len(points)
        norm = math.sqrt(nx * nx + ny * ny + nz * nz) or 1.0
        return _Contact(force, (px / n, py / n, pz / n), (nx / norm, ny / norm, nz / norm))

    def _listen(self, tick: int) -> None:
        c = self.config
        pairs = self._touching_points()
        t = self.world.time_s - 0.5 * self._dt
        grains: list[tuple[tuple, tuple[int, int] | None, float, int]] = []
        for key, points in pairs.items():
            info = self._pair_info.get(key)
            if info is None:
                a, b = self._part(*key[0]), self._part(*key[1])
                info = self._pair_info[key] = (a, b, a.grain or b.grain)
            a, b, grainy = info
            if key in self._touching:
                # Persistent grain contacts are silent (most points of a pile), and a pair whose parts
                # both stand still cannot slide: both are skipped before summing their points.
                if not grainy and (self._speed_bound(*key[0], a) + self._speed_bound(*key[1], b) > c.slide_speed_m_s):
                    contact = self._summed(key, points)
                    (rx, ry, rz), (nx, ny, nz) = self._relative_velocity(key, a, b, contact.point), contact.normal
                    along = rx * nx + ry * ny + rz * nz
                    speed = math.sqrt(max(rx * rx + ry * ry + rz * rz - along * along, 0.0))  # tangential
                    if speed > c.slide_speed_m_s:
                        self._slide(tick, key, a, b, speed, contact, t)
                continue
            # A new contact. Its speed: the velocity change the solver's impulse gave the pair beyond
            # carrying its weight (a dropped body is usually reported only once it has rebounded), or
            # the approach speed if the contact is reported before the solver stopped it. A robot
            # link is driven: its motors' force is no impact, so there only the approach speed counts.
            contact = self._summed(key, points)
            inverse_mass = 1.0 / a.mass_kg + 1.0 / b.mass_kg
            mass = 1.0 / inverse_mass if inverse_mass > 0 else math.inf
            speed = 0.0
            if not (a.driven or b.driven):
                speed = max(contact.force_n * self._dt * inverse_mass - self._weight_impulse, 0.0)
            if not grainy:  # grains: the impulse alone (velocity look-ups for every particle cost too much)
                (rx, ry, rz), (nx, ny, nz) = self._relative_velocity(key, a, b, contact.point), contact.normal
                speed = max(speed, -(rx * nx + ry * ny + rz * nz))
            if speed < c.min_impact_speed_m_s:
                continue
            gain, delay = self._propagation(contact.point)
            amplitude = (
                gain
                * min(speed, c.max_impact_speed_m_s)
                / c.reference_speed_m_s
                * (min(mass, c.max_mass_kg) / c.reference_mass_kg) ** c.impact_mass_exponent
            )
            bodies = (key[0][0], key[1][0])
            if grainy:
                struck = None if (a.grain and b.grain) else (key[1] if a.grain else key[0])
                grains.append((bodies, struck, c.grain_gain * amplitude, delay))
            else:
                amplitude *= c.impact_gain
                self._impact(tick, a, b, amplitude, delay)
                self.events.append(SoundEvent(t, "impact", bodies, amplitude))
        if grains:
            self._grain(tick, t, grains)
        self._touching = set(pairs)

    def _impact(self, tick: int, a: Part, b: Part, amplitude: float, delay: int) -> None:
        ring = struck_pair(a, b, self._rng_impact, self.sample_rate, self.config.max_ring_s)
        start, end = self._sample(tick - 1), self._sample(tick)
        self._add((start + end) // 2 + delay, amplitude * ring)

    def _grain(self, tick: int, t: float, grains: list) -> None:
        """Queue this tick's grain clicks, each at a random instant inside the tick, and log one merged event."""
        start, end = self._sample(tick - 1), self._sample(tick)
        offsets = np.floor(self._rng_grain.random(len(grains)) * (end - start)).astype(int)
        for (_, struck, amplitude, delay), offset in zip(grains, offsets):
            if struck not in self._grain_kernels:  # made here, in tick order, so the draws never depend on render times
                self._grain_kernels[struck] = self._grain_kernel(struck)
            self._grain_hits.append((struck, start + delay + int(offset), amplitude))
        amplitudes = np.array([g[2] for g in grains])
        bodies = tuple(sorted({body for g in grains for body in g[0]}))
        self.events.append(SoundEvent(t, "grain", bodies, float(np.sqrt(np.sum(amplitudes**2)))))

    def _slide(self, tick: int, key: tuple, a: Part, b: Part, speed: float, contact: _Contact, t: float) -> None:
        c = self.config
        scrape = self._scrapes.get(key)
        if scrape is None:
            tilt = 0.5 * (a.material.scrape_tilt_db_per_octave + b.material.scrape_tilt_db_per_octave)
            profile = slope_profile(self._rng_scrape, self.PROFILE_SAMPLES, tilt)
            ring = struck_pair(a, b, self._rng_scrape, self.sample_rate, self.config.max_ring_s)
            scrape = self._scrapes[key] = _Scrape(
                profile,
                ring / np.linalg.norm(ring),
                math.sqrt(a.material.roughness * b.material.roughness),
                np.zeros((self._scrape_highpass.shape[0], 2)),
                self._propagation(contact.point)[1],
            )
        gain, _ = self._propagation(contact.point)
        force = min(max(contact.force_n, 0.0), c.max_force_n)
        level = c.scrape_gain * scrape.level * gain * math.sqrt(force / c.reference_force_n)
        self._scrape_ticks.setdefault(key, []).append((tick, speed, level))
        self.events.append(
            SoundEvent(
                t, "scrape", (key[0][0], key[1][0]), level * min(speed, c.max_impact_speed_m_s) / c.reference_speed_m_s
            )
        )

    # --- rendering of the continuous sources ------------------------------------------------------------
    def _render(self) -> None:
        """Render room noise, ego-noise, scrapes and grain for the ticks since the last render."""
        first, last = self._rendered + 1, self._ticks
        if last < first:
            return
        start, end = self._sample(first - 1), self._sample(last)
        self._reserve(end)
        self._buffer[start:end] += self.config.room_noise_rms * self._room.draw(end - start)
        if self.robot is not None:
            self._render_ego(start, end)
        self._render_scrapes()
        self._render_grain()
        self._rendered = last

    def _tick_spans(self, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First sample and sample count of each tick's interval (t_{k-1}, t_k]."""
        starts = self._sample(ticks - 1)
        return starts, self._sample(ticks) - starts

    def _render_ego(self, start: int, end: int) -> None:
        c = self.config
        ticks = np.array([tick for tick, _ in self._joint_speeds], dtype=int)
        speeds = np.minimum([speed for _, speed in self._joint_speeds], c.max_joint_speed_rad_s)
        self._joint_speeds.clear()
        # Joint speed per sample: linear from the last reading (held at `start`) through each reading since,
        # held after the last one.
        knots = np.concatenate([[0], self._sample(ticks) - start])
        speed = np.interp(np.arange(end - start), knots, np.concatenate([[self._last_joint_speed], speeds]))
        if len(speeds):
            self._last_joint_speed = float(speeds[-1])
        pitch = c.whine_base_hz + c.whine_hz_per_rad_s * speed
        phase = self._whine_phase + 2 * math.pi * np.cumsum(pitch) / self.sample_rate
        self._whine_phase = float(phase[-1] % (2 * math.pi))
        whine = np.zeros(end - start)
        for h in range(1, c.whine_harmonics + 1):
            audible = h * pitch < 0.45 * self.sample_rate
            whine += np.where(audible, 10 ** (-c.whine_rolloff_db * (h - 1) / 20) * np.sin(h * phase), 0.0)
        self._buffer[start:end] += speed * (
            c.whine_gain * whine + c.motor_noise_gain * self._motor_noise.draw(end - start)
        )

    def _render_scrapes(self) -> None:
        n = self.PROFILE_SAMPLES
        for key, records in self._scrape_ticks.items():
            scrape = self._scrapes[key]
            ticks, speeds, levels = (np.asarray(x) for x in zip(*records))
            starts, counts = self._tick_spans(ticks)
            speed = np.repeat(np.minimum(speeds, self.config.max_impact_speed_m_s), counts)
            # Read the slope profile at the distance slid: frequency content scales with speed.
            position = scrape.position + np.cumsum(speed) / (self.sample_rate * self.PROFILE_DX_M)
            scrape.position = float(position[-1] % n)
            slope = np.interp(position % n, np.arange(n + 1), np.append(scrape.profile, scrape.profile[0]))
            first = int(starts[0]) + scrape.delay
            rubbing = np.zeros(int(starts[-1] + counts[-1]) + scrape.delay - first)
            offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            rubbing[np.repeat(starts + scrape.delay - first, counts) + offsets] = (
                np.repeat(levels, counts) * speed / self.config.reference_speed_m_s * slope
            )
            gap = first - scrape.next_sample  # silence since the last render: let the filter state decay through it
            if gap > 0:
                _, scrape.highpass_state = sps.sosfilt(
                    self._scrape_highpass, np.zeros(min(gap, self.sample_rate)), zi=scrape.highpass_state
                )
            scrape.next_sample = first + len(rubbing)
            rubbing, scrape.highpass_state = sps.sosfilt(self._scrape_highpass, rubbing, zi=scrape.highpass_state)
            # Part of the rubbing is heard directly, part through the bodies' modes (their colour).
            resonance = self.config.scrape_resonance
            heard = math.sqrt(resonance) * sps.oaconvolve(rubbing, scrape.ring)
            heard[: len(rubbing)] += math.sqrt(1.0 - resonance) * rubbing
            self._add(first, heard)
        self._scrape_ticks.clear()

    def _render_grain(self) -> None:
        """All pending clicks of one struck surface form one excitation track, rendered by one convolution."""
        by_surface: dict[tuple[int, int] | None, list[tuple[int, float]]] = {}
        for struck, index, amplitude in self._grain_hits:
            by_surface.setdefault(struck, []).append((index, amplitude))
        self._grain_hits.clear()
        for struck, hits in by_surface.items():
            index, amplitudes = (np.asarray(x) for x in zip(*hits))
            first = int(index.min())
            excitation = np.zeros(int(index.max()) - first + 1)
            np.add.at(excitation, index - first, amplitudes)
            self._add(first, sps.oaconvolve(excitation, self._grain_kernels[struck]))

    def _grain_kernel(self, struck: tuple[int, int] | None) -> np.ndarray:
        grain = Part(material("grain"), material("grain").reference_size_m, math.inf)
        surface = grain if struck is None else self._part(*struck)
        return struck_pair(
            grain,
            surface,
            self._rng_grain,
            self.sample_rate,
            self.config.max_ring_s,
            weight_b=self.config.grain_surface_weight,
        )

    # --- reading ------------------------------------------------------------------------------------
    def _output(self, start: int, end: int) -> np.ndarray:
        return np.tanh(self._gain * self._buffer[start:end]).astype(np.float32)

    def read_all(self) -> np.ndarray:
        """Everything recorded so far, float32 in [-1, 1]; sample k is at `audio_t0 + k / sample_rate`."""
        self._render()
        return self._output(0, self.num_samples)

    def read_chunk(self, t0: float, t1: float) -> np.ndarray:
        """Samples whose times lie in [t0, t1) (sim seconds); t1 may not be past the present."""
        now = self.world.time_s
        tolerance = 0.5 / self.sample_rate
        if not self.audio_t0 - tolerance <= t0 <= t1 <= now + tolerance:
            raise ValueError(
                f"read_chunk({t0}, {t1}) outside the recorded span [{self.audio_t0}, {now}] or with t0 > t1"
            )
        self._render()
        start = max(0, math.ceil((t0 - self.audio_t0) * self.sample_rate - 1e-6))
        end = min(self.num_samples, math.ceil((t1 - self.audio_t0) * self.sample_rate - 1e-6))
        return self._output(start, max(start, end))

    def close(self) -> None:
        """Stop listening (the recording stays readable)."""
        self.world.remove_on_step(self._on_step)
