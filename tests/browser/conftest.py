"""Browser tests: the real console in a thread on a loopback port
(:func:`tests.conftest.live_console`), driven by Playwright through Debian's Chromium
(``/usr/bin/chromium``)."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest

from app.viewer.bench import CHROMIUM, CHROMIUM_ARGS
from tests.conftest import LiveConsole, live_console, wait_for

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts" / "browser"

ASKING_STUDY = {
    "scene_types": ["city_block", "park"],
    "query_threshold": 0.05,
    "query_interval_s": 0.0,
    "query_timeout_s": 600.0,
    "speed": 5.0,
}
"""A study that asks its first question within seconds and waits long for the answer."""


@pytest.fixture
def console(tmp_path: Path) -> Iterator[LiveConsole]:
    """The console with its viser servers (:func:`tests.conftest.live_console`)."""
    with live_console(tmp_path, with_viewer=True) as live:
        yield live


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists() or shutil.which("chromium") is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing: .ci/run installs Debian's chromium")
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        instance = playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        try:
            yield instance
        finally:
            instance.close()


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS


_CSP_RECORDER = """
document.addEventListener("securitypolicyviolation", (e) => {
  (window.__cspViolations = window.__cspViolations || []).push(
    `${e.violatedDirective} blocked ${e.blockedURI || "inline"} in ${location.pathname}`);
});
"""


def record_csp_violations(page: Any) -> None:
    """Make every frame of ``page`` remember what the Content-Security-Policy blocked."""
    page.add_init_script(_CSP_RECORDER)


def csp_violations(page: Any) -> list[str]:
    """What the Content-Security-Policy blocked so far, in any frame of ``page``."""
    found: list[str] = []
    for frame in page.frames:
        try:
            found += frame.evaluate("window.__cspViolations || []")
        except Exception:  # a frame navigating away
            continue
    return found


def record_viser_messages(page: Any) -> list[dict[str, Any]]:
    """Remember every viser message the 3D views of ``page`` send from now on (decoded;
    Playwright delivers them while it waits: :func:`wait_until`)."""
    sent: list[dict[str, Any]] = []

    def on_frame(payload: str | bytes) -> None:
        if isinstance(payload, bytes):
            with contextlib.suppress(msgspec.DecodeError):
                message = msgspec.msgpack.decode(payload)
                if isinstance(message, dict):
                    sent.append(message)

    page.on("websocket", lambda socket: socket.on("framesent", on_frame))
    return sent


def wait_until(page: Any, predicate: Callable[[], Any], timeout_ms: float, what: str) -> Any:
    """Let ``page`` run (its events delivered) until ``predicate`` returns something truthy."""
    return wait_for(
        predicate, timeout_ms / 1000, what, pause=lambda s: page.wait_for_timeout(s * 1000)
    )


def sent_gui_values(sent: list[dict[str, Any]]) -> list[object]:
    """The values of the GUI updates among ``sent`` (:func:`record_viser_messages`)."""
    return [
        m["updates"].get("value")
        for m in sent
        if m.get("type") == "GuiUpdateMessage" and isinstance(m.get("updates"), dict)
    ]
