"""The experimenter's dashboard: studies, live sessions, learning, withdrawal, pilots.

``/admin`` is the page; it logs in with the admin token and calls the
``/api/admin/…`` routes below with it. Any session's 3D view can be watched
read-only at ``/w/<key>/view/``, where the key is the session id and the time it
was issued, signed with the admin token (the iframe cannot send a header, and the key
opens only that view). A key works for ``PLBA_WATCH_LINK_TTL_S`` after it was issued,
until the experimenter revokes the session's watch links; any other key is a 401.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import logging
import re
import time
from dataclasses import asdict

from fastapi import APIRouter, Request, WebSocket, status
from fastapi.responses import HTMLResponse

from app.api.routes.studies import study_public
from app.api.ui_schemas import (
    FailureOut,
    Learning,
    ModelVersion,
    Overview,
    PilotIn,
    PilotOut,
    PreferenceRow,
    SessionRow,
    WithdrawOut,
)
from app.deps import AdminDep, AppState, StateDep
from app.frontend import page, problem_page, view_html
from app.schemas import BehaviourOut, StudyCreate, StudyPublic
from app.services.launch import study_config
from app.services.pilot import PilotRun, PilotRunner
from app.viewer.proxy import relay, watcher_may_send
from db import dashboard, participation, records
from db.failures import SessionFailures, session_failures

logger = logging.getLogger(__name__)

router = APIRouter(tags=["admin"])


_WATCH_KEY = re.compile(r"([A-Za-z0-9_-]{1,64})\.([0-9]{1,12})\.([0-9a-f]{32})")


def watch_key(admin_token: str, session_id: str, issued: int | None = None) -> str:
    """The key of a session's read-only view: its id, when it was issued (Unix seconds,
    now when None) and an HMAC of both."""
    issued = int(time.time()) if issued is None else issued
    message = f"watch:{session_id}:{issued}".encode()
    mac = hmac.new(admin_token.encode(), message, hashlib.sha256).hexdigest()[:32]
    return f"{session_id}.{issued}.{mac}"


def _watched_session(state: AppState, key: str) -> tuple[str, float] | None:
    """The session a watch key opens and when the key expires (Unix time), or None
    for a malformed, forged, expired or revoked key."""
    match = _WATCH_KEY.fullmatch(key)
    if match is None:
        return None
    session_id, issued = match.group(1), int(match.group(2))
    expected = watch_key(state.admin_token, session_id, issued)
    if not hmac.compare_digest(expected.encode(), key.encode()):
        return None
    now = time.time()
    expires = issued + state.settings.watch_link_ttl_s
    if not issued - 60 <= now < expires:
        return None
    revoked_at = dashboard.watch_links_revoked_at(state.database, session_id)
    if revoked_at is not None and issued <= revoked_at:
        return None
    return session_id, expires


def _pilots(request: Request, state: AppState) -> PilotRunner:
    runner: PilotRunner | None = getattr(request.app.state, "pilots", None)
    if runner is None:
        # Bots send the admin token: to this process on the machine itself, never
        # through the public URL (a proxy, a tunnel, another host).
        runner = PilotRunner(state.settings.internal_url, state.admin_token)
        request.app.state.pilots = runner
    return runner


@router.get("/admin", response_class=HTMLResponse, include_in_schema=False)
def dashboard_page() -> HTMLResponse:
    return page("admin.html")


@router.put("/api/admin/studies/{study_id}")
def edit_study(study_id: str, body: StudyCreate, state: StateDep, _: AdminDep) -> StudyPublic:
    """Replace a study's name and configuration (running sessions keep theirs)."""
    dashboard.update_study(state.database, study_id, body.name, body.config.model_dump())
    return study_public(records.get_study(state.database, study_id))


def _session_row(
    state: AppState, row: dashboard.SessionSummary, failures: SessionFailures
) -> SessionRow:
    session_id = row.id
    live = state.manager.status(session_id)
    behaviour = None
    if live.behaviour is not None:
        behaviour = BehaviourOut(**live.behaviour.to_dict())
    return SessionRow(
        session_id=session_id,
        participant_id=row.participant_id,
        participant_label=row.participant_label,
        condition=row.condition,
        pilot=row.pilot,
        state=row.state,
        progress=live.progress,
        sim_time_s=live.sim_time_s,
        scene=live.scene,
        behaviour=behaviour,
        answered=row.answered,
        expired=row.expired,
        pending=row.pending,
        created_at=row.created_at,
        watch_url=f"/w/{watch_key(state.admin_token, session_id)}/view/",
        failures=failures.count,
        latest_failures=[FailureOut(**asdict(f)) for f in failures.latest],
    )


@router.get("/api/admin/studies/{study_id}/overview")
def overview(study_id: str, state: StateDep, _: AdminDep) -> Overview:
    """The study's configuration, participant counts and every session, live, with the
    failures recorded for each (how many, and the latest causes)."""
    study = records.get_study(state.database, study_id)
    counts = dashboard.participant_counts(state.database, study_id)
    # Sessions first: a failure is recorded before its session turns aborted, so
    # failures read after the rows include every failure of an aborted row.
    rows = dashboard.session_rows(state.database, study_id)
    failures = session_failures(state.database, study_id)
    return Overview(
        study_id=study_id,
        name=str(study["name"]),
        config=study_config(study),
        join_url=f"{state.settings.base_url}/join/{study_id}",
        consented=counts["consented"],
        declined=counts["declined"],
        withdrawn=counts["withdrawn"],
        sessions=[_session_row(state, r, failures.get(r.id, SessionFailures())) for r in rows],
    )


@router.get("/api/admin/studies/{study_id}/learning")
def learning(study_id: str, state: StateDep, _: AdminDep) -> Learning:
    """Model versions, the learning curve and the per-environment preference table."""
    records.get_study(state.database, study_id)
    versions = dashboard.model_versions(state.database, study_id)
    curve = dashboard.learning_curve(versions)
    counts = sorted({n for _, n, _ in curve})
    errors: dict[str, list[float | None]] = {}
    for condition, n, error in curve:
        errors.setdefault(condition, [None] * len(counts))[counts.index(n)] = error
    return Learning(
        versions=[ModelVersion(**v) for v in versions],
        curve_num_data=counts,
        curve_error=errors,
        preferences=[
            PreferenceRow(
                scene=r["scene"],
                n=r["n"],
                mean=BehaviourOut(**r["mean"]),
                var=BehaviourOut(**r["var"]),
            )
            for r in dashboard.preference_table(state.database, study_id)
        ],
    )


@router.post("/api/admin/participants/{participant_id}/withdraw")
def withdraw(participant_id: str, state: StateDep, _: AdminDep) -> WithdrawOut:
    """Stop the participant's sessions, delete their rows, keep an audit event."""
    sessions = participation.participant_sessions(state.database, participant_id)
    for session in sessions:
        state.manager.stop(session.session_id)
    deleted = participation.withdraw_participant(state.database, participant_id)
    for study_id in {s.study_id for s in sessions}:
        state.manager.relearn(study_id)
    logger.info("participant %s withdrawn: %s", participant_id, deleted)
    return WithdrawOut(participant_id=participant_id, deleted=deleted)


def _pilot_out(run: PilotRun) -> PilotOut:
    return PilotOut(
        pilot_id=run.pilot_id,
        study_id=run.study_id,
        sessions=len(run.results),
        running=run.running,
        answered=sum(r.answered for r in run.results),
        expired=sum(r.expired for r in run.results),
        errors=[e for r in run.results for e in r.errors],
    )


@router.post("/api/admin/studies/{study_id}/pilot", status_code=status.HTTP_201_CREATED)
def start_pilot(
    study_id: str, body: PilotIn, request: Request, state: StateDep, _: AdminDep
) -> PilotOut:
    """Start scripted participants (``app.bot``) on the study; watch them in the sessions."""
    records.get_study(state.database, study_id)
    run = _pilots(request, state).start(
        study_id, body.sessions, speed=body.speed, max_queries=body.max_queries
    )
    return _pilot_out(run)


@router.get("/api/admin/studies/{study_id}/pilots")
def list_pilots(study_id: str, request: Request, state: StateDep, _: AdminDep) -> list[PilotOut]:
    return [_pilot_out(r) for r in _pilots(request, state).runs(study_id)]


@router.post("/api/admin/sessions/{session_id}/watch/revoke")
async def revoke_watch_links(
    session_id: str, request: Request, state: StateDep, _: AdminDep
) -> dict[str, object]:
    """End every watch link of the session issued so far; open watch views close now."""
    revoked_at = int(time.time())
    dashboard.revoke_watch_links(state.database, session_id, revoked_at)
    watchers: dict[str, set[WebSocket]] = getattr(request.app.state, "watchers", {})
    closed = 0
    for websocket in list(watchers.get(session_id, ())):
        closed += 1
        with contextlib.suppress(RuntimeError):
            await websocket.close(code=4401)
    return {"session_id": session_id, "revoked_at": revoked_at, "closed": closed}


_WATCH_UNAUTHORISED = (
    "This view link is not valid",
    "The link is wrong, has expired or was revoked: open the session again from the dashboard.",
)


@router.get("/w/{key}/view/", response_class=HTMLResponse, include_in_schema=False)
def watch_page(key: str, state: StateDep) -> HTMLResponse:
    """A session's 3D view for the experimenter, read-only."""
    watched = _watched_session(state, key)
    if watched is None:
        return problem_page(*_WATCH_UNAUTHORISED, status_code=401)
    if state.manager.viewer_port(watched[0]) is None:
        return problem_page(
            "This view is not available",
            "The session is not running right now.",
            status_code=404,
        )
    return HTMLResponse(view_html())


@router.websocket("/w/{key}/view")
async def watch_socket(websocket: WebSocket, key: str) -> None:
    state: AppState = websocket.app.state.plba
    watched = _watched_session(state, key)
    if watched is None:
        await websocket.close(code=4401)
        return
    session_id, expires = watched
    address = state.manager.viewer_address(session_id)
    if address is None:
        await websocket.close(code=4404)
        return
    host, port = address
    if not hasattr(websocket.app.state, "watchers"):
        websocket.app.state.watchers = {}
    watchers: dict[str, set[WebSocket]] = websocket.app.state.watchers
    watchers.setdefault(session_id, set()).add(websocket)
    try:
        await relay(
            websocket,
            port,
            host=host,
            forward=watcher_may_send,
            who="watcher",
            until=expires,
        )
    finally:
        watchers.get(session_id, set()).discard(websocket)
