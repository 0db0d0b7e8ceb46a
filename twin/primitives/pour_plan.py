"""The pour's plan as data: the poses its geometry derives from the perceived cup and target, and the route of
motions chosen through one IK branch of the side grasp."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.robot import PAD_CENTRE_M


@dataclass
class PourPlan:
    """One pour's route: its joint-space motions, each planned from where the previous one ends."""

    motions: dict[str, object]
    """Name -> `twin.trajectory` trajectory, in the order of `Pour.ROUTE`; lines of zero length are absent."""
    direction: float
    """+1: the cup stands on the target's -v side (v: the gripper's y axis) and tilts towards +v; -1: mirrored."""
    cup_centre_below_m: float
    """How far the held cup's centre lies below the gripper frame, along the gripper's x axis."""

    @property
    def duration_s(self) -> float:
        return sum(m.duration_s for m in self.motions.values())


@dataclass
class PourGeometry:
    """The poses of one pour (world frame), from the perceived cup and target and the parameters."""

    grasp: np.ndarray
    """Gripper frame at the grasp: the pads on the cup's axis."""
    grasp_orientation: np.ndarray
    """Side grasp pointing away from the shoulder (or turned to clear the other objects)."""
    above_z: float
    """Height above the grasp where the fingers clear the cup's rim: where the free moves start and end."""
    target_xy: np.ndarray
    u: np.ndarray
    """Unit horizontal direction from the shoulder to the target: where the gripper points while pouring."""
    pour_orientation: np.ndarray
    axis_offset: float
    """Distance of the upright cup's axis from the target's centre at the pour pose, along the gripper's y: the
    lip's reach when tilted and the stream's throw, plus `pour_offset_m`."""
    pour_z: float
    """Gripper height at the pour pose (the cup's bottom `pour_height_m` above the target's rim)."""
    over_all_z: float
    """Gripper height that carries the cup and the wrist above every object."""
    hang: tuple[float, float]
    """(depth below the gripper frame, radius) of the held cup's bottom."""
    centre_below: float
    """How far the held cup's centre lies below the gripper frame."""
    unpark: object
    """Straight up from the arm's start to the transit height (None if it is there)."""
    ready_up: object
    """Straight up from the ready pose to the transit height."""

    def pour_at(self, direction: float, z: float) -> np.ndarray:
        """Gripper position of the pour pose on the target's -direction * v side (v: the gripper's y axis;
        turning about u by -a tilts the cup's mouth towards +v), at height z."""
        v = np.array([-self.u[1], self.u[0]])
        return np.r_[self.target_xy - direction * v * self.axis_offset + self.u * PAD_CENTRE_M, z]
