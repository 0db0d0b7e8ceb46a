"""Outcome judgement from simulation state (never from what was commanded or injected).

`judge_success` answers the nominal question of each action; the predicates below it are the
building blocks the full outcome oracle (collision, miss, overflow, spill, overturn) reuses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.labels import check_action


@dataclass
class SuccessTolerances:
    upright_deg: float = 15.0
    """An object counts as standing if its vertical axis is within this of the world's."""
    place_height_m: float = 0.012
    """A placed or stacked object rests within this of its expected height (it is down, not held)."""
    stack_offset_fraction: float = 0.45
    """A stacked block's centre may be off the one below by this fraction of the lower block's narrow side."""
    push_goal_margin_m: float = 0.0
    """Extra slack on a push goal's radius."""


def tilt_deg(orientation) -> float:
    """Angle between a body's z axis and the world vertical, degrees."""
    x, y, z, w = orientation
    zz = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2] of the quaternion
    return float(np.degrees(np.arccos(np.clip(zz, -1.0, 1.0))))


def is_upright(world, name: str, tol: SuccessTolerances) -> bool:
    return tilt_deg(world.pose(name)[1]) <= tol.upright_deg


def horizontal_distance(a, b) -> float:
    return float(np.hypot(a[0] - b[0], a[1] - b[1]))


def inside_container(world, scene, container: str, point) -> bool:
    """Whether a world point lies within a container's inner walls, between its bottom and rim."""
    return bool(scene.particles_inside(world, container, np.asarray(point, dtype=float).reshape(1, 3))[0])


def judge_success(action: str, world, scene, targets, tol: SuccessTolerances | None = None) -> tuple[bool, str]:
    """(success, a short reason) of an executed action, read from the simulation."""
    tol = tol or SuccessTolerances()
    check_action(action)
    primary = scene.primary
    position, _ = world.pose(primary)
    if action in ("push", "pick_place"):
        goal = scene.spec.goal
        off = horizontal_distance(position, (goal.x, goal.y))
        if not is_upright(world, primary, tol):
            return False, f"{primary} tipped over ({tilt_deg(world.pose(primary)[1]):.0f} deg)"
        if off > goal.radius + tol.push_goal_margin_m:
            return False, f"{primary} ended {100 * off:.1f} cm from the goal (tolerance {100 * goal.radius:.1f} cm)"
        if action == "pick_place" and abs(position[2] - goal.z) > tol.place_height_m:
            return False, f"{primary} is not resting at the target height ({position[2] - goal.z:+.3f} m)"
        return True, f"{primary} {100 * off:.1f} cm from the goal, upright"
    if action == "pour":
        inside = scene.particles_inside(world, scene.target)
        if not is_upright(world, primary, tol):
            return False, f"the source cup {primary} is not upright"
        if not inside.all():
            return False, f"{int((~inside).sum())} of {len(inside)} particles are outside {scene.target}"
        return True, f"all {len(inside)} particles inside {scene.target}"
    if action == "put_in_container":
        if not inside_container(world, scene, scene.target, position):
            return False, f"{primary} is not inside {scene.target}"
        return True, f"{primary} inside {scene.target}"
    # stack_tower: every block on the one below it, standing.
    below = scene.target
    for name in scene.primaries:
        lower = scene.spec.object(below)
        lower_pos, _ = world.pose(below)
        block = scene.spec.object(name)
        pos, _ = world.pose(name)
        expected_z = lower_pos[2] + 0.5 * lower.size[2] + 0.5 * block.size[2]
        off = horizontal_distance(pos, lower_pos)
        if not is_upright(world, name, tol):
            return False, f"{name} tipped over"
        if off > tol.stack_offset_fraction * min(lower.size[:2]) or abs(pos[2] - expected_z) > tol.place_height_m:
            return False, f"{name} is not on {below} (offset {100 * off:.1f} cm, height {pos[2] - expected_z:+.3f} m)"
        below = name
    if not is_upright(world, scene.target, tol):
        return False, f"the base {scene.target} tipped over"
    return True, f"tower of {len(scene.primaries) + 1} standing"
