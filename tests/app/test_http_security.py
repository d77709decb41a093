"""Tokens stay out of logs, headers and other hosts; watch links expire and can be revoked;
request bodies are limited before they are parsed; the admin token is strong and quiet."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from starlette.websockets import WebSocketDisconnect

from app.api.routes.admin import watch_key
from app.core.config import Settings
from app.main import create_app
from db import dashboard
from tests.app.conftest import ADMIN, ADMIN_HEADERS, create_session, create_study, settings_for
from tests.conftest import ConsoleProcess, live_console, wait_for

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[2]


# --- headers ---------------------------------------------------------------------------


def test_security_headers_fit_each_page(client: TestClient) -> None:
    study_id = create_study(client)
    _, auth = create_session(client, study_id)
    token = auth["Authorization"].removeprefix("Bearer ")
    for path in (f"/join/{study_id}", "/admin", f"/s/{token}", "/api/health", "/static/join.js"):
        response = client.get(path)
        assert response.headers["referrer-policy"] == "no-referrer", path
        assert response.headers["x-content-type-options"] == "nosniff", path
        csp = response.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in csp and "script-src 'self';" in csp, path
    view = client.get(f"/s/{token}/view/").headers["content-security-policy"]
    assert "frame-ancestors 'self'" in view and "'wasm-unsafe-eval'" in view
    assert "frame-ancestors 'none'" in client.get("/docs").headers["content-security-policy"]


def test_study_cookie_is_secure_behind_https(tmp_path: Path) -> None:
    for public_url, secure in (("https://study.example.org", True), (None, False)):
        settings = settings_for(tmp_path / str(secure)).model_copy(
            update={"public_url": public_url}
        )
        with TestClient(create_app(settings, with_viewer=False)) as client:
            study_id = create_study(client)
            joined = client.post(f"/api/join/{study_id}/consent", json={"agree": True})
            cookie = joined.headers["set-cookie"]
            assert ("secure" in cookie.lower()) is secure, cookie
            assert "httponly" in cookie.lower()


# --- watch links -----------------------------------------------------------------------


@pytest.mark.parametrize("key", ["%C3%A9", "%00", "s_1", "s_1.forged", "s_1.1.x", "a.b.c.d", "é"])
def test_every_malformed_watch_key_is_401(client: TestClient, key: str) -> None:
    response = client.get(f"/w/{key}/view/")
    assert response.status_code == 401, response.text
    assert "not valid" in response.text
    with pytest.raises(WebSocketDisconnect) as closed, client.websocket_connect(f"/w/{key}/view"):
        pass
    assert closed.value.code == 4401


def test_watch_links_expire_and_can_be_revoked(client: TestClient) -> None:
    study_id = create_study(client)
    session_id, _ = create_session(client, study_id)
    ttl = client.app.state.plba.settings.watch_link_ttl_s  # type: ignore[attr-defined]
    now = int(time.time())
    fresh = watch_key(ADMIN, session_id, now)
    # Valid key, session not running: the view is simply not there.
    assert client.get(f"/w/{fresh}/view/").status_code == 404
    expired = watch_key(ADMIN, session_id, now - int(ttl) - 1)
    assert client.get(f"/w/{expired}/view/").status_code == 401
    assert client.get(f"/w/{watch_key('x' * 40, session_id, now)}/view/").status_code == 401
    revoke = f"/api/admin/sessions/{session_id}/watch/revoke"
    assert client.post(revoke).status_code == 401
    assert (
        client.post("/api/admin/sessions/s_nope/watch/revoke", headers=ADMIN_HEADERS).status_code
        == 404
    )
    assert client.post(revoke, headers=ADMIN_HEADERS).status_code == 200
    assert client.get(f"/w/{fresh}/view/").status_code == 401, "revoked"
    # A link issued in the second of the revocation is revoked too: the next one is not.
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    revoked_at = dashboard.watch_links_revoked_at(database, session_id)
    assert revoked_at is not None
    wait_for(lambda: int(time.time()) > revoked_at, what="the second after the revocation")
    overview = client.get(f"/api/admin/studies/{study_id}/overview", headers=ADMIN_HEADERS)
    (row,) = overview.json()["sessions"]
    assert client.get(row["watch_url"]).status_code == 404, "a link issued after it works"
    events = client.app.state.plba.database.query(  # type: ignore[attr-defined]
        "SELECT kind FROM events WHERE session_id = ? AND kind = 'watch_links_revoked'",
        (session_id,),
    )
    assert len(events) == 1


# --- request bodies --------------------------------------------------------------------


def test_body_limit_refuses_large_bodies_before_parsing(client: TestClient) -> None:
    study_id = create_study(client)
    big = {"name": "x", "config": {"consent_text": "y" * 70_000}}
    response = client.post("/api/studies", json=big, headers=ADMIN_HEADERS)
    assert response.status_code == 413
    assert "65536 bytes" in response.json()["detail"]
    # A declared 500 MB is refused from the header alone, unauthenticated, nothing read.
    claimed = client.post(
        f"/api/join/{study_id}/consent",
        content=b"{}",
        headers={"content-type": "application/json", "content-length": str(500 * 2**20)},
    )
    assert claimed.status_code == 413

    def chunks() -> Iterator[bytes]:
        yield b'{"agree": true, "PROLIFIC_PID": "'
        for _ in range(200):
            yield b"a" * 1024
        yield b'"}'

    chunked = client.post(
        f"/api/join/{study_id}/consent",
        content=chunks(),
        headers={"content-type": "application/json"},
    )
    assert chunked.status_code == 413 and "limit" in chunked.json()["detail"]
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    assert database.query("SELECT id FROM participants") == []
    ok = client.post(f"/api/join/{study_id}/consent", json={"agree": True})
    assert ok.status_code == 200


# --- logs ------------------------------------------------------------------------------


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def test_access_log_never_records_tokens_or_watch_keys(tmp_path: Path) -> None:
    records = _Records()
    with live_console(tmp_path, log_level="info") as console:
        base = console.base_url
        logging.getLogger("uvicorn.access").addHandler(records)
        try:
            study = httpx.post(
                f"{base}/api/studies", json={"name": "s", "config": {}}, headers=ADMIN_HEADERS
            ).json()
            created = httpx.post(
                f"{base}/api/sessions", json={"study_id": study["id"]}, headers=ADMIN_HEADERS
            ).json()
            token = created["token"]
            key = watch_key(ADMIN, created["session_id"])
            for path in (f"/s/{token}/id", f"/s/{token}/view/", f"/w/{key}/view/", "/s/guess/id"):
                httpx.get(f"{base}{path}")
            wait_for(lambda: len(records.lines) >= 6, timeout_s=30, what="six access log lines")
        finally:
            logging.getLogger("uvicorn.access").removeHandler(records)
    text = "\n".join(records.lines)
    assert "/s/…/id" in text and "/w/…/view/" in text, text
    assert token not in text and key not in text and "guess" not in text, text


# --- the admin token -------------------------------------------------------------------


@pytest.mark.slow
def test_a_short_admin_token_is_refused_clearly(tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="at least 32 characters"):
        Settings(admin_token="short-token", db_path=tmp_path / "db.sqlite")
    env = {**os.environ, "PLBA_ADMIN_TOKEN": "too-short", "PLBA_DB_PATH": str(tmp_path / "x.db")}
    result = subprocess.run(
        [sys.executable, "-m", "app"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "PLBA_ADMIN_TOKEN must be at least 32 characters" in result.stderr
    assert "Traceback" not in result.stderr


def test_pilots_talk_to_the_console_on_loopback_not_the_public_url(tmp_path: Path) -> None:
    settings = settings_for(tmp_path).model_copy(
        update={"public_url": "https://public.example.org", "host": "0.0.0.0"}
    )
    assert settings.internal_url == f"http://127.0.0.1:{settings.port}"
    with TestClient(create_app(settings, with_viewer=False)) as client:
        study_id = create_study(client)
        started = client.post(
            f"/api/admin/studies/{study_id}/pilot",
            json={"sessions": 1, "max_queries": 0},
            headers=ADMIN_HEADERS,
        )
        assert started.status_code == 201
        runner = client.app.state.pilots  # type: ignore[attr-defined]
        assert runner._base_url == f"http://127.0.0.1:{settings.port}"


@pytest.mark.slow
def test_the_admin_token_is_printed_once_when_generated(tmp_path: Path) -> None:
    outputs = []
    for run in range(2):
        console = ConsoleProcess(
            tmp_path / "plba.sqlite", tmp_path / f"{run}.log", admin_token=None
        )
        with console:
            pass
        outputs.append(console.log())
    token = (tmp_path / "admin_token").read_text().strip()
    assert outputs[0].count(token) == 1, outputs[0]
    assert token not in outputs[1], outputs[1]
