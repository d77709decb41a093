"""What the experimenter's timeline and learning-curve plots read: per session the
behaviour flown at each decision, its scene segments and its answers; per study every
answer with the prediction it was asked under."""

from __future__ import annotations

from dataclasses import dataclass

from db.database import Database
from db.records import BEHAVIOUR_COLUMNS, get_session, get_study

Behaviour5 = tuple[float, float, float, float, float]
"""A behaviour in the order of :data:`db.records.BEHAVIOUR_COLUMNS`."""


@dataclass(frozen=True)
class FlownSample:
    """One decision point: the behaviour flown from it (the adjusted H'').

    ``flown`` is None where the decision stored no adjusted behaviour.
    """

    sim_time_s: float
    scene: str
    flown: Behaviour5 | None
    formation: str
    asked: bool


@dataclass(frozen=True)
class Segment:
    """A stretch of flight over one scene type, from its first decision to the next
    segment's first decision (the session's last decision for the last one)."""

    index: int
    scene: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class TimelineQuery:
    """A question of the session: when it was asked (simulated time), how it ended,
    and for an answer the preferred behaviour and the response time."""

    query_id: str
    sim_time_s: float
    scene: str
    state: str
    preferred: Behaviour5 | None
    response_time_s: float | None


@dataclass(frozen=True)
class SessionTimeline:
    session_id: str
    condition: str
    samples: list[FlownSample]
    segments: list[Segment]
    queries: list[TimelineQuery]


def _behaviour(row: dict[str, object], prefix: str) -> Behaviour5 | None:
    values = [row[f"{prefix}_{name}"] for name in BEHAVIOUR_COLUMNS]
    if any(v is None for v in values):
        return None
    a, b, c, d, e = (float(v) for v in values)  # type: ignore[arg-type]
    return a, b, c, d, e


def segments_of(samples: list[FlownSample], segment_ids: list[int | None]) -> list[Segment]:
    """The contiguous runs of ``samples`` with the same segment id (or, where the id is
    missing, the same scene), each ending where the next begins."""
    if len(samples) != len(segment_ids):
        raise ValueError("segment_ids must have one entry per sample")
    runs: list[Segment] = []
    key: object = object()
    for sample, segment_id in zip(samples, segment_ids, strict=True):
        this = (segment_id, sample.scene) if segment_id is not None else ("scene", sample.scene)
        if this != key:
            if runs:
                last = runs[-1]
                runs[-1] = Segment(last.index, last.scene, last.start_s, sample.sim_time_s)
            runs.append(Segment(len(runs), sample.scene, sample.sim_time_s, sample.sim_time_s))
            key = this
    return runs


def session_timeline(database: Database, session_id: str) -> SessionTimeline:
    """The session's decisions, segments and questions, in simulated time.

    Raises:
        NotFound: no such session.
    """
    session = get_session(database, session_id)
    adjusted = ", ".join(f"adj_{n}" for n in BEHAVIOUR_COLUMNS)
    rows = database.query(
        f"SELECT sim_time_s, scene, segment_idx, asked, formation, {adjusted} "
        "FROM decisions WHERE session_id = ? ORDER BY idx",
        (session_id,),
    )
    samples = [
        FlownSample(
            sim_time_s=float(r["sim_time_s"]),
            scene=str(r["scene"]),
            flown=_behaviour(r, "adj"),
            formation=str(r["formation"]),
            asked=bool(r["asked"]),
        )
        for r in rows
    ]
    segments = segments_of(
        samples, [None if r["segment_idx"] is None else int(r["segment_idx"]) for r in rows]
    )
    preferred = ", ".join(f"f.pref_{n}" for n in BEHAVIOUR_COLUMNS)
    queries = database.query(
        f"SELECT q.id, q.sim_time_s, q.scene, q.state, f.response_time_s, {preferred} "
        "FROM queries q LEFT JOIN feedback f ON f.query_id = q.id "
        "WHERE q.session_id = ? ORDER BY q.sim_time_s, q.asked_at",
        (session_id,),
    )
    return SessionTimeline(
        session_id=session_id,
        condition=str(session["condition"]),
        samples=samples,
        segments=segments,
        queries=[
            TimelineQuery(
                query_id=str(q["id"]),
                sim_time_s=float(q["sim_time_s"]),
                scene=str(q["scene"]),
                state=str(q["state"]),
                preferred=_behaviour(q, "pref"),
                response_time_s=None
                if q["response_time_s"] is None
                else float(q["response_time_s"]),
            )
            for q in queries
        ],
    )


@dataclass(frozen=True)
class AnswerPrediction:
    """One answer of a real (not pilot) session of a participant who has not withdrawn,
    with the prediction the question was asked under.

    ``answer_number`` counts the participant's answers in the study from 1, in the
    order they were given.
    """

    participant_id: str
    session_id: str
    condition: str
    answer_number: int
    predicted: Behaviour5 | None
    preferred: Behaviour5


def answer_predictions(database: Database, study_id: str) -> list[AnswerPrediction]:
    """Every answer of the study with its question's prediction, per participant in
    the order given.

    Raises:
        NotFound: no such study.
    """
    get_study(database, study_id)
    columns = ", ".join(f"q.pred_{n}, f.pref_{n}" for n in BEHAVIOUR_COLUMNS)
    rows = database.query(
        f"SELECT s.participant_id, s.id AS session_id, s.condition, {columns} "
        "FROM feedback f JOIN queries q ON q.id = f.query_id "
        "JOIN sessions s ON s.id = f.session_id "
        "JOIN participants p ON p.id = s.participant_id "
        "WHERE s.study_id = ? AND s.pilot = 0 AND p.withdrawn = 0 "
        "ORDER BY s.participant_id, f.created_at, f.id",
        (study_id,),
    )
    counts: dict[str, int] = {}
    out = []
    for r in rows:
        participant = str(r["participant_id"])
        counts[participant] = counts.get(participant, 0) + 1
        preferred = _behaviour(r, "pref")
        if preferred is None:  # never: the schema makes every preference NOT NULL
            continue
        out.append(
            AnswerPrediction(
                participant_id=participant,
                session_id=str(r["session_id"]),
                condition=str(r["condition"]),
                answer_number=counts[participant],
                predicted=_behaviour(r, "pred"),
                preferred=preferred,
            )
        )
    return out
