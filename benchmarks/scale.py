"""How big the twin's objects look to the head camera, beside the real set-up's.

    python benchmarks/scale.py [--seeds 0 1 2] [--size 224] [--input 32] [--hand-window 72]

Builds each action's scene (seeds as given, the nominal domain), renders the FINO-Net crop of the head camera
at `--size` px with PyBullet's segmentation mask, and measures every object's and every grain's visible
extent in pixels: the side of the square of its visible area (an object partly behind the arm or out of the
crop looks smaller). In the real FAILURE frames (224 px, ~2 mm per pixel) a target cup spans ~30 px, a held
cup 40-50 and a grain of ~9 mm 4-5 px: the real-scale twin's check is a cup within 25-50 px and a grain of
about 4 px.

Prints one JSON object: per object kind and role (`cup:primary`, `container:target`, ...) the number seen and
the min / median / max of their extent in px, the grains' likewise (the ones in view), and the crop's mm per
pixel on the table at the primary object. `network_input`: what the monitor reads, each view area-resized to
`--input` px: the crop (224 full-image px) and the window around the gripper (`--hand-window` full-image px),
their mm per pixel on the table and how many pixels a 10 mm grain and a 1 cm displacement span there (the
evidence's scale asks for 2 or more).
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict

import numpy as np

from twin.camera import CameraConfig, HeadCamera
from twin.labels import ACTIONS
from twin.robot import Baxter
from twin.scene import build_scene, sample_scene
from twin.world import World


def _extent_px(mask: np.ndarray) -> float:
    return math.sqrt(float(mask.sum()))


def measure(action: str, seed: int, size: int) -> tuple[dict[str, list[float]], list[float], float]:
    """({kind:role: [extent px]}, [grain extents px], mm per rendered px on the table at the primary object)."""
    with World() as world:
        robot = Baxter(world)
        scene = build_scene(world, sample_scene(action, None, seed))
        camera = HeadCamera(world, robot, CameraConfig(size=(size, size), segmentation=True))
        _, depth, seg = camera.render()
        body = seg & ((1 << 24) - 1)  # PyBullet packs the link index above bit 24
        extents: dict[str, list[float]] = defaultdict(list)
        for obj in scene.spec.objects:
            mask = body == world.body(obj.name)
            if mask.any():
                extents[f"{obj.kind}:{obj.role}"].append(_extent_px(mask))
        grains = [_extent_px(body == pid) for pid in scene.particles if (body == pid).any()]
        centre = np.array([*world.pose(scene.primary)[0][:2], scene.spec.table.top_z])
        uv, _ = camera.project(np.array([centre - [0.0, 0.05, 0.0], centre + [0.0, 0.05, 0.0]]))
        x0, _, x1, _ = camera.config.region
        mm_per_px = 100.0 / (float(np.linalg.norm(uv[1] - uv[0])) * size / (x1 - x0))  # 10 cm across the table
        return extents, grains, mm_per_px


def _stats(values: list[float]) -> dict:
    if not values:
        return {"n": 0}
    v = np.asarray(values)
    return {
        "n": int(v.size),
        "min": round(float(v.min()), 1),
        "median": round(float(np.median(v)), 1),
        "max": round(float(v.max()), 1),
    }


CROP_PX = 224
"""Side of the FINO-Net crop in the full 640x480 image."""
GRAIN_MM = 10.0


def _evidence(mm_per_px: list[float]) -> dict:
    """mm per px of a view as the network reads it, and a grain's and a 1 cm shift's size there, px."""
    return {
        "mm_per_px": _stats(mm_per_px),
        "grain_px": _stats([GRAIN_MM / m for m in mm_per_px]),
        "shift_1cm_px": _stats([10.0 / m for m in mm_per_px]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--size", type=int, default=224, help="rendered crop side, px")
    parser.add_argument("--input", type=int, default=32, help="side of each view in the network's input, px")
    parser.add_argument("--hand-window", type=int, default=72, help="side of the hand window, full-image px")
    args = parser.parse_args()
    for name in ("size", "input", "hand_window"):
        if getattr(args, name) < 8:
            parser.error(f"--{name.replace('_', '-')} must be at least 8 px, got {getattr(args, name)}")
    extents: dict[str, list[float]] = defaultdict(list)
    grains: list[float] = []
    scales: list[float] = []
    for action in ACTIONS:
        for seed in args.seeds:
            seen, seen_grains, mm_per_px = measure(action, seed, args.size)
            for key, values in seen.items():
                extents[key] += values
            grains += seen_grains
            scales.append(mm_per_px)
    print(
        json.dumps(
            {
                "size_px": args.size,
                "objects_px": {k: _stats(v) for k, v in sorted(extents.items())},
                "grains_px": _stats(grains),
                "mm_per_px": _stats(scales),
                "network_input": {
                    view: _evidence([m * args.size / CROP_PX * side / args.input for m in scales])
                    for view, side in (("crop", CROP_PX), ("hand_window", args.hand_window))
                },
                "real_set_up": {"cup_px": [25, 50], "grain_px": 4, "mm_per_px": 2},
            }
        )
    )


if __name__ == "__main__":
    main()
