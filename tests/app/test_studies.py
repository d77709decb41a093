"""Studies and sessions created by the experimenter; bad input names its field."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import (
    ADMIN_HEADERS,
    VALID_ANSWER,
    create_study,
    started_session,
    wait_pending,
)

pytestmark = pytest.mark.fast


def test_create_and_list_studies(client: TestClient) -> None:
    study_id = create_study(client, query_budget=3)
    listed = client.get("/api/studies", headers=ADMIN_HEADERS).json()
    assert [s["id"] for s in listed] == [study_id]
    assert listed[0]["config"]["query_budget"] == 3


def test_study_config_bad_input_is_422_naming_the_field(client: TestClient) -> None:
    cases = [
        ({"name": "x", "config": {"num_drones": 0}}, "config.num_drones"),
        ({"name": "x", "config": {"query_threshold": "high"}}, "config.query_threshold"),
        ({"name": "x", "colour": "red"}, "colour"),
        ({"name": ""}, "name"),
        ({"name": "x", "config": {"scene_types": ["moon"]}}, "config.scene_types.0"),
    ]
    for body, field in cases:
        response = client.post("/api/studies", json=body, headers=ADMIN_HEADERS)
        assert response.status_code == 422, body
        assert field in [e["field"] for e in response.json()["errors"]], response.json()
    assert client.get("/api/studies", headers=ADMIN_HEADERS).json() == []


def test_session_for_unknown_study_is_404_and_writes_nothing(client: TestClient) -> None:
    response = client.post("/api/sessions", json={"study_id": "st_nope"}, headers=ADMIN_HEADERS)
    assert response.status_code == 404
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    assert database.query("SELECT * FROM sessions") == []
    assert database.query("SELECT * FROM participants") == []


def test_session_create_rejects_unknown_fields(client: TestClient) -> None:
    study_id = create_study(client)
    response = client.post(
        "/api/sessions", json={"study_id": study_id, "admin": True}, headers=ADMIN_HEADERS
    )
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "admin"


def test_conditions_are_assigned_in_turn(client: TestClient) -> None:
    study_id = create_study(client, conditions=["plba", "fixed"])
    conditions = []
    for _ in range(4):
        body = client.post(
            "/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS
        ).json()
        session = client.get(f"/api/sessions/{body['session_id']}", headers=ADMIN_HEADERS)
        conditions.append(session.json()["condition"])
    assert conditions == ["plba", "fixed", "plba", "fixed"]


def test_export_format_must_be_csv_or_jsonl(client: TestClient) -> None:
    study_id = create_study(client)
    response = client.get(f"/api/studies/{study_id}/export?format=xml", headers=ADMIN_HEADERS)
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "query.format"
    assert client.get("/api/studies/st_nope/export", headers=ADMIN_HEADERS).status_code == 404


def test_the_export_keeps_the_formation_code_and_names_the_picture(client: TestClient) -> None:
    """A formation picked by its picture is stored as the prototype's code (what the
    model learns); the export adds the prototype's name beside it."""
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    query = wait_pending(client, session_id, auth)
    wedge = {**VALID_ANSWER, "preferred": {**VALID_ANSWER["preferred"], "formation": 0.5}}
    answered = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer", json=wedge, headers=auth
    )
    assert answered.status_code == 201, answered.text
    response = client.get(f"/api/studies/{study_id}/export?format=csv", headers=ADMIN_HEADERS)
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    rows = list(csv.DictReader(io.StringIO(archive.read("feedback.csv").decode())))
    assert [(float(r["pref_formation"]), r["pref_formation_name"]) for r in rows] == [
        (0.5, "wedge")
    ]
    codebook = json.loads(archive.read("codebook.json"))
    assert "pref_formation_name" in codebook["tables"]["feedback"]


def test_the_codebook_names_every_entry_of_the_lists_the_console_stores(
    client: TestClient,
) -> None:
    """The ``features`` and ``descriptors`` a running session stores have exactly as many
    entries as the codebook names, in both tables that keep them."""
    study_id = create_study(client)
    session_id, auth = started_session(client, study_id)
    wait_pending(client, session_id, auth)
    response = client.get(f"/api/studies/{study_id}/export?format=jsonl", headers=ADMIN_HEADERS)
    assert response.status_code == 200
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    tables = json.loads(archive.read("codebook.json"))["tables"]
    for table in ("decisions", "queries"):
        rows = [json.loads(line) for line in archive.read(f"{table}.jsonl").splitlines()]
        assert rows, table
        for column in ("features", "descriptors"):
            names = [e["name"] for e in tables[table][column]["elements"]]
            assert len(set(names)) == len(names)
            assert {len(json.loads(r[column])) for r in rows} == {len(names)}, (table, column)
    features = [e["name"] for e in tables["decisions"]["features"]["elements"]]
    assert features[-1] == "free_region_area_m2"
    demo = client.get(
        f"/api/studies/{study_id}/export?format=csv&include_demo=true", headers=ADMIN_HEADERS
    )
    assert demo.status_code == 200
    codebook = json.loads(zipfile.ZipFile(io.BytesIO(demo.content)).read("codebook.json"))
    assert codebook["include_demo"] is True
