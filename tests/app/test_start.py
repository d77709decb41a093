"""Starting a mission is an explicit call: ``POST /api/sessions/{id}/start`` (issue #12)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import (
    ADMIN_HEADERS,
    create_session,
    create_study,
    events_of,
    make_client,
    wait_for,
)

pytestmark = pytest.mark.slow

LONG = {"mission_duration_s": 3600.0, "speed": 1.0}


def _live(client: TestClient) -> Any:
    return client.app.state.plba.manager.live  # type: ignore[attr-defined]


def test_start_runs_the_mission_once_and_again_after_a_pause(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        assert _live(client).runner(session_id) is None
        started = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert started.status_code == 200, started.text
        body = started.json()
        assert body["session_id"] == session_id and body["state"] == "running"
        assert body["condition"] is None  # the participant never sees it
        runner = _live(client).runner(session_id)
        assert runner is not None and runner.alive
        again = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert again.status_code == 200 and _live(client).runner(session_id) is runner
        # Paused (its participant was away): the next start resumes it.
        _live(client)._pause(session_id)
        assert _live(client).runner(session_id) is None
        assert client.post(f"/api/sessions/{session_id}/start", headers=auth).status_code == 200
        wait_for(lambda: _live(client).runner(session_id), what="the resumed mission")
        assert events_of(client, session_id, "session_resumed") == [{"after": "pause"}]


def test_start_is_refused_with_503_while_full_and_never_for_another_token(
    tmp_path: Path,
) -> None:
    with make_client(tmp_path, max_running_sessions=1) as client:
        study_id = create_study(client, **LONG)
        (first, first_auth), (second, second_auth) = (
            create_session(client, study_id) for _ in range(2)
        )
        assert client.post(f"/api/sessions/{first}/start", headers=first_auth).status_code == 200
        full = client.post(f"/api/sessions/{second}/start", headers=second_auth)
        assert full.status_code == 503 and int(full.headers["retry-after"]) > 0
        assert full.json()["reason"] == "study_full"
        assert client.post(f"/api/sessions/{second}/start", headers=first_auth).status_code == 401
        missing = client.post("/api/sessions/s_missing/start", headers=ADMIN_HEADERS)
        assert missing.status_code == 404
        finished = client.post(f"/api/sessions/{first}/finish", headers=first_auth)
        assert finished.status_code == 200
        # An ended session is left as it is; the one who waited gets in.
        ended = client.post(f"/api/sessions/{first}/start", headers=first_auth)
        assert ended.status_code == 200 and ended.json()["state"] == "finished"
        assert client.post(f"/api/sessions/{second}/start", headers=second_auth).status_code == 200
        assert _live(client).running_count == 1
