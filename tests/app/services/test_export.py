"""The console's export (:mod:`app.services.export`): the codebook's names of the list
entries are the simulator's, and the rounding of simulated times loses none of the
mission's time steps."""

from __future__ import annotations

import pytest

from app.schemas import StudyConfig
from app.services.export import vector_elements
from app.services.launch import mission_config
from db.export import SIM_TIME_DECIMALS
from sim.descriptors import DESCRIPTOR_NAMES, DESCRIPTOR_UNITS
from sim.features import FEATURE_NAMES, FEATURE_UNITS

pytestmark = pytest.mark.fast


def test_the_entries_are_named_from_the_simulators_lists() -> None:
    elements = vector_elements()
    assert [e["name"] for e in elements["features"]] == list(FEATURE_NAMES)
    assert [e["name"] for e in elements["descriptors"]] == list(DESCRIPTOR_NAMES)
    assert (len(elements["features"]), len(elements["descriptors"])) == (24, 38)
    assert [e["unit"] for e in elements["features"]] == [FEATURE_UNITS[n] for n in FEATURE_NAMES]
    assert elements["descriptors"][11]["unit"] == DESCRIPTOR_UNITS["clearance_5m_m"] == "m"
    assert all(e["meaning"] for entries in elements.values() for e in entries)


def test_simulated_times_are_whole_steps_at_the_exports_resolution() -> None:
    """Every simulated time the console stores is a sum of control periods (decision
    points come every decision period): both are whole at the export's decimals."""
    config = mission_config({"seed": 1}, StudyConfig())
    resolution = 10.0**-SIM_TIME_DECIMALS
    for step_s in (1.0 / config.control_hz, config.decision_period_s):
        steps = step_s / resolution
        assert abs(steps - round(steps)) < 1e-6, step_s
