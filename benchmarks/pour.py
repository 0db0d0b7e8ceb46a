"""A real-proportioned pour without the robot: does the content flow out over time, and does a stop end it?

    python benchmarks/pour.py [--grains 40 80 120] [--stop-fraction 0.4] [--seeds 0 1 2]

One cup of chickpea-like grains (an 8 cm mug, 10 cm tall, grains of 9 mm) is tilted over a 15 cm bowl about
its centre, driven on a tilt profile like the real robot's: quick to near the flow onset, slow while the
content flows, held, then back upright. A second run of the same scene is stopped once `--stop-fraction` of
the content is out: an immediate untilt on the wrist's emergency profile. The cup follows the profile by
velocity (its pose corrected every tick), so the grains feel a moving wall, not a teleported one.

The wrist's emergency profile: w2 at Baxter's URDF speed limit (4.0 rad/s, `urdf/baxter/baxter.urdf`),
reached in a tenth of a second (40 rad/s^2, as the twin's fast tilts assume; the URDF's 15 N m effort would
allow far more on a cup-sized load). The URDF states no acceleration limit.

Prints one JSON object, per grain count:
- `outflow`: the first grain out and 90% of the content out, in s and in degrees of tilt, and the window
  between them (a grain is out once it crosses the plane of the cup's mouth);
- `stop`: the tilt and time of the stop, and the time from the stop to the last grain that left after it;
- `spilled_fraction`: of the nominal pour's content, what came to rest outside the bowl;
- `wall_s_per_sim_s`: simulation cost (compare as a ratio to `python ../shared/tools/cpu-reference.py`);
and `worst`: per grain count, each of these at its worst over the seeds; `cpu_reference_s`: the reference
workload's seconds before and after the runs.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from reference import DEFAULT as REFERENCE
from reference import cpu_reference_s
from scipy.spatial.transform import Rotation

from twin import shapes
from twin.world import World

DT = 1.0 / 240.0


@dataclass(frozen=True)
class PourSetup:
    """The cup, its grains, the bowl and the tilt profile (metres, seconds, degrees)."""

    cup_outer_radius_m: float = 0.04
    cup_height_m: float = 0.10
    wall_m: float = 0.005
    grain_radius_m: float = 0.0045
    grain_mass_kg: float = 0.0005
    grain_friction: float = 0.4
    grain_rolling_friction: float = 0.01
    """A chickpea is no sphere: it stops rolling soon (at 0.001 grains rolled over an 18 cm bowl's far wall)."""
    grain_restitution: float = 0.05
    bowl_outer_radius_m: float = 0.09
    bowl_height_m: float = 0.06
    pour_height_m: float = 0.02
    """The upright cup's bottom above the bowl's rim."""
    aim_tilt_deg: float = 115.0
    """The bowl's centre lies under the cup's lip at this tilt (the middle of the flow) ..."""
    stream_throw_m: float = 0.015
    """... plus this far along the tilt: where grains leaving the lip land."""
    fast_deg_s: float = 115.0
    """Tilt speed to near the flow onset and back upright."""
    near_onset_deg: float = 60.0
    """Where the quick tilt hands over to the slow one."""
    flow_deg_s: float = 20.0
    """Tilt speed while the content flows."""
    max_tilt_deg: float = 135.0
    hold_s: float = 0.5
    accel_deg_s2: float = 600.0
    """Acceleration of the nominal profile."""
    emergency_deg_s: float = math.degrees(4.0)
    emergency_accel_deg_s2: float = math.degrees(40.0)
    settle_s: float = 1.5


class PourRig:
    """The scene in a headless world and the cup's tilt, one physics tick at a time."""

    def __init__(self, setup: PourSetup, grains: int, seed: int) -> None:
        self.s = s = setup
        self.world = World()
        client = self.world.client
        client.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=client.createCollisionShape(shapes.pybullet.GEOM_BOX, halfExtents=[1, 1, 0.01]),
            basePosition=[0.0, 0.0, -0.01],
        )
        inner = s.cup_outer_radius_m - s.wall_m
        bowl_x = self._lip_reach(math.radians(s.aim_tilt_deg)) + s.stream_throw_m
        self.bowl_xy = np.array([bowl_x, 0.0])
        self.bowl_inner_m = s.bowl_outer_radius_m - s.wall_m
        bowl_parts = shapes.hollow_cylinder_parts(s.bowl_outer_radius_m, s.bowl_height_m, s.wall_m, 24)
        shapes.create_compound(client, bowl_parts, 0.0, (bowl_x, 0.0, s.bowl_height_m / 2), 0.0, (0.9, 0.9, 0.9, 1))
        self.centre = np.array([0.0, 0.0, s.bowl_height_m + s.pour_height_m + s.cup_height_m / 2])
        cup_parts = shapes.hollow_cylinder_parts(s.cup_outer_radius_m, s.cup_height_m, s.wall_m, 16)
        self.cup = shapes.create_compound(client, cup_parts, 2.0, self.centre, 0.0, (0.8, 0.2, 0.2, 1))
        local = shapes.pack_spheres_in_cylinder(inner, s.cup_height_m - s.wall_m, s.grain_radius_m)
        if len(local) < grains:
            raise ValueError(f"{grains} grains do not fit the cup (it holds {len(local)})")
        rng = np.random.default_rng(seed)
        local = local[:grains] + rng.uniform(-2e-4, 2e-4, (grains, 3)) * [1, 1, 0]
        bottom = self.centre[2] - s.cup_height_m / 2 + s.wall_m
        sphere = client.createCollisionShape(shapes.pybullet.GEOM_SPHERE, radius=s.grain_radius_m)
        ids = client.createMultiBody(
            baseMass=s.grain_mass_kg,
            baseCollisionShapeIndex=sphere,
            basePosition=[0.0, 0.0, 0.0],
            batchPositions=(local + [0.0, 0.0, bottom]).tolist(),
            useMaximalCoordinates=True,
        )
        self.grains = list(ids) if isinstance(ids, (list, tuple)) else [ids]
        for g in self.grains:
            client.changeDynamics(
                g,
                -1,
                lateralFriction=s.grain_friction,
                rollingFriction=s.grain_rolling_friction,
                restitution=s.grain_restitution,
            )
        self.tilt, self.rate = 0.0, 0.0  # rad, rad/s
        self.out_at = np.full(grains, np.nan)
        self.out_tilt = np.full(grains, np.nan)
        self._hold(0.5)  # the grains settle in the upright cup

    def _lip_reach(self, tilt: float) -> float:
        """How far the lip lies beyond the cup's axis, along the tilt, at `tilt` (the cup turns about its centre)."""
        return 0.5 * self.s.cup_height_m * math.sin(tilt) + self.s.cup_outer_radius_m * math.cos(tilt)

    def step(self, target_rate: float, accel: float) -> None:
        """One tick: the tilt rate moves toward `target_rate` at `accel`, the cup follows, the grains are counted."""
        self.rate += float(np.clip(target_rate - self.rate, -accel * DT, accel * DT))
        self.tilt = max(0.0, self.tilt + self.rate * DT)
        client = self.world.client
        position, orientation = client.getBasePositionAndOrientation(self.cup)
        want = Rotation.from_euler("y", self.tilt)
        error = (want * Rotation.from_quat(orientation).inv()).as_rotvec()
        client.resetBaseVelocity(
            self.cup,
            linearVelocity=((self.centre - position) / DT).tolist(),
            angularVelocity=(np.array([0.0, self.rate, 0.0]) + error / DT).tolist(),
        )
        client.applyExternalForce(self.cup, -1, [0.0, 0.0, 2.0 * 9.81], list(position), 2)  # WORLD_FRAME
        self.world.step()
        self._count()

    def _count(self) -> None:
        position, orientation = self.world.client.getBasePositionAndOrientation(self.cup)
        rotation = Rotation.from_quat(orientation)
        points = np.array([self.world.client.getBasePositionAndOrientation(g)[0] for g in self.grains])
        local = rotation.inv().apply(points - np.asarray(position))
        newly = np.isnan(self.out_at) & (local[:, 2] > self.s.cup_height_m / 2)
        self.out_at[newly] = self.world.time_s
        self.out_tilt[newly] = math.degrees(self.tilt)

    def _hold(self, seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            self.step(0.0, 1e9)

    def in_bowl(self) -> np.ndarray:
        points = np.array([self.world.client.getBasePositionAndOrientation(g)[0] for g in self.grains])
        radial = np.hypot(*(points[:, :2] - self.bowl_xy).T)
        return (radial < self.bowl_inner_m) & (points[:, 2] < self.s.bowl_height_m)

    def pour(self, stop_fraction: float | None) -> dict:
        """The nominal profile, or stopped once `stop_fraction` of the content is out; returns what happened."""
        s = self.s
        fast, flow, accel = (math.radians(v) for v in (s.fast_deg_s, s.flow_deg_s, s.accel_deg_s2))
        start, stopped = self.world.time_s, None
        while self.tilt < math.radians(s.max_tilt_deg):
            if stop_fraction is not None and np.mean(~np.isnan(self.out_at)) >= stop_fraction:
                stopped = {"t_s": self.world.time_s - start, "tilt_deg": math.degrees(self.tilt)}
                break
            near = self.tilt < math.radians(s.near_onset_deg)
            self.step(fast if near else flow, accel)
        if stopped is None:
            self._hold(s.hold_s)
            rate, accel = -fast, accel
        else:
            rate, accel = -math.radians(s.emergency_deg_s), math.radians(s.emergency_accel_deg_s2)
        while self.tilt > 0.0:
            self.step(rate, accel)
        self.rate = 0.0
        self._hold(s.settle_s)
        return {"start_s": start, "stopped": stopped}


def _figures(rig: PourRig, start: float) -> dict:
    out = np.sort(rig.out_at[~np.isnan(rig.out_at)]) - start
    tilts = np.sort(rig.out_tilt[~np.isnan(rig.out_tilt)])
    n = len(rig.grains)
    if len(out) == 0:
        return {"grains_out": 0}
    k90 = math.ceil(0.9 * n) - 1
    figures = {
        "grains_out": int(len(out)),
        "first_out_s": round(float(out[0]), 3),
        "first_out_deg": round(float(tilts[0]), 1),
    }
    if len(out) > k90:
        figures |= {
            "out90_s": round(float(out[k90]), 3),
            "out90_deg": round(float(tilts[k90]), 1),
            "window_s": round(float(out[k90] - out[0]), 3),
            "window_deg": round(float(tilts[k90] - tilts[0]), 1),
        }
    return figures


def measure(grains: int, stop_fraction: float, seed: int, setup: PourSetup) -> dict:
    wall = time.perf_counter()
    rig = PourRig(setup, grains, seed)
    sim0 = rig.world.time_s
    run = rig.pour(None)
    nominal = _figures(rig, run["start_s"])
    spilled = float(np.mean(~rig.in_bowl() & ~np.isnan(rig.out_at)))
    sim_s = rig.world.time_s - sim0
    rig.world.close()
    wall_s = time.perf_counter() - wall

    rig = PourRig(setup, grains, seed)
    run = rig.pour(stop_fraction)
    stop = run["stopped"]
    if stop is not None:
        stop_t = run["start_s"] + stop["t_s"]
        after = rig.out_at[rig.out_at > stop_t]
        stop |= {
            "grains_out_at_stop": int(np.sum(rig.out_at <= stop_t)),
            "grains_out_after": int(len(after)),
            "flow_end_after_stop_s": round(float(after.max() - stop_t), 3) if len(after) else 0.0,
            "grains_out_total": int(np.sum(~np.isnan(rig.out_at))),
        }
        stop = {k: round(v, 3) if isinstance(v, float) else v for k, v in stop.items()}
    rig.world.close()
    return {
        "grains": grains,
        "seed": seed,
        "outflow": nominal,
        "spilled_fraction": round(spilled, 3),
        "stop": stop,
        "wall_s_per_sim_s": round(wall_s / sim_s, 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grains", type=int, nargs="+", default=[40, 80, 120])
    parser.add_argument("--stop-fraction", type=float, default=0.4, help="stop once this share of the content is out")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="scene seeds (grain jitter)")
    parser.add_argument(
        "--reference",
        type=Path,
        default=REFERENCE,
        help="the fixed PyBullet workload timed before and after the runs (skipped where the file is missing)",
    )
    args = parser.parse_args()
    if not 0.0 < args.stop_fraction < 1.0:
        parser.error(f"--stop-fraction must be in (0, 1), got {args.stop_fraction}")
    setup = PourSetup()
    reference = [cpu_reference_s(args.reference)]
    runs = [measure(n, args.stop_fraction, seed, setup) for n in args.grains for seed in args.seeds]
    reference.append(cpu_reference_s(args.reference))
    print(json.dumps({"setup": setup.__dict__, "runs": runs, "worst": _worst(runs), "cpu_reference_s": reference}))


def _worst(runs: list[dict]) -> dict:
    """Per grain count, the figures the goals bound, at their worst over the seeds."""
    out = {}
    for n in sorted({r["grains"] for r in runs}):
        mine = [r for r in runs if r["grains"] == n]
        out[str(n)] = {
            "window_s": min(r["outflow"].get("window_s", 0.0) for r in mine),
            "window_deg": min(r["outflow"].get("window_deg", 0.0) for r in mine),
            "flow_end_after_stop_s": max((r["stop"] or {}).get("flow_end_after_stop_s", 0.0) for r in mine),
            "spilled_fraction": max(r["spilled_fraction"] for r in mine),
            "wall_s_per_sim_s": max(r["wall_s_per_sim_s"] for r in mine),
        }
    return out


if __name__ == "__main__":
    main()
