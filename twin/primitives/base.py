"""What every primitive shares: the perceived targets' parameters, the stepwise base class, the context it acts
through, and the orientation helpers.

A primitive is advanced one physics tick at a time with `step()`; it records when each of its
phases (approach -> manipulate -> retreat) starts and ends, and `request_stop()` aborts it at
the next tick into a safe retreat (brake, level the gripper, lift, back to the ready pose).
Targets come in world coordinates, as a perception system would hand them over; the
failure engine perturbs the targets and the parameters, never the physics.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from twin.kinematics import IKError
from twin.labels import check_action
from twin.targets import Targets
from twin.trajectory import MotionLimits

PHASES = ("approach", "manipulate", "retreat")
TABLE_CLEARANCE_M = 0.006  # lowest the gripper frame (finger-tip ends) may go above a support surface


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
    push_contact_height_m: float = 0.012
    """Height of the finger tips' lower ends above the object's bottom while pushing: low, so a tall object
    slides rather than tips (a contact near its top tips it over)."""
    push_standoff_m: float = 0.04
    """Gap between the gripper and the object's face before the push starts."""
    push_speed_m_s: float = 0.08
    """Speed of the pushing stroke."""
    push_gap_m: float = 0.035
    """Gap between the finger tips while pushing (a wider finger slot may not close that far: then closed)."""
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
    pour_tilt_deg: float = 130.0
    """Final tilt of the source cup."""
    pour_onset_deg: float = 70.0
    """The cup tilts quickly up to here, short of where the content starts to flow, then slowly."""
    pour_speed_deg_s: float = 15.0
    """Tilting speed while the content flows (too fast -> it leaves at once and splashes out); the wrist's URDF
    speed limit caps it."""
    pour_hold_s: float = 0.8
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
        self._backoff_m: float | None = None
        self.grip_position: np.ndarray | None = None
        """Where the gripper was (forward kinematics) when the manipulation began: the fingers closing, a push
        stroke starting; None before. What a corrective retry compares with where the object is seen."""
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

    def request_stop(self, backoff_m: float | None = None) -> None:
        """Abort at the next tick into a safe retreat; `backoff_m`: a reflex's stop, which brakes on the emergency
        limits and first backs the gripper off this far against the way it was moving."""
        if not self._stop_requested:
            self._backoff_m = backoff_m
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
        yield from self._halt()
        position, orientation = self.ctx.kinematics_fk()
        level = level_orientation(orientation)
        if rotation_angle(orientation, level) > np.radians(5):
            yield from self._rotate(level, np.radians(45.0))
        yield from self._go_home(lift_m=0.08)

    def _halt(self) -> Iterator:
        """Brake to rest: within the controller's limits, or for a reflex on the emergency limits, then back off."""
        ctl = self.ctx.controller
        if self._backoff_m is None:
            yield from ctl.stop()
            return
        q, dq, _ = ctl.reference()
        here = ctl.kinematics.fk(q)[0]
        heading = ctl.kinematics.fk(q + 0.01 * dq)[0] - here  # where the gripper was going, 10 ms on
        yield from ctl.stop(MotionLimits.emergency(ctl.kinematics.velocity_limits), settle=False)
        norm = float(np.linalg.norm(heading))
        if norm > 1e-6 and self._backoff_m > 0:
            position, orientation = self.ctx.kinematics_fk()
            try:
                yield from self._line(position - self._backoff_m * heading / norm, orientation, speed=0.05)
            except IKError:  # no way back along the line: stay where the stop left the arm
                pass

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
        if phase == "manipulate":
            self.grip_position = self.ctx.kinematics_fk()[0].copy()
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
