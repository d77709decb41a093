"""The HTTP wire format: one pydantic schema family per entity.

Every request schema forbids unknown fields and rejects non-finite numbers, so
bad input is answered with a 422 that names the field.
"""

from __future__ import annotations

from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator

from app.calibration import calibrated_threshold
from sim.behaviour import BEHAVIOUR_RANGES

SceneType = Literal[
    "narrow_street", "city_block", "bridge", "river", "lake", "park", "forest", "county"
]
Condition = Literal["plba", "fixed", "linear", "last_answer"]
_DEFAULT_CONDITIONS: tuple[Condition, ...] = ("plba",)


def _whole(value: object) -> object:
    """JSON (and JSON Schema's ``integer``) counts ``3.0`` as the integer 3, which strict
    pydantic refuses; strings and booleans stay refused."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


Whole = Annotated[int, BeforeValidator(_whole)]
"""An integer field of a request: 3 or 3.0, never "3" or true."""


class RequestBody(BaseModel):
    """A request body of the console: unknown fields, NaN and coerced types are
    refused (a 422 naming the field)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


def _range(name: str, unit: str) -> object:
    low, high = BEHAVIOUR_RANGES[name]
    return Field(ge=low, le=high, description=f"{name} in {unit}, {low} to {high}")


class BehaviourIn(RequestBody):
    """A preferred behaviour H' (docs/method.md §1), each value within its range."""

    inner: Annotated[float, _range("inner", "m")]
    height: Annotated[float, _range("height", "m")]
    speed: Annotated[float, _range("speed", "m/s")]
    safety: Annotated[float, _range("safety", "m")]
    formation: Annotated[float, _range("formation", "code")]


class BehaviourOut(BaseModel):
    inner: float
    height: float
    speed: float
    safety: float
    formation: float


Rating = Annotated[int, Field(ge=1, le=7), BeforeValidator(_whole)]


class Ratings(RequestBody):
    """Ratings on a 1–7 scale (1 very poor … 7 excellent)."""

    quality: Rating
    progress: Rating
    safety: Rating


class AnswerCreate(RequestBody):
    ratings: Ratings
    preferred: BehaviourIn


class AnswerPublic(BaseModel):
    query_id: str
    state: Literal["answered"]


class StudyConfig(RequestBody):
    """A study's configuration. Times of the query policy are simulated seconds,
    except ``query_timeout_s``, which is wall-clock time a person has to answer."""

    site_seed: Whole = Field(default=0, ge=0, le=2**31 - 1)
    num_drones: Whole = Field(default=5, ge=1, le=50)
    scene_types: list[SceneType] | None = None
    conditions: list[Condition] = Field(
        default_factory=lambda: list(_DEFAULT_CONDITIONS), min_length=1
    )
    query_threshold: float = Field(
        default_factory=calibrated_threshold,
        gt=0.0,
        le=10.0,
        description="uncertainty (predictive spread over the spread of a uniform "
        "preference; about 1 = knowing nothing, at most 1.73, so a larger value never asks) "
        "above which the swarm asks; the default is calibrated by "
        "`python -m app.closed_loop --calibrate`",
    )
    query_budget: Whole = Field(default=12, ge=0, le=1000)
    query_interval_s: float = Field(default=10.0, ge=0.0, le=3600.0)
    query_entry_window_s: float = Field(
        default=5.0,
        gt=0.0,
        le=3600.0,
        description="questions are raised only this long after entering a scene segment",
    )
    yoked: bool = Field(
        default=False,
        description="every condition asks on the uncertainty of a plba model of its own "
        "answers, so every condition gets the same question schedule",
    )
    prior_study_id: str | None = Field(
        default=None,
        min_length=1,
        max_length=64,
        description="start every model from the answers of this earlier study "
        "(its pilot rows excluded)",
    )
    query_timeout_s: float = Field(default=90.0, gt=0.0, le=3600.0)
    first_query_after_s: float = Field(
        default=5.0,
        ge=0.0,
        le=3600.0,
        description="the first question comes this long after the participant's 3D view "
        "has shown the scene (after the mission's start on a console without views)",
    )
    answer_hold_min_s: float = Field(
        default=20.0,
        ge=0.0,
        le=3600.0,
        description="an answer is flown for at least this long and for the rest of its "
        "scene segment, whichever ends later (simulated s)",
    )
    query_gap_after_answer_s: float = Field(
        default=30.0,
        ge=0.0,
        le=3600.0,
        description="no question within this long of the last answer or unanswered "
        "question (simulated s)",
    )
    mission_duration_s: float = Field(default=600.0, gt=0.0, le=7200.0)
    speed: float = Field(default=1.0, gt=0.0, le=500.0)
    consent_text: str = Field(
        default="You will watch a drone swarm search a flooded town and tell it how you "
        "would like it to behave. Your answers are stored under a pseudonym.",
        max_length=20000,
    )
    prolific_return_url: str | None = Field(
        default=None,
        max_length=2000,
        # The whole URL, so that the schema allows exactly what the validator does: a host
        # part of no brackets (no IPv6 literal) and no whitespace or control character.
        pattern=r"^[Hh][Tt][Tt][Pp][Ss]?://[^/?#\[\]\s\x00-\x1f\x7f]+(?:[/?#][^\s\x00-\x1f\x7f]*)?$",
        description="where the debrief sends the participant (http or https, no spaces or "
        "control characters, no IPv6 literal host; {code} is replaced by the completion "
        "code)",
    )

    @field_validator("prolific_return_url")
    @classmethod
    def _http_only(cls, url: str | None) -> str | None:
        # The debrief page links to it: javascript:, data: … would run in the console's origin.
        if url is not None:
            try:
                parts = urlsplit(url)
            except ValueError as exc:  # a bracket that opens no IPv6 host, …
                raise ValueError(f"must be an http:// or https:// URL ({exc})") from None
            if parts.scheme.lower() not in ("http", "https") or not parts.netloc:
                raise ValueError("must be an http:// or https:// URL")
        return url


class StudyCreate(RequestBody):
    name: str = Field(min_length=1, max_length=200)
    config: StudyConfig = Field(default_factory=StudyConfig)


class StudyPublic(BaseModel):
    id: str
    name: str
    config: StudyConfig
    created_at: str


class SessionCreate(RequestBody):
    study_id: str = Field(min_length=1, max_length=64)
    participant_label: str | None = Field(default=None, min_length=1, max_length=200)
    speed: float | None = Field(default=None, gt=0.0, le=500.0)
    pilot: bool = Field(
        default=False,
        description="a pilot session (the experimenter's scripted participant): its "
        "answers are stored but train no model, and it counts in no condition assignment",
    )


class SessionCreated(BaseModel):
    session_id: str
    token: str
    participant_url: str


SessionState = Literal["created", "running", "mission_complete", "finished", "aborted"]


class SessionPublic(BaseModel):
    """A session's state. A participant never sees their condition (they could rejoin
    until they got the one they wanted): ``condition`` is null for them and given to
    the experimenter only."""

    session_id: str
    study_id: str
    condition: str | None = Field(
        description="the experimenter's view only; null for a participant"
    )
    state: SessionState
    sim_time_s: float
    progress: float
    scene: str | None
    behaviour: BehaviourOut | None
    pending_query_id: str | None
    queries_answered: int
    queries_expired: int
    notice: str | None = Field(
        default=None,
        description="what the swarm flies because of the last question (the answer, "
        "or another formation and why when safety overrides it; the prediction after "
        "an unanswered question) while that lasts; else null",
    )
    mission_running: bool = Field(
        description="whether the mission runs in the console now; false before "
        "`POST /api/sessions/{id}/start`, while paused, after a restart and once ended"
    )
    awaiting_view: bool = Field(
        default=False,
        description="the mission raises no question until the participant's page says "
        "its 3D view shows the scene (page event `view_shown`; a scripted participant "
        "sends it once it follows the session)",
    )
    view: bool = Field(
        default=True,
        description="whether the console draws the session's 3D view while its mission "
        "runs (`/s/<token>/view`); false on a console started with `PLBA_VIEWER=false`",
    )


class QueryPublic(BaseModel):
    """An open query. The model's prediction (``predicted_mean``, ``predicted_variance``)
    tells the conditions apart, so only the experimenter gets it: null for a
    participant."""

    query_id: str
    session_id: str
    decision_idx: int
    scene: str
    sim_time_s: float
    asked_at: str
    deadline_at: str
    remaining_s: float = Field(
        description="wall seconds left to answer when this response was made (the "
        "panel's countdown; it needs no agreement between the two clocks)"
    )
    current: BehaviourOut
    predicted_mean: BehaviourOut | None
    predicted_variance: BehaviourOut | None
    features: dict[str, float]
    units: dict[str, str]


class FinishPublic(BaseModel):
    completion_code: str


class Problem(BaseModel):
    """An error: what went wrong, in a sentence."""

    detail: str


class StudyFullProblem(Problem):
    """503: as many sessions run as the console allows (``PLBA_MAX_RUNNING_SESSIONS``);
    try again after ``Retry-After`` seconds."""

    reason: Literal["study_full"]
    retry_after_s: int


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    sessions_running: int
