"""Recording one episode: an execution (nominal or with an injected failure) perceived by the head RGB-D camera,
the torso microphone and the joint encoders on one simulation clock, and labelled by the outcome oracle.
`record_episode` is the whole pipeline for one seed; the same (action, seed, intended, config) always gives the
same arrays.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from twin.audio import AudioConfig, Microphone
from twin.camera import CameraConfig, HeadCamera
from twin.domain import Domain, DomainConfig, sample_domain
from twin.episode import Episode, episode_id
from twin.execution import Execution, ExecutionConfig
from twin.failures import FailureSpec, sample_failure
from twin.labels import check_action
from twin.materials import MaterialMap
from twin.oracle import Outcome
from twin.robot import arm_joint_names


@dataclass
class SensorConfig:
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(size=(64, 64), hand_window_px=72, hand_size=48))
    """Head camera; by default the FINO-Net crop rendered at 64x64 and the 72 px window around the gripper at
    48x48 (what the compact monitor is trained from; it area-resizes both to its 32x32 input: a 10 mm grain is
    ~0.7 px of the crop there but ~2.2 px of the hand window), ~10x cheaper than 224x224; ask for (224, 224)
    for the paper configuration."""
    audio: AudioConfig = field(default_factory=AudioConfig)
    """Torso microphone."""
    joint_rate_hz: float = 50.0
    """Rate at which the right arm's joint positions are logged."""


@dataclass
class EpisodeConfig:
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    domain: DomainConfig = field(default_factory=DomainConfig)
    """Ranges of the domain randomisation (`fino-twin generate --domain FILE` overrides them)."""
    randomise_domain: bool = True
    """Draw colours, lighting, camera jitter, sizes and audio noise from `domain`; False: the nominal twin."""


def record_episode(
    action: str,
    seed: int,
    intended: str = "success",
    config: EpisodeConfig | None = None,
    episode_id_: str | None = None,
) -> Episode:
    """Run, perceive and label one episode.

    `intended` is the outcome the generator asks for: `success` runs the nominal primitive, a
    failure type of the paper draws a cause that tends to produce it (Table II decides which
    are possible for `action`); the label is what the oracle then sees, not what was asked.
    """
    check_action(action)
    config = config or EpisodeConfig()
    if config.execution.baxter.visual_detail == "auto" and max(config.sensors.camera.render_size) > 128:
        config = dataclasses.replace(
            config,
            execution=dataclasses.replace(
                config.execution, baxter=dataclasses.replace(config.execution.baxter, visual_detail="fine")
            ),
        )
    rng_domain, rng_failure, rng_sensors = (np.random.default_rng([seed, k]) for k in (1, 2, 3))
    domain = sample_domain(config.domain, rng_domain) if config.randomise_domain else Domain()
    failure: FailureSpec = sample_failure(action, intended, rng_failure)
    execution = Execution(action, seed, config.execution, domain=domain, failure=failure)
    try:
        world, robot = execution.world, execution.robot
        sensors = config.sensors
        audio_config = sensors.audio.with_domain(domain) if config.randomise_domain else sensors.audio
        camera_rng, mic_rng = rng_sensors.spawn(2)
        camera = HeadCamera(world, robot, sensors.camera, camera_rng, domain)
        materials = MaterialMap(world, fallback=execution.scene.material_of).assign_robot(robot)
        microphone = Microphone(world, robot, materials, audio_config, mic_rng)
        t0 = execution.start_s
        frames = [camera.capture()]
        joint_every = max(1, round(1.0 / (sensors.joint_rate_hz * world.config.timestep_s)))
        joint_t, joint_q = [world.time_s], [robot.arm_state("right")[0]]
        while execution.step():
            if camera.due():
                frames.append(camera.capture())
            if world.steps % joint_every == 0:
                joint_t.append(world.time_s)
                joint_q.append(robot.arm_state("right")[0])
        outcome: Outcome = execution.outcome()
        audio = microphone.read_all()
        microphone.close()
        result = execution.result()
        meta = {
            "format_version": 1,
            "action": action,
            "seed": seed,
            "intended": intended,
            "label": outcome.label,
            "cause": failure.cause,
            "onset_s": None if outcome.onset_s is None else outcome.onset_s - execution.start_s,
            "evidence": outcome.evidence,
            "failure": failure.to_dict(),
            "scene": execution.scene.spec.to_dict(),
            "params": dataclasses.asdict(execution.primitive.params),
            "targets": execution.targets.to_dict(),
            "domain": domain.to_dict(),
            "camera": sensors.camera.to_meta(),
            "audio": {"sample_rate": microphone.sample_rate, **_plain(dataclasses.asdict(audio_config))},
            "joints": list(robot_joint_names()),
            "success_detail": result.detail,
            "tracking": result.tracking,
        }
        return Episode(
            id=episode_id_ or episode_id(action, seed, intended),
            action=action,
            seed=seed,
            label=outcome.label,
            cause=failure.cause,
            intended=intended,
            onset_s=None if outcome.onset_s is None else outcome.onset_s - t0,
            duration_s=world.time_s - t0,
            rgb=np.stack([f.rgb for f in frames]),
            depth=np.stack([f.depth for f in frames]),
            frame_t=np.array([f.t - t0 for f in frames]),
            audio=audio.astype(np.float32),
            audio_t0=microphone.audio_t0 - t0,
            joint_t=np.array(joint_t) - t0,
            joint_q=np.array(joint_q, dtype=np.float32),
            phases=result.phases,
            meta=meta,
            **_hand_arrays(frames),
        )
    finally:
        execution.close()


def _hand_arrays(frames: list) -> dict[str, np.ndarray]:
    """The Episode's hand-window fields from frames that carry one (none when the camera renders none)."""
    if frames[0].hand is None:
        return {}
    return {
        "hand_rgb": np.stack([f.hand.rgb for f in frames]),
        "hand_depth": np.stack([f.hand.depth for f in frames]),
        "hand_region": np.array([f.hand.region for f in frames], dtype=np.int32),
    }


def robot_joint_names() -> list[str]:
    return arm_joint_names("right")


def _plain(value):
    """JSON-ready copy (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return copy.copy(value)
