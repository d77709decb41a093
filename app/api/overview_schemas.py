"""The dashboard's study overview with each session's recorded failures
(:mod:`db.failures`): the session rows of :mod:`app.api.ui_schemas`, extended."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.api.ui_schemas import Overview, SessionRow


class FailureOut(BaseModel):
    """One recorded failure of a session."""

    at: str
    """When it was recorded (ISO 8601, UTC)."""
    kind: str
    """``mission_failed``, ``learner_failed``, ``flush_failed`` or ``mission_state_unusable``."""
    error: str
    """The exception's type."""
    message: str


class SessionRowOut(SessionRow):
    failures: int = 0
    """Failures recorded for the session."""
    latest_failures: list[FailureOut] = Field(default_factory=list)
    """The newest (up to three), newest first."""


class OverviewOut(Overview):
    sessions: list[SessionRowOut]  # type: ignore[assignment]
