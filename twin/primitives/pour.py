"""Pour: a side grasp of the source cup, a tilt over the target container, and the cup put back, along a route
planned through the grasp's IK branches with the arm's sweep kept clear of the table and the objects."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from twin.kinematics import IKError
from twin.primitives.base import Primitive, end_of, level_orientation, side_orientation
from twin.primitives.pour_plan import PourGeometry, PourPlan
from twin.robot import PAD_CENTRE_M, finger_reach_m
from twin.sweep import ArmSweep, support_z, upright_obstacles
from twin.trajectory import MotionLimits, PathTrajectory, Reversed, plan_joint, plan_line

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
        "flow",
        "untilt",
        "raise",
        "back",
        "put_down",
        "clear",
        "home",
        "park",
    )
    """The planned motions in order; the gripper closes after `descend`, the cup tilts quickly to near the flow
    onset (`tilt`), slowly while the content flows (`flow`) and is held there, the gripper opens after
    `put_down`."""
    JOINT_MOVES = ("approach", "tilt", "flow", "untilt", "home", "park")
    """Motions that are not straight lines (replanned as joint moves if the arm is not where the plan left it)."""
    above_rim_m = 0.045
    """The gripper frame stops this far above the cup's rim before coming down (fingers 1 cm below it)."""
    aim_tilt_deg = 100.0
    """The stream is aimed as it leaves the lip at this tilt: the middle of a nominal pour's flow."""
    stream_throw_m = 0.03
    """How far beyond the tilted cup's lip the content crosses the target's rim (it slides out and falls):
    measured 2.8-3.4 cm in nominal pours (seeds 0-5)."""
    sweep_margin_m = 0.01
    """Clearance the arm's free moves, the carried cup and the tilt keep from the table and the objects' tops."""
    branch_starts = 40
    """Seeded random IK starts for the grasp (plus the current arm): the branches the plan chooses from."""
    grip_squeeze_m = 0.008
    """The fingers close to this much under the cup's width (see `_grip_opening`): at 4 mm they stop at the cup's
    walls with no force left, at 8 mm they press it with ~14 N each; at 10 mm and more (~20-30 N) the squeezed
    cup let grains through its walls (docs/experiments.md)."""
    carry_tilt_deg = 10.0
    """The held cup may lean this far from upright while carried by a joint move (the content stays in)."""
    tilt_step_deg = 6.0
    """Spacing of the IK waypoints of the tilt."""
    quick_tilt_speed_deg_s = 115.0
    """Speed of the quick turns: up to near the flow onset, and the emptied cup back upright."""
    _pour_plan: PourPlan | None = None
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
        for name in ("lift", "carry", "lower", "tilt", "flow"):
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
        "flow": "raise",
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
    def _plan(self) -> PourPlan:
        """The first clean route (no line slowed by a near-singular posture) through the grasp's IK branches,
        in the order `_grasp_branches` finds them, else the fastest route found (see the class doc)."""
        g = self._geometry()
        best: PourPlan | None = None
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

    def _clean(self, plan: PourPlan) -> bool:
        """No line or tilt of `plan` is slowed down by a near-singular posture: each takes at most 1.5x its
        length (angle) at its speed, plus 1 s of ramps."""
        k, p = self.ctx.controller.kinematics, self.params
        angle, onset = np.radians(p.pour_tilt_deg), np.radians(min(p.pour_onset_deg, p.pour_tilt_deg))
        quick = np.radians(self.quick_tilt_speed_deg_s)
        nominal = {
            "tilt": onset / quick,
            "flow": (angle - onset) / min(np.radians(p.pour_speed_deg_s), k.velocity_limits[6]),
            "untilt": angle / quick,
        }
        for name, motion in plan.motions.items():
            line = motion.trajectory if isinstance(motion, Reversed) else motion
            if isinstance(line, PathTrajectory):
                length = np.linalg.norm(k.fk(end_of(line))[0] - k.fk(line.sample(0.0)[0])[0])
                if line.duration_s > 1.5 * nominal.get(name, length / p.line_speed_m_s) + 1.0:
                    return False
        return True

    def _geometry(self) -> PourGeometry:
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
        aim = np.radians(self.aim_tilt_deg)
        lip_reach = 0.5 * height * np.sin(aim) + radius * np.cos(aim)
        u = self.ctx.radial(target)
        rim = target[2] + t.goal_size[2]
        hang = grasp_z - bottom
        tallest = max([top for _, _, top, _ in upright_obstacles(self.targets)] + [rim])
        return PourGeometry(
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

    def _route(self, g: PourGeometry, q_grasp: np.ndarray, bound_s: float) -> PourPlan | None:
        """The fastest route through one grasp branch, if it beats `bound_s`; None where no free move in or
        out, carry or tilt sweeps clear. Every motion is planned from where the previous one ends."""
        ctl, p = self.ctx.controller, self.params

        def line(q, position, orientation):
            return plan_line(ctl.kinematics, q, position, orientation, ctl.limits, p.line_speed_m_s)

        inbound = self._free_in(g, q_grasp)
        if inbound is None:
            return None
        descend = line(end_of(inbound["approach"]), g.grasp, g.grasp_orientation)
        if sum(m.duration_s for m in inbound.values()) + descend.duration_s >= bound_s or not self._sweep.clear(
            descend, upright_obstacles(self.targets), table=False
        ):
            return None
        best: PourPlan | None = None
        for carry_z in (g.pour_z, g.over_all_z)[: 1 if g.over_all_z <= g.pour_z else 2]:  # as low as is clear
            lift = line(end_of(descend), np.r_[g.grasp[:2], carry_z], g.grasp_orientation)
            if not self._sweep.clear(lift, upright_obstacles(self.targets), hang=g.hang, table=False):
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
        self, g: PourGeometry, motions: dict, direction: float, carry_z: float, bound_s: float, outbound: list
    ):
        """`motions` (in to the lift) continued: carry to the `direction` side of the target, tilt, back, out
        (`outbound` caches the way out from the lift). None where the carry, every tilt or the way out is not
        clear, or where the route is not faster than `bound_s`."""
        ctl, p = self.ctx.controller, self.params
        k, obstacles, axis = ctl.kinematics, upright_obstacles(self.targets), np.r_[g.u, 0.0]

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
                tilt, flow, untilt = self._tilt_paths(q, axis, pivot, -direction * np.radians(p.pour_tilt_deg))
            except IKError:
                continue
            if self._sweep.clear(tilt, obstacles, hang=g.hang) and self._sweep.clear(flow, obstacles, hang=g.hang):
                motions["tilt"], motions["flow"], motions["untilt"] = tilt, flow, untilt
                break
        else:
            return None
        if "lower" in motions:
            motions["raise"] = Reversed(motions["lower"])
        motions["back"] = Reversed(carry)
        if sum(m.duration_s for m in motions.values()) >= bound_s:
            return None  # slower than a route already found before even leaving
        if not outbound:  # the cup goes down the way it came up, to stand where it stood when released
            put_down = Reversed(lift)
            out = self._free_out(g, end_of(put_down))
            outbound.append(None if out is None else {"put_down": put_down, **out})
        if outbound[0] is None:
            return None
        motions.update(outbound[0])
        plan = PourPlan({name: motions[name] for name in self.ROUTE if name in motions}, direction, g.centre_below)
        return plan if plan.duration_s < bound_s else None

    def _carry(self, q: np.ndarray, position: np.ndarray, orientation: np.ndarray, g: PourGeometry):
        """The held cup from above its place to above the pour pose: a joint move where it keeps the cup within
        `carry_tilt_deg` of upright (the fastest way), else a straight line; None where neither sweeps clear."""
        ctl, obstacles = self.ctx.controller, upright_obstacles(self.targets)
        try:
            move = plan_joint(
                q, ctl.kinematics.ik(position, orientation, q, restarts=0), ctl.limits.scaled(self.params.speed_scale)
            )
            times = np.r_[np.arange(0.0, move.duration_s, 0.04), move.duration_s]
            tilts = [
                np.degrees(np.arccos(min(1.0, -ctl.kinematics.placement(qt).rotation[2, 0])))
                for qt in move.samples(times)[0]
            ]
            if max(tilts) <= self.carry_tilt_deg and self._sweep.clear(move, obstacles, hang=g.hang):
                return move
        except IKError:
            pass
        line = plan_line(ctl.kinematics, q, position, orientation, ctl.limits, self.params.line_speed_m_s)
        return line if self._sweep.clear(line, obstacles, hang=g.hang) else None

    def _free_in(self, g: PourGeometry, q_grasp: np.ndarray) -> dict | None:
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

    def _free_out(self, g: PourGeometry, q_down: np.ndarray) -> dict | None:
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
        return move if self._sweep.clear(move, upright_obstacles(self.targets, with_cup=True)) else None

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
        """The pour's nominal profile: a quick tilt to near the flow onset (`pour_onset_deg`), a slow one while
        the content flows (`pour_speed_deg_s`), both on the emergency limits (the arm itself moves little: the
        gripper circles the cup's centre a few cm away); and the way back upright, at the controller's limits."""
        waypoints = self._arc(q0, axis, pivot, angle)
        ctl, p = self.ctx.controller, self.params
        step = abs(angle) / (len(waypoints) - 1)
        split = int(np.clip(round(np.radians(p.pour_onset_deg) / step), 1, len(waypoints) - 2))
        emergency = MotionLimits.emergency(ctl.kinematics.velocity_limits)
        quick = np.radians(self.quick_tilt_speed_deg_s)
        tilt = PathTrajectory(waypoints[: split + 1], emergency, max_path_speed=quick / (split * step))
        flow = PathTrajectory(
            waypoints[split:],
            emergency,
            max_path_speed=np.radians(p.pour_speed_deg_s) / ((len(waypoints) - 1 - split) * step),
        )
        untilt = PathTrajectory(waypoints[::-1], ctl.limits, max_path_speed=quick / abs(angle))
        return tilt, flow, untilt

    @property
    def _sweep(self) -> ArmSweep:
        """The clearance check of the arm's motions, over the surface the source cup stands on."""
        return ArmSweep(
            self.ctx.controller.kinematics,
            self.ctx.side,
            support_z(self.targets),
            self.ctx.table_front_x,
            self.sweep_margin_m,
            finger_reach_m(self.ctx.robot.config.finger_slot),
        )

    # --- motions ---------------------------------------------------------------------------
    def _grip_opening(self) -> float:
        """Gripper opening whose finger gap is `grip_squeeze_m` under the cup's width. Both fingers push with
        their full force until each is within half the squeeze of its target, so the pair holds the cup in
        the middle; closed all the way, both push to the end and the cup and fingers drift sideways together
        until one finger stops at its joint limit (and drags the cup when the hand rises after letting go)."""
        return self.ctx.robot.opening_for_gap(float(self.targets.object_size[0]) - self.grip_squeeze_m)

    def _open(self) -> Iterator:
        """Open the gripper, waiting for the fingers only if they were not open already."""
        if self.ctx.robot.gripper_opening(self.ctx.side) < 0.95:
            yield from self._gripper(1.0)
        self.ctx.robot.set_gripper(self.ctx.side, 1.0)
        self._grasped = False

    def _abort(self) -> Iterator:
        """A tilted cup turns back upright at once, about its centre (as it was tilted), on the emergency limits:
        the flow ends within a tenth of a second. Otherwise the arm brakes. A held cup then goes back to its place
        the way it came, is let go, and the arm goes home. A held cup is never carried home: the ready pose
        points the gripper down, which would turn a cup held from the side on its side and empty it."""
        self._mark("retreat")
        ctl = self.ctx.controller
        plan = self._pour_plan
        tilt = self._tilt(ctl.reference()[0]) if plan is not None and self.holding else None
        if tilt is None:
            yield from self._halt()
        else:
            emergency = MotionLimits.emergency(ctl.kinematics.velocity_limits)
            yield from ctl.stop(emergency, settle=False)
            q = ctl.reference()[0]
            tilt = self._tilt(q)
            if tilt is not None:
                roll, position, z_axis, x_axis = tilt
                pivot = position - PAD_CENTRE_M * z_axis + plan.cup_centre_below_m * x_axis
                try:
                    back = PathTrajectory(self._arc(q, z_axis, pivot, -roll), emergency)
                except IKError:
                    yield from self._rotate(level_orientation(ctl.kinematics.fk(q)[1]), np.radians(45.0))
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

    def _tilt(self, q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray] | None:
        """(roll, gripper position, z axis, x axis) where the gripper at `q` holds the cup tilted by more than 5 deg
        (it rolls about its horizontal z; the roll is 0 when its x points down); None where the cup is upright."""
        position, orientation = self.ctx.controller.kinematics.fk(q)
        rotation = Rotation.from_quat(orientation)
        z_axis, x_axis = rotation.apply([0.0, 0.0, 1.0]), rotation.apply([1.0, 0.0, 0.0])
        level_y = np.array([-z_axis[1], z_axis[0], 0.0]) / max(np.hypot(z_axis[0], z_axis[1]), 1e-9)
        roll = float(np.arctan2(x_axis @ level_y, -x_axis[2]))
        if abs(roll) > np.radians(5.0) and abs(z_axis[2]) < 0.3:
            return roll, position, z_axis, x_axis
        return None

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
        if not self._sweep.clear(home, upright_obstacles(self.targets, with_cup=True)):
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
