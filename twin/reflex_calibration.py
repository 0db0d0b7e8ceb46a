"""Calibrating the reflex: nominal executions of every action (the domain randomised as in the recovery env,
the microphone listening), the reflex watching only; its thresholds are the largest values they reached
(`twin.reflex.thresholds_from_peaks`).

    fino-twin calibrate-reflex --out FILE [--episodes 300] [--workers 2] [--seed 0]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin import pool
from twin.audio import AudioConfig, Microphone
from twin.domain import DomainConfig, sample_domain
from twin.execution import Execution
from twin.kinematics import IKError
from twin.labels import ACTIONS
from twin.materials import MaterialMap
from twin.reflex import Reflex, ReflexConfig, Thresholds, thresholds_from_peaks


@dataclass
class CalibrationConfig:
    episodes: int = 300
    """Nominal runs, shared equally by the five actions."""
    seed: int = 0
    workers: int = 2
    reflex: ReflexConfig = field(default_factory=ReflexConfig)
    progress: bool = True

    def __post_init__(self) -> None:
        if self.episodes < len(ACTIONS):
            raise ValueError(
                f"--episodes must be at least {len(ACTIONS)} (one run of every action), got {self.episodes}"
            )
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {self.workers}")


def sensed_execution(action: str, seed: int, failure=None, audio: AudioConfig | None = None):
    """A twin execution as the recovery env builds it (domain drawn from `seed`) with its microphone listening."""
    rng_domain, rng_sensors = (np.random.default_rng([seed, k]) for k in (1, 3))
    domain = sample_domain(DomainConfig(), rng_domain)
    execution = Execution(action, seed, domain=domain, failure=failure)
    materials = MaterialMap(execution.world, fallback=execution.scene.material_of).assign_robot(execution.robot)
    microphone = Microphone(
        execution.world, execution.robot, materials, (audio or AudioConfig()).with_domain(domain), rng_sensors
    )
    return execution, microphone


def nominal_peaks(action: str, seed: int, config: ReflexConfig) -> tuple[str, str, dict[str, float]] | None:
    """One nominal run with the reflex watching: (action, the oracle's label, its peak per "phase/motion/signal");
    None where the arm's planner found no way (a scene at the edge of the reach: the env aborts such a run)."""
    execution, microphone = sensed_execution(action, seed)
    try:
        reflex = Reflex(execution, microphone, None, np.random.default_rng([seed, 4]), config)
        while execution.step():
            reflex.tick()
        return action, execution.outcome().label, reflex.peaks
    except IKError:
        return None
    finally:
        microphone.close()
        execution.close()


def calibrate(config: CalibrationConfig) -> Thresholds:
    """Thresholds from `config.episodes` nominal runs (run i: ACTIONS[i % 5], its seed from `seed` and i), those
    the oracle judged a success."""
    from tqdm import tqdm

    jobs = [(ACTIONS[i % len(ACTIONS)], config.seed * 1_000_003 + i) for i in range(config.episodes)]
    peaks, discarded = [], {}
    backend = "inline" if config.workers == 1 else "process"
    with pool.Pool(lambda: pool.make_backend(backend, config.workers, nominal_peaks)) as runs:
        bar = tqdm(total=len(jobs), desc="reflex calibration", unit="run", disable=not config.progress)
        for done in runs.run(jobs, lambda job: (*job, config.reflex)):
            if done.error is not None:
                raise done.error
            if done.result is not None:
                action, label, run = done.result
                if label == "success":
                    peaks.append((action, run))
                else:
                    discarded[action] = discarded.get(action, 0) + 1
            bar.update()
        bar.close()
        if runs.interrupted:
            raise KeyboardInterrupt
    peaks.sort(key=lambda item: (item[0], sorted(item[1].items())))  # in any finishing order, the same file
    thresholds = thresholds_from_peaks(peaks, config.reflex)
    thresholds.discarded = dict(sorted(discarded.items()))
    return thresholds
