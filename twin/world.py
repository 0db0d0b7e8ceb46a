"""The simulated world: one owner of one PyBullet connection.

Everything that touches PyBullet goes through a `World` (panda-gym style: never the global
`p` connection), so several worlds can live in one process (tests, vector envs) and every
body and joint is looked up by name rather than by index.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from twin.bullet import BulletClient, native_output_silenced, pybullet


class _Client(BulletClient):
    """A `BulletClient` that keeps the functions it binds to its connection.

    `BulletClient` builds a new `functools.partial` on every attribute look-up; the sensors call
    PyBullet tens of thousands of times per episode, and the look-ups alone cost ~5% of it.
    """

    def __getattr__(self, name: str):
        attribute = super().__getattr__(name)
        if name != "disconnect" and isinstance(attribute, functools.partial):  # disconnect must reset the id
            self.__dict__[name] = attribute
        return attribute


class PhysicsError(RuntimeError):
    """The simulation blew up (NaN poses, a body flung out of the world).

    An episode that raises this is reported as broken, never recorded as an outcome.
    """


@dataclass
class WorldConfig:
    gui: bool = False
    """Open the PyBullet GUI instead of the headless DIRECT server."""
    timestep_s: float = 1.0 / 240.0
    """Physics step; 240 Hz is PyBullet's default and what its contact model is tuned for."""
    gravity: float = -9.81
    """Vertical gravity, m/s^2."""
    solver_iterations: int = 50
    """Constraint solver iterations per step (PyBullet's default): fewer let carried blocks slip out of a
    40 N grasp (docs/experiments.md)."""
    bounds_m: float = 5.0
    """A body whose centre leaves this cube around the origin has left the world."""


class World:
    """Owns the `BulletClient`, the clock and the name tables of bodies and joints."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        mode = pybullet.GUI if self.config.gui else pybullet.DIRECT
        with native_output_silenced():
            self.client = _Client(connection_mode=mode)
        self.client.setTimeStep(self.config.timestep_s)
        self.client.setGravity(0.0, 0.0, self.config.gravity)
        self.client.setPhysicsEngineParameter(numSolverIterations=self.config.solver_iterations)
        if self.config.gui:
            self.client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        self.steps = 0
        self.bodies: dict[str, int] = {}
        self._joints: dict[tuple[str, str], int] = {}
        self._links: dict[tuple[str, str], int] = {}
        self._frames: dict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]] = {}
        self._step_callbacks: list = []

    # --- clock -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulation time since the world was made (steps x timestep)."""
        return self.steps * self.config.timestep_s

    def step(self, n: int = 1) -> None:
        """Advance the physics `n` ticks; after each one the `on_step` callbacks (sensors) run."""
        for _ in range(n):
            self.client.stepSimulation()
            self.steps += 1
            for callback in self._step_callbacks:
                callback(self)

    def on_step(self, callback) -> None:
        """Register `callback(world)` to run after every physics tick (it sees the new state and `time_s`)."""
        self._step_callbacks.append(callback)

    def remove_on_step(self, callback) -> None:
        if callback in self._step_callbacks:
            self._step_callbacks.remove(callback)

    # --- bodies, joints and links by name ------------------------------------------------
    def add_body(self, name: str, body_id: int) -> int:
        """Name a body that was created through `self.client`; names are unique."""
        if name in self.bodies:
            raise ValueError(f"a body named {name!r} already exists")
        self.bodies[name] = body_id
        for j in range(self.client.getNumJoints(body_id)):
            info = self.client.getJointInfo(body_id, j)
            self._joints[(name, info[1].decode())] = j
            self._links[(name, info[12].decode())] = j
        return body_id

    def load_urdf(self, name: str, path: str, position=(0, 0, 0), orientation=(0, 0, 0, 1), **kwargs) -> int:
        with native_output_silenced():  # the C++ importer narrates every merged link on stdout
            body = self.client.loadURDF(str(path), list(position), list(orientation), **kwargs)
        return self.add_body(name, body)

    def body(self, name: str) -> int:
        try:
            return self.bodies[name]
        except KeyError:
            raise KeyError(f"no body named {name!r}; bodies: {sorted(self.bodies)}") from None

    def joint(self, body: str, joint: str) -> int:
        try:
            return self._joints[(body, joint)]
        except KeyError:
            names = sorted(j for b, j in self._joints if b == body)
            raise KeyError(f"body {body!r} has no joint {joint!r}; joints: {names}") from None

    def link(self, body: str, link: str) -> int:
        """Link index of `link` on `body` (-1 for the base link)."""
        if (body, link) in self._links:
            return self._links[(body, link)]
        base = self.client.getBodyInfo(self.body(body))[0].decode()
        if link == base:
            return -1
        names = sorted(lk for b, lk in self._links if b == body)
        raise KeyError(f"body {body!r} has no link {link!r}; links: {[base] + names}")

    def add_frame(self, body: str, name: str, link: int, position, orientation=(0, 0, 0, 1)) -> None:
        """Name a frame rigidly attached to `link` of `body` (-1: the base link frame) at a fixed offset.

        Used for the URDF links that PyBullet merged into their parents (URDF_MERGE_FIXED_LINKS makes a
        multibody with 3x fewer links, and so a faster step), so they can still be looked up by name.
        """
        self._frames[(body, name)] = (link, np.asarray(position, float), np.asarray(orientation, float))

    def body_name(self, body_id: int) -> str | None:
        for name, bid in self.bodies.items():
            if bid == body_id:
                return name
        return None

    # --- poses ---------------------------------------------------------------------------
    def pose(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (m) and quaternion (x, y, z, w) of a body's base."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body(body))
        return np.array(pos), np.array(orn)

    def link_pose(self, body: str, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose of a link frame (the URDF frame, not the inertial frame), or of a named frame."""
        if (body, link) in self._frames:
            parent, offset_pos, offset_orn = self._frames[(body, link)]
            pos, orn = self._link_frame(body, parent)
            return tuple(np.array(x) for x in self.client.multiplyTransforms(pos, orn, offset_pos, offset_orn))
        return self._link_frame(body, self.link(body, link))

    def _link_frame(self, body: str, index: int) -> tuple[np.ndarray, np.ndarray]:
        if index == -1:
            # The base's URDF frame: undo the base inertial offset that getBasePositionAndOrientation includes.
            pos, orn = self.client.getBasePositionAndOrientation(self.body(body))
            local_pos, local_orn = self.client.getDynamicsInfo(self.body(body), -1)[3:5]
            inv_pos, inv_orn = self.client.invertTransform(local_pos, local_orn)
            return tuple(np.array(x) for x in self.client.multiplyTransforms(pos, orn, inv_pos, inv_orn))
        state = self.client.getLinkState(self.body(body), index, computeForwardKinematics=True)
        return np.array(state[4]), np.array(state[5])

    def velocity(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        lin, ang = self.client.getBaseVelocity(self.body(body))
        return np.array(lin), np.array(ang)

    # --- state ---------------------------------------------------------------------------
    def save_state(self) -> "Snapshot":
        """Snapshot of the full physics state and the clock, for `restore_state`."""
        return Snapshot(self.client.saveState(), self.steps)

    def restore_state(self, snapshot: "Snapshot") -> None:
        self.client.restoreState(stateId=snapshot.state_id)
        self.steps = snapshot.steps

    def check_health(self, names: list[str] | None = None) -> None:
        """Raise `PhysicsError` if a body's pose is NaN or it has left the world."""
        for name in names if names is not None else list(self.bodies):
            pos, orn = self.pose(name)
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(orn))):
                raise PhysicsError(f"body {name!r} has a non-finite pose at t={self.time_s:.3f}s")
            if np.any(np.abs(pos) > self.config.bounds_m):
                raise PhysicsError(
                    f"body {name!r} left the world at t={self.time_s:.3f}s (position {np.round(pos, 2).tolist()})"
                )

    def close(self) -> None:
        try:
            self.client.disconnect()
        except pybullet.error:
            pass

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class Snapshot:
    state_id: int
    steps: int
