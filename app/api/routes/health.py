"""Liveness of the console."""

from __future__ import annotations

from fastapi import APIRouter

from app import __version__
from app.deps import StateDep
from app.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/api/health")
def health(state: StateDep) -> Health:
    """The console is up; how many missions run right now."""
    return Health(status="ok", version=__version__, sessions_running=state.manager.running_count)
