"""The OpenAPI document tells the truth about errors and links the operations.

Each response below is a real one of the console, validated against the schema the
document gives for its operation and status (schemathesis does this for every route in
``test_schemathesis``; these are the quick, readable cases).
"""

from __future__ import annotations

from typing import Any

import httpx
import jsonschema_rs
import pytest
from fastapi.testclient import TestClient

from app.api.openapi import build_openapi
from tests.app.conftest import ADMIN_HEADERS, create_session, create_study

pytestmark = pytest.mark.fast


def _document(client: TestClient) -> dict[str, Any]:
    response = client.get("/openapi.json")
    assert response.status_code == 200
    document: dict[str, Any] = response.json()
    return document


def assert_documented(
    document: dict[str, Any], method: str, path: str, response: httpx.Response
) -> None:
    """``response`` has a status, body and headers the document gives ``method path``."""
    operation = document["paths"][path][method.lower()]
    status = str(response.status_code)
    assert status in operation["responses"], (method, path, status, sorted(operation["responses"]))
    documented = operation["responses"][status]
    schema = documented["content"]["application/json"]["schema"]
    validator = jsonschema_rs.validator_for({**schema, "components": document["components"]})
    body = response.json()
    assert validator.is_valid(body), (method, path, status, body, schema)
    for name, header in documented.get("headers", {}).items():
        if header.get("required"):
            assert name.lower() in response.headers, (method, path, status, name)


def test_a_422_is_documented_as_the_console_sends_it(client: TestClient) -> None:
    document = _document(client)
    assert "HTTPValidationError" not in document["components"]["schemas"]
    response = client.post(
        "/api/studies", json={"name": "", "config": {"speed": -1}}, headers=ADMIN_HEADERS
    )
    assert response.status_code == 422
    assert {e["field"] for e in response.json()["errors"]} == {"name", "config.speed"}
    assert_documented(document, "POST", "/api/studies", response)
    export = client.get("/api/studies/x/export?format=pdf", headers=ADMIN_HEADERS)
    assert export.status_code == 422
    assert_documented(document, "GET", "/api/studies/{study_id}/export", export)


def test_401_404_409_413_and_400_are_documented(client: TestClient) -> None:
    document = _document(client)
    study_id = create_study(client)
    session_id, participant = create_session(client, study_id)
    cases = [
        ("GET", "/api/studies", client.get("/api/studies")),
        (
            "GET",
            "/api/sessions/{session_id}",
            client.get(f"/api/sessions/{session_id}", headers={"Authorization": "Bearer nope"}),
        ),
        ("GET", "/api/studies/{study_id}", client.get("/api/studies/nope", headers=ADMIN_HEADERS)),
        (
            "GET",
            "/api/sessions/{session_id}/debrief",
            client.get("/api/sessions/nope/debrief", headers=ADMIN_HEADERS),
        ),
        (
            "POST",
            "/api/sessions/{session_id}/queries/{query_id}/answer",
            client.post(
                f"/api/sessions/{session_id}/queries/nope/answer",
                json={
                    "ratings": {"quality": 5, "progress": 4, "safety": 6},
                    "preferred": {
                        "inner": 10.0,
                        "height": 25.0,
                        "speed": 5.0,
                        "safety": 6.0,
                        "formation": 0.7,
                    },
                },
                headers=participant,
            ),
        ),
        (
            "POST",
            "/api/studies",
            client.post(
                "/api/studies",
                content=b'{"name": "' + b"x" * 70_000 + b'"}',
                headers={**ADMIN_HEADERS, "Content-Type": "application/json"},
            ),
        ),
        (
            "POST",
            "/api/studies",
            client.post(
                "/api/studies",
                content=b'{"name": "\xff"}',
                headers={**ADMIN_HEADERS, "Content-Type": "application/json"},
            ),
        ),
    ]
    statuses = [response.status_code for _, _, response in cases]
    assert statuses == [401, 401, 404, 404, 409, 413, 400]
    for method, path, response in cases:
        assert_documented(document, method, path, response)


def test_429_and_503_are_documented_with_retry_after(client: TestClient) -> None:
    document = _document(client)
    for path, statuses in (
        ("/api/join/{study_id}/consent", {"429", "503"}),
        ("/api/join/{study_id}/resume", {"429"}),
        ("/api/sessions/{session_id}/events", {"429"}),
        ("/api/sessions/{session_id}/start", {"503"}),
    ):
        operation = next(iter(document["paths"][path].values()))
        for status in statuses:
            assert operation["responses"][status]["headers"]["Retry-After"]["required"], path
    # Only consent and start can be refused for fullness: a GET never starts a mission.
    for path in ("/api/sessions/{session_id}", "/api/sessions/{session_id}/queries/pending"):
        assert "503" not in document["paths"][path]["get"]["responses"], path
    start = document["paths"]["/api/sessions/{session_id}/start"]["post"]["responses"]
    assert {"404", "409", "503"} <= set(start)
    consent = document["paths"]["/api/join/{study_id}/consent"]["post"]["responses"]["503"]
    assert consent["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/StudyFullProblem"
    }


def test_a_405_allows_every_method_of_the_path(client: TestClient) -> None:
    # /api/studies has a GET route and a POST route: the first one alone said "POST".
    response = client.request("OPTIONS", "/api/studies", headers=ADMIN_HEADERS)
    assert response.status_code == 405
    assert response.headers["allow"] == "GET, POST"
    assert response.json() == {"detail": "Method Not Allowed"}
    # A mounted app matches every method: it names its own.
    static = client.post("/static/join.js")
    assert (static.status_code, static.headers["allow"]) == (405, "GET, HEAD")


def test_links_lead_from_a_created_session_to_every_session_route(client: TestClient) -> None:
    document = _document(client)
    operation_ids = {
        f"{method.upper()} {path}": operation["operationId"]
        for path, item in document["paths"].items()
        for method, operation in item.items()
    }
    for source, status in (
        ("/api/sessions", "201"),
        ("/api/join/{study_id}/consent", "200"),
    ):
        links = document["paths"][source]["post"]["responses"][status]["links"]
        targets = {link["operationId"]: link["parameters"]["session_id"] for link in links.values()}
        for route in (
            "GET /api/sessions/{session_id}",
            "GET /api/sessions/{session_id}/queries/pending",
            "POST /api/sessions/{session_id}/queries/{query_id}/answer",
            "POST /api/sessions/{session_id}/events",
            "POST /api/sessions/{session_id}/finish",
            "GET /api/sessions/{session_id}/debrief",
        ):
            assert targets[operation_ids[route]] == "$response.body#/session_id", (source, route)
    studies = document["paths"]["/api/studies"]["post"]["responses"]["201"]["links"]
    assert studies["CreateSession"] == {
        "operationId": operation_ids["POST /api/sessions"],
        "requestBody": {"study_id": "$response.body#/id"},
    }


def test_every_documented_error_names_a_real_operation(client: TestClient) -> None:
    document = _document(client)
    del document["paths"]["/api/studies/{study_id}"]
    with pytest.raises(ValueError, match=r"GET /api/studies/\{study_id\}"):
        build_openapi(document)
