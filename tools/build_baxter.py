"""Rebuild `urdf/baxter/` from example-robot-data's `baxter_description` (BSD).

What it does, and why:
- resolves every `package://example-robot-data/...` mesh path to a file beside the URDF,
  so PyBullet and Pinocchio load the same description with no ROS package path;
- converts the Collada meshes to OBJ (PyBullet loads OBJ ~25x faster than Collada) and
  decimates each sub-mesh with fast-simplification (340k -> ~45k triangles: a head-camera
  frame costs ~5x less), carrying each Collada material's colour into an MTL file, so the
  arm stays dark grey with red accents instead of turning white;
- writes a coarse copy of every visual mesh to `meshes_coarse/` (~14k triangles in all) that the
  headless twin renders its small head-camera frames with (a 64x64 crop cannot show the difference;
  the GUI and large frames use the fine meshes);
- keeps the upstream LICENSE beside the result and writes its provenance into README.md.

Run it after upgrading example-robot-data (needs the `assets` extra: trimesh, pycollada,
fast-simplification, lxml):

    python tools/build_baxter.py [--target-ratio 0.13] [--coarse-ratio 0.012] [--out urdf/baxter]
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import fast_simplification
import numpy as np
import trimesh

PACKAGE_PREFIX = "package://example-robot-data/robots/baxter_description/"
MIN_FACES = 300  # small parts keep enough triangles to stay recognisable
COARSE_MIN_FACES = 60


def find_source() -> Path:
    """The installed `baxter_description` folder (example-robot-data ships data only)."""
    for site in map(Path, sys.path):
        candidate = site / "cmeel.prefix/share/example-robot-data/robots/baxter_description"
        if (candidate / "urdf/baxter.urdf").is_file():
            return candidate
    raise SystemExit("example-robot-data is not installed: pip install example-robot-data")


def decimate(mesh: trimesh.Trimesh, ratio: float, min_faces: int = MIN_FACES) -> trimesh.Trimesh:
    target = max(min_faces, int(len(mesh.faces) * ratio))
    if target >= len(mesh.faces):
        return mesh
    points, faces = fast_simplification.simplify(
        mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32), target_reduction=1.0 - target / len(mesh.faces)
    )
    return trimesh.Trimesh(points, faces, process=True)


def convert(dae: Path, obj: Path, ratio: float, min_faces: int = MIN_FACES) -> tuple[int, int]:
    """Write `obj` (+ `.mtl`) from `dae`; returns (faces before, faces after)."""
    scene = trimesh.load(dae, force="scene")
    obj.parent.mkdir(parents=True, exist_ok=True)
    mtl_lines, obj_lines = [], [f"mtllib {obj.stem}.mtl"]
    before = after = 0
    offset = 1  # OBJ vertex indices are 1-based and global to the file
    for i, node in enumerate(scene.graph.nodes_geometry):
        transform, name = scene.graph[node]
        part = scene.geometry[name].copy()
        part.apply_transform(transform)
        colour = np.array([160, 160, 160, 255])
        material = getattr(part.visual, "material", None)
        if material is not None and getattr(material, "main_color", None) is not None:
            colour = np.asarray(material.main_color)
        elif part.visual.kind == "face":
            colour = np.asarray(part.visual.face_colors[0])
        before += len(part.faces)
        small = decimate(trimesh.Trimesh(part.vertices, part.faces, process=True), ratio, min_faces)
        after += len(small.faces)
        r, g, b = (colour[:3] / 255.0).round(4)
        mtl_lines += [f"newmtl m{i}", f"Kd {r} {g} {b}", f"Ka {r} {g} {b}", "Ks 0.1 0.1 0.1", "d 1.0", ""]
        obj_lines += [f"o part{i}", f"usemtl m{i}"]
        obj_lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in small.vertices]
        obj_lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in small.vertex_normals]
        obj_lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in small.faces + offset]
        offset += len(small.vertices)
    obj.with_suffix(".mtl").write_text("\n".join(mtl_lines) + "\n")
    obj.write_text("\n".join(obj_lines) + "\n")
    return before, after


def build(out: Path, ratio: float, coarse_ratio: float) -> None:
    source = find_source()
    tree = ET.parse(source / "urdf/baxter.urdf")
    out.mkdir(parents=True, exist_ok=True)
    converted: dict[str, str] = {}
    totals = np.zeros(2, dtype=int)
    coarse = 0
    for mesh in tree.iter("mesh"):
        uri = mesh.get("filename", "")
        if not uri.startswith(PACKAGE_PREFIX):
            raise SystemExit(f"unexpected mesh path in baxter.urdf: {uri}")
        relative = uri[len(PACKAGE_PREFIX) :]
        if relative not in converted:
            target = Path(relative).with_suffix(".obj")
            totals += convert(source / relative, out / target, ratio)
            coarse += convert(
                source / relative, out / "meshes_coarse" / target.relative_to("meshes"), coarse_ratio, COARSE_MIN_FACES
            )[1]
            converted[relative] = target.as_posix()
        mesh.set("filename", converted[relative])
    # Drop ROS-only elements that neither PyBullet nor Pinocchio uses.
    robot = tree.getroot()
    for tag in ("transmission", "gazebo"):
        for element in robot.findall(tag):
            robot.remove(element)
    ET.indent(tree)
    tree.write(out / "baxter.urdf", xml_declaration=True, encoding="utf-8")
    shutil.copy(source / "LICENSE", out / "LICENSE")
    digest = hashlib.sha256((source / "urdf/baxter.urdf").read_bytes()).hexdigest()[:16]
    (out / "README.md").write_text(
        "# Baxter description (derived)\n\n"
        "Derived from `baxter_description` of example-robot-data (upstream: Rethink Robotics'\n"
        "baxter_common), licensed BSD; see `LICENSE` beside this file, which applies to every\n"
        "file in this folder.\n\n"
        "Changes: mesh paths made relative; Collada meshes converted to OBJ/MTL (material\n"
        "colours kept) and decimated with fast-simplification "
        f"({totals[0]} -> {totals[1]} triangles, ratio {ratio}, at least {MIN_FACES} per part);\n"
        "`meshes_coarse/` holds the same meshes decimated further for small head-camera frames\n"
        f"({coarse} triangles, ratio {coarse_ratio}, at least {COARSE_MIN_FACES} per part);\n"
        "`<transmission>` and `<gazebo>` elements removed. Joints, links, inertias and\n"
        "collision primitives are unchanged, so the kinematics are the upstream ones.\n\n"
        f"Source URDF sha256 prefix: `{digest}`. Rebuild with `python tools/build_baxter.py`.\n"
    )
    print(f"wrote {out / 'baxter.urdf'}: {len(converted)} meshes, {totals[0]} -> {totals[1]} triangles")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "urdf/baxter")
    parser.add_argument(
        "--target-ratio", type=float, default=0.13, help="fraction of each sub-mesh's triangles to keep (default 0.13)"
    )
    parser.add_argument(
        "--coarse-ratio",
        type=float,
        default=0.012,
        help="the same for the coarse visual meshes of small camera frames (default 0.012)",
    )
    args = parser.parse_args()
    build(args.out, args.target_ratio, args.coarse_ratio)


if __name__ == "__main__":
    main()
