"""app.closed_loop: simulated participants through the console's learner, policy and
mission (tiny missions; the targets are measured by ``python -m app.closed_loop``)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from app.closed_loop import (
    DecisionOutcome,
    ParticipantResult,
    SimulatedParticipant,
    main,
    population,
    run_closed_loop,
    summarise,
    yoked_schedules,
)
from models import calibrate_threshold
from models.participants import Population
from sim.behaviour import Behaviour
from sim.descriptors import DESCRIPTOR_NAMES

pytestmark = pytest.mark.fast


class _Constant:
    """A participant who always wants the same behaviour, exactly."""

    def __init__(self, behaviour: Behaviour) -> None:
        self.behaviour = behaviour

    def answer(
        self, scene: str, descriptors: Mapping[str, float], rng: np.random.Generator
    ) -> Behaviour:
        return self.behaviour

    def truth(self, scene: str, descriptors: Mapping[str, float]) -> Behaviour:
        return self.behaviour


def test_run_closed_loop_returns_the_records() -> None:
    people = population("logit", 2, seed=0)
    results = run_closed_loop(people, condition="plba", seed=2, mission_duration_s=20.0)
    assert [r.index for r in results] == [0, 1]
    for result in results:
        assert len(result.decisions) == 20
        first = result.decisions[0]
        assert first.sim_time_s == 0.0 and isinstance(first.flown, Behaviour)
        assert set(first.descriptors) == set(DESCRIPTOR_NAMES)
        assert isinstance(first.asked, bool) and first.scene
        for d in result.decisions:
            assert (d.answer is not None) <= d.asked
    metrics = summarise(results, mission_duration_s=20.0, skip_first=0)
    assert set(metrics) >= {"flown_error", "questions_per_session", "within_segment_sd"}
    assert 0.0 <= metrics["flown_error"] < 1.0


@pytest.mark.slow
def test_answers_hold_and_the_learner_carries_over() -> None:
    """A person who wants one behaviour everywhere: after they answer, it is flown; the
    next participant of the same condition starts closer to it than the first did."""
    wanted = Behaviour(inner_m=14.0, height_m=45.0, speed_mps=6.0, safety_m=8.0, formation=0.5)
    people = [_Constant(wanted) for _ in range(3)]
    results = run_closed_loop(
        people, condition="plba", seed=2, mission_duration_s=40.0, threshold=0.05
    )
    first = results[0]
    asked = [i for i, d in enumerate(first.decisions) if d.asked]
    assert asked, "the first participant is asked"
    for d in first.decisions[asked[0] :]:
        if d.segment_index == first.decisions[asked[0]].segment_index:
            assert d.target == wanted and d.held
    start_error = [abs(r.decisions[0].target.height_m - wanted.height_m) for r in results]
    assert start_error[2] < start_error[0]
    assert summarise(results, mission_duration_s=40.0)["answer_kept"] == 1.0


def _outcome(
    t_s: float,
    segment: int,
    *,
    formation: str,
    override: str | None = None,
    answer: Behaviour | None = None,
    target: Behaviour,
) -> DecisionOutcome:
    return DecisionOutcome(
        sim_time_s=t_s,
        scene="park",
        segment_index=segment,
        descriptors={},
        flown=target,
        target=target,
        asked=answer is not None,
        answer=answer,
        truth=target,
        formation=formation,
        override=override,
        held=True,
    )


def test_answer_kept_counts_every_answer_and_the_formation_flown() -> None:
    """The old measure skipped answers whose segment ended within 10 s and compared only
    the target: an answer flown 5 s, or flown in another formation without a reason,
    counted as kept or not at all."""
    ring = Behaviour(inner_m=8.0, height_m=20.0, speed_mps=4.0, safety_m=5.0, formation=0.7)
    short_segment = [
        _outcome(0.0, 0, formation="ring", answer=ring, target=ring),
        *(
            _outcome(float(t), 1 if t >= 4 else 0, formation="ring", target=ring)
            for t in range(1, 8)
        ),
    ]
    result = ParticipantResult(index=0, decisions=short_segment)
    metrics = summarise([result], mission_duration_s=8.0, skip_first=0, answer_hold_min_s=6.0)
    assert metrics["answers"] == 1.0 and metrics["answer_kept"] == 1.0
    assert metrics["formation_as_answered"] == 1.0
    silent = [*short_segment[:3], _outcome(3.0, 0, formation="diamond", target=ring)]
    metrics = summarise(
        [ParticipantResult(index=0, decisions=silent)],
        mission_duration_s=8.0,
        skip_first=0,
        answer_hold_min_s=6.0,
    )
    assert metrics["answer_kept"] == 0.0 and metrics["formation_as_answered"] == 0.75
    reasoned = [
        *short_segment[:3],
        _outcome(3.0, 0, formation="diamond", override="the ring does not fit", target=ring),
    ]
    metrics = summarise(
        [ParticipantResult(index=0, decisions=reasoned)],
        mission_duration_s=8.0,
        skip_first=0,
        answer_hold_min_s=6.0,
    )
    assert metrics["answer_kept"] == 1.0 and metrics["formation_as_answered"] == 0.75


def test_last_answer_and_fixed() -> None:
    wanted = Behaviour(inner_m=14.0, height_m=45.0, speed_mps=6.0, safety_m=8.0, formation=1.0)
    people = [_Constant(wanted)]
    last = run_closed_loop(people, condition="last_answer", seed=2, mission_duration_s=30.0)
    fixed = run_closed_loop(people, condition="fixed", seed=2, mission_duration_s=30.0)
    assert any(d.asked for d in last[0].decisions)
    # both fly the answer for the rest of its segment; nothing else differs at t = 0
    assert last[0].decisions[0].target == fixed[0].decisions[0].target


def test_yoked_conditions_replay_the_plba_schedule() -> None:
    people = population("logit", 1, seed=0)
    plba = run_closed_loop(people, "plba", seed=2, mission_duration_s=60.0, threshold=0.05)
    schedules = yoked_schedules(plba)
    assert schedules[0], "plba asked somewhere"
    fixed = run_closed_loop(people, "fixed", seed=2, mission_duration_s=60.0, schedules=schedules)
    assert yoked_schedules(fixed) == schedules
    assert fixed[0].questions == plba[0].questions


@pytest.mark.slow
def test_query_rate_after_calibration() -> None:
    """The calibrated threshold gives simulated participants the target rate (±1)."""
    people = population("logit", 2, seed=1)

    def rate(threshold: float) -> float:
        results = run_closed_loop(
            people, "plba", seed=2, mission_duration_s=90.0, threshold=threshold
        )
        return float(np.mean([r.questions for r in results]))

    threshold, got = calibrate_threshold(rate, 2.0, iterations=5)
    assert abs(got - 2.0) <= 1.0
    assert abs(rate(threshold) - got) < 1e-9  # the same seed gives the same sessions


def test_simulated_participant_prefers_by_scene() -> None:
    person = SimulatedParticipant(Population.sample(size=1, seed=0)[0])
    flat = dict.fromkeys(DESCRIPTOR_NAMES, 0.0)
    forest, lake = person.truth("forest", flat), person.truth("lake", flat)
    assert forest.speed_mps < lake.speed_mps and forest.inner_m < lake.inner_m
    rng = np.random.default_rng(0)
    answer = person.answer("forest", flat, rng)
    assert abs(answer.speed_mps - forest.speed_mps) < 3.0


def test_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="condition"):
        run_closed_loop([], condition="bandit")
    with pytest.raises(ValueError, match="mission_duration_s"):
        run_closed_loop([], mission_duration_s=0.0)
    with pytest.raises(SystemExit):
        main(["--participants", "0"])


@pytest.mark.slow
def test_cli_prints_one_json_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    argv = ["--json", "--participants", "1", "--duration-s", "15", "--world", "logit"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(report["logit"]) >= {"plba", "linear", "last_answer", "fixed", "targets"}
    assert json.loads((tmp_path / "closed_loop.json").read_text()) == report
    assert "| plba |" in (tmp_path / "closed_loop.md").read_text()
