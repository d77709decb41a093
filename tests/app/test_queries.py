"""The query loop over REST: a raised query, its answer, expiry, and every bad answer."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import (
    VALID_ANSWER,
    create_session,
    create_study,
    events_of,
    make_client,
    start_session,
    started_session,
    wait_for,
    wait_pending,
)
from tests.conftest import ADMIN_HEADERS

pytestmark = pytest.mark.fast


def _feedback_count(client: TestClient) -> int:
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    return len(database.query("SELECT id FROM feedback"))


def _with(path: tuple[str, ...], value: Any) -> dict[str, Any]:
    body = copy.deepcopy(VALID_ANSWER)
    node = body
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return body


def test_query_is_raised_answered_and_learned(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    assert set(query["current"]) == {"inner", "height", "speed", "safety", "formation"}
    assert query["features"], "the query carries the environment features"
    status = client.get(f"/api/sessions/{session_id}", headers=auth).json()
    assert status["pending_query_id"] == query["query_id"]
    response = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=VALID_ANSWER,
        headers=auth,
    )
    assert response.status_code == 201, response.text
    again = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=VALID_ANSWER,
        headers=auth,
    )
    assert again.status_code == 409
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    feedback = database.query("SELECT * FROM feedback")
    assert len(feedback) == 1 and feedback[0]["pref_height"] == 25.0
    # The swarm continues: the session moves on in simulated time after the answer.
    t_answer = status["sim_time_s"]
    wait_for(
        lambda: (
            client.get(f"/api/sessions/{session_id}", headers=auth).json()["sim_time_s"]
            > t_answer + 1.0
        ),
        what="the mission to continue",
    )


BAD_ANSWERS = [
    (("ratings", "quality"), 0, "ratings.quality"),
    (("ratings", "safety"), 8, "ratings.safety"),
    (("ratings", "progress"), "5", "ratings.progress"),
    (("ratings", "quality"), 4.5, "ratings.quality"),
    (("preferred", "height"), 500.0, "preferred.height"),
    (("preferred", "speed"), -1.0, "preferred.speed"),
    (("preferred", "formation"), "line", "preferred.formation"),
    (("preferred", "extra"), 1.0, "preferred.extra"),
    (("comment",), "hi", "comment"),
]


@pytest.mark.parametrize(("path", "value", "field"), BAD_ANSWERS)
def test_bad_answers_are_422_naming_the_field(
    client: TestClient, path: tuple[str, ...], value: Any, field: str
) -> None:
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    response = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=_with(path, value),
        headers=auth,
    )
    assert response.status_code == 422, response.text
    assert field in [e["field"] for e in response.json()["errors"]]
    assert _feedback_count(client) == 0
    # The query is still open: a valid answer afterwards is accepted.
    ok = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=VALID_ANSWER,
        headers=auth,
    )
    assert ok.status_code == 201


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_preferences_are_422(client: TestClient, literal: str) -> None:
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    raw = (
        '{"ratings": {"quality": 5, "progress": 4, "safety": 6}, "preferred": '
        f'{{"inner": {literal}, "height": 25, "speed": 5, "safety": 6, "formation": 0.5}}}}'
    )
    response = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        content=raw,
        headers={**auth, "Content-Type": "application/json"},
    )
    assert response.status_code == 422
    assert "preferred.inner" in [e["field"] for e in response.json()["errors"]]
    assert _feedback_count(client) == 0


def test_unanswered_query_expires_and_cannot_be_answered(client: TestClient) -> None:
    study_id = create_study(client, query_timeout_s=0.5, query_budget=1)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    wait_for(
        lambda: (
            client.get(f"/api/sessions/{session_id}", headers=auth).json()["queries_expired"] == 1
        ),
        what="the query to expire",
    )
    response = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json=VALID_ANSWER,
        headers=auth,
    )
    assert response.status_code == 409
    assert "expired" in response.json()["detail"]
    assert _feedback_count(client) == 0
    # After expiry the swarm flies what the model predicts (not the slowest, safest end of
    # every range for the rest of the segment), and the notice says so.
    status = wait_for(
        lambda: (
            s
            if (s := client.get(f"/api/sessions/{session_id}", headers=auth).json())["notice"]
            else None
        ),
        what="the notice after the expiry",
    )
    assert status["notice"].startswith(
        "No answer in time: the swarm flies what the model predicts you prefer"
    )
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    expired = database.query(
        "SELECT d.* FROM decisions d JOIN queries q ON q.session_id = d.session_id "
        "AND q.decision_idx = d.idx WHERE q.id = ?",
        (query["query_id"],),
    )[0]
    assert expired["target_held"] == 0
    assert expired["adj_speed"] == pytest.approx(expired["pred_speed"])
    assert expired["adj_height"] >= expired["pred_height"]  # higher only to find a route
    assert expired["formation_wanted"] is not None


def test_the_notice_names_what_the_decision_flies(client: TestClient) -> None:
    """'Flying your choice' while another formation flew: the notice is made from the
    decision that flies the answer, with its formation (or the override and its
    reason), and the status bar's scene is the panel's."""
    ring = {**VALID_ANSWER, "preferred": {**VALID_ANSWER["preferred"], "formation": 0.7}}
    study_id = create_study(client, query_budget=1, answer_hold_min_s=15.0)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    status = client.get(f"/api/sessions/{session_id}", headers=auth).json()
    assert status["scene"] == query["scene"]
    answered = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer", json=ring, headers=auth
    )
    assert answered.status_code == 201
    status = wait_for(
        lambda: (
            s
            if (s := client.get(f"/api/sessions/{session_id}", headers=auth).json())["notice"]
            else None
        ),
        what="the notice of the answer",
    )
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    flown = database.query(
        "SELECT formation, formation_wanted, override, target_held FROM decisions "
        "WHERE session_id = ? AND idx = ?",
        (session_id, query["decision_idx"]),
    )[0]
    assert flown["target_held"] == 1 and flown["formation_wanted"] == "ring"
    notice = status["notice"]
    if flown["override"] is None:
        assert flown["formation"] == "ring"
        assert notice.startswith(f"Flying your choice while over the {query['scene']}")
        assert "(at least 15 s): ring," in notice
    else:
        assert notice.startswith(f"Flying {flown['formation']} instead of your ring: ")
        assert flown["override"] in notice


def test_a_question_at_a_segment_entry_names_the_new_scene_in_the_status(
    client: TestClient,
) -> None:
    """The status bar said 'city block' while the panel said 'river': with no hold and no
    gap the next question comes at the very decision that enters the next segment,
    before any snapshot of it; the status names the question's scene all the same."""
    study_id = create_study(client, query_budget=3, mission_duration_s=240.0)
    session_id, auth = started_session(client, study_id)
    for _ in range(3):
        query = wait_pending(client, session_id, auth)
        status = client.get(f"/api/sessions/{session_id}", headers=auth).json()
        assert status["pending_query_id"] == query["query_id"]
        assert status["scene"] == query["scene"]
        answered = client.post(
            f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
            json=VALID_ANSWER,
            headers=auth,
        )
        assert answered.status_code == 201


@pytest.mark.parametrize("field", ["answer_hold_min_s", "query_gap_after_answer_s"])
@pytest.mark.parametrize("value", [-1.0, 3601.0, "soon"])
def test_bad_hold_and_gap_settings_are_422_naming_the_field(
    client: TestClient, field: str, value: Any
) -> None:
    response = client.post(
        "/api/studies",
        json={"name": "bad", "config": {field: value}},
        headers=ADMIN_HEADERS,
    )
    assert response.status_code == 422, response.text
    assert response.json()["detail"] == f"invalid input: config.{field}"
    assert [e["field"] for e in response.json()["errors"]] == [f"config.{field}"]


def test_no_question_before_the_view_has_shown_the_scene(tmp_path: Path) -> None:
    """The first question came at 6 s, before the view had appeared: on a console with 3D
    views no question is raised until the page says its view shows the scene, and the
    first comes first_query_after_s after that; its panel gets the time left."""
    with make_client(tmp_path, with_viewer=True) as client:
        study_id = create_study(client, first_query_after_s=2.0, query_timeout_s=40.0)
        session_id, auth = started_session(client, study_id)

        def status() -> dict[str, Any]:
            body: dict[str, Any] = client.get(f"/api/sessions/{session_id}", headers=auth).json()
            return body

        wait_for(lambda: status()["sim_time_s"] > 8.0, what="the mission to fly 8 s")
        waiting = status()
        assert waiting["awaiting_view"] and waiting["pending_query_id"] is None
        pending = client.get(f"/api/sessions/{session_id}/queries/pending", headers=auth)
        assert pending.status_code == 204
        shown = client.post(
            f"/api/sessions/{session_id}/events", json={"kind": "view_shown"}, headers=auth
        )
        assert shown.status_code == 204
        shown_at_s = status()["sim_time_s"]
        query = wait_pending(client, session_id, auth)
        assert not status()["awaiting_view"]
        assert query["sim_time_s"] >= shown_at_s + 2.0 - 1.0  # one decision period
        assert 0.0 < query["remaining_s"] <= 40.0
        assert events_of(client, session_id, "view_shown")


def test_other_sessions_query_is_409(client: TestClient) -> None:
    study_id = create_study(client)
    first, first_auth = create_session(client, study_id)
    second, second_auth = started_session(client, study_id)
    query = wait_pending(client, second, second_auth)
    response = client.post(
        f"/api/sessions/{first}/queries/{query['query_id']}/answer",
        json=VALID_ANSWER,
        headers=first_auth,
    )
    assert response.status_code == 409
    assert _feedback_count(client) == 0


def test_finish_returns_a_code_once_and_for_all(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    wait_pending(client, session_id, auth)
    first = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
    assert first.status_code == 200
    code = first.json()["completion_code"]
    assert len(code) >= 8
    assert client.post(f"/api/sessions/{session_id}/finish", headers=auth).json() == {
        "completion_code": code
    }
    status = client.get(f"/api/sessions/{session_id}", headers=auth).json()
    assert status["state"] == "finished"
    assert client.get(f"/api/sessions/{session_id}/queries/pending", headers=auth).status_code in (
        200,
        204,
    )


def test_restart_withdraws_the_open_query_and_resumes_the_session(tmp_path: Path) -> None:
    """A process restart under a running session: same link; the mission continues from its
    saved state, the old query is withdrawn (the mission stopped before anyone could
    answer: not an expiry the participant caused) and its question asked again."""
    with make_client(tmp_path) as first:
        study_id = create_study(first)
        session_id, auth = started_session(first, study_id)
        old = wait_pending(first, session_id, auth)
    with make_client(tmp_path) as second:
        # Nothing resumes it until its page calls start: a status poll only reads.
        before = second.get(f"/api/sessions/{session_id}", headers=auth).json()
        assert before["state"] == "running" and not before["mission_running"]
        assert second.app.state.plba.manager.live.runner(session_id) is None  # type: ignore[attr-defined]
        status = start_session(second, session_id, auth)
        assert status["mission_running"] and status["queries_expired"] == 0
        withdrawn = events_of(second, session_id, "query_withdrawn")
        assert [e["query_id"] for e in withdrawn] == [old["query_id"]]
        late = second.post(
            f"/api/sessions/{session_id}/queries/{old['query_id']}/answer",
            json=VALID_ANSWER,
            headers=auth,
        )
        assert late.status_code == 409
        fresh = wait_pending(second, session_id, auth)
        assert fresh["query_id"] != old["query_id"]
        # The new mission's decisions are numbered after the old one's, and it runs on.
        assert (fresh["decision_idx"], fresh["sim_time_s"]) == (
            old["decision_idx"],
            old["sim_time_s"],
        )
        assert second.get(f"/api/sessions/{session_id}", headers=auth).json()["state"] == "running"


def test_unknown_query_of_a_finished_session_is_409(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    wait_pending(client, session_id, auth)
    assert client.post(f"/api/sessions/{session_id}/finish", headers=auth).status_code == 200
    response = client.post(
        f"/api/sessions/{session_id}/queries/q_unknown/answer", json=VALID_ANSWER, headers=auth
    )
    assert response.status_code == 409


def test_no_question_before_the_swarm_has_flown(client: TestClient) -> None:
    study_id = create_study(client, first_query_after_s=8.0)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    assert query["sim_time_s"] >= 8.0


def test_finish_while_a_query_is_being_opened_does_not_wait_for_its_timeout(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A stop that arrives after the policy decided to ask, but before the query is
    pending, must still end the mission at once (not after ``query_timeout_s``)."""
    from app.services import runner as runner_module

    manager = client.app.state.plba.manager  # type: ignore[attr-defined]
    open_query = runner_module.store.open_query

    def stop_then_open(database: Any, **kwargs: Any) -> None:
        manager.live.runner(kwargs["session_id"]).request_stop()
        open_query(database, **kwargs)

    monkeypatch.setattr(runner_module.store, "open_query", stop_then_open)
    study_id = create_study(client, query_timeout_s=600.0)
    session_id, auth = create_session(client, study_id)
    start_session(client, session_id, auth)
    runner = wait_for(lambda: manager.live.runner(session_id), what="the mission to start")
    wait_for(lambda: runner._stop.is_set(), what="the policy to ask")
    # Only that one stop request (runner.stop() would send another, after the query
    # is pending, and hide the bug); 60 s is far below the 600 s query timeout.
    runner._thread.join(60.0)
    assert not runner.alive, "the mission waited for the query's timeout"
