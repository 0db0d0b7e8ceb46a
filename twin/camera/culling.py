"""View-frustum culling of a body's visual shapes: robot links outside the view are hidden while a frame renders
(the image is unchanged; the decimated Baxter is most of the triangles)."""

from __future__ import annotations

import weakref
from collections.abc import Callable
from contextlib import contextmanager
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from twin.bullet import pybullet
from twin.camera.config import CameraConfig
from twin.world import World


class ShapeCuller:
    """Hides a body's visual shapes that lie entirely outside the view frustum while a frame renders.

    TinyRenderer skips shapes with alpha 0, so hiding is a colour change that is undone right after
    the render. The true colours are read once per World: after a per-shape colour change PyBullet's
    getVisualShapeData reports one colour for all shapes of that link, so it cannot be re-read.
    (Robot colours must therefore not be changed after the first camera on a World is made.)
    """

    def __init__(self, world: World, body_name: str) -> None:
        self.world, self.body_name, self.body = world, body_name, world.body(body_name)
        c = world.client
        self.base_name = c.getBodyInfo(self.body)[0].decode()
        visuals = _original_visuals(world, self.body)
        counts: dict[int, int] = {}
        self.shapes: list[tuple[int, int]] = []  # (link, shape index within the link)
        self.colours: list[list[float]] = []
        boxes, owners = [], []
        for v in visuals:
            index = counts[v[1]] = counts.get(v[1], -1) + 1
            shape_boxes = _bounding_boxes(v)
            if shape_boxes is not None:  # shapes of unknown extent are always drawn
                owners += [len(self.shapes)] * len(shape_boxes)
                boxes.append(shape_boxes)
                self.shapes.append((v[1], index))
                self.colours.append(list(v[7]))
        self.corners = np.concatenate(boxes) if boxes else np.zeros((0, 8, 3))  # (B, 8, 3), link frames
        self.owner = np.array(owners, dtype=int)  # (B,) shape of each box; a shape's boxes are consecutive
        self.box_counts = np.bincount(self.owner, minlength=len(self.shapes))  # (S,)
        self.links = sorted({link for link, _ in self.shapes if link >= 0})
        frame_of = {-1: 0, **{link: i + 1 for i, link in enumerate(self.links)}}  # base, then the links
        self.box_frame = np.array([frame_of[self.shapes[i][0]] for i in owners], dtype=int)  # (B,)
        self.shape_frame = np.array([frame_of[link] for link, _ in self.shapes], dtype=int)  # (S,)
        # One box around each shape's boxes: most shapes lie wholly outside the view, and one test settles them.
        self.shape_corners = np.array(
            [_box_corners(b.reshape(-1, 3).min(0), b.reshape(-1, 3).max(0)) for b in boxes]
        ).reshape(-1, 8, 3)  # (S, 8, 3)
        self._never_seen_key: bytes | None = None
        self._never_seen: list[int] = []

    def _to_optical(self, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per frame (base, then links): the rotation (F, 3, 3) and offset (F, 3) taking link coordinates,
        as row vectors, to the camera's optical frame."""
        base = self.world.link_pose(self.body_name, self.base_name)
        states = self.world.client.getLinkStates(self.body, self.links, computeForwardKinematics=True)
        origins = np.array([base[0], *(s[4] for s in states)])
        rotations = Rotation.from_quat([base[1], *(s[5] for s in states)]).as_matrix()
        return np.swapaxes(rotations, 1, 2) @ rotation, (origins - position) @ rotation

    @staticmethod
    def _optical(corners: np.ndarray, frames: np.ndarray, transform: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(N, 8, 3) corners, given in the link frames `frames` (N,), in the optical frame."""
        to_optical, offsets = transform
        return corners @ to_optical[frames] + offsets[frames][:, None, :]

    def outside(self, position: np.ndarray, rotation: np.ndarray, config: CameraConfig) -> list[int]:
        """Indices (into `self.shapes`) of the shapes whose bounding boxes are all outside the rendered frustum."""
        if not self.shapes:
            return []
        transform = self._to_optical(position, rotation)
        maybe = ~boxes_outside_view(self._optical(self.shape_corners, self.shape_frame, transform), config)
        boxes = np.repeat(maybe, self.box_counts)  # the boxes of the shapes that may show
        out = boxes_outside_view(self._optical(self.corners[boxes], self.box_frame[boxes], transform), config)
        seen = np.bincount(self.owner[boxes], weights=(~out).astype(float), minlength=len(self.shapes))
        return np.flatnonzero(seen == 0).tolist()

    def never_seen(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        config: CameraConfig,
        draw: Callable[[list[int]], tuple[np.ndarray, np.ndarray]],
    ) -> list[int]:
        """Indices of base shapes inside the frustum that no frame from this camera pose can show.

        TinyRenderer pays for every shape it is given, most for triangles near or behind the eye: the head
        around the camera costs ~1.8 ms of a 9 ms 64x64 frame and never shows. A base shape is fixed to the
        camera while the head is (frozen by default), so this is decided once per camera pose on the base:
        a shape is never seen when, drawn with nothing else nearer than its farthest corner, it adds no
        pixel (with no occluder in front of it only its own geometry hides it, and that does not change).
        `draw(hidden)` renders (rgb, depth) with the shapes `hidden` transparent.
        """
        base_position, base_orientation = self.world.link_pose(self.body_name, self.base_name)
        base_rotation = Rotation.from_quat(base_orientation).as_matrix()
        key = np.round(
            np.concatenate([base_rotation.T @ (position - base_position), (base_rotation.T @ rotation).ravel()]), 9
        ).tobytes()
        if key != self._never_seen_key:
            self._never_seen_key, self._never_seen = key, []
            outside = set(self.outside(position, rotation, config))
            candidates = [i for i, (link, _) in enumerate(self.shapes) if link == -1 and i not in outside]
            farthest = np.full(len(self.shapes), -np.inf)
            corners = self._optical(self.corners, self.box_frame, self._to_optical(position, rotation))
            np.maximum.at(farthest, self.owner, corners[..., 2].max(axis=1))
            hidden = list(range(len(self.shapes)))  # the arm too: it moves, and it may be near the eye now
            rgb, depth = draw(hidden)
            for i in candidates:
                if farthest[i] < depth.min():
                    rgb_i, depth_i = draw([j for j in hidden if j != i])
                    if np.array_equal(rgb_i, rgb) and np.array_equal(depth_i, depth):
                        self._never_seen.append(i)
        return list(self._never_seen)

    @contextmanager
    def hidden(self, indices: list[int]):
        """Within the block, the shapes `indices` are transparent; afterwards they have their true colours."""
        c = self.world.client
        for i in indices:
            c.changeVisualShape(self.body, self.shapes[i][0], shapeIndex=self.shapes[i][1], rgbaColor=[1, 1, 1, 0])
        try:
            yield
        finally:
            for i in indices:
                c.changeVisualShape(
                    self.body, self.shapes[i][0], shapeIndex=self.shapes[i][1], rgbaColor=self.colours[i]
                )


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box lo..hi, corner k taking lo or hi by bits 2, 1, 0 of k (x, y, z)."""
    return np.array([[(lo, hi)[(k >> 2) & 1][0], (lo, hi)[(k >> 1) & 1][1], (lo, hi)[k & 1][2]] for k in range(8)])


# Corners are numbered as in `_box_corners`; edges join corners one bit apart.
_BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1])


def boxes_outside_view(corners: np.ndarray, config: CameraConfig) -> np.ndarray:
    """Which boxes (B, 8, 3), given by their corners in the optical frame, cannot appear in the rendered region.

    The part of a box in front of the near plane is the hull of its corners there and of the points
    where its edges cross that plane; the box is outside when that part is empty, lies beyond the far
    plane, or projects to a rectangle that misses the region (conservative: a box kept may still be
    unseen, a box reported outside is never seen).
    """
    near = config.clip_near_m
    a, b = corners[:, _BOX_EDGES[:, 0]], corners[:, _BOX_EDGES[:, 1]]  # (B, 12, 3) edge end points
    crossing = (a[..., 2] - near) * (b[..., 2] - near) < 0
    t = np.where(crossing, (near - a[..., 2]) / np.where(crossing, b[..., 2] - a[..., 2], 1.0), 0.0)
    points = np.concatenate([corners, a + t[..., None] * (b - a)], axis=1)  # (B, 20, 3)
    valid = np.concatenate([corners[..., 2] >= near, crossing], axis=1)
    depth = np.where(valid, points[..., 2], 1.0)
    f, (cx, cy) = config.focal_px, config.principal_point
    u, v = cx + f * points[..., 0] / depth, cy + f * points[..., 1] / depth
    x0, y0, x1, y1 = config.render_region
    u_min, v_min = (np.where(valid, w, np.inf).min(axis=1) for w in (u, v))
    u_max, v_max = (np.where(valid, w, -np.inf).max(axis=1) for w in (u, v))
    beyond = np.all(corners[..., 2] > config.clip_far_m, axis=1)
    return ~valid.any(axis=1) | beyond | (u_max < x0) | (u_min > x1) | (v_max < y0) | (v_min > y1)


_MESH_CELLS = 3  # grid cells per axis when boxing a mesh (more: tighter culling, more boxes to test)


_VISUALS: "weakref.WeakKeyDictionary[World, dict[int, list]]" = weakref.WeakKeyDictionary()


def _original_visuals(world: World, body: int) -> list:
    """getVisualShapeData of `body` as first seen in this World (before any camera changed a colour)."""
    per_world = _VISUALS.setdefault(world, {})
    if body not in per_world:
        per_world[body] = world.client.getVisualShapeData(body)
    return per_world[body]


def _bounding_boxes(visual) -> np.ndarray | None:
    """(K, 8, 3) corners, in the link frame, of boxes that together hold one visual shape (None: unknown extent).

    A mesh gets up to `_MESH_CELLS`^3 boxes: its triangles are grouped by the cell of a grid over its
    bounding box that holds their centroid, and each group gets the box of its vertices, which hugs
    long, curved or L-shaped links far better than one box does. Read-only: the boxes of a shape are
    computed once per process (every episode's camera asks for the same robot's; ~50 ms each time).
    """
    return _shape_boxes(visual[2], tuple(visual[3]), visual[4], tuple(visual[5]), tuple(visual[6]))


@lru_cache(maxsize=None)
def _shape_boxes(geometry: int, dims: tuple, filename: bytes, pos: tuple, orn: tuple) -> np.ndarray | None:
    """`_bounding_boxes` of a visual shape given by its geometry, dimensions, mesh file and frame in the link."""
    dims = np.asarray(dims)
    if geometry == pybullet.GEOM_MESH:
        vertices, faces = _obj_mesh(filename.decode())
        if len(faces) == 0:
            return None
        vertices = vertices * dims  # dims: the mesh scale
        lo, hi = vertices.min(0), vertices.max(0)
        cell = np.clip(
            ((vertices[faces].mean(1) - lo) / np.maximum(hi - lo, 1e-9) * _MESH_CELLS).astype(int), 0, _MESH_CELLS - 1
        ) @ np.array([_MESH_CELLS**2, _MESH_CELLS, 1])
        groups = [vertices[faces[cell == k]].reshape(-1, 3) for k in np.unique(cell)]
        ranges = [(group.min(0), group.max(0)) for group in groups]
    elif geometry == pybullet.GEOM_BOX:
        ranges = [(-dims / 2, dims / 2)]  # dims: full extents
    elif geometry == pybullet.GEOM_SPHERE:
        ranges = [(-np.full(3, dims[0]), np.full(3, dims[0]))]
    elif geometry in (pybullet.GEOM_CYLINDER, pybullet.GEOM_CAPSULE):
        half = np.array([dims[1], dims[1], dims[0] / 2 + dims[1]])  # dims: length, radius (axis z)
        ranges = [(-half, half)]
    else:
        return None
    rotation = Rotation.from_quat(orn)
    boxes = []
    for lo, hi in ranges:
        margin = 1e-3 + 0.01 * np.linalg.norm(hi - lo)  # float slack at the region's border
        lo, hi = lo - margin, hi + margin
        boxes.append(np.asarray(pos) + rotation.apply(_box_corners(lo, hi)))
    boxes = np.array(boxes)
    boxes.flags.writeable = False  # shared by every camera of this process
    return boxes


@lru_cache(maxsize=None)
def _obj_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (F, 3) of a Wavefront OBJ file (polygons fanned; empty if unreadable)."""
    vertices, faces = [], []
    try:
        with open(path) as f:
            for line in f:
                if line.startswith("v "):
                    vertices.append(line.split()[1:4])
                elif line.startswith("f "):
                    corners = [int(item.split("/")[0]) for item in line.split()[1:]]
                    corners = [c - 1 if c > 0 else len(vertices) + c for c in corners]  # 1-based or relative
                    faces += [(corners[0], corners[i], corners[i + 1]) for i in range(1, len(corners) - 1)]
    except (OSError, ValueError):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    return np.array(vertices, dtype=float).reshape(-1, 3), np.array(faces, dtype=int).reshape(-1, 3)
