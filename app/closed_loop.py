"""Closed-loop evaluation through the console's own code (no server, no database).

Simulated participants take part one after another in one study condition: each
flies a whole mission (:class:`sim.mission.Mission`) with the condition's
:class:`~app.services.learner.StudyLearner` (shared and carried over, as in a
study) and the console's :class:`~models.QueryPolicy`; when the policy asks,
the participant answers from their own preference at the place (with noise),
the learner learns it and the swarm flies it for the rest of the scene segment
and at least the study's ``answer_hold_min_s``.

    from app.closed_loop import run_closed_loop
    results = run_closed_loop(participants, condition="plba", seed=0, mission_duration_s=600.0)

A participant is anything with ``answer(scene, descriptors, rng) -> Behaviour``
(a noisy answer) and ``truth(scene, descriptors) -> Behaviour`` (the noiseless
preference); :class:`SimulatedParticipant` adapts the people of
:mod:`models.participants`. ``python -m app.closed_loop --json [--quick]`` runs
them through ``plba``, ``linear``, ``last_answer`` and ``fixed`` in two simulated
worlds and prints the metrics of :func:`summarise` per world and condition;
``--calibrate`` bisects the query threshold for a target number of questions.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from app.calibration import calibrated_threshold, write_calibration
from app.schemas import StudyConfig
from app.services.learner import StudyLearner
from app.services.runner import policy_allows
from models import QueryPolicy, calibrate_threshold
from models.environments import WITHIN_SCENE_SD, archetype
from models.participants import Participant, Population
from models.query import MAX_UNCERTAINTY
from sim.behaviour import RANGE_HIGH, RANGE_LOW, Behaviour
from sim.descriptors import DESCRIPTOR_NAMES
from sim.formations import nearest_prototype
from sim.mission import Mission
from sim.protocols import GuidanceQuery
from sim.records import DecisionRecord, MissionConfig

log = logging.getLogger(__name__)

CONDITIONS: tuple[str, ...] = ("plba", "linear", "last_answer", "fixed")
_SPAN = RANGE_HIGH - RANGE_LOW
CALIBRATION_PEOPLE_OFFSET = 100
KEPT_TOLERANCE = 1e-6
ANSWER_HOLD_MIN_S: float = StudyConfig.model_fields["answer_hold_min_s"].default
"""The studies' default minimum time an answer is flown (simulated s)."""
QUERY_GAP_AFTER_ANSWER_S: float = StudyConfig.model_fields["query_gap_after_answer_s"].default
"""The studies' default time without a question after an answer (simulated s)."""


class ClosedLoopParticipant(Protocol):
    """A simulated person, seen from the closed loop."""

    def answer(
        self, scene: str, descriptors: Mapping[str, float], rng: np.random.Generator
    ) -> Behaviour: ...

    def truth(self, scene: str, descriptors: Mapping[str, float]) -> Behaviour: ...


# How a place's descriptors (standardised, site-wide) move the interpretable
# descriptors of models.environments away from the scene's archetype: clutter,
# openness, water, building height, vegetation, structure.
_PLACE_TO_Z: tuple[tuple[tuple[str, float], ...], ...] = (
    (("building_frac_60m", 0.5), ("tree_frac_60m", 0.5)),
    (("open_water_frac_60m", 0.7), ("clearance_5m_mean_60m", 0.3)),
    (("open_water_frac_20m", 1.0),),
    (("top_height_mean_60m", 1.0),),
    (("tree_frac_20m", 1.0),),
    (("building_frac_20m", 0.7), ("bridge_frac_60m", 0.3)),
)


@dataclass(frozen=True)
class SimulatedParticipant:
    """A :class:`models.participants.Participant` at the places of the flood site.

    Their interpretable descriptors ``z`` at a place are the scene's archetype moved
    by at most :data:`models.environments.WITHIN_SCENE_SD` per descriptor by the
    place's own descriptors (more buildings and trees than the site's average:
    more cluttered; more open water: more open), so preferences differ between
    scene types and, a little, within one.
    """

    person: Participant

    def z(self, scene: str, descriptors: Mapping[str, float]) -> NDArray[np.float64]:
        """``(6,)`` interpretable descriptors of the place."""
        shift = np.array([sum(w * descriptors[name] for name, w in terms) for terms in _PLACE_TO_Z])
        out: NDArray[np.float64] = np.clip(
            archetype(scene) + WITHIN_SCENE_SD * np.tanh(shift), 0.0, 1.0
        )
        return out

    def answer(
        self, scene: str, descriptors: Mapping[str, float], rng: np.random.Generator
    ) -> Behaviour:
        values = self.person.answer_at(self.z(scene, descriptors), rng)[0]
        return Behaviour.from_array(np.clip(values, RANGE_LOW, RANGE_HIGH))

    def truth(self, scene: str, descriptors: Mapping[str, float]) -> Behaviour:
        return Behaviour.from_array(self.person.preference_at(self.z(scene, descriptors))[0])


@dataclass(frozen=True)
class DecisionOutcome:
    """One decision point of a closed-loop session.

    Attributes:
        sim_time_s: simulated time of the decision.
        scene: scene type under the swarm; ``segment_index`` its segment's number.
        descriptors: place descriptors, keyed by :data:`sim.descriptors.DESCRIPTOR_NAMES`.
        flown: H'' flown after the decision (after the safe adjustment).
        target: the behaviour handed to the adjuster (prediction or held answer).
        asked: whether the participant was asked; ``answer`` their answer.
        truth: the participant's noiseless preference here.
        formation: the prototype flown; ``override`` why it (or the height) is not what
            the target asked for (``None``: it is).
        held: the target is a held answer.
    """

    sim_time_s: float
    scene: str
    segment_index: int
    descriptors: dict[str, float]
    flown: Behaviour
    target: Behaviour
    asked: bool
    answer: Behaviour | None
    truth: Behaviour
    formation: str = "column"
    override: str | None = None
    held: bool = False


@dataclass(frozen=True)
class ParticipantResult:
    """A participant's session: its decisions, in order."""

    index: int
    decisions: list[DecisionOutcome]

    @property
    def questions(self) -> int:
        return sum(d.asked for d in self.decisions)


class _Guidance:
    """The console's guidance without a person at a browser: the runner's policy
    check, and an answer from the simulated participant handed to the learner."""

    def __init__(
        self,
        *,
        policy: QueryPolicy,
        participant: ClosedLoopParticipant,
        learner: StudyLearner,
        session_id: str,
        rng: np.random.Generator,
        first_query_after_s: float,
    ) -> None:
        self._policy = policy
        self._participant = participant
        self._learner = learner
        self._session_id = session_id
        self._rng = rng
        self._first_query_after_s = first_query_after_s

    def should_ask(self, query: GuidanceQuery) -> bool:
        return policy_allows(self._policy, query, self._first_query_after_s)

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        self._policy.record_ask(query.sim_time_s)
        answer = self._participant.answer(query.scene, _named(query.descriptors), self._rng)
        self._learner.learn(self._session_id, query.descriptors, answer, scene=query.scene)
        return answer


def _named(x: NDArray[np.float64]) -> dict[str, float]:
    return {n: float(v) for n, v in zip(DESCRIPTOR_NAMES, x, strict=True)}


def run_closed_loop(
    participants: Sequence[ClosedLoopParticipant],
    condition: str = "plba",
    seed: int = 0,
    mission_duration_s: float = 600.0,
    *,
    yoked: bool = False,
    threshold: float | None = None,
    budget: int = 12,
    min_interval_s: float = 10.0,
    entry_window_s: float = 5.0,
    first_query_after_s: float = 5.0,
    num_drones: int = 5,
    schedules: Sequence[tuple[float, ...]] | None = None,
    answer_hold_min_s: float = ANSWER_HOLD_MIN_S,
    query_gap_after_answer_s: float = QUERY_GAP_AFTER_ANSWER_S,
) -> list[ParticipantResult]:
    """Run ``participants`` one after another as one study condition.

    The condition's learner is shared and carries over; each participant flies a
    mission of ``mission_duration_s`` simulated seconds on the site of ``seed``.
    ``threshold`` defaults to the console's calibrated one. ``schedules`` (yoked):
    participant ``i`` is asked at the times ``schedules[i]`` (simulated seconds), as
    the console replays a plba partner's schedule (:func:`yoked_schedules`).
    """
    if condition not in CONDITIONS:
        raise ValueError(f"condition must be one of {', '.join(CONDITIONS)}, got {condition!r}")
    if not (math.isfinite(mission_duration_s) and mission_duration_s > 0):
        raise ValueError(f"mission_duration_s must be positive, got {mission_duration_s!r}")
    learner = StudyLearner(None, "closed-loop", condition, yoked=yoked, background=False, seed=seed)
    config = MissionConfig(
        seed=seed,
        num_drones=num_drones,
        max_duration_s=mission_duration_s,
        answer_hold_min_s=answer_hold_min_s,
        query_gap_after_answer_s=query_gap_after_answer_s,
    )
    results: list[ParticipantResult] = []
    for index, participant in enumerate(participants):
        session_id = f"participant-{index}"
        policy = QueryPolicy(
            threshold=calibrated_threshold() if threshold is None else threshold,
            min_interval_s=min_interval_s,
            budget=budget,
            entry_window_s=entry_window_s,
            schedule=None if schedules is None else schedules[index % len(schedules)],
        )
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, 7]))
        guidance = _Guidance(
            policy=policy,
            participant=participant,
            learner=learner,
            session_id=session_id,
            rng=rng,
            first_query_after_s=first_query_after_s,
        )
        records: list[DecisionRecord] = []
        with Mission(
            config, learner.for_session(session_id), guidance, on_decision=records.append
        ) as mission:
            mission.run()
        learner.end_session(session_id)
        decisions = []
        for r in records:
            named = _named(r.descriptors)
            decisions.append(
                DecisionOutcome(
                    sim_time_s=r.sim_time_s,
                    scene=r.scene,
                    segment_index=r.segment_index,
                    descriptors=named,
                    flown=r.adjusted,
                    target=r.target,
                    asked=r.asked,
                    answer=r.preferred,
                    truth=participant.truth(r.scene, named),
                    formation=r.formation,
                    override=r.override,
                    held=r.held,
                )
            )
        results.append(ParticipantResult(index=index, decisions=decisions))
    return results


def yoked_schedules(results: Sequence[ParticipantResult]) -> list[tuple[float, ...]]:
    """When each participant was asked (a plba run's, for its yoked partners)."""
    return [tuple(d.sim_time_s for d in r.decisions if d.asked) for r in results]


def _scaled(b: Behaviour) -> NDArray[np.float64]:
    out: NDArray[np.float64] = (b.to_array() - RANGE_LOW) / _SPAN
    return out


def summarise(
    results: Sequence[ParticipantResult],
    *,
    mission_duration_s: float,
    skip_first: int = 2,
    answer_hold_min_s: float = ANSWER_HOLD_MIN_S,
) -> dict[str, float]:
    """The closed-loop metrics of one condition; every one of them counts the formation.

    * ``flown_error``: over the second half of each mission, the mean over the five
      behaviours (the formation's code among them) of ((flown − truth) / range)²,
      averaged over participants after the first ``skip_first``; ``formation_error``
      the same for the formation code alone;
    * ``questions_per_session``: mean questions asked;
    * ``within_segment_sd``: median over scene segments with no new answer (and at
      least 3 decisions) of the mean over behaviours of the flown behaviour's sd
      over its range;
    * ``answer_kept``: share of answers, whatever their segment's length, that every
      decision of their first ``answer_hold_min_s`` (or up to the mission's end) takes
      as its target and flies in the answer's formation, or records the override;
    * ``formation_as_answered``: share of the decisions holding an answer that fly the
      answer's own formation (the rest are safety overrides, each with its reason).
    """
    later = [r for r in results if r.index >= skip_first] or list(results)
    errors, formation_errors = [], []
    for r in later:
        half = [d for d in r.decisions if d.sim_time_s >= mission_duration_s / 2.0]
        if half:
            errors.append(
                float(np.mean([np.mean((_scaled(d.flown) - _scaled(d.truth)) ** 2) for d in half]))
            )
            formation_errors.append(
                float(np.mean([(d.flown.formation - d.truth.formation) ** 2 for d in half]))
            )
    sds: list[float] = []
    kept: list[bool] = []
    as_answered: list[bool] = []
    for r in results:
        segments: dict[int, list[DecisionOutcome]] = {}
        for d in r.decisions:
            segments.setdefault(d.segment_index, []).append(d)
        for decisions in segments.values():
            if len(decisions) >= 3 and not any(d.asked for d in decisions):
                flown = np.stack([_scaled(d.flown) for d in decisions])
                sds.append(float(flown.std(axis=0).mean()))
        for i, d in enumerate(r.decisions):
            if not (d.asked and d.answer is not None):
                continue
            kept.append(_kept(d.answer, r.decisions[i:], answer_hold_min_s))
            wanted = nearest_prototype(d.answer.clipped().formation)
            for e in r.decisions[i:]:
                if not e.held or (e is not d and e.asked):
                    break
                as_answered.append(e.formation == wanted)
    return {
        "flown_error": float(np.mean(errors)) if errors else float("nan"),
        "formation_error": float(np.mean(formation_errors)) if formation_errors else float("nan"),
        "questions_per_session": float(np.mean([r.questions for r in results])),
        "within_segment_sd": float(np.median(sds)) if sds else float("nan"),
        "answer_kept": float(np.mean(kept)) if kept else float("nan"),
        "answers": float(len(kept)),
        "formation_as_answered": float(np.mean(as_answered)) if as_answered else float("nan"),
        "participants": float(len(results)),
    }


def _kept(answer: Behaviour, since: Sequence[DecisionOutcome], hold_min_s: float) -> bool:
    """Whether every decision of ``since`` (the answer's own first) within ``hold_min_s``
    of the answer targets it and flies its formation, or says why not."""
    target = answer.clipped().to_array()
    wanted = nearest_prototype(answer.clipped().formation)
    t0 = since[0].sim_time_s
    for d in since:
        if d.sim_time_s >= t0 + hold_min_s - 1e-6:
            break
        if np.max(np.abs(d.target.to_array() - target) / _SPAN) > KEPT_TOLERANCE:
            return False
        if d.formation != wanted and d.override is None:
            return False
    return True


World = Literal["logit", "misspecified"]


def population(world: World, size: int, seed: int) -> list[SimulatedParticipant]:
    """``size`` simulated participants of ``world`` (see :mod:`models.participants`)."""
    if world == "logit":
        people = Population.sample(size=size, seed=seed)
    else:
        people = Population.sample(size=size, seed=seed, world="misspecified")  # type: ignore[call-arg]
    return [SimulatedParticipant(p) for p in people]


def evaluate(
    *,
    worlds: Sequence[World],
    size: int,
    mission_duration_s: float,
    seed: int,
    yoked: bool,
    threshold: float | None = None,
) -> dict[str, Any]:
    """Every condition in every world; returns the JSON-ready report."""
    out: dict[str, Any] = {
        "participants": size,
        "mission_duration_s": mission_duration_s,
        "seed": seed,
        "yoked": yoked,
        "threshold": calibrated_threshold() if threshold is None else threshold,
        "target_questions": _target_questions(),
    }
    for world in worlds:
        people = population(world, size, seed)
        table: dict[str, dict[str, float]] = {}
        schedules: list[tuple[float, ...]] | None = None
        for condition in CONDITIONS:  # plba first: the others are yoked to its schedule
            started = time.perf_counter()
            results = run_closed_loop(
                people,
                condition,
                seed=seed,
                mission_duration_s=mission_duration_s,
                yoked=yoked,
                threshold=threshold,
                schedules=schedules,
            )
            if yoked and condition == "plba":
                schedules = yoked_schedules(results)
            table[condition] = summarise(results, mission_duration_s=mission_duration_s)
            table[condition]["wall_s"] = time.perf_counter() - started
            log.info("%s / %s: %s", world, condition, table[condition])
        plba, last, fixed = (table[c]["flown_error"] for c in ("plba", "last_answer", "fixed"))
        table["targets"] = {  # type: ignore[assignment]
            "plba_over_last_answer": plba / last,
            "plba_over_fixed": plba / fixed,
        }
        out[world] = table
    return out


def _target_questions() -> float | None:
    from app.calibration import calibration

    value = calibration().get("target_questions")
    return None if value is None else float(value)


def _study_questions(
    people_seed: int, size: int, seed: int, mission_duration_s: float, threshold: float
) -> float:
    """Mean questions per session of one simulated ``plba`` study (a worker's job)."""
    people = population("logit", size, people_seed)
    results = run_closed_loop(
        people, "plba", seed=seed, mission_duration_s=mission_duration_s, threshold=threshold
    )
    return float(np.mean([r.questions for r in results]))


def calibrate(
    *,
    target: float,
    size: int,
    mission_duration_s: float,
    seed: int,
    iterations: int,
    studies: int = 2,
    low: float = 0.05,
    high: float = MAX_UNCERTAINTY,
) -> dict[str, Any]:
    """Bisect the threshold for ``target`` questions per session (``plba``, logit world,
    on the site of ``seed``). Each rate is the mean over ``studies`` simulated studies of
    ``size`` people, run in parallel processes, with other people than :func:`evaluate`
    meets (population seeds ``seed + CALIBRATION_PEOPLE_OFFSET · k``)."""
    people_seeds = [seed + CALIBRATION_PEOPLE_OFFSET * (k + 1) for k in range(studies)]
    trace: list[tuple[float, float]] = []

    def questions_at(threshold: float) -> float:
        with ProcessPoolExecutor(max_workers=studies, mp_context=get_context("spawn")) as pool:
            rates = list(
                pool.map(
                    _study_questions,
                    people_seeds,
                    [size] * studies,
                    [seed] * studies,
                    [mission_duration_s] * studies,
                    [threshold] * studies,
                )
            )
        rate = float(np.mean(rates))
        trace.append((threshold, rate))
        log.info("threshold %.3f: %.2f questions per session (%s)", threshold, rate, rates)
        return rate

    threshold, rate = calibrate_threshold(
        questions_at, target, low=low, high=high, iterations=iterations
    )
    return {
        "threshold": threshold,
        "questions_per_session": rate,
        "target_questions": target,
        "participants": size,
        "studies": studies,
        "people_seeds": people_seeds,
        "mission_duration_s": mission_duration_s,
        "seed": seed,
        "trace": trace,
    }


_COLUMNS = (
    "flown_error",
    "formation_error",
    "questions_per_session",
    "within_segment_sd",
    "answer_kept",
    "formation_as_answered",
)


def report_markdown(report: Mapping[str, Any]) -> str:
    """The closed-loop report as a Markdown table per world."""
    lines = [
        "# Closed-loop evaluation",
        "",
        f"`python -m app.closed_loop --json`: {report['participants']} simulated participants "
        f"one after another per condition, {report['mission_duration_s']:.0f} s missions on "
        f"site {report['seed']}, yoked: {report['yoked']}, threshold "
        f"{report['threshold']:.3f} (target {report['target_questions']} questions per "
        "session). Errors are range-normalised squared errors of the flown behaviour "
        "against the participant's noiseless preference, over the second half of each "
        "mission, averaged over participants after the first two.",
    ]
    for world in ("logit", "misspecified"):
        table = report.get(world)
        if table is None:
            continue
        lines += ["", f"## {world} world", "", "| condition | " + " | ".join(_COLUMNS) + " |"]
        lines.append("|---" * (len(_COLUMNS) + 1) + "|")
        for condition in CONDITIONS:
            row = table[condition]
            lines.append(f"| {condition} | " + " | ".join(f"{row[c]:.4f}" for c in _COLUMNS) + " |")
        targets = table["targets"]
        lines += [
            "",
            f"plba / last_answer = {targets['plba_over_last_answer']:.3f} (target ≤ 0.8), "
            f"plba / fixed = {targets['plba_over_fixed']:.3f} (target ≤ 0.5).",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m app.closed_loop", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--quick", action="store_true", help="fewer people, shorter missions")
    parser.add_argument("--participants", type=int, default=None)
    parser.add_argument("--duration-s", type=float, default=None)
    parser.add_argument(
        "--seed",
        type=int,
        default=2,
        help="site and participants (2: a route over four scene types, cluttered to open)",
    )
    parser.add_argument("--world", choices=("logit", "misspecified", "both"), default="both")
    parser.add_argument("--not-yoked", action="store_true", help="each condition's own schedule")
    parser.add_argument("--threshold", type=float, default=None)
    parser.add_argument("--calibrate", action="store_true", help="bisect the threshold")
    parser.add_argument("--target", type=float, default=3.0, help="questions per session")
    parser.add_argument("--studies", type=int, default=2, help="calibration studies per rate")
    parser.add_argument("--low", type=float, default=0.05, help="calibration bracket")
    parser.add_argument("--high", type=float, default=MAX_UNCERTAINTY, help="calibration bracket")
    parser.add_argument("--write", action="store_true", help="store the calibrated threshold")
    parser.add_argument("--out", type=Path, default=None, help="also write JSON and Markdown here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    size = args.participants if args.participants is not None else (4 if args.quick else 10)
    duration = args.duration_s if args.duration_s is not None else (240.0 if args.quick else 600.0)
    if size < 1 or duration <= 0:
        parser.error("--participants and --duration-s must be positive")
    if args.calibrate:
        record = calibrate(
            target=args.target,
            size=size,
            mission_duration_s=duration,
            seed=args.seed,
            iterations=4 if args.quick else 7,
            studies=args.studies,
            low=args.low,
            high=args.high,
        )
        if args.write:
            write_calibration(record)
        print(json.dumps(record))
        return 0
    worlds: list[World] = ["logit", "misspecified"] if args.world == "both" else [args.world]
    report = evaluate(
        worlds=worlds,
        size=size,
        mission_duration_s=duration,
        seed=args.seed,
        yoked=not args.not_yoked,
        threshold=args.threshold,
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "closed_loop.json").write_text(json.dumps(report, indent=2) + "\n", "utf-8")
        (args.out / "closed_loop.md").write_text(report_markdown(report), "utf-8")
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
