"""How well does the head camera's perception step place an object? The corrective retry's measurement.

    python benchmarks/perception.py [--seeds 10] [--residual-deg 0 0.1 0.25] [--residual-mm 1.0] [--json]

For every action that moves an object the robot grasps or pushes (push, pick_place, put_in_container,
stack_tower) and `--seeds` scenes each, with the domain randomised as in the recovery env (the camera's mount
jitter included), it takes the still the corrective env takes before an attempt (`twin.perception.look`) and
looks for the object 3 cm from where it stands (a perception error the step must see through), the scene's
other objects told apart. Per calibration residual (`--residual-deg` sigma per axis, with `--residual-mm` of
position), it prints the object's horizontal error (median, 90th percentile, largest; mm), the error of its
top's height, and how many objects it did not find. The ground truth is the simulator's pose, which the step
never reads.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from twin.camera import CameraConfig, HeadCamera
from twin.domain import DomainConfig, sample_domain
from twin.execution import Execution
from twin.perception import locate, look

ACTIONS = ("push", "pick_place", "put_in_container", "stack_tower")
EXPECTED_OFF_M = (0.024, -0.018)  # 3 cm from the truth: where a faulty perception might have put it


def measure(seeds: int, residual_deg: float, residual_mm: float) -> dict:
    errors, heights, missing = [], [], 0
    for action in ACTIONS:
        for seed in range(seeds):
            domain = sample_domain(DomainConfig(), np.random.default_rng([seed, 1]))
            execution = Execution(action, seed, domain=domain)
            try:
                config = CameraConfig(calibration_residual_deg=residual_deg, calibration_residual_mm=residual_mm)
                camera = HeadCamera(execution.world, execution.robot, config, np.random.default_rng(seed), domain)
                truth = execution.true_targets
                centre = np.asarray(truth.object_position)
                others = [np.asarray(o["position"])[:2] for o in truth.obstacles + truth.extra]
                if execution.scene.target is not None:
                    others.append(np.asarray(truth.goal_position)[:2])
                seen = locate(look(camera), centre[:2] + EXPECTED_OFF_M, execution.context.table_z, exclude_xy=others)
                if seen is None:
                    missing += 1
                    continue
                errors.append(1000 * float(np.hypot(*(seen.position - centre[:2]))))
                heights.append(1000 * (seen.top_z - float(centre[2] + truth.object_size[2] / 2)))
            finally:
                execution.close()
    e, h = np.array(errors), np.array(heights)
    return {
        "residual_deg": residual_deg,
        "residual_mm": residual_mm,
        "objects": len(ACTIONS) * seeds,
        "not_found": missing,
        "xy_error_mm": {"median": round(float(np.median(e)), 1), "p90": round(float(np.percentile(e, 90)), 1)}
        | {"max": round(float(e.max()), 1)},
        "top_error_mm": {
            "median": round(float(np.median(h)), 1),
            "p90_abs": round(float(np.percentile(abs(h), 90)), 1),
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10, help="scenes per action")
    parser.add_argument("--residual-deg", type=float, nargs="+", default=[0.0, 0.1, 0.25])
    parser.add_argument("--residual-mm", type=float, default=CameraConfig.calibration_residual_mm)
    parser.add_argument("--json", action="store_true", help="one JSON object, not a table")
    args = parser.parse_args()
    rows = [measure(args.seeds, deg, args.residual_mm if deg else 0.0) for deg in args.residual_deg]
    if args.json:
        print(json.dumps({"benchmark": "perception", "rows": rows}))
        return
    print("| residual (deg, mm) | objects | not found | xy error median / p90 / max (mm) | top error median (mm) |")
    print("|---|---|---|---|---|")
    for r in rows:
        xy, top = r["xy_error_mm"], r["top_error_mm"]
        print(
            f"| {r['residual_deg']:g}, {r['residual_mm']:g} | {r['objects']} | {r['not_found']} | "
            f"{xy['median']} / {xy['p90']} / {xy['max']} | {top['median']} |"
        )


if __name__ == "__main__":
    main()
