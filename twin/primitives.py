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

from twin.kinematics import IKError
from twin.labels import check_action
from twin.motion import MotionLimits, plan_joint, plan_line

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
        top = grasp[2] + size[2] / 2
        bottom = grasp[2] - size[2] / 2
        grasp[2] = max(top - p.grasp_depth_m, bottom + TABLE_CLEARANCE_M)
        heading = self.ctx.closest_heading(yaw + (np.pi / 2 if size[0] <= size[1] else 0.0) + p.grasp_yaw_offset_rad)
        along, across = p.grasp_offset_m  # gripper x, jaw axis (gripper y of a top-down grasp)
        grasp[:2] += along * np.array([np.cos(heading), np.sin(heading)]) + across * np.array([np.sin(heading), -np.cos(heading)])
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

    def _carry_and_release(self, grasp, orientation, obj_bottom_z, obj_yaw, dest_xy, dest_yaw, surface_z) -> Iterator:
        """Carry a held object above `dest_xy`, lower its bottom to `surface_z` + release height, open."""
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
            yield from self._line([dest[0], dest[1], max(self._carry_z(held_below), dest[2] + 0.02)], place_q)
        if p.release_tilt_deg:  # about the jaw axis, to whichever side the wrist can reach
            upright_q = place_q
            for sign in (1.0, -1.0):
                place_q = (Rotation.from_quat(upright_q) * Rotation.from_euler("y", sign * p.release_tilt_deg, degrees=True)).as_quat()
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


@dataclass
class _PourPlan:
    """The poses of one pour and the arm configuration (IK branch) it starts from."""

    grasp: np.ndarray
    """Gripper frame at the grasp (pads on the cup's axis)."""
    grasp_orientation: np.ndarray
    """Side-grasp orientation at the cup."""
    above: np.ndarray
    """Above the grasp, the open fingers clear of the cup's rim: where the free approach move ends."""
    lift: np.ndarray
    """Above the grasp at the carrying height."""
    carry: np.ndarray
    """Above the pour pose at the carrying height (the same as `pour` unless something stands in the way)."""
    pour: np.ndarray
    """Gripper frame while pouring: the cup's bottom `pour_height_m` above the target's rim, beside its centre."""
    pour_orientation: np.ndarray
    """Side orientation pointing away from the shoulder over the target."""
    direction: float
    """+1: the wrist roll w2 turns down to tilt the cup, -1: up (whichever its limits leave room for)."""
    hang: tuple[float, float]
    """(depth below the gripper frame, radius) of the held cup's bottom."""
    q_above: np.ndarray
    """Arm configuration at `above`: the branch every straight line of the pour continues from."""
    duration_s: float
    """Planned duration of the approach, lift and carry (what the branch was chosen by)."""


class Pour(Primitive):
    """Task: grasp the source cup from the side, tilt it over the target container, put it back.

    The fingers come straight down past the cup's sides and close on it from behind (the
    gripper points away from the shoulder); the cup is lifted, carried upright in straight
    lines to beside the target, and the wrist's roll w2 (about the approach axis) tilts it
    sideways so its mouth turns over the target. Before moving, the primitive picks the IK
    branch (a 7-DOF arm reaches a side grasp in many postures) whose lines are fast, whose
    free approach move sweeps clear of the table and the objects, and whose wrist roll has
    room for the tilt: near-singular postures turn a few cm of line into 10+ s of motion.
    """

    action = "pour"
    above_rim_m = 0.045
    """The gripper frame stops this far above the cup's rim before coming down (fingers 1 cm below it)."""
    lip_gap_m = 0.01
    """Horizontal gap between the source cup's wall and the target's centre at the pour pose."""
    sweep_margin_m = 0.01
    """Clearance the arm's free moves and the carried cup keep from the table and the objects' tops."""
    branch_starts = 24
    """Seeded random IK starts for the grasp (plus the ready pose): the branches the plan chooses from."""
    _pour_plan: _PourPlan | None = None

    def script(self) -> Iterator:
        p, ctl = self.params, self.ctx.controller
        plan = self._pour_plan = self._plan()
        self._mark("approach")
        yield from self._open()
        yield from ctl.move_joints(plan.q_above, speed_scale=p.speed_scale)
        yield from self._line(plan.grasp, plan.grasp_orientation)
        self._mark("manipulate")
        yield from self._gripper(0.0)
        yield from self._line(plan.lift, plan.grasp_orientation)
        yield from self._line(plan.carry, plan.pour_orientation)
        if plan.carry[2] > plan.pour[2]:
            yield from self._line(plan.pour, plan.pour_orientation)
        upright = ctl.reference()[0]
        tilted = upright.copy()
        tilted[6] -= plan.direction * np.radians(p.pour_tilt_deg)
        yield from ctl.follow(plan_joint(upright, tilted, self._tilt_limits()), "tilt")
        yield from ctl.hold(p.pour_hold_s)
        yield from ctl.move_joints(upright)  # back upright at the wrist's usual speed: the cup is empty
        # Put the cup back where it was, along the way it came.
        if plan.carry[2] > plan.pour[2]:
            yield from self._line(plan.carry, plan.pour_orientation)
        yield from self._line(plan.lift, plan.grasp_orientation)
        yield from self._line(plan.grasp + [0, 0, p.release_height_m], plan.grasp_orientation)
        yield from self._gripper(1.0)
        self._mark("retreat")
        yield from self._line(plan.above, plan.grasp_orientation)  # straight up past the cup's sides
        yield from self._go_home(lift_m=0.0)

    # --- planning ------------------------------------------------------------------------
    def _plan(self) -> _PourPlan:
        """The pour's poses, and the fastest IK branch whose motions all pass (see the class doc)."""
        t, p, ctl = self.targets, self.params, self.ctx.controller
        cup = np.asarray(t.object_position, dtype=float)
        target = np.asarray(t.goal_position, dtype=float)
        radius, height = t.object_size[0] / 2, t.object_size[2]
        bottom = cup[2] - height / 2
        # High enough on the cup that the wrist (a 6 cm radius cylinder behind the gripper) clears the table.
        grasp_z = min(max(bottom + 0.55 * height, bottom + self.ctx.side_grasp_clearance_m), bottom + height - 0.01)
        hang = grasp_z - bottom  # the held cup's bottom hangs this far below the gripper frame
        # Side grasp along the line from the shoulder (the arm's most comfortable one), turned as little as
        # needed for the wrist to clear the other objects.
        toward = self._clear_heading(cup, radius)
        grasp_orientation = side_orientation(np.arctan2(toward[1], toward[0]))
        grasp = np.r_[cup[:2] + toward * PAD_CENTRE_M + p.grasp_offset_m, grasp_z]  # pads on the cup's axis
        above = np.r_[grasp[:2], bottom + height + self.above_rim_m]
        # Pour pose: beside the target, the cup's axis `radius + lip_gap_m (+ pour_offset_m)` off its centre, so
        # that tilted by the wrist roll (about the approach axis u) the cup's lip comes over the centre.
        u = self.ctx.radial(target)
        v = np.array([-u[1], u[0]])  # the gripper's y axis: a roll of -a turns the mouth towards +v
        pour_orientation = side_orientation(np.arctan2(u[1], u[0]))
        rim = target[2] + t.goal_size[2]
        pour_z = max(rim + p.pour_height_m, bottom) + hang

        def pour_at(direction: float, z: float) -> np.ndarray:
            centre = target[:2] - direction * v * (radius + self.lip_gap_m + p.pour_offset_m)
            return np.r_[centre + u * PAD_CENTRE_M, z]

        obstacles = self._obstacles()
        cup_obstacle = (cup[:2], radius, bottom + height)
        tallest = max([top for _, _, top in obstacles] + [rim])
        heights = [pour_z] + ([tallest + self.sweep_margin_m + hang] if tallest + self.sweep_margin_m + hang > pour_z else [])
        k, limits, speed = ctl.kinematics, ctl.limits, p.line_speed_m_s
        tilt = np.radians(p.pour_tilt_deg)

        def fit(q_grasp: np.ndarray) -> _PourPlan | None:
            """This branch's plan; None where a free move is not clear or the wrist roll has no room to tilt."""
            up = plan_line(k, q_grasp, above, grasp_orientation, limits, speed)
            approach = plan_joint(ctl.reference()[0], up.spline(1.0), limits.scaled(p.speed_scale))
            if not self._sweep_clear(approach, obstacles + [cup_obstacle], hang=None):
                return None
            for z in heights:  # the lowest carrying height that works
                lift = plan_line(k, q_grasp, np.r_[grasp[:2], z], grasp_orientation, limits, speed)
                options = []
                for direction in (1.0, -1.0):
                    carry = plan_line(k, lift.spline(1.0), pour_at(direction, z), pour_orientation, limits, speed)
                    if not self._sweep_clear(carry, obstacles, hang=(hang, radius)):
                        continue
                    drop = plan_line(k, carry.spline(1.0), pour_at(direction, pour_z), pour_orientation, limits, speed)
                    w2 = drop.spline(1.0)[6]
                    if (w2 - k.lower[6] if direction > 0 else k.upper[6] - w2) < tilt:
                        continue
                    options.append(_PourPlan(
                        grasp, grasp_orientation, above, np.r_[grasp[:2], z], pour_at(direction, z),
                        pour_at(direction, pour_z), pour_orientation, direction, (hang, radius), up.spline(1.0),
                        sum(m.duration_s for m in (approach, up, lift, carry, drop))))
                if options:
                    return min(options, key=lambda o: o.duration_s)
            return None

        plans = []
        for q_grasp in self._grasp_branches(grasp, grasp_orientation):
            try:
                plan = fit(q_grasp)
            except IKError:  # a line of this branch leaves the reach (or would jump)
                continue
            if plan is not None:
                plans.append(plan)
        if not plans:
            raise IKError(f"pour: no arm posture reaches the side grasp at {np.round(grasp, 3).tolist()} and the pour "
                          f"pose beside {np.round(target, 3).tolist()} with room for a {p.pour_tilt_deg:.0f} deg tilt "
                          f"and free moves clear of the objects", np.inf, np.inf, ctl.reference()[0])
        return min(plans, key=lambda o: o.duration_s)

    def _grasp_branches(self, grasp: np.ndarray, orientation: np.ndarray) -> list[np.ndarray]:
        """Distinct IK solutions of the grasp pose: from the current arm and from seeded random starts."""
        k = self.ctx.controller.kinematics
        rng = np.random.default_rng(0)  # a fixed draw: the same scene gives the same plan
        starts = [self.ctx.controller.reference()[0]] + list(rng.uniform(k.lower, k.upper, (self.branch_starts, 7)))
        branches: list[np.ndarray] = []
        for start in starts:
            try:
                q = k.ik(grasp, orientation, start, restarts=0)
            except IKError:
                continue
            if all(np.abs(q - b).max() > 0.25 for b in branches):
                branches.append(q)
        return branches

    def _sweep_clear(self, trajectory, obstacles, hang: tuple[float, float] | None, dt: float = 0.04) -> bool:
        """Whether the wrist, the hand and (with `hang` = (depth, radius)) the held cup's bottom stay
        `sweep_margin_m` above the table and above every obstacle (xy, radius, top) they pass over."""
        table_z = self._table_z()
        times = np.r_[np.arange(0.0, trajectory.duration_s, dt), trajectory.duration_s]
        for q in trajectory.samples(times)[0]:
            for point, r_xy, r_z in self._arm_points(q, hang):
                low = point[2] - r_z - self.sweep_margin_m
                if low < table_z:
                    return False
                for xy, radius, top in obstacles:
                    if low < top and np.hypot(*(point[:2] - xy)) < radius + r_xy:
                        return False
        return True

    def _table_z(self) -> float:
        """Height of the surface the source cup stands on."""
        return float(self.targets.object_position[2] - self.targets.object_size[2] / 2)

    def _obstacles(self) -> list[tuple[np.ndarray, float, float]]:
        """The other objects as upright cylinders (centre xy, covering radius, top z)."""
        table_z = self._table_z()
        return [(np.asarray(o["position"], float)[:2], float(o["radius"]), table_z + 2 * (float(o["position"][2]) - table_z))
                for o in self.targets.obstacles]

    def _arm_points(self, q: np.ndarray, hang: tuple[float, float] | None) -> list[tuple[np.ndarray, float, float]]:
        """Spheres (centre, horizontal radius, vertical radius) covering the forearm's end, the wrist and the
        hand down to the finger tips; with a held cup, a flat disc at its bottom."""
        k = self.ctx.controller.kinematics
        placement = k.placement(q)  # also runs the forward kinematics for the joint placements below
        joints = [(k.base * k.data.oMi[k.model.getJointId(f"{self.ctx.side}_{name}")]).translation for name in ("w1", "w2")]
        tip = placement.translation
        points = [(joints[0], 0.07, 0.07), (joints[1], 0.06, 0.06)]
        points += [(joints[1] + f * (tip - joints[1]), 0.05, 0.05) for f in (1 / 3, 2 / 3)]
        points.append((tip, 0.025, 0.025))
        if hang is not None:
            depth, radius = hang
            rotation = placement.rotation  # columns: the gripper's x (down in a side grasp), y, z axes
            bottom = tip - PAD_CENTRE_M * rotation[:, 2] + depth * rotation[:, 0]
            points.append((bottom, radius, 0.0))
        return points

    def _tilt_limits(self) -> MotionLimits:
        """The controller's limits with the wrist roll at `pour_speed_deg_s` (up to its URDF limit), reached in 0.25 s."""
        ctl = self.ctx.controller
        velocity, acceleration, jerk = (np.array(x, dtype=float) for x in (ctl.limits.velocity, ctl.limits.acceleration,
                                                                           ctl.limits.jerk))
        velocity[6] = min(np.radians(self.params.pour_speed_deg_s), ctl.kinematics.velocity_limits[6])
        acceleration[6] = max(acceleration[6], 4.0 * velocity[6])
        jerk[6] = max(jerk[6], 4.0 * acceleration[6])
        return MotionLimits(tuple(velocity), tuple(acceleration), tuple(jerk))

    # --- motions ---------------------------------------------------------------------------
    def _open(self) -> Iterator:
        """Open the gripper, waiting for the fingers only if they were not open already."""
        if self.ctx.robot.gripper_opening(self.ctx.side) < 0.95:
            yield from self._gripper(1.0)
        self.ctx.robot.set_gripper(self.ctx.side, 1.0)
        self._grasped = False

    def _go_home(self, lift_m: float) -> Iterator:
        """Lift, then one joint move to the ready pose if it sweeps clear of the table and the objects;
        otherwise the general way home (up to the transit height, turn to point down, joint move)."""
        ctl = self.ctx.controller
        if lift_m > 0:
            position, orientation = self.ctx.kinematics_fk()
            yield from self._line(position + [0.0, 0.0, lift_m], orientation)
        q, dq, ddq = ctl.reference()
        home = plan_joint(q, self.ctx.ready_q, ctl.limits.scaled(self.params.speed_scale), dq, ddq)
        t, plan = self.targets, self._pour_plan
        obstacles = self._obstacles()
        if self.holding and plan is not None:  # an aborted pour carries the cup home
            clear = self._sweep_clear(home, obstacles, hang=plan.hang)
        else:  # the cup stands where it was put back (or was never taken)
            cup = np.asarray(t.object_position, dtype=float)
            clear = self._sweep_clear(home, obstacles + [(cup[:2], t.object_size[0] / 2, cup[2] + t.object_size[2] / 2)],
                                      hang=None)
        if clear:
            yield from ctl.move_joints(self.ctx.ready_q, speed_scale=self.params.speed_scale)
        else:
            yield from super()._go_home(lift_m=0.0)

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
    table_z: float = 0.626
    """Height of the table top, m (the scene's)."""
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


def half_extent_along(size, yaw: float, direction) -> float:
    """Half the object's extent along a horizontal unit `direction`."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])
    return float(abs(local[0]) * size[0] / 2 + abs(local[1]) * size[1] / 2)
