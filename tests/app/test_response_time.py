"""One response time for both answer paths (issue #12): wall seconds from the moment the
question was shown (the query's ``asked_at``) to the moment the answer arrived."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.services.launch import HEADLESS
from app.services.runner import response_time_s
from app.services.types import PendingQuery, ViewAnswer
from sim.behaviour import Behaviour
from sim.records import MissionConfig, SwarmSnapshot
from tests.app.conftest import (
    VALID_ANSWER,
    create_study,
    started_session,
    wait_for,
    wait_pending,
)
from tests.conftest import settings_for

pytestmark = pytest.mark.fast

SHOWN_AGO_S = 30.0
"""How long before the answer each question is made to have been shown."""


@dataclass
class ScriptedView:
    """A 3D view without viser: it keeps the Submit callback the console gave it, so the
    test answers through the view's own path (what it does not test is the rendering)."""

    on_answer: ViewAnswer
    port: int = 0
    prompts: list[str] = field(default_factory=list)

    def update(self, snapshot: SwarmSnapshot) -> None:
        pass

    def show_prompt(self, query: PendingQuery) -> None:
        self.prompts.append(query.query_id)

    def clear_prompt(self) -> None:
        pass

    def notify(self, title: str, body: str) -> None:
        pass

    def show_ratings(self, ratings: dict[str, int]) -> None:
        pass

    def close(self) -> None:
        pass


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


def test_both_answer_paths_store_the_wall_time_since_the_question_was_shown(
    tmp_path: Path,
) -> None:
    views: list[ScriptedView] = []

    def viewer(mission: MissionConfig, *, title: str, on_answer: ViewAnswer, host: str) -> Any:
        view = ScriptedView(on_answer)
        views.append(view)
        return view

    app = create_app(settings_for(tmp_path), services=replace(HEADLESS, viewer=viewer))
    with TestClient(app) as client:
        study_id = create_study(client, query_timeout_s=600.0)
        by_rest, rest_auth = started_session(client, study_id)
        by_view, view_auth = started_session(client, study_id)
        rest_query = wait_pending(client, by_rest, rest_auth)["query_id"]
        view_query = wait_pending(client, by_view, view_auth)["query_id"]
        _shown_earlier(client, rest_query)
        _shown_earlier(client, view_query)
        answered = client.post(
            f"/api/sessions/{by_rest}/queries/{rest_query}/answer",
            json=VALID_ANSWER,
            headers=rest_auth,
        )
        assert answered.status_code == 201, answered.text
        # The view of the second session showed its question; its Submit answers it.
        (view,) = [v for v in views if view_query in v.prompts]
        refusal = view.on_answer(
            view_query, VALID_ANSWER["ratings"], Behaviour.from_dict(VALID_ANSWER["preferred"])
        )
        assert refusal is None
        wait_for(lambda: _stored(client, view_query), what="the view's answer")
        stored = {"rest": _stored(client, rest_query), "viewer": _stored(client, view_query)}
    for source, row in stored.items():
        assert row["source"] == source
        # The same quantity on both paths: shown → answered, in wall seconds.
        between = response_time_s(row["asked_at"], datetime.fromisoformat(row["answered_at"]))
        assert row["response_time_s"] == pytest.approx(between, abs=0.05), source
        assert SHOWN_AGO_S <= row["response_time_s"] < SHOWN_AGO_S + 30.0, source


def test_response_time_is_wall_seconds_and_never_negative() -> None:
    shown = datetime(2026, 1, 1, 12, 0, 0, tzinfo=UTC)
    asked_at = shown.isoformat(timespec="microseconds")
    assert response_time_s(asked_at, shown + timedelta(seconds=2.5)) == 2.5
    assert response_time_s(asked_at, shown - timedelta(seconds=1.0)) == 0.0
    with pytest.raises(ValueError, match="asked_at"):
        response_time_s("2026-01-01T12:00:00", shown)
    with pytest.raises(ValueError, match="asked_at"):
        response_time_s("yesterday", shown)
