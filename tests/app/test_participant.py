"""The study link: consent, decline, resume, bad parameters, page events, debrief."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import ADMIN_HEADERS, create_study

pytestmark = pytest.mark.fast


def _consent(client: TestClient, study_id: str, **who: str) -> dict[str, str]:
    response = client.post(f"/api/join/{study_id}/consent", json={**who, "agree": True})
    assert response.status_code == 200, response.text
    body: dict[str, str] = response.json()
    return body


def test_consent_creates_a_session_and_the_link_resumes_it(client: TestClient) -> None:
    study_id = create_study(client)
    assert client.post(f"/api/join/{study_id}/resume", json={}).status_code == 404
    joined = _consent(client, study_id, PROLIFIC_PID="p1", STUDY_ID="s", SESSION_ID="x")
    assert joined["status"] == "joined" and joined["session_url"].startswith("/s/")
    again = client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": "p1"})
    assert again.status_code == 200 and again.json()["session_id"] == joined["session_id"]
    participants = client.app.state.plba.database.query(  # type: ignore[attr-defined]
        "SELECT label, consent_at FROM participants"
    )
    assert participants[0]["label"] == "p1/s/x" and participants[0]["consent_at"]


def test_declining_stores_only_the_decline(client: TestClient) -> None:
    study_id = create_study(client)
    response = client.post(f"/api/join/{study_id}/consent", json={"agree": False})
    assert response.json()["status"] == "declined"
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    rows = database.query("SELECT consent_at, declined_at FROM participants")
    assert len(rows) == 1 and rows[0]["declined_at"] and rows[0]["consent_at"] is None
    assert database.query("SELECT id FROM sessions") == []


def test_bad_join_input_names_the_field(client: TestClient) -> None:
    study_id = create_study(client)
    bad = client.post(f"/api/join/{study_id}/consent", json={"PROLIFIC_PID": "a b", "agree": 1})
    assert bad.status_code == 422
    assert {e["field"] for e in bad.json()["errors"]} == {"PROLIFIC_PID", "agree"}
    assert client.get("/api/join/st_nope").status_code == 404
    page = client.get("/join/st_nope")
    assert page.status_code == 404 and "not valid" in page.text and "Traceback" not in page.text
    wrong = client.get("/s/not-a-token")
    assert wrong.status_code == 401 and "not valid or has expired" in wrong.text


def test_page_events_and_debrief(client: TestClient) -> None:
    study_id = create_study(client, prolific_return_url="https://example.org/done?cc={code}")
    joined = _consent(client, study_id)
    auth = {"Authorization": f"Bearer {joined['token']}"}
    base = f"/api/sessions/{joined['session_id']}"
    for kind in ("page_blur", "page_focus", "practice_done"):
        assert client.post(f"{base}/events", json={"kind": kind}, headers=auth).status_code == 204
    bad = client.post(f"{base}/events", json={"kind": "nap", "elapsed_s": -1}, headers=auth)
    assert {e["field"] for e in bad.json()["errors"]} == {"kind", "elapsed_s"}
    assert client.post(f"{base}/events", json={"kind": "page_blur"}).status_code == 401
    assert client.get(f"{base}/debrief", headers=auth).json()["completion_code"] is None
    code = client.post(f"{base}/finish", headers=auth).json()["completion_code"]
    debrief = client.get(f"{base}/debrief", headers=auth).json()
    assert debrief == {
        "state": "finished",
        "completion_code": code,
        "return_url": f"https://example.org/done?cc={code}",
    }
    resumed = client.post(f"/api/join/{study_id}/resume", json={}).json()
    assert resumed["practice_done"] is True
    kinds = [
        r["kind"]
        for r in client.app.state.plba.database.query(  # type: ignore[attr-defined]
            "SELECT kind FROM events WHERE session_id = ?", (joined["session_id"],)
        )
    ]
    assert {"consent_given", "page_blur", "page_focus", "practice_done"} <= set(kinds)
    overview = client.get(f"/api/admin/studies/{study_id}/overview", headers=ADMIN_HEADERS)
    assert overview.json()["consented"] == 1
