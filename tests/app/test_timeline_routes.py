"""The experimenter's timeline and learning-spread routes, on sessions that answered."""

from __future__ import annotations

import itertools
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import (
    ADMIN_HEADERS,
    VALID_ANSWER,
    create_session,
    create_study,
    started_session,
    wait_for,
    wait_pending,
)

pytestmark = pytest.mark.fast

ANSWERS = 2


def _answer_twice(client: TestClient, study_id: str) -> str:
    session_id, auth = started_session(client, study_id)
    for _ in range(ANSWERS):
        query = wait_pending(client, session_id, auth)
        answered = client.post(
            f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
            json=VALID_ANSWER,
            headers=auth,
        )
        assert answered.status_code == 201, answered.text
    finished = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
    assert finished.status_code == 200, finished.text
    return session_id


def test_timeline_and_learning_spread(client: TestClient) -> None:
    study_id = create_study(client, conditions=["plba"])
    sessions = [_answer_twice(client, study_id) for _ in range(2)]
    url = f"/api/admin/sessions/{sessions[0]}/timeline"
    body: dict[str, Any] = wait_for(
        lambda: (r := client.get(url, headers=ADMIN_HEADERS).json())["samples"] and r,
        what="the session's decisions",
    )
    assert body["session_id"] == sessions[0] and body["condition"] == "plba"
    times = [s["sim_time_s"] for s in body["samples"]]
    assert times == sorted(times) and len(times) >= ANSWERS
    flown = [s["flown"] for s in body["samples"] if s["flown"] is not None]
    assert flown and set(flown[0]) == {"inner", "height", "speed", "safety", "formation"}
    segments = body["segments"]
    assert segments and segments[0]["start_s"] == times[0]
    assert all(a["end_s"] == b["start_s"] for a, b in itertools.pairwise(segments))
    assert {s["scene"] for s in segments} <= {"city_block", "park"}
    answered = [q for q in body["queries"] if q["state"] == "answered"]
    assert len(answered) == ANSWERS
    assert answered[0]["preferred"] == VALID_ANSWER["preferred"]
    assert all(q["response_time_s"] >= 0 for q in answered)

    spread = client.get(f"/api/admin/studies/{study_id}/learning-spread", headers=ADMIN_HEADERS)
    assert spread.status_code == 200, spread.text
    points = spread.json()["conditions"]["plba"]
    assert [p["answer_number"] for p in points] == list(range(1, ANSWERS + 1))
    assert all(p["participants"] == 2 for p in points)
    assert all(0.0 <= p["q1"] <= p["median"] <= p["q3"] <= 1.0 for p in points)


def test_timeline_routes_need_the_admin_token_and_known_ids(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, participant = create_session(client, study_id)
    for path in (
        f"/api/admin/sessions/{session_id}/timeline",
        f"/api/admin/studies/{study_id}/learning-spread",
    ):
        assert client.get(path).status_code == 401
        assert client.get(path, headers=participant).status_code == 401
        assert client.get(path, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.get(path, headers=ADMIN_HEADERS).status_code == 200
    fresh = client.get(f"/api/admin/sessions/{session_id}/timeline", headers=ADMIN_HEADERS).json()
    assert fresh["samples"] == [] and fresh["segments"] == [] and fresh["queries"] == []
    empty = client.get(f"/api/admin/studies/{study_id}/learning-spread", headers=ADMIN_HEADERS)
    assert empty.json() == {"conditions": {}}
    for path in (
        "/api/admin/sessions/se_nope/timeline",
        "/api/admin/studies/st_nope/learning-spread",
    ):
        missing = client.get(path, headers=ADMIN_HEADERS)
        assert missing.status_code == 404 and "not found" in missing.json()["detail"]
