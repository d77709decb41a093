"""Tokens: experimenter routes need the admin token, a session token opens only its session."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import ADMIN_HEADERS, create_session, create_study

pytestmark = pytest.mark.fast

WRONG = {"Authorization": "Bearer not-a-token"}


def test_health_needs_no_token(client: TestClient) -> None:
    response = client.get("/api/health")
    assert response.status_code == 200
    assert response.json()["status"] == "ok"


@pytest.mark.parametrize("headers", [{}, WRONG])
def test_admin_routes_refuse_missing_or_wrong_token(client: TestClient, headers: dict) -> None:
    assert client.get("/api/studies", headers=headers).status_code == 401
    assert client.post("/api/studies", json={"name": "x"}, headers=headers).status_code == 401
    assert client.post("/api/sessions", json={"study_id": "x"}, headers=headers).status_code == 401
    assert client.get("/api/studies/x/export", headers=headers).status_code == 401


def test_session_token_opens_only_its_own_session(client: TestClient) -> None:
    study = create_study(client)
    first, first_auth = create_session(client, study)
    second, _ = create_session(client, study)
    assert client.get(f"/api/sessions/{second}", headers=first_auth).status_code == 401
    assert client.get(f"/api/sessions/{first}", headers=WRONG).status_code == 401
    assert client.get(f"/api/sessions/{first}").status_code == 401
    # A session that does not exist answers like a wrong token.
    missing = client.get("/api/sessions/s_doesnotexist", headers=first_auth)
    assert missing.status_code == 401
    for path in ("queries/pending", "finish"):
        method = client.post if path == "finish" else client.get
        assert method(f"/api/sessions/{second}/{path}", headers=first_auth).status_code == 401
    answer = client.post(f"/api/sessions/{second}/queries/q_x/answer", json={}, headers=first_auth)
    assert answer.status_code == 401
    # The admin token may read any session.
    assert client.get(f"/api/sessions/{second}", headers=ADMIN_HEADERS).status_code == 200


def test_participant_page_refuses_a_wrong_link(client: TestClient) -> None:
    page = client.get("/s/not-a-token")
    assert page.status_code == 401
    assert "not valid" in page.text, "a readable page, not a bare error"
    assert client.get("/s/not-a-token/view/").status_code == 401
