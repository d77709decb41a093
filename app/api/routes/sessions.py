"""Sessions: create (experimenter), and everything a participant does over REST.

``POST /api/sessions/{id}/start`` is the only route that starts a mission (or resumes a
paused one); every ``GET`` only reads. A participant's ``GET`` marks them present, so
their running mission is not paused as idle (memory only, no row is written).
"""

from __future__ import annotations

from datetime import UTC, datetime

from fastapi import APIRouter, HTTPException, Response, status
from fastapi.responses import JSONResponse

from app.api.limits import full_json
from app.deps import AdminDep, SessionAccess, SessionDep, StateDep
from app.schemas import (
    AnswerCreate,
    AnswerPublic,
    BehaviourIn,
    BehaviourOut,
    FinishPublic,
    QueryPublic,
    SessionCreate,
    SessionCreated,
    SessionPublic,
)
from app.services.live import SessionEnded, StudyFull
from db import live_loop as store
from db.records import BEHAVIOUR_COLUMNS, behaviour_values
from sim.behaviour import BEHAVIOUR_UNITS, Behaviour
from sim.features import FEATURE_NAMES, FEATURE_UNITS

router = APIRouter(prefix="/api/sessions", tags=["sessions"])


def _behaviour(values: list[float]) -> BehaviourOut:
    return BehaviourOut(**dict(zip(BEHAVIOUR_COLUMNS, values, strict=True)))


@router.post("", status_code=status.HTTP_201_CREATED)
def create_session(body: SessionCreate, state: StateDep, _: AdminDep) -> SessionCreated:
    """Create a session; its token goes in the participant's link and nowhere else.

    ``pilot: true`` marks a scripted participant's session (what a pilot run's bots
    send): it trains no model and does not move the real participants' condition turn.
    """
    session_id, token = state.manager.create_session(
        body.study_id, body.participant_label, body.speed, pilot=body.pilot
    )
    return SessionCreated(
        session_id=session_id,
        token=token,
        participant_url=f"{state.settings.base_url}/s/{token}",
    )


def _seen(access: SessionAccess, state: StateDep, *, answers: bool = False) -> None:
    """A participant's poll: their running mission is not idle (nothing starts).

    With the admin token only a client that answers the session's questions counts
    (``answers``: the pending-query poll, which a headless client or a pilot's bot
    makes as the participant); an experimenter reading the status does not keep a
    session from pausing."""
    if answers or not access.is_admin:
        state.manager.seen(access.session["id"])


def _public(access: SessionAccess, state: StateDep) -> SessionPublic:
    session_id = access.session["id"]
    status_ = state.manager.status(session_id)
    return SessionPublic(
        session_id=session_id,
        study_id=status_.row["study_id"],
        condition=status_.row["condition"] if access.is_admin else None,
        state=status_.row["state"],
        sim_time_s=status_.sim_time_s,
        progress=status_.progress,
        scene=status_.scene,
        behaviour=None
        if status_.behaviour is None
        else _behaviour(list(status_.behaviour.as_tuple())),
        pending_query_id=status_.pending_query_id,
        queries_answered=status_.answered,
        queries_expired=status_.expired,
        mission_running=status_.mission_running,
        notice=status_.notice,
        awaiting_view=status_.awaiting_view,
        view=state.manager.has_view,
    )


@router.post("/{session_id}/start", response_model=SessionPublic)
def start_session(access: SessionDep, state: StateDep) -> SessionPublic | JSONResponse:
    """Start the session's mission and its 3D view, or resume it where it was paused or
    stopped by a restart: the only way a mission starts. A mission that runs is left as
    it is (calling again is harmless). What the participant's page calls once it has
    loaded and whenever it finds its mission not running, and what a scripted
    participant calls after creating its session. Returns the session's state as
    ``GET`` does.

    409 when the session has ended (``mission_complete``, ``finished``, ``aborted``) or
    is being finished or withdrawn (``detail`` says which); 503 with ``Retry-After``
    while the console runs as many sessions as it allows (nothing is started or
    written; a pilot session is never refused)."""
    try:
        state.manager.start(access.session["id"])
    except SessionEnded as exc:
        raise HTTPException(status_code=status.HTTP_409_CONFLICT, detail=str(exc)) from exc
    except StudyFull as exc:
        return full_json(exc)
    return _public(access, state)


@router.get("/{session_id}", response_model=SessionPublic)
def get_session(access: SessionDep, state: StateDep) -> SessionPublic:
    """The session's state; reads only (``mission_running`` false: call ``start``).
    Only the experimenter sees the condition."""
    _seen(access, state)
    return _public(access, state)


@router.get(
    "/{session_id}/queries/pending",
    response_model=QueryPublic,
    responses={204: {"description": "no query is open"}},
)
def pending_query(access: SessionDep, state: StateDep) -> QueryPublic | Response:
    """The open query, or 204 when there is none (the model's prediction for the
    experimenter only); reads only."""
    session_id = access.session["id"]
    _seen(access, state, answers=True)
    row = store.pending_query(state.database, session_id)
    if row is None:
        return Response(status_code=status.HTTP_204_NO_CONTENT)
    features = row["features"]
    return QueryPublic(
        query_id=row["id"],
        session_id=session_id,
        decision_idx=row["decision_idx"],
        scene=row["scene"],
        sim_time_s=row["sim_time_s"],
        asked_at=row["asked_at"],
        deadline_at=row["deadline_at"],
        remaining_s=_remaining_s(str(row["deadline_at"])),
        current=_behaviour(behaviour_values(row, "cur")),
        predicted_mean=_behaviour(behaviour_values(row, "pred")) if access.is_admin else None,
        predicted_variance=_behaviour(behaviour_values(row, "var")) if access.is_admin else None,
        features=dict(zip(FEATURE_NAMES, features, strict=False)),
        units={
            **{f"behaviour.{k}": v for k, v in BEHAVIOUR_UNITS.items()},
            **{f"feature.{k}": v for k, v in FEATURE_UNITS.items()},
        },
    )


def _remaining_s(deadline_at: str) -> float:
    """Wall seconds from now to ``deadline_at`` (ISO 8601 with its offset), at least 0."""
    left = datetime.fromisoformat(deadline_at) - datetime.now(UTC)
    return max(0.0, left.total_seconds())


@router.post("/{session_id}/queries/{query_id}/answer", status_code=status.HTTP_201_CREATED)
def answer_query(
    query_id: str, body: AnswerCreate, access: SessionDep, state: StateDep
) -> AnswerPublic:
    """Answer an open query: three 1–7 ratings and the preferred behaviour H'."""
    preferred = Behaviour.from_dict(body.preferred.model_dump())
    try:
        state.manager.answer(
            access.session["id"], query_id, body.ratings.model_dump(), preferred, "rest"
        )
    except store.QueryConflict as exc:
        raise HTTPException(status_code=409, detail=str(exc)) from exc
    return AnswerPublic(query_id=query_id, state="answered")


@router.post(
    "/{session_id}/queries/{query_id}/preview",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={409: {"description": "the query is not open in the session's 3D view"}},
)
def preview_answer(
    query_id: str, body: BehaviourIn, access: SessionDep, state: StateDep
) -> Response:
    """Draw a ghost of the formation ``body`` would fly (spacing, height, shape) in the
    session's 3D view while the participant sets the open query's behaviour; stores
    nothing. 409 when the query is not the one open in the view."""
    preferred = Behaviour.from_dict(body.model_dump())
    if not state.manager.preview(access.session["id"], query_id, preferred):
        raise HTTPException(
            status_code=status.HTTP_409_CONFLICT,
            detail=f"query {query_id!r} is not open in this session's 3D view",
        )
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/{session_id}/finish")
def finish_session(access: SessionDep, state: StateDep) -> FinishPublic:
    """End the session; the completion code comes only after its data is saved. A
    session whose mission failed can be finished too: it gets its code and stays
    ``aborted`` for the experimenter."""
    return FinishPublic(completion_code=state.manager.finish(access.session["id"]))
