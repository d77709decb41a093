"""A participant's whole journey in Chromium: study link, consent, practice, a prompt
answered in the panel beside the 3D view, the adaptation notice, the completion code, and
the answer in the export."""

from __future__ import annotations

import csv
import io
import logging
import re
import time
import zipfile
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.conftest import (
    LiveConsole,
    csp_violations,
    record_csp_violations,
)

pytestmark = pytest.mark.browser
logger = logging.getLogger(__name__)

WAIT_MS = 120_000
"""Generous: a loaded 2-core machine starts pybullet, viser and software WebGL slowly."""

STUDY = {
    "scene_types": ["city_block", "park"],
    "query_threshold": 0.05,
    "query_interval_s": 0.0,
    "query_timeout_s": 300.0,
    "speed": 5.0,
    "consent_text": "Browser-test consent: you watch drones and answer questions.",
    "prolific_return_url": "https://app.prolific.com/submissions/complete?cc={code}",
}


def _study(console: LiveConsole) -> str:
    response = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "Participant journey", "config": STUDY},
        headers={"Authorization": f"Bearer {console.admin_token}"},
    )
    assert response.status_code == 201, response.text
    return str(response.json()["id"])


def _export_rows(console: LiveConsole, study_id: str, table: str) -> list[dict[str, str]]:
    response = httpx.get(
        f"{console.base_url}/api/studies/{study_id}/export?format=csv",
        headers={"Authorization": f"Bearer {console.admin_token}"},
        timeout=60,
    )
    assert response.status_code == 200
    with zipfile.ZipFile(io.BytesIO(response.content)) as archive:
        return list(csv.DictReader(io.StringIO(archive.read(f"{table}.csv").decode())))


def _press(slider: Any, key: str, times: int) -> None:
    """Focus ``slider`` and press ``key``: the keyboard, as a person without a mouse would."""
    slider.focus()
    for _ in range(times):
        # The page's keyboard, not Locator.press: that waits for navigations that the
        # viser page schedules but never runs, which costs seconds per key.
        slider.page.keyboard.press(key)


def test_participant_journey(console: LiveConsole, browser: Any, artifacts: Path) -> None:
    study_id = _study(console)
    link = f"{console.base_url}/join/{study_id}?PROLIFIC_PID=pid42&STUDY_ID=s1&SESSION_ID=x9"
    page = browser.new_page(viewport={"width": 1100, "height": 760})
    record_csp_violations(page)
    started = time.monotonic()
    try:
        page.goto(link)
        page.get_by_text("Browser-test consent").wait_for(timeout=WAIT_MS)
        page.screenshot(path=str(artifacts / "participant-01-consent.png"))
        logger.info("%s at %.1f s", "participant-01-consent", time.monotonic() - started)

        # The page validates before it asks the server: agreeing needs the box ticked.
        page.get_by_role("button", name="I agree, continue").click()
        assert "tick the box" in page.locator("#agree-error").inner_text()
        page.get_by_label("I have read the information above").check()
        page.get_by_role("button", name="I agree, continue").click()

        page.get_by_role("heading", name="Practice question").wait_for(timeout=WAIT_MS)
        quality = page.get_by_label("Task quality (1 very poor … 7 excellent)")
        _press(quality, "ArrowRight", 2)
        assert quality.input_value() == "6"
        page.screenshot(path=str(artifacts / "participant-02-instructions.png"), full_page=True)
        logger.info("%s at %.1f s", "participant-02-instructions", time.monotonic() - started)
        page.get_by_role("button", name="Submit practice answer").click()

        page.wait_for_url(re.compile(r"/s/[^/]+$"), timeout=WAIT_MS)
        page.get_by_role("heading", name="How should the swarm behave here?").wait_for(
            timeout=WAIT_MS
        )
        page.screenshot(path=str(artifacts / "participant-03-prompt.png"))
        logger.info("%s at %.1f s", "participant-03-prompt", time.monotonic() - started)

        # Answer in the panel beside the view by keyboard; every control is named.
        panel = page.locator("#panel")
        sliders = panel.get_by_role("slider")
        before = [float(v) for v in sliders.evaluate_all("els => els.map(e => e.value)")]
        assert len(before) == 7 and before[:3] == [4.0, 4.0, 4.0]
        _press(panel.get_by_role("slider", name="Task quality"), "End", 1)  # -> 7
        _press(panel.get_by_role("slider", name="Robot safety"), "Home", 1)  # -> 1
        _press(panel.get_by_role("slider", name="Flying height (m)"), "ArrowRight", 2)  # +2 m
        height = float(panel.get_by_role("slider", name="Flying height (m)").input_value())
        assert height == pytest.approx(before[4] + 2.0)
        # The formation is a picture to pick, by keyboard too (arrow keys in the group).
        panel.get_by_role("radio", name="wedge").check()
        panel.get_by_role("button", name="Submit").click()

        # the choice, or the formation flown instead of it and why (safety, issue #21)
        page.locator("#notice").get_by_text(
            re.compile(r"^Flying (your choice|\w+ instead of your wedge)")
        ).wait_for(timeout=WAIT_MS)
        page.screenshot(path=str(artifacts / "participant-04-adapted.png"))
        logger.info("%s at %.1f s", "participant-04-adapted", time.monotonic() - started)

        page.get_by_role("button", name="Finish").click()
        page.get_by_role("button", name="Finish and get my code").click()
        code = page.locator("#code")
        code.wait_for(state="visible", timeout=WAIT_MS)
        completion = code.inner_text().strip()
        assert re.fullmatch(r"[A-Z0-9]{10}", completion)
        assert page.get_by_role("link", name="Return to Prolific").get_attribute("href") == (
            f"https://app.prolific.com/submissions/complete?cc={completion}"
        )
        page.screenshot(path=str(artifacts / "participant-05-debrief.png"))
        logger.info("%s at %.1f s", "participant-05-debrief", time.monotonic() - started)

        feedback = _export_rows(console, study_id, "feedback")
        assert len(feedback) == 1
        row = feedback[0]
        assert row["participant_label"] == "pid42/s1/x9"
        assert (row["quality"], row["progress"], row["safety"]) == ("7", "4", "1")
        assert float(row["pref_height"]) == pytest.approx(height)
        assert float(row["pref_formation"]) == 0.5  # the wedge's code
        assert row["source"] == "rest"
        assert float(row["response_time_s"]) > 0.0
        sessions = _export_rows(console, study_id, "sessions")
        assert [s["completion_code"] for s in sessions] == [completion]
        kinds = {e["kind"] for e in _export_rows(console, study_id, "events")}
        assert {"consent_given", "practice_done", "query_answered", "session_finished"} <= kinds

        assert csp_violations(page) == [], "the Content-Security-Policy fits the pages"
        # Reopening the study link resumes the same (now finished) session.
        page.goto(link)
        page.locator("#code").wait_for(state="visible", timeout=WAIT_MS)
        assert page.locator("#code").inner_text().strip() == completion
        page.screenshot(path=str(artifacts / "participant-06-reopened.png"))
        logger.info("%s at %.1f s", "participant-06-reopened", time.monotonic() - started)
    finally:
        page.close()


def test_wrong_links_say_so(console: LiveConsole, browser: Any, artifacts: Path) -> None:
    page = browser.new_page()
    try:
        page.goto(f"{console.base_url}/s/not-a-real-token")
        page.get_by_role("heading", name="This link is not valid or has expired").wait_for()
        page.goto(f"{console.base_url}/join/st_missing")
        page.get_by_role("heading", name="This study link is not valid").wait_for()
        page.screenshot(path=str(artifacts / "participant-wrong-link.png"))
        study_id = _study(console)
        page.goto(f"{console.base_url}/join/{study_id}?PROLIFIC_PID=has%20space")
        page.get_by_role("alert").get_by_text("PROLIFIC_PID").wait_for()
        page.goto(f"{console.base_url}/join/{study_id}")
        page.get_by_role("button", name="I do not want to take part").click()
        page.get_by_text("Only that choice was recorded").wait_for()
        participants = _export_rows(console, study_id, "participants")
        assert len(participants) == 1 and participants[0]["declined_at"]
        assert _export_rows(console, study_id, "sessions") == []
    finally:
        page.close()
