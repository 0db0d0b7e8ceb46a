"""The recovery env's pricing of damage: the damage terms of an action from the oracle's evidence, their sum
over an episode, and their cost under the reward weights. One price for the env's reward and the evaluation's
figures; the oracle's evidence only, never the monitor's verdict."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

DAMAGE_TERMS = (
    "spilled_fraction",
    "displaced",
    "tipped",
    "collisions",
    "displacement_cm",
    "peak_tilt_deg",
    "impulse_ns",
)
"""What damage counts: content outside both containers (fraction), secondaries displaced, manipulated objects
overturned, secondaries hit; and measured continuously: the secondaries' summed displacement (cm), the largest
tilt of an object the action did not mean to tilt (deg), the contact impulse on the secondaries (N s). The
reward prices the first four."""
PEAK_TERMS = ("peak_tilt_deg",)
"""Terms that combine over an episode's actions by their maximum, not their sum."""


class DamageWeights(Protocol):
    """The reward weights of damage (EnvConfig's fields)."""

    spill_cost: float
    displaced_cost: float
    tipped_cost: float
    collision_cost: float


def damage_terms(evidence: dict, particles: int, collisions: int) -> dict:
    """An action's damage terms: from its oracle's `evidence`, the scene's number of `particles` and the
    secondaries it hit (`collisions`)."""
    return {
        "spilled_fraction": evidence.get("particles_spilled", 0) / particles if particles else 0.0,
        "displaced": len(evidence["displaced_secondaries"]),
        "tipped": len(evidence["tipped"]),
        "collisions": collisions,
        "displacement_cm": float(sum(evidence.get("secondary_shift_cm", {}).values())),
        "peak_tilt_deg": float(max(evidence.get("peak_tilt_deg", {}).values(), default=0.0)),
        "impulse_ns": float(sum(evidence.get("secondary_impulse_ns", {}).values())),
    }


def total_damage(terms: Iterable[dict]) -> dict:
    """The damage terms of several actions, summed (floats; the peak terms' maximum)."""
    terms = list(terms)
    return {
        k: float(max((t[k] for t in terms), default=0.0) if k in PEAK_TERMS else sum(t[k] for t in terms))
        for k in DAMAGE_TERMS
    }


def damage_cost(weights: DamageWeights, damage: dict) -> float:
    """The reward's price of damage terms (`info["damage"]`)."""
    return (
        weights.spill_cost * damage["spilled_fraction"]
        + weights.displaced_cost * damage["displaced"]
        + weights.tipped_cost * damage["tipped"]
        + weights.collision_cost * damage["collisions"]
    )
