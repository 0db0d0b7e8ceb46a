"""The five tabletop actions of the paper as stepwise, interruptible state machines.

A primitive is advanced one physics tick at a time with `step()`; it records when each of its
phases (approach -> manipulate -> retreat) starts and ends, and `request_stop()` aborts it at
the next tick into a safe retreat (brake, level the gripper, lift, back to the ready pose).
Targets come in world coordinates, as a perception system would hand them over; the
failure engine perturbs the targets and the parameters, never the physics.
"""

from __future__ import annotations

import abc
import itertools
from dataclasses import asdict, dataclass, field
from typing import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from twin.kinematics import IKError
from twin.labels import check_action
from twin.motion import MotionLimits, PathTrajectory, plan_joint, plan_line
from twin.scene import GRIPPER_GAP_CLOSED_M, GRIPPER_GAP_OPEN_M

PHASES = ("approach", "manipulate", "retreat")
TABLE_CLEARANCE_M = 0.006  # lowest the gripper frame (finger-tip ends) may go above a support surface
FINGER_REACH_M = 0.033  # finger-tip pads extend this far back from the gripper frame (the tips' ends)
PAD_CENTRE_M = 0.015  # centre of the finger pads, behind the gripper frame along its z axis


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


@dataclass
class ActionParams:
    """How a primitive executes; the failure causes of the paper are perturbations of these."""

    approach_height_m: float = 0.10
    """Height above the contact/grasp point from which the gripper descends in a straight line."""
    line_speed_m_s: float = 0.12
    """Speed of straight-line Cartesian segments."""
    speed_scale: float = 1.0
    """Scales the joint-space velocity/acceleration/jerk limits of free motions."""
    grasp_depth_m: float = 0.025
    """How far below an object's top the finger-tip ends go when grasping (capped by the table)."""
    grasp_offset_m: tuple[float, float] = (0.0, 0.0)
    """Grasp point offset from the perceived centre in the gripper's frame (along its x axis, along the
    jaw's closing axis), m: a misaligned grasp."""
    grasp_yaw_offset_rad: float = 0.0
    """Gripper heading error at the grasp."""
    gripper_settle_s: float = 0.45
    """Time given to the fingers to close or open."""
    carry_clearance_m: float | None = None
    """Height of a carried object's bottom above the table while it is moved; None: at the safe carrying
    height, above everything (a low value makes the path sweep through whatever stands on it)."""
    push_contact_fraction: float = 0.3
    """Height of the push contact as a fraction of the object's height (high -> it tips over)."""
    push_standoff_m: float = 0.04
    """Gap between the gripper and the object's face before the push starts."""
    push_speed_m_s: float = 0.08
    """Speed of the pushing stroke."""
    push_opening: float = 0.35
    """Gripper opening while pushing (0 closed, 1 open)."""
    release_height_m: float = 0.008
    """Height of the held object's bottom above the surface it is put on when released."""
    release_tilt_deg: float = 0.0
    """Tilt of the held object about the jaw axis when it is set down (a wrong orientation estimate)."""
    release_offset_m: tuple[float, float] = (0.0, 0.0)
    """Release point offset from the perceived goal centre (x, y), m."""
    pour_height_m: float = 0.02
    """Height of the upright source cup's bottom above the target container's rim when the tilt starts (the
    cup turns about its centre, so its mouth ends a few cm above the rim; falls much longer than ~15 cm
    onto a 4 mm bottom let particles tunnel into it)."""
    pour_offset_m: float = 0.0
    """Extra lateral offset of the pour from the target centre (an alignment error)."""
    pour_tilt_deg: float = 125.0
    """Final tilt of the source cup."""
    pour_speed_deg_s: float = 70.0
    """Tilting speed (too fast -> content splashes out); the wrist's URDF speed limit caps it."""
    pour_hold_s: float = 1.6
    """Time the cup is held tilted."""


class Primitive(abc.ABC):
    """Base class: subclasses write `script()` as a generator of physics ticks."""

    action: str = ""

    def __init__(self, ctx: "ActionContext", targets: Targets, params: ActionParams | None = None) -> None:
        check_action(self.action)
        self.ctx = ctx
        self.targets = targets
        self.params = params or ActionParams()
        self.phases: dict[str, list[float]] = {}
        self.phase: str | None = None
        self.stopped = False
        self.done = False
        self._stop_requested = False
        self._gen: Iterator = self._run()

    # --- the stepwise interface -----------------------------------------------------
    def step(self) -> bool:
        """Advance one physics tick; False once the primitive has finished."""
        if self.done:
            return False
        if self._stop_requested and not self.stopped:
            self.stopped = True
            self._gen.close()  # unwinds the script (and the motion it was in) at its current tick
            self._gen = self._abort()
        try:
            next(self._gen)
        except StopIteration:
            self._mark(None)
            self.done = True
            return False
        return True

    def run(self, max_ticks: int | None = None) -> None:
        """Step until done (a convenience for scripts and tests)."""
        ticks = 0
        while self.step():
            ticks += 1
            if max_ticks is not None and ticks >= max_ticks:
                raise RuntimeError(f"{self.action} did not finish within {max_ticks} ticks")

    def request_stop(self) -> None:
        """Abort at the next tick into a safe retreat."""
        self._stop_requested = True

    @property
    def holding(self) -> bool:
        return self.ctx.robot.gripper_opening(self.ctx.side) < 0.9 and self._grasped

    # --- the script ------------------------------------------------------------------
    @abc.abstractmethod
    def script(self) -> Iterator:
        """The action, as a generator of physics ticks (each action writes its own)."""

    def _run(self) -> Iterator:
        self._grasped = False
        yield from self.script()

    def _abort(self) -> Iterator:
        """Safe retreat: brake within the limits, level the gripper (a tilted cup comes upright), go home."""
        self._mark("retreat")
        yield from self.ctx.controller.stop()
        position, orientation = self.ctx.kinematics_fk()
        level = level_orientation(orientation)
        if rotation_angle(orientation, level) > np.radians(5):
            yield from self._rotate(level, np.radians(45.0))
        yield from self._go_home(lift_m=0.08)

    def _go_home(self, lift_m: float) -> Iterator:
        """Lift straight up (at least to the safe height), turn the gripper to point down, joint-move to ready.

        Free joint-space motions only happen high above the table, so they cannot sweep through it.
        """
        position, orientation = self.ctx.kinematics_fk()
        z_axis = Rotation.from_quat(orientation).apply([0.0, 0.0, 1.0])
        pointing_down = z_axis[2] < -0.9
        up = position.copy()
        up[2] = max(position[2] + lift_m, self.ctx.safe_height if pointing_down else self.ctx.transit_height)
        yield from self._line(up, orientation)
        if not pointing_down:  # turn to point down up here, where a dipping joint move is harmless
            yield from self._move(up, down_orientation(np.arctan2(z_axis[1], z_axis[0])))
        yield from self.ctx.controller.move_joints(self.ctx.ready_q, speed_scale=self.params.speed_scale)

    def _mark(self, phase: str | None) -> None:
        """Close the running phase and open `phase` at the current sim time."""
        if phase is not None and phase == self.phase:
            return
        now = self.ctx.world.time_s
        if self.phase is not None:
            self.phases[self.phase][1] = now
        if phase is not None:
            self.phases[phase] = [now, now]
        self.phase = phase

    # --- building blocks ---------------------------------------------------------------
    def _line(self, position, orientation=None, speed: float | None = None) -> Iterator:
        yield from self.ctx.controller.move_line(
            np.asarray(position, dtype=float), orientation, speed_m_s=speed or self.params.line_speed_m_s
        )

    def _rotate(self, orientation, speed_rad_s: float) -> Iterator:
        """Turn the gripper in place (a pure rotation on `move_line` turns at speed / 0.1 m rad/s)."""
        position = self.ctx.kinematics_fk()[0]
        yield from self.ctx.controller.move_line(position, orientation, speed_m_s=0.1 * speed_rad_s)

    def _transit(self, position, orientation) -> Iterator:
        """Up to the transit height, a free move above the goal there, then straight down to it.

        Free joint-space motions that change the gripper's orientation a lot can dip by tens of cm;
        high above the table that is harmless.
        """
        here = self.ctx.kinematics_fk()[0]
        high = self.ctx.transit_height
        if here[2] < high - 1e-3:
            yield from self._line(np.r_[here[:2], high])
        yield from self._move(np.r_[position[:2], high], orientation)
        yield from self._line(position, orientation)

    def _move(self, position, orientation) -> Iterator:
        yield from self.ctx.controller.move_pose(
            np.asarray(position, dtype=float), orientation, speed_scale=self.params.speed_scale
        )

    def _gripper(self, opening: float) -> Iterator:
        self.ctx.robot.set_gripper(self.ctx.side, opening)
        self._grasped = opening < 1.0  # any closing is a grasp (the pour closes only to the cup's width)
        yield from self.ctx.controller.hold(self.params.gripper_settle_s)

    def _grasp_pose(self, position, size, yaw) -> tuple[np.ndarray, np.ndarray]:
        """Top-down grasp across the object's narrower horizontal side."""
        p = self.params
        grasp = np.asarray(position, dtype=float).copy()
        top = grasp[2] + size[2] / 2
        bottom = grasp[2] - size[2] / 2
        grasp[2] = max(top - p.grasp_depth_m, bottom + TABLE_CLEARANCE_M)
        heading = self.ctx.closest_heading(yaw + (np.pi / 2 if size[0] <= size[1] else 0.0) + p.grasp_yaw_offset_rad)
        along, across = p.grasp_offset_m  # gripper x, jaw axis (gripper y of a top-down grasp)
        grasp[:2] += along * np.array([np.cos(heading), np.sin(heading)]) + across * np.array(
            [np.sin(heading), -np.cos(heading)]
        )
        return grasp, down_orientation(heading)

    def _pick(self, position, size, yaw, first: bool = True) -> Iterator:
        """Open, descend onto the object, close, lift to the carrying height; returns the grasp pose.

        The manipulate phase starts when the fingers close on the first object.
        """
        grasp, orientation = self._grasp_pose(position, size, yaw)
        yield from self._gripper(1.0)
        yield from self._move(grasp + [0, 0, self.params.approach_height_m], orientation)
        yield from self._line(grasp, orientation)
        if first:
            self._mark("manipulate")
        yield from self._gripper(0.0)
        yield from self._line([grasp[0], grasp[1], self._carry_z(grasp[2] - (position[2] - size[2] / 2))], orientation)
        return grasp, orientation

    def _carry_z(self, held_above_bottom: float) -> float:
        """Gripper height while carrying: the safe height, or the object's bottom `carry_clearance_m` above the table."""
        if self.params.carry_clearance_m is None:
            return self.ctx.safe_height
        return self.ctx.table_z + self.params.carry_clearance_m + held_above_bottom

    def _carry_and_release(
        self, grasp, orientation, obj_bottom_z, obj_yaw, dest_xy, dest_yaw, surface_z, rise_within_m: float = 0.0
    ) -> Iterator:
        """Carry a held object above `dest_xy`, lower its bottom to `surface_z` + release height, open.

        A low carry (`carry_clearance_m`) stays low until `rise_within_m` (horizontally) from the
        destination and rises there, straight up, over a raised destination (a container's rim, a
        tower's top): a path that slopes up all the way would pass above what stands halfway."""
        p = self.params
        held_below = grasp[2] - obj_bottom_z  # the gripper frame sits this far above the object's bottom
        turn = dest_yaw - obj_yaw
        heading = self.ctx.heading_of(orientation) + turn
        place_q = down_orientation(self.ctx.closest_heading(heading, reference=self.ctx.heading_of(orientation)))
        dest = np.array([dest_xy[0] + p.release_offset_m[0], dest_xy[1] + p.release_offset_m[1], 0.0])
        dest[2] = surface_z + p.release_height_m + held_below
        if p.carry_clearance_m is None:
            yield from self._move([dest[0], dest[1], max(self.ctx.safe_height, dest[2] + p.approach_height_m)], place_q)
        else:  # carried low, in a straight line, through whatever stands in the way
            low = self._carry_z(held_below)
            high = max(low, dest[2] + 0.02)
            offset = dest[:2] - np.asarray(grasp[:2], dtype=float)
            distance = float(np.linalg.norm(offset))
            if high > low and distance > rise_within_m > 0:
                via = dest[:2] - offset * (rise_within_m / distance)  # rise_within_m short of the destination
                yield from self._line([via[0], via[1], low], place_q)
                yield from self._line([via[0], via[1], high], place_q)
            yield from self._line([dest[0], dest[1], high], place_q)
        if p.release_tilt_deg:  # about the jaw axis, to whichever side the wrist can reach
            upright_q = place_q
            for sign in (1.0, -1.0):
                place_q = (
                    Rotation.from_quat(upright_q) * Rotation.from_euler("y", sign * p.release_tilt_deg, degrees=True)
                ).as_quat()
                if self.ctx.reachable(dest, place_q) and self.ctx.reachable(dest + [0, 0, 0.05], place_q):
                    break
        yield from self._line(dest, place_q, speed=p.line_speed_m_s * 0.7)
        yield from self._gripper(1.0)
        return dest, place_q

    def _retreat(self) -> Iterator:
        self._mark("retreat")
        yield from self._go_home(lift_m=self.params.approach_height_m)


class Push(Primitive):
    """Task: push an object across the table until its centre reaches a goal region.

    The closed gripper approaches the face opposite the goal at `push_contact_fraction` of the
    object's height and strokes through in a straight line, stopping when the perceived centre
    would be on the goal.
    """

    action = "push"

    def script(self) -> Iterator:
        t, p = self.targets, self.params
        start = np.asarray(t.object_position, dtype=float)
        goal = np.asarray(t.goal_position, dtype=float)
        direction = goal[:2] - start[:2]
        distance = float(np.linalg.norm(direction))
        direction = direction / max(distance, 1e-9)
        half_depth = half_extent_along(t.object_size, t.object_yaw, direction)
        z = start[2] - t.object_size[2] / 2 + max(p.push_contact_fraction * t.object_size[2], TABLE_CLEARANCE_M)
        pusher = 0.012  # half thickness of the closed finger pair along the push
        pre = np.r_[start[:2] - direction * (half_depth + pusher + p.push_standoff_m), z]
        end = np.r_[goal[:2] - direction * (half_depth + pusher), z]
        heading = np.arctan2(direction[1], direction[0])  # fingers close across the stroke: a flat pad
        orientation = down_orientation(self.ctx.closest_heading(heading))
        self._mark("approach")
        # Half open: the two finger tips, ~3.5 cm apart, push like a fork; closed they make one ~2 cm
        # round pad that lets the object slide off sideways.
        self.ctx.robot.set_gripper(self.ctx.side, self.params.push_opening)
        yield from self._move(pre + [0, 0, p.approach_height_m], orientation)
        yield from self._line(pre, orientation)
        self._mark("manipulate")
        yield from self._line(end, orientation, speed=p.push_speed_m_s)
        back = end.copy()
        back[:2] -= direction * 0.03  # step back before lifting so the fingers do not drag the object
        yield from self._line(back, orientation, speed=p.push_speed_m_s)
        yield from self._retreat()


class PickPlace(Primitive):
    """Task: grasp an object and place it at a target pose on the table."""

    action = "pick_place"

    def script(self) -> Iterator:
        t = self.targets
        self._mark("approach")
        grasp, orientation = yield from self._pick(t.object_position, t.object_size, t.object_yaw)
        table_z = t.object_position[2] - t.object_size[2] / 2
        _, place_q = yield from self._carry_and_release(
            grasp, orientation, table_z, t.object_yaw, t.goal_position[:2], t.goal_yaw, table_z
        )
        yield from self._retreat()


class PutInContainer(Primitive):
    """Task: grasp an object and drop it into an open container."""

    action = "put_in_container"

    def script(self) -> Iterator:
        t = self.targets
        self._mark("approach")
        grasp, orientation = yield from self._pick(t.object_position, t.object_size, t.object_yaw)
        rim_z = t.goal_position[2] + t.goal_size[2]  # goal_position is the container's bottom centre
        bottom_z = t.object_position[2] - t.object_size[2] / 2
        clear = 0.5 * max(t.goal_size[:2]) + 0.5 * float(np.hypot(*t.object_size[:2])) + 0.02  # rim to held edge
        _, place_q = yield from self._carry_and_release(
            grasp, orientation, bottom_z, t.object_yaw, t.goal_position[:2], t.object_yaw, rim_z + 0.015, clear
        )
        yield from self._retreat()


class StackTower(Primitive):
    """Task: stack one or more blocks, one after another, on a base block."""

    action = "stack_tower"

    def script(self) -> Iterator:
        t = self.targets
        blocks = [{"position": t.object_position, "size": t.object_size, "yaw": t.object_yaw}] + t.extra
        top_z = t.goal_position[2] + t.goal_size[2] / 2
        self._mark("approach")
        place_q = None
        for i, block in enumerate(blocks):
            position, size, yaw = (
                np.asarray(block["position"], float),
                np.asarray(block["size"], float),
                float(block["yaw"]),
            )
            grasp, orientation = yield from self._pick(position, size, yaw, first=i == 0)
            clear = 0.5 * float(np.hypot(*t.goal_size[:2])) + 0.5 * float(np.hypot(*size[:2])) + 0.02
            _, place_q = yield from self._carry_and_release(
                grasp, orientation, position[2] - size[2] / 2, yaw, t.goal_position[:2], t.goal_yaw, top_z, clear
            )
            top_z += size[2]
            if i + 1 < len(blocks):
                up = self.ctx.robot.gripper_pose(self.ctx.side)[0] + [0, 0, self.params.approach_height_m]
                yield from self._line(up, place_q)
        yield from self._retreat()


@dataclass
class _PourPlan:
    """One pour's route: its joint-space motions, each planned from where the previous one ends."""

    motions: dict[str, object]
    """Name -> `twin.motion` trajectory, in the order of `Pour.ROUTE`; lines of zero length are absent."""
    direction: float
    """+1: the cup stands on the target's -v side (v: the gripper's y axis) and tilts towards +v; -1: mirrored."""
    cup_centre_below_m: float
    """How far the held cup's centre lies below the gripper frame, along the gripper's x axis."""

    @property
    def duration_s(self) -> float:
        return sum(m.duration_s for m in self.motions.values())


@dataclass
class _PourGeometry:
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


class _Reversed:
    """A trajectory played backwards: the same path and limits, velocities negated."""

    def __init__(self, trajectory) -> None:
        self.trajectory = trajectory
        self.duration_s = trajectory.duration_s

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = self.trajectory.sample(self.duration_s - t)
        return q, -dq, ddq

    def samples(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = self.trajectory.samples(self.duration_s - np.asarray(times))
        return q, -dq, ddq


# Measured on the URDF's collision shapes with the gripper open (twin/robot.py's Baxter): up to 11 cm
# behind the finger tips the hand is only the fingers (+-1.1 cm along the gripper's x, +-4.4 cm along
# its y); the wrist, a cylinder of radius 6.3 cm about the gripper's z axis, begins 12 cm behind them.
FINGERS_BEHIND_TIP_M = (0.0, 0.055, 0.11)
FINGER_HALF_EXTENT_M = (0.011, 0.044)
WRIST_BEHIND_TIP_M = ((0.13, 0.03), (0.17, 0.045), (0.22, 0.063), (0.28, 0.063), (0.34, 0.063))
"""(distance behind the finger tips along the gripper's z, radius) of spheres covering the wrist."""
W1_RADIUS_M = 0.10
"""A sphere about the w1 joint covers the end of the forearm."""
SIDE_GRASP_POSTURES = ((1.55, 0.85, -0.2, 1.28, -2.2, 1.8, -2.6), (0.0, 0.87, 0.3, 1.23, 1.93, 1.58, 2.55))
"""Right-arm postures (rad) of side grasps on the table whose pours came out fastest in a search over all IK
branches (seeds 0-10): the elbow up, the wrist bent 1.6-1.9 rad. They start the grasp's IK."""


class Pour(Primitive):
    """Task: grasp the source cup from the side, tilt it over the target container, put it back.

    The fingers come straight down past the cup's sides and close on it from behind (the
    gripper points away from the shoulder); the cup is lifted, carried upright in straight
    lines to beside the target and tilted sideways about its own centre (the wrist rolls about
    the approach axis while the arm keeps the cup's centre in place), so its mouth comes down
    over the target's centre and the content falls a short way; then it goes back the way it came.

    A 7-DOF arm reaches a side grasp in many postures, and in some of them a few cm of
    straight line take 10+ s (near-singular wrists) or a free move swings the hand through
    the table. So before moving, the primitive plans the whole route from each IK branch of
    the grasp (every motion from where the previous one ends) and follows the fastest one
    whose free moves, carried cup and tilt sweep clear of the table and the objects.
    """

    action = "pour"
    ROUTE = (
        "unpark",
        "approach",
        "descend",
        "lift",
        "carry",
        "lower",
        "tilt",
        "untilt",
        "raise",
        "back",
        "put_down",
        "clear",
        "home",
        "park",
    )
    """The planned motions in order; the gripper closes after `descend`, the cup is held tilted after `tilt`,
    the gripper opens after `put_down`."""
    JOINT_MOVES = ("approach", "tilt", "untilt", "home", "park")
    """Motions that are not straight lines (replanned as joint moves if the arm is not where the plan left it)."""
    above_rim_m = 0.045
    """The gripper frame stops this far above the cup's rim before coming down (fingers 1 cm below it)."""
    stream_throw_m = 0.03
    """How far beyond the tilted cup's lip the content crosses the target's rim (it slides out and falls):
    measured 2.8-3.4 cm in nominal pours (seeds 0-5)."""
    sweep_margin_m = 0.01
    """Clearance the arm's free moves, the carried cup and the tilt keep from the table and the objects' tops."""
    branch_starts = 40
    """Seeded random IK starts for the grasp (plus the current arm): the branches the plan chooses from."""
    grip_squeeze_m = 0.004
    """The fingers close to this much under the cup's width (see `_grip_opening`)."""
    carry_tilt_deg = 10.0
    """The held cup may lean this far from upright while carried by a joint move (the content stays in)."""
    tilt_step_deg = 6.0
    """Spacing of the IK waypoints of the tilt."""
    untilt_speed_deg_s = 115.0
    """Speed of turning the emptied cup back upright (the controller's wrist speed)."""
    _pour_plan: _PourPlan | None = None
    _leg: str = "lift"
    """The planned motion followed last (where an abort with the cup in hand starts its way back)."""

    def script(self) -> Iterator:
        self._pour_plan = self._plan()
        go = self._follow
        self._mark("approach")
        yield from self._open()
        yield from go("unpark")
        yield from go("approach")
        yield from go("descend")
        self._mark("manipulate")
        yield from self._gripper(self._grip_opening())
        for name in ("lift", "carry", "lower", "tilt"):
            yield from go(name)
        yield from self.ctx.controller.hold(self.params.pour_hold_s)
        for name in ("untilt", "raise", "back", "put_down"):  # the cup goes back where it was
            yield from go(name)
        yield from self._gripper(1.0)
        self._mark("retreat")
        yield from go("clear")  # straight up past the cup's sides
        yield from go("home")
        yield from go("park")

    HOMEWARD = {
        "lift": "put_down",
        "carry": "back",
        "lower": "raise",
        "tilt": "raise",
        "untilt": "raise",
        "raise": "raise",
        "back": "back",
        "put_down": "put_down",
    }
    """While the cup is held: the first motion of the way back to its place from each motion (the way out, mirrored)."""

    def _follow(self, name: str) -> Iterator:
        """Track a planned motion; replan it from the arm's state if the arm is not where the plan left it."""
        self._leg = name
        trajectory = self._pour_plan.motions.get(name)
        if trajectory is None:
            return
        ctl = self.ctx.controller
        start, end = trajectory.sample(0.0)[0], trajectory.sample(trajectory.duration_s)[0]
        if np.abs(ctl.reference()[0] - start).max() < 1e-6 and not ctl.moving:
            yield from ctl.follow(trajectory, name)
        elif name in self.JOINT_MOVES:
            yield from ctl.move_joints(end, speed_scale=self.params.speed_scale)
        else:
            yield from ctl.move_line(*ctl.kinematics.fk(end), speed_m_s=self.params.line_speed_m_s)

    # --- planning ------------------------------------------------------------------------
    def _plan(self) -> _PourPlan:
        """The first clean route (no line slowed by a near-singular posture) through the grasp's IK branches,
        in the order `_grasp_branches` finds them, else the fastest route found (see the class doc)."""
        g = self._geometry()
        best: _PourPlan | None = None
        for q_grasp in self._grasp_branches(g.grasp, g.grasp_orientation):
            try:
                plan = self._route(g, q_grasp, bound_s=np.inf if best is None else best.duration_s)
            except IKError:  # a motion of this branch leaves the reach (or would jump)
                continue
            if plan is not None:
                best = plan
                if self._clean(plan):
                    break
        if best is None:
            raise IKError(
                f"pour: no arm posture reaches the side grasp at {np.round(g.grasp, 3).tolist()} and pours "
                f"beside {np.round(self.targets.goal_position, 3).tolist()} with its free moves, carry and "
                f"tilt clear of the objects",
                np.inf,
                np.inf,
                self.ctx.controller.reference()[0],
            )
        return best

    def _clean(self, plan: _PourPlan) -> bool:
        """No line or tilt of `plan` is slowed down by a near-singular posture: each takes at most 1.5x its
        length (angle) at its speed, plus 1 s of ramps."""
        k, p = self.ctx.controller.kinematics, self.params
        angle = np.radians(p.pour_tilt_deg)
        nominal = {
            "tilt": angle / min(np.radians(p.pour_speed_deg_s), k.velocity_limits[6]),
            "untilt": angle / np.radians(self.untilt_speed_deg_s),
        }
        for name, motion in plan.motions.items():
            line = motion.trajectory if isinstance(motion, _Reversed) else motion
            if isinstance(line, PathTrajectory):
                length = np.linalg.norm(k.fk(end_of(line))[0] - k.fk(line.sample(0.0)[0])[0])
                if line.duration_s > 1.5 * nominal.get(name, length / p.line_speed_m_s) + 1.0:
                    return False
        return True

    def _geometry(self) -> _PourGeometry:
        """The pour's poses, from the perceived cup and target and the parameters."""
        t, p = self.targets, self.params
        cup = np.asarray(t.object_position, dtype=float)
        target = np.asarray(t.goal_position, dtype=float)
        radius, height = t.object_size[0] / 2, t.object_size[2]
        bottom = cup[2] - height / 2
        # High enough on the cup that the wrist (a 6 cm radius cylinder behind the gripper) clears the table.
        grasp_z = min(max(bottom + 0.55 * height, bottom + self.ctx.side_grasp_clearance_m), bottom + height - 0.01)
        # Side grasp along the line from the shoulder (the arm's most comfortable one), turned as little as
        # needed for the wrist to clear the other objects; the pads on the cup's axis (plus a misalignment
        # along the gripper's x, which points down, and along the jaw's closing axis).
        toward = self._clear_heading(cup, radius)
        along, across = p.grasp_offset_m
        grasp = np.r_[cup[:2] + toward * PAD_CENTRE_M + across * np.array([-toward[1], toward[0]]), grasp_z - along]
        # Pour pose: the upright cup beside the target's centre, its bottom `pour_height_m` above the rim, its axis
        # as far away along v as the lip (where the content leaves) reaches when the cup is tilted about its centre
        # plus the stream's throw, plus `pour_offset_m`: the stream falls on the centre, or that far off it. The
        # gripper points along u.
        tilt = np.radians(p.pour_tilt_deg)
        lip_reach = 0.5 * height * np.sin(tilt) + radius * np.cos(tilt)
        u = self.ctx.radial(target)
        rim = target[2] + t.goal_size[2]
        hang = grasp_z - bottom
        tallest = max([top for _, _, top, _ in self._obstacles()] + [rim])
        return _PourGeometry(
            grasp=grasp,
            grasp_orientation=side_orientation(np.arctan2(toward[1], toward[0])),
            above_z=bottom + height + self.above_rim_m,
            target_xy=target[:2],
            u=u,
            pour_orientation=side_orientation(np.arctan2(u[1], u[0])),
            axis_offset=lip_reach + self.stream_throw_m + p.pour_offset_m,
            pour_z=max(rim + p.pour_height_m, bottom) + hang,
            over_all_z=tallest + self.sweep_margin_m + 0.01 + hang,
            hang=(hang, radius),
            centre_below=hang - height / 2,
            unpark=self._raised(self.ctx.controller.reference()[0]),
            ready_up=self._raised(self.ctx.ready_q),
        )

    def _route(self, g: _PourGeometry, q_grasp: np.ndarray, bound_s: float) -> _PourPlan | None:
        """The fastest route through one grasp branch, if it beats `bound_s`; None where no free move in or
        out, carry or tilt sweeps clear. Every motion is planned from where the previous one ends."""
        ctl, p = self.ctx.controller, self.params

        def line(q, position, orientation):
            return plan_line(ctl.kinematics, q, position, orientation, ctl.limits, p.line_speed_m_s)

        inbound = self._free_in(g, q_grasp)
        if inbound is None:
            return None
        descend = line(end_of(inbound["approach"]), g.grasp, g.grasp_orientation)
        if sum(m.duration_s for m in inbound.values()) + descend.duration_s >= bound_s or not self._sweep_clear(
            descend, self._obstacles(), table=False
        ):
            return None
        best: _PourPlan | None = None
        for carry_z in (g.pour_z, g.over_all_z)[: 1 if g.over_all_z <= g.pour_z else 2]:  # as low as is clear
            lift = line(end_of(descend), np.r_[g.grasp[:2], carry_z], g.grasp_orientation)
            if not self._sweep_clear(lift, self._obstacles(), hang=g.hang, table=False):
                continue
            outbound: list = []  # put down and out, the same for either side: planned once, when first needed
            for direction in (1.0, -1.0):
                try:
                    plan = self._pour_leg(
                        g,
                        {**inbound, "descend": descend, "lift": lift},
                        direction,
                        carry_z,
                        min(bound_s, np.inf if best is None else best.duration_s),
                        outbound,
                    )
                except IKError:  # the carry, the tilt or the way back leaves the reach on this side
                    continue
                if plan is not None:
                    best = plan
            if best is not None:
                break
        return best

    def _pour_leg(
        self, g: _PourGeometry, motions: dict, direction: float, carry_z: float, bound_s: float, outbound: list
    ):
        """`motions` (in to the lift) continued: carry to the `direction` side of the target, tilt, back, out
        (`outbound` caches the way out from the lift). None where the carry, every tilt or the way out is not
        clear, or where the route is not faster than `bound_s`."""
        ctl, p = self.ctx.controller, self.params
        k, obstacles, axis = ctl.kinematics, self._obstacles(), np.r_[g.u, 0.0]

        def line(q, position, orientation):
            return plan_line(k, q, position, orientation, ctl.limits, p.line_speed_m_s)

        lift = motions["lift"]
        motions["carry"] = carry = self._carry(end_of(lift), g.pour_at(direction, carry_z), g.pour_orientation, g)
        if carry is None or sum(m.duration_s for m in motions.values()) >= bound_s:
            return None
        q = end_of(carry)
        if carry_z > g.pour_z:
            motions["lower"] = line(q, g.pour_at(direction, g.pour_z), g.pour_orientation)
            q = end_of(motions["lower"])
        # Tilt about the cup's centre (its mouth comes down over the target's centre); where that lowers the
        # wrist into something behind the target (or leaves the reach), about a point higher up the cup's axis.
        position = k.fk(q)[0]
        for fraction in (1.0, 0.5, 0.0):
            pivot = position - PAD_CENTRE_M * axis - np.r_[0.0, 0.0, fraction * g.centre_below]
            try:
                tilt, untilt = self._tilt_paths(q, axis, pivot, -direction * np.radians(p.pour_tilt_deg))
            except IKError:
                continue
            if self._sweep_clear(tilt, obstacles, hang=g.hang):
                motions["tilt"], motions["untilt"] = tilt, untilt
                break
        else:
            return None
        if "lower" in motions:
            motions["raise"] = _Reversed(motions["lower"])
        motions["back"] = _Reversed(carry)
        if sum(m.duration_s for m in motions.values()) >= bound_s:
            return None  # slower than a route already found before even leaving
        if not outbound:  # the cup goes down the way it came up, to stand where it stood when released
            put_down = _Reversed(lift)
            out = self._free_out(g, end_of(put_down))
            outbound.append(None if out is None else {"put_down": put_down, **out})
        if outbound[0] is None:
            return None
        motions.update(outbound[0])
        plan = _PourPlan({name: motions[name] for name in self.ROUTE if name in motions}, direction, g.centre_below)
        return plan if plan.duration_s < bound_s else None

    def _carry(self, q: np.ndarray, position: np.ndarray, orientation: np.ndarray, g: _PourGeometry):
        """The held cup from above its place to above the pour pose: a joint move where it keeps the cup within
        `carry_tilt_deg` of upright (the fastest way), else a straight line; None where neither sweeps clear."""
        ctl, obstacles = self.ctx.controller, self._obstacles()
        try:
            move = plan_joint(
                q, ctl.kinematics.ik(position, orientation, q, restarts=0), ctl.limits.scaled(self.params.speed_scale)
            )
            times = np.r_[np.arange(0.0, move.duration_s, 0.04), move.duration_s]
            tilts = [
                np.degrees(np.arccos(min(1.0, -ctl.kinematics.placement(qt).rotation[2, 0])))
                for qt in move.samples(times)[0]
            ]
            if max(tilts) <= self.carry_tilt_deg and self._sweep_clear(move, obstacles, hang=g.hang):
                return move
        except IKError:
            pass
        line = plan_line(ctl.kinematics, q, position, orientation, ctl.limits, self.params.line_speed_m_s)
        return line if self._sweep_clear(line, obstacles, hang=g.hang) else None

    def _free_in(self, g: _PourGeometry, q_grasp: np.ndarray) -> dict | None:
        """The free move to above the grasp (or higher, where that sweeps through something), straight from
        the arm or after rising from it, whichever is clear first: from the ready pose (pointing down, 15 cm
        above the table) a joint move to a low side grasp can swing the finger tips through the table."""
        ctl = self.ctx.controller
        start = ctl.reference()[0]
        for z in (g.above_z, max(g.above_z, self.ctx.transit_height)):
            q_in = ctl.kinematics.ik(np.r_[g.grasp[:2], z], g.grasp_orientation, q_grasp, restarts=0)
            for unpark in (None, g.unpark):
                approach = self._free_move(start if unpark is None else end_of(unpark), q_in)
                if approach is not None:
                    return {"approach": approach} if unpark is None else {"unpark": unpark, "approach": approach}
        return None

    def _free_out(self, g: _PourGeometry, q_down: np.ndarray) -> dict | None:
        """Straight up past the cup's sides, then the free move home (likewise, descending into the ready pose
        last where a direct move is not clear)."""
        ctl = self.ctx.controller
        ready = self.ctx.ready_q
        for z in (g.above_z, max(g.above_z, self.ctx.transit_height)):
            clear = plan_line(
                ctl.kinematics,
                q_down,
                np.r_[g.grasp[:2], z],
                g.grasp_orientation,
                ctl.limits,
                self.params.line_speed_m_s,
            )
            for raised_ready in (None, g.ready_up):
                home = self._free_move(end_of(clear), ready if raised_ready is None else end_of(raised_ready))
                if home is not None and raised_ready is None:
                    return {"clear": clear, "home": home}
                if home is not None and (park := self._free_move(end_of(raised_ready), ready)) is not None:
                    return {"clear": clear, "home": home, "park": park}
        return None

    def _raised(self, q: np.ndarray):
        """Straight up from `q` to the transit height, keeping the orientation (None if already there)."""
        ctl = self.ctx.controller
        position = ctl.kinematics.fk(q)[0]
        if position[2] >= self.ctx.transit_height - 1e-3:
            return None
        return plan_line(
            ctl.kinematics,
            q,
            np.r_[position[:2], self.ctx.transit_height],
            None,
            ctl.limits,
            self.params.line_speed_m_s,
        )

    def _free_move(self, q_from: np.ndarray, q_to: np.ndarray):
        """A joint move (at `speed_scale`) if it sweeps clear of the table, the objects and the cup; else None."""
        move = plan_joint(q_from, q_to, self.ctx.controller.limits.scaled(self.params.speed_scale))
        return move if self._sweep_clear(move, self._obstacles(with_cup=True)) else None

    def _grasp_branches(self, grasp: np.ndarray, orientation: np.ndarray) -> Iterator[np.ndarray]:
        """Distinct IK solutions of the grasp pose, found (lazily) from the postures that usually give the
        fastest routes (`SIDE_GRASP_POSTURES`), the current arm, then seeded random starts."""
        k = self.ctx.controller.kinematics
        rng = np.random.default_rng(0)  # a fixed draw: the same scene gives the same plan
        starts = itertools.chain(
            SIDE_GRASP_POSTURES,
            [self.ctx.controller.reference()[0]],
            rng.uniform(k.lower, k.upper, (self.branch_starts, 7)),
        )
        branches: list[np.ndarray] = []
        for start in starts:
            try:
                q = k.ik(grasp, orientation, np.asarray(start, dtype=float), restarts=0)
            except IKError:
                continue
            if all(np.abs(q - b).max() > 0.25 for b in branches):
                branches.append(q)
                yield q

    def _arc(self, q0: np.ndarray, axis: np.ndarray, pivot: np.ndarray, angle: float) -> np.ndarray:
        """IK waypoints (every `tilt_step_deg`, warm-started one after another) turning the gripper by `angle`
        about the world `axis` through `pivot`; `IKError` where one fails or the arm would jump."""
        k = self.ctx.controller.kinematics
        position, orientation = k.fk(q0)
        waypoints = [np.asarray(q0, dtype=float)]
        for a in np.linspace(0.0, angle, max(2, int(np.ceil(abs(angle) / np.radians(self.tilt_step_deg)))) + 1)[1:]:
            turn = Rotation.from_rotvec(axis * a)
            goal = pivot + turn.apply(position - pivot)
            q = k.ik(goal, (turn * Rotation.from_quat(orientation)).as_quat(), waypoints[-1], restarts=0)
            if np.abs(q - waypoints[-1]).max() > 0.3:
                raise IKError(
                    f"turning about {np.round(pivot, 3).tolist()} needs a joint jump at {np.degrees(a):.0f} deg",
                    0.0,
                    0.0,
                    q,
                )
            waypoints.append(q)
        return np.array(waypoints)

    def _tilt_paths(self, q0: np.ndarray, axis: np.ndarray, pivot: np.ndarray, angle: float):
        """The tilt (at `pour_speed_deg_s`, up to the wrist's URDF speed) and its reverse back upright."""
        waypoints = self._arc(q0, axis, pivot, angle)
        ctl, p = self.ctx.controller, self.params
        limits = ctl.limits
        # The joints at their full URDF speed, reached in a tenth of a second: a fast flick of the wrist is
        # possible (the arm itself moves little: the gripper circles the cup's centre a few cm away).
        velocity = np.asarray(ctl.kinematics.velocity_limits, dtype=float)
        acceleration = np.maximum(limits.acceleration, 10.0 * velocity)
        tilt = PathTrajectory(
            waypoints,
            MotionLimits(tuple(velocity), tuple(acceleration), tuple(10.0 * acceleration)),
            max_path_speed=np.radians(p.pour_speed_deg_s) / abs(angle),
        )
        untilt = PathTrajectory(
            waypoints[::-1], limits, max_path_speed=np.radians(self.untilt_speed_deg_s) / abs(angle)
        )
        return tilt, untilt

    # --- clearance -------------------------------------------------------------------------
    def _sweep_clear(
        self, trajectory, obstacles, hang: tuple[float, float] | None = None, table: bool = True, dt: float = 0.04
    ) -> bool:
        """Whether the hand, the wrist and (with `hang` = (depth, radius)) the held upright cup's bottom stay
        `sweep_margin_m` above the table (unless `table` is False: the lines at the grasp, where the wrist
        clears it by design) and above every obstacle (xy, radius, top, opening) they pass over (a point may
        go down into an obstacle's opening)."""
        times = np.r_[np.arange(0.0, trajectory.duration_s, dt), trajectory.duration_s]
        shapes = [self._arm_points(q, hang) for q in trajectory.samples(times)[0]]
        points = np.array([s[0] for shape in shapes for s in shape])
        r_xy = np.array([s[1] for shape in shapes for s in shape])
        low = points[:, 2] - np.array([s[2] for shape in shapes for s in shape]) - self.sweep_margin_m
        if table and np.any((low < self._table_z()) & (points[:, 0] + r_xy > self.ctx.table_front_x)):
            return False
        for xy, radius, top, opening in obstacles:
            distance = np.hypot(*(points[:, :2] - xy).T)
            if np.any((low < top) & (distance < radius + r_xy) & (distance + r_xy > opening)):
                return False
        return True

    def _table_z(self) -> float:
        """Height of the surface the source cup stands on."""
        return float(self.targets.object_position[2] - self.targets.object_size[2] / 2)

    def _obstacles(self, with_cup: bool = False) -> list[tuple[np.ndarray, float, float, float]]:
        """The other objects (and with `with_cup` the source cup where it stands) as upright cylinders:
        (centre xy, covering radius, top z, radius of the opening: the target container's, else 0)."""
        t = self.targets
        table_z = self._table_z()
        target_xy = np.asarray(t.goal_position, dtype=float)[:2]
        opening = 0.5 * float(t.goal_size[0]) - 0.006  # inside its walls (at most 5 mm thick)
        obstacles = []
        for o in t.obstacles:
            xy = np.asarray(o["position"], float)[:2]
            hollow = opening if np.hypot(*(xy - target_xy)) < 1e-3 else 0.0
            obstacles.append((xy, float(o["radius"]), table_z + 2 * (float(o["position"][2]) - table_z), hollow))
        if with_cup:
            cup = np.asarray(t.object_position, dtype=float)
            obstacles.append((cup[:2], 0.5 * float(t.object_size[0]), cup[2] + 0.5 * float(t.object_size[2]), 0.0))
        return obstacles

    def _arm_points(self, q: np.ndarray, hang: tuple[float, float] | None) -> list[tuple[np.ndarray, float, float]]:
        """(centre, horizontal radius, vertical half extent) of shapes covering the fingers, the wrist and the
        forearm's end (see `WRIST_BEHIND_TIP_M`); with a held upright cup, a flat disc at its bottom."""
        k = self.ctx.controller.kinematics
        placement = k.placement(q)  # also runs the forward kinematics for the joint placement below
        tip, rotation = placement.translation, placement.rotation  # columns: the gripper's x, y, z axes
        # The fingers: a flat box, as wide as the open fingers or (holding) as the cup between them.
        half_x, half_y = (
            FINGER_HALF_EXTENT_M[0],
            FINGER_HALF_EXTENT_M[1] if hang is None else min(FINGER_HALF_EXTENT_M[1], hang[1] + 0.012),
        )
        finger_z = abs(rotation[2, 0]) * half_x + abs(rotation[2, 1]) * half_y
        finger_xy = np.hypot(*rotation[:2, 0]) * half_x + np.hypot(*rotation[:2, 1]) * half_y
        points = [(tip - d * rotation[:, 2], finger_xy, finger_z) for d in FINGERS_BEHIND_TIP_M]
        points += [(tip - d * rotation[:, 2], r, r) for d, r in WRIST_BEHIND_TIP_M]
        w1 = (k.base * k.data.oMi[k.model.getJointId(f"{self.ctx.side}_w1")]).translation
        points.append((w1, W1_RADIUS_M, W1_RADIUS_M))
        if hang is not None and rotation[2, 0] < -0.95:  # an upright cup: its bottom
            depth, radius = hang
            points.append((tip - PAD_CENTRE_M * rotation[:, 2] + depth * rotation[:, 0], radius, 0.0))
        return points

    # --- motions ---------------------------------------------------------------------------
    def _grip_opening(self) -> float:
        """Gripper opening whose finger gap is `grip_squeeze_m` under the cup's width. Both fingers push with
        their full force until each is within half the squeeze of its target, so the pair holds the cup in
        the middle; closed all the way, both push to the end and the cup and fingers drift sideways together
        until one finger stops at its joint limit (and drags the cup when the hand rises after letting go)."""
        width = float(self.targets.object_size[0]) - self.grip_squeeze_m
        return float(np.clip((width - GRIPPER_GAP_CLOSED_M) / (GRIPPER_GAP_OPEN_M - GRIPPER_GAP_CLOSED_M), 0.0, 1.0))

    def _open(self) -> Iterator:
        """Open the gripper, waiting for the fingers only if they were not open already."""
        if self.ctx.robot.gripper_opening(self.ctx.side) < 0.95:
            yield from self._gripper(1.0)
        self.ctx.robot.set_gripper(self.ctx.side, 1.0)
        self._grasped = False

    def _abort(self) -> Iterator:
        """Brake; a tilted cup turns back upright about its centre (as it was tilted) and goes back to its place the
        way it came, is let go, and the arm goes home. A held cup is never carried home: the ready pose points
        the gripper down, which would turn a cup held from the side on its side and empty it."""
        self._mark("retreat")
        ctl = self.ctx.controller
        yield from ctl.stop()
        plan = self._pour_plan
        if plan is not None and self.holding:
            q = ctl.reference()[0]
            position, orientation = ctl.kinematics.fk(q)
            rotation = Rotation.from_quat(orientation)
            z_axis, x_axis = rotation.apply([0.0, 0.0, 1.0]), rotation.apply([1.0, 0.0, 0.0])
            level_y = np.array([-z_axis[1], z_axis[0], 0.0]) / max(np.hypot(z_axis[0], z_axis[1]), 1e-9)
            roll = np.arctan2(x_axis @ level_y, -x_axis[2])  # about the gripper's z; 0 when its x points down
            if abs(roll) > np.radians(5.0) and abs(z_axis[2]) < 0.3:
                pivot = position - PAD_CENTRE_M * z_axis + plan.cup_centre_below_m * x_axis
                try:
                    back = PathTrajectory(
                        self._arc(q, z_axis, pivot, -roll),
                        ctl.limits,
                        max_path_speed=np.radians(self.untilt_speed_deg_s) / abs(roll),
                    )
                except IKError:
                    yield from self._rotate(level_orientation(orientation), np.radians(45.0))
                else:
                    yield from ctl.follow(back, "untilt")
        if plan is not None and self.holding:
            way_back = ("raise", "back", "put_down")
            first = self.HOMEWARD.get(self._leg, "put_down")
            for name in way_back[way_back.index(first) :]:
                yield from self._follow(name)
            yield from self._gripper(1.0)
            for name in ("clear", "home", "park"):
                yield from self._follow(name)
            return
        yield from self._go_home(lift_m=0.08)

    def _go_home(self, lift_m: float) -> Iterator:
        """Lift (where a straight line can), then one joint move to the ready pose if it sweeps clear of the
        table and the objects; otherwise the general way home (up to the transit height, turn, joint move)."""
        ctl = self.ctx.controller
        if lift_m > 0:
            position, orientation = self.ctx.kinematics_fk()
            try:
                yield from self._line(position + [0.0, 0.0, lift_m], orientation)
            except IKError:  # planned before the first tick: nothing moved
                pass
        q, dq, ddq = ctl.reference()
        home = plan_joint(q, self.ctx.ready_q, ctl.limits.scaled(self.params.speed_scale), dq, ddq)
        # The cup is never in hand here (an abort puts it back first): it is one of the obstacles.
        if not self._sweep_clear(home, self._obstacles(with_cup=True)):
            try:
                yield from super()._go_home(lift_m=0.0)
                return
            except IKError:  # no way up from here: the joint move after all
                pass
        yield from ctl.move_joints(self.ctx.ready_q, speed_scale=self.params.speed_scale)

    def _clear_heading(
        self, cup: np.ndarray, radius: float, corridor_m: float = 0.30, half_width_m: float = 0.06
    ) -> np.ndarray:
        """Unit approach direction for the side grasp: the radial one, or the nearest that keeps the
        gripper-and-wrist corridor (`corridor_m` behind the cup, `half_width_m` wide) clear."""
        radial = self.ctx.radial(cup)
        base = np.arctan2(radial[1], radial[0])
        for turn in np.radians([0, -20, 20, -40, 40, -60, 60]):
            u = np.array([np.cos(base + turn), np.sin(base + turn)])
            clear = True
            for obstacle in self.targets.obstacles:
                d = np.asarray(obstacle["position"], float)[:2] - cup[:2]
                along = -(d @ u)  # distance behind the cup, along the approach
                across = abs(d[0] * u[1] - d[1] * u[0])
                if -radius < along < corridor_m and across < half_width_m + obstacle["radius"]:
                    clear = False
                    break
            if clear:
                return u
        return radial


PRIMITIVES: dict[str, type[Primitive]] = {
    cls.action: cls for cls in (Push, PickPlace, Pour, PutInContainer, StackTower)
}


def make_primitive(
    action: str, ctx: "ActionContext", targets: Targets, params: ActionParams | None = None
) -> Primitive:
    return PRIMITIVES[check_action(action)](ctx, targets, params)


@dataclass
class ActionContext:
    """What a primitive acts through: the world, the robot, its arm controller and rest pose."""

    world: object
    robot: object
    controller: object
    ready_q: np.ndarray
    side: str = "right"
    safe_height: float = 0.80
    """Carrying height of the gripper frame, m (table top 0.626 + clearance over the tallest object)."""
    table_z: float = 0.626
    """Height of the table top, m (the scene's)."""
    table_front_x: float = 0.44
    """x of the table's edge on the robot's side, m (the scene's; 0.44 is the nearest `SceneConfig` allows):
    in front of it the forearm may hang below the table top."""
    transit_height: float = 0.92
    """Height of free motions that turn the gripper between top-down and side grasps, m."""
    side_grasp_clearance_m: float = 0.075
    """Lowest side grasp above the object's bottom: the wrist cylinder behind the gripper clears the table."""

    def kinematics_fk(self) -> tuple[np.ndarray, np.ndarray]:
        """Gripper pose at the controller's reference configuration (where the arm is commanded to be)."""
        return self.controller.kinematics.fk(self.controller.reference()[0])

    def reachable(self, position, orientation) -> bool:
        from twin.kinematics import IKError

        try:
            self.controller.kinematics.ik(position, orientation, self.controller.reference()[0])
            return True
        except IKError:
            return False

    def radial(self, point) -> np.ndarray:
        """Unit horizontal direction from the arm's shoulder to `point`."""
        shoulder = self.world.link_pose(self.robot.name, f"{self.side}_upper_shoulder")[0]
        d = np.asarray(point, dtype=float)[:2] - shoulder[:2]
        return d / max(float(np.linalg.norm(d)), 1e-9)

    def heading_of(self, orientation) -> float:
        """Heading of the gripper's approach-orthogonal x axis projected on the table."""
        x_axis = Rotation.from_quat(orientation).apply([1.0, 0.0, 0.0])
        return float(np.arctan2(x_axis[1], x_axis[0]))

    def closest_heading(self, heading: float, reference: float | None = None) -> float:
        """A top-down grasp is symmetric under a half turn: pick the one nearest the current wrist."""
        if reference is None:
            reference = self.heading_of(self.robot.gripper_pose(self.side)[1])
        k = np.round((reference - heading) / np.pi)
        return float(heading + k * np.pi)


# --- orientation helpers -------------------------------------------------------------
def down_orientation(heading: float) -> np.ndarray:
    """Gripper z pointing down, its x axis at `heading` on the table (fingers close across it)."""
    return (Rotation.from_euler("z", heading) * Rotation.from_euler("x", np.pi)).as_quat()


def side_orientation(heading: float) -> np.ndarray:
    """Gripper z horizontal at `heading`, its x axis pointing down, fingers closing horizontally."""
    z = np.array([np.cos(heading), np.sin(heading), 0.0])
    x = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    return Rotation.from_matrix(np.column_stack([x, y, z])).as_quat()


def level_orientation(orientation) -> np.ndarray:
    """The nearest orientation with the gripper either pointing down or horizontal with x down."""
    r = Rotation.from_quat(orientation)
    z = r.apply([0.0, 0.0, 1.0])
    if z[2] < -0.5:  # roughly pointing down: keep the heading
        x = r.apply([1.0, 0.0, 0.0])
        return down_orientation(np.arctan2(x[1], x[0]))
    return side_orientation(np.arctan2(z[1], z[0]))


def rotation_angle(a, b) -> float:
    return float((Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude())


def end_of(trajectory) -> np.ndarray:
    """The joint configuration a trajectory ends at."""
    return trajectory.sample(trajectory.duration_s)[0]


def half_extent_along(size, yaw: float, direction) -> float:
    """Half the object's extent along a horizontal unit `direction`."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])
    return float(abs(local[0]) * size[0] / 2 + abs(local[1]) * size[1] / 2)
