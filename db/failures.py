"""Failures of a session's mission, recorded as events with their cause.

Every failure is an ``events`` row of one of :data:`FAILURE_KINDS` whose payload
names the exception (``error``: its type, ``message``) and where it was raised
(``traceback``: the innermost frames as ``file:line in function``), plus what the
recorder adds (a query id, whether the mission kept flying). The dashboard shows
how many each session had and the latest ones (:func:`session_failures`).
"""

from __future__ import annotations

import json
import logging
import os
import traceback
from dataclasses import dataclass, field
from typing import Any, Final

from db.database import Database
from db.records import add_session_event

logger = logging.getLogger(__name__)

FAILURE_KINDS: Final = (
    "mission_failed",
    "learner_failed",
    "flush_failed",
    "mission_state_unusable",
    "worker_lost",
)
"""``mission_failed``: the mission raised and the session ended (aborted);
``learner_failed``: the learner could not learn a stored answer (the mission kept
flying it); ``flush_failed``: the last write of the mission's data failed (the session
ended as aborted); ``mission_state_unusable``: a saved mission state could not be
restored (the mission started again from t = 0); ``worker_lost``: the session's worker
(a Ray actor: its process or node) died, and the session continued from its saved state
on a new one."""

TRACEBACK_FRAMES: Final = 6
"""Innermost frames kept in a failure's traceback summary."""


def failure_payload(exc: BaseException, **context: Any) -> dict[str, Any]:
    """The cause of a failure: ``error`` (the exception's type), ``message`` and
    ``traceback`` (innermost frames, ``file:line in function``), plus ``context``."""
    frames = traceback.extract_tb(exc.__traceback__)[-TRACEBACK_FRAMES:]
    return {
        "error": type(exc).__name__,
        "message": str(exc)[:1000],
        "traceback": [f"{os.path.basename(f.filename)}:{f.lineno} in {f.name}" for f in frames],
        **context,
    }


def record_failure(
    database: Database, session_id: str, kind: str, exc: BaseException, **context: Any
) -> bool:
    """Record a failure of ``session_id`` as an event of ``kind`` (one of
    :data:`FAILURE_KINDS`) with its cause; returns False (and logs) when even that
    write fails, so a caller handling a failure never gets a second exception.

    Raises:
        ValueError: ``kind`` is not a failure kind.
    """
    return record_cause(database, session_id, kind, failure_payload(exc, **context))


def record_cause(database: Database, session_id: str, kind: str, cause: dict[str, Any]) -> bool:
    """Record a failure of ``session_id`` whose ``cause`` (:func:`failure_payload`) was
    taken where it happened (a session worker on another process or machine); as
    :func:`record_failure`.

    Raises:
        ValueError: ``kind`` is not a failure kind.
    """
    if kind not in FAILURE_KINDS:
        raise ValueError(f"kind must be one of {', '.join(FAILURE_KINDS)}, got {kind!r}")
    try:
        add_session_event(database, session_id, kind, cause)
    except Exception:
        logger.exception("session %s: could not record a %s failure", session_id, kind)
        return False
    return True


@dataclass(frozen=True)
class Failure:
    """One recorded failure: when, its kind, the exception's type and message."""

    at: str
    kind: str
    error: str
    message: str


@dataclass
class SessionFailures:
    """A session's failures: how many, and the newest few, newest first."""

    count: int = 0
    latest: list[Failure] = field(default_factory=list)


def session_failures(
    database: Database, study_id: str, *, latest: int = 3
) -> dict[str, SessionFailures]:
    """Per session of the study that had failures (by id): the ``count`` and the
    ``latest`` newest, newest first."""
    marks = ",".join("?" for _ in FAILURE_KINDS)
    rows = database.query(
        "SELECT e.session_id, e.at, e.kind, e.payload FROM events e "
        "JOIN sessions s ON s.id = e.session_id "
        f"WHERE s.study_id = ? AND e.kind IN ({marks}) ORDER BY e.id DESC",
        (study_id, *FAILURE_KINDS),
    )
    out: dict[str, SessionFailures] = {}
    for r in rows:
        entry = out.setdefault(str(r["session_id"]), SessionFailures())
        entry.count += 1
        if len(entry.latest) < latest:
            payload = json.loads(r["payload"])
            entry.latest.append(
                Failure(
                    at=str(r["at"]),
                    kind=str(r["kind"]),
                    error=str(payload.get("error", "")),
                    message=str(payload.get("message", "")),
                )
            )
    return out
