"""Recovery policies: small classes with `reset(seed)` and `act(obs) -> action` for BaxterRecoveryEnv.

- `OpenLoop`: always continue (the robot of today);
- `Oracle`: acts on the oracle's live evidence (`BaxterRecoveryEnv.peek`), the upper bound of what a
  monitor could achieve with these three actions;
- `Rule`: maps the monitor's verdict to an action per failure type, with thresholds;
- `CorrectiveRule`, `CorrectiveOracle`: the same decisions in the corrective env, whose retries correct the
  last plan by what the robot saw (`correction_for`).
The learned policy lives in `policies.learned`; `policies.factory.make_policy` builds any of them by name.
"""

from __future__ import annotations

import abc
import random
from dataclasses import dataclass
from typing import Callable

import numpy as np

from policies.env_config import ACTION_NAMES, CONTINUE, PHASES, RETRY, STOP, env_action
from twin.labels import ACTIONS, LABELS, possible_labels
from twin.primitives import ActionParams

POUR_FAILURES = ("overflow", "spill")


class Policy(abc.ABC):
    """Base class: `act` maps an observation of the env to one of CONTINUE, STOP, RETRY."""

    name = ""

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (seeded, for policies that draw random numbers)."""
        random.seed(seed)
        np.random.seed(None if seed is None else seed % 2**32)

    @abc.abstractmethod
    def act(self, obs: dict):
        """One of CONTINUE, STOP, RETRY for this observation (each policy decides its own way); a corrective
        policy returns the corrective env's action (`env_action`)."""


class OpenLoop(Policy):
    """Always continue: the scripted execution as it is, whatever happens."""

    name = "open_loop"

    def act(self, obs: dict) -> int:
        return CONTINUE


class Oracle(Policy):
    """Acts on what really happens: stops a pour at the first particle on its way beside the target or once what
    is in the target and falling into it fills it, retries a miss, and on a collision or an object starting to tip retries when the
    scene allows it (else stops). `peek` returns the env's live evidence (`BaxterRecoveryEnv.peek`)."""

    name = "oracle"

    def __init__(self, peek: Callable[[], dict]) -> None:
        self.peek = peek

    def act(self, obs: dict) -> int:
        evidence = self.peek()
        if evidence["phase"] == "idle":
            return CONTINUE
        if obs.get("reflex"):
            return after_reflex(obs)
        return no_stop_after_manipulation(self._choose(evidence), evidence["phase"])

    @staticmethod
    def _choose(evidence: dict) -> int:
        recover = RETRY if evidence["can_retry"] else STOP
        if evidence["action"] == "pour":
            full = (evidence["target_full"] or evidence["filling"]) and evidence["in_target"] < evidence["particles"]
            return STOP if evidence["spilled"] or evidence["spilling"] or full else CONTINUE
        if evidence["tipped"]:
            return STOP
        if evidence["hit"] or evidence["tilting"] or evidence["missed"]:
            return recover
        return CONTINUE


def after_reflex(obs: dict) -> int:
    """Once the reflex has stopped the arm (it then retreats on its own): a retry where the scene allows one."""
    return RETRY if obs["can_retry"] else CONTINUE


def no_stop_after_manipulation(choice: int, phase: str) -> int:
    """CONTINUE for a STOP once the arm retreats or is idle: the manipulation is over, so a stop aborts nothing
    (the arm leaves as it would) and only flags the execution; a retry still makes sense there."""
    return CONTINUE if choice == STOP and phase in ("retreat", "idle") else choice


@dataclass
class RuleConfig:
    """Thresholds of the rule policy on the monitor's probabilities, tuned on held-apart episodes (seed 3) for a
    monitor trained with prefixes, whose verdict mid-action is "what has failed so far", so the rule may react
    early (the tuning runs and their figures: docs/experiments.md, Closed loop)."""

    pour_stop: float = 0.97
    """A pour is stopped once p(overflow) + p(spill) reaches this (at the first sign of either). Stricter than
    `failure`: the monitor takes some nominal pours for spills (policies/assets/README.md), and a false stop
    ends a pour that would have succeeded."""
    failure: float = 0.8
    """Any other action reacts once its failure probability (1 - p(success)) reaches this."""
    patience: int = 2
    """Consecutive decisions over the threshold before acting (1: at once)."""
    min_progress: float = 0.1
    """No reaction before this fraction of the action has run (a guard for monitors whose verdict on the
    first frames is a guess: ~0.8 for one trained on whole executions only)."""

    def __post_init__(self) -> None:
        for name in ("pour_stop", "failure", "min_progress"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"RuleConfig.{name} is a probability or a fraction in [0, 1], got {getattr(self, name)}"
                )
        if self.patience < 1:
            raise ValueError(f"RuleConfig.patience must be >= 1, got {self.patience}")


class Rule(Policy):
    """The monitor's verdict -> an action per failure type: stop a pour at the first sign of overflow or
    spill; retry a miss; on a collision or an overturn retry when the scene still allows it, else stop (never
    a stop once the arm retreats: `no_stop_after_manipulation`)."""

    name = "rule"

    def __init__(self, config: RuleConfig | None = None) -> None:
        self.config = config or RuleConfig()
        self._over = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._over = 0

    def act(self, obs: dict) -> int:
        if obs.get("reflex"):
            return after_reflex(obs)
        cfg = self.config
        probs = np.asarray(obs["probs"], dtype=float)
        action = ACTIONS[int(obs["action_id"])]
        kinds = [label for label in possible_labels(action) if label != "success"]
        p = {label: probs[LABELS.index(label)] for label in kinds}
        if action == "pour":
            alarm = sum(p[k] for k in POUR_FAILURES) >= cfg.pour_stop
        else:
            alarm = 1.0 - probs[0] >= cfg.failure
        self._over = self._over + 1 if alarm and float(obs["progress"][0]) >= cfg.min_progress else 0
        if self._over < cfg.patience:
            return CONTINUE
        if action == "pour":  # the cup is in the gripper: no retry, the pour ends here
            choice = STOP
        else:
            choice = RETRY if obs["can_retry"] else STOP  # a miss, a collision, an object starting to tip
        return no_stop_after_manipulation(choice, PHASES[int(obs["phase"])])


HEIGHT_CORRECTION_MIN_M = 0.015
"""A grasp's height is corrected only when the object's top is seen this far from the plan's (the still's top
reads a few mm high: docs/experiments.md)."""
CONTACT_SLACK_M = 0.005
"""A push that tipped its object is lowered to the nominal contact height when its plan pushed this much higher."""


def correction_for(action: str, failure: str, offset, plan: dict) -> np.ndarray | None:
    """The correction of a retry after `failure` (the verdict), or None for a plain retry (a fresh perception):
    after a miss, the plan moved onto the object (`offset`: `BaxterRecoveryEnv.look`'s, or the oracle's true
    one), its grasp height too where the top is seen that far off; after a push tipped its object, the contact
    lowered to the nominal height. A collision's retry is a plain one (a fresh route)."""
    offset = np.asarray(offset, dtype=np.float32)
    if failure == "miss" and np.any(offset):
        if action == "push" or abs(offset[2]) < HEIGHT_CORRECTION_MIN_M:
            offset[2] = 0.0
        return offset
    if failure == "overturn" and action == "push":
        lower = ActionParams().push_contact_height_m - plan["push_contact_height_m"]
        if lower < -CONTACT_SLACK_M:
            return np.array([0.0, 0.0, lower], np.float32)
    return None


def corrected(decision: int, obs: dict, diagnose: Callable[[], tuple]):
    """The corrective env's action for `decision`: a retry corrected by `correction_for(*diagnose())` (the
    action, the failure, the offset, the plan); a retry after the reflex stopped the arm, a collision, is a plain
    one."""
    correction = None
    if decision == RETRY and not obs.get("reflex"):
        correction = correction_for(*diagnose())
    return env_action(decision, correction, corrective=True)


class CorrectiveRule(Rule):
    """The rule's decisions; a retry corrected by what the robot saw, for the monitor's most likely failure
    (`corrected`). `look`: `BaxterRecoveryEnv.look`."""

    def __init__(self, look: Callable[[], dict], config: RuleConfig | None = None) -> None:
        super().__init__(config)
        self.look = look

    def act(self, obs: dict):
        return corrected(super().act(obs), obs, lambda: self._diagnose(obs))

    def _diagnose(self, obs: dict) -> tuple:
        action = ACTIONS[int(obs["action_id"])]
        probs = np.asarray(obs["probs"], dtype=float)
        kinds = [label for label in possible_labels(action) if label != "success"]
        view = self.look()
        return action, max(kinds, key=lambda label: probs[LABELS.index(label)]), view["offset"], view["plan"]


class CorrectiveOracle(Oracle):
    """The oracle's decisions; a retry corrected by where the object really stood (`true_offset`)."""

    def __init__(self, peek: Callable[[], dict], look: Callable[[], dict]) -> None:
        super().__init__(peek)
        self.look = look

    def act(self, obs: dict):
        return corrected(super().act(obs), obs, self._diagnose)

    def _diagnose(self) -> tuple:
        evidence = self.peek()
        failure = "miss" if evidence["missed"] else "overturn" if evidence["tilting"] else "collision"
        return evidence["action"], failure, evidence["true_offset"], self.look()["plan"]


__all__ = [
    "ACTION_NAMES",
    "CorrectiveOracle",
    "CorrectiveRule",
    "OpenLoop",
    "Oracle",
    "Policy",
    "Rule",
    "RuleConfig",
    "correction_for",
]
