"""Releasing what a session holds: an idle session is paused and resumes on return, and
a mission that ends or dies gives back its thread and viser server (issue #11)."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

import pytest
import viser
from fastapi.testclient import TestClient

from sim.mission import Mission
from tests.app.conftest import (
    ADMIN_HEADERS,
    create_session,
    create_study,
    events_of,
    make_client,
    manager_of,
    wait_for,
)

pytestmark = pytest.mark.fast

LONG = {"mission_duration_s": 3600.0, "speed": 1.0}
IDLE_S = 2.0
"""How long a participant may be away in these tests before their session pauses."""
PROTOCOL = f"viser-v{viser.__version__}"


def _token(auth: dict[str, str]) -> str:
    return auth["Authorization"].removeprefix("Bearer ")


def _closed(port: int) -> bool:
    """Whether nothing listens on ``port`` any more (a viser server was stopped)."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return False
    except OSError:
        return True


def _start(client: TestClient, session_id: str, auth: dict[str, str]) -> int:
    return client.post(f"/api/sessions/{session_id}/start", headers=auth).status_code


def _state(client: TestClient, session_id: str) -> str:
    return str(client.get(f"/api/sessions/{session_id}", headers=ADMIN_HEADERS).json()["state"])


@pytest.mark.slow
def test_an_idle_session_is_paused_and_resumes_when_its_participant_returns(
    tmp_path: Path,
) -> None:
    with make_client(tmp_path, with_viewer=True, idle_pause_s=IDLE_S) as client:
        manager = manager_of(client)
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        assert _start(client, session_id, auth) == 200
        runner = manager.live.runner(session_id)
        port = manager.viewer_port(session_id)
        assert port is not None and runner.alive
        # Nobody polls and no view is connected: the reaper pauses it.
        (paused,) = wait_for(lambda: events_of(client, session_id, "session_paused"), 60.0)
        assert paused["idle_s"] == IDLE_S
        wait_for(lambda: not runner.alive, what="the paused mission's thread to end")
        assert manager.live.runner(session_id) is None and manager.viewer_port(session_id) is None
        wait_for(lambda: _closed(port), what="the paused viser server to stop")
        assert _state(client, session_id) == "running", "a paused session stays resumable"
        assert manager.running_count == 0
        # The participant's page polls again: a poll only reads, and says the mission
        # is not running, so the page calls start, which resumes it.
        status = client.get(f"/api/sessions/{session_id}", headers=auth)
        assert status.status_code == 200 and status.json()["state"] == "running"
        assert not status.json()["mission_running"] and manager.live.runner(session_id) is None
        assert client.get(f"/s/{_token(auth)}").status_code == 200
        assert manager.running_count == 0 and events_of(client, session_id, "session_resumed") == []
        assert _start(client, session_id, auth) == 200
        assert manager.live.runner(session_id).alive and manager.viewer_port(session_id)
        assert events_of(client, session_id, "session_resumed") == [{"after": "pause"}]


@pytest.mark.slow
def test_a_connected_view_keeps_its_session_from_pausing(tmp_path: Path) -> None:
    with make_client(tmp_path, with_viewer=True, idle_pause_s=IDLE_S) as client:
        manager = manager_of(client)
        study_id = create_study(client, **LONG)
        watched, watched_auth = create_session(client, study_id)
        away, away_auth = create_session(client, study_id)
        assert _start(client, watched, watched_auth) == 200
        assert _start(client, away, away_auth) == 200
        with client.websocket_connect(
            f"/s/{_token(watched_auth)}/view", subprotocols=[PROTOCOL]
        ) as ws:
            assert len(ws.receive_bytes()) > 0
            # Seen after the view connected: when the reaper pauses this one, the
            # watched one has been away longer, had its view not counted.
            assert client.get(f"/api/sessions/{away}", headers=away_auth).status_code == 200
            wait_for(lambda: events_of(client, away, "session_paused"), 60.0)
            assert manager.live.runner(watched).alive
            assert events_of(client, watched, "session_paused") == []
        # The view closed: now it is away too.
        wait_for(lambda: events_of(client, watched, "session_paused"), 60.0)


def test_a_headless_client_answering_keeps_its_session_but_an_experimenter_reading_does_not(
    tmp_path: Path,
) -> None:
    """A pilot's bot or an API client polls the pending query with the admin token, as
    the participant: its session stays running. Reading the status with the admin
    token (an experimenter looking) keeps nothing from pausing. The idle time is longer
    than the other tests': on a loaded machine a poll 0.2 s after the last can take
    seconds to be served."""
    with make_client(tmp_path, idle_pause_s=3 * IDLE_S) as client:
        manager = manager_of(client)
        study_id = create_study(client, **LONG)
        headless, _ = create_session(client, study_id)
        watched, _ = create_session(client, study_id)
        assert _start(client, headless, ADMIN_HEADERS) == 200
        assert _start(client, watched, ADMIN_HEADERS) == 200
        done = threading.Event()

        def answer_loop() -> None:
            while not done.is_set():
                client.get(f"/api/sessions/{headless}/queries/pending", headers=ADMIN_HEADERS)
                done.wait(0.2)

        poller = threading.Thread(target=answer_loop, daemon=True)
        poller.start()
        try:
            wait_for(
                lambda: (
                    client.get(f"/api/sessions/{watched}", headers=ADMIN_HEADERS)
                    and events_of(client, watched, "session_paused")
                ),
                60.0,
            )
            assert manager.live.runner(headless).alive
            assert events_of(client, headless, "session_paused") == []
        finally:
            done.set()
            poller.join(10.0)


@pytest.mark.slow
def test_a_mission_that_ends_releases_its_thread_and_viewer(tmp_path: Path) -> None:
    with make_client(tmp_path, with_viewer=True) as client:
        manager = manager_of(client)
        # 3 s of wall time at the least: the viewer is there when the test looks.
        study_id = create_study(client, mission_duration_s=60.0, speed=20.0, query_budget=0)
        session_id, auth = create_session(client, study_id)
        assert _start(client, session_id, auth) == 200
        port = manager.viewer_port(session_id)
        assert port is not None
        wait_for(lambda: _state(client, session_id) == "mission_complete", what="the end")
        wait_for(lambda: manager.live.runner(session_id) is None, what="the runner's release")
        assert manager.viewer_port(session_id) is None and manager.live.viewer(session_id) is None
        wait_for(lambda: _closed(port), what="the viser server to stop")
        # What the participant's page shows is kept.
        status = client.get(f"/api/sessions/{session_id}", headers=auth).json()
        assert status["state"] == "mission_complete" and status["sim_time_s"] > 0.0
        assert status["progress"] > 0.0
        finished = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
        assert finished.status_code == 200 and finished.json()["completion_code"]


def test_a_mission_that_fails_releases_its_thread_and_viewer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fail = threading.Event()
    step = Mission.step

    def breaks_when_told(self: Mission) -> None:
        if fail.is_set():
            raise RuntimeError("the simulator broke")
        step(self)

    monkeypatch.setattr(Mission, "step", breaks_when_told)
    with make_client(tmp_path, with_viewer=True) as client:
        manager = manager_of(client)
        study_id = create_study(client)
        session_id, auth = create_session(client, study_id)
        assert _start(client, session_id, auth) == 200
        port = manager.viewer_port(session_id)
        assert port is not None
        fail.set()
        wait_for(lambda: _state(client, session_id) == "aborted", what="the failure")
        wait_for(lambda: manager.live.runner(session_id) is None, what="the runner's release")
        assert manager.viewer_port(session_id) is None
        wait_for(lambda: _closed(port), what="the viser server to stop")


def test_starting_again_after_a_mission_died_closes_its_old_viewer(tmp_path: Path) -> None:
    with make_client(tmp_path, with_viewer=True) as client:
        manager = manager_of(client)
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        assert _start(client, session_id, auth) == 200
        runner = manager.live.runner(session_id)
        old_port = manager.viewer_port(session_id)
        # The mission's thread ends without ending the session (as a crash between
        # the mission and the manager would leave it).
        runner.stop()
        assert not runner.alive and _state(client, session_id) == "running"
        assert not client.get(f"/api/sessions/{session_id}", headers=auth).json()["mission_running"]
        assert _start(client, session_id, auth) == 200
        new_port = wait_for(lambda: manager.viewer_port(session_id), what="the new viewer")
        restarted = manager.live.runner(session_id)
        assert restarted is not runner and restarted.alive
        assert new_port != old_port
        wait_for(lambda: _closed(old_port), 30.0, what="the old viser server to stop")
        assert manager.running_count == 1
