"""A Prolific label is not a password: only the study cookie (or the link itself) resumes a
session; a label alone is refused alike whether or not it exists, audited, rate-limited,
and never ends the owner's link."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from tests.app.conftest import create_study, settings_for

pytestmark = pytest.mark.fast


def _consent(client: TestClient, study_id: str, **who: str) -> dict[str, str]:
    response = client.post(f"/api/join/{study_id}/consent", json={**who, "agree": True})
    assert response.status_code == 200, response.text
    body: dict[str, str] = response.json()
    return body


def _events(client: TestClient, kind: str) -> list[dict[str, object]]:
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    rows: list[dict[str, object]] = database.query(
        "SELECT study_id, session_id, payload FROM events WHERE kind = ?", (kind,)
    )
    return rows


def test_a_label_alone_does_not_hand_over_a_session(client: TestClient) -> None:
    study_id = create_study(client)
    owner = _consent(client, study_id, PROLIFIC_PID="victim")
    auth = {"Authorization": f"Bearer {owner['token']}"}
    client.cookies.clear()  # the caller is another browser
    taken = client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": "victim"})
    unknown = client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": "nobody"})
    assert taken.status_code == unknown.status_code == 404
    assert taken.json() == unknown.json(), "the answer does not tell who took part"
    assert "set-cookie" not in taken.headers
    # Consenting again with the label does not hand it over either.
    again = client.post(
        f"/api/join/{study_id}/consent", json={"PROLIFIC_PID": "victim", "agree": True}
    )
    assert again.status_code == 409 and "token" not in again.json()
    assert "another browser" in again.json()["detail"]
    # The owner's link and token still work.
    assert client.get(owner["session_url"]).status_code == 200
    session = client.get(f"/api/sessions/{owner['session_id']}", headers=auth)
    assert session.status_code == 200
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    assert len(database.query("SELECT id FROM sessions")) == 1
    refused = _events(client, "label_resume_refused")
    assert [e["session_id"] for e in refused] == [owner["session_id"], None]
    assert [e["session_id"] for e in _events(client, "label_join_refused")] == [owner["session_id"]]


def test_the_cookie_resumes_with_the_same_link(client: TestClient) -> None:
    study_id = create_study(client)
    owner = _consent(client, study_id, PROLIFIC_PID="p1")
    resumed = client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": "p1"})
    assert resumed.status_code == 200 and resumed.json()["token"] == owner["token"]
    assert client.get(owner["session_url"]).status_code == 200


def test_label_only_resumes_are_rate_limited_alike(tmp_path: Path) -> None:
    settings = settings_for(tmp_path).model_copy(update={"label_resume_per_hour": 3})
    with TestClient(create_app(settings, with_viewer=False)) as client:
        study_id = create_study(client)
        owner = _consent(client, study_id, PROLIFIC_PID="victim")
        client.cookies.clear()
        codes = [
            client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": f"guess{i}"})
            for i in range(3)
        ]
        assert [r.status_code for r in codes] == [404, 404, 404]
        for pid in ("victim", "nobody"):
            limited = client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": pid})
            assert limited.status_code == 429 and int(limited.headers["retry-after"]) > 0
            assert "too many" in limited.json()["detail"]
        # The owner, with their cookie, is never limited.
        client.cookies.set(f"plba_{study_id}", owner["token"])
        assert client.post(f"/api/join/{study_id}/resume", json={}).status_code == 200
