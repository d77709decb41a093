"""Starting a mission is an explicit call: ``POST /api/sessions/{id}/start`` (issue #12).

It is the only way a mission starts or resumes; every ``GET`` (the participant's page,
its 3D view, the status and pending-query polls) only reads."""

from __future__ import annotations

from pathlib import Path

import pytest
import viser
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from db import records
from tests.app.conftest import (
    ADMIN_HEADERS,
    create_session,
    create_study,
    events_of,
    make_client,
    manager_of,
    row_counts,
    wait_for,
)

pytestmark = pytest.mark.fast

LONG = {"mission_duration_s": 3600.0, "speed": 1.0}


def test_start_runs_the_mission_once_and_again_after_a_pause(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        assert manager_of(client).live.runner(session_id) is None
        started = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert started.status_code == 200, started.text
        body = started.json()
        assert body["session_id"] == session_id and body["state"] == "running"
        assert body["condition"] is None  # the participant never sees it
        runner = manager_of(client).live.runner(session_id)
        assert runner is not None and runner.alive
        again = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert again.status_code == 200 and manager_of(client).live.runner(session_id) is runner
        # Paused (its participant was away): the next start resumes it.
        manager_of(client).live._pause(session_id, "idle")
        assert manager_of(client).live.runner(session_id) is None
        assert client.post(f"/api/sessions/{session_id}/start", headers=auth).status_code == 200
        wait_for(lambda: manager_of(client).live.runner(session_id), what="the resumed mission")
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
        # An ended session is not started again (409 naming why); the one who waited
        # gets in.
        ended = client.post(f"/api/sessions/{first}/start", headers=first_auth)
        assert ended.status_code == 409 and "finished" in ended.json()["detail"]
        assert client.post(f"/api/sessions/{second}/start", headers=second_auth).status_code == 200
        assert manager_of(client).live.running_count == 1


def _consented(client: TestClient, study_id: str) -> tuple[str, str, dict[str, str]]:
    joined = client.post(f"/api/join/{study_id}/consent", json={"agree": True})
    assert joined.status_code == 200, joined.text
    body = joined.json()
    return body["session_id"], body["token"], {"Authorization": f"Bearer {body['token']}"}


def test_reads_of_a_consented_session_start_nothing_and_write_nothing(tmp_path: Path) -> None:
    with make_client(tmp_path, with_viewer=True) as client:
        study_id = create_study(client, **LONG)
        session_id, token, auth = _consented(client, study_id)
        before = row_counts(client)
        assert before["sessions"] == 1 and before["events"] > 0
        protocol = f"viser-v{viser.__version__}"
        for _ in range(2):
            for path in (f"/s/{token}", f"/s/{token}/view/", f"/s/{token}/id"):
                assert client.get(path).status_code == 200, path
            for headers in (auth, ADMIN_HEADERS):
                status = client.get(f"/api/sessions/{session_id}", headers=headers)
                assert status.status_code == 200
                assert status.json()["state"] == "created"
                assert status.json()["mission_running"] is False
                pending = client.get(f"/api/sessions/{session_id}/queries/pending", headers=headers)
                assert pending.status_code == 204
                assert client.get(f"/api/sessions/{session_id}/debrief", headers=headers).is_success
            with (
                pytest.raises(WebSocketDisconnect) as closed,
                client.websocket_connect(f"/s/{token}/view", subprotocols=[protocol]) as ws,
            ):
                ws.receive_bytes()
            assert closed.value.code == 4404  # no mission, no viser server to relay to
        assert row_counts(client) == before
        assert manager_of(client).live.runner(session_id) is None
        assert (
            manager_of(client).live.viewer(session_id) is None
            and manager_of(client).live.running_count == 0
        )
        # The explicit start does start it, with its 3D view.
        started = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert started.status_code == 200, started.text
        assert started.json()["state"] == "running" and started.json()["mission_running"]
        assert manager_of(client).live.runner(session_id).alive
        assert manager_of(client).live.viewer_port(session_id) is not None
        assert events_of(client, session_id, "session_running")


def test_a_second_start_is_harmless(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        first = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert first.status_code == 200, first.text
        runner = manager_of(client).live.runner(session_id)
        for headers in (auth, ADMIN_HEADERS):
            again = client.post(f"/api/sessions/{session_id}/start", headers=headers)
            assert again.status_code == 200 and again.json()["state"] == "running"
        assert manager_of(client).live.runner(session_id) is runner and runner.alive
        assert manager_of(client).live.running_count == 1
        assert len(events_of(client, session_id, "session_running")) == 1
        assert events_of(client, session_id, "session_resumed") == []


def test_start_of_an_unknown_or_ended_session_says_why(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        study_id = create_study(client, **LONG)
        missing = client.post("/api/sessions/s_missing/start", headers=ADMIN_HEADERS)
        assert missing.status_code == 404 and "s_missing" in missing.json()["detail"]
        database = client.app.state.plba.database  # type: ignore[attr-defined]
        ended = {
            "finished": "its participant finished it",
            "aborted": "its mission failed",
            "mission_complete": "its mission reached its end",
        }
        for state, why in ended.items():
            session_id, auth = create_session(client, study_id)
            if state == "finished":
                assert client.post(f"/api/sessions/{session_id}/finish", headers=auth).is_success
            else:  # what a mission that ended by itself leaves
                records.set_session_state(database, session_id, state)
            before = row_counts(client)
            for headers in (auth, ADMIN_HEADERS):
                refused = client.post(f"/api/sessions/{session_id}/start", headers=headers)
                assert refused.status_code == 409, refused.text
                assert f"has ended ({state}: {why})" in refused.json()["detail"]
            assert (
                row_counts(client) == before and manager_of(client).live.runner(session_id) is None
            )
        # Being withdrawn (its mission stopped, its rows not yet deleted): 409 too.
        session_id, auth = create_session(client, study_id, participant_label="leaver")
        assert client.post(f"/api/sessions/{session_id}/start", headers=auth).status_code == 200
        manager_of(client).live.stop(session_id)
        stopping = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert stopping.status_code == 409
        assert "being finished or withdrawn" in stopping.json()["detail"]
        assert manager_of(client).live.runner(session_id) is None
        # Withdrawn: its rows are gone, so it is unknown (and its link opens nothing).
        participant_id = records.get_session(database, session_id)["participant_id"]
        withdrawn = client.post(
            f"/api/admin/participants/{participant_id}/withdraw", headers=ADMIN_HEADERS
        )
        assert withdrawn.status_code == 200
        gone = client.post(f"/api/sessions/{session_id}/start", headers=ADMIN_HEADERS)
        assert gone.status_code == 404
        assert client.post(f"/api/sessions/{session_id}/start", headers=auth).status_code == 401


def test_a_console_without_views_flies_its_sessions_with_no_viser_server(
    tmp_path: Path,
) -> None:
    """``PLBA_VIEWER=false``: a session runs and asks as any other, but no viser server
    is started for it; its status says so (the page then shows no view) and the view's
    websocket is refused."""
    with make_client(tmp_path, with_viewer=True, viewer=False) as client:
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        started = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert started.status_code == 200, started.text
        assert started.json()["mission_running"] is True and started.json()["view"] is False
        runner = manager_of(client).live.runner(session_id)
        assert runner is not None and runner.alive
        assert manager_of(client).live.viewer(session_id) is None
        assert manager_of(client).viewer_port(session_id) is None
        status = client.get(f"/api/sessions/{session_id}", headers=auth).json()
        assert status["view"] is False
        token = auth["Authorization"].removeprefix("Bearer ")
        assert client.get(f"/s/{token}/view/").status_code == 200  # viser's page, unused
        protocol = f"viser-v{viser.__version__}"
        with (
            pytest.raises(WebSocketDisconnect) as closed,
            client.websocket_connect(f"/s/{token}/view", subprotocols=[protocol]) as ws,
        ):
            ws.receive_bytes()
        assert closed.value.code == 4404
        wait_for(
            lambda: (
                client.get(f"/api/sessions/{session_id}", headers=auth).json()["sim_time_s"] > 0.0
            ),
            what="the mission flying",
        )
    with make_client(tmp_path, with_viewer=True) as client:
        session_id, auth = create_session(client, study_id)
        started = client.post(f"/api/sessions/{session_id}/start", headers=auth)
        assert started.status_code == 200 and started.json()["view"] is True
        assert manager_of(client).live.viewer(session_id) is not None
