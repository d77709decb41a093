"""Schemathesis over the running console, every check, every phase: the OpenAPI
document and the app agree (statuses, bodies, headers, content types, links), valid
input is accepted, invalid input refused, nothing is a 500.

The console runs for real (uvicorn on a loopback port, the SQLite file, the session
manager, a mission) without viser servers. Before the fuzzer starts, one participant's
mission runs until it asks its first question, so the fuzzer (following the links from
the study list) finds a live session with an open query to read, answer, finish and
withdraw. The fuzzer calls every route with the admin token: it starts missions only
through ``POST /api/sessions/{id}/start`` (no ``GET`` starts one); a pilot it starts
sends its bots to a port that is bound but not listening (the bots are tested in
``test_pilot``), so they fail at once instead of flying missions of whatever study the
fuzzer made up.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.app.conftest import ADMIN, ADMIN_HEADERS, FAST_STUDY, wait_for
from tests.conftest import live_console

pytestmark = pytest.mark.slow

MAX_EXAMPLES = 15
"""Test cases per operation and phase (the stateful phase: scenarios); about 40 s here."""
SEED = 20261216
"""Fixed, so a failure reproduces; run the command in the README without it to explore."""


def _bound_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    return sock


@pytest.fixture
def console(tmp_path: Path) -> Iterator[tuple[str, dict[str, str]]]:
    """The console's base URL (:func:`tests.conftest.live_console`) and the ids of its
    live session (:func:`_live_session`); its pilots' bots are sent to a port that is
    bound but not listening."""
    nowhere = _bound_socket()
    try:
        with live_console(tmp_path, port=int(nowhere.getsockname()[1])) as live:
            yield live.base_url, _live_session(live.base_url)
    finally:
        nowhere.close()


def _created(http: httpx.Client, path: str, body: dict[str, Any]) -> dict[str, Any]:
    response = http.post(path, json=body, headers=ADMIN_HEADERS)
    assert response.status_code == 201, response.text
    created: dict[str, Any] = response.json()
    return created


def _live_session(base_url: str) -> dict[str, str]:
    """A participant's mission, waiting for the answer to its first question (the swarm
    hovers meanwhile: no time out during the run); the ids of its study, session, token
    and query, and of another participant of the study (to withdraw)."""
    with httpx.Client(base_url=base_url, timeout=60.0) as http:
        config = {**FAST_STUDY, "query_timeout_s": 3600.0}
        study_id = _created(http, "/api/studies", {"name": "live", "config": config})["id"]
        session = _created(http, "/api/sessions", {"study_id": study_id})
        other = _created(http, "/api/sessions", {"study_id": study_id})
        participant = {"Authorization": f"Bearer {session['token']}"}
        path = f"/api/sessions/{session['session_id']}"
        assert http.post(f"{path}/start", headers=participant).status_code == 200

        def open_query() -> dict[str, Any] | None:
            response = http.get(f"{path}/queries/pending", headers=participant)
            return response.json() if response.status_code == 200 else None

        query = wait_for(open_query, what="the mission's first question")
        overview = http.get(f"/api/admin/studies/{study_id}/overview", headers=ADMIN_HEADERS)
    rows = {row["session_id"]: row for row in overview.json()["sessions"]}
    return {
        "study_id": study_id,
        "session_id": session["session_id"],
        "token": session["token"],
        "query_id": query["query_id"],
        "participant_id": rows[other["session_id"]]["participant_id"],
    }


def live_config(live: dict[str, str]) -> str:
    """A schemathesis configuration sending the operations that no link can reach with
    live data to the live session: its open query (only the participant's poll shows
    it), the other participant (only the dashboard shows them) and the browser cookie
    that resumes the session."""
    operations = {
        "POST /api/sessions/{session_id}/queries/{query_id}/answer": {
            "parameters": {"session_id": live["session_id"], "query_id": live["query_id"]}
        },
        "POST /api/admin/participants/{participant_id}/withdraw": {
            "parameters": {"participant_id": live["participant_id"]}
        },
        "POST /api/join/{study_id}/resume": {
            "parameters": {"study_id": live["study_id"]},
            "headers": {"Cookie": f"plba_{live['study_id']}={live['token']}"},
        },
    }
    sections = []
    for name, tables in operations.items():
        lines = ["[[operations]]", f"include-name = {json.dumps(name)}"]
        for table, values in tables.items():
            pairs = ", ".join(f"{json.dumps(k)} = {json.dumps(v)}" for k, v in values.items())
            lines.append(f"{table} = {{ {pairs} }}")
        sections.append("\n".join(lines))
    return "\n\n".join(sections) + "\n"


def run_schemathesis(
    base_url: str, live: dict[str, str], out: Path
) -> tuple[subprocess.CompletedProcess[str], Any]:
    """``schemathesis run`` with every check against ``base_url``; its output and its
    JSON report."""
    config = out / "schemathesis.toml"
    config.write_text(live_config(live))
    report = out / "schemathesis.json"
    command = [
        sys.executable,
        "-m",
        "schemathesis.cli",
        "--config-file",
        str(config),
        "run",
        f"{base_url}/openapi.json",
        "--checks",
        "all",
        "--header",
        f"Authorization: Bearer {ADMIN}",
        "--max-examples",
        str(MAX_EXAMPLES),
        "--seed",
        str(SEED),
        "--workers",
        "1",
        "--generation-database",
        "none",
        "--no-color",
        "--report",
        "json",
        "--report-json-path",
        str(report),
    ]
    result = subprocess.run(
        command, cwd=out, capture_output=True, text=True, timeout=600, check=False
    )
    return result, json.loads(report.read_text()) if report.exists() else None


def test_schemathesis_finds_nothing_with_every_check(
    console: tuple[str, dict[str, str]], tmp_path: Path
) -> None:
    result, report = run_schemathesis(*console, tmp_path)
    output = result.stdout[-20000:] + result.stderr[-5000:]
    assert report is not None, output
    assert report["failures"] == [] and report["errors"] == [], output
    assert result.returncode == 0, output
    assert report["complete"], output
    phases = {name: phase["status"] for name, phase in report["phases"].items()}
    # No operation has examples; every other phase ran and passed.
    assert phases == {
        "examples": "skip",
        "coverage": "success",
        "fuzzing": "success",
        "stateful": "success",
    }, output
    assert report["operations"]["tested"] == report["operations"]["total"], output
