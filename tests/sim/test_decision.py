"""The behaviour adjustment flies the target's formation, or says why not."""

from __future__ import annotations

import numpy as np
import pytest

from sim.behaviour import Behaviour
from sim.decision import FORMATION_CODE_BAND, adjust, wanted_prototype
from sim.formations import PROTOTYPE_CODES, FormationAdjuster
from sim.regions import bounds_region

pytestmark = pytest.mark.fast

CENTRE = np.array([100.0, 100.0])


def _wants(code: float, **overrides: float) -> Behaviour:
    values = {"inner_m": 8.0, "height_m": 20.0, "speed_mps": 4.0, "safety_m": 5.0}
    values.update(overrides)
    return Behaviour(formation=code, **values)


@pytest.fixture(scope="module")
def adjuster() -> FormationAdjuster:
    return FormationAdjuster(5)


@pytest.mark.parametrize(("flown", "code"), [("diamond", 0.5), ("ring", 0.5), ("ring", 1.0)])
def test_the_formation_follows_the_target_in_open_space(
    adjuster: FormationAdjuster, flown: str, code: float
) -> None:
    """The session's sticky formations: wedge answered while diamond was flown, the
    prediction back at wedge after a ring, line abreast after a ring. The old switch
    margin (25 m² against a code term of 16 m² between neighbours) kept the one flown."""
    region = bounds_region(CENTRE, (0.0, 0.0, 200.0, 200.0))
    out = adjust(
        adjuster, region, _wants(code), path_point_m=CENTRE, heading_rad=0.3, current=flown
    )
    wanted = min(PROTOTYPE_CODES, key=lambda k: abs(PROTOTYPE_CODES[k] - code))
    assert out.formation == out.wanted == wanted and out.override is None
    assert out.behaviour.formation == PROTOTYPE_CODES[wanted]


def test_a_code_between_two_prototypes_keeps_the_one_flown() -> None:
    between = 0.5 * (PROTOTYPE_CODES["diamond"] + PROTOTYPE_CODES["wedge"])
    assert wanted_prototype(between + 0.25 * FORMATION_CODE_BAND, "diamond") == "diamond"
    assert wanted_prototype(between + 0.25 * FORMATION_CODE_BAND, None) == "wedge"
    assert wanted_prototype(between + 2.0 * FORMATION_CODE_BAND, "diamond") == "wedge"
    # an answer wants its own nearest prototype, whatever is flown
    assert wanted_prototype(between + 0.25 * FORMATION_CODE_BAND, "diamond", band=0.0) == "wedge"


def test_a_formation_that_does_not_fit_is_overridden_with_its_reason(
    adjuster: FormationAdjuster,
) -> None:
    """A 30 m wide street: line abreast at 8 m spacing (32 m wide) cannot keep 5 m from
    both sides; the adjuster flies another prototype and says why."""
    region = bounds_region(CENTRE, (0.0, 85.0, 200.0, 115.0))
    out = adjust(adjuster, region, _wants(1.0), path_point_m=CENTRE, heading_rad=0.0)
    assert out.wanted == "line" and out.formation != "line"
    assert out.override == "the line abreast does not fit the free space here 5 m from obstacles"
    assert out.behaviour.formation == PROTOTYPE_CODES[out.formation]


def test_no_room_at_all_flies_single_file_and_says_so(adjuster: FormationAdjuster) -> None:
    region = bounds_region(CENTRE, (0.0, 97.0, 200.0, 103.0))  # 6 m wide, 5 m margins
    out = adjust(adjuster, region, _wants(0.5), path_point_m=CENTRE, heading_rad=0.0)
    assert out.formation == "column" and out.loss is None
    assert out.override is not None and out.override.startswith("no formation fits")
