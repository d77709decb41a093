"""What a client hears when the console is full or the client is over a rate limit.

A full console (:class:`app.services.live.StudyFull`) answers a page with a
readable "the study is full right now" that reloads itself, and REST with 503, a
``Retry-After`` header and ``{"detail", "reason": "study_full", "retry_after_s"}``.
A client over a rate limit (:class:`app.core.ratelimit.Limited`) gets 429 with
``Retry-After`` and a ``detail`` naming the limit.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from fastapi import HTTPException, Request, status
from fastapi.responses import HTMLResponse, JSONResponse

from app.core.config import Settings
from app.core.ratelimit import Limited, RateLimiter, client_key
from app.frontend import problem_page
from app.schemas import StudyFullProblem
from app.services.live import StudyFull

FULL_TITLE = "The study is full right now"
FULL_MESSAGE = (
    "Too many people are taking part at this moment. Please try again in a few minutes: "
    "this page tries again by itself in {seconds} seconds, and nothing you have done so "
    "far is lost."
)


def full_json(exc: StudyFull) -> JSONResponse:
    body = StudyFullProblem(
        detail=f"{FULL_TITLE}: {exc.running} of {exc.limit} sessions are running; "
        f"please try again in {exc.retry_after_s} seconds",
        reason="study_full",
        retry_after_s=exc.retry_after_s,
    )
    return JSONResponse(
        body.model_dump(),
        status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        headers={"Retry-After": str(exc.retry_after_s)},
    )


def full_page(exc: StudyFull) -> HTMLResponse:
    return problem_page(
        FULL_TITLE,
        FULL_MESSAGE.format(seconds=exc.retry_after_s),
        status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        retry_after_s=exc.retry_after_s,
    )


def too_many(exc: Limited) -> HTTPException:
    return HTTPException(
        status_code=status.HTTP_429_TOO_MANY_REQUESTS,
        detail=f"too many requests from this address: the limit is {exc.what}; "
        f"try again in {exc.retry_after_s} s",
        headers={"Retry-After": str(exc.retry_after_s)},
    )


@dataclass(frozen=True)
class ClientLimits:
    """The per-client rate limits of the participant routes (one set per app)."""

    label_resume: RateLimiter
    consent: RateLimiter
    events: RateLimiter

    @classmethod
    def from_settings(cls, settings: Settings) -> ClientLimits:
        return cls(
            label_resume=RateLimiter(settings.label_resume_per_hour, 3600.0),
            consent=RateLimiter(settings.consent_per_hour, 3600.0),
            events=RateLimiter(settings.events_per_minute, 60.0),
        )


_LIMITS_LOCK = threading.Lock()


def client_limits(request: Request, settings: Settings) -> ClientLimits:
    """The app's limits, made at their first use."""
    with _LIMITS_LOCK:
        limits: ClientLimits | None = getattr(request.app.state, "client_limits", None)
        if limits is None:
            limits = ClientLimits.from_settings(settings)
            request.app.state.client_limits = limits
    return limits


def client_of(request: Request, settings: Settings) -> str:
    """The address the limits count this client by (``PLBA_TRUST_FORWARDED_FOR``)."""
    return client_key(request.scope, trust_forwarded_for=settings.trust_forwarded_for)
