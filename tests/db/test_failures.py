"""Failures recorded as session events with their cause, as the dashboard lists them."""

from __future__ import annotations

import json
import sqlite3

import pytest

from db import Database, records
from db.failures import record_failure, session_failures
from tests.db.conftest import add_session, study_database

pytestmark = pytest.mark.fast


@pytest.fixture
def database() -> Database:
    db = study_database()
    for sid in ("s1", "s2"):
        add_session(db, sid, seed=3)
    return db


def _raised(exc: Exception) -> Exception:
    try:
        raise exc
    except Exception as caught:
        return caught


def test_a_failure_is_an_event_naming_its_cause(database: Database) -> None:
    exc = _raised(sqlite3.OperationalError("database is locked"))
    assert record_failure(database, "s1", "learner_failed", exc, query_id="q1")
    row = database.query("SELECT kind, study_id, payload FROM events WHERE session_id = 's1'")[-1]
    payload = json.loads(row["payload"])
    assert (row["kind"], row["study_id"]) == ("learner_failed", "st1")
    assert payload["error"] == "OperationalError"
    assert payload["message"] == "database is locked"
    assert payload["query_id"] == "q1"
    assert payload["traceback"] and "test_failures.py" in payload["traceback"][-1]


def test_an_unknown_kind_is_refused(database: Database) -> None:
    with pytest.raises(ValueError, match="kind"):
        record_failure(database, "s1", "oops", RuntimeError("x"))


def test_recording_never_raises_a_second_error(database: Database) -> None:
    # the session does not exist: the event cannot be written; the caller carries on
    assert not record_failure(database, "s-unknown", "mission_failed", RuntimeError("x"))


def test_the_dashboard_counts_failures_and_lists_the_latest(database: Database) -> None:
    for k in range(4):
        record_failure(database, "s1", "learner_failed", ValueError(f"bad answer {k}"))
    record_failure(database, "s1", "mission_failed", KeyError("scene"))
    records.add_session_event(database, "s2", "focus")
    failures = session_failures(database, "st1", latest=3)
    assert set(failures) == {"s1"}
    assert failures["s1"].count == 5
    latest = failures["s1"].latest
    assert [(f.kind, f.error) for f in latest] == [
        ("mission_failed", "KeyError"),
        ("learner_failed", "ValueError"),
        ("learner_failed", "ValueError"),
    ]
    assert latest[1].message == "bad answer 3"
