"""Wire format of the participant pages and the experimenter dashboard."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field, JsonValue

from app.schemas import BehaviourOut, RequestBody, StudyConfig, Whole

ProlificId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]


class JoinIn(RequestBody):
    """Who is joining: the Prolific-style parameters of the study link, when present."""

    PROLIFIC_PID: ProlificId | None = None
    STUDY_ID: ProlificId | None = None
    SESSION_ID: ProlificId | None = None

    @property
    def label(self) -> str | None:
        """The pseudonymous label: the parameters present, joined by ``/``."""
        parts = [p for p in (self.PROLIFIC_PID, self.STUDY_ID, self.SESSION_ID) if p]
        return "/".join(parts) if parts else None


class ConsentIn(JoinIn):
    agree: bool


class StudyIntro(BaseModel):
    study_id: str
    name: str
    consent_text: str
    query_timeout_s: float


class JoinOut(BaseModel):
    """Where the participant goes next."""

    status: Literal["joined", "resumed", "declined"]
    session_url: str | None = None
    token: str | None = None
    session_id: str | None = None
    practice_done: bool = False


PageEventKind = Literal[
    "page_focus",
    "page_blur",
    "page_hidden",
    "page_visible",
    "page_closed",
    "practice_done",
    "view_shown",
]


class PageEventIn(RequestBody):
    kind: PageEventKind
    elapsed_s: float | None = Field(default=None, ge=0.0, le=86400.0)


class Debrief(BaseModel):
    state: str
    completion_code: str | None
    return_url: str | None


class FailureOut(BaseModel):
    """One recorded failure of a session (:mod:`db.failures`)."""

    at: str
    """When it was recorded (ISO 8601, UTC)."""
    kind: str
    """``mission_failed``, ``learner_failed``, ``flush_failed``, ``mission_state_unusable``
    or ``worker_lost``."""
    error: str
    """The exception's type."""
    message: str


class SessionRow(BaseModel):
    session_id: str
    participant_id: str
    participant_label: str | None
    condition: str
    pilot: bool
    """A scripted participant of a pilot run (trains no model, takes no condition turn)."""
    state: str
    progress: float
    sim_time_s: float
    scene: str | None
    behaviour: BehaviourOut | None
    answered: int
    expired: int
    pending: int
    created_at: str
    watch_url: str
    failures: int = 0
    """Failures recorded for the session."""
    latest_failures: list[FailureOut] = Field(default_factory=list)
    """The newest (up to three), newest first."""


class ModelVersion(BaseModel):
    version: int
    kind: str
    num_data: int
    metrics: dict[str, JsonValue]
    created_at: str


class PreferenceRow(BaseModel):
    scene: str
    n: int
    mean: BehaviourOut
    var: BehaviourOut


class Learning(BaseModel):
    versions: list[ModelVersion]
    curve_num_data: list[int]
    curve_error: dict[str, list[float | None]]
    """Per condition, aligned with ``curve_num_data`` (None where it has no point)."""
    preferences: list[PreferenceRow]


class Overview(BaseModel):
    study_id: str
    name: str
    config: StudyConfig
    join_url: str
    consented: int
    declined: int
    withdrawn: int
    sessions: list[SessionRow]


class WithdrawOut(BaseModel):
    participant_id: str
    deleted: dict[str, int]


class PilotIn(RequestBody):
    sessions: Whole = Field(default=2, ge=1, le=20)
    speed: float = Field(default=20.0, gt=0.0, le=500.0)
    max_queries: Whole = Field(default=3, ge=0, le=100)


class PilotOut(BaseModel):
    pilot_id: str
    study_id: str
    sessions: int
    running: int
    answered: int
    expired: int
    errors: list[str]
