"""What perception reports to a primitive: the object to act on, the goal and the obstacles, in the world frame.

A leaf of plain data, so that the scene (which reads it off the simulation) and the primitives (which act on
it) share it without importing each other.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class Targets:
    """What perception reports, in the world frame (metres, radians)."""

    object_position: np.ndarray
    """Centre of the object to manipulate."""
    object_size: np.ndarray
    """Its extents (x, y, z) in its own frame; for a cup (diameter, diameter, height)."""
    object_yaw: float
    """Its heading about the vertical."""
    goal_position: np.ndarray
    """push: goal centre of the object; pick_place: target centre; pour / put_in_container: the target
    container's centre at its bottom; stack_tower: the base block's centre."""
    goal_size: np.ndarray
    """The goal's extents: a container's outer (diameter, diameter, height); a base block's size."""
    goal_yaw: float = 0.0
    extra: list[dict] = field(default_factory=list)
    """stack_tower: further blocks to stack, each {"position", "size", "yaw"}."""
    obstacles: list[dict] = field(default_factory=list)
    """Everything else perceived on the table, each {"position", "radius"} (a covering circle), so that a
    primitive can choose an approach that clears it."""

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}
