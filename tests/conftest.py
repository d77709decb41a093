"""What every test shares: the test lanes, waiting on a condition, and the live console.

Lanes. Every test module names its lane in a module-level ``pytestmark``:
``pytest.mark.fast`` (in-process, seconds: ``make test-fast`` runs these),
``pytest.mark.slow`` (servers, processes, whole missions, long fits) or
``pytest.mark.browser`` (Chromium through Playwright). One test of a fast module that
is slow says so itself (``@pytest.mark.slow``); its lane is then ``slow`` alone, so
``-m fast``, ``-m "not slow and not browser"`` and ``-m slow`` select what they say.
A module without a lane stops the run (:func:`module_lane`). ``make test`` runs all.

The live console. :func:`live_console` serves the real app under uvicorn in a thread,
on a loopback socket bound before the server starts; :class:`ConsoleProcess` runs
``python -m app`` as a process of its own (for tests that kill it or read its output).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi import FastAPI

from app.core.config import Settings
from app.main import create_app

# Sessions run in threads of the test's process unless a test asks for Ray itself
# (settings ``executor="ray"``); consoles started as processes inherit this too.
os.environ["PLBA_EXECUTOR"] = "inprocess"

ROOT = Path(__file__).resolve().parents[1]
ADMIN = "admin-token-for-tests-0123456789abcdef"
ADMIN_HEADERS = {"Authorization": f"Bearer {ADMIN}"}
pytest_plugins = ["pytester"]
LANES = ("fast", "slow", "browser")
"""The test lanes (markers registered in pyproject.toml)."""


# --- lanes -----------------------------------------------------------------------------


def module_lane(module: ModuleType) -> str:
    """The lane a test module names in its ``pytestmark``.

    Raises:
        pytest.UsageError: the module names no lane, or more than one.
    """
    marks = getattr(module, "pytestmark", [])
    marks = marks if isinstance(marks, list) else [marks]
    lanes = [m.name for m in marks if getattr(m, "name", None) in LANES]
    if len(lanes) != 1:
        raise pytest.UsageError(
            f"{module.__name__} must name one lane in a module-level pytestmark "
            f"(pytest.mark.fast, .slow or .browser); it names {lanes or 'none'}"
        )
    return lanes[0]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Give each test exactly one lane marker before ``-m`` selects: its own, or else its
    module's (a module's lane is taken off the module and put on each of its tests)."""
    modules: dict[pytest.Module, str] = {}
    problems: list[str] = []
    for item in items:
        module_node = item.getparent(pytest.Module)
        if module_node is None:
            continue
        if module_node not in modules:
            try:
                modules[module_node] = module_lane(module_node.obj)
            except pytest.UsageError as exc:
                modules[module_node] = ""
                problems.append(str(exc))
            module_node.own_markers[:] = [m for m in module_node.own_markers if m.name not in LANES]
        own = {
            mark.name
            for node in item.iter_parents()
            if node is not module_node and isinstance(node, pytest.Item | pytest.Class)
            for mark in node.own_markers
            if mark.name in LANES
        }
        if len(own) > 1:
            problems.append(f"{item.nodeid} names more than one lane: {sorted(own)}")
        elif not own and modules[module_node]:
            item.add_marker(modules[module_node])
    if problems:
        raise pytest.UsageError("\n".join(dict.fromkeys(problems)))


# --- waiting ---------------------------------------------------------------------------


def wait_for(
    predicate: Callable[[], Any],
    timeout_s: float = 120.0,
    what: str = "",
    *,
    pause: Callable[[float], object] = time.sleep,
) -> Any:
    """Poll until ``predicate`` returns something truthy, and return it (generous: CI
    machines are loaded); ``pause(seconds)`` between polls (a browser page's own wait,
    so that its events are delivered meanwhile)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        pause(0.05)
    raise AssertionError(f"timed out waiting for {what or predicate}")


# --- the console -----------------------------------------------------------------------


def settings_for(tmp_path: Path, port: int = 8123) -> Settings:
    """The console's settings for a test: a database in ``tmp_path``, on 127.0.0.1."""
    return Settings(db_path=tmp_path / "plba.sqlite", admin_token=ADMIN, seed_demo=False, port=port)


def free_port() -> int:
    """A loopback port that was free a moment ago (for a process of its own: a server in
    this process is given its bound socket instead, :func:`live_console`)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass(frozen=True)
class LiveConsole:
    """A console serving on loopback: its URL, admin token, app and settings."""

    base_url: str
    admin_token: str
    app: FastAPI
    settings: Settings

    @property
    def admin_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.admin_token}"}


@contextmanager
def live_console(
    tmp_path: Path, *, with_viewer: bool = False, log_level: str = "warning", **settings: Any
) -> Iterator[LiveConsole]:
    """The real console under uvicorn in a thread, on 127.0.0.1 and a port the OS picked
    (bound before the server starts, so nothing else can take it).

    Args:
        with_viewer: give each session its viser server.
        log_level: uvicorn's (``"info"`` logs each request on ``uvicorn.access``).
        settings: override :func:`settings_for`; ``port`` (where the console believes it
            listens: the pilots' bots call it) defaults to the port it serves on.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = int(sock.getsockname()[1])
    configured = settings_for(tmp_path, port=port).model_copy(update=settings)
    app = create_app(configured, with_viewer=with_viewer)
    server = uvicorn.Server(uvicorn.Config(app, log_level=log_level))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started or not thread.is_alive(), what="the console to listen")
        assert server.started, "the console did not start"
        yield LiveConsole(f"http://127.0.0.1:{port}", configured.admin_token or "", app, configured)
    finally:
        server.should_exit = True
        thread.join(120)
        sock.close()


@pytest.fixture
def console(tmp_path: Path) -> Iterator[LiveConsole]:
    """The console serving on loopback without viser servers (:func:`live_console`)."""
    with live_console(tmp_path) as live:
        yield live


class ConsoleProcess:
    """``python -m app`` on 127.0.0.1 and a free port, its output appended to ``log_path``.

    Args:
        db_path: its database file (``PLBA_DB_PATH``).
        admin_token: ``PLBA_ADMIN_TOKEN``; None leaves it unset (the console makes one).
    """

    def __init__(self, db_path: Path, log_path: Path, *, admin_token: str | None = ADMIN) -> None:
        self.base_url = f"http://127.0.0.1:{free_port()}"
        self.log_path = log_path
        self._env = {k: v for k, v in os.environ.items() if k != "PLBA_ADMIN_TOKEN"}
        self._env.update(
            PLBA_HOST="127.0.0.1",
            PLBA_PORT=self.base_url.rsplit(":", 1)[1],
            PLBA_DB_PATH=str(db_path),
        )
        if admin_token is not None:
            self._env["PLBA_ADMIN_TOKEN"] = admin_token
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 240.0) -> None:
        """Start it (again: on the same port and file) and wait until it is healthy."""
        with self.log_path.open("a") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "app", "--log-level", "warning"],
                cwd=ROOT,
                env=self._env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )

        def healthy() -> bool:
            assert self.process is not None and self.process.poll() is None, self.log()
            try:
                return httpx.get(f"{self.base_url}/api/health", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(healthy, timeout_s=timeout_s, what="the console to come up")

    def kill(self) -> None:
        """``kill -9``: no shutdown, no last write."""
        assert self.process is not None
        os.kill(self.process.pid, signal.SIGKILL)
        self.process.wait(60)

    def stop(self) -> None:
        """Ctrl-C (a clean shutdown), then ``kill -9`` if it takes over a minute."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(60)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(60)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def __enter__(self) -> ConsoleProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
