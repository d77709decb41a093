"""The participant's page and the session's 3D view, behind the session token.

These only read: opening the page or the view never starts a mission or writes a row.
The page's script starts the mission (``POST /api/sessions/{id}/start``) once it has
loaded, and again when it finds it not running (after a pause or a restart). A
participant whose session could not start now (the console runs as many sessions as it
allows) gets "the study is full right now" instead of the page, reloading itself after
``Retry-After``. The view's websocket reaches the session's viser server while its
mission runs (closed with 4404 otherwise; the viser client tries again); a connected
view keeps the session from being paused as idle.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException, WebSocket, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, RedirectResponse

from app.api.limits import full_page
from app.deps import StateDep
from app.frontend import problem_page, view_html
from app.services.live import StudyFull
from app.viewer.proxy import participant_may_send, relay

router = APIRouter(tags=["viewer"])

FRONTEND = Path(__file__).resolve().parents[3] / "frontend"


def _session_for(state: StateDep, token: str) -> str:
    row = state.manager.session_for_token(token)
    if row is None:
        raise HTTPException(status_code=status.HTTP_401_UNAUTHORIZED, detail="invalid link")
    return str(row["id"])


@router.get("/s/{token}", response_class=HTMLResponse, include_in_schema=False)
def participant_page(token: str, state: StateDep) -> HTMLResponse:
    """The participant's session page: the 3D view with a status bar."""
    row = state.manager.session_for_token(token)
    if row is None:
        return problem_page(
            "This link is not valid or has expired",
            "If you opened it from the study page, open the study link again to resume; "
            "otherwise please contact the researcher.",
            status_code=status.HTTP_401_UNAUTHORIZED,
        )
    try:
        state.manager.check_room_for(row)
    except StudyFull as exc:
        return full_page(exc)
    page = (FRONTEND / "session.html").read_text(encoding="utf-8")
    return HTMLResponse(page)


@router.get("/s/{token}/id", include_in_schema=False)
def session_id_for_link(token: str, state: StateDep) -> dict[str, str]:
    """The session id behind a participant link (the page's REST calls need it)."""
    return {"session_id": _session_for(state, token)}


@router.get("/s/{token}/view", include_in_schema=False)
def view_redirect(token: str) -> RedirectResponse:
    return RedirectResponse(url=f"/s/{token}/view/")


@router.get("/s/{token}/view/", response_class=HTMLResponse, include_in_schema=False)
def view_page(token: str, state: StateDep) -> HTMLResponse:
    """The viser client page of the session's 3D view (it connects once the mission
    runs)."""
    _session_for(state, token)
    return HTMLResponse(view_html())


NOT_RUNNING = 4404
"""Websocket close code: the session's mission does not run now (the viser client
reconnects later)."""


@router.websocket("/s/{token}/view")
async def view_socket(websocket: WebSocket, token: str) -> None:
    """The viser websocket, relayed to the session's own viser server while its
    mission runs."""
    state = websocket.app.state.plba
    manager = state.manager
    row = await run_in_threadpool(manager.session_for_token, token)
    if row is None:
        await websocket.close(code=4401)
        return
    session_id = str(row["id"])
    address = manager.viewer_address(session_id)
    if address is None:
        await websocket.close(code=NOT_RUNNING)
        return
    host, port = address
    with manager.viewer_client(session_id):
        await relay(websocket, port, host=host, forward=participant_may_send)
