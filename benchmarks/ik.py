"""Pinocchio IK (twin.kinematics) against PyBullet's calculateInverseKinematics, right arm.

The same targets for both: the gripper pose (FK) of `--targets` random joint configurations drawn
uniformly within the joint limits (seeded). Every solve starts from the ready configuration
(PyBullet's starts from the body's current joint state, reset to ready before each call; ours is
warm-started there and may restart). PyBullet runs twice: plain DLS, and with its null-space options
(joint limits, ranges, rest poses = ready). Solutions are scored by Pinocchio FK, which agrees with
PyBullet's to 1e-6 m (tests/twin/test_kinematics.py). Goal of the kinematics: Pinocchio both faster and more
accurate. PyBullet's cost grows with the body's movable joints: `--both-arms` measures it on the full
robot. Times are per call, from the median of `--repeats` passes over the targets (solvers
interleaved, after a warm-up pass): this machine's timings drift by tens of percent between runs.
Prints one JSON object.

    python benchmarks/ik.py [--targets 200] [--seed 0] [--iterations 100] [--threshold 1e-5] [--repeats 5] [--both-arms]
"""

from __future__ import annotations

import argparse
import json
import random
import time

import numpy as np

from twin.bullet import pybullet
from twin.kinematics import ArmKinematics, IKError
from twin.robot import Baxter, BaxterConfig
from twin.world import World

ACCEPT_MM, ACCEPT_DEG = 1.0, 1.0


def quat_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation between two unit (x, y, z, w) quaternions, degrees (atan2 form: exact near zero)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    dot = abs(float(a @ b))
    return float(np.rad2deg(2 * np.arctan2(np.sqrt(max(0.0, 1 - dot * dot)), dot)))


def summarise(times_s: list[float], errors: list[tuple[float, float]], limit_violations: int) -> dict:
    pos_mm = np.array([e[0] for e in errors]) * 1e3
    rot_deg = np.array([e[1] for e in errors])
    reached = (pos_mm <= ACCEPT_MM) & (rot_deg <= ACCEPT_DEG)
    return {
        "ms_mean": round(1e3 * float(np.mean(times_s)), 3),
        # what one usable answer costs: all the time spent over the targets reached within tolerance
        "ms_per_reached_target": round(1e3 * float(np.sum(times_s)) / reached.sum(), 3) if reached.any() else None,
        "ms_median": round(1e3 * float(np.median(times_s)), 3),
        "position_error_mm": {
            "median": float(f"{np.median(pos_mm):.3g}"),
            "p90": float(f"{np.percentile(pos_mm, 90):.3g}"),
            "max": float(f"{pos_mm.max():.3g}"),
        },
        "orientation_error_deg": {
            "median": float(f"{np.median(rot_deg):.3g}"),
            "p90": float(f"{np.percentile(rot_deg, 90):.3g}"),
        },
        "success_rate": float(np.mean(reached)),
        "joint_limit_violations": limit_violations,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=100, help="PyBullet maxNumIterations")
    parser.add_argument("--threshold", type=float, default=1e-5, help="PyBullet residualThreshold")
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="timed passes over the targets per solver (after one warm-up pass); the median pass is reported",
    )
    parser.add_argument(
        "--both-arms",
        action="store_true",
        help="load Baxter with both arms active (19 links) instead of the twin's default, whose idle "
        "left arm is frozen (10 links); PyBullet's IK works over every movable joint of the body",
    )
    args = parser.parse_args()
    random.seed(args.seed)
    rng = np.random.default_rng(args.seed)

    world = World()
    robot = Baxter(world, BaxterConfig(active_sides=("right", "left") if args.both_arms else ("right",)))
    arm = ArmKinematics(robot.urdf, "right", robot.config.base_position)
    client, side = world.client, "right"
    ready = np.array(robot.config.ready[side])
    targets = [arm.fk(rng.uniform(arm.lower, arm.upper)) for _ in range(args.targets)]

    def score(q: np.ndarray, position, quat) -> tuple[float, float]:
        reached_position, reached_quat = arm.fk(q)
        return float(np.linalg.norm(reached_position - position)), quat_angle_deg(reached_quat, quat)

    def outside(q: np.ndarray) -> bool:
        return bool(np.any(q < arm.lower - 1e-9) or np.any(q > arm.upper + 1e-9))

    def pinocchio_ik(position, quat) -> np.ndarray:
        try:
            return arm.ik(position, quat, ready)
        except IKError as err:
            return err.q_best

    movable = [
        j for j in range(client.getNumJoints(robot.id)) if client.getJointInfo(robot.id, j)[2] != pybullet.JOINT_FIXED
    ]  # the IK's DOF order
    columns = [movable.index(j) for j in robot.arm_ids[side]]
    lower = [client.getJointInfo(robot.id, j)[8] for j in movable]
    upper = [client.getJointInfo(robot.id, j)[9] for j in movable]
    rest = [client.getJointState(robot.id, j)[0] for j in movable]  # ready arm, tucked arm, open fingers
    # The gripper frame is merged into the wrist link (URDF_MERGE_FIXED_LINKS): PyBullet solves for the
    # wrist frame that puts the gripper frame on target, target x (wrist -> gripper)^-1.
    link = world.link(robot.name, f"{side}_wrist")
    wrist, gripper = world.link_pose(robot.name, f"{side}_wrist"), world.link_pose(robot.name, f"{side}_gripper")
    inv_wrist = client.invertTransform(*wrist)
    offset = client.invertTransform(*client.multiplyTransforms(*inv_wrist, *gripper))

    def pybullet_ik(**options):
        def solve(position, quat) -> np.ndarray:
            wrist_position, wrist_quat = client.multiplyTransforms(position, quat, *offset)
            solution = client.calculateInverseKinematics(
                robot.id,
                link,
                wrist_position,
                wrist_quat,
                maxNumIterations=args.iterations,
                residualThreshold=args.threshold,
                **options,
            )
            return np.array(solution)[columns]

        return solve

    solvers = {
        "pinocchio": pinocchio_ik,
        "pybullet": pybullet_ik(),
        "pybullet_nullspace": pybullet_ik(
            lowerLimits=lower, upperLimits=upper, restPoses=rest, jointRanges=[u - lo for lo, u in zip(lower, upper)]
        ),
    }
    # Timed passes over all targets, the solvers interleaved so that a slow spell of the machine
    # hits them alike; each solver's per-call times are its median pass's. The first pass warms up.
    times = {name: [] for name in solvers}
    solutions = {}
    for repeat in range(args.repeats + 1):
        for name, solve in solvers.items():
            pass_times, pass_solutions = [], []
            for position, quat in targets:
                for j, value in zip(robot.arm_ids[side], ready):  # PyBullet starts from the body's state
                    client.resetJointState(robot.id, j, value)
                start = time.perf_counter()
                pass_solutions.append(solve(position, quat))
                pass_times.append(time.perf_counter() - start)
            if repeat:
                times[name].append(pass_times)
            solutions[name] = pass_solutions  # every pass solves alike (seeded restarts)
    results = {}
    for name in solvers:
        median_pass = sorted(times[name], key=sum)[len(times[name]) // 2]
        errors = [score(q, position, quat) for q, (position, quat) in zip(solutions[name], targets)]
        results[name] = summarise(median_pass, errors, sum(outside(q) for q in solutions[name]))
    variants = [name for name in solvers if name != "pinocchio"]

    pin_ms, pb_ms = results["pinocchio"]["ms_mean"], min(results[v]["ms_mean"] for v in variants)
    print(
        json.dumps(
            {
                "benchmark": "ik",
                "arm": side,
                "targets": args.targets,
                "seed": args.seed,
                "pybullet_options": {"maxNumIterations": args.iterations, "residualThreshold": args.threshold},
                "timed_passes": args.repeats,
                "success_criterion": f"<= {ACCEPT_MM} mm and <= {ACCEPT_DEG} deg",
                **results,
                "robot_links": client.getNumJoints(robot.id),
                "pinocchio_faster": pin_ms < pb_ms,
                "pinocchio_faster_per_reached_target": all(
                    results[v]["ms_per_reached_target"] is None
                    or results["pinocchio"]["ms_per_reached_target"] < results[v]["ms_per_reached_target"]
                    for v in variants
                ),
                "pinocchio_more_accurate": all(
                    results["pinocchio"]["success_rate"] >= results[v]["success_rate"]
                    and results["pinocchio"]["position_error_mm"]["p90"] <= results[v]["position_error_mm"]["p90"]
                    for v in variants
                ),
            },
            indent=2,
        )
    )
    world.close()


if __name__ == "__main__":
    main()
