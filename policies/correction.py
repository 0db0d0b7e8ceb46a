"""The corrective retry's side of an action run: the env's action with its correction checked, clipped and
recorded, and what the robot saw of the attempt (the head camera's perception step, `twin.perception`) set
against its plan: the offset a corrected plan needs, and how far the object moved while the attempt failed."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from policies.action_run import ActionRun
from policies.env_config import ACTION_NAMES, CORRECTION_MIN_M
from twin.perception import Seen, locate, look


def parse_action(action, space: spaces.Space, corrective: bool) -> tuple[int, np.ndarray | None]:
    """(decision, correction or None) of an env action. A correction outside its bounds passes, to be clipped
    and reported (`record_correction`); anything else outside the action space is refused."""
    if not corrective:
        if not space.contains(action):
            raise AssertionError(f"{action!r} ({type(action).__name__}) invalid: the action space is {space}")
        return int(action), None
    if not isinstance(action, dict) or set(action) != {"decision", "correction"}:
        raise AssertionError(
            f"{action!r} invalid: the corrective env takes {{'decision': 0-2, 'correction': (dx, dy, dz)}}"
        )
    decision = action["decision"]
    correction = np.asarray(action["correction"], dtype=np.float64)
    if not space["decision"].contains(decision):
        raise AssertionError(f"decision {decision!r} invalid: one of {', '.join(ACTION_NAMES)} (0-2)")
    if correction.shape != (3,) or not np.isfinite(correction).all():
        raise AssertionError(f"correction {action['correction']!r} invalid: three finite numbers (dx, dy, dz), m")
    return int(decision), correction


def record_correction(run: ActionRun, correction: np.ndarray | None, bound, time_s: float) -> np.ndarray | None:
    """The correction a retry applies (clipped to `bound`, recorded in the run), or None for a plain retry."""
    if correction is None:
        return None
    bound = np.asarray(bound, dtype=np.float64)
    applied = np.clip(correction, -bound, bound)
    corrective = bool(np.any(np.abs(applied) >= CORRECTION_MIN_M))
    run.corrections.append(
        {
            "time_s": round(time_s, 4),
            "asked": np.round(correction, 5).tolist(),
            "applied": np.round(applied, 5).tolist() if corrective else [0.0, 0.0, 0.0],
            "clipped": bool(np.any(applied != correction)),
            "corrective": corrective,
        }
    )
    return applied if corrective else None


def plan_offset(run: ActionRun, xy, top: float) -> np.ndarray:
    """(dx, dy, dz) that would move the current plan onto an object at `xy` whose top is at `top`: from where
    the gripper began a grasp's manipulation (the plan's object before then; a push's object always, its stroke
    starts beside it), and for a grasp the height of the top (a push's dz stays 0)."""
    execution = run.execution
    targets, grip = execution.targets, execution.primitive.grip_position
    aim = np.asarray(targets.object_position, float)[:2]
    dz = 0.0
    if run.action != "push":
        if grip is not None:
            aim = grip[:2]
        dz = top - float(targets.object_position[2] + targets.object_size[2] / 2)
    return np.r_[np.asarray(xy, float)[:2] - aim, dz]


def seen_offset(run: ActionRun) -> np.ndarray:
    """`plan_offset` onto the object as the camera saw it before the attempt (zeros where it did not)."""
    seen = run.seen
    return np.zeros(3) if seen is None else plan_offset(run, seen.position, seen.top_z)


def true_offset(run: ActionRun) -> np.ndarray:
    """`plan_offset` onto where the object really stood when the attempt began (the oracle's)."""
    scene = run.execution.scene
    position = np.asarray(run.attempt_oracle.start[scene.primary][0])
    return plan_offset(run, position[:2], position[2] + 0.5 * scene.spec.object(scene.primary).size[2])


def see(run: ActionRun, near=None) -> Seen | None:
    """The perception step, the arm at rest out of the way: the object looked for `near` (default: where the plan
    has it), the plan's other objects told apart."""
    execution = run.execution
    targets = execution.targets
    others = [np.asarray(o["position"])[:2] for o in targets.obstacles + targets.extra]
    if execution.scene.target is not None:
        others.append(np.asarray(targets.goal_position)[:2])
    near = np.asarray(targets.object_position)[:2] if near is None else near
    return locate(look(run.camera), near, execution.context.table_z, exclude_xy=others)


def followed_by_camera(run: ActionRun) -> np.ndarray:
    """How far the object moved during the failed attempt: the camera's still after the retreat against the one
    before the attempt (the calibration's error is common to both and cancels); zero where either missed it."""
    if run.seen is None:
        return np.zeros(3)
    now = see(run, near=run.seen.position)
    return np.zeros(3) if now is None else np.r_[now.position - run.seen.position, 0.0]


def robot_view(run: ActionRun) -> dict:
    """`BaxterRecoveryEnv.look`: the plan, the gripper at the manipulation's start, what the camera saw."""
    execution = run.execution
    targets, grip, seen = execution.targets, execution.primitive.grip_position, run.seen
    return {
        "action": run.action,
        "plan": {
            "object_position": np.round(targets.object_position, 5).tolist(),
            "object_top": round(float(targets.object_position[2] + targets.object_size[2] / 2), 5),
            "push_contact_height_m": execution.params.push_contact_height_m,
        },
        "grip": None if grip is None else np.round(grip, 5).tolist(),
        "seen": None if seen is None else seen.to_dict(),
        "offset": seen_offset(run).tolist(),
    }
