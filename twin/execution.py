"""One seeded action in the twin, from an empty world to a judged outcome.

`Execution` wires the pieces together (world, Baxter, scene, kinematics, controller, the
primitive) and is stepped one physics tick at a time, so that the episode recorder, the
recovery environment and the CLI all drive the very same code; `run_action` is the
blocking convenience.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from twin.failures import FailureSpec
from twin.kinematics import ArmKinematics
from twin.labels import check_action
from twin.motion import ArmController
from twin.oracle import Outcome, OutcomeOracle, judge_success
from twin.primitives import ActionContext, ActionParams, Primitive, Targets, make_primitive
from twin.robot import Baxter, BaxterConfig
from twin.scene import Scene, SceneConfig, build_scene, sample_scene
from twin.world import PhysicsError, World, WorldConfig


@dataclass
class ExecutionConfig:
    gui: bool = False
    """Show the PyBullet GUI."""
    world: WorldConfig = field(default_factory=WorldConfig)
    baxter: BaxterConfig = field(default_factory=BaxterConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    params: ActionParams = field(default_factory=ActionParams)
    """Nominal execution parameters (the failure engine perturbs a copy)."""
    settle_before_s: float = 0.3
    """Time the scene rests before the robot moves."""
    settle_after_s: float = 1.0
    """Time after the retreat before the outcome is judged (a tipping object finishes falling)."""
    max_duration_s: float = 60.0
    """An action still running after this much simulated time is a physics/controller fault."""
    health_check_period_s: float = 0.25
    """How often bodies are checked for NaN poses or leaving the world."""


@dataclass
class ActionResult:
    action: str
    seed: int
    success: bool
    detail: str
    phases: dict[str, list[float]]
    duration_s: float
    stopped: bool
    tracking: dict
    final_poses: dict[str, list[float]]
    targets: dict

    def summary(self) -> dict:
        """The JSON object `fino-twin act --json` prints."""
        return {
            "action": self.action,
            "seed": self.seed,
            "success": self.success,
            "detail": self.detail,
            "phases": self.phases,
            "duration_s": round(self.duration_s, 4),
            "stopped": self.stopped,
            "tracking_max_mm": round(1e3 * self.tracking.get("max_cartesian_error_m", 0.0), 2),
            "tracking_rms_mm": round(1e3 * self.tracking.get("rms_cartesian_error_m", 0.0), 2),
        }

    def describe(self) -> str:
        phases = ", ".join(f"{k} {v[0]:.2f}-{v[1]:.2f}s" for k, v in self.phases.items())
        return (
            f"{self.action} seed {self.seed}: {'SUCCESS' if self.success else 'FAILURE'} ({self.detail})\n"
            f"  phases: {phases}\n  duration {self.duration_s:.2f}s sim, tracking error max "
            f"{1e3 * self.tracking.get('max_cartesian_error_m', 0.0):.1f} mm"
        )


def perceive(world: World, scene: Scene) -> Targets:
    """Targets as a perfect perception system would report them, read from the simulation."""
    targets = scene.targets(world)
    handled = set(scene.primaries)
    targets.obstacles = [
        {"position": world.pose(o.name)[0].tolist(), "radius": o.footprint_radius}
        for o in scene.spec.objects
        if o.name not in handled
    ]
    return targets


def carry_heights(spec, grasp_depth_m: float, clearance_m: float = 0.03) -> dict[str, float]:
    """`ActionContext`'s safe and transit heights for a scene: a grasped object carried at the safe height clears
    the tallest object standing by `clearance_m` (never below the defaults, which suit the smallest scenes)."""
    tallest = max(o.size[2] for o in spec.objects)
    hanging = max((o.size[2] - grasp_depth_m for o in spec.by_role("primary")), default=0.0)
    safe = max(ActionContext.safe_height, spec.table.top_z + tallest + max(hanging, 0.0) + clearance_m)
    return {"safe_height": round(safe, 6), "transit_height": round(max(ActionContext.transit_height, safe + 0.04), 6)}


def corrected_plan(action: str, targets: Targets, params: ActionParams, correction) -> tuple[Targets, ActionParams]:
    """A plan (copies) moved by `correction` (dx, dy, dz), m: the object is aimed at (dx, dy) from where the plan
    had it; dz raises a push's contact, or the grasp (the object's top as the plan has it; its bottom stays)."""
    dx, dy, dz = (float(c) for c in correction)
    targets, params = copy.deepcopy(targets), copy.deepcopy(params)
    position = np.asarray(targets.object_position, float) + [dx, dy, 0.0]
    if action == "push":
        params.push_contact_height_m = max(0.0, params.push_contact_height_m + dz)
    else:
        size = np.asarray(targets.object_size, float).copy()
        dz = max(dz, 0.005 - size[2])  # an object of 5 mm at least
        size[2] += dz
        position[2] += dz / 2
        targets.object_size = size
    targets.object_position = position
    return targets, params


class Execution:
    """A seeded action, advanced with `step()`; judge it with `result()` once `done`."""

    def __init__(
        self,
        action: str,
        seed: int,
        config: ExecutionConfig | None = None,
        params: ActionParams | None = None,
        targets: Targets | None = None,
        domain=None,
        failure: FailureSpec | None = None,
    ) -> None:
        """`domain`: a `twin.domain.Domain` draw (colours, sizes, ...; None: the nominal twin).
        `failure`: the injected cause (None: nominal); it may edit the scene and perturbs the targets
        and parameters the primitive gets; the oracle then judges what really happened."""
        self.action = check_action(action)
        self.seed = int(seed)
        if self.seed < 0:  # numpy's seeding would refuse it without naming it
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        self.config = config or ExecutionConfig()
        self.failure = failure or FailureSpec()
        cfg = self.config
        self.world = World(WorldConfig(**{**cfg.world.__dict__, "gui": cfg.gui}))
        spec = sample_scene(action, cfg.scene, self.seed, domain=domain)
        self.failure.prepare_scene(spec)
        self.robot = Baxter(self.world, replace(cfg.baxter, finger_slot=spec.finger_slot))
        self.scene = build_scene(self.world, spec)
        self.scene.settle(self.world, cfg.settle_before_s)
        self.kinematics = ArmKinematics(self.robot.urdf, "right", cfg.baxter.base_position)
        self.controller = ArmController(self.world, self.robot, self.kinematics)
        self.context = ActionContext(
            self.world,
            self.robot,
            self.controller,
            np.asarray(cfg.baxter.ready["right"], dtype=float),
            table_z=spec.table.top_z,
            table_front_x=spec.table.x - 0.5 * spec.table.size[0],
            **carry_heights(spec, cfg.params.grasp_depth_m),
        )
        self.true_targets = perceive(self.world, self.scene)
        self.targets = targets if targets is not None else copy.deepcopy(self.true_targets)
        self.params = copy.deepcopy(params or cfg.params)
        """How the current attempt executes (the failure's perturbation included)."""
        self.failure.perturb(action, self.targets, self.params, self.robot.gripper_gap_m(1.0))
        self.oracle = OutcomeOracle(action, self.world, self.scene, self.robot)
        self.primitive: Primitive = make_primitive(action, self.context, self.targets, self.params)
        self.start_s = self.world.time_s
        self._health_every = max(1, round(cfg.health_check_period_s / cfg.world.timestep_s))
        self._settle_ticks = round(cfg.settle_after_s / cfg.world.timestep_s)
        self.done = False

    def step(self) -> bool:
        """One physics tick of the action (then of the settling that follows it); False when done."""
        if self.done:
            return False
        self.oracle.observe()
        if not self.primitive.step():
            if self._settle_ticks <= 0:
                self.done = True
                return False
            self._settle_ticks -= 1
            self.world.step()
        if self.world.steps % self._health_every == 0:
            self.world.check_health(self.scene.body_names)
            if self.world.time_s - self.start_s > self.config.max_duration_s:
                raise PhysicsError(
                    f"{self.action} seed {self.seed} still running after "
                    f"{self.config.max_duration_s:.0f}s of simulated time"
                )
        return True

    def retry(self, failure: FailureSpec | None = None, correction=None) -> None:
        """Execute the action again on the same world once the current primitive has ended (e.g. its safe
        retreat after `primitive.request_stop()`), as a new primitive with its own phases. The oracle is kept,
        so what earlier attempts did (a displaced neighbour, spilled content) still counts in `outcome()`.

        Without `correction`: perceive the targets again (the true ones, perturbed by `failure` once more when
        the fault persists; None: the nominal perception and parameters). With a `correction` (dx, dy, dz), m:
        repeat the last attempt's plan (its targets and parameters as the robot acted on them), corrected
        (`corrected_plan`)."""
        if not self.primitive.done:
            raise RuntimeError(
                f"{self.action} seed {self.seed}: retry() while the primitive is still running; "
                "request_stop() it and step until primitive.done first"
            )
        self.true_targets = perceive(self.world, self.scene)
        if correction is not None:
            self.targets, self.params = corrected_plan(self.action, self.targets, self.params, correction)
        else:
            self.targets = copy.deepcopy(self.true_targets)
            self.params = copy.deepcopy(self.config.params)
            if failure is not None:
                failure.perturb(self.action, self.targets, self.params, self.robot.gripper_gap_m(1.0))
        self.primitive = make_primitive(self.action, self.context, self.targets, self.params)
        self._settle_ticks = round(self.config.settle_after_s / self.config.world.timestep_s)
        self.done = False

    def run(self) -> "ActionResult":
        while self.step():
            pass
        return self.result()

    def outcome(self) -> Outcome:
        """The oracle's label of what happened (judged against the true targets, not the perceived)."""
        return self.oracle.outcome(self.true_targets, self.primitive.phases)

    def result(self) -> ActionResult:
        success, detail = judge_success(self.action, self.world, self.scene, self.true_targets)
        stats = self.controller.stats.summary()
        return ActionResult(
            action=self.action,
            seed=self.seed,
            success=success,
            detail=detail,
            phases={
                k: [round(v[0] - self.start_s, 4), round(v[1] - self.start_s, 4)]
                for k, v in self.primitive.phases.items()
            },
            duration_s=self.world.time_s - self.start_s,
            stopped=self.primitive.stopped,
            tracking=stats,
            final_poses={
                name: np.concatenate(self.world.pose(name)).round(6).tolist() for name in self.scene.body_names
            },
            targets=self.targets.to_dict(),
        )

    def close(self) -> None:
        self.world.close()


def run_action(action: str, seed: int, config: ExecutionConfig | None = None) -> ActionResult:
    """Run one nominal action to its end and judge it."""
    execution = Execution(action, seed, config)
    try:
        return execution.run()
    finally:
        execution.close()
