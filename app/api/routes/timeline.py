"""The experimenter's plots: a session's timeline of the behaviour flown, and per
condition the learning curve with its spread across participants (admin token).

- ``GET /api/admin/sessions/{id}/timeline``: the behaviour flown at each decision (the
  adjusted H'', five behaviours against simulated time), the scene segments and every
  question (answered with its preferred behaviour, or expired).
- ``GET /api/admin/studies/{id}/learning-spread``: for each condition and answer number
  k (a participant's k-th answer in the study), the median and quartiles across
  participants of the error of the prediction the k-th question was asked under against
  the answer given (:func:`app.services.learner.scaled_error`: the mean over behaviours
  of the squared difference over the behaviour's range; 0 exact, 1 a whole range off).
  Real sessions of participants who have not withdrawn only.
"""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter
from pydantic import BaseModel

from app.deps import AdminDep, StateDep
from app.schemas import BehaviourOut
from app.services.learner import scaled_error
from db import timeline
from sim.behaviour import BEHAVIOUR_NAMES

router = APIRouter(tags=["admin"])


class FlownOut(BaseModel):
    sim_time_s: float
    scene: str
    flown: BehaviourOut | None
    """The adjusted behaviour flown from this decision (None if none was stored)."""
    formation: str
    asked: bool


class SegmentOut(BaseModel):
    index: int
    scene: str
    start_s: float
    end_s: float


class TimelineQueryOut(BaseModel):
    query_id: str
    sim_time_s: float
    scene: str
    state: str
    """``answered``, ``expired`` or ``pending``."""
    preferred: BehaviourOut | None
    response_time_s: float | None


class TimelineOut(BaseModel):
    session_id: str
    condition: str
    samples: list[FlownOut]
    segments: list[SegmentOut]
    queries: list[TimelineQueryOut]


class SpreadPoint(BaseModel):
    answer_number: int
    participants: int
    median: float
    q1: float
    q3: float


class LearningSpreadOut(BaseModel):
    conditions: dict[str, list[SpreadPoint]]
    """Per condition, one point per answer number that any participant reached."""


def _behaviour(values: timeline.Behaviour5 | None) -> BehaviourOut | None:
    if values is None:
        return None
    return BehaviourOut(**dict(zip(BEHAVIOUR_NAMES, values, strict=True)))


@router.get("/api/admin/sessions/{session_id}/timeline")
def session_timeline(session_id: str, state: StateDep, _: AdminDep) -> TimelineOut:
    """The session's behaviour flown, scene segments and questions, in simulated time."""
    found = timeline.session_timeline(state.database, session_id)
    return TimelineOut(
        session_id=found.session_id,
        condition=found.condition,
        samples=[
            FlownOut(
                sim_time_s=s.sim_time_s,
                scene=s.scene,
                flown=_behaviour(s.flown),
                formation=s.formation,
                asked=s.asked,
            )
            for s in found.samples
        ],
        segments=[SegmentOut(**vars(s)) for s in found.segments],
        queries=[
            TimelineQueryOut(
                query_id=q.query_id,
                sim_time_s=q.sim_time_s,
                scene=q.scene,
                state=q.state,
                preferred=_behaviour(q.preferred),
                response_time_s=q.response_time_s,
            )
            for q in found.queries
        ],
    )


def spread(errors: dict[int, list[float]]) -> list[SpreadPoint]:
    """Median and quartiles of the errors at each answer number, in order."""
    points = []
    for number in sorted(errors):
        values = np.asarray(errors[number], dtype=np.float64)
        q1, median, q3 = np.quantile(values, [0.25, 0.5, 0.75])
        points.append(
            SpreadPoint(
                answer_number=number,
                participants=len(values),
                median=float(median),
                q1=float(q1),
                q3=float(q3),
            )
        )
    return points


@router.get("/api/admin/studies/{study_id}/learning-spread")
def learning_spread(study_id: str, state: StateDep, _: AdminDep) -> LearningSpreadOut:
    """Per condition, the prediction error before each answer against the answer number:
    median and quartiles across participants."""
    by_condition: dict[str, dict[int, list[float]]] = {}
    for answer in timeline.answer_predictions(state.database, study_id):
        if answer.predicted is None:  # a question stored without a prediction
            continue
        error = scaled_error(np.asarray(answer.predicted), np.asarray(answer.preferred))
        numbers = by_condition.setdefault(answer.condition, {})
        numbers.setdefault(answer.answer_number, []).append(error)
    return LearningSpreadOut(conditions={c: spread(e) for c, e in sorted(by_condition.items())})
