"""A console without 3D views (``PLBA_VIEWER=false``) in Chromium: the participant's page
shows a note in the view's place and the questions in the panel, and an answer given
there is stored."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.conftest import (
    ASKING_STUDY,
    LiveConsole,
    csp_violations,
    record_csp_violations,
)
from tests.conftest import live_console

pytestmark = pytest.mark.browser

WAIT_MS = 180_000


@pytest.fixture
def headless_console(tmp_path: Path) -> Iterator[LiveConsole]:
    with live_console(tmp_path, with_viewer=True, viewer=False) as live:
        yield live


def test_the_page_without_a_view_asks_in_its_panel(
    headless_console: LiveConsole, browser: Any, artifacts: Path
) -> None:
    console = headless_console
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "no view", "config": ASKING_STUDY},
        headers=console.admin_headers,
    ).json()
    created = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study["id"]},
        headers=console.admin_headers,
    ).json()
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    record_csp_violations(page)
    try:
        page.goto(created["participant_url"])
        page.locator("#no-view").wait_for(state="visible", timeout=WAIT_MS)
        assert page.locator("#view").is_hidden()
        assert page.locator("#view").get_attribute("src") in (None, "")
        page.locator("#panel").wait_for(state="visible", timeout=WAIT_MS)
        page.screenshot(path=str(artifacts / "no-view-01-question.png"))
        page.get_by_role("button", name="Submit").click()
        page.locator("#panel").wait_for(state="hidden", timeout=WAIT_MS)
        database = console.app.state.plba.database
        feedback = database.query(
            "SELECT id FROM feedback WHERE session_id = ?", (created["session_id"],)
        )
        assert len(feedback) == 1
        assert console.app.state.plba.manager.live.viewer(created["session_id"]) is None
        assert csp_violations(page) == []
    finally:
        page.close()
