"""The participant's way in and out: study link, consent, practice, page events, debrief.

``/join/<study>`` is the study link. Reopening it resumes the same session: the
browser keeps the session's token in a cookie scoped to the study (and the session's
own link ``/s/<token>`` keeps working). A Prolific-style label (``PROLIFIC_PID`` …) is
no password: it never opens a session. A label-only resume is answered exactly like
one for a label nobody has (no enumeration), audited and rate-limited per client; a
consent whose label already has a session is refused (409) and the owner's link is
never touched.

Consents and page events are rate-limited per client address (429 with
``Retry-After``); a consent while the console runs as many sessions as it allows is
answered 503 "the study is full right now" with ``Retry-After`` (the page retries).
"""

from __future__ import annotations

import logging
from typing import Literal

from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.responses import HTMLResponse, JSONResponse

from app.api.limits import client_limits, client_of, full_json, too_many
from app.api.ui_schemas import ConsentIn, Debrief, JoinIn, JoinOut, PageEventIn, StudyIntro
from app.core.ids import new_id
from app.core.ratelimit import Limited
from app.deps import SessionDep, StateDep
from app.frontend import page, problem_page
from app.services.launch import study_config
from app.services.live import StudyFull
from db import NotFound, participation, records

logger = logging.getLogger(__name__)

router = APIRouter(tags=["participant"])

PRACTICE_EVENT = "practice_done"
PAGE_GONE = frozenset({"page_closed", "page_hidden"})
"""Page events after which nobody may be watching the session."""
_NO_SESSION = "no session of this study in this browser yet"
LABEL_TAKEN = (
    "This participant ID has already started this study in another browser or on another "
    "device. Please continue there (open the study link or your session link in that "
    "browser); if you cannot, contact the researcher."
)


def _cookie_name(study_id: str) -> str:
    return f"plba_{study_id}"


def _study(state: StateDep, study_id: str) -> dict[str, object]:
    try:
        return records.get_study(state.database, study_id)
    except NotFound as exc:
        raise HTTPException(status_code=404, detail="this study link is not valid") from exc


@router.get("/join/{study_id}", response_class=HTMLResponse, include_in_schema=False)
def join_page(study_id: str, state: StateDep) -> HTMLResponse:
    """The study link: consent, instructions with a practice prompt, then the session."""
    if not records.study_exists(state.database, study_id):
        return problem_page(
            "This study link is not valid",
            "Please check that you copied the whole link, or contact the researcher.",
            status_code=404,
        )
    return page("join.html")


@router.get("/api/join/{study_id}")
def study_intro(study_id: str, state: StateDep) -> StudyIntro:
    """What a visitor of the study link reads before consenting."""
    study = _study(state, study_id)
    config = study_config(study)
    return StudyIntro(
        study_id=study_id,
        name=str(study["name"]),
        consent_text=config.consent_text,
        query_timeout_s=config.query_timeout_s,
    )


def _from_cookie(state: StateDep, study_id: str, cookie_token: str | None) -> str | None:
    """The session of the study this browser's cookie opens (its token stays valid)."""
    if cookie_token:
        row = state.manager.session_for_token(cookie_token)
        if row is not None and row["study_id"] == study_id:
            return str(row["id"])
    return None


def _check_label_rate(request: Request, state: StateDep) -> None:
    """429 when this client has used up its label-only attempts (the same answer for
    any label)."""
    limiter = client_limits(request, state.settings).label_resume
    wait = limiter.retry_after(client_of(request, state.settings))
    if wait is not None:
        raise HTTPException(
            status_code=status.HTTP_429_TOO_MANY_REQUESTS,
            detail="too many attempts to resume by participant ID from this address; "
            f"try again in {int(wait) // 60 + 1} minutes",
            headers={"Retry-After": str(int(wait) + 1)},
        )


def _count_label_attempt(request: Request, state: StateDep) -> None:
    client_limits(request, state.settings).label_resume.hit(client_of(request, state.settings))


def _refuse_label_only(request: Request, state: StateDep, study_id: str, label: str) -> None:
    """A label-only resume: audited, counted, never answered differently for a label
    that has a session; no token is made and the owner's link is untouched."""
    _check_label_rate(request, state)
    _count_label_attempt(request, state)
    row = participation.find_session_by_label(state.database, study_id, label)
    if row is None:
        records.add_study_event(state.database, study_id, "label_resume_refused", {"known": False})
    else:
        records.add_session_event(
            state.database, str(row["id"]), "label_resume_refused", {"state": row["state"]}
        )
    raise HTTPException(status_code=404, detail=_NO_SESSION)


def _joined(
    state: StateDep, response: Response, study_id: str, session_id: str, token: str
) -> JoinOut:
    response.set_cookie(
        _cookie_name(study_id),
        token,
        httponly=True,
        samesite="lax",
        max_age=7 * 24 * 3600,
        secure=state.settings.secure_cookies,
    )
    return JoinOut(
        status="resumed",
        session_url=f"/s/{token}",
        token=token,
        session_id=session_id,
        practice_done=participation.has_session_event(state.database, session_id, PRACTICE_EVENT),
    )


@router.post("/api/join/{study_id}/resume")
def resume(
    study_id: str, body: JoinIn, request: Request, response: Response, state: StateDep
) -> JoinOut:
    """Resume the session this browser's study cookie opens, or 404.

    A label alone (``PROLIFIC_PID`` …, no cookie) resumes nothing: it gets the same 404
    whether or not the label has a session, is recorded as an event and is limited
    per client (429 with ``Retry-After``).
    """
    _study(state, study_id)
    cookie_token = request.cookies.get(_cookie_name(study_id))
    session_id = _from_cookie(state, study_id, cookie_token)
    if session_id is not None:
        return _joined(state, response, study_id, session_id, str(cookie_token))
    if body.label is not None:
        _refuse_label_only(request, state, study_id, body.label)
    raise HTTPException(status_code=404, detail=_NO_SESSION)


@router.post("/api/join/{study_id}/consent", response_model=JoinOut)
def consent(
    study_id: str, body: ConsentIn, request: Request, response: Response, state: StateDep
) -> JoinOut | JSONResponse:
    """Agree (a session is created, or this browser's resumed) or decline.

    Declining stores only the decline: a participant row with its time. Agreeing
    looks the label up, creates the session and records the consent in one write
    transaction, so a failure leaves neither a session nor a consent behind. A label
    that already has a session is refused (409, audited, counted against the
    client's label attempts): only that browser's cookie or its link opens it.

    Each client may send ``PLBA_CONSENT_PER_HOUR`` consents (429 with ``Retry-After``
    after that); a new session is refused with 503 and ``Retry-After`` while the
    console runs ``PLBA_MAX_RUNNING_SESSIONS`` sessions (such a refusal writes nothing
    and does not count against the client's consents: the page retries it).
    """
    _study(state, study_id)
    cookie_token = request.cookies.get(_cookie_name(study_id))
    resumed = _from_cookie(state, study_id, cookie_token)
    if body.agree and resumed is None:
        try:
            state.manager.check_room()
        except StudyFull as exc:
            return full_json(exc)
    _take(request, state, "consent")
    if not body.agree:
        participation.record_decline(state.database, study_id, new_id("p"), body.label)
        response.delete_cookie(_cookie_name(study_id))
        return JoinOut(status="declined")
    if resumed is not None:
        return _joined(state, response, study_id, resumed, str(cookie_token))
    if body.label is not None:
        _check_label_rate(request, state)
    try:
        session_id, token, created = state.manager.join_with_consent(study_id, body.label)
    except StudyFull as exc:
        return full_json(exc)
    except participation.LabelTaken as exc:
        _count_label_attempt(request, state)
        records.add_session_event(state.database, exc.session_id, "label_join_refused", {})
        raise HTTPException(status_code=status.HTTP_409_CONFLICT, detail=LABEL_TAKEN) from exc
    joined = _joined(state, response, study_id, session_id, token)
    return joined.model_copy(update={"status": "joined"}) if created else joined


def _take(request: Request, state: StateDep, which: Literal["consent", "events"]) -> None:
    """Count one consent or page event of this client, or 429 naming the limit."""
    settings, limits = state.settings, client_limits(request, state.settings)
    if which == "consent":
        limiter, what = limits.consent, f"{settings.consent_per_hour} consents per hour"
    else:
        limiter, what = limits.events, f"{settings.events_per_minute} page events per minute"
    try:
        limiter.take(client_of(request, settings), what)
    except Limited as exc:
        raise too_many(exc) from exc


@router.post("/api/sessions/{session_id}/events", status_code=status.HTTP_204_NO_CONTENT)
def page_event(
    body: PageEventIn, request: Request, access: SessionDep, state: StateDep
) -> Response:
    """Record what the participant's page saw: focus, blur, hidden, practice done, its
    3D view showing the scene (``view_shown``: no question is raised before it on a
    console with 3D views) (``PLBA_EVENTS_PER_MINUTE`` per client, then 429 with
    ``Retry-After``)."""
    _take(request, state, "events")
    payload: dict[str, object] = {}
    if body.elapsed_s is not None:
        payload["elapsed_s"] = body.elapsed_s
    records.add_session_event(state.database, access.session["id"], body.kind, payload)
    if body.kind in PAGE_GONE:
        # The tab was closed or hidden: the session pauses within seconds once its 3D
        # view has disconnected too (no question expires while nobody watches).
        state.manager.page_left(access.session["id"])
    elif body.kind == "page_visible":
        state.manager.page_back(access.session["id"])
    elif body.kind == "view_shown":
        # The page's 3D view has drawn the scene: the mission may ask from now on.
        state.manager.view_shown(access.session["id"])
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/api/sessions/{session_id}/debrief")
def debrief(access: SessionDep, state: StateDep) -> Debrief:
    """The completion code and the return link, once the session's data is saved (a
    session whose mission failed has its code once the participant finished it)."""
    row = records.get_session(state.database, access.session["id"])
    if not row["completion_code"]:
        return Debrief(state=row["state"], completion_code=None, return_url=None)
    code = str(row["completion_code"])
    config = study_config(records.get_study(state.database, row["study_id"]))
    url = config.prolific_return_url
    return Debrief(
        state=row["state"],
        completion_code=code,
        return_url=None if url is None else url.replace("{code}", code),
    )
