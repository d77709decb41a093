"""The real server as a subprocess, a real bot against it, and the exported data."""

from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
ADMIN = "admin-token-for-the-server-test-0123456789"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.slow
def test_server_bot_and_export(tmp_path: Path) -> None:
    port = _free_port()
    env = {
        **os.environ,
        "PLBA_HOST": "127.0.0.1",
        "PLBA_PORT": str(port),
        "PLBA_DB_PATH": str(tmp_path / "plba.sqlite"),
        "PLBA_ADMIN_TOKEN": ADMIN,
    }
    log = (tmp_path / "server.log").open("w")
    server = subprocess.Popen(
        [sys.executable, "-m", "app", "--log-level", "warning"],
        cwd=ROOT,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{base}/api/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert server.poll() is None, (tmp_path / "server.log").read_text()
            assert time.monotonic() < deadline, "server did not come up"
            time.sleep(0.3)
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
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
        log.close()
