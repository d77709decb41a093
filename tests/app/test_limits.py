"""Resource limits: the cap on running sessions, per-client rate limits, no condition in
what a participant sees, and a completion code after a failed mission (issue #11)."""

from __future__ import annotations

import threading
from pathlib import Path

import httpx
import pytest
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
    wait_pending,
)

pytestmark = pytest.mark.fast

LONG = {"mission_duration_s": 3600.0, "speed": 1.0}
"""Missions that keep running for the whole test."""


def _token(auth: dict[str, str]) -> str:
    return auth["Authorization"].removeprefix("Bearer ")


def _assert_full_json(response: httpx.Response) -> None:
    assert response.status_code == 503, response.text
    assert int(response.headers["retry-after"]) > 0
    body = response.json()
    assert body["reason"] == "study_full" and body["retry_after_s"] > 0
    assert "full" in body["detail"]


# --- the cap on running sessions ---------------------------------------------------------


def _start(client: TestClient, session_id: str, auth: dict[str, str]) -> httpx.Response:
    return client.post(f"/api/sessions/{session_id}/start", headers=auth)


def test_a_participant_beyond_the_cap_gets_503_and_a_page_that_retries(tmp_path: Path) -> None:
    with make_client(tmp_path, max_running_sessions=2) as client:
        study_id = create_study(client, **LONG)
        sessions = [create_session(client, study_id) for _ in range(3)]
        for session_id, auth in sessions[:2]:
            assert _start(client, session_id, auth).status_code == 200
        third, auth = sessions[2]
        database = client.app.state.plba.database  # type: ignore[attr-defined]
        events_before = database.query("SELECT COUNT(*) AS n FROM events")[0]["n"]
        _assert_full_json(_start(client, third, auth))
        # Reads are never refused: they start nothing.
        status = client.get(f"/api/sessions/{third}", headers=auth)
        assert status.status_code == 200 and status.json()["state"] == "created"
        assert client.get(f"/api/sessions/{third}/queries/pending", headers=auth).status_code == 204
        page = client.get(f"/s/{_token(auth)}")
        assert page.status_code == 503 and int(page.headers["retry-after"]) > 0
        assert "The study is full right now" in page.text
        assert '<meta http-equiv="refresh" content="' in page.text
        # A participant whose mission runs still gets their page.
        assert client.get(f"/s/{_token(sessions[0][1])}").status_code == 200
        assert manager_of(client).running_count == 2
        assert database.query("SELECT COUNT(*) AS n FROM events")[0]["n"] == events_before
        assert client.get(f"/api/sessions/{third}", headers=ADMIN_HEADERS).json()["state"] == (
            "created"
        )
        # A place frees up: the one who waited gets in.
        first, first_auth = sessions[0]
        assert client.post(f"/api/sessions/{first}/finish", headers=first_auth).status_code == 200
        assert client.get(f"/s/{_token(auth)}").status_code == 200
        assert _start(client, third, auth).status_code == 200
        assert manager_of(client).running_count == 2


def test_simultaneous_arrivals_never_pass_the_cap(tmp_path: Path) -> None:
    cap, arrivals = 3, 10
    with make_client(tmp_path, max_running_sessions=cap) as client:
        study_id = create_study(client, **LONG)
        sessions = [create_session(client, study_id) for _ in range(arrivals)]
        barrier = threading.Barrier(arrivals)
        codes: list[int] = [0] * arrivals

        def arrive(i: int) -> None:
            session_id, auth = sessions[i]
            barrier.wait()
            codes[i] = _start(client, session_id, auth).status_code

        threads = [threading.Thread(target=arrive, args=(i,)) for i in range(arrivals)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert sorted(codes) == [200] * cap + [503] * (arrivals - cap)
        assert manager_of(client).running_count == cap
        started = client.app.state.plba.database.query(  # type: ignore[attr-defined]
            "SELECT COUNT(*) AS n FROM sessions WHERE state = 'running'"
        )
        assert started[0]["n"] == cap


def test_consent_while_full_is_refused_and_writes_nothing(tmp_path: Path) -> None:
    with make_client(tmp_path, max_running_sessions=1, consent_per_hour=1) as client:
        study_id = create_study(client, **LONG)
        session_id, auth = create_session(client, study_id)
        assert _start(client, session_id, auth).status_code == 200
        database = client.app.state.plba.database  # type: ignore[attr-defined]
        before = database.query("SELECT COUNT(*) AS n FROM participants")[0]["n"]
        response = client.post(
            f"/api/join/{study_id}/consent", json={"agree": True, "PROLIFIC_PID": "late"}
        )
        _assert_full_json(response)
        assert database.query("SELECT COUNT(*) AS n FROM participants")[0]["n"] == before
        # A refusal for fullness costs the client none of its consents.
        for _ in range(3):
            _assert_full_json(client.post(f"/api/join/{study_id}/consent", json={"agree": True}))
        # Once a place is free, the same visitor joins.
        client.post(f"/api/sessions/{session_id}/finish", headers=auth)
        joined = client.post(
            f"/api/join/{study_id}/consent", json={"agree": True, "PROLIFIC_PID": "late"}
        )
        assert joined.status_code == 200 and joined.json()["status"] == "joined"


def test_pilot_sessions_count_towards_the_cap_but_are_never_refused(tmp_path: Path) -> None:
    with make_client(tmp_path, max_running_sessions=1) as client:
        study_id = create_study(client, **LONG)
        pilots = [create_session(client, study_id, pilot=True) for _ in range(2)]
        for session_id, auth in pilots:
            assert _start(client, session_id, auth).status_code == 200
        assert manager_of(client).running_count == 2
        real, auth = create_session(client, study_id)
        _assert_full_json(_start(client, real, auth))


# --- per-client rate limits --------------------------------------------------------------


def test_consents_are_limited_per_client(tmp_path: Path) -> None:
    with make_client(tmp_path, consent_per_hour=3) as client:
        study_id = create_study(client)
        answers = []
        for i, agree in enumerate([True, False, True, True]):
            client.cookies.clear()
            answers.append(
                client.post(
                    f"/api/join/{study_id}/consent", json={"agree": agree, "PROLIFIC_PID": f"v{i}"}
                )
            )
        assert [r.status_code for r in answers] == [200, 200, 200, 429]
        limited = answers[-1]
        assert int(limited.headers["retry-after"]) > 0
        assert "3 consents per hour" in limited.json()["detail"]
        database = client.app.state.plba.database  # type: ignore[attr-defined]
        assert database.query("SELECT COUNT(*) AS n FROM participants")[0]["n"] == 3


def test_page_events_are_limited_per_client(tmp_path: Path) -> None:
    with make_client(tmp_path, events_per_minute=4) as client:
        study_id = create_study(client)
        sessions = [create_session(client, study_id) for _ in range(2)]
        codes = [
            client.post(
                f"/api/sessions/{sid}/events", json={"kind": "page_focus"}, headers=auth
            ).status_code
            for sid, auth in sessions * 3
        ]
        # The limit is the client's, whichever session it writes to.
        assert codes == [204] * 4 + [429] * 2
        sid, auth = sessions[0]
        limited = client.post(
            f"/api/sessions/{sid}/events", json={"kind": "page_blur"}, headers=auth
        )
        assert limited.status_code == 429 and int(limited.headers["retry-after"]) > 0
        assert "4 page events per minute" in limited.json()["detail"]
        assert len(events_of(client, sid, "page_focus")) == 2 and not events_of(
            client, sid, "page_blur"
        )


def _consent_from(client: TestClient, study_id: str, forwarded_for: str) -> int:
    client.cookies.clear()
    return client.post(
        f"/api/join/{study_id}/consent",
        json={"agree": False},
        headers={"X-Forwarded-For": forwarded_for},
    ).status_code


@pytest.mark.parametrize("trusted", [False, True])
def test_forwarded_for_names_the_client_only_when_trusted(tmp_path: Path, trusted: bool) -> None:
    with make_client(tmp_path, consent_per_hour=1, trust_forwarded_for=trusted) as client:
        study_id = create_study(client)
        assert _consent_from(client, study_id, "198.51.100.1") == 200
        # A claimed address of the client's own choosing, then the proxy's real one.
        other = _consent_from(client, study_id, "203.0.113.9, 198.51.100.2")
        assert other == (200 if trusted else 429)
        assert _consent_from(client, study_id, "203.0.113.9, 198.51.100.1") == 429


def test_client_key_takes_the_last_forwarded_address() -> None:
    from app.core.ratelimit import client_key

    scope = {
        "client": ("10.0.0.1", 5000),
        "headers": [(b"x-forwarded-for", b"1.1.1.1, 2.2.2.2"), (b"x-forwarded-for", b"3.3.3.3")],
    }
    assert client_key(scope, trust_forwarded_for=False) == "10.0.0.1"
    assert client_key(scope, trust_forwarded_for=True) == "3.3.3.3"
    assert client_key({"client": None, "headers": []}, trust_forwarded_for=True) == "unknown"


# --- no condition in what a participant sees ---------------------------------------------


def test_a_participant_never_sees_the_condition(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        study_id = create_study(client, conditions=["linear"], query_timeout_s=600.0)
        joined = client.post(f"/api/join/{study_id}/consent", json={"agree": True})
        assert joined.status_code == 200
        body = joined.json()
        session_id, token = body["session_id"], body["token"]
        auth = {"Authorization": f"Bearer {token}"}
        started = _start(client, session_id, auth)
        query = wait_pending(client, session_id, auth)
        seen = [
            joined,
            started,
            client.post(f"/api/join/{study_id}/resume", json={}),
            client.get(f"/api/join/{study_id}"),
            client.get(f"/api/sessions/{session_id}", headers=auth),
            client.get(f"/api/sessions/{session_id}/queries/pending", headers=auth),
            client.get(f"/s/{token}/id"),
            client.get(f"/api/sessions/{session_id}/debrief", headers=auth),
            client.get(f"/s/{token}"),
        ]
        for response in seen:
            assert response.status_code == 200, response.text
            assert "linear" not in response.text, response.url
        status = seen[4].json()
        assert status["condition"] is None
        assert query["predicted_mean"] is None and query["predicted_variance"] is None
        assert query["current"] is not None
        # The experimenter sees both.
        admin = client.get(f"/api/sessions/{session_id}", headers=ADMIN_HEADERS).json()
        assert admin["condition"] == "linear"
        pending = client.get(f"/api/sessions/{session_id}/queries/pending", headers=ADMIN_HEADERS)
        assert pending.json()["predicted_mean"] is not None


# --- a failed mission ----------------------------------------------------------------------


def test_a_participant_whose_mission_failed_finishes_with_a_code(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self: Mission) -> None:
        raise RuntimeError("the simulator broke")

    monkeypatch.setattr(Mission, "step", broken)
    with make_client(tmp_path) as client:
        study_id = create_study(client)
        session_id, auth = create_session(client, study_id)
        assert _start(client, session_id, auth).status_code == 200

        def aborted() -> bool:
            response = client.get(f"/api/sessions/{session_id}", headers=ADMIN_HEADERS)
            return bool(response.json()["state"] == "aborted")

        wait_for(aborted, what="the mission to fail")
        page = client.get(f"/s/{_token(auth)}")
        assert page.status_code == 200 and "The session stopped early" in page.text
        before = client.get(f"/api/sessions/{session_id}/debrief", headers=auth).json()
        assert before["state"] == "aborted" and before["completion_code"] is None
        finished = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
        assert finished.status_code == 200, finished.text
        code = finished.json()["completion_code"]
        assert code
        again = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
        assert again.json()["completion_code"] == code
        debrief = client.get(f"/api/sessions/{session_id}/debrief", headers=auth).json()
        assert debrief == {"state": "aborted", "completion_code": code, "return_url": None}
        # The experimenter still sees a failed session, and when its code was taken.
        admin = client.get(f"/api/sessions/{session_id}", headers=ADMIN_HEADERS).json()
        assert admin["state"] == "aborted"
        assert events_of(client, session_id, "session_finished_after_failure") == [
            {"completion_code": code}
        ]
