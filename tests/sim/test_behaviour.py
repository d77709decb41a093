"""The behaviours' vocabulary in ``sim.behaviour`` is consistent with itself: every
slider reaches both ends of its range, the starting and fallback behaviours lie on it,
and a person can set each formation prototype's code exactly."""

from __future__ import annotations

import math

import pytest

from sim.behaviour import (
    BEHAVIOUR_NAMES,
    BEHAVIOUR_RANGES,
    BEHAVIOURS,
    CONSERVATIVE,
    DEFAULT,
    FORMATION_PROTOTYPES,
    RANGE_HIGH,
    RANGE_LOW,
    BehaviourTerm,
)
from sim.formations import PROTOTYPE_CODES

pytestmark = pytest.mark.fast


def _on_grid(value: float, low: float, step: float) -> bool:
    steps = (value - low) / step
    return math.isclose(steps, round(steps), abs_tol=1e-9)


def test_the_names_units_and_ranges_come_from_the_terms() -> None:
    assert BEHAVIOUR_NAMES == ("inner", "height", "speed", "safety", "formation")
    assert {t.name: (t.low, t.high) for t in BEHAVIOURS} == BEHAVIOUR_RANGES
    assert list(RANGE_LOW) == [t.low for t in BEHAVIOURS]
    assert list(RANGE_HIGH) == [t.high for t in BEHAVIOURS]
    labels = {t.name: t.field_label for t in BEHAVIOURS}
    assert labels["height"] == "Flying height (m)" and labels["speed"] == "Speed limit (m/s)"
    assert labels["formation"] == "Formation (0 column … 1 line abreast)"


@pytest.mark.parametrize("term", BEHAVIOURS, ids=BEHAVIOUR_NAMES)
def test_each_slider_reaches_both_ends_and_the_behaviours_a_mission_uses(
    term: BehaviourTerm,
) -> None:
    assert term.low < term.high and term.step > 0
    assert _on_grid(term.high, term.low, term.step)
    for behaviour in (DEFAULT, CONSERVATIVE):
        value = behaviour.to_dict()[term.name]
        assert term.low <= value <= term.high
        assert _on_grid(value, term.low, term.step)


def test_each_prototype_code_can_be_set_on_the_formation_slider() -> None:
    (formation,) = [t for t in BEHAVIOURS if t.name == "formation"]
    codes = [p.code for p in FORMATION_PROTOTYPES]
    assert codes == sorted(codes) and (codes[0], codes[-1]) == (formation.low, formation.high)
    assert all(_on_grid(c, formation.low, formation.step) for c in codes)
    assert {p.name: p.code for p in FORMATION_PROTOTYPES} == PROTOTYPE_CODES
