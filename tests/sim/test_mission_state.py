"""A mission's exported state: it round-trips exactly, and a mission restored from it
continues as the exported one did (the console resumes sessions with it)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sim.behaviour import DEFAULT, Behaviour
from sim.mission import Mission
from sim.mission_state import STATE_VERSION, MissionState
from sim.protocols import FixedPreference, GuidanceQuery, NoGuidance
from sim.records import DecisionRecord, MissionConfig

pytestmark = pytest.mark.fast

CONFIG = MissionConfig(seed=3, scene_types=("park",), max_duration_s=40.0)
ANSWER = Behaviour(9.0, 22.0, 3.0, 6.0, 0.7)
ASK_AT = 6
EXPORT_AT = 12


class AnswerOnce:
    """Guidance that asks at decision :data:`ASK_AT` and answers with :data:`ANSWER`."""

    def should_ask(self, query: GuidanceQuery) -> bool:
        return query.decision_index == ASK_AT

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        return ANSWER


def _run_exporting(
    until_s: float, records: list[DecisionRecord]
) -> tuple[bytes, bytes, list[DecisionRecord]]:
    """Fly :data:`CONFIG` to ``until_s``; the state exported at decision :data:`EXPORT_AT`,
    the final state, and the decisions after the export."""
    exported: dict[str, bytes] = {}
    mission: Mission

    def on_decision(record: DecisionRecord) -> None:
        records.append(record)
        if record.index == EXPORT_AT:
            exported["state"] = mission.export_state().to_bytes()

    with Mission(CONFIG, FixedPreference(DEFAULT), AnswerOnce(), on_decision=on_decision) as m:
        mission = m
        m.run(until_s)
        final = m.export_state().to_bytes()
    return exported["state"], final, [r for r in records if r.index > EXPORT_AT]


def test_state_round_trips_exactly() -> None:
    saved, _, _ = _run_exporting(EXPORT_AT + 1.0, [])
    state = MissionState.from_bytes(saved)
    # the export holds the answer asked for at ASK_AT, held for the rest of the segment
    assert state.held == ANSWER.clipped()
    assert state.decisions == EXPORT_AT + 1
    assert state.time_s == pytest.approx(EXPORT_AT * CONFIG.decision_period_s)
    with Mission(CONFIG, FixedPreference(DEFAULT), NoGuidance()) as restored:
        restored.restore(state)
        assert restored.sim_time_s == state.time_s
        assert restored.decisions == state.decisions
        assert restored.behaviour == state.behaviour
        snapshot = restored.snapshot()
        np.testing.assert_array_equal(snapshot.positions_m, state.world.positions_m)
        np.testing.assert_array_equal(snapshot.velocities_mps, state.world.velocities_mps)
        np.testing.assert_array_equal(snapshot.slots_m, state.slots_m)
        # everything, to the last bit: exporting the restored mission gives the same bytes
        assert restored.export_state().to_bytes() == saved


def test_restored_mission_continues_as_the_uninterrupted_one() -> None:
    end_s = 30.0
    saved, uninterrupted, after = _run_exporting(end_s, [])
    records: list[DecisionRecord] = []
    # no guidance is needed: the answer is held in the state, and nothing asks after it
    with Mission(
        CONFIG, FixedPreference(DEFAULT), NoGuidance(), on_decision=records.append
    ) as restored:
        restored.restore(MissionState.from_bytes(saved))
        restored.run(end_s - restored.sim_time_s)
        continued = restored.export_state().to_bytes()
        metrics = restored.metrics()
    assert [r.index for r in records] == [r.index for r in after]
    assert [r.sim_time_s for r in records] == [r.sim_time_s for r in after]
    assert all(r.held and r.target == ANSWER.clipped() for r in records)
    assert [r.adjusted for r in records] == [r.adjusted for r in after]
    assert continued == uninterrupted
    assert metrics.decisions == after[-1].index + 1


def test_restore_refuses_another_configuration() -> None:
    saved, _, _ = _run_exporting(EXPORT_AT + 1.0, [])
    other = dataclasses.replace(CONFIG, seed=4)
    with Mission(other, FixedPreference(DEFAULT), NoGuidance()) as mission:
        before = mission.export_state().to_bytes()
        with pytest.raises(ValueError, match="configuration"):
            mission.restore(MissionState.from_bytes(saved))
        assert mission.export_state().to_bytes() == before


def test_from_bytes_refuses_what_is_not_a_state_of_this_version() -> None:
    saved, _, _ = _run_exporting(EXPORT_AT + 1.0, [])
    payload = json.loads(saved)
    payload["version"] = 0
    with pytest.raises(ValueError, match="version 0"):
        MissionState.from_bytes(json.dumps(payload).encode())
    with pytest.raises(ValueError, match="not a mission state"):
        MissionState.from_bytes(b"\x00not json")
    behaviour_only = {"version": STATE_VERSION, "state": payload["state"]["fields"]["behaviour"]}
    with pytest.raises(ValueError, match="holds a Behaviour"):
        MissionState.from_bytes(json.dumps(behaviour_only).encode())
