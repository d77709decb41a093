"""FastAPI dependencies: the app state, the database and the two kinds of token."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.core.config import Settings
from app.core.security import tokens_equal
from app.services.manager import SessionManager
from db import Database, records


@dataclass
class AppState:
    settings: Settings
    database: Database
    manager: SessionManager
    admin_token: str


def get_state(request: Request) -> AppState:
    state: AppState = request.app.state.plba
    return state


StateDep = Annotated[AppState, Depends(get_state)]
_bearer = HTTPBearer(auto_error=False)
BearerDep = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]

_UNAUTHORISED = HTTPException(
    status_code=status.HTTP_401_UNAUTHORIZED,
    detail="missing or invalid token",
    headers={"WWW-Authenticate": "Bearer"},
)


def require_admin(state: StateDep, credentials: BearerDep) -> None:
    if credentials is None or not tokens_equal(credentials.credentials, state.admin_token):
        raise _UNAUTHORISED


AdminDep = Annotated[None, Depends(require_admin)]


@dataclass(frozen=True)
class SessionAccess:
    """A caller allowed to act on one session: its participant or the experimenter."""

    session: dict[str, Any]
    is_admin: bool


def require_session(session_id: str, state: StateDep, credentials: BearerDep) -> SessionAccess:
    """The session named in the path, if the bearer token opens it.

    A session that does not exist and one whose token is wrong answer alike (401) to
    a participant; the experimenter naming an unknown session gets 404.
    """
    if credentials is None:
        raise _UNAUTHORISED
    token = credentials.credentials
    if tokens_equal(token, state.admin_token):
        return SessionAccess(session=records.get_session(state.database, session_id), is_admin=True)
    row = state.manager.session_for_token(token)
    if row is None or row["id"] != session_id:
        raise _UNAUTHORISED
    return SessionAccess(session=row, is_admin=False)


SessionDep = Annotated[SessionAccess, Depends(require_session)]
