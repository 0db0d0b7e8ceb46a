"""PutBack: carry a held object back to where it stood and set it down, so that a stopped pick-up can be
tried again from an empty gripper (what the recovery env's retry does first)."""

from __future__ import annotations

import numpy as np

from twin.primitives.base import Primitive


class PutBack(Primitive):
    """Carry the object in the gripper above where it stood, set it down there and go home: what a stopped
    pick-up does before the action is tried again (a retry starts from an empty gripper)."""

    def __init__(self, action: str, ctx, targets, world, obj: str, size, dest_xy, surface_z: float) -> None:
        self.action = action  # the script is the same for every action that carries an object
        self._world, self._obj, self._size = world, obj, np.asarray(size, float)
        self._dest_xy, self._surface_z = np.asarray(dest_xy, float), float(surface_z)
        super().__init__(ctx, targets)

    def script(self):
        self._grasped = True
        position, orientation = self.ctx.kinematics_fk()
        obj_position, obj_orientation = self._world.pose(self._obj)
        yaw = float(np.arctan2(*yaw_vector(obj_orientation)[::-1]))
        self._mark("manipulate")
        yield from self._carry_and_release(
            position, orientation, obj_position[2] - self._size[2] / 2, yaw, self._dest_xy, yaw, self._surface_z
        )
        yield from self._retreat()


def yaw_vector(orientation) -> np.ndarray:
    """The body's x axis projected on the table, (x, y)."""
    x, y, z, w = orientation
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)])
