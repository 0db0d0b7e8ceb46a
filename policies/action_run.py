"""One action of a recovery episode: its state while it runs (`ActionRun`), and what its simulation shows of
it now: the phase, the progress, the object held, whether a retry is possible, and the oracle's live view of
the attempt (what a perfect monitor would perceive; the oracle policy's evidence)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.audio import Microphone
from twin.camera import Frame, HeadCamera
from twin.domain import Domain
from twin.execution import Execution
from twin.failures import FailureSpec
from twin.labels import possible_labels
from twin.oracle import OutcomeOracle, tilt_deg
from twin.perception import Seen
from twin.reflex import Reflex

NOMINAL_DURATION_S = {"push": 8.5, "pick_place": 12.0, "pour": 19.6, "put_in_container": 11.3, "stack_tower": 20.6}
"""Median duration of each nominal primitive, s of simulated time (start to the arm back at ready; measured,
docs/experiments.md); the observation's `progress` is the attempt's elapsed time over this."""
TILTING_DEG = 8.0
"""A manipulated object (not held) tilted more than this is starting to tip (the oracle policy's early sign)."""
RETRY_TILT_DEG = 20.0
"""A manipulated object tilted more than this (the oracle's overturn onset) rules a retry out."""


@dataclass
class ActionRun:
    """The state of one action of the episode while it runs, and its record once it ended."""

    action: str
    intended: str
    failure: FailureSpec
    seed: int
    domain: Domain
    execution: Execution
    camera: HeadCamera
    microphone: Microphone | None
    start_s: float
    """Episode time at which this action began."""
    attempt_oracle: OutcomeOracle
    """Judges the current attempt alone (the execution's own oracle judges the whole action)."""
    attempt_start: float
    """World time at which the current attempt began."""
    retries: int = 0
    stopped: bool = False
    retry_refused: bool = False
    planner_errors: list[str] = field(default_factory=list)
    """What the arm's planner could not do (each made the primitive abort into its safe retreat)."""
    first_alarm_s: float | None = None
    """Time (from the action's start) the monitor's failure probability first reached the threshold."""
    last_frame_t: float = 0.0
    frame: Frame | None = None
    ended: bool = False
    success: bool = False
    summary: dict = field(default_factory=dict)
    reflex: Reflex | None = None
    """The reflex beneath the policy (EnvConfig.reflex), watching this action's arm and microphone."""
    touched: dict[str, float] = field(default_factory=dict)
    """Secondaries the robot or a manipulated object touched during the current attempt -> first world time."""
    seen: Seen | None = None
    """The object as the head camera saw it before the current attempt (corrective env; None: not found)."""
    corrections: list[dict] = field(default_factory=list)
    """Every correction a retry of this action was given: asked, applied (clipped), whether it was clipped."""


def oracle_view(run: ActionRun, max_retries: int) -> dict:
    """The live evidence of the current attempt, as a perfect monitor would perceive it now: secondaries the
    arm or its load touched and moved, manipulated objects starting to tip, a miss, content leaving the
    cup beside the target (only the failures the action can show, Table II)."""
    oracle, execution = run.attempt_oracle, run.execution
    world, scene = execution.world, execution.scene
    possible = set(possible_labels(run.action))
    attempt = oracle.outcome(execution.true_targets, execution.primitive.phases)
    evidence = attempt.evidence
    held = held_object(run)
    tilting = (
        [name for name in scene.primaries if name != held and tilt_deg(world.pose(name)[1]) > TILTING_DEG]
        if "overturn" in possible
        else []
    )
    hit = sorted(set(run.touched) & set(oracle.first_touch)) if "collision" in possible else []
    beside, arriving = loose_grains(run)
    return {
        "action": run.action,
        "phase": phase(run),
        "hit": hit,
        "tilting": tilting,
        "tipped": sorted(oracle.tipped) if "overturn" in possible else [],
        "missed": missed(run, attempt.label),
        "spilled": int(evidence.get("particles_spilled", 0)),
        "spilling": beside,
        "in_target": int(evidence.get("particles_in_target", 0)),
        "particles": len(scene.particles),
        "target_full": bool(evidence.get("target_full", False)),
        # what is in the target and falling into it fills it past `full_fraction`: it will be full
        "filling": bool(
            scene.particles
            and evidence.get("particles_in_target", 0) + arriving >= oracle.config.full_fraction * oracle.capacity
        ),
        "holding": held is not None,
        "can_retry": can_retry(run, max_retries),
    }


def phase(run: ActionRun) -> str:
    primitive = run.execution.primitive
    if primitive.done or run.ended:
        return "idle"
    return primitive.phase or "approach"


def progress(run: ActionRun) -> float:
    if run.execution.primitive.done or run.ended:
        return 1.0
    elapsed = run.execution.world.time_s - run.attempt_start
    return float(np.clip(elapsed / NOMINAL_DURATION_S[run.action], 0.0, 1.0))


def held_object(run: ActionRun) -> str | None:
    """The manipulated object both fingers touch, if any."""
    execution = run.execution
    robot, world = execution.robot, execution.world
    fingers = set(robot.finger_links("right"))
    for name in execution.scene.primaries:
        touching = world.client.getContactPoints(bodyA=robot.id, bodyB=world.body(name))
        if len({p[3] for p in touching} & fingers) == 2:
            return name
    return None


def can_retry(run: ActionRun, max_retries: int) -> bool:
    """Whether a retry is possible now: retries left, nothing tipped, no pour cup in the gripper."""
    if run.ended or run.retries >= max_retries:
        return False
    execution, held = run.execution, held_object(run)
    if run.action == "pour" and held is not None:
        return False  # an aborted pour carries the cup home; the twin has no way to set it down again
    return all(
        name == held or tilt_deg(execution.world.pose(name)[1]) <= RETRY_TILT_DEG for name in execution.scene.primaries
    )


def missed(run: ActionRun, label: str) -> bool:
    """The attempt has missed its object: a grasp rose without it, or a push stroke is over and the attempt
    oracle labels it (`label`) a miss: its object untouched, or short of the goal after a glancing contact."""
    if run.action == "push":
        return phase(run) in ("retreat", "idle") and label == "miss"
    return run.attempt_oracle.miss_onset is not None


def loose_grains(run: ActionRun) -> tuple[int, int]:
    """Particles out of both containers: (beside the target's footprint: content on its way to the table, over it:
    content falling into the target)."""
    scene, world = run.execution.scene, run.execution.world
    if not scene.particles:
        return 0, 0
    positions = scene.particle_positions(world)
    loose = ~scene.particles_inside(world, scene.target, positions) & ~scene.particles_inside(
        world, scene.primary, positions
    )
    centre = world.pose(scene.target)[0]
    radius = 0.5 * scene.spec.object(scene.target).size[0]
    beside = np.hypot(*(positions[:, :2] - centre[:2]).T) > radius
    return int((loose & beside).sum()), int((loose & ~beside & (positions[:, 2] > centre[2])).sum())
