"""``docker stop`` on the real console: ``python -m app`` with its sessions in Ray actors
(``PLBA_EXECUTOR=ray``, a local Ray the console starts) gets SIGTERM while its
participants' missions run, and exits by itself, its sessions paused and persisted in
the database (still resumable, their open question withdrawn, their mission state saved)
and the Ray it started stopped with it."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import ADMIN, ADMIN_HEADERS, ROOT, free_port, wait_for

pytestmark = pytest.mark.slow

START_TIMEOUT_S = 300.0
"""Longest wait for the console (torch, Ray's head) to come up, or a mission to run."""
EXIT_TIMEOUT_S = 180.0
"""Longest wait for the console to exit after SIGTERM: the test's bound, generous for a
loaded machine (docker-compose.yml's ``stop_grace_period`` is the deployment's)."""
GONE_TIMEOUT_S = 60.0
"""Longest wait, once the console has exited, for the last of its Ray's processes to go."""
POLL_S = 0.5
SESSIONS = 2
STUDY: dict[str, Any] = {
    "scene_types": ["city_block", "park"],
    "speed": 1.0,
    "mission_duration_s": 1800.0,  # still flying when the signal comes
    "query_threshold": 0.01,
    "query_interval_s": 0.0,
    "query_budget": 50,
    "query_timeout_s": 900.0,  # a question stays open until the signal comes
}


def _poll(seconds: float) -> None:
    time.sleep(max(seconds, POLL_S))


# --- processes -------------------------------------------------------------------------


@dataclass(frozen=True)
class Proc:
    """A process as /proc shows it: ``start`` (its start time in clock ticks since boot)
    tells it from a later process given the same pid."""

    pid: int
    ppid: int
    start: int
    state: str
    cmdline: str


def _processes() -> dict[int, Proc]:
    table: dict[int, Proc] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # it ended meanwhile
            continue
        pid = int(entry.name)
        table[pid] = Proc(pid, int(fields[1]), int(fields[19]), fields[0], cmdline.strip())
    return table


def _descendants(root: int) -> dict[int, Proc]:
    """Every live process under ``root`` (Ray's GCS, raylet, agents and session workers
    under the console)."""
    table = _processes()
    found: dict[int, Proc] = {}
    parents = [root]
    while parents:
        parent = parents.pop()
        for proc in table.values():
            if proc.ppid == parent and proc.pid not in found and proc.state != "Z":
                found[proc.pid] = proc
                parents.append(proc.pid)
    return found


def _still_alive(recorded: dict[int, Proc]) -> list[Proc]:
    """The processes of ``recorded`` that still run (the same pid and start; no zombie)."""
    table = _processes()
    return [
        now
        for pid, then in recorded.items()
        if (now := table.get(pid)) is not None and now.start == then.start and now.state != "Z"
    ]


def _naming(path: Path) -> dict[int, Proc]:
    """Live processes whose command line names ``path`` (a Ray's temp dir: its GCS,
    raylet and monitors name it, whoever their parent is now)."""
    return {pid: p for pid, p in _processes().items() if str(path) in p.cmdline and p.state != "Z"}


@pytest.fixture
def ray_tmpdir() -> Iterator[Path]:
    """``RAY_TMPDIR`` of the console's Ray: its own, and short (Ray's unix sockets live
    under it). Any process still naming it at the end is ended by its pid."""
    path = Path(tempfile.mkdtemp(prefix="plba-ray-"))
    try:
        yield path
    finally:
        for proc in _naming(path).values():
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
        shutil.rmtree(path, ignore_errors=True)


# --- the console -----------------------------------------------------------------------


class Console:
    """``python -m app`` on 127.0.0.1 and a free port, with the Ray executor (a local Ray
    in ``ray_tmpdir``) and no 3D views, its output in ``tmp_path / "console.log"``."""

    def __init__(self, tmp_path: Path, ray_tmpdir: Path) -> None:
        port = free_port()
        self.base_url = f"http://127.0.0.1:{port}"
        self.db_path = tmp_path / "plba.sqlite"
        self.log_path = tmp_path / "console.log"
        env = {
            k: v
            for k, v in os.environ.items()
            if not k.startswith(("PLBA_", "RAY_")) and k != "TMPDIR"
        }
        env.update(
            PLBA_EXECUTOR="ray",
            PLBA_HOST="127.0.0.1",
            PLBA_PORT=str(port),
            PLBA_DB_PATH=str(self.db_path),
            PLBA_ADMIN_TOKEN=ADMIN,
            PLBA_VIEWER="false",
            RAY_TMPDIR=str(ray_tmpdir),
        )
        with self.log_path.open("w") as log:
            self.process = subprocess.Popen(
                # info: uvicorn's shutdown steps and the sessions paused are logged
                [sys.executable, "-m", "app", "--log-level", "info"],
                cwd=ROOT,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def healthy(self) -> bool:
        assert self.process.poll() is None, f"the console exited at start:\n{self.log()}"
        try:
            return httpx.get(f"{self.base_url}/api/health", timeout=5).status_code == 200
        except httpx.HTTPError:
            return False

    def kill(self) -> None:
        """``kill -9`` by its pid, if it still runs (a failed test)."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(60)


def _join_and_start(client: httpx.Client, study_id: str, label: str) -> tuple[str, dict[str, str]]:
    """As a participant's page does: agree on the study link, then start the mission."""
    joined = client.post(
        f"/api/join/{study_id}/consent", json={"PROLIFIC_PID": label, "agree": True}
    )
    assert joined.status_code == 200, joined.text
    client.cookies.clear()  # the next participant joins from another browser
    session_id, token = joined.json()["session_id"], joined.json()["token"]
    headers = {"Authorization": f"Bearer {token}"}
    started = client.post(f"/api/sessions/{session_id}/start", headers=headers)
    assert started.status_code == 200, started.text
    return session_id, headers


def _flying(client: httpx.Client, session_id: str, headers: dict[str, str]) -> bool:
    status = client.get(f"/api/sessions/{session_id}", headers=headers)
    assert status.status_code == 200, status.text
    body = status.json()
    return bool(body["state"] == "running" and body["mission_running"] and body["sim_time_s"] > 2)


def _pending(client: httpx.Client, session_id: str, headers: dict[str, str]) -> Any:
    response = client.get(f"/api/sessions/{session_id}/queries/pending", headers=headers)
    return response.json() if response.status_code == 200 else None


def _stored(db_path: Path, sessions: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The sessions' rows with their saved mission state, and their events, as the
    database holds them once the console has gone."""
    marks = ",".join("?" * len(sessions))
    with sqlite3.connect(db_path) as db:
        db.row_factory = sqlite3.Row
        rows = {
            r["id"]: dict(r)
            for r in db.execute(
                "SELECT s.id, s.state, s.completion_code, m.decisions, m.sim_time_s AS saved_s "
                f"FROM sessions s LEFT JOIN mission_states m ON m.session_id = s.id "
                f"WHERE s.id IN ({marks})",
                sessions,
            )
        }
        events: dict[str, Any] = {sid: [] for sid in sessions}
        for e in db.execute(
            f"SELECT session_id, kind, payload FROM events WHERE session_id IN ({marks}) "
            "ORDER BY id",
            sessions,
        ):
            events[e["session_id"]].append((e["kind"], json.loads(e["payload"])))
        queries = {
            q["id"]: q["state"]
            for q in db.execute(
                f"SELECT id, state FROM queries WHERE session_id IN ({marks})", sessions
            )
        }
    return rows, {"events": events, "queries": queries}


def test_sigterm_pauses_and_persists_the_sessions_and_stops_ray(
    tmp_path: Path, ray_tmpdir: Path
) -> None:
    console = Console(tmp_path, ray_tmpdir)
    try:
        wait_for(console.healthy, START_TIMEOUT_S, "the console to come up", pause=_poll)
        with httpx.Client(base_url=console.base_url, timeout=120) as client:
            study = client.post(
                "/api/studies", json={"name": "sigterm", "config": STUDY}, headers=ADMIN_HEADERS
            )
            assert study.status_code == 201, study.text
            sessions = dict(
                _join_and_start(client, study.json()["id"], f"P{n}") for n in range(SESSIONS)
            )
            for session_id, headers in sessions.items():
                wait_for(
                    functools.partial(_flying, client, session_id, headers),
                    START_TIMEOUT_S,
                    f"session {session_id}'s mission to run",
                    pause=_poll,
                )
            asking, asking_headers = next(iter(sessions.items()))
            question = wait_for(
                lambda: _pending(client, asking, asking_headers),
                START_TIMEOUT_S,
                "a question",
                pause=_poll,
            )
        ray_processes = _descendants(console.process.pid)
        commands = " ".join(p.cmdline for p in ray_processes.values())
        assert "raylet" in commands and "gcs_server" in commands, commands
        assert _naming(ray_tmpdir), "Ray's processes name its temp dir"

        sent = time.monotonic()
        console.process.send_signal(signal.SIGTERM)
        try:
            code = console.process.wait(EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(
                f"the console did not exit {EXIT_TIMEOUT_S} s after SIGTERM:\n{console.log()}"
            )
        print(f"\nSIGTERM to exit: {time.monotonic() - sent:.1f} s (exit code {code})")
        log = console.log()
        # uvicorn shuts down gracefully, then raises the signal it caught again
        assert code in (0, -signal.SIGTERM), f"exit code {code}:\n{log}"
        for step in (
            "Shutting down",
            "Waiting for application shutdown.",
            "Application shutdown complete.",
        ):
            assert step in log, f"uvicorn's {step!r} is missing:\n{log}"
        assert "Traceback" not in log and "missions still running" not in log, log
        # Ray is stopped with the console: none of its processes is left, whoever
        # their parent is now
        wait_for(
            lambda: not _still_alive(ray_processes) and not _naming(ray_tmpdir),
            GONE_TIMEOUT_S,
            "the console's Ray to stop",
            pause=_poll,
        )
    finally:
        console.kill()

    rows, stored = _stored(console.db_path, list(sessions))
    assert set(rows) == set(sessions)
    for session_id, row in rows.items():
        # paused: still running (its page resumes it), no completion code, its state saved
        assert row["state"] == "running" and row["completion_code"] is None, row
        assert row["decisions"] > 0 and row["saved_s"] > 0, row
        kinds = stored["events"][session_id]
        paused = [payload for kind, payload in kinds if kind == "session_paused"]
        assert [p["why"] for p in paused] == ["shutdown"], kinds
        assert paused[0]["sim_time_s"] > 0, paused
    # the question open at the signal is withdrawn (asked again when the mission resumes)
    assert stored["queries"][question["query_id"]] == "withdrawn", stored["queries"]
    assert "pending" not in stored["queries"].values(), stored["queries"]
