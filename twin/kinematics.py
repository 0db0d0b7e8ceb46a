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

from twin.robot import ARM_JOINTS, READY_RIGHT, SIDES, TUCKED_LEFT, arm_joint_names, check_side, finger_joint_names, gripper_frame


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
    stall_iterations: int = 10
    """Every this many iterations a start's error is compared with the previous checkpoint ..."""
    stall_ratio: float = 0.8
    """... and the start is abandoned (for the next restart) unless the error shrank below this fraction."""
    restarts: int = 20
    """Random starts (uniform within the joint limits) tried after the warm start fails."""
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


def rest_configuration(side: str) -> np.ndarray:
    """The arm's rest configuration from `twin.robot` (ready for the right arm, tucked for the left)."""
    check_side(side)
    return np.array(READY_RIGHT if side == "right" else TUCKED_LEFT, dtype=float)


class ArmKinematics:
    """Pinocchio model of one arm's chain, torso to `gripper_frame(side)`, in the world frame."""

    def __init__(self, urdf_path: str | Path, side: str = "right", base_position=(0.0, 0.0, 0.93),
                 config: IKConfig | None = None) -> None:
        check_side(side)
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise FileNotFoundError(f"URDF not found: {urdf_path}")
        self.side = side
        self.config = config or IKConfig()
        self.joint_names = arm_joint_names(side)
        full = pin.buildModelFromUrdf(str(urdf_path))
        self.model = pin.buildReducedModel(full, self._locked_joint_ids(full), self._reference_configuration(full))
        if [self.model.names[i] for i in range(1, self.model.njoints)] != self.joint_names:
            raise ValueError(f"{urdf_path}: reduced model joints {list(self.model.names)[1:]} "
                             f"are not the {side} arm's {self.joint_names}")
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(gripper_frame(side))
        if self.frame_id >= self.model.nframes:
            raise ValueError(f"{urdf_path}: no frame {gripper_frame(side)!r}")
        self.base = pin.SE3(np.eye(3), np.asarray(base_position, dtype=float))
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.velocity_limits = self.model.velocityLimit.copy()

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
        return pin.computeFrameJacobian(self.model, self.data, self._check_q(q, "q"), self.frame_id,
                                        pin.LOCAL_WORLD_ALIGNED).copy()

    def pose_error(self, q: np.ndarray, position, quaternion_xyzw=None, free_yaw: bool = False) -> tuple[float, float]:
        """(position error m, orientation error rad) of the gripper frame at `q` against a target."""
        target = self.target_placement(position, quaternion_xyzw)
        placement = self.placement(q)
        err = self._error(placement.rotation, placement.translation, target, quaternion_xyzw is not None, free_yaw)
        return float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))

    # --- inverse kinematics --------------------------------------------------------------
    def ik(self, position, quaternion_xyzw, q0: np.ndarray, rng: np.random.Generator | None = None,
           free_yaw: bool = False, restarts: int | None = None) -> np.ndarray:
        """Joint configuration (7,) placing the gripper frame at a world pose.

        `quaternion_xyzw=None` solves for the position only. `free_yaw=True` leaves the rotation
        about the gripper's z axis free (only the direction of z must match the target's z), e.g.
        for a top-down grasp of a symmetric object. Starts from `q0` (the current configuration,
        clipped into the limits), then `restarts` (default `config.restarts`) random starts drawn from
        `rng` (default: seeded by `config.seed`); `restarts=0` keeps the solution on the warm start's
        branch (for waypoints along a path). Raises `IKError` when no start comes within
        `config.accept_position_m` / `config.accept_orientation_rad`.
        """
        cfg = self.config
        target = self.target_placement(position, quaternion_xyzw)
        q_start = np.clip(self._check_q(q0, "q0"), self.lower, self.upper)
        best_q, best_err = q_start, (np.inf, np.inf)
        rng = rng if rng is not None else np.random.default_rng(cfg.seed)
        restarts = cfg.restarts if restarts is None else restarts
        for attempt in range(restarts + 1):
            if attempt > 0:
                q_start = rng.uniform(self.lower, self.upper)
            q, err = self._solve(q_start, target, quaternion_xyzw is not None, free_yaw)
            if self._accepted(err):
                return q
            if _score(err) < _score(best_err):
                best_q, best_err = q, err
        pos_err, rot_err = best_err
        raise IKError(
            f"IK for {gripper_frame(self.side)} found no solution within {cfg.accept_position_m * 1e3:.2f} mm / "
            f"{np.rad2deg(cfg.accept_orientation_rad):.2f} deg of position {np.round(target.translation, 4).tolist()}"
            f" after {restarts + 1} starts: the best stayed {pos_err * 1e3:.2f} mm and "
            f"{np.rad2deg(rot_err):.2f} deg off", pos_err, rot_err, best_q)

    def _solve(self, q: np.ndarray, target: pin.SE3, use_orientation: bool, free_yaw: bool):
        """One damped-least-squares descent from `q`; returns (q, (position error, orientation error))."""
        cfg = self.config
        model, data, fid, lower, upper = self.model, self.data, self.frame_id, self.lower, self.upper
        target_local = self.base.actInv(target)  # the model's root is the torso frame
        checkpoint = np.inf
        for iteration in range(cfg.max_iterations + 1):
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)  # also updates oMf
            frame = data.oMf[fid]
            err = self._error(frame.rotation, frame.translation, target_local, use_orientation, free_yaw)
            err_norms = (math.sqrt(err[:3] @ err[:3]), math.sqrt(err[3:] @ err[3:]))
            if err_norms[0] <= cfg.position_tolerance_m and err_norms[1] <= cfg.orientation_tolerance_rad:
                break
            if iteration % cfg.stall_iterations == 0:  # a start that stopped improving will not converge
                score = _score(err_norms)
                if score > cfg.stall_ratio * checkpoint and not self._accepted(err_norms):
                    break
                checkpoint = score
            if not use_orientation:
                jac[3:] = 0.0
            elif free_yaw:
                z = frame.rotation[:, 2]
                jac[3:] -= np.outer(z, z @ jac[3:])  # rotation about z does not count
            damping = cfg.damping * min(1.0, max(1e-4, _score(err_norms) / cfg.damping_error_m))
            dq = self._damped_step(jac, err, damping)
            # Joints pinned at a limit and pushed outwards drop out; the others re-solve without them.
            blocked = ((q <= lower) & (dq < 0)) | ((q >= upper) & (dq > 0))
            if blocked.any():
                jac[:, blocked] = 0.0
                dq = self._damped_step(jac, err, damping)
                dq[blocked] = 0.0
            q = np.minimum(np.maximum(q + cfg.step_size * dq, lower), upper)
        return q, err_norms

    def _damped_step(self, jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
        """dq = J^T (J J^T + damping I)^-1 err, capped at `max_step_rad` (LAPACK's Cholesky solve: no numpy overhead)."""
        gram = jac @ jac.T
        gram.flat[::7] += damping
        _, x, info = dposv(gram, err)
        dq = jac.T @ (x if info == 0 else np.linalg.lstsq(gram, err, rcond=None)[0])
        scale = np.abs(dq).max() / self.config.max_step_rad
        return dq / scale if scale > 1.0 else dq

    @staticmethod
    def _error(rotation: np.ndarray, translation: np.ndarray, target: pin.SE3, use_orientation: bool,
               free_yaw: bool) -> np.ndarray:
        """6-D error (target minus current), world-aligned: position, then rotation vector."""
        err = np.zeros(6)
        err[:3] = target.translation - translation
        if not use_orientation:
            return err
        if free_yaw:
            z, z_goal = rotation[:, 2], target.rotation[:, 2]
            axis = np.cross(z, z_goal)
            sin, cos = np.linalg.norm(axis), float(z @ z_goal)
            angle = np.arctan2(sin, cos)
            if sin > 1e-12:
                err[3:] = axis / sin * angle
            elif cos < 0:  # pointing exactly opposite: any perpendicular axis
                err[3:] = np.pi * rotation[:, 0]
            return err
        err[3:] = pin.log3(target.rotation @ rotation.T)
        return err

    def _accepted(self, err: tuple[float, float]) -> bool:
        return err[0] <= self.config.accept_position_m and err[1] <= self.config.accept_orientation_rad

    # --- argument checks -------------------------------------------------------------------
    def _check_q(self, q, name: str) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be {self.model.nq} finite joint angles ({', '.join(ARM_JOINTS)}), got {q!r}")
        return q

    @staticmethod
    def target_placement(position, quaternion_xyzw) -> pin.SE3:
        """World placement of a target pose (identity rotation when `quaternion_xyzw` is None); checks the input."""
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ValueError(f"target position must be 3 finite numbers (m), got {position!r}")
        if quaternion_xyzw is None:
            return pin.SE3(np.eye(3), position)
        quat = np.asarray(quaternion_xyzw, dtype=float)
        norm = np.linalg.norm(quat) if quat.shape == (4,) else 0.0
        if not np.isfinite(norm) or norm < 1e-6:
            raise ValueError(f"target quaternion_xyzw must be 4 finite numbers (x, y, z, w), not all zero; got {quat!r}")
        quat = quat / norm
        return pin.SE3(pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix(), position)


def _score(err: tuple[float, float]) -> float:
    """Orders failed solutions: metres plus radians scaled so 1 deg weighs like 1 mm."""
    return err[0] + err[1] * (1e-3 / np.deg2rad(1.0))
