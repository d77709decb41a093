"""Smaller findings of the security review: the return URL's scheme, one completion code
however many finish requests arrive at once."""

from __future__ import annotations

import threading

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import ADMIN_HEADERS, create_session, create_study

pytestmark = pytest.mark.fast


@pytest.mark.parametrize(
    "url",
    [
        "javascript:alert(1)",
        "data:text/html,x",
        "ftp://example.org/x",
        "//evil.org",
        "x",
        # what the schema once allowed and the validator refused (schemathesis found the
        # first: urlsplit's "Invalid IPv6 URL")
        "https://a@\x1dL\n[N",
        "https://[::1/",
        "https://x.org/a b",
    ],
)
def test_return_url_must_be_http_or_https(client: TestClient, url: str) -> None:
    for method, path in (("post", "/api/studies"),):
        response = client.request(
            method,
            path,
            json={"name": "s", "config": {"prolific_return_url": url}},
            headers=ADMIN_HEADERS,
        )
        assert response.status_code == 422, response.text
        assert [e["field"] for e in response.json()["errors"]] == ["config.prolific_return_url"]
    study_id = create_study(client)
    edited = client.put(
        f"/api/admin/studies/{study_id}",
        json={"name": "s", "config": {"prolific_return_url": url}},
        headers=ADMIN_HEADERS,
    )
    assert edited.status_code == 422


def test_return_url_http_and_https_accepted(client: TestClient) -> None:
    for url in ("https://app.prolific.com/submissions/complete?cc={code}", "http://x.org/"):
        create_study(client, prolific_return_url=url)


def test_simultaneous_finishes_give_one_code(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, auth = create_session(client, study_id)
    start = client.post(f"/api/sessions/{session_id}/start", headers=auth)
    assert start.status_code == 200, start.text
    count = 8
    barrier = threading.Barrier(count)
    codes: list[str] = []
    guard = threading.Lock()

    def finish() -> None:
        barrier.wait()
        response = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
        assert response.status_code == 200, response.text
        with guard:
            codes.append(response.json()["completion_code"])

    threads = [threading.Thread(target=finish) for _ in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert len(codes) == count and len(set(codes)) == 1, codes
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    stored = database.query("SELECT completion_code FROM sessions WHERE id = ?", (session_id,))
    assert stored == [{"completion_code": codes[0]}]
    finished = database.query(
        "SELECT COUNT(*) AS n FROM events WHERE session_id = ? AND kind = 'session_finished'",
        (session_id,),
    )
    assert finished == [{"n": 1}]
