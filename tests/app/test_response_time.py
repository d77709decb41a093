"""The response time of an answer (issue #12): wall seconds from the moment the question
was shown (the query's ``asked_at``) to the moment the answer arrived. The page's panel,
over REST (``POST /api/sessions/{id}/queries/{qid}/answer``), is the only answer path:
the 3D view shows no form."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.services.runner import response_time_s
from tests.app.conftest import VALID_ANSWER, create_study, started_session, wait_pending

pytestmark = pytest.mark.fast

SHOWN_AGO_S = 30.0
"""How long before the answer the question is made to have been shown."""


def _shown_earlier(client: TestClient, query_id: str) -> None:
    """Move the question's ``asked_at`` back, as if it had been shown ``SHOWN_AGO_S`` ago."""
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    asked = datetime.fromisoformat(
        database.query("SELECT asked_at FROM queries WHERE id = ?", (query_id,))[0]["asked_at"]
    )
    earlier = (asked - timedelta(seconds=SHOWN_AGO_S)).isoformat(timespec="microseconds")
    with database.transaction() as tx:
        tx.execute("UPDATE queries SET asked_at = ? WHERE id = ?", (earlier, query_id))


def _stored(client: TestClient, query_id: str) -> dict[str, Any]:
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    rows = database.query(
        "SELECT f.response_time_s, f.source, q.asked_at, q.answered_at FROM feedback f "
        "JOIN queries q ON q.id = f.query_id WHERE f.query_id = ?",
        (query_id,),
    )
    assert len(rows) == 1
    return dict(rows[0])


def test_a_rest_answer_stores_the_wall_time_since_the_question_was_shown(
    client: TestClient,
) -> None:
    study_id = create_study(client, query_timeout_s=600.0)
    session_id, auth = started_session(client, study_id)
    query_id = wait_pending(client, session_id, auth)["query_id"]
    _shown_earlier(client, query_id)
    answered = client.post(
        f"/api/sessions/{session_id}/queries/{query_id}/answer",
        json=VALID_ANSWER,
        headers=auth,
    )
    assert answered.status_code == 201, answered.text
    row = _stored(client, query_id)
    assert row["source"] == "rest"
    # Shown → answered, in wall seconds.
    between = response_time_s(row["asked_at"], datetime.fromisoformat(row["answered_at"]))
    assert row["response_time_s"] == pytest.approx(between, abs=0.05)
    assert SHOWN_AGO_S <= row["response_time_s"] < SHOWN_AGO_S + 30.0


def test_response_time_is_wall_seconds_and_never_negative() -> None:
    shown = datetime(2026, 1, 1, 12, 0, 0, tzinfo=UTC)
    asked_at = shown.isoformat(timespec="microseconds")
    assert response_time_s(asked_at, shown + timedelta(seconds=2.5)) == 2.5
    assert response_time_s(asked_at, shown - timedelta(seconds=1.0)) == 0.0
    with pytest.raises(ValueError, match="asked_at"):
        response_time_s("2026-01-01T12:00:00", shown)
    with pytest.raises(ValueError, match="asked_at"):
        response_time_s("yesterday", shown)
