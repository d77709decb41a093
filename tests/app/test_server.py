"""The real server as a subprocess, a real bot against it, and the exported data."""

from __future__ import annotations

import io
import json
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import pytest

from tests.conftest import ConsoleProcess

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
ADMIN = "admin-token-for-the-server-test-0123456789"


def test_server_bot_and_export(tmp_path: Path) -> None:
    with ConsoleProcess(
        tmp_path / "plba.sqlite", tmp_path / "server.log", admin_token=ADMIN
    ) as server:
        base = server.base_url
        _idle_connection_stays_open(base)
        admin = {"Authorization": f"Bearer {ADMIN}"}
        study = httpx.post(
            f"{base}/api/studies",
            json={
                "name": "server test",
                "config": {
                    "scene_types": ["city_block", "park"],
                    "query_threshold": 0.05,
                    "query_interval_s": 0.0,
                    "mission_duration_s": 120.0,
                },
            },
            headers=admin,
        ).json()
        bot = subprocess.run(
            [
                sys.executable,
                "-m",
                "app.bot",
                "--base-url",
                base,
                "--admin-token",
                ADMIN,
                "--study-id",
                study["id"],
                "--sessions",
                "1",
                "--speed",
                "50",
                "--max-queries",
                "2",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert bot.returncode == 0, bot.stderr
        summary = json.loads(bot.stdout.strip().splitlines()[-1])
        assert summary["errors"] == 0 and summary["sessions"] == 1
        assert summary["answered"] == 2
        export = httpx.get(
            f"{base}/api/studies/{study['id']}/export?format=csv", headers=admin, timeout=60
        )
        assert export.status_code == 200
        archive = zipfile.ZipFile(io.BytesIO(export.content))
        feedback = archive.read("feedback.csv").decode().splitlines()
        assert len(feedback) == 3, "two feedback rows under the header"
        codebook = json.loads(archive.read("codebook.json"))["tables"]
        for name in archive.namelist():
            if name.endswith(".csv"):
                header = archive.read(name).decode().splitlines()[0].split(",")
                assert set(header) == set(codebook[name.removesuffix(".csv")]), name


def _idle_connection_stays_open(base_url: str) -> None:
    """A keep-alive connection idle for longer than an HTTP client's own expiry (httpx's
    5 s) still answers: the client, not the console, closes it, so no request is sent
    on a connection the console is closing (app.__main__.KEEP_ALIVE_S)."""
    host, port = base_url.removeprefix("http://").split(":")
    request = f"GET /api/health HTTP/1.1\r\nHost: {host}\r\n\r\n".encode()
    with socket.create_connection((host, int(port)), timeout=30) as sock:
        sock.sendall(request)
        assert _response(sock).startswith(b"HTTP/1.1 200")
        time.sleep(6.5)
        sock.sendall(request)
        reply = _response(sock)
        assert reply.startswith(b"HTTP/1.1 200"), reply[:200]


def _response(sock: socket.socket) -> bytes:
    """One whole HTTP response off ``sock``: its head, then its body to Content-Length.
    The console may send the two in separate segments (one ``recv`` got the head alone
    on a loaded machine, and the next read the body as if it were the second reply)."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        assert chunk, f"the connection closed after {data[:200]!r}"
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    length = next(
        int(line.split(b":", 1)[1])
        for line in head.split(b"\r\n")[1:]
        if line.lower().startswith(b"content-length:")
    )
    while len(body) < length:
        chunk = sock.recv(65536)
        assert chunk, f"the connection closed inside the body of {head[:200]!r}"
        body += chunk
    assert len(body) == length, "more than one response came back"
    return head + b"\r\n\r\n" + body
