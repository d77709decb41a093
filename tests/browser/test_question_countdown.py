"""Timing for a person (issue #21, item 4) in Chromium: no question before the page's 3D
view has drawn the scene (the page says so with ``view_shown``), and the question panel
counts down the time left to answer. Screenshots at 1440x900 and 390x844."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.conftest import ASKING_STUDY, LiveConsole

pytestmark = pytest.mark.browser

WAIT_MS = 180_000
SIZES = {"wide": {"width": 1440, "height": 900}, "narrow": {"width": 390, "height": 844}}


def _session(console: LiveConsole) -> dict[str, Any]:
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "countdown", "config": {**ASKING_STUDY, "first_query_after_s": 1.0}},
        headers=console.admin_headers,
    ).json()
    created: dict[str, Any] = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study["id"]},
        headers=console.admin_headers,
    ).json()
    return created


@pytest.mark.parametrize("size", ["wide", "narrow"])
def test_the_first_question_waits_for_the_view_and_counts_down(
    console: LiveConsole, browser: Any, artifacts: Path, size: str
) -> None:
    created = _session(console)
    page = browser.new_page(viewport=SIZES[size])
    try:
        page.goto(f"{console.base_url}/s/{created['token']}")
        countdown = page.locator("#panel-countdown")
        countdown.get_by_text(re.compile(r"^\d+ s left to answer$")).wait_for(timeout=WAIT_MS)
        first = int(countdown.inner_text().split()[0])
        assert 0 < first <= ASKING_STUDY["query_timeout_s"]
        page.wait_for_timeout(2_200)  # the page's CSP allows no string evaluation
        assert int(countdown.inner_text().split()[0]) < first
        database = console.app.state.plba.database
        shown = database.query(
            "SELECT at FROM events WHERE session_id = ? AND kind = 'view_shown'",
            (created["session_id"],),
        )
        asked = database.query(
            "SELECT asked_at FROM queries WHERE session_id = ? ORDER BY asked_at",
            (created["session_id"],),
        )
        assert shown and asked and shown[0]["at"] <= asked[0]["asked_at"]
        page.screenshot(path=str(artifacts / f"question-countdown-{size}.png"))
    finally:
        page.close()
