"""Forward and inverse kinematics of one Baxter arm with Pinocchio.

The model is built from the very URDF that PyBullet loads (`twin.assets.baxter_urdf`), reduced
to one arm's seven joints (everything else locked at its rest value), so FK here and in the
simulator agree to numerical precision. Poses are in the world frame: the torso sits at
`base_position`, as `twin.robot.Baxter` places it.

IK is damped least squares on the 6-D pose error, every iterate projected into the joint
limits; it starts from the current configuration and falls back to seeded random restarts.
A target it cannot reach within tolerance raises `IKError`, never returns a bad pose silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv
from scipy.spatial import cKDTree

from twin.robot import (
    ARM_JOINTS,
    READY_RIGHT,
    SIDES,
    TUCKED_LEFT,
    arm_joint_names,
    check_side,
    finger_joint_names,
    gripper_frame,
)


@dataclass
class IKConfig:
    damping: float = 1e-4
    """Levenberg-Marquardt damping added to J J^T (m^2 / rad^2) far from the target; keeps steps bounded
    near singularities."""
    damping_error_m: float = 0.01
    """Below this pose error the damping shrinks in proportion (to 1e-4 x `damping` at most), so the last
    iterations are Gauss-Newton steps and converge fast even where the arm is nearly singular."""
    position_tolerance_m: float = 1e-5
    """Iteration stops once the position error is below this (and the orientation one below its own)."""
    orientation_tolerance_rad: float = 1e-4
    """Orientation error (rotation angle) at which iteration stops."""
    accept_position_m: float = 1e-3
    """A solution counts as reached when its position error is at most this ..."""
    accept_orientation_rad: float = float(np.deg2rad(1.0))
    """... and its orientation error at most this; otherwise `IKError`."""
    max_iterations: int = 100
    """Damped-least-squares iterations per start (warm start and each restart)."""
    stall_iterations: int = 2
    """Every this many iterations a start's error is compared with the previous checkpoint ..."""
    stall_ratio: float = 0.7
    """... and the start is abandoned (for the next restart) unless the error shrank below this fraction
    (2 / 0.7: the fewest iterations measured, docs/experiments.md)."""
    restarts: int = 40
    """Further starts tried after the warm start fails: first the `table_restarts` tabulated
    configurations whose gripper poses lie nearest the target, then random ones within the limits."""
    table_restarts: int = 10
    """How many of the restarts come from the pose table (the rest are uniform random)."""
    table_size: int = 10000
    """Random configurations (seeded) whose gripper poses are tabulated for restarts (once per process
    and model: the table is shared by every `ArmKinematics` of the same URDF, side and seed)."""
    step_size: float = 1.0
    """Fraction of the damped Newton step taken per iteration (1 = full step)."""
    max_step_rad: float = 1.0
    """Largest joint change in one iteration (infinity norm); a cap that keeps far starts stable."""
    seed: int = 0
    """Seed of the restart generator when `ik` gets no `rng` (same target, same answer)."""


class IKError(RuntimeError):
    """IK found no configuration within tolerance; carries the best one it found and how far off it stayed."""

    def __init__(self, message: str, position_error_m: float, orientation_error_rad: float, q_best: np.ndarray) -> None:
        super().__init__(message)
        self.position_error_m = position_error_m
        self.orientation_error_rad = orientation_error_rad
        self.q_best = q_best

    def __reduce__(self):  # a worker's error crosses to its parent whole (the default pickles only `args`)
        return type(self), (str(self), self.position_error_m, self.orientation_error_rad, self.q_best)


def rest_configuration(side: str) -> np.ndarray:
    """The arm's rest configuration from `twin.robot` (ready for the right arm, tucked for the left)."""
    check_side(side)
    return np.array(READY_RIGHT if side == "right" else TUCKED_LEFT, dtype=float)


class ArmKinematics:
    """Pinocchio model of one arm's chain, torso to `gripper_frame(side)`, in the world frame."""

    def __init__(
        self, urdf_path: str | Path, side: str = "right", base_position=(0.0, 0.0, 0.93), config: IKConfig | None = None
    ) -> None:
        check_side(side)
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise FileNotFoundError(f"URDF not found: {urdf_path}")
        self.side = side
        self.urdf_path = urdf_path
        self.config = config or IKConfig()
        self.joint_names = arm_joint_names(side)
        full = pin.buildModelFromUrdf(str(urdf_path))
        self.model = pin.buildReducedModel(full, self._locked_joint_ids(full), self._reference_configuration(full))
        if [self.model.names[i] for i in range(1, self.model.njoints)] != self.joint_names:
            raise ValueError(
                f"{urdf_path}: reduced model joints {list(self.model.names)[1:]} "
                f"are not the {side} arm's {self.joint_names}"
            )
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(gripper_frame(side))
        if self.frame_id >= self.model.nframes:
            raise ValueError(f"{urdf_path}: no frame {gripper_frame(side)!r}")
        self.base = pin.SE3(np.eye(3), np.asarray(base_position, dtype=float))
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.velocity_limits = self.model.velocityLimit.copy()
        self._tabulate_poses()

    def _tabulate_poses(self) -> None:
        """Gripper poses (model frame) of `config.table_size` seeded random configurations: restart seeds
        near the target converge far more often than uniform ones, which saves most restarts."""
        key = (str(self.urdf_path.resolve()), self.side, self.config.seed, self.config.table_size)
        if key not in _POSE_TABLES:
            # The generator is keyed apart from `seed` itself, so that targets a user draws from
            # `default_rng(seed)` are not, by coincidence, tabulated answers.
            rng = np.random.default_rng([self.config.seed, 0x7AB1E])
            q = rng.uniform(self.lower, self.upper, size=(self.config.table_size, self.model.nq))
            placements = np.empty((len(q), 3, 4))
            for row, configuration in zip(placements, q):
                pin.forwardKinematics(self.model, self.data, configuration)
                row[:] = pin.updateFramePlacement(self.model, self.data, self.frame_id).homogeneous[:3]
            _POSE_TABLES[key] = _PoseTable(q, placements)
        self._table = _POSE_TABLES[key]

    def _table_seeds(self, target: pin.SE3, count: int, use_orientation: bool, free_yaw: bool) -> np.ndarray:
        """The `count` tabulated configurations whose gripper poses are nearest `target` (world frame),
        nearest first. Distance: Euclidean over the position (m) and the rotation matrix's entries
        (all nine, only the z column with `free_yaw`, none for position-only targets) weighted by
        `_TABLE_ROTATION_WEIGHT`."""
        count = min(count, len(self._table.q))
        if count == 0:
            return self._table.q[:0]
        local = self.base.actInv(target)
        mode = "pose" if use_orientation and not free_yaw else "z" if use_orientation else "position"
        rotation = local.rotation[:, 2] if mode == "z" else local.rotation.ravel() if mode == "pose" else ()
        _, nearest = self._table.trees[mode].query(
            np.r_[local.translation, _TABLE_ROTATION_WEIGHT * np.asarray(rotation)], k=count, eps=_TABLE_LOOKUP_EPS
        )
        return self._table.q[np.atleast_1d(nearest)]

    @staticmethod
    def _reference_configuration(full: pin.Model) -> np.ndarray:
        """Full-model configuration at which the locked joints are frozen (head straight, idle arm at rest, fingers open)."""
        q = pin.neutral(full)
        for side in SIDES:
            for name, value in zip(arm_joint_names(side), rest_configuration(side)):
                q[full.joints[full.getJointId(name)].idx_q] = value
            leader, follower = finger_joint_names(side)  # open: leader at its upper, follower at its lower limit
            for name, limits in ((leader, full.upperPositionLimit), (follower, full.lowerPositionLimit)):
                idx = full.joints[full.getJointId(name)].idx_q
                q[idx] = limits[idx]
        return q

    def _locked_joint_ids(self, full: pin.Model) -> list[int]:
        keep = set(self.joint_names)
        return [i for i in range(1, full.njoints) if full.names[i] not in keep]

    # --- forward kinematics --------------------------------------------------------------
    def placement(self, q: np.ndarray) -> pin.SE3:
        """World placement of the gripper frame at joint configuration `q` (7,)."""
        pin.forwardKinematics(self.model, self.data, self._check_q(q, "q"))
        return self.base * pin.updateFramePlacement(self.model, self.data, self.frame_id)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position (m) and quaternion (x, y, z, w) of the gripper frame at `q`."""
        placement = self.placement(q)
        return placement.translation.copy(), pin.Quaternion(placement.rotation).coeffs().copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6x7 Jacobian of the gripper frame (linear rows first), world-aligned axes."""
        return pin.computeFrameJacobian(
            self.model, self.data, self._check_q(q, "q"), self.frame_id, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    def pose_error(self, q: np.ndarray, position, quaternion_xyzw=None, free_yaw: bool = False) -> tuple[float, float]:
        """(position error m, orientation error rad) of the gripper frame at `q` against a target."""
        target = self.target_placement(position, quaternion_xyzw)
        placement = self.placement(q)
        dw = _rotation_error(placement.rotation, target.rotation, quaternion_xyzw is not None, free_yaw)
        return float(np.linalg.norm(target.translation - placement.translation)), float(np.linalg.norm(dw))

    # --- inverse kinematics --------------------------------------------------------------
    def ik(
        self,
        position,
        quaternion_xyzw,
        q0: np.ndarray,
        rng: np.random.Generator | None = None,
        free_yaw: bool = False,
        restarts: int | None = None,
    ) -> np.ndarray:
        """Joint configuration (7,) placing the gripper frame at a world pose.

        `quaternion_xyzw=None` solves for the position only. `free_yaw=True` leaves the rotation
        about the gripper's z axis free (only the direction of z must match the target's z), e.g.
        for a top-down grasp of a symmetric object. Starts from `q0` (the current configuration,
        clipped into the limits), then `restarts` (default `config.restarts`) restarts: the tabulated
        configurations nearest the target, then random ones drawn from `rng` (default: seeded by
        `config.seed`); `restarts=0` keeps the solution on the warm start's
        branch (for waypoints along a path). Raises `IKError` when no start comes within
        `config.accept_position_m` / `config.accept_orientation_rad`.
        """
        cfg = self.config
        target = self.target_placement(position, quaternion_xyzw)
        q_start = np.clip(self._check_q(q0, "q0"), self.lower, self.upper)
        best_q, best_err = q_start, (np.inf, np.inf)
        restarts = cfg.restarts if restarts is None else restarts
        use_orientation = quaternion_xyzw is not None
        seeds = None
        for attempt in range(restarts + 1):
            if attempt > 0:
                if seeds is None:  # the warm start failed: look the nearest tabulated poses up once
                    seeds = self._table_seeds(target, min(cfg.table_restarts, restarts), use_orientation, free_yaw)
                if attempt > len(seeds) and rng is None:  # made only when needed: a Generator costs ~30 us
                    rng = np.random.default_rng(cfg.seed)
                q_start = seeds[attempt - 1] if attempt <= len(seeds) else rng.uniform(self.lower, self.upper)
            q, err = self._solve(q_start, target, use_orientation, free_yaw, last=attempt == restarts)
            if self._accepted(err):
                return q
            if _score(err) < _score(best_err):
                best_q, best_err = q, err
        pos_err, rot_err = best_err
        raise IKError(
            f"IK for {gripper_frame(self.side)} found no solution within {cfg.accept_position_m * 1e3:.2f} mm / "
            f"{np.rad2deg(cfg.accept_orientation_rad):.2f} deg of position {np.round(target.translation, 4).tolist()}"
            f" after {restarts + 1} starts: the best stayed {pos_err * 1e3:.2f} mm and "
            f"{np.rad2deg(rot_err):.2f} deg off",
            pos_err,
            rot_err,
            best_q,
        )

    def _solve(self, q: np.ndarray, target: pin.SE3, use_orientation: bool, free_yaw: bool, last: bool = False):
        """One damped-least-squares descent from `q`; returns (q, (position error, orientation error)).

        A start that stalls is abandoned for the next one, unless it is the `last`: then it runs its
        `max_iterations` (a waypoint near the edge of reach converges slowly, and has no other start).

        Written for speed: each numpy call on these tiny arrays costs about a microsecond, so the loop
        makes as few as it can (`.dot`, not `@`; scalar tests in Python; limits examined only when a
        step crosses one). Position-only targets solve the 3-row system.
        """
        cfg = self.config
        model, data, fid, lower, upper = self.model, self.data, self.frame_id, self.lower, self.upper
        target_local = self.base.actInv(target)  # the model's root is the torso frame
        goal_position, goal_rotation = target_local.translation, target_local.rotation
        err = np.zeros(6 if use_orientation else 3)
        err_position, err_rotation = err[:3], err[3:]
        rotation_error = 0.0
        checkpoint = math.inf
        for iteration in range(cfg.max_iterations + 1):
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)  # also updates oMf
            frame = data.oMf[fid]
            np.subtract(goal_position, frame.translation, out=err_position)
            position_error = math.sqrt(err_position.dot(err_position))
            if use_orientation:
                rotation = frame.rotation
                if free_yaw:
                    err_rotation[:] = _rotation_error(rotation, goal_rotation, True, True)
                    z = rotation[:, 2]
                    jac[3:] -= np.outer(z, z.dot(jac[3:]))  # rotation about the gripper's z does not count
                else:
                    err_rotation[:] = pin.log3(goal_rotation.dot(rotation.T))
                rotation_error = math.sqrt(err_rotation.dot(err_rotation))
            else:
                jac = jac[:3]
            if position_error <= cfg.position_tolerance_m and rotation_error <= cfg.orientation_tolerance_rad:
                break
            score = position_error + rotation_error * _MM_PER_DEG  # _score, inlined
            if iteration % cfg.stall_iterations == 0 and not last:  # a start that stopped improving will not converge
                if score > cfg.stall_ratio * checkpoint and not self._accepted((position_error, rotation_error)):
                    break
                checkpoint = score
            damping = cfg.damping * min(1.0, max(1e-4, score / cfg.damping_error_m))
            q_next = q + self._damped_step(jac, err, damping)
            clipped = np.minimum(np.maximum(q_next, lower), upper)
            if clipped.tolist() != q_next.tolist():
                # Joints pinned at a limit and pushed outwards drop out; the others re-solve without them.
                blocked = ((q_next < lower) & (q <= lower)) | ((q_next > upper) & (q >= upper))
                if True in blocked.tolist():
                    step = self._damped_step(jac * ~blocked, err, damping)  # zero columns: zero steps
                    clipped = np.minimum(np.maximum(q + step, lower), upper)
            q = clipped
        return q, (position_error, rotation_error)

    def _damped_step(self, jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
        """dq = step_size J^T (J J^T + damping I)^-1 err, capped at `max_step_rad` (LAPACK's Cholesky solve)."""
        gram = jac.dot(jac.T)
        gram.ravel()[:: len(gram) + 1] += damping  # a view: the diagonal, in place
        _, x, info = dposv(gram, err)
        if info:
            x = np.linalg.lstsq(gram, err, rcond=None)[0]
        step = x.dot(jac)
        if self.config.step_size != 1.0:
            step *= self.config.step_size
        largest = max(map(abs, step.tolist()))
        return step * (self.config.max_step_rad / largest) if largest > self.config.max_step_rad else step

    def _accepted(self, err: tuple[float, float]) -> bool:
        return err[0] <= self.config.accept_position_m and err[1] <= self.config.accept_orientation_rad

    # --- argument checks -------------------------------------------------------------------
    def _check_q(self, q, name: str) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,) or not np.isfinite(q).all():
            raise ValueError(f"{name} must be {self.model.nq} finite joint angles ({', '.join(ARM_JOINTS)}), got {q!r}")
        return q

    @staticmethod
    def target_placement(position, quaternion_xyzw) -> pin.SE3:
        """World placement of a target pose (identity rotation when `quaternion_xyzw` is None); checks the input."""
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ValueError(f"target position must be 3 finite numbers (m), got {position!r}")
        if quaternion_xyzw is None:
            return pin.SE3(np.eye(3), position)
        quat = np.asarray(quaternion_xyzw, dtype=float)
        norm = math.sqrt(quat.dot(quat)) if quat.shape == (4,) else 0.0
        if not math.isfinite(norm) or norm < 1e-6:
            raise ValueError(
                f"target quaternion_xyzw must be 4 finite numbers (x, y, z, w), not all zero; got {quat!r}"
            )
        return pin.XYZQUATToSE3(np.concatenate((position, quat / norm)))  # x, y, z, qx, qy, qz, qw


def _rotation_error(rotation: np.ndarray, goal: np.ndarray, use_orientation: bool, free_yaw: bool) -> np.ndarray:
    """World-frame rotation vector from `rotation` to `goal` (zero when orientation is free; with
    `free_yaw` the one that tilts the gripper's z axis onto the goal's, leaving yaw about it free)."""
    if not use_orientation:
        return _NO_ROTATION
    if not free_yaw:
        return pin.log3(goal @ rotation.T)
    z, z_goal = rotation[:, 2], goal[:, 2]
    axis = np.cross(z, z_goal)
    sin, cos = math.sqrt(axis @ axis), float(z @ z_goal)
    if sin > 1e-12:
        return axis * (math.atan2(sin, cos) / sin)
    return np.pi * rotation[:, 0] if cos < 0 else np.zeros(3)  # opposite: turn about any perpendicular axis


_NO_ROTATION = np.zeros(3)


def _score(err: tuple[float, float]) -> float:
    """Orders failed solutions: metres plus radians scaled so 1 deg weighs like 1 mm."""
    return err[0] + err[1] * _MM_PER_DEG


_MM_PER_DEG = 1e-3 / math.radians(1.0)


_TABLE_ROTATION_WEIGHT = 0.25
"""Metres per unit of chordal (rotation matrix) distance when restart seeds are looked up in the pose table
(the fewest iterations measured, docs/experiments.md)."""


_TABLE_LOOKUP_EPS = 0.5
"""Approximation of the nearest-pose lookup (cKDTree's eps: each seed returned lies within 1 + eps times its
exact distance): a cheaper lookup whose restarts take as many iterations as exact ones (docs/experiments.md)."""


class _PoseTable:
    """Seeded random configurations and their gripper poses (model frame), with a KD-tree per lookup mode."""

    def __init__(self, q: np.ndarray, placements: np.ndarray) -> None:
        self.q = q
        position, rotation = placements[:, :, 3], _TABLE_ROTATION_WEIGHT * placements[:, :, :3]
        self.trees = {
            "position": cKDTree(position),
            "z": cKDTree(np.hstack((position, rotation[:, :, 2]))),
            "pose": cKDTree(np.hstack((position, rotation.reshape(len(q), 9)))),
        }


_POSE_TABLES: dict[tuple, _PoseTable] = {}
"""Restart tables by (URDF, side, seed, size): every episode builds an `ArmKinematics`; one table serves them all."""
