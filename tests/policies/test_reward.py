"""The damage terms: counts the reward prices, and the continuous measures beside them."""

from __future__ import annotations

import pytest

from policies.reward import DAMAGE_TERMS, damage_terms, total_damage

EVIDENCE = {
    "displaced_secondaries": {"cup": 0.03},
    "tipped": {},
    "particles_spilled": 3,
    "secondary_shift_cm": {"cup": 3.0, "box": 0.4},
    "peak_tilt_deg": {"cup": 12.0, "box": 2.0, "block": 0.5},
    "secondary_impulse_ns": {"cup": 0.2, "box": 0.05},
}


def test_damage_terms_read_the_oracles_evidence():
    terms = damage_terms(EVIDENCE, particles=60, collisions=1)
    assert set(terms) == set(DAMAGE_TERMS)
    assert terms["spilled_fraction"] == pytest.approx(0.05) and terms["displaced"] == 1
    assert terms["displacement_cm"] == pytest.approx(3.4)  # summed over the secondaries, hit or not
    assert terms["peak_tilt_deg"] == 12.0  # the worst tilt of an object not meant to tilt
    assert terms["impulse_ns"] == pytest.approx(0.25)


def test_an_episodes_damage_sums_its_actions_but_keeps_the_worst_tilt():
    first = damage_terms(EVIDENCE, particles=60, collisions=1)
    second = damage_terms({**EVIDENCE, "peak_tilt_deg": {"cup": 30.0}}, particles=0, collisions=0)
    total = total_damage([first, second])
    assert total["displacement_cm"] == pytest.approx(6.8) and total["collisions"] == 1
    assert total["peak_tilt_deg"] == 30.0
    assert total_damage([])["peak_tilt_deg"] == 0.0
