"""The tabletop scene: a seeded sampler of pure-data scene specs, and their construction in a `World`.

Task setting (the paper's): Baxter at a table with cups, boxes, blocks and open containers,
one of which may hold granular content; the objects of the action (primaries, a target) plus
secondary objects standing near them.

Randomisations: every size, pose, mass, friction, restitution, colour and material is drawn
from the ranges of `SceneConfig` by `sample_scene(action, config, seed)`; the same seed gives
the same `SceneSpec`, and `build_scene(world, spec)` the same bodies at the same poses.

Layout rules (all footprints are bounding circles on the table):
- every object lies inside the workspace rectangle (the right arm's reach, gripper down);
- any two objects keep `clearance_m` between their keep-out circles: the footprint, widened to
  the open fingers' reach (`FINGER_REACH_M`) for an object the gripper closes around;
- the nominal path of an action is a set of segments on the table (`nominal_path`):
  push: from the pre-push point behind the object to the goal; pick_place, pour,
  put_in_container, stack_tower: from each moved object to where it goes. Grasps and releases
  are vertical, so these segments are what the moved object (and the gripper) sweep;
- secondary objects keep `path_clearance_m` beyond the moved object's keep-out circle from
  every path segment (off the nominal motion), and lie within `secondary_gap_m` of a primary;
- pour: the target stands beside the source cup as seen from the shoulder, and secondaries keep
  out of the corridor behind the cup where the side grasp's wrist comes down (`side_grasp_corridor_m`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from twin import shapes
from twin.bullet import pybullet
from twin.domain import Domain, apply_table_appearance
from twin.labels import ACTIONS
from twin.robot import FINGER_REACH_M, GRIPPER_GAP_OPEN_M
from twin.targets import Targets
from twin.world import PhysicsError, World

KINDS = ("block", "box", "cup", "container")
ROLES = ("primary", "target", "secondary")
MATERIALS = ("wood", "plastic", "ceramic", "glass", "metal", "cardboard", "rubber", "grain")

FLOOR_MATERIAL = "plastic"
"""The floor (z = 0) is vinyl-like: what spilled grain and dropped objects land on beyond the table."""


class SceneError(ValueError):
    """A scene that cannot be sampled from its config; the message names the `SceneConfig` field at fault."""


Range = tuple[float, float]
RGB = tuple[float, float, float]


@dataclass
class SceneConfig:
    """Ranges every scene is drawn from (uniform within each range; units in the names)."""

    # --- table -----------------------------------------------------------------------
    table_top_z_m: Range = (0.626, 0.626)
    """Height of the table top above the floor (the world geometry assumes 0.626)."""
    table_depth_m: Range = (0.75, 0.85)
    """Table extent along x (away from the robot)."""
    table_width_m: Range = (1.10, 1.30)
    """Table extent along y."""
    table_front_x_m: Range = (0.44, 0.46)
    """x of the table edge nearest the robot (Baxter's pedestal reaches x ~ 0.42)."""
    table_center_y_m: Range = (-0.25, -0.15)
    """y of the table centre (the workspace is on the robot's right)."""
    table_thickness_m: float = 0.04
    """Thickness of the table top slab."""
    table_colors: tuple[RGB, ...] = ((0.62, 0.45, 0.30), (0.75, 0.60, 0.42), (0.85, 0.85, 0.82), (0.45, 0.45, 0.48))
    """Palette of table colours (wood tones, white, grey)."""
    table_friction: Range = (0.4, 0.7)
    """Lateral friction of the table top."""

    # --- workspace -------------------------------------------------------------------
    workspace_x_m: Range = (0.50, 0.76)
    """x extent of the region where objects stand (the right arm's reach with the gripper down)."""
    workspace_y_m: Range = (-0.48, 0.04)
    """y extent of the region where objects stand."""

    # --- object sizes ----------------------------------------------------------------
    max_grasp_width_m: float = 0.038
    """Widest object the gripper is asked to grasp: the finger gap opens 46.2 mm, minus 4 mm a side for misalignment."""
    block_side_m: Range = (0.025, 0.035)
    """Side of a cube block (graspable: <= max_grasp_width_m)."""
    base_block_side_m: Range = (0.040, 0.050)
    """Side of the base block of a tower (not grasped, so it may be wider)."""
    box_width_m: Range = (0.028, 0.035)
    """Narrow side of a box, along its local x axis: the side the gripper closes across."""
    box_length_m: Range = (0.045, 0.070)
    """Long side of a box, along its local y axis."""
    box_height_m: Range = (0.030, 0.055)
    """Height of a box."""
    cup_radius_m: Range = (0.030, 0.040)
    """Outer radius (polygon apothem) of a secondary cup."""
    cup_height_m: Range = (0.070, 0.100)
    """Height of a secondary cup."""
    source_cup_radius_m: Range = (0.0160, 0.0175)
    """Outer radius of the pouring cup; its widest extent (2 x circumradius) must be <= max_grasp_width_m."""
    source_cup_height_m: Range = (0.075, 0.090)
    """Height of the pouring cup."""
    container_radius_m: Range = (0.050, 0.065)
    """Outer radius of an open container (bowl): pour target, put-in-container target."""
    container_height_m: Range = (0.040, 0.060)
    """Height of an open container."""
    wall_m: Range = (0.004, 0.005)
    """Wall and bottom thickness of cups and containers (>= 4 mm so particles do not tunnel)."""
    cup_walls: int = 12
    """Number of wall boxes around a cup or container (a multiple of 4)."""
    yaw_rad: Range = (-math.pi / 4, math.pi / 4)
    """Yaw of blocks and boxes on the table (cups and containers are symmetric)."""

    # --- masses and surfaces -----------------------------------------------------------
    block_mass_kg: Range = (0.02, 0.05)
    """Mass of a block (the base block too)."""
    box_mass_kg: Range = (0.03, 0.08)
    """Mass of a box."""
    cup_mass_kg: Range = (0.05, 0.12)
    """Mass of an empty cup (the pouring cup too)."""
    container_mass_kg: Range = (0.10, 0.25)
    """Mass of an empty container."""
    lateral_friction: Range = (0.5, 0.9)
    """Lateral (Coulomb) friction of objects."""
    rolling_friction: Range = (0.0, 0.0005)
    """Rolling friction of objects."""
    spinning_friction: Range = (0.0, 0.001)
    """Spinning (torsional) friction of objects."""
    restitution: Range = (0.0, 0.2)
    """Restitution of objects."""
    object_colors: tuple[RGB, ...] = (
        (0.80, 0.15, 0.15),
        (0.15, 0.55, 0.20),
        (0.15, 0.30, 0.80),
        (0.90, 0.75, 0.10),
        (0.55, 0.20, 0.65),
        (0.95, 0.50, 0.10),
        (0.10, 0.65, 0.70),
        (0.90, 0.90, 0.90),
        (0.20, 0.20, 0.22),
    )
    """Palette of object colours; each object gets one, jittered by `color_jitter`."""
    color_jitter: float = 0.05
    """Uniform per-channel jitter added to a palette colour."""
    materials: dict[str, tuple[str, ...]] = field(
        default_factory=lambda: {
            "block": ("wood", "plastic", "rubber"),
            "box": ("cardboard", "wood", "plastic"),
            "cup": ("ceramic", "glass", "plastic", "metal"),
            "container": ("plastic", "metal", "ceramic", "glass"),
        }
    )
    """Materials (for sound) each kind of object is drawn from."""

    # --- layout ----------------------------------------------------------------------
    clearance_m: float = 0.02
    """Minimum gap between any two objects' footprints."""
    secondary_count: tuple[int, int] = (0, 3)
    """Number of secondary objects, inclusive range."""
    secondary_kinds: tuple[str, ...] = ("cup", "box", "block")
    """Kinds a secondary object is drawn from."""
    secondary_gap_m: Range = (0.03, 0.12)
    """Gap between a secondary object's footprint and the nearest primary's (min, max)."""
    path_clearance_m: float = 0.04
    """Gap between a secondary's footprint and the moved object's swept corridor."""
    push_kinds: tuple[str, ...] = ("box", "block")
    """Kinds the pushed object is drawn from."""
    push_distance_m: Range = (0.08, 0.15)
    """Distance from the pushed object to the goal centre."""
    push_approach_m: float = 0.05
    """Room behind the pushed object's footprint for the gripper to come down (pre-push point)."""
    push_yaw_jitter_rad: float = 0.15
    """The pushed face's normal is the push heading plus up to this much."""
    goal_radius_m: float = 0.03
    """Tolerance radius of the push goal and the place target."""
    place_kinds: tuple[str, ...] = ("block", "box")
    """Kinds the picked-and-placed object is drawn from."""
    place_distance_m: Range = (0.12, 0.25)
    """Distance from the picked object to its target pose."""
    transfer_distance_m: Range = (0.12, 0.22)
    """Distance from a moved object (cup to pour, object to put in, block to stack) to its target."""
    stack_count: tuple[int, int] = (1, 2)
    """Blocks to stack on the base block, inclusive range."""
    shoulder_x_m: float = 0.064
    """x of the right arm's shoulder on the table plane (the pour's side grasp comes from there)."""
    shoulder_y_m: float = -0.259
    """y of the right arm's shoulder."""
    side_grasp_angle_rad: float = 1.4
    """Pour: the angle at the source cup between the shoulder and the target is at least this, so the
    wrist's approach corridor behind the cup stays clear of the target."""
    side_grasp_corridor_m: tuple[float, float] = (0.08, 0.32)
    """Pour: secondary objects keep clear of the line from the source cup towards the shoulder between
    these distances behind the cup: the side grasp's wrist and forearm come down there."""
    side_grasp_corridor_radius_m: float = 0.07
    """Pour: half width of that corridor (the wrist is a cylinder of radius 6.3 cm)."""
    release_margin_m: float = 0.01
    """Put-in-container: the object's footprint stays this far inside the container's inner wall."""

    # --- granular content ------------------------------------------------------------
    particle_count: tuple[int, int] = (12, 16)
    """Particles in the pouring cup, inclusive range. Piled in the cup each costs ~7 ms of CPU per
    simulated second at 50 solver iterations (~4 ms at 20); the default keeps the pour >= 5x real time."""
    particle_radius_m: Range = (0.004, 0.004)
    """Particle radius (8 mm spheres: chickpea-sized)."""
    particle_mass_kg: Range = (0.0004, 0.0008)
    """Mass of one particle."""
    particle_friction: Range = (0.3, 0.5)
    """Lateral friction of particles."""
    particle_rolling_friction: Range = (0.0005, 0.002)
    """Rolling friction of particles (without it spheres roll off the table forever); no spinning friction,
    which would add a solver row per contact for no visible effect."""
    particle_restitution: Range = (0.05, 0.15)
    """Restitution of particles."""
    particle_colors: tuple[RGB, ...] = ((0.86, 0.74, 0.50), (0.95, 0.93, 0.85), (0.65, 0.25, 0.15), (0.35, 0.55, 0.20))
    """Palette of grain colours (chickpea, rice, lentil, pea)."""
    target_fill_max: float = 0.5
    """The nominal content fills at most this fraction of what the pour target holds."""

    # --- sampling ----------------------------------------------------------------------
    tries_per_object: int = 200
    """Placement attempts for one object before the scene is redrawn."""
    scene_tries: int = 20
    """Scene redraws before `SceneError`."""


# ============================================================================= spec (pure data)
@dataclass
class TableSpec:
    size: tuple[float, float, float]
    """Top slab extents (x, y, thickness), m."""
    x: float
    """World x of the table centre."""
    y: float
    """World y of the table centre."""
    top_z: float
    """World z of the table's upper face."""
    color: tuple[float, float, float, float]
    lateral_friction: float
    restitution: float = 0.0
    material: str = "wood"
    texture: str = "plain"
    """Table-top pattern (`twin.domain.TEXTURES`), drawn by the domain randomisation."""
    texture_contrast: float = 0.0
    texture_tiles: int = 8
    texture_seed: int = 0

    def appearance(self) -> Domain:
        """The table part of a `Domain`, for `twin.domain.apply_table_appearance`."""
        return Domain(
            table_rgb=tuple(self.color[:3]),
            table_texture=self.texture,
            table_texture_contrast=self.texture_contrast,
            table_texture_tiles=self.texture_tiles,
            table_texture_seed=self.texture_seed,
        )


@dataclass
class ObjectSpec:
    name: str
    kind: str
    """block | box | cup | container."""
    role: str
    """primary (moved by the action) | target (where it goes) | secondary (bystander)."""
    size: tuple[float, float, float]
    """Bounding-box extents in the object's frame (x, y, z), m; for a box x is the narrow (grasp) side."""
    wall: float
    """Wall and bottom thickness of a cup or container; 0 for solid objects."""
    x: float
    y: float
    z: float
    """World position of the bounding-box centre (= centre of mass = the body's base frame)."""
    yaw: float
    """Rotation about world z, rad."""
    mass: float
    lateral_friction: float
    rolling_friction: float
    spinning_friction: float
    restitution: float
    color: tuple[float, float, float, float]
    material: str
    n_walls: int = 0
    """Wall boxes of a cup or container; 0 for solid objects."""

    @property
    def hollow(self) -> bool:
        return self.kind in ("cup", "container")

    @property
    def footprint_radius(self) -> float:
        """Radius of the circle that covers the object on the table."""
        if self.hollow:
            return shapes.polygon_circumradius(0.5 * self.size[0], self.n_walls)
        return 0.5 * math.hypot(self.size[0], self.size[1])

    @property
    def grasp_width(self) -> float:
        """Width between the fingers when grasped across its narrow side (cups: across the corners)."""
        return 2.0 * self.footprint_radius if self.hollow else min(self.size[0], self.size[1])

    @property
    def inner_radius(self) -> float:
        """Inner apothem of a cup or container (0 for solids)."""
        return 0.5 * self.size[0] - self.wall if self.hollow else 0.0

    @property
    def inner_depth(self) -> float:
        """Depth from the rim to the inner bottom of a cup or container (0 for solids)."""
        return self.size[2] - self.wall if self.hollow else 0.0

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)


@dataclass
class GoalSpec:
    """Where the primary should end up (push: a region; pick_place: a pose), world frame."""

    x: float
    y: float
    z: float
    """Height of the object's centre when it stands there."""
    yaw: float
    radius: float
    """Tolerance on the object's final (x, y), m."""
    start_x: float | None = None
    """Push only: the pre-push point behind the object, where the gripper comes down."""
    start_y: float | None = None


@dataclass
class ParticleSpec:
    """Granular content: identical spheres stacked in `container` at build time."""

    container: str
    count: int
    radius: float
    mass: float
    lateral_friction: float
    rolling_friction: float
    spinning_friction: float
    restitution: float
    color: tuple[float, float, float, float]
    material: str = "grain"


@dataclass
class SceneSpec:
    """Everything needed to rebuild a scene exactly; JSON-serialisable through `to_dict`."""

    action: str
    seed: int | None
    table: TableSpec
    objects: list[ObjectSpec]
    """Primaries (in the order the action handles them), then the target, then the secondaries."""
    goal: GoalSpec | None = None
    """push / pick_place: the goal region or target pose of the primary; None for the others."""
    particles: ParticleSpec | None = None
    """pour: the content of the source cup; None for the others."""

    def by_role(self, role: str) -> list[ObjectSpec]:
        return [o for o in self.objects if o.role == role]

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object named {name!r} in the scene; objects: {[o.name for o in self.objects]}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "SceneSpec":
        try:
            return cls(
                action=data["action"],
                seed=data["seed"],
                table=_from_dict(TableSpec, data["table"]),
                objects=[_from_dict(ObjectSpec, o) for o in data["objects"]],
                goal=_from_dict(GoalSpec, data["goal"]) if data.get("goal") else None,
                particles=_from_dict(ParticleSpec, data["particles"]) if data.get("particles") else None,
            )
        except (KeyError, TypeError) as error:
            raise ValueError(f"scene spec dict is malformed: {error}") from error


def _from_dict(cls, data: dict):
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def keepout_radius(action: str, obj: ObjectSpec) -> float:
    """Radius around `obj` that other objects keep `clearance_m` away from.

    Its footprint; for an object the gripper closes around (the primaries of every action but
    push, and the base block a block is released onto) at least `FINGER_REACH_M`.
    """
    gripped = (obj.role == "primary" and action != "push") or (action == "stack_tower" and obj.role == "target")
    return max(obj.footprint_radius, FINGER_REACH_M) if gripped else obj.footprint_radius


def nominal_path(spec: SceneSpec) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The segments (start xy, end xy, half width) the moved objects sweep on the table.

    The half width is the moved object's keep-out radius (with the fingers around it);
    secondaries stay `path_clearance_m` beyond it.
    """
    primaries = spec.by_role("primary")
    if spec.action in ("push", "pick_place"):
        obj, goal = primaries[0], spec.goal
        start = (goal.start_x, goal.start_y) if spec.action == "push" else (obj.x, obj.y)
        return [(np.array(start), np.array((goal.x, goal.y)), keepout_radius(spec.action, obj))]
    target = spec.by_role("target")[0]
    return [(np.array((o.x, o.y)), np.array((target.x, target.y)), keepout_radius(spec.action, o)) for o in primaries]


# ============================================================================= sampler
def sample_scene(
    action: str, config: SceneConfig | None, rng_or_seed: int | np.random.Generator, domain: Domain | None = None
) -> SceneSpec:
    """Draw the scene of one `action` from `config` (None: the defaults); the same seed gives the same spec.

    `rng_or_seed`: an int seed (stored in `SceneSpec.seed`) or a numpy Generator the caller
    owns (the spec's seed is then None; store the spec itself to rebuild the scene).

    With a `domain` (twin.domain), object i (its index in `SceneSpec.objects`) takes
    `domain.object_rgb(i)` and its size, mass and friction are scaled by `domain.object_scales(i)`
    before it is placed (so clearances hold for the scaled sizes; graspable widths are then
    capped at `max_grasp_width_m`), and the table takes the domain's colour and texture.

    Raises `SceneError` (naming the `SceneConfig` field) when the objects cannot be placed
    within `scene_tries` redraws, and `ValueError` for an unknown action.
    """
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; valid: {ACTIONS}")
    config = config or SceneConfig()
    _validate(config)
    if isinstance(rng_or_seed, np.random.Generator):
        rng, seed = rng_or_seed, None
    else:
        rng, seed = np.random.default_rng(rng_or_seed), rng_or_seed
    rejections: dict[str, int] = {}
    last: SceneError | None = None
    for _ in range(config.scene_tries):
        try:
            return _Sampler(action, config, rng, seed, rejections, domain).sample()
        except _Retry as retry:
            last = retry.error
    # Name every field that rejected about as often as the worst one: together they leave no room.
    top = max(rejections.values(), default=0)
    culprits = [f for f, n in sorted(rejections.items(), key=lambda kv: -kv[1]) if n >= 0.5 * top] or ["workspace_x_m"]
    raise SceneError(
        f"{' / '.join(f'SceneConfig.{f}' for f in culprits)} leave no room for the {action} scene after "
        f"{config.scene_tries} redraws ({last}); rejections by field: {rejections}"
    )


class _Retry(Exception):
    def __init__(self, error: str) -> None:
        self.error = error


def _validate(config: SceneConfig) -> None:
    """Ranges are ordered and positive, graspable sizes fit the gripper, the workspace fits the table."""
    for f in fields(config):
        value = getattr(config, f.name)
        if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
            if value[0] > value[1]:
                raise SceneError(f"SceneConfig.{f.name} = {value}: lower bound above upper bound")
            if (
                f.name.endswith(("_m", "_kg"))
                and f.name not in ("table_center_y_m", "workspace_y_m", "workspace_x_m")
                and value[0] <= 0
            ):
                raise SceneError(f"SceneConfig.{f.name} = {value} must be positive")
    graspable = {
        "block_side_m": config.block_side_m[1],
        "box_width_m": config.box_width_m[1],
        "source_cup_radius_m": 2 * shapes.polygon_circumradius(config.source_cup_radius_m[1], config.cup_walls),
    }
    for name, width in graspable.items():
        if width > config.max_grasp_width_m:
            raise SceneError(
                f"SceneConfig.{name} allows objects {width * 1000:.1f} mm wide, above max_grasp_width_m "
                f"({config.max_grasp_width_m * 1000:.1f} mm; the gripper opens {GRIPPER_GAP_OPEN_M * 1000:.1f} mm)"
            )
    if config.max_grasp_width_m >= GRIPPER_GAP_OPEN_M:
        raise SceneError(
            f"SceneConfig.max_grasp_width_m = {config.max_grasp_width_m} is not below the "
            f"gripper's open finger gap {GRIPPER_GAP_OPEN_M} m"
        )
    if config.cup_walls < 8 or config.cup_walls % 4:
        raise SceneError(f"SceneConfig.cup_walls = {config.cup_walls} must be a multiple of 4, >= 8")
    if config.wall_m[0] < 0.004:
        raise SceneError(f"SceneConfig.wall_m = {config.wall_m}: walls under 4 mm let particles tunnel")
    lo, hi = config.secondary_count
    if not 0 <= lo <= hi:
        raise SceneError(f"SceneConfig.secondary_count = {config.secondary_count} must satisfy 0 <= min <= max")
    if not 1 <= config.stack_count[0] <= config.stack_count[1]:
        raise SceneError(f"SceneConfig.stack_count = {config.stack_count} must satisfy 1 <= min <= max")
    if not 1 <= config.particle_count[0] <= config.particle_count[1]:
        raise SceneError(f"SceneConfig.particle_count = {config.particle_count} must satisfy 1 <= min <= max")
    for name in ("secondary_kinds", "push_kinds", "place_kinds"):
        bad = [k for k in getattr(config, name) if k not in KINDS]
        if bad or not getattr(config, name):
            raise SceneError(f"SceneConfig.{name} = {getattr(config, name)}: kinds must be non-empty, from {KINDS}")
    for kind in KINDS:
        bad = [m for m in config.materials.get(kind, ()) if m not in MATERIALS]
        if kind not in config.materials or not config.materials[kind] or bad:
            raise SceneError(f"SceneConfig.materials[{kind!r}] must be a non-empty tuple from {MATERIALS}")
    # The workspace must lie on the smallest table the ranges allow.
    front = config.table_front_x_m[1]
    back = config.table_front_x_m[0] + config.table_depth_m[0]
    if config.workspace_x_m[0] < front or config.workspace_x_m[1] > back:
        raise SceneError(
            f"the table (SceneConfig.table_front_x_m, SceneConfig.table_depth_m) does not cover "
            f"SceneConfig.workspace_x_m = {config.workspace_x_m}: it surely spans x in [{front:.3f}, {back:.3f}]"
        )
    half_w = 0.5 * config.table_width_m[0]
    y_lo = config.table_center_y_m[1] - half_w
    y_hi = config.table_center_y_m[0] + half_w
    if config.workspace_y_m[0] < y_lo or config.workspace_y_m[1] > y_hi:
        raise SceneError(
            f"the table (SceneConfig.table_center_y_m, SceneConfig.table_width_m) does not cover "
            f"SceneConfig.workspace_y_m = {config.workspace_y_m}: it surely spans y in [{y_lo:.3f}, {y_hi:.3f}]"
        )


class _Sampler:
    """One attempt at a scene; raises `_Retry` when an object finds no place."""

    def __init__(
        self, action: str, config: SceneConfig, rng: np.random.Generator, seed, rejections: dict, domain: Domain | None
    ) -> None:
        self.action, self.c, self.rng, self.seed, self.rejections = action, config, rng, seed, rejections
        self.domain = domain
        self.made = 0  # objects drawn so far: the index `domain` draws are looked up by
        self.objects: list[ObjectSpec] = []
        self.occupied: list[tuple[float, float, float]] = []  # (x, y, keep-out radius), goal areas included

    # --- draws -----------------------------------------------------------------------
    def u(self, bounds) -> float:
        return float(self.rng.uniform(bounds[0], bounds[1]))

    def color(self, palette) -> tuple[float, float, float, float]:
        base = np.asarray(palette[int(self.rng.integers(len(palette)))], dtype=float)
        jitter = self.rng.uniform(-self.c.color_jitter, self.c.color_jitter, 3)
        return (*np.clip(base + jitter, 0.0, 1.0).round(6).tolist(), 1.0)

    def make(self, kind: str, role: str, name: str, source_cup: bool = False, base: bool = False) -> ObjectSpec:
        """Draw an object's size and surface (its pose comes later)."""
        c = self.c
        wall, n_walls = 0.0, 0
        if kind == "block":
            side = self.u(c.base_block_side_m if base else c.block_side_m)
            size = (side, side, side)
            mass = self.u(c.block_mass_kg)
        elif kind == "box":
            size = (self.u(c.box_width_m), self.u(c.box_length_m), self.u(c.box_height_m))
            mass = self.u(c.box_mass_kg)
        else:
            if kind == "cup":
                radius_range, height_range = (
                    (c.source_cup_radius_m, c.source_cup_height_m) if source_cup else (c.cup_radius_m, c.cup_height_m)
                )
                mass = self.u(c.cup_mass_kg)
            else:
                radius_range, height_range, mass = (
                    c.container_radius_m,
                    c.container_height_m,
                    self.u(c.container_mass_kg),
                )
            radius, height = self.u(radius_range), self.u(height_range)
            size, wall, n_walls = (2 * radius, 2 * radius, height), self.u(c.wall_m), c.cup_walls
        lateral_friction, color = self.u(c.lateral_friction), self.color(c.object_colors)
        if self.domain is not None:
            size_scale, mass_scale, friction_scale = self.domain.object_scales(self.made)
            size = tuple(s * size_scale for s in size)
            mass, lateral_friction = mass * mass_scale, lateral_friction * friction_scale
            color = (*self.domain.object_rgb(self.made, color[:3]), 1.0)
            size = self.cap_grasp_width(kind, size, source_cup, base)
        self.made += 1
        materials = c.materials[kind]
        return ObjectSpec(
            name=name,
            kind=kind,
            role=role,
            size=tuple(round(s, 6) for s in size),
            wall=round(wall, 6),
            x=0.0,
            y=0.0,
            z=0.0,
            yaw=0.0,
            mass=round(mass, 6),
            lateral_friction=round(lateral_friction, 6),
            rolling_friction=self.u(c.rolling_friction),
            spinning_friction=self.u(c.spinning_friction),
            restitution=self.u(c.restitution),
            color=tuple(round(v, 6) for v in color),
            material=materials[int(self.rng.integers(len(materials)))],
            n_walls=n_walls,
        )

    def cap_grasp_width(self, kind: str, size: tuple, source_cup: bool, base: bool) -> tuple:
        """Shrink a scaled graspable object back under `max_grasp_width_m` (keeping its proportions)."""
        limit = self.c.max_grasp_width_m
        if kind == "block" and not base:
            width = size[0]
        elif kind == "box":
            width = min(size[0], size[1])
        elif kind == "cup" and source_cup:
            width = 2 * shapes.polygon_circumradius(0.5 * size[0], self.c.cup_walls)
        else:
            return size
        return size if width <= limit else tuple(s * limit / width for s in size)

    # --- placement ---------------------------------------------------------------------
    def reject(self, field_name: str) -> bool:
        self.rejections[field_name] = self.rejections.get(field_name, 0) + 1
        return False

    def inside(self, x: float, y: float, r: float) -> bool:
        c = self.c
        if not (c.workspace_x_m[0] + r <= x <= c.workspace_x_m[1] - r):
            return self.reject("workspace_x_m")
        if not (c.workspace_y_m[0] + r <= y <= c.workspace_y_m[1] - r):
            return self.reject("workspace_y_m")
        return True

    def free(self, x: float, y: float, r: float) -> bool:
        for ox, oy, orad in self.occupied:
            if math.hypot(x - ox, y - oy) < r + orad + self.c.clearance_m:
                return self.reject("clearance_m")
        return True

    def fits_workspace(self, r: float, what: str) -> None:
        for name, (lo, hi) in (("workspace_x_m", self.c.workspace_x_m), ("workspace_y_m", self.c.workspace_y_m)):
            if hi - lo < 2 * r:
                raise SceneError(
                    f"SceneConfig.{name} = {(lo, hi)} is too small for {what} {2 * r * 1000:.0f} mm across"
                )

    def keepout(self, obj: ObjectSpec) -> float:
        return keepout_radius(self.action, obj)

    def place(self, obj: ObjectSpec, x: float, y: float, yaw: float) -> ObjectSpec:
        obj.x, obj.y, obj.yaw = round(x, 6), round(y, 6), round(yaw, 6)
        obj.z = round(self.table.top_z + 0.5 * obj.size[2], 6)
        self.objects.append(obj)
        self.occupied.append((obj.x, obj.y, self.keepout(obj)))
        return obj

    def anywhere(self, obj: ObjectSpec) -> tuple[float, float]:
        """A free spot in the workspace for `obj` (its footprint inside, its keep-out clear of the others)."""
        r = obj.footprint_radius
        self.fits_workspace(r, f"a {obj.kind}")
        c = self.c
        for _ in range(c.tries_per_object):
            x, y = (
                self.u((c.workspace_x_m[0] + r, c.workspace_x_m[1] - r)),
                self.u((c.workspace_y_m[0] + r, c.workspace_y_m[1] - r)),
            )
            if self.free(x, y, self.keepout(obj)):
                return x, y
        raise _Retry(f"no free spot for {obj.name}")

    def near(
        self,
        anchor: tuple[float, float],
        distance: tuple[float, float],
        obj: ObjectSpec,
        what: str,
        check=lambda x, y: True,
    ) -> tuple[float, float]:
        """A free spot for `obj` at a distance in `distance` from `anchor`, inside the workspace."""
        for _ in range(self.c.tries_per_object):
            d, a = self.u(distance), self.u((-math.pi, math.pi))
            x, y = anchor[0] + d * math.cos(a), anchor[1] + d * math.sin(a)
            if self.inside(x, y, obj.footprint_radius) and self.free(x, y, self.keepout(obj)) and check(x, y):
                return x, y
        raise _Retry(f"no free spot for {what}")

    # --- the scene ---------------------------------------------------------------------
    def sample(self) -> SceneSpec:
        c = self.c
        depth, width = self.u(c.table_depth_m), self.u(c.table_width_m)
        top = self.u(c.table_top_z_m)
        self.table = TableSpec(
            size=(round(depth, 6), round(width, 6), c.table_thickness_m),
            x=round(self.u(c.table_front_x_m) + 0.5 * depth, 6),
            y=round(self.u(c.table_center_y_m), 6),
            top_z=round(top, 6),
            color=self.color(c.table_colors),
            lateral_friction=self.u(c.table_friction),
        )
        if self.domain is not None:
            d = self.domain
            self.table.color = (*(round(float(v), 6) for v in d.table_rgb), 1.0)
            self.table.texture, self.table.texture_contrast = d.table_texture, d.table_texture_contrast
            self.table.texture_tiles, self.table.texture_seed = d.table_texture_tiles, d.table_texture_seed
        goal, particles = getattr(self, f"_{self.action}")()
        spec = SceneSpec(self.action, self.seed, self.table, self.objects, goal, particles)
        self._secondaries(spec)
        return spec

    def yaw(self) -> float:
        return self.u(self.c.yaw_rad)

    def _push(self):
        c = self.c
        obj = self.make(c.push_kinds[int(self.rng.integers(len(c.push_kinds)))], "primary", "object")
        r = obj.footprint_radius
        self.fits_workspace(r, f"the pushed {obj.kind}")
        (x0, x1), (y0, y1) = c.workspace_x_m, c.workspace_y_m
        for _ in range(c.tries_per_object):
            x, y = self.u((x0 + r, x1 - r)), self.u((y0 + r, y1 - r))
            heading, d = self.u((-math.pi, math.pi)), self.u(c.push_distance_m)
            direction = np.array((math.cos(heading), math.sin(heading)))
            goal = np.array((x, y)) + d * direction
            start = np.array((x, y)) - (r + c.push_approach_m) * direction
            if self.inside(*goal, r) and self.inside(*start, 0.0) and self.free(*goal, r):
                yaw = heading + self.u((-c.push_yaw_jitter_rad, c.push_yaw_jitter_rad))
                self.place(obj, x, y, yaw)
                self.occupied.append((float(goal[0]), float(goal[1]), r))
                return GoalSpec(
                    x=round(float(goal[0]), 6),
                    y=round(float(goal[1]), 6),
                    z=obj.z,
                    yaw=round(yaw, 6),
                    radius=c.goal_radius_m,
                    start_x=round(float(start[0]), 6),
                    start_y=round(float(start[1]), 6),
                ), None
        raise _Retry("no room to push")

    def _pick_place(self):
        c = self.c
        obj = self.make(c.place_kinds[int(self.rng.integers(len(c.place_kinds)))], "primary", "object")
        x, y = self.anywhere(obj)
        self.place(obj, x, y, self.yaw())
        gx, gy = self.near((x, y), c.place_distance_m, obj, "the place target")
        self.occupied.append((gx, gy, self.keepout(obj)))
        return GoalSpec(x=round(gx, 6), y=round(gy, 6), z=obj.z, yaw=round(self.yaw(), 6), radius=c.goal_radius_m), None

    def _transfer(self, moved: list[ObjectSpec], target: ObjectSpec, side_grasp: bool = False) -> None:
        """Place `target` anywhere, then each moved object at `transfer_distance_m` from it.

        `side_grasp`: the moved object is grasped from the side, along the line from the arm's shoulder
        (`SceneConfig.shoulder_x_m`, `shoulder_y_m`), so the target must not stand behind it on that line.
        """
        x, y = self.anywhere(target)
        self.place(target, x, y, 0.0 if target.hollow else self.yaw())
        for obj in moved:

            def check(px, py, o=obj):
                return self.off_paths(px, py, self.keepout(o)) and (not side_grasp or self.beside(px, py, x, y))

            ox, oy = self.near((x, y), self.c.transfer_distance_m, obj, obj.name, check=check)
            self.place(obj, ox, oy, 0.0 if obj.hollow else self.yaw())
        # primaries first, in the order the action handles them
        self.objects.sort(key=lambda o: ROLES.index(o.role))

    def beside(self, x: float, y: float, tx: float, ty: float) -> bool:
        """The target at (tx, ty) is not behind (x, y) as seen from the shoulder (angle >= side_grasp_angle_rad)."""
        radial = np.array((x - self.c.shoulder_x_m, y - self.c.shoulder_y_m))
        to_target = np.array((tx - x, ty - y))
        cos = -(radial @ to_target) / (np.linalg.norm(radial) * np.linalg.norm(to_target) + 1e-12)
        if cos > math.cos(self.c.side_grasp_angle_rad):
            return self.reject("side_grasp_angle_rad")
        return True

    def off_paths(self, x: float, y: float, r: float) -> bool:
        """A moved object at (x, y) stays `clearance_m` off the paths of the objects moved before it."""
        target = next(o for o in self.objects if o.role == "target")
        for obj in self.objects:
            if obj.role == "primary":
                d = _segment_distance(np.array((x, y)), np.array((obj.x, obj.y)), np.array((target.x, target.y)))
                if d < r + self.keepout(obj) + self.c.clearance_m:
                    return self.reject("clearance_m")
        return True

    def _pour(self):
        c = self.c
        source = self.make("cup", "primary", "source_cup", source_cup=True)
        target = self.make("container", "target", "target_container")
        radius = self.u(c.particle_radius_m)
        count = int(self.rng.integers(c.particle_count[0], c.particle_count[1] + 1))
        holds = len(shapes.pack_spheres_in_cylinder(source.inner_radius, source.inner_depth, radius))
        if count > holds:
            raise SceneError(
                f"SceneConfig.particle_count = {c.particle_count}: {count} particles of radius "
                f"{radius} m do not fit the pouring cup (it holds {holds}; see source_cup_radius_m, "
                f"source_cup_height_m, particle_radius_m)"
            )
        capacity = len(shapes.pack_spheres_in_cylinder(target.inner_radius, target.inner_depth, radius))
        if count > c.target_fill_max * capacity:
            raise SceneError(
                f"SceneConfig.container_radius_m / container_height_m: the pour target holds {capacity} "
                f"particles, under {count} / target_fill_max ({c.target_fill_max})"
            )
        self._transfer([source], target, side_grasp=True)
        # The wrist's corridor behind the cup, as circles the secondaries (placed next) keep clear of.
        radial = np.array((source.x - c.shoulder_x_m, source.y - c.shoulder_y_m))
        radial /= np.linalg.norm(radial)
        near, far = c.side_grasp_corridor_m
        for d in np.linspace(near, far, max(2, math.ceil((far - near) / c.side_grasp_corridor_radius_m) + 1)):
            self.occupied.append((source.x - d * radial[0], source.y - d * radial[1], c.side_grasp_corridor_radius_m))
        particles = ParticleSpec(
            container=source.name,
            count=count,
            radius=round(radius, 6),
            mass=round(self.u(c.particle_mass_kg), 7),
            lateral_friction=self.u(c.particle_friction),
            rolling_friction=self.u(c.particle_rolling_friction),
            spinning_friction=0.0,
            restitution=self.u(c.particle_restitution),
            color=self.color(c.particle_colors),
        )
        return None, particles

    def _put_in_container(self):
        c = self.c
        obj = self.make("block", "primary", "object")
        container = self.make("container", "target", "container")
        if obj.footprint_radius + c.release_margin_m > container.inner_radius:
            raise SceneError(
                f"SceneConfig.container_radius_m = {c.container_radius_m}: a container of inner radius "
                f"{container.inner_radius:.3f} m cannot take a block {obj.size[0]:.3f} m wide "
                f"(release_margin_m {c.release_margin_m})"
            )
        self._transfer([obj], container)
        return None, None

    def _stack_tower(self):
        c = self.c
        n = int(self.rng.integers(c.stack_count[0], c.stack_count[1] + 1))
        blocks = [self.make("block", "primary", f"block_{i + 1}") for i in range(n)]
        base = self.make("block", "target", "base_block", base=True)
        self._transfer(blocks, base)
        return None, None

    def _secondaries(self, spec: SceneSpec) -> None:
        c = self.c
        count = int(self.rng.integers(c.secondary_count[0], c.secondary_count[1] + 1))
        anchors = [o for o in spec.objects if o.role != "secondary"]
        path = nominal_path(spec)
        for i in range(count):
            kind = c.secondary_kinds[int(self.rng.integers(len(c.secondary_kinds)))]
            obj = self.make(kind, "secondary", f"secondary_{i}_{kind}")
            r = obj.footprint_radius

            def check(x, y):
                for start, end, half in path:
                    if _segment_distance(np.array((x, y)), start, end) < r + half + c.path_clearance_m:
                        return self.reject("path_clearance_m")
                gap = min(math.hypot(x - a.x, y - a.y) - r - a.footprint_radius for a in anchors)
                if gap < c.secondary_gap_m[0] or gap > c.secondary_gap_m[1]:
                    return self.reject("secondary_gap_m")
                return True

            anchor = anchors[int(self.rng.integers(len(anchors)))]
            lo, hi = c.secondary_gap_m
            distance = (anchor.footprint_radius + r + lo, anchor.footprint_radius + r + hi)
            x, y = self.near((anchor.x, anchor.y), distance, obj, obj.name, check)
            self.place(obj, x, y, 0.0 if obj.hollow else self.yaw())
        spec.objects = self.objects


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = 0.0 if not ab.any() else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


# ============================================================================= building
class Scene:
    """The bodies of a built `SceneSpec`: ids by name and role, materials, settling, containment."""

    def __init__(self, spec: SceneSpec, ids: dict[str, int], particles: list[int]) -> None:
        self.spec = spec
        self.ids = ids
        """Body id of the floor, the table and every object, by name."""
        self.particles = particles
        """Body ids of the granular content (not registered by name in the world)."""
        self.table = "table"
        self.floor = "floor"
        self.table_sheet: int | None = None
        """Visual-only body carrying the table-top texture (None when the table is plain)."""
        self.primaries = [o.name for o in spec.by_role("primary")]
        """Names of the objects the action moves, in the order it handles them (stack_tower: bottom block first)."""
        self.primary = self.primaries[0]
        """The (first) object the action manipulates."""
        targets = spec.by_role("target")
        self.target = targets[0].name if targets else None
        """The target object's name (pour, put_in_container, stack_tower); push and pick_place use `spec.goal`."""
        self.secondary = [o.name for o in spec.by_role("secondary")]
        self._materials = {ids["table"]: spec.table.material, ids["floor"]: FLOOR_MATERIAL}
        self._materials.update({ids[o.name]: o.material for o in spec.objects})
        if spec.particles is not None:
            self._materials.update({pid: spec.particles.material for pid in particles})

    @property
    def body_names(self) -> list[str]:
        """World names of the floor, the table and every object (particles are unnamed)."""
        return list(self.ids)

    def targets(self, world: World):
        """`Targets` as a perfect perception system reads them from the current state."""

        def observed(name: str) -> tuple[np.ndarray, np.ndarray, float]:
            obj = self.spec.object(name)
            pos, orn = world.pose(name)
            yaw = float(pybullet.getEulerFromQuaternion(orn)[2])
            return pos, np.array(obj.size, dtype=float), yaw

        position, size, yaw = observed(self.primary)
        if self.target is None:  # push, pick_place: the goal of the spec
            goal = self.spec.goal
            return Targets(
                position,
                size,
                yaw,
                np.array((goal.x, goal.y, goal.z)),
                np.array((2 * goal.radius, 2 * goal.radius, size[2])),
                goal.yaw,
            )
        goal_position, goal_size, goal_yaw = observed(self.target)
        if self.spec.object(self.target).hollow:  # pour, put_in_container: the container's bottom centre
            goal_position = goal_position - np.array((0.0, 0.0, 0.5 * goal_size[2]))
        extra = [
            {"position": p.tolist(), "size": z.tolist(), "yaw": w}
            for p, z, w in (observed(name) for name in self.primaries[1:])
        ]
        return Targets(position, size, yaw, goal_position, goal_size, goal_yaw, extra)

    def material_of(self, body_id: int) -> str:
        try:
            return self._materials[body_id]
        except KeyError:
            raise KeyError(
                f"body id {body_id} is not part of the scene (the robot's materials are the robot's)"
            ) from None

    def particle_positions(self, world: World) -> np.ndarray:
        """(N, 3) world positions of the particles."""
        get = world.client.getBasePositionAndOrientation
        return np.array([get(pid)[0] for pid in self.particles], dtype=float).reshape(-1, 3)

    def particles_inside(self, world: World, container: str, positions: np.ndarray | None = None) -> np.ndarray:
        """Boolean per particle: its centre lies within `container`'s inner walls, below the rim."""
        obj = self.spec.object(container)
        if not obj.hollow:
            raise ValueError(f"{container!r} is a {obj.kind}, not a cup or container")
        pos, orn = world.pose(container)
        rotation = np.array(world.client.getMatrixFromQuaternion(orn)).reshape(3, 3)
        points = self.particle_positions(world) if positions is None else positions
        local = (points - pos) @ rotation  # world -> container frame
        radial = np.hypot(local[:, 0], local[:, 1])
        return (radial <= obj.inner_radius) & (local[:, 2] >= -0.5 * obj.size[2]) & (local[:, 2] <= 0.5 * obj.size[2])

    def check_health(self, world: World) -> None:
        """`PhysicsError` if a scene body or a particle is NaN or has left the world."""
        world.check_health(self.body_names)
        points = self.particle_positions(world)
        if not np.all(np.isfinite(points)):
            raise PhysicsError(f"a particle has a non-finite position at t={world.time_s:.3f}s")
        if np.any(np.abs(points) > world.config.bounds_m):
            raise PhysicsError(f"a particle left the world at t={world.time_s:.3f}s")

    def max_speed(self, world: World) -> float:
        """Largest linear speed (m/s) of any object or particle."""
        get = world.client.getBaseVelocity
        bodies = [self.ids[o.name] for o in self.spec.objects]
        speeds = [np.linalg.norm(get(b)[0]) for b in bodies + self.particles]
        return float(max(speeds, default=0.0))

    def settle(self, world: World, seconds: float = 1.0, speed_m_s: float = 0.005, chunk_s: float = 0.05) -> float:
        """Step until every object and particle moves slower than `speed_m_s` (or `seconds` pass).

        Checks health after every chunk; returns the simulated seconds spent.
        """
        steps = max(1, round(chunk_s / world.config.timestep_s))
        start = world.time_s
        while world.time_s - start < seconds:
            world.step(steps)
            self.check_health(world)
            if self.max_speed(world) < speed_m_s:
                break
        return world.time_s - start


def build_scene(world: World, spec: SceneSpec, settle_s: float = 1.0) -> Scene:
    """Create the table, objects and particles of `spec` in `world`, then let them settle.

    Bodies are named in the world (`world.body(name)`): `floor` (a plane at z = 0, so spilled
    content comes to rest), `table` and each object's name. Particles are created in one batch
    call and stacked inside their container.
    """
    client = world.client
    # The floor collides as an infinite plane but is drawn as a 10 m slab: TinyRenderer draws the two
    # alike (same pixels) but pays ~1.5 ms of a 64x64 frame for the plane.
    slab = client.createVisualShape(
        pybullet.GEOM_BOX,
        halfExtents=[5.0, 5.0, 0.005],
        visualFramePosition=[0, 0, -0.005],
        rgbaColor=[1.0, 1.0, 1.0, 1.0],
    )
    floor = client.createMultiBody(
        0.0, client.createCollisionShape(pybullet.GEOM_PLANE), slab, [0.0, 0.0, 0.0], useMaximalCoordinates=True
    )
    ids = {"floor": world.add_body("floor", floor)}
    table = spec.table
    parts = shapes.table_parts(table.size, table.top_z)
    table_id = shapes.create_compound(
        client, parts, 0.0, (table.x, table.y, table.top_z - 0.5 * table.size[2]), 0.0, table.color
    )
    client.changeDynamics(table_id, -1, lateralFriction=table.lateral_friction, restitution=table.restitution)
    sheet = apply_table_appearance(client, table_id, table.appearance())
    ids["table"] = world.add_body("table", table_id)
    for obj in spec.objects:
        parts = (
            shapes.hollow_cylinder_parts(0.5 * obj.size[0], obj.size[2], obj.wall, obj.n_walls)
            if obj.hollow
            else shapes.solid_box_parts(obj.size)
        )
        body = shapes.create_compound(client, parts, obj.mass, obj.position, obj.yaw, obj.color)
        client.changeDynamics(
            body,
            -1,
            lateralFriction=obj.lateral_friction,
            rollingFriction=obj.rolling_friction,
            spinningFriction=obj.spinning_friction,
            restitution=obj.restitution,
        )
        ids[obj.name] = world.add_body(obj.name, body)
    particles = _build_particles(world, spec) if spec.particles is not None else []
    scene = Scene(spec, ids, particles)
    scene.table_sheet = sheet
    if settle_s > 0:
        scene.settle(world, settle_s)
    return scene


def _build_particles(world: World, spec: SceneSpec) -> list[int]:
    p = spec.particles
    cup = spec.object(p.container)
    local = shapes.pack_spheres_in_cylinder(cup.inner_radius, cup.inner_depth, p.radius)[: p.count]
    if len(local) < p.count:
        raise SceneError(f"{p.count} particles do not fit {cup.name} (it holds {len(local)})")
    c, s = math.cos(cup.yaw), math.sin(cup.yaw)
    bottom = cup.z - 0.5 * cup.size[2] + cup.wall
    points = np.column_stack(
        (cup.x + c * local[:, 0] - s * local[:, 1], cup.y + s * local[:, 0] + c * local[:, 1], bottom + local[:, 2])
    )
    client = world.client
    sphere = client.createCollisionShape(pybullet.GEOM_SPHERE, radius=p.radius)
    visual = client.createVisualShape(pybullet.GEOM_SPHERE, radius=p.radius, rgbaColor=list(p.color))
    ids = client.createMultiBody(
        baseMass=p.mass,
        baseCollisionShapeIndex=sphere,
        baseVisualShapeIndex=visual,
        basePosition=[0.0, 0.0, 0.0],
        batchPositions=points.tolist(),
        useMaximalCoordinates=True,
    )
    ids = list(ids) if isinstance(ids, (list, tuple)) else [ids]
    for pid in ids:
        client.changeDynamics(
            pid,
            -1,
            lateralFriction=p.lateral_friction,
            rollingFriction=p.rolling_friction,
            spinningFriction=p.spinning_friction,
            restitution=p.restitution,
        )
    return ids
