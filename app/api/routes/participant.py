"""The participant's way in and out: study link, consent, practice, page events, debrief.

``/join/<study>`` is the study link. Reopening it resumes the same session: the
browser keeps the session's token in a cookie scoped to the study, and a
Prolific-style label (``PROLIFIC_PID`` …) finds the session from any browser
(its link is then renewed, since only a hash of a token is stored).
"""

from __future__ import annotations

import logging

from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.responses import HTMLResponse

from app.api.ui_schemas import ConsentIn, Debrief, JoinIn, JoinOut, PageEventIn, StudyIntro
from app.core.security import hash_token, new_token
from app.deps import SessionDep, StateDep
from app.frontend import page, problem_page
from app.services.manager import study_config
from app.services.runner import new_id
from db import NotFound, participation, records

logger = logging.getLogger(__name__)

router = APIRouter(tags=["participant"])

PRACTICE_EVENT = "practice_done"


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
    if not state.database.query("SELECT id FROM studies WHERE id = ?", (study_id,)):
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


def _resume(
    state: StateDep, study_id: str, body: JoinIn, cookie_token: str | None
) -> tuple[str, str] | None:
    """The session this visitor already has, and a working token for it."""
    session_id = _from_cookie(state, study_id, cookie_token)
    if session_id is not None:
        return session_id, str(cookie_token)
    label = body.label
    if label is None:
        return None
    token = new_token()
    row = participation.resume_by_label(state.database, study_id, label, hash_token(token))
    return None if row is None else (str(row["id"]), token)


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
    """Resume this visitor's session of the study, or 404 when they have none yet."""
    _study(state, study_id)
    found = _resume(state, study_id, body, request.cookies.get(_cookie_name(study_id)))
    if found is None:
        raise HTTPException(status_code=404, detail="no session yet")
    return _joined(state, response, study_id, *found)


@router.post("/api/join/{study_id}/consent")
def consent(
    study_id: str, body: ConsentIn, request: Request, response: Response, state: StateDep
) -> JoinOut:
    """Agree (a session is created, or the existing one resumed) or decline.

    Declining stores only the decline: a participant row with its time. Agreeing
    looks the label up, creates the session and records the consent in one write
    transaction, so a double submit resumes the first session instead of making a
    second, and a failure leaves neither a session nor a consent behind.
    """
    _study(state, study_id)
    if not body.agree:
        participation.record_decline(state.database, study_id, new_id("p"), body.label)
        response.delete_cookie(_cookie_name(study_id))
        return JoinOut(status="declined")
    cookie_token = request.cookies.get(_cookie_name(study_id))
    resumed = _from_cookie(state, study_id, cookie_token)
    if resumed is not None:
        return _joined(state, response, study_id, resumed, str(cookie_token))
    session_id, token, created = state.manager.join_with_consent(study_id, body.label)
    joined = _joined(state, response, study_id, session_id, token)
    return joined.model_copy(update={"status": "joined"}) if created else joined


@router.post("/api/sessions/{session_id}/events", status_code=status.HTTP_204_NO_CONTENT)
def page_event(body: PageEventIn, access: SessionDep, state: StateDep) -> Response:
    """Record what the participant's page saw: focus, blur, hidden, practice done."""
    payload: dict[str, object] = {}
    if body.elapsed_s is not None:
        payload["elapsed_s"] = body.elapsed_s
    records.add_session_event(state.database, access.session["id"], body.kind, payload)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/api/sessions/{session_id}/debrief")
def debrief(access: SessionDep, state: StateDep) -> Debrief:
    """The completion code and the return link, once the session's data is saved."""
    row = records.get_session(state.database, access.session["id"])
    if row["state"] != "finished":
        return Debrief(state=row["state"], completion_code=None, return_url=None)
    code = str(row["completion_code"])
    config = study_config(records.get_study(state.database, row["study_id"]))
    url = config.prolific_return_url
    return Debrief(
        state="finished",
        completion_code=code,
        return_url=None if url is None else url.replace("{code}", code),
    )
