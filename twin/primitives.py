"""The five tabletop actions of the paper as stepwise, interruptible state machines.

A primitive is advanced one physics tick at a time with `step()`; it records when each of its
phases (approach -> manipulate -> retreat) starts and ends, and `request_stop()` aborts it at
the next tick into a safe retreat (brake, level the gripper, lift, back to the ready pose).
Targets come in world coordinates, as a perception system would hand them over; the
failure engine perturbs the targets and the parameters, never the physics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from twin.labels import check_action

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
    """Grasp point offset from the perceived centre (x, y), m (a misaligned grasp)."""
    grasp_yaw_offset_rad: float = 0.0
    """Gripper heading error at the grasp."""
    gripper_settle_s: float = 0.45
    """Time given to the fingers to close or open."""
    lift_height_m: float = 0.12
    """Clearance above the table (and the tallest object) while carrying."""
    push_contact_fraction: float = 0.3
    """Height of the push contact as a fraction of the object's height (high -> it tips over)."""
    push_standoff_m: float = 0.04
    """Gap between the gripper and the object's face before the push starts."""
    push_speed_m_s: float = 0.08
    """Speed of the pushing stroke."""
    release_height_m: float = 0.008
    """Height of the held object's bottom above the surface it is put on when released."""
    release_offset_m: tuple[float, float] = (0.0, 0.0)
    """Release point offset from the perceived goal centre (x, y), m."""
    pour_height_m: float = 0.05
    """Height of the source cup's bottom above the target container's rim while pouring."""
    pour_offset_m: float = 0.0
    """Extra lateral offset of the pour from the target centre (an alignment error)."""
    pour_tilt_deg: float = 125.0
    """Final tilt of the source cup."""
    pour_speed_deg_s: float = 70.0
    """Tilting speed (too fast -> content splashes out)."""
    pour_hold_s: float = 1.6
    """Time the cup is held tilted."""


class Primitive:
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
    def script(self) -> Iterator:
        raise NotImplementedError  # abstractmethod: each action writes its own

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
            np.asarray(position, dtype=float), orientation, speed_m_s=speed or self.params.line_speed_m_s)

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
            np.asarray(position, dtype=float), orientation, speed_scale=self.params.speed_scale)

    def _gripper(self, opening: float) -> Iterator:
        self.ctx.robot.set_gripper(self.ctx.side, opening)
        self._grasped = opening < 0.5
        yield from self.ctx.controller.hold(self.params.gripper_settle_s)

    def _grasp_pose(self, position, size, yaw) -> tuple[np.ndarray, np.ndarray]:
        """Top-down grasp across the object's narrower horizontal side."""
        p = self.params
        grasp = np.asarray(position, dtype=float).copy()
        grasp[:2] += p.grasp_offset_m
        top = grasp[2] + size[2] / 2
        bottom = grasp[2] - size[2] / 2
        grasp[2] = max(top - p.grasp_depth_m, bottom + TABLE_CLEARANCE_M)
        heading = yaw + (np.pi / 2 if size[0] <= size[1] else 0.0) + p.grasp_yaw_offset_rad
        return grasp, down_orientation(self.ctx.closest_heading(heading))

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
        yield from self._line([grasp[0], grasp[1], self.ctx.safe_height], orientation)
        return grasp, orientation

    def _carry_and_release(self, grasp, orientation, obj_bottom_z, obj_yaw, dest_xy, dest_yaw, surface_z) -> Iterator:
        """Carry a held object above `dest_xy`, lower its bottom to `surface_z` + release height, open."""
        p = self.params
        held_below = grasp[2] - obj_bottom_z  # the gripper frame sits this far above the object's bottom
        turn = dest_yaw - obj_yaw
        heading = self.ctx.heading_of(orientation) + turn
        place_q = down_orientation(self.ctx.closest_heading(heading, reference=self.ctx.heading_of(orientation)))
        dest = np.array([dest_xy[0] + p.release_offset_m[0], dest_xy[1] + p.release_offset_m[1], 0.0])
        dest[2] = surface_z + p.release_height_m + held_below
        yield from self._move([dest[0], dest[1], max(self.ctx.safe_height, dest[2] + p.approach_height_m)], place_q)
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
        self.ctx.robot.set_gripper(self.ctx.side, 0.0)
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
            grasp, orientation, table_z, t.object_yaw, t.goal_position[:2], t.goal_yaw, table_z)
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
        _, place_q = yield from self._carry_and_release(
            grasp, orientation, bottom_z, t.object_yaw, t.goal_position[:2], t.object_yaw, rim_z + 0.015)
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
            position, size, yaw = (np.asarray(block["position"], float), np.asarray(block["size"], float),
                                   float(block["yaw"]))
            grasp, orientation = yield from self._pick(position, size, yaw, first=i == 0)
            _, place_q = yield from self._carry_and_release(
                grasp, orientation, position[2] - size[2] / 2, yaw, t.goal_position[:2], t.goal_yaw, top_z)
            top_z += size[2]
            if i + 1 < len(blocks):
                up = self.ctx.robot.gripper_pose(self.ctx.side)[0] + [0, 0, self.params.approach_height_m]
                yield from self._line(up, place_q)
        yield from self._retreat()


class Pour(Primitive):
    """Task: grasp the source cup from the side, tilt it over the target container, put it back.

    The gripper holds the cup from behind (approach along the robot's forward axis), the wrist's
    roll about the approach axis tilts the cup sideways so its mouth turns towards the target.
    """

    action = "pour"

    def script(self) -> Iterator:
        t, p = self.targets, self.params
        cup = np.asarray(t.object_position, dtype=float)
        target = np.asarray(t.goal_position, dtype=float)
        radius, height = t.object_size[0] / 2, t.object_size[2]
        bottom = cup[2] - height / 2
        # High enough on the cup that the wrist (a 6 cm radius cylinder behind the gripper) clears the table.
        grasp_z = min(max(bottom + 0.55 * height, bottom + self.ctx.side_grasp_clearance_m), bottom + height - 0.01)
        # Approach along the line from the shoulder (the arm's most comfortable side grasp), turned as
        # little as needed for the wrist's corridor to clear the other objects.
        toward = self._clear_heading(cup, radius)
        side_q = side_orientation(np.arctan2(toward[1], toward[0]))
        grasp = np.r_[cup[:2] + toward * PAD_CENTRE_M + p.grasp_offset_m, grasp_z]  # pads on the cup's axis
        pre = np.r_[grasp[:2] - toward * (radius + PAD_CENTRE_M + 0.06), grasp_z]
        self._mark("approach")
        yield from self._gripper(1.0)
        yield from self._transit(pre, side_q)
        yield from self._line(grasp, side_q)
        self._mark("manipulate")
        yield from self._gripper(0.0)
        # Pour pose: beside the target, the cup's bottom `pour_height_m` above its rim. The wrist roll w2
        # turns about the approach axis, so rolling it tilts the cup sideways and swings its mouth over the
        # target; the roll direction is whichever the joint limit leaves room for.
        u = self.ctx.radial(target)
        v = np.array([-u[1], u[0]])  # the gripper's y axis: a roll of -a turns the mouth towards +v
        pour_q = side_orientation(np.arctan2(u[1], u[0]))
        rim = t.goal_position[2] + t.goal_size[2]
        tilt = np.radians(p.pour_tilt_deg)

        def pour_pose(direction: float) -> np.ndarray:
            centre = target[:2] - direction * v * (radius + 0.01 + p.pour_offset_m)
            return np.r_[centre + u * PAD_CENTRE_M, rim + p.pour_height_m + (grasp_z - bottom)]

        ctl = self.ctx.controller
        w2 = ctl.kinematics.ik(pour_pose(1.0), pour_q, ctl.reference()[0])[6]
        direction = 1.0 if w2 - tilt >= ctl.kinematics.lower[6] else -1.0
        yield from self._transit(pour_pose(direction), pour_q)
        upright = ctl.reference()[0]
        tilted = upright.copy()
        tilted[6] -= direction * tilt
        roll_speed = ctl.limits.velocity[6]
        yield from ctl.move_joints(tilted, speed_scale=min(1.0, np.radians(p.pour_speed_deg_s) / roll_speed))
        yield from ctl.hold(p.pour_hold_s)
        yield from ctl.move_joints(upright, speed_scale=min(1.0, np.radians(60.0) / roll_speed))
        # Put the cup back where it was.
        yield from self._transit(grasp + [0, 0, 0.004], side_q)
        yield from self._gripper(1.0)
        self._mark("retreat")
        yield from self._line(pre, side_q)
        yield from self._retreat()


    def _clear_heading(self, cup: np.ndarray, radius: float, corridor_m: float = 0.30,
                       half_width_m: float = 0.06) -> np.ndarray:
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
    cls.action: cls for cls in (Push, PickPlace, Pour, PutInContainer, StackTower)}


def make_primitive(action: str, ctx: "ActionContext", targets: Targets, params: ActionParams | None = None) -> Primitive:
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
    transit_height: float = 0.92
    """Height of free motions that turn the gripper between top-down and side grasps, m."""
    side_grasp_clearance_m: float = 0.075
    """Lowest side grasp above the object's bottom: the wrist cylinder behind the gripper clears the table."""

    def kinematics_fk(self) -> tuple[np.ndarray, np.ndarray]:
        """Gripper pose at the controller's reference configuration (where the arm is commanded to be)."""
        return self.controller.kinematics.fk(self.controller.reference()[0])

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


def half_extent_along(size, yaw: float, direction) -> float:
    """Half the object's extent along a horizontal unit `direction`."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])
    return float(abs(local[0]) * size[0] / 2 + abs(local[1]) * size[1] / 2)
