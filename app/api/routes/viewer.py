"""The participant's page and the session's 3D view, behind the session token."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException, WebSocket, status
from fastapi.responses import HTMLResponse, RedirectResponse

from app.deps import StateDep
from app.frontend import problem_page, view_html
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
    session_id = str(row["id"])
    state.manager.ensure_running(session_id)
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
    """The viser client page of the session's 3D view."""
    session_id = _session_for(state, token)
    state.manager.ensure_running(session_id)
    return HTMLResponse(view_html())


@router.websocket("/s/{token}/view")
async def view_socket(websocket: WebSocket, token: str) -> None:
    """The viser websocket, relayed to the session's own viser server."""
    state = websocket.app.state.plba
    row = state.manager.session_for_token(token)
    port = None if row is None else state.manager.viewer_port(row["id"])
    if port is None:
        await websocket.close(code=4401 if row is None else 4404)
        return
    await relay(websocket, port, host=state.settings.viser_host, forward=participant_may_send)
