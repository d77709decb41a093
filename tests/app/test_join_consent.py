"""The study link's consent under failure and under double submits: the label lookup, the
session and the consent are one write transaction, so a failure answers 500 with nothing
half-written, and one visitor's simultaneous joins (double click, two tabs) share one
session."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.core.security import hash_token
from app.main import create_app
from db import Database, participation
from tests.app.conftest import create_study, settings_for
from tests.db.conftest import all_at_once, failing_consent

pytestmark = pytest.mark.fast

CONDITIONS = ["plba", "fixed", "linear"]


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    # Errors answer like they would in production (500), not as raised exceptions.
    app = create_app(settings_for(tmp_path), with_viewer=False)
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


def _database(client: TestClient) -> Database:
    database: Database = client.app.state.plba.database  # type: ignore[attr-defined]
    return database


def _joins_at_once(client: TestClient, study_id: str, bodies: list[dict[str, Any]]) -> list[Any]:
    """POST each body to the consent route at the same moment, each from a browser of its
    own (no shared cookies); the responses in order."""

    def join(i: int) -> Any:
        browser = TestClient(client.app, raise_server_exceptions=False)
        return browser.post(f"/api/join/{study_id}/consent", json={**bodies[i], "agree": True})

    return all_at_once(join, len(bodies))


@pytest.mark.parametrize("when", ["before", "after"])
def test_a_failing_consent_write_answers_500_and_leaves_nothing(
    client: TestClient, monkeypatch: pytest.MonkeyPatch, when: str
) -> None:
    study_id = create_study(client, conditions=CONDITIONS)
    database = _database(client)
    monkeypatch.setattr(participation, "record_consent", failing_consent(when))
    response = client.post(
        f"/api/join/{study_id}/consent", json={"PROLIFIC_PID": "p1", "agree": True}
    )
    assert response.status_code == 500
    assert "internal error" in response.json()["detail"]
    assert "set-cookie" not in response.headers
    assert database.query("SELECT * FROM sessions") == []
    assert database.query("SELECT * FROM participants") == []
    assert database.query("SELECT kind FROM events WHERE kind != 'study_created'") == []

    monkeypatch.undo()
    response = client.post(
        f"/api/join/{study_id}/consent", json={"PROLIFIC_PID": "p1", "agree": True}
    )
    assert response.status_code == 200 and response.json()["status"] == "joined"
    rows = database.query("SELECT condition FROM sessions")
    assert rows == [{"condition": "plba"}], "the failed join took no condition turn"


def test_simultaneous_joins_of_one_label_make_one_session_and_hand_it_to_no_one(
    client: TestClient,
) -> None:
    study_id = create_study(client, conditions=CONDITIONS)
    database = _database(client)
    count = 12
    who = {"PROLIFIC_PID": "p1", "STUDY_ID": "s", "SESSION_ID": "x"}
    responses = _joins_at_once(client, study_id, [who] * count)
    # One join creates the session; the others resume it only where they carried the
    # first one's cookie, and are refused (409, or 429 once this client has used its
    # label attempts) where they had only the label: a label hands nothing over.
    joined = [r.json() for r in responses if r.status_code == 200]
    assert Counter(b["status"] for b in joined)["joined"] == 1
    assert {r.status_code for r in responses} <= {200, 409, 429}
    assert len({b["session_id"] for b in joined}) == 1 and len({b["token"] for b in joined}) == 1
    sessions = database.query("SELECT id, token_hash FROM sessions")
    assert [s["id"] for s in sessions] == [joined[0]["session_id"]]
    participants = database.query("SELECT label, consent_at FROM participants")
    assert len(participants) == 1 and participants[0]["label"] == "p1/s/x"
    assert participants[0]["consent_at"] is not None
    # The link was never renewed: the creator's is the session's link.
    assert sessions[0]["token_hash"] == hash_token(joined[0]["token"])


def test_simultaneous_joins_of_different_visitors_are_balanced(client: TestClient) -> None:
    study_id = create_study(client, conditions=CONDITIONS)
    database = _database(client)
    count = 12
    responses = _joins_at_once(client, study_id, [{"PROLIFIC_PID": f"p{i}"} for i in range(count)])
    assert [r.status_code for r in responses] == [200] * count, [r.text for r in responses]
    assert {r.json()["status"] for r in responses} == {"joined"}
    assert len({r.json()["session_id"] for r in responses}) == count
    conditions = Counter(r["condition"] for r in database.query("SELECT condition FROM sessions"))
    assert conditions == {c: count // len(CONDITIONS) for c in CONDITIONS}
    consented = database.query(
        "SELECT COUNT(*) AS n FROM participants WHERE consent_at IS NOT NULL"
    )
    assert consented == [{"n": count}]


def test_a_visitor_with_a_pilots_label_joins_a_session_of_their_own(client: TestClient) -> None:
    study_id = create_study(client, conditions=CONDITIONS)
    database = _database(client)
    manager = client.app.state.plba.manager  # type: ignore[attr-defined]
    pilot_id, pilot_token = manager.create_session(study_id, "bot-0", None, pilot=True)
    joined = client.post(
        f"/api/join/{study_id}/consent", json={"PROLIFIC_PID": "bot-0", "agree": True}
    )
    assert joined.status_code == 200 and joined.json()["status"] == "joined"
    assert joined.json()["session_id"] != pilot_id
    pilot = database.query("SELECT token_hash FROM sessions WHERE id = ?", (pilot_id,))
    assert pilot == [{"token_hash": hash_token(pilot_token)}], "the pilot's link still works"
