"""The mission loop API the console drives (Algorithm 1 against the two protocols)."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from sim.behaviour import DEFAULT, Behaviour
from sim.features import FEATURE_NAMES
from sim.mission import Mission
from sim.protocols import FixedPreference, GuidanceQuery, NoGuidance, PreferenceEstimate
from sim.records import DecisionRecord, MissionConfig

pytestmark = pytest.mark.fast


class AlwaysAsk:
    """Guidance that asks every time and answers with a fixed behaviour (or expires)."""

    def __init__(self, answer: Behaviour | None) -> None:
        self.answer = answer
        self.queries: list[GuidanceQuery] = []

    def should_ask(self, query: GuidanceQuery) -> bool:
        return True

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        self.queries.append(query)
        return self.answer


def test_mission_runs_decisions_and_reports_state() -> None:
    records: list[DecisionRecord] = []
    config = MissionConfig(seed=3, scene_types=("city_block", "park"), max_duration_s=6.0)
    with Mission(config, FixedPreference(DEFAULT), NoGuidance(), on_decision=records.append) as m:
        while not m.finished:
            m.step()
        snap = m.snapshot()
        metrics = m.metrics()
    assert m.sim_time_s == pytest.approx(6.0)
    assert len(records) == 6
    assert [r.index for r in records] == list(range(6))
    rec = records[-1]
    assert rec.features.shape == (len(FEATURE_NAMES),)
    assert np.all(np.isfinite(rec.features))
    assert not rec.asked and rec.preferred is None and not rec.expired
    assert rec.scene in ("city_block", "park")
    assert snap.positions_m.shape == (5, 3) and snap.velocities_mps.shape == (5, 3)
    assert snap.slots_m.shape == (5, 3)
    assert snap.path_m.ndim == 2 and snap.path_m.shape[1] == 3
    assert snap.region_xy_m.ndim == 2 and snap.region_xy_m.shape[1] == 2
    assert metrics.decisions == 6 and metrics.collisions == 0
    assert 0.0 < metrics.coverage_pct <= 100.0


PREDICTED = Behaviour(inner_m=10.0, height_m=30.0, speed_mps=5.0, safety_m=4.0, formation=0.7)


def test_an_expired_query_falls_back_to_the_prediction() -> None:
    """Not the slowest, safest behaviour for the rest of the segment (once the last
    80 s of a mission at 0.5 m/s): what the model predicts this person prefers, held
    for nothing; and no question again within the gap after it."""
    guidance = AlwaysAsk(None)
    records: list[DecisionRecord] = []
    config = MissionConfig(seed=1, scene_types=("lake",), max_duration_s=12.0)
    with Mission(config, FixedPreference(PREDICTED), guidance, on_decision=records.append) as m:
        m.run()
    first = records[0]
    assert first.asked and first.expired and first.preferred is None
    assert first.target == PREDICTED and not first.held
    assert first.adjusted.speed_mps == PREDICTED.speed_mps
    assert first.adjusted.height_m == PREDICTED.height_m
    assert first.formation == "ring" and first.override is None
    assert guidance.queries[0].decision_index == 0
    assert len(guidance.queries) == 1  # query_gap_after_answer_s (30 s) > the mission
    assert all(r.target == PREDICTED and not r.held for r in records)


def test_no_question_within_the_gap_after_an_answer() -> None:
    """Questions came 10 s apart in a session; now at least query_gap_after_answer_s."""
    guidance = AlwaysAsk(DEFAULT)
    records: list[DecisionRecord] = []
    config = MissionConfig(
        seed=0,
        scene_types=("lake", "park"),
        max_duration_s=90.0,
        answer_hold_min_s=0.0,
        query_gap_after_answer_s=40.0,
    )
    with Mission(config, FixedPreference(DEFAULT), guidance, on_decision=records.append) as m:
        m.run()
    asked = [r.sim_time_s for r in records if r.asked]
    assert len(asked) >= 2
    assert asked[0] == 0.0 and asked[1] == pytest.approx(40.0)
    assert all(b - a >= 40.0 - 1e-6 for a, b in itertools.pairwise(asked))


def test_an_answer_is_flown_for_its_minimum_time_across_a_segment_change() -> None:
    """Answered 7 s before the swarm enters the next scene: the answer (held for the rest
    of its segment) is carried into the next one until answer_hold_min_s has passed, and
    every held decision flies the answered formation or records why not."""
    answer = Behaviour(inner_m=8.0, height_m=20.0, speed_mps=4.0, safety_m=5.0, formation=0.7)

    class AskAt(AlwaysAsk):
        def should_ask(self, query: GuidanceQuery) -> bool:
            return query.sim_time_s >= 25.0 and not self.queries

    records: list[DecisionRecord] = []
    config = MissionConfig(
        seed=0, scene_types=("lake", "park"), max_duration_s=60.0, answer_hold_min_s=20.0
    )
    with Mission(config, FixedPreference(DEFAULT), AskAt(answer), on_decision=records.append) as m:
        m.run()
    at = next(r for r in records if r.asked)
    assert at.sim_time_s == pytest.approx(25.0)
    changed = next(r for r in records if r.segment_index != at.segment_index)
    assert changed.sim_time_s < at.sim_time_s + 20.0, "the segment should end within the hold"
    held = [r for r in records if at.sim_time_s <= r.sim_time_s < at.sim_time_s + 20.0 - 1e-6]
    assert held and all(r.held and r.target == answer for r in held)
    assert all(r.held_since_s == pytest.approx(25.0) for r in held)
    for r in held:
        assert r.wanted_formation == "ring"
        assert r.formation == "ring" or (r.override and "ring does not fit" in r.override)
    after = [r for r in records if r.sim_time_s >= at.sim_time_s + 20.0 - 1e-6]
    assert after and not after[0].held and after[0].target == DEFAULT


def test_the_snapshot_names_the_segment_scene() -> None:
    records: list[DecisionRecord] = []
    config = MissionConfig(seed=0, scene_types=("lake", "park"), max_duration_s=40.0)
    with Mission(config, FixedPreference(DEFAULT), NoGuidance(), on_decision=records.append) as m:
        while not m.finished:
            m.step()
            if records:
                assert m.snapshot().scene == records[-1].scene


def test_answer_becomes_the_flown_behaviour() -> None:
    wanted = Behaviour(inner_m=6.0, height_m=25.0, speed_mps=3.0, safety_m=4.0, formation=1.0)
    records: list[DecisionRecord] = []
    config = MissionConfig(seed=2, scene_types=("lake",), max_duration_s=1.0)
    with Mission(
        config, FixedPreference(DEFAULT), AlwaysAsk(wanted), on_decision=records.append
    ) as m:
        m.step()
        assert m.behaviour == records[0].adjusted
    rec = records[0]
    assert rec.preferred == wanted and not rec.expired
    assert rec.formation == "line" and rec.loss is not None
    assert rec.adjusted.inner_m == pytest.approx(6.0)


def test_missions_run_in_parallel_threads() -> None:
    results: dict[int, float] = {}

    def run(seed: int) -> None:
        config = MissionConfig(
            seed=seed, scene_types=("forest", "narrow_street"), max_duration_s=3.0
        )
        with Mission(config, FixedPreference(DEFAULT), NoGuidance()) as m:
            m.run()
            results[seed] = float(m.snapshot().positions_m.sum())

    threads = [threading.Thread(target=run, args=(s,)) for s in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == [0, 1, 2]
    assert len(set(results.values())) == 3


def test_same_seed_same_mission() -> None:
    def final(seed: int) -> np.ndarray:
        config = MissionConfig(seed=seed, scene_types=("park",), max_duration_s=3.0)
        with Mission(config, FixedPreference(DEFAULT), NoGuidance()) as m:
            m.run()
            return m.snapshot().positions_m

    np.testing.assert_array_equal(final(4), final(4))


def test_bad_config_is_rejected() -> None:
    with pytest.raises(ValueError, match="num_drones"):
        MissionConfig(num_drones=0)
    with pytest.raises(ValueError, match="scene_types"):
        MissionConfig(scene_types=("moon",))
    with pytest.raises(ValueError, match="physics_hz"):
        MissionConfig(physics_hz=30.0)


class NanVariance:
    def predict(self, features: np.ndarray, *, scene: str) -> PreferenceEstimate:
        return PreferenceEstimate(mean=DEFAULT, var_f=np.full(5, np.nan), uncertainty=np.zeros(5))


def test_nan_preferences_are_a_clear_error() -> None:
    with pytest.raises(ValueError, match="finite"):
        Behaviour(inner_m=float("nan"), height_m=20.0, speed_mps=4.0, safety_m=5.0, formation=0.5)
    config = MissionConfig(seed=0, scene_types=("lake",), max_duration_s=1.0)
    with (
        Mission(config, NanVariance(), NoGuidance()) as m,
        pytest.raises(ValueError, match="var_f"),
    ):
        m.step()


def test_speed_cap_holds_in_flight() -> None:
    slow = Behaviour(inner_m=5.0, height_m=15.0, speed_mps=2.0, safety_m=3.0, formation=0.5)
    config = MissionConfig(seed=5, scene_types=("park", "county"), max_duration_s=15.0)
    with Mission(config, FixedPreference(slow), NoGuidance()) as m:
        top = 0.0
        while not m.finished:
            m.step()
            top = max(top, float(np.linalg.norm(m.snapshot().velocities_mps, axis=1).max()))
        assert m.metrics().speed_violations == 0
    assert 0.5 < top <= 2.0 + 0.05


class BlockingGuidance:
    """Asks once and waits until the test answers, like a person in the browser."""

    def __init__(self) -> None:
        self.asked = threading.Event()
        self.release = threading.Event()
        self.answer: Behaviour | None = None

    def should_ask(self, query: GuidanceQuery) -> bool:
        return query.decision_index == 1

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        self.asked.set()
        assert self.release.wait(timeout=30.0)
        return self.answer


def test_swarm_hovers_while_a_person_is_asked() -> None:
    guidance = BlockingGuidance()
    guidance.answer = Behaviour(
        inner_m=6.0, height_m=30.0, speed_mps=2.0, safety_m=4.0, formation=1.0
    )
    config = MissionConfig(seed=0, scene_types=("lake",), max_duration_s=3.0)
    records: list[DecisionRecord] = []
    with Mission(config, FixedPreference(DEFAULT), guidance, on_decision=records.append) as m:
        worker = threading.Thread(target=m.run)
        worker.start()
        assert guidance.asked.wait(timeout=30.0)
        first = m.snapshot()
        second = m.snapshot()  # snapshots and metrics work while the stepping thread waits
        assert first.sim_time_s == second.sim_time_s == pytest.approx(1.0)
        np.testing.assert_array_equal(first.positions_m, second.positions_m)
        assert m.metrics().decisions == 1
        guidance.release.set()
        worker.join(timeout=60.0)
        assert not worker.is_alive()
        assert m.finished
        times, positions = m.trajectory()
    assert records[1].asked and records[1].adjusted.speed_mps == 2.0
    # the answer holds for the rest of the segment (it used to last one decision)
    assert not records[2].asked and records[2].adjusted.speed_mps == 2.0
    assert times.shape == (3,) and positions.shape == (3, 5, 3)


def test_an_answer_is_flown_for_the_rest_of_its_segment() -> None:
    """Asked once on a one-scene site: the answer is the target at every later decision,
    and no second question is raised while it holds."""
    wanted = Behaviour(inner_m=6.0, height_m=25.0, speed_mps=3.0, safety_m=4.0, formation=1.0)
    guidance = AlwaysAsk(wanted)
    records: list[DecisionRecord] = []
    config = MissionConfig(seed=2, scene_types=("lake",), max_duration_s=20.0)
    with Mission(config, FixedPreference(DEFAULT), guidance, on_decision=records.append) as mission:
        mission.run()
    assert len(guidance.queries) == 1 and records[0].asked
    assert all(r.target == wanted and r.held for r in records)
    assert {r.segment_index for r in records} == {0}


@pytest.mark.slow
def test_a_new_segment_releases_the_answer() -> None:
    """On a site of two scene types the held answer ends when the swarm's scene changes."""
    wanted = Behaviour(inner_m=6.0, height_m=25.0, speed_mps=6.0, safety_m=4.0, formation=1.0)

    class AskOnce(AlwaysAsk):
        def should_ask(self, query: GuidanceQuery) -> bool:
            return not self.queries

    records: list[DecisionRecord] = []
    config = MissionConfig(seed=0, scene_types=("lake", "park"), max_duration_s=240.0)
    with Mission(
        config, FixedPreference(DEFAULT), AskOnce(wanted), on_decision=records.append
    ) as mission:
        mission.run()
    first = records[0].segment_index
    same = [r for r in records if r.segment_index == first]
    hold_s = config.answer_hold_min_s
    later = [r for r in records if r.segment_index != first and r.sim_time_s >= hold_s]
    assert later, "the route should leave the first scene segment"
    assert all(r.target == wanted for r in same)
    assert all(r.target == DEFAULT and not r.held for r in later)
