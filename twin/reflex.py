"""The reflex: what a real Baxter feels of an unexpected contact, checked every control tick against what the
same action, phase and motion felt in nominal runs; a trigger stops the arm on the emergency limits and backs
it off (`Primitive.request_stop(backoff_m=)`).

It reads only the robot's own senses: its joint positions, velocities and torques (PyBullet's applied motor
torques with Gaussian sensor noise, less Pinocchio's inverse dynamics at the measured state: the torque
residual) and the microphone's waveform (its high band's level over the recent floor, per 10 ms block, as a
ratio).
Never the contact list or the objects' poses: those are the oracle's.

Calibration (`calibrate`) runs nominal executions with the reflex watching only, and keeps per action and
(phase, motion, signal) the largest value reached by any that the oracle judged a success (a nominal request
can still fail: one such run's contact would set a threshold no collision reaches); a threshold is that times
`margin`.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy import signal as sps

from twin.fileio import atomic_write_json
from twin.labels import ACTIONS

SIGNALS = ("torque", "audio")
ANY_MOTION = "*"
FORMAT = "fino-twin-reflex/1"


@dataclass
class ReflexConfig:
    """What the reflex senses and how it reacts."""

    signals: tuple[str, ...] = SIGNALS
    """Which senses may trigger it: "torque" (the joint-torque residual), "audio" (the microphone's onsets)."""
    torque_noise_nm: float = 0.3
    """Std of the torque sensors' Gaussian noise, N m (Baxter's series-elastic sensing states none; the de-risk
    swept 0.1-1.0 N m and the approach's collisions stood out at every level)."""
    smooth_s: float = 0.025
    """Moving average of the torque residual, s."""
    audio_block_s: float = 0.01
    """The microphone is read in blocks this long; its statistic is per block."""
    audio_highpass_hz: float = 4000.0
    """Only the band above this counts (impacts ring there; the motors' whine and noise, up to ~3 kHz, and most
    of the room's pink noise lie below)."""
    audio_floor_s: float = 0.5
    """The level a block is compared with: the median of the blocks over this much of the recent past."""
    margin: float = 1.25
    """A threshold is the largest nominal value times this."""
    min_runs: int = 10
    """A (phase, motion) seen in fewer calibration runs falls back to its phase's threshold (the largest over
    its motions)."""
    phases: tuple[str, ...] = ("approach", "manipulate")
    """The phases it reacts in (in the retreat the arm leaves whatever it touched; it only watches there)."""
    backoff_m: float = 0.015
    """After the stop, the gripper backs off this far against the way it was moving."""
    rest_speed_rad_s: float = 0.05
    """The arm counts as at rest once every joint is slower than this (the reported time to rest)."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.signals) - set(SIGNALS))
        if unknown or not self.signals:
            raise ValueError(f"ReflexConfig.signals must name some of {', '.join(SIGNALS)}, got {self.signals!r}")
        for name in ("torque_noise_nm", "smooth_s", "audio_block_s", "audio_floor_s", "margin", "backoff_m"):
            if not math.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"ReflexConfig.{name} must be a finite number >= 0, got {getattr(self, name)!r}")


@dataclass
class ReflexEvent:
    """One trigger: when (world time), on what, in which phase and motion, and how far over its threshold."""

    t: float
    signal: str
    phase: str
    motion: str
    value: float
    threshold: float
    rest_ms: float | None = None
    """Time from the trigger until the arm was at rest (None until it is)."""

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


@dataclass
class Thresholds:
    """Per action, "phase/motion/signal" -> threshold (motion `*`: the phase's fallback), with the runs behind."""

    config: ReflexConfig = field(default_factory=ReflexConfig)
    values: dict[str, dict[str, float]] = field(default_factory=dict)
    runs: dict[str, int] = field(default_factory=dict)
    discarded: dict[str, int] = field(default_factory=dict)
    """Per action, nominal requests left out: the oracle judged them a failure (a label, never a reflex input)."""

    def get(self, action: str, phase: str, motion: str, signal: str) -> float | None:
        table = self.values.get(action, {})
        value = table.get(f"{phase}/{motion}/{signal}")
        return table.get(f"{phase}/{ANY_MOTION}/{signal}") if value is None else value

    def save(self, path: str | Path) -> None:
        config = asdict(self.config) | {k: list(getattr(self.config, k)) for k in ("signals", "phases")}
        document = {
            "format": FORMAT,
            "config": config,
            "runs": self.runs,
            "discarded": self.discarded,
            "thresholds": self.values,
        }
        atomic_write_json(path, document)

    @classmethod
    def load(cls, path: str | Path, signals: tuple[str, ...] | None = None) -> "Thresholds":
        """A calibration file; `signals`: watch only these (None: what it was calibrated with)."""
        path = Path(path)
        try:
            document = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a reflex calibration file ({exc})") from None
        if not isinstance(document, dict) or document.get("format") != FORMAT:
            raise ValueError(f"{path}: not a reflex calibration file (format {FORMAT!r} expected)")
        config = document["config"] | {k: tuple(document["config"][k]) for k in ("signals", "phases")}
        if signals is not None:
            config["signals"] = tuple(signals)
        return cls(ReflexConfig(**config), document["thresholds"], document["runs"], document.get("discarded", {}))


def thresholds_from_peaks(peaks: list[tuple[str, dict[str, float]]], config: ReflexConfig) -> Thresholds:
    """Thresholds from nominal runs' peaks ([(action, {"phase/motion/signal": peak})]): the largest peak of each
    key times the margin; a key seen in fewer than `min_runs` runs is left to its phase's fallback."""
    seen: dict[str, dict[str, list[float]]] = {}
    runs: dict[str, int] = {}
    for action, run in peaks:
        runs[action] = runs.get(action, 0) + 1
        for key, value in run.items():
            seen.setdefault(action, {}).setdefault(key, []).append(value)
    values: dict[str, dict[str, float]] = {}
    for action, keys in seen.items():
        table = values.setdefault(action, {})
        for key, list_ in keys.items():
            phase, _, signal = key.split("/")
            fallback = f"{phase}/{ANY_MOTION}/{signal}"
            table[fallback] = max(table.get(fallback, -math.inf), config.margin * max(list_))
            if len(list_) >= config.min_runs:
                table[key] = round(config.margin * max(list_), 4)
        for key in [k for k in table if f"/{ANY_MOTION}/" in k]:
            table[key] = round(table[key], 4)
    return Thresholds(config, values, runs)


class Reflex:
    """Watches one execution's arm and microphone every tick (`tick()` after each physics step).

    With `thresholds` None it only records each (phase, motion, signal)'s peak (`peaks`, for calibration);
    otherwise `tick()` returns the event of the first value over its threshold, once per attempt (`rearm()`
    for the next one), and goes on timing the arm's way to rest."""

    def __init__(
        self,
        execution,
        microphone,
        thresholds: Thresholds | None,
        rng: np.random.Generator,
        config: ReflexConfig | None = None,
    ) -> None:
        self.execution = execution
        self.thresholds = thresholds
        self.config = cfg = config or (thresholds.config if thresholds is not None else ReflexConfig())
        if "audio" in cfg.signals and microphone is None:
            raise ValueError(
                "the reflex's audio trigger needs the microphone (sensors 'rgbda'); drop 'audio' "
                "from its signals, or sense with the microphone"
            )
        self.microphone = microphone if "audio" in cfg.signals else None
        self.rng = rng
        world = execution.world
        self.dt = world.config.timestep_s
        self.joints = execution.robot.arm_ids["right"]
        self.model = execution.kinematics.model
        self.data = self.model.createData()
        self.peaks: dict[str, float] = {}
        self.ratios: dict[str, float] = {}
        """Per signal, its largest value over its threshold in the last tick (where armed): how near it came."""
        self.event: ReflexEvent | None = None
        self.events: list[ReflexEvent] = []
        self._window: deque[np.ndarray] = deque(maxlen=max(1, round(cfg.smooth_s / self.dt)))
        self._previous_dq: np.ndarray | None = None
        if self.microphone is not None:
            rate = self.microphone.sample_rate
            self._highpass = sps.butter(2, cfg.audio_highpass_hz, "highpass", fs=rate, output="sos")
            self._highpass_state = np.zeros((self._highpass.shape[0], 2))
            self._floor: deque[float] = deque(maxlen=max(3, round(cfg.audio_floor_s / cfg.audio_block_s)))
            self._audio_t = world.time_s

    def timed_events(self, offset_s: float = 0.0) -> list[dict]:
        """The triggers so far, each timed from the execution's start plus `offset_s` (another clock's origin)."""
        start = self.execution.start_s
        return [event.to_dict() | {"t": round(offset_s + event.t - start, 4)} for event in self.events]

    def rearm(self) -> None:
        """A new attempt: the reflex may trigger again."""
        self.event = None

    @property
    def triggered(self) -> bool:
        return self.event is not None

    def _context(self) -> tuple[str, str]:
        primitive, controller = self.execution.primitive, self.execution.controller
        motion = controller.motions[-1].name if controller.motions else "none"
        return primitive.phase or "approach", motion

    def tick(self, react: bool = True) -> ReflexEvent | None:
        """Read the senses of the tick just stepped; the new event if the reflex triggers now (never without
        `react`: ticks the reflex only watches, such as a retreat the policy asked for)."""
        client = self.execution.world.client
        states = client.getJointStates(self.execution.robot.id, self.joints)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        torque = np.array([s[3] for s in states]) + self.rng.normal(0.0, self.config.torque_noise_nm, len(states))
        fired, self.ratios = None, {}
        if self.event is not None and self.event.rest_ms is None and np.abs(dq).max() < self.config.rest_speed_rad_s:
            self.event.rest_ms = round(1000.0 * (self.execution.world.time_s - self.event.t), 1)
        if self._previous_dq is not None and "torque" in self.config.signals:
            ddq = (dq - self._previous_dq) / self.dt
            self._window.append(torque - pin.rnea(self.model, self.data, q, dq, ddq))
            if len(self._window) == self._window.maxlen:
                fired = self._check("torque", float(np.abs(np.mean(self._window, axis=0)).max()), react)
        self._previous_dq = dq
        if self.microphone is not None:
            fired = self._listen(react) or fired
        return fired

    def _listen(self, react: bool) -> ReflexEvent | None:
        block = self.config.audio_block_s
        fired = None
        while self.execution.world.time_s - self._audio_t >= block - 1e-9:
            chunk = self.microphone.read_chunk(self._audio_t, self._audio_t + block)
            self._audio_t += block
            high, self._highpass_state = sps.sosfilt(self._highpass, chunk, zi=self._highpass_state)
            level = float(np.sqrt(np.mean(high**2))) + 1e-9
            if len(self._floor) == self._floor.maxlen:
                value = level / float(np.median(self._floor))
                fired = self._check("audio", value, react) or fired
            self._floor.append(level)
        return fired

    def _check(self, signal: str, value: float, react: bool) -> ReflexEvent | None:
        phase, motion = self._context()
        key = f"{phase}/{motion}/{signal}"
        if value > self.peaks.get(key, -math.inf):
            self.peaks[key] = value
        if self.thresholds is None or phase not in self.config.phases:
            return None
        threshold = self.thresholds.get(self.execution.action, phase, motion, signal)
        if threshold is not None and threshold > 0:
            self.ratios[signal] = max(self.ratios.get(signal, 0.0), value / threshold)
        if threshold is None or value <= threshold or self.event is not None or not react:
            return None
        self.event = ReflexEvent(self.execution.world.time_s, signal, phase, motion, round(value, 4), threshold)
        self.events.append(self.event)
        return self.event


def check_thresholds(thresholds: Thresholds) -> Thresholds:
    """Refuse a calibration that does not cover the paper's actions; else hand it back."""
    missing = [a for a in ACTIONS if a not in thresholds.values]
    if missing:
        raise ValueError(f"the reflex calibration has no thresholds for {', '.join(missing)}")
    return thresholds
