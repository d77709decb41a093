"""Fixtures for API tests: the real app, its lifespan running, on a temporary database."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from tests.conftest import ADMIN as ADMIN  # the names API tests import from here
from tests.conftest import ADMIN_HEADERS, settings_for, wait_for

FAST_STUDY: dict[str, Any] = {
    "scene_types": ["city_block", "park"],
    "query_threshold": 0.05,
    "query_interval_s": 0.0,
    "query_budget": 20,
    "query_timeout_s": 30.0,
    "mission_duration_s": 120.0,
    "speed": 20.0,
    # questions as often as the policy allows (the holds and gaps have tests of their own)
    "answer_hold_min_s": 0.0,
    "query_gap_after_answer_s": 0.0,
}


def make_client(tmp_path: Path, *, with_viewer: bool = False, **settings: Any) -> TestClient:
    """The app on a database in ``tmp_path``; ``settings`` override the test settings."""
    configured = settings_for(tmp_path).model_copy(update=settings)
    return TestClient(create_app(configured, with_viewer=with_viewer))


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with make_client(tmp_path) as c:
        yield c


def create_study(client: TestClient, **overrides: Any) -> str:
    response = client.post(
        "/api/studies",
        json={"name": "test study", "config": {**FAST_STUDY, **overrides}},
        headers=ADMIN_HEADERS,
    )
    assert response.status_code == 201, response.text
    return str(response.json()["id"])


def create_session(client: TestClient, study_id: str, **extra: Any) -> tuple[str, dict[str, str]]:
    response = client.post(
        "/api/sessions", json={"study_id": study_id, **extra}, headers=ADMIN_HEADERS
    )
    assert response.status_code == 201, response.text
    body = response.json()
    return body["session_id"], {"Authorization": f"Bearer {body['token']}"}


def start_session(client: TestClient, session_id: str, headers: dict[str, str]) -> dict[str, Any]:
    """``POST /api/sessions/{id}/start`` (the only call that starts a mission); its body."""
    response = client.post(f"/api/sessions/{session_id}/start", headers=headers)
    assert response.status_code == 200, response.text
    body: dict[str, Any] = response.json()
    return body


def started_session(client: TestClient, study_id: str, **extra: Any) -> tuple[str, dict[str, str]]:
    """:func:`create_session`, then its mission started by its participant's token."""
    session_id, headers = create_session(client, study_id, **extra)
    start_session(client, session_id, headers)
    return session_id, headers


def wait_pending(client: TestClient, session_id: str, headers: dict[str, str]) -> dict[str, Any]:
    """Wait for the session's open query, saying (as the page does once its 3D view shows
    the scene) that the view is shown while the mission waits for it."""

    def poll() -> dict[str, Any] | None:
        status = client.get(f"/api/sessions/{session_id}", headers=headers)
        if status.status_code == 200 and status.json().get("awaiting_view"):
            shown = client.post(
                f"/api/sessions/{session_id}/events", json={"kind": "view_shown"}, headers=headers
            )
            assert shown.status_code == 204, shown.text
        response = client.get(f"/api/sessions/{session_id}/queries/pending", headers=headers)
        return response.json() if response.status_code == 200 else None

    result: dict[str, Any] = wait_for(poll, what="a pending query")
    return result


def row_counts(client: TestClient) -> dict[str, int]:
    """How many rows each table of the console's database holds."""
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    tables = database.query(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"
    )
    return {
        str(t["name"]): int(database.query(f'SELECT COUNT(*) AS n FROM "{t["name"]}"')[0]["n"])
        for t in tables
    }


def manager_of(client: TestClient) -> Any:
    """The console's session manager behind ``client`` (for tests that look inside)."""
    return client.app.state.plba.manager  # type: ignore[attr-defined]


def events_of(client: TestClient, session_id: str, kind: str) -> list[dict[str, Any]]:
    """The payloads of the session's events of ``kind``, oldest first."""
    rows = client.app.state.plba.database.query(  # type: ignore[attr-defined]
        "SELECT payload FROM events WHERE session_id = ? AND kind = ? ORDER BY id",
        (session_id, kind),
    )
    return [json.loads(r["payload"]) for r in rows]


VALID_ANSWER: dict[str, Any] = {
    "ratings": {"quality": 5, "progress": 4, "safety": 6},
    "preferred": {"inner": 10.0, "height": 25.0, "speed": 5.0, "safety": 6.0, "formation": 0.7},
}


def answer_pending(
    client: TestClient,
    session_id: str,
    headers: dict[str, str],
    answer: dict[str, Any] = VALID_ANSWER,
) -> dict[str, Any]:
    """Wait for the session's pending query and answer it over REST (201); the query."""
    query = wait_pending(client, session_id, headers)
    response = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=answer,
        headers=headers,
    )
    assert response.status_code == 201, response.text
    return query


def finish(client: TestClient, session_id: str, headers: dict[str, str]) -> dict[str, Any]:
    """``POST /api/sessions/{id}/finish`` by its participant (200); its body."""
    response = client.post(f"/api/sessions/{session_id}/finish", headers=headers)
    assert response.status_code == 200, response.text
    body: dict[str, Any] = response.json()
    return body
