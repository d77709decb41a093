"""Pilot sessions end to end: how they are asked for, that they take no turn in the
real participants' condition assignment, that their answers train no model, and a
pilot run started from the dashboard against the console listening on loopback."""

from __future__ import annotations

from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from app.bot import BotConfig, BotResult, run_bot
from db import Database
from db import live_loop as store
from tests.app.conftest import (
    ADMIN,
    ADMIN_HEADERS,
    create_session,
    create_study,
    wait_for,
)
from tests.conftest import LiveConsole

pytestmark = pytest.mark.fast


def _database(client: TestClient) -> Database:
    database: Database = client.app.state.plba.database  # type: ignore[attr-defined]
    return database


def _bot(client: TestClient, study_id: str, *, pilot: bool, answers: int) -> BotResult:
    config = BotConfig(
        base_url="http://testserver",
        admin_token=ADMIN,
        study_id=study_id,
        speed=40.0,
        max_queries=answers,
        poll_s=0.05,
        max_wall_s=300.0,
        seed=3,
        pilot=pilot,
    )
    result = run_bot(config, 0, client=client)
    assert result.errors == [] and result.answered == answers, result
    return result


def _joined_condition(client: TestClient, study_id: str, pid: str) -> str:
    """A new visitor of the study link (a fresh browser: no study cookie) consents."""
    client.cookies.clear()
    joined = client.post(f"/api/join/{study_id}/consent", json={"agree": True, "PROLIFIC_PID": pid})
    assert joined.status_code == 200, joined.text
    # A participant never sees their condition: the experimenter reads it.
    return _condition(client, joined.json()["session_id"])


def _condition(client: TestClient, session_id: str) -> str:
    response = client.get(f"/api/sessions/{session_id}", headers=ADMIN_HEADERS)
    return str(response.json()["condition"])


def test_pilot_flag_is_validated_and_only_the_admin_route_takes_it(client: TestClient) -> None:
    study_id = create_study(client)
    bad = client.post(
        "/api/sessions", json={"study_id": study_id, "pilot": "yes"}, headers=ADMIN_HEADERS
    )
    assert bad.status_code == 422
    assert [e["field"] for e in bad.json()["errors"]] == ["pilot"]
    # The study link has no way to ask for a pilot session.
    consent = client.post(f"/api/join/{study_id}/consent", json={"agree": True, "pilot": True})
    assert consent.status_code == 422
    assert [e["field"] for e in consent.json()["errors"]] == ["pilot"]
    _, participant = create_session(client, study_id)
    denied = client.post(
        "/api/sessions", json={"study_id": study_id, "pilot": True}, headers=participant
    )
    assert denied.status_code == 401
    # Nothing of the refused requests was written.
    database = _database(client)
    assert database.query("SELECT pilot FROM sessions") == [{"pilot": 0}]
    assert len(database.query("SELECT * FROM participants")) == 1


def test_pilot_sessions_take_no_turn_in_condition_assignment(client: TestClient) -> None:
    study_id = create_study(client, conditions=["plba", "fixed"])
    assert _joined_condition(client, study_id, "real1") == "plba"
    pilot_id, _ = create_session(client, study_id, participant_label="bot-0", pilot=True)
    assert _condition(client, pilot_id) == "plba", "pilots take the conditions in their own turn"
    assert _joined_condition(client, study_id, "real2") == "fixed"
    second_pilot, _ = create_session(client, study_id, participant_label="bot-1", pilot=True)
    assert _condition(client, second_pilot) == "fixed"
    real3, _ = create_session(client, study_id, participant_label="real3")
    assert _condition(client, real3) == "plba"

    overview = client.get(f"/api/admin/studies/{study_id}/overview", headers=ADMIN_HEADERS)
    flags = {s["participant_label"]: s["pilot"] for s in overview.json()["sessions"]}
    assert flags == {"real1": False, "bot-0": True, "real2": False, "bot-1": True, "real3": False}
    # A visitor whose label is a bot's gets a session of their own.
    client.cookies.clear()
    resumed = client.post(f"/api/join/{study_id}/resume", json={"PROLIFIC_PID": "bot-0"})
    assert resumed.status_code == 404


def test_pilot_answers_are_stored_but_train_no_model(client: TestClient) -> None:
    study_id = create_study(client, conditions=["linear"])
    database = _database(client)
    _bot(client, study_id, pilot=False, answers=2)
    versions = database.query("SELECT COUNT(*) AS n FROM model_versions")[0]["n"]
    assert versions > 0, "real answers train the study's model"

    _bot(client, study_id, pilot=True, answers=3)
    feedback = database.query(
        "SELECT s.pilot, COUNT(*) AS n FROM feedback f JOIN sessions s ON s.id = f.session_id "
        "GROUP BY s.pilot ORDER BY s.pilot"
    )
    assert [(r["pilot"], r["n"]) for r in feedback] == [(0, 2), (1, 3)]
    # finish() has joined the pilot's mission thread: any learning would have happened.
    assert database.query("SELECT COUNT(*) AS n FROM model_versions")[0]["n"] == versions
    rows = store.study_training_rows(database, study_id)
    assert len(rows) == 2
    pilot_sessions = {r["id"] for r in database.query("SELECT id FROM sessions WHERE pilot = 1")}
    assert not pilot_sessions & {r["session_id"] for r in rows}
    # The pilot was served the model real participants trained, not the prior.
    preds = database.query(
        "SELECT d.pred_height FROM decisions d JOIN sessions s ON s.id = d.session_id "
        "WHERE s.pilot = 1"
    )
    assert preds and any(r["pred_height"] != 20.0 for r in preds)

    # A refit from the database (as after a withdrawal) sees the real answers only.
    client.app.state.plba.manager.relearn(study_id)  # type: ignore[attr-defined]
    latest = database.query("SELECT kind, num_data FROM model_versions ORDER BY id DESC LIMIT 1")
    assert latest == [{"kind": "fit", "num_data": 2}]
    assert max(r["num_data"] for r in database.query("SELECT num_data FROM model_versions")) == 2


def test_a_pilot_run_from_the_dashboard_makes_pilot_sessions(console: LiveConsole) -> None:
    with httpx.Client(base_url=console.base_url, headers=ADMIN_HEADERS, timeout=60.0) as http:
        study = http.post(
            "/api/studies",
            json={
                "name": "pilot",
                "config": {
                    "conditions": ["linear", "fixed"],
                    "scene_types": ["city_block", "park"],
                    "query_threshold": 0.05,
                    "query_interval_s": 0.0,
                    "query_timeout_s": 60.0,
                    "mission_duration_s": 120.0,
                },
            },
        )
        assert study.status_code == 201, study.text
        study_id = study.json()["id"]
        started = http.post(
            f"/api/admin/studies/{study_id}/pilot",
            json={"sessions": 1, "speed": 40.0, "max_queries": 2},
        )
        assert started.status_code == 201, started.text

        def finished() -> dict[str, Any] | None:
            (run,) = http.get(f"/api/admin/studies/{study_id}/pilots").json()
            return run if run["running"] == 0 else None

        run = wait_for(finished, timeout_s=300.0, what="the pilot's bot to finish")
        assert run["errors"] == [] and run["answered"] == 2, run
        overview = http.get(f"/api/admin/studies/{study_id}/overview").json()
        assert [(s["participant_label"], s["pilot"]) for s in overview["sessions"]] == [
            ("bot-0", True)
        ]
        created = http.post("/api/sessions", json={"study_id": study_id})
        assert created.status_code == 201
        session = http.get(f"/api/sessions/{created.json()['session_id']}").json()
        assert session["condition"] == "linear", "the first real participant's turn is the first"

    database = Database(console.settings.db_path)
    try:
        assert database.query("SELECT COUNT(*) AS n FROM feedback")[0]["n"] == 2
        assert database.query("SELECT * FROM model_versions") == []
        assert store.study_training_rows(database, study_id) == []
    finally:
        database.close()
