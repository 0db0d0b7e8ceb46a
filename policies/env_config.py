"""EnvConfig: everything the recovery environment does (task, monitor, sensors, retries, reward weights), and
the vocabulary of its actions and phases that the policies share; light to import (no simulator state).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from policies import TASKS, reward
from twin.audio import AudioConfig
from twin.domain import DomainConfig
from twin.execution import ExecutionConfig
from twin.generate import MIXES

CONTINUE, STOP, RETRY = 0, 1, 2
CORRECTION_MIN_M = 0.002
"""A corrective retry's correction below this on every axis asks for a plain retry (a fresh perception)."""


def env_action(decision: int, correction=None, corrective: bool = False):
    """The env's action for a decision: the decision itself, or in the corrective env {"decision", "correction"}
    (no correction: zeros, a plain retry)."""
    if not corrective:
        return int(decision)
    return {"decision": int(decision), "correction": np.zeros(3, np.float32) if correction is None else correction}


def decision_of(action) -> int:
    """The continue/stop/retry decision of an env action (either form)."""
    return int(action["decision"]) if isinstance(action, dict) else int(action)


ACTION_NAMES = ("continue", "stop", "retry")
PHASES = ("approach", "manipulate", "retreat", "idle")
OBS_MODES = ("state", "sensors")
SENSORS = ("rgbd", "rgbda")
VERDICTS = ("sampled", "incremental")
DEFAULT_MONITOR = Path(__file__).resolve().parent / "assets" / "monitor.pt"
"""The shipped monitor checkpoint (trained on twin data; see the README for the command that makes it)."""
DEFAULT_REFLEX = Path(__file__).resolve().parent / "assets" / "reflex.json"
"""The shipped reflex thresholds (`fino-twin calibrate-reflex`; policies/assets/README.md)."""
DEFAULT_LEARNED = Path(__file__).resolve().parent / "assets" / "learned.json"
"""The shipped learned policy (`fino-twin train-policy` with the shipped monitor; policies/assets/README.md)."""


@dataclass
class EnvConfig:
    """Everything the recovery environment does; `gymnasium.make(ENV_ID, **fields)` overrides fields."""

    task: str = "mix"
    """"mix": the action and the outcome drawn from the mix; an action name: that action, its outcome from its
    row of the mix; "compound": pour, put_in_container, push in a row, each outcome from its row."""
    mix: str = "paper"
    """"paper": Table II's proportions of (action, outcome); "balanced": every pair of Table II equally."""
    monitor: str | None = None
    """FINO-Net checkpoint (monitor.checkpoint) that watches the execution; None: no monitor (`probs` then stays
    at the no-verdict value, success 1)."""
    reflex: bool = False
    """The reflex beneath the policy (`twin.reflex`): the arm's torque residual and the microphone, checked every
    physics tick against thresholds calibrated on nominal runs; a trigger stops the arm on the emergency limits
    and backs it off. The observation then carries `reflex` (1 once it triggered in the attempt), `info` its
    events."""
    reflex_calibration: str | None = None
    """The reflex's thresholds (`fino-twin calibrate-reflex`); None: the shipped ones (`DEFAULT_REFLEX`)."""
    reflex_signals: tuple[str, ...] | None = None
    """What may trigger the reflex ("torque", "audio"); None: what its calibration watched."""
    corrective: bool = False
    """The corrective retry: the action becomes {"decision": continue/stop/retry, "correction": (dx, dy, dz) m},
    the correction clipped to `correction_bound_m` (and reported in `info`). A retry with a correction of at
    least `CORRECTION_MIN_M` on some axis repeats the last attempt's plan, corrected
    (`twin.execution.corrected_plan`); a smaller one is a plain retry. The observation then carries
    `seen_offset`: the correction that would move the last plan onto the object as the head camera saw it
    before the attempt (`BaxterRecoveryEnv.look`)."""
    correction_bound_m: tuple[float, float, float] = (0.15, 0.15, 0.1)
    """The largest correction on each axis (dx, dy, dz), m: beyond the largest miss a fault makes (a grasp
    misaligned by half the object, half the open gripper and 3 cm; a height overestimated by 9 cm)."""
    decision_interval_s: float = 0.5
    """Simulated time between two decisions."""
    obs_mode: str = "state"
    """"state": the monitor's verdict and the execution's state; "sensors": also the last RGB and depth frame
    and the interval's audio."""
    sensors: str = "rgbda"
    """What the robot senses: "rgbda" (head RGB-D camera and torso microphone) or "rgbd" (no microphone; a
    checkpoint that needs audio is refused)."""
    camera_size: int | None = None
    """Side of the square head-camera frames (the FINO-Net crop), px; None: the size the monitor's training frames
    had (`FeatureConfig.camera_size`; its input size for a checkpoint that does not record it; 64 without a
    monitor), which the monitor resizes to its input as in training. A checkpoint trained on another size is
    refused."""
    camera_rate_hz: float = 10.0
    """Head-camera frame rate (the rate the monitor's training episodes were recorded at)."""
    detect_threshold: float = 0.5
    """The monitor's failure probability (1 - p(success)) at which it counts as a confident failure verdict."""
    fault_persist_prob: float = 0.25
    """Probability that the injected fault is present again on a retry (else the retry perceives and executes
    nominally)."""
    max_retries: int = 2
    """Retries allowed per action."""
    time_limit_s: float = 150.0
    """Simulated time after which the episode is truncated."""
    randomise_domain: bool = True
    """Draw colours, light, camera jitter, sizes and audio noise (twin.domain); False: the nominal twin."""
    domain: DomainConfig = field(default_factory=DomainConfig)
    """Ranges of the domain randomisation."""
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    """The twin's execution settings (physics, scene, nominal action parameters)."""
    audio: AudioConfig = field(default_factory=AudioConfig)
    """The microphone."""
    monitor_verdict: str = "sampled"
    """How the monitor decides: "sampled", the paper's decision (8 frames sampled over the execution so far,
    the recurrence run over them); "incremental", its recurrent state carried from frame to frame, a frame
    committed every nominal duration / 8 and one step on the latest (the decision at camera rate, for a
    fraction of the cost: docs/experiments.md; `monitor.streaming`)."""
    monitor_threads: int | None = 1
    """torch CPU threads of the monitor (one per env: vector envs and evaluation workers fill the cores)."""
    record: bool = False
    """Keep every head-camera frame with the verdict of the moment (`recording`, for episode GIFs)."""
    render_size: tuple[int, int] = (320, 240)
    """(W, H) of `render()`'s third-person view."""
    # --- reward weights (the oracle's evidence only) ---------------------------------------------------------
    success_reward: float = 1.0
    """Paid when the task ends successfully (a compound task pays each action its share)."""
    spill_cost: float = 1.0
    """Per fraction of the content that ended outside both containers."""
    displaced_cost: float = 0.5
    """Per secondary object displaced (moved > 1 cm or tilted > 10 deg from where it stood)."""
    tipped_cost: float = 0.5
    """Per manipulated object that overturned."""
    collision_cost: float = 0.25
    """Per secondary object the robot (or what it carries) hit at all (moved > 2 mm)."""
    time_cost: float = 0.005
    """Per simulated second."""
    retry_cost: float = 0.1
    """Per retry."""

    def damage_cost(self, damage: dict) -> float:
        """The reward's price of damage terms (`info["damage"]`: spilled fraction, displaced, tipped, collisions)."""
        return reward.damage_cost(self, damage)

    def check(self) -> None:
        for name, value, allowed in (
            ("task", self.task, TASKS),
            ("mix", self.mix, MIXES),
            ("obs_mode", self.obs_mode, OBS_MODES),
            ("sensors", self.sensors, SENSORS),
            ("monitor_verdict", self.monitor_verdict, VERDICTS),
        ):
            if value not in allowed:
                raise ValueError(f"EnvConfig.{name} {value!r} is not one of {', '.join(allowed)}")
        positive = ("decision_interval_s", "camera_rate_hz", "time_limit_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"EnvConfig.{name} must be positive, got {getattr(self, name)}")
        step = self.execution.world.timestep_s
        ticks = self.decision_interval_s / step
        if abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(
                f"EnvConfig.decision_interval_s {self.decision_interval_s:g} is not a multiple of the physics step "
                f"({step:.6g} s)"
            )
        if self.decision_interval_s < 1.0 / self.camera_rate_hz - 1e-9:
            raise ValueError(
                f"EnvConfig.decision_interval_s {self.decision_interval_s:g} is shorter than the camera's period "
                f"({1.0 / self.camera_rate_hz:g} s at camera_rate_hz {self.camera_rate_hz:g}): a decision would see no new frame"
            )
        for name in ("detect_threshold", "fault_persist_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"EnvConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.max_retries < 0:
            raise ValueError(f"EnvConfig.max_retries must be >= 0, got {self.max_retries}")
        if len(self.correction_bound_m) != 3 or not all(b > 0 for b in self.correction_bound_m):
            raise ValueError(
                f"EnvConfig.correction_bound_m is three positive bounds (dx, dy, dz), m, got {self.correction_bound_m}"
            )
        if self.camera_size is not None and self.camera_size < 8:
            raise ValueError(f"EnvConfig.camera_size must be at least 8 px, got {self.camera_size}")


def env_config(config: EnvConfig | None = None, **overrides) -> EnvConfig:
    """`config` (default EnvConfig()) with fields replaced; an unknown field is named with the valid ones."""
    config = config or EnvConfig()
    names = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown EnvConfig field(s) {unknown}; valid: {', '.join(sorted(names))}")
    config = dataclasses.replace(config, **overrides)
    if config.monitor is not None:
        config.monitor = str(config.monitor)
    config.check()
    return config
