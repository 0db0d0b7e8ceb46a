"""A cup's granular content that flows out over the tilt, as a real cup of chickpeas does.

A few dozen simulated spheres piled in a cup do not pour like grains: they jam, then leave in one slug once the
cup is tilted past ~100 deg (docs/experiments.md). So the content is split in two. The grains still in the cup
are held: they ride with it at their packed places, without collisions. How many it holds follows a
retained-volume law: the bulk volume the cup keeps below a plane through its lip, the content's surface lagging
the horizontal by its angle of repose. Whenever the tilt leaves room for fewer grains than are held, the held
grains nearest the lip are let go there, one physical sphere each, with the cup's velocity plus a short slide
away over the lip; from then on PyBullet alone decides where they land, bounce and rest. Turning the cup back
ends the flow at once, as on the real robot, but for the grains already let go.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from twin.scene.spec import ObjectSpec, ParticleSpec
from twin.world import World

GOLDEN = 0.6180339887498949
"""Spreads the release points across the lip, grain after grain (a deterministic, even sequence)."""


def retained_volume(inner_radius: float, depth: float, tilt_rad: float, samples: int = 64) -> float:
    """Volume a cylinder (open at the top) holds below the horizontal plane through its lowest rim point when
    tilted by `tilt_rad` from upright: the whole cylinder at 0, nothing from a quarter turn on."""
    if tilt_rad <= 0.0:
        return math.pi * inner_radius**2 * depth
    if tilt_rad >= 0.5 * math.pi:
        return 0.0
    slope = math.tan(tilt_rad)
    # Across the mouth, from the lip (x = r) back: the content's height above the bottom is depth - (r - x) slope.
    x = np.linspace(-inner_radius, inner_radius, samples + 1)
    chord = 2.0 * np.sqrt(np.maximum(inner_radius**2 - x**2, 0.0))
    height = np.clip(depth - (inner_radius - x) * slope, 0.0, depth)
    return float(np.trapezoid(chord * height, x))


class GrainContent:
    """The held and flowing grains of one cup; `update(world)` runs after every physics tick."""

    sync_every = 4
    """Ticks between placements of the held grains while the cup moves (60 Hz: a camera frame sees them at most
    17 ms late; they take no part in the physics)."""

    rest_speed_m_s = 0.01
    """A let-go grain slower than this ..."""
    rest_checks = 15
    """... at this many checks in a row (every `sync_every` ticks: a quarter second) inside a cup or container is
    frozen there: static, so a settled pile costs nothing per tick (PyBullet's own sleeping never set in while
    the robot held the cup). It thaws, with every grain frozen in it, as soon as its container moves."""

    def __init__(
        self,
        world: World,
        cup: ObjectSpec,
        spec: ParticleSpec,
        ids: list[int],
        local: np.ndarray,
        containers: list[ObjectSpec] = (),
    ) -> None:
        """`containers`: the hollow objects a let-go grain may come to rest in (the cup's target, ...)."""
        self.cup, self.spec, self.ids = cup, spec, list(ids)
        self.containers = [cup, *(c for c in containers if c.name != cup.name)]
        self._container_ids = [world.body(c.name) for c in self.containers]
        self._container_poses: list[tuple | None] = [None] * len(self.containers)
        """Where each container stood when its grains froze: moved from there, it thaws them."""
        self.frozen_in = np.full(len(self.ids), -1)
        """Index in `containers` a grain is frozen in, -1 while it is held or free."""
        self._still = np.zeros(len(self.ids), dtype=int)
        self.local = np.asarray(local, dtype=float)
        """Each grain's packed place in the cup's frame (the cup's body frame: its bounding-box centre)."""
        self.held = np.ones(len(self.ids), dtype=bool)
        self.released = 0
        self.out_s = np.full(len(self.ids), np.nan)
        """When each grain left the cup (simulated s; NaN while held): the flow's timing."""
        self.out_tilt_deg = np.full(len(self.ids), np.nan)
        """The cup's tilt as each grain left it."""
        self._grain_bulk = (4.0 / 3.0) * math.pi * spec.radius**3 / spec.packing
        self._cup_id = world.body(cup.name)
        self._placed_at: tuple | None = None
        for pid in self.ids:  # held: static and without collisions, so it costs nothing per tick
            world.client.changeDynamics(pid, -1, mass=0.0)
            _collide(world, pid, "held")
        self._place_held(world, *world.pose(cup.name))

    # --- the law ---------------------------------------------------------------------------
    def capacity(self, tilt_rad: float) -> int:
        """Grains the cup keeps at `tilt_rad`: its retained volume at the tilt less the angle of repose, in grains."""
        volume = retained_volume(
            self.cup.inner_radius, self.cup.inner_depth, tilt_rad - math.radians(self.spec.repose_deg)
        )
        return int(volume // self._grain_bulk)

    # --- per tick ----------------------------------------------------------------------------
    def update(self, world: World) -> None:
        sync = world.steps % self.sync_every == 0
        if self.held.any():
            position, orientation = world.pose(self.cup.name)
            rotation = Rotation.from_quat(orientation)
            tilt = math.acos(max(-1.0, min(1.0, rotation.apply((0.0, 0.0, 1.0))[2])))
            excess = int(self.held.sum()) - self.capacity(tilt)
            if excess > 0:
                leaving = np.flatnonzero(self.held)
                self._release(world, position, rotation, excess)
                left = leaving[~self.held[leaving]]
                self.out_s[left], self.out_tilt_deg[left] = world.time_s, math.degrees(tilt)
            if sync:
                self._place_held(world, position, orientation)
        if sync and self.released:
            self._settle(world)

    def _settle(self, world: World) -> None:
        """Thaw the grains of a container that moved; freeze the let-go grains come to rest in one."""
        client = world.client
        for k, container in enumerate(self.containers):
            position, orientation = world.pose(container.name)
            rest = self._container_poses[k]
            if rest is None or _moved(rest, (position, orientation)):
                self._container_poses[k] = (position, orientation)
                for index in np.flatnonzero(self.frozen_in == k):
                    self._thaw(world, int(index))
        free = np.flatnonzero(~self.held & (self.frozen_in < 0))
        if len(free):
            velocity = np.array([client.getBaseVelocity(self.ids[index])[0] for index in free])
            still = np.linalg.norm(velocity, axis=1) < self.rest_speed_m_s
            self._still[free] = np.where(still, self._still[free] + 1, 0)
        resting = free[self._still[free] >= self.rest_checks]
        if not len(resting):
            return
        points = np.array([client.getBasePositionAndOrientation(self.ids[i])[0] for i in resting])
        for k, container in enumerate(self.containers):
            inside = contained(container, *world.pose(container.name), points)
            for index in resting[inside & (self.frozen_in[resting] < 0)]:
                self.frozen_in[index] = k
                client.changeDynamics(self.ids[index], -1, mass=0.0)
                client.resetBaseVelocity(self.ids[index], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                _collide(world, self.ids[index], "frozen")
                client.setCollisionFilterPair(self.ids[index], self._container_ids[k], -1, -1, 0)

    def let_go(self, world: World) -> None:
        """Every held grain becomes a free physical grain where it is (the content leaves the law's hold)."""
        for index in np.flatnonzero(self.held):
            pid = self.ids[index]
            world.client.changeDynamics(pid, -1, mass=self.spec.mass)
            _collide(world, pid, "free")
            self.held[index] = False
            self.released += 1

    def _thaw(self, world: World, index: int) -> None:
        world.client.setCollisionFilterPair(self.ids[index], self._container_ids[self.frozen_in[index]], -1, -1, 1)
        self.frozen_in[index] = -1
        self._still[index] = 0
        world.client.changeDynamics(self.ids[index], -1, mass=self.spec.mass)
        _collide(world, self.ids[index], "free")

    def _place_held(self, world: World, position: np.ndarray, orientation: np.ndarray) -> None:
        """Held grains at their packed places in the cup, wherever it has moved since they were last put there."""
        pose = (*np.round(position, 4), *np.round(orientation, 4))
        if pose == self._placed_at:
            return
        self._placed_at = pose
        points = position + Rotation.from_quat(orientation).apply(self.local[self.held])
        for pid, point in zip(np.asarray(self.ids)[self.held], points):
            world.client.resetBasePositionAndOrientation(int(pid), point.tolist(), (0.0, 0.0, 0.0, 1.0))

    def _release(self, world: World, position: np.ndarray, rotation: Rotation, count: int) -> None:
        """Let the `count` held grains nearest the lip go, just over the lip, sliding away downhill."""
        down = rotation.inv().apply((0.0, 0.0, -1.0))  # world down, in the cup's frame
        downhill = down[:2] / max(float(np.hypot(*down[:2])), 1e-9)
        across = np.array((-downhill[1], downhill[0]))
        held = np.flatnonzero(self.held)
        order = held[np.argsort(-(self.local[held, :2] @ downhill + self.local[held, 2]), kind="stable")]
        r = self.cup.inner_radius - self.spec.radius
        linear, angular = world.client.getBaseVelocity(self._cup_id)
        # The avalanche's way out: horizontally towards the lip, down along the repose angle.
        toward = rotation.apply((*downhill, 0.0))
        toward = np.r_[toward[:2] / max(float(np.hypot(*toward[:2])), 1e-9), 0.0]
        repose = math.radians(self.spec.repose_deg)
        slide = self.spec.outflow_speed_m_s * (math.cos(repose) * toward - math.sin(repose) * np.array((0.0, 0.0, 1.0)))
        for index in order[:count]:
            spread = ((self.released * GOLDEN) % 1.0 - 0.5) * r
            lip = downhill * math.sqrt(max(r**2 - spread**2, 0.0)) + across * spread
            point = position + rotation.apply((lip[0], lip[1], 0.5 * self.cup.size[2] + self.spec.radius))
            velocity = np.asarray(linear) + np.cross(angular, point - position) + slide
            pid = self.ids[index]
            world.client.changeDynamics(pid, -1, mass=self.spec.mass)
            world.client.resetBasePositionAndOrientation(pid, point.tolist(), (0.0, 0.0, 0.0, 1.0))
            world.client.resetBaseVelocity(pid, velocity.tolist(), (0.0, 0.0, 0.0))
            _collide(world, pid, "free")
            self.held[index] = False
            self.released += 1


def contained(obj: ObjectSpec, position, orientation, points: np.ndarray) -> np.ndarray:
    """Boolean per point: it lies within the hollow `obj`'s inner walls, below its rim, `obj` at the given pose."""
    rotation = Rotation.from_quat(orientation)
    local = rotation.inv().apply(np.asarray(points, dtype=float).reshape(-1, 3) - np.asarray(position))
    radial = np.hypot(local[:, 0], local[:, 1])
    half = 0.5 * obj.size[2]
    return (radial <= obj.inner_radius) & (local[:, 2] >= -half) & (local[:, 2] <= half)


FREE_GRAIN, FROZEN_GRAIN = 4, 8
"""Collision group bits of the free and the frozen grains (bits 1 and 2 are PyBullet's own: dynamic and static)."""
COLLISIONS = {"held": (0, 0), "free": (1 | FREE_GRAIN, -1), "frozen": (FROZEN_GRAIN, FREE_GRAIN)}
"""A grain's collision (group, mask) by state: held ones touch nothing; free ones everything; frozen ones only the
free grains landing on them, and not their container either (a pair filter): their contacts with each other and
with it would be read, and solved, every tick for nothing (measured: 200 contact points a tick for a frozen pile
of 93, 8 without)."""


def _moved(before: tuple, now: tuple, distance_m: float = 0.002, angle_deg: float = 1.0) -> bool:
    """Whether a pose (position, quaternion) moved by more than `distance_m` or turned by more than `angle_deg`."""
    if np.linalg.norm(np.asarray(now[0]) - before[0]) > distance_m:
        return True
    # The angle between two unit quaternions q, p: 2 acos |q . p| (the sign of a quaternion is free).
    cosine = min(abs(float(np.dot(now[1], before[1]))), 1.0)
    return math.degrees(2.0 * math.acos(cosine)) > angle_deg


def _collide(world: World, body: int, state: str) -> None:
    world.client.setCollisionFilterGroupMask(body, -1, *COLLISIONS[state])
