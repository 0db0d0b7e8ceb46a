"""The recovery env's pricing of damage: the damage terms of an action from the oracle's evidence, their sum
over an episode, and their cost under the reward weights. One price for the env's reward and the evaluation's
figures; the oracle's evidence only, never the monitor's verdict."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

DAMAGE_TERMS = ("spilled_fraction", "displaced", "tipped", "collisions")
"""What damage counts: content outside both containers (fraction), secondaries displaced, manipulated objects
overturned, secondaries hit."""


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
    }


def total_damage(terms: Iterable[dict]) -> dict:
    """The damage terms of several actions, summed (floats)."""
    terms = list(terms)
    return {k: float(sum(t[k] for t in terms)) for k in DAMAGE_TERMS}


def damage_cost(weights: DamageWeights, damage: dict) -> float:
    """The reward's price of damage terms (`info["damage"]`)."""
    return (
        weights.spill_cost * damage["spilled_fraction"]
        + weights.displaced_cost * damage["displaced"]
        + weights.tipped_cost * damage["tipped"]
        + weights.collision_cost * damage["collisions"]
    )
