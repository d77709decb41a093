"""Dashboard data: study edits, overview, learning, withdrawal, pilots, watch keys."""

from __future__ import annotations

import msgspec
import pytest
from fastapi.testclient import TestClient

from app.api.routes.admin import watch_key
from app.viewer.proxy import watcher_may_send
from tests.app.conftest import (
    ADMIN,
    ADMIN_HEADERS,
    VALID_ANSWER,
    create_session,
    create_study,
    started_session,
    wait_pending,
)

pytestmark = pytest.mark.fast


def test_admin_routes_need_the_admin_token(client: TestClient) -> None:
    study_id = create_study(client)
    _, participant = create_session(client, study_id)
    for path in (
        f"/api/admin/studies/{study_id}/overview",
        f"/api/admin/studies/{study_id}/learning",
    ):
        assert client.get(path).status_code == 401
        assert client.get(path, headers=participant).status_code == 401
    assert (
        client.get("/api/admin/studies/st_nope/overview", headers=ADMIN_HEADERS).status_code == 404
    )


def test_edit_study_validates_and_records(client: TestClient) -> None:
    study_id = create_study(client)
    bad = client.put(
        f"/api/admin/studies/{study_id}",
        json={"name": "", "config": {"num_drones": 0}},
        headers=ADMIN_HEADERS,
    )
    assert {e["field"] for e in bad.json()["errors"]} == {"name", "config.num_drones"}
    good = client.put(
        f"/api/admin/studies/{study_id}",
        json={"name": "renamed", "config": {"conditions": ["plba", "fixed"]}},
        headers=ADMIN_HEADERS,
    )
    assert good.status_code == 200 and good.json()["config"]["conditions"] == ["plba", "fixed"]
    events = client.app.state.plba.database.query(  # type: ignore[attr-defined]
        "SELECT kind FROM events WHERE study_id = ? AND kind = 'study_updated'", (study_id,)
    )
    assert len(events) == 1


def test_withdraw_deletes_rows_keeps_an_audit_event_and_relearns(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id, participant_label="leaver")
    query = wait_pending(client, session_id, auth)
    answer = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=VALID_ANSWER,
        headers=auth,
    )
    assert answer.status_code == 201
    overview = client.get(f"/api/admin/studies/{study_id}/overview", headers=ADMIN_HEADERS).json()
    (row,) = overview["sessions"]
    assert row["participant_label"] == "leaver" and row["answered"] == 1
    learning = client.get(f"/api/admin/studies/{study_id}/learning", headers=ADMIN_HEADERS).json()
    assert learning["preferences"][0]["n"] == 1
    done = client.post(
        f"/api/admin/participants/{row['participant_id']}/withdraw", headers=ADMIN_HEADERS
    )
    assert done.status_code == 200 and done.json()["deleted"]["feedback"] == 1
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    for table in ("sessions", "queries", "feedback", "decisions", "trajectories"):
        assert database.query(f"SELECT * FROM {table}") == [], table
    audit = database.query("SELECT payload FROM events WHERE kind = 'participant_withdrawn'")
    assert row["participant_id"] in audit[0]["payload"]
    assert client.get(f"/api/sessions/{session_id}", headers=auth).status_code == 401
    learning = client.get(f"/api/admin/studies/{study_id}/learning", headers=ADMIN_HEADERS).json()
    assert learning["preferences"] == []
    assert (
        client.post("/api/admin/participants/p_nope/withdraw", headers=ADMIN_HEADERS).status_code
        == 404
    )


def test_pilot_input_is_validated(client: TestClient) -> None:
    # The pilot itself runs in the browser test, against a real listening server.
    study_id = create_study(client)
    bad = client.post(
        f"/api/admin/studies/{study_id}/pilot",
        json={"sessions": 0, "speed": -1},
        headers=ADMIN_HEADERS,
    )
    assert bad.status_code == 422
    assert {e["field"] for e in bad.json()["errors"]} == {"sessions", "speed"}
    missing = client.post("/api/admin/studies/st_nope/pilot", json={}, headers=ADMIN_HEADERS)
    assert missing.status_code == 404


def test_watch_keys_and_read_only_filter(client: TestClient) -> None:
    key = watch_key(ADMIN, "s_1")
    assert key.startswith("s_1.") and key != watch_key("other", "s_1")
    page = client.get(f"/w/{key}/view/")
    assert page.status_code == 404 and "not available" in page.text
    assert client.get("/w/s_1.forged/view/").status_code == 401
    encode = msgspec.msgpack.encode
    assert watcher_may_send(encode({"type": "ViewerCameraMessage"}))
    assert not watcher_may_send(encode({"type": "GuiUpdateMessage"}))
    assert not watcher_may_send(encode({"type": "ScenePointerMessage"}))
    assert not watcher_may_send(b"\xff not msgpack")
