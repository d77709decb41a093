"""What a participant sees in Chromium when the study is full (and that it lets them in
by itself once there is room), and when their mission fails (issue #11)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import httpx
import pytest

from sim.mission import Mission
from tests.conftest import ADMIN_HEADERS, live_console

pytestmark = pytest.mark.browser

WAIT_MS = 120_000
LONG = {"mission_duration_s": 3600.0, "speed": 1.0, "query_budget": 0}


def _study(base: str, **config: Any) -> str:
    response = httpx.post(
        f"{base}/api/studies", json={"name": "limits", "config": config}, headers=ADMIN_HEADERS
    )
    assert response.status_code == 201, response.text
    return str(response.json()["id"])


def _started_session(base: str, study_id: str) -> tuple[str, dict[str, str]]:
    created = httpx.post(f"{base}/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS)
    body = created.json()
    auth = {"Authorization": f"Bearer {body['token']}"}
    started = httpx.post(f"{base}/api/sessions/{body['session_id']}/start", headers=auth)
    assert started.status_code == 200, started.text
    return str(body["session_id"]), auth


def test_a_full_study_says_so_and_lets_the_visitor_in_once_there_is_room(
    tmp_path: Path, browser: Any
) -> None:
    with live_console(tmp_path, max_running_sessions=1) as live:
        base = live.base_url
        study_id = _study(base, **LONG)
        running, auth = _started_session(base, study_id)
        page = browser.new_page()
        try:
            page.goto(f"{base}/join/{study_id}")
            page.get_by_label("I have read the information above").check(timeout=WAIT_MS)
            page.get_by_role("button", name="I agree, continue").click()
            page.get_by_role("heading", name="The study is full right now").wait_for(
                timeout=WAIT_MS
            )
            assert page.locator("#full-seconds").inner_text() != ""
            # A place frees up: the page agrees again by itself and goes on.
            httpx.post(f"{base}/api/sessions/{running}/finish", headers=auth, timeout=60)
            page.get_by_role("heading", name="How it works").wait_for(timeout=WAIT_MS)
        finally:
            page.close()


def test_a_failed_mission_shows_what_happened_and_gives_a_code(
    tmp_path: Path, browser: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self: Mission) -> None:
        raise RuntimeError("the simulator broke")

    monkeypatch.setattr(Mission, "step", broken)
    with live_console(tmp_path) as live:
        base = live.base_url
        study_id = _study(base)
        created = httpx.post(
            f"{base}/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS
        ).json()
        page = browser.new_page()
        try:
            page.goto(f"{base}/s/{created['token']}")
            page.get_by_role("heading", name="The session stopped early").first.wait_for(
                timeout=WAIT_MS
            )
            page.get_by_role("button", name="Finish and get my code").click()
            code = page.locator("#code")
            code.wait_for(state="visible", timeout=WAIT_MS)
            assert re.fullmatch(r"[A-Z2-9]{10}", code.inner_text())
        finally:
            page.close()
        session = httpx.get(
            f"{base}/api/sessions/{created['session_id']}", headers=ADMIN_HEADERS
        ).json()
        assert session["state"] == "aborted"
