"""Jerk-limited arm motion with ruckig, tracked by PyBullet position control.

Three kinds of trajectory, all within per-joint velocity, acceleration and jerk limits:
- joint moves: ruckig's time-optimal, synchronised profile from the current state to a goal;
- straight Cartesian lines: IK on densely spaced waypoints (warm-started one after another),
  a cubic spline through them in joint space, and a jerk-limited 1-D ruckig profile along it,
  slowed until every joint's limits hold;
- brakes: ruckig from the current state to zero velocity.

`ArmController` runs them: each motion is a generator that commands the arm, steps the world
once and yields, so a primitive composes motions with `yield from` and can stop between ticks.
It records how far the arm lagged its reference (`TrackingStats`), per motion and overall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generator, Protocol

import numpy as np
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory
from scipy.interpolate import CubicSpline

from twin.kinematics import ArmKinematics, IKError
from twin.robot import Baxter
from twin.world import World

VELOCITY_SCALE = 0.5
"""Default fraction of the URDF velocity limits (1.5 rad/s shoulder/elbow, 4 rad/s wrist) that motions use."""

Motion = Generator[None, None, "TrackingStats"]


@dataclass(frozen=True)
class MotionLimits:
    velocity_rad_s: tuple[float, ...]
    """Per-joint velocity limit (s0, s1, e0, e1, w0, w1, w2), rad/s: the URDF's x `VELOCITY_SCALE` by default."""
    acceleration_rad_s2: tuple[float, ...] = (2.0, 2.0, 2.0, 2.0, 4.0, 4.0, 4.0)
    """Per-joint acceleration limit, rad/s^2: gentle for the heavy shoulder/elbow, brisker for the wrist."""
    jerk_rad_s3: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0, 20.0, 20.0, 20.0)
    """Per-joint jerk limit, rad/s^3: reaches the acceleration limit in 0.2 s, smooth enough for position control."""

    @classmethod
    def from_urdf(cls, urdf_velocity_rad_s, velocity_scale: float = VELOCITY_SCALE, **kwargs) -> "MotionLimits":
        """Limits from the URDF velocity limits (e.g. `ArmKinematics.velocity_limits`) x `velocity_scale`."""
        return cls(tuple(float(v) * velocity_scale for v in urdf_velocity_rad_s), **kwargs)

    def __post_init__(self) -> None:
        for name in ("velocity_rad_s", "acceleration_rad_s2", "jerk_rad_s3"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.shape != (7,) or not np.all(values > 0) or not np.all(np.isfinite(values)):
                raise ValueError(f"MotionLimits.{name} must be 7 positive numbers, got {getattr(self, name)!r}")

    @property
    def velocity(self) -> np.ndarray:
        return np.asarray(self.velocity_rad_s)

    @property
    def acceleration(self) -> np.ndarray:
        return np.asarray(self.acceleration_rad_s2)

    @property
    def jerk(self) -> np.ndarray:
        return np.asarray(self.jerk_rad_s3)

    def scaled(self, speed_scale: float) -> "MotionLimits":
        """Slower limits: velocity x s, acceleration x s^2, jerk x s^3 (the same path, played s times slower)."""
        if not 0.0 < speed_scale <= 1.0:
            raise ValueError(f"speed_scale must be in (0, 1], got {speed_scale}")
        s = speed_scale
        return MotionLimits(tuple(self.velocity * s), tuple(self.acceleration * s**2), tuple(self.jerk * s**3))


class JointTrajectory(Protocol):
    """A joint-space trajectory of fixed duration; `sample(t)` clamps t into [0, duration_s]."""

    duration_s: float

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at time t (rad, rad/s, rad/s^2)."""
        ...

    def samples(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at each of `times`, as (len(times), 7) arrays."""
        ...


class RuckigTrajectory:
    """A ruckig `Trajectory` (joint move or brake)."""

    def __init__(self, trajectory: Trajectory) -> None:
        self._trajectory = trajectory
        self.duration_s = float(trajectory.duration)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = self._trajectory.at_time(min(max(t, 0.0), self.duration_s))
        return np.array(q), np.array(dq), np.array(ddq)

    def samples(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = zip(*(self._trajectory.at_time(min(max(t, 0.0), self.duration_s)) for t in times))
        return np.array(q), np.array(dq), np.array(ddq)


def _ruckig_input(q0, dq0, ddq0, limits: MotionLimits) -> InputParameter:
    n = len(q0)
    inp = InputParameter(n)
    inp.current_position = list(map(float, q0))
    inp.current_velocity = list(map(float, np.zeros(n) if dq0 is None else dq0))
    # ruckig rejects a start accelerating beyond its limit (a tracked reference never does by much)
    acc = np.zeros(n) if ddq0 is None else np.clip(ddq0, -limits.acceleration, limits.acceleration)
    inp.current_acceleration = list(map(float, acc))
    inp.max_velocity = list(limits.velocity_rad_s)
    inp.max_acceleration = list(limits.acceleration_rad_s2)
    inp.max_jerk = list(limits.jerk_rad_s3)
    return inp


def _calculate(inp: InputParameter, what: str) -> RuckigTrajectory:
    trajectory = Trajectory(inp.degrees_of_freedom)
    result = Ruckig(inp.degrees_of_freedom).calculate(inp, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise RuntimeError(f"ruckig could not plan the {what}: {result}")
    return RuckigTrajectory(trajectory)


def plan_joint(q0, q1, limits: MotionLimits, dq0=None, ddq0=None) -> RuckigTrajectory:
    """Time-optimal jerk-limited move from (q0, dq0, ddq0) to q1 at rest, all joints arriving together."""
    q0, q1 = _check_joints(q0, "q0"), _check_joints(q1, "q1")
    inp = _ruckig_input(q0, dq0, ddq0, limits)
    inp.target_position = list(map(float, q1))
    return _calculate(inp, "joint move")


def plan_brake(q0, dq0, limits: MotionLimits, ddq0=None) -> RuckigTrajectory:
    """Jerk-limited stop from (q0, dq0, ddq0) to zero velocity (and acceleration), wherever that ends."""
    inp = _ruckig_input(_check_joints(q0, "q0"), dq0, ddq0, limits)
    inp.control_interface = ControlInterface.Velocity
    inp.target_velocity = [0.0] * len(q0)
    inp.target_acceleration = [0.0] * len(q0)
    return _calculate(inp, "brake")


class PathTrajectory:
    """A joint path q(s), s in [0, 1] (cubic spline through IK waypoints), timed by a 1-D ruckig profile s(t).

    The profile's velocity/acceleration/jerk bounds on s come from the path's derivatives so that
    every joint stays within `limits`; `check_limits` then verifies it on a fine time grid and the
    bounds shrink until it passes.
    """

    def __init__(self, waypoints: np.ndarray, limits: MotionLimits, max_path_speed: float = np.inf) -> None:
        self.spline = CubicSpline(np.linspace(0.0, 1.0, len(waypoints)), waypoints, axis=0)
        s_grid = np.linspace(0.0, 1.0, 20 * len(waypoints))
        d1, d2, d3 = (np.abs(self.spline(s_grid, k)).max(axis=0) + 1e-9 for k in (1, 2, 3))
        # Rates along s that keep each joint within its limits: |q'| sd <= v, |q''| sd^2 + |q'| sdd <= a, ...
        sd = min(
            max_path_speed, float(np.min(limits.velocity / d1)), float(np.min(np.sqrt(0.5 * limits.acceleration / d2)))
        )
        sdd = float(np.min(0.5 * limits.acceleration / d1))
        jerk_left = limits.jerk - d3 * sd**3 - 3 * d2 * sd * sdd
        while np.any(jerk_left <= 0.25 * limits.jerk):  # leave a quarter of the jerk budget for s'''
            sd, sdd = 0.8 * sd, 0.8 * sdd
            jerk_left = limits.jerk - d3 * sd**3 - 3 * d2 * sd * sdd
        sddd = float(np.min(jerk_left / d1))
        for _ in range(20):
            self._time_law(sd, sdd, sddd)
            if check_limits(self, limits):
                break
            sd, sdd, sddd = 0.9 * sd, 0.8 * sdd, 0.7 * sddd
        else:
            raise RuntimeError("could not time the Cartesian path within the joint limits")

    def _time_law(self, sd: float, sdd: float, sddd: float) -> None:
        inp = InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [1.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [sd], [sdd], [sddd]
        self._law = _calculate(inp, "path timing")
        self.duration_s = self._law.duration_s

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        (s,), (sd,), (sdd,) = self._law.sample(t)
        s = min(max(s, 0.0), 1.0)
        d1, d2 = self.spline(s, 1), self.spline(s, 2)
        return self.spline(s), d1 * sd, d2 * sd**2 + d1 * sdd

    def samples(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, sd, sdd = (x[:, :1] for x in self._law.samples(times))
        s = np.clip(s[:, 0], 0.0, 1.0)
        d1, d2 = self.spline(s, 1), self.spline(s, 2)
        return self.spline(s), d1 * sd, d2 * sd**2 + d1 * sdd


def sample_trajectory(trajectory: JointTrajectory, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, dq, ddq) on a grid of step dt that ends exactly at the trajectory's duration."""
    n = max(1, math.ceil(trajectory.duration_s / dt - 1e-9))
    times = np.minimum(np.arange(n + 1) * dt, trajectory.duration_s)
    return (times, *trajectory.samples(times))


def check_limits(trajectory: JointTrajectory, limits: MotionLimits, dt: float = 1e-3, slack: float = 1e-6) -> bool:
    """Velocity and acceleration (sampled) and jerk (finite differences of acceleration) within the limits."""
    _, _, dq, ddq = sample_trajectory(trajectory, dt)
    jerk = np.diff(ddq, axis=0) / dt
    return bool(
        np.all(np.abs(dq) <= limits.velocity * (1 + slack))
        and np.all(np.abs(ddq) <= limits.acceleration * (1 + slack))
        and np.all(np.abs(jerk) <= limits.jerk * (1 + 0.02))
    )  # a difference quotient straddles kinks


def plan_line(
    kinematics: ArmKinematics,
    q0,
    position,
    quaternion_xyzw,
    limits: MotionLimits,
    speed_m_s: float = 0.1,
    step_m: float = 0.005,
    step_rad: float = 0.02,
    free_yaw: bool = False,
) -> PathTrajectory:
    """Straight-line gripper motion from FK(q0) to a pose, at most `speed_m_s` along the line.

    Waypoints every `step_m` metres (and `step_rad` of rotation, slerped) are each solved by IK,
    warm-started from the previous one without random restarts, so the arm stays on one branch;
    a waypoint that fails raises `IKError`, as does a joint jump that would leave the line.
    `quaternion_xyzw=None` keeps the current orientation. A pure rotation turns at
    `speed_m_s / 0.1 m` rad/s.
    """
    if speed_m_s <= 0:
        raise ValueError(f"speed_m_s must be positive, got {speed_m_s}")
    q0 = _check_joints(q0, "q0")
    start = kinematics.placement(q0)
    goal_position = np.asarray(position, dtype=float)
    goal_rotation = (
        start.rotation
        if quaternion_xyzw is None
        else kinematics.target_placement(goal_position, quaternion_xyzw).rotation
    )
    length = float(np.linalg.norm(goal_position - start.translation))
    angle = float(np.linalg.norm(pin.log3(start.rotation.T @ goal_rotation)))
    n = max(2, math.ceil(max(length / step_m, angle / step_rad))) + 1
    start_quat = pin.Quaternion(start.rotation)
    goal_quat = pin.Quaternion(goal_rotation)
    waypoints = [q0]
    for s in np.linspace(0.0, 1.0, n)[1:]:
        point = start.translation + s * (goal_position - start.translation)
        quat = start_quat.slerp(s, goal_quat).coeffs()
        try:
            q = kinematics.ik(point, quat, waypoints[-1], restarts=0, free_yaw=free_yaw)
        except IKError as err:
            raise IKError(
                f"straight line to {np.round(goal_position, 4).tolist()} leaves the reachable space at "
                f"{s:.0%} of the way ({np.round(point, 4).tolist()}): {err}",
                err.position_error_m,
                err.orientation_error_rad,
                err.q_best,
            ) from None
        jump = np.abs(q - waypoints[-1]).max()
        if jump > 0.3:
            raise IKError(
                f"straight line to {np.round(goal_position, 4).tolist()} needs a {jump:.2f} rad joint jump "
                f"at {s:.0%} of the way (the arm would leave the line)",
                *kinematics.pose_error(q, point, quat, free_yaw),
                q,
            )
        waypoints.append(q)
    path_length = max(length, 0.1 * angle)
    return PathTrajectory(np.array(waypoints), limits, max_path_speed=speed_m_s / max(path_length, 1e-9))


@dataclass
class TrackingStats:
    """How far the measured arm lagged its reference: joints (rad) and the gripper frame (m)."""

    name: str = "all"
    """The motion these stats belong to (`all` for the controller's running total)."""
    ticks: int = 0
    """Physics ticks measured."""
    max_joint_error_rad: float = 0.0
    """Largest |q_ref - q| over ticks and joints."""
    sum_sq_joint_error: float = 0.0
    """Sum over ticks and joints of (q_ref - q)^2, for the RMS."""
    max_cartesian_error_m: float = 0.0
    """Largest distance between the gripper frame at q_ref and at the measured q."""
    sum_sq_cartesian_error: float = 0.0
    """Sum over ticks of that distance squared, for the RMS."""

    def add(self, joint_error: np.ndarray, cartesian_error_m: float) -> None:
        self.ticks += 1
        self.max_joint_error_rad = max(self.max_joint_error_rad, float(np.abs(joint_error).max()))
        self.sum_sq_joint_error += float(joint_error @ joint_error)
        self.max_cartesian_error_m = max(self.max_cartesian_error_m, cartesian_error_m)
        self.sum_sq_cartesian_error += cartesian_error_m**2

    def merge(self, other: "TrackingStats") -> None:
        self.ticks += other.ticks
        self.max_joint_error_rad = max(self.max_joint_error_rad, other.max_joint_error_rad)
        self.sum_sq_joint_error += other.sum_sq_joint_error
        self.max_cartesian_error_m = max(self.max_cartesian_error_m, other.max_cartesian_error_m)
        self.sum_sq_cartesian_error += other.sum_sq_cartesian_error

    @property
    def rms_joint_error_rad(self) -> float:
        return math.sqrt(self.sum_sq_joint_error / (7 * self.ticks)) if self.ticks else 0.0

    @property
    def rms_cartesian_error_m(self) -> float:
        return math.sqrt(self.sum_sq_cartesian_error / self.ticks) if self.ticks else 0.0

    def summary(self) -> dict:
        """JSON-ready numbers (for episode metadata and reports)."""
        return {
            "name": self.name,
            "ticks": self.ticks,
            "max_joint_error_rad": self.max_joint_error_rad,
            "rms_joint_error_rad": self.rms_joint_error_rad,
            "max_cartesian_error_m": self.max_cartesian_error_m,
            "rms_cartesian_error_m": self.rms_cartesian_error_m,
        }


@dataclass
class ControllerConfig:
    resync_rad: float = 0.05
    """A new motion starts from the last reference unless the measured arm is further than this from it
    (after a teleport, or when an obstacle held it back); then it starts from the measured state."""
    settle_speed_rad_s: float = 1e-3
    """`stop()` holds after braking until every measured joint speed is below this ..."""
    settle_timeout_s: float = 0.5
    """... or this long has passed."""
    line_step_m: float = 0.005
    """Spacing of the IK waypoints of a straight line."""
    measure_every: int = 4
    """Tracking error is measured every this many physics ticks (60 Hz at 240 Hz): FK costs as much as a tick."""


class ArmController:
    """Plans and tracks one arm's motions tick by tick; every motion is a generator (see module doc)."""

    def __init__(
        self,
        world: World,
        robot: Baxter,
        kinematics: ArmKinematics,
        limits: MotionLimits | None = None,
        config: ControllerConfig | None = None,
    ) -> None:
        self.world, self.robot, self.kinematics = world, robot, kinematics
        self.side = kinematics.side
        self.limits = limits or MotionLimits.from_urdf(kinematics.velocity_limits)
        self.config = config or ControllerConfig()
        self.stats = TrackingStats()
        """Running total over every motion this controller tracked."""
        self.motions: list[TrackingStats] = []
        """Per-motion stats, in order (an interrupted motion keeps what it measured)."""
        self._reference: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # --- state ---------------------------------------------------------------------------
    def reference(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The state the next motion starts from: (q, dq, ddq) of the last reference, or the measured arm."""
        q, dq = self.robot.arm_state(self.side)
        if self._reference is not None and np.abs(self._reference[0] - q).max() <= self.config.resync_rad:
            return self._reference
        return np.clip(q, self.kinematics.lower, self.kinematics.upper), dq, np.zeros_like(q)

    @property
    def moving(self) -> bool:
        """Whether the reference is still moving (an interrupted motion leaves it so until `stop()`)."""
        return self._reference is not None and bool(np.abs(self._reference[1]).max() > 1e-9)

    # --- motions -------------------------------------------------------------------------
    def follow(self, trajectory: JointTrajectory, name: str) -> Motion:
        """Track `trajectory` one physics tick per yield; returns this motion's `TrackingStats`.

        The references of every tick are sampled in one vectorised call up front (the per-tick cost is
        then one motor command), and tracking is measured every `config.measure_every` ticks.
        """
        stats = TrackingStats(name)
        self.motions.append(stats)
        dt = self.world.config.timestep_s
        ticks = max(1, math.ceil(trajectory.duration_s / dt - 1e-9))
        qs, dqs, ddqs = trajectory.samples(np.minimum(np.arange(1, ticks + 1) * dt, trajectory.duration_s))
        qs = np.clip(qs, self.kinematics.lower, self.kinematics.upper)
        every = self.config.measure_every
        for tick in range(ticks):
            self._reference = (qs[tick], dqs[tick], ddqs[tick])
            self.robot.command_arm(self.side, qs[tick], dqs[tick])
            self.world.step()
            if tick % every == every - 1 or tick == ticks - 1:
                self._measure(stats)
            yield
        return stats

    def move_joints(self, q_goal, speed_scale: float = 1.0) -> Motion:
        """Jerk-limited joint move to `q_goal` (rad, within the limits), from the current reference state."""
        q_goal = _check_joints(q_goal, "q_goal")
        outside = (q_goal < self.kinematics.lower - 1e-9) | (q_goal > self.kinematics.upper + 1e-9)
        if outside.any():
            names = [n for n, o in zip(self.kinematics.joint_names, outside) if o]
            raise ValueError(f"q_goal is outside the joint limits at {names}: {np.round(q_goal, 4).tolist()}")
        q, dq, ddq = self.reference()
        trajectory = plan_joint(q, q_goal, self.limits.scaled(speed_scale), dq, ddq)
        return (yield from self.follow(trajectory, "move_joints"))

    def move_pose(self, position, quaternion_xyzw, speed_scale: float = 1.0, free_yaw: bool = False) -> Motion:
        """IK for the gripper pose (warm-started at the current reference), then a joint move there."""
        q_goal = self.kinematics.ik(position, quaternion_xyzw, self.reference()[0], free_yaw=free_yaw)
        stats = yield from self.move_joints(q_goal, speed_scale)
        stats.name = "move_pose"
        return stats

    def move_line(self, position, quaternion_xyzw=None, speed_m_s: float = 0.1, free_yaw: bool = False) -> Motion:
        """Straight-line gripper motion to a pose (orientation kept when None); brakes first if still moving."""
        if self.moving:
            yield from self.stop()
        q0 = self.reference()[0]
        trajectory = plan_line(
            self.kinematics,
            q0,
            position,
            quaternion_xyzw,
            self.limits,
            speed_m_s,
            step_m=self.config.line_step_m,
            free_yaw=free_yaw,
        )
        return (yield from self.follow(trajectory, "move_line"))

    def hold(self, duration_s: float) -> Motion:
        """Hold the current reference configuration (braking first if it is moving) for `duration_s`."""
        if self.moving:
            yield from self.stop()
        q = self.reference()[0]
        stats = TrackingStats("hold")
        self.motions.append(stats)
        self._reference = (q, np.zeros_like(q), np.zeros_like(q))
        self.robot.command_arm(self.side, q)  # a motor target persists until the next command
        ticks, every = max(0, round(duration_s / self.world.config.timestep_s)), self.config.measure_every
        for tick in range(ticks):
            self.world.step()
            if tick % every == every - 1 or tick == ticks - 1:
                self._measure(stats)
            yield
        return stats

    def stop(self) -> Motion:
        """Brake from the current reference state to rest within the limits, then hold until the arm settles."""
        q, dq, ddq = self.reference()
        stats = yield from self.follow(plan_brake(q, dq, self.limits, ddq), "stop")
        q_rest = self._reference[0]
        self._reference = (q_rest, np.zeros_like(q_rest), np.zeros_like(q_rest))
        for _ in range(round(self.config.settle_timeout_s / self.world.config.timestep_s)):
            if np.abs(self.robot.arm_state(self.side)[1]).max() < self.config.settle_speed_rad_s:
                break
            self.robot.command_arm(self.side, q_rest)
            self.world.step()
            self._measure(stats)
            yield
        return stats

    brake = stop

    def _measure(self, stats: TrackingStats) -> None:
        q_ref = self._reference[0]
        q, _ = self.robot.arm_state(self.side)
        cartesian = float(
            np.linalg.norm(self.kinematics.placement(q_ref).translation - self.kinematics.placement(q).translation)
        )
        error = q_ref - q
        stats.add(error, cartesian)
        self.stats.add(error, cartesian)


def run(motion: Motion) -> "TrackingStats":
    """Drive a motion generator to its end (for scripts and tests); returns its result."""
    while True:
        try:
            next(motion)
        except StopIteration as done:
            return done.value


def _check_joints(q, name: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (7,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be 7 finite joint angles (rad), got {q!r}")
    return q
