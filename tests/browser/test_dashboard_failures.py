"""A failed mission on the experimenter's dashboard, in Chromium: the sessions table
counts the session's failures and opens to their causes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

from app.services.learner import StudyLearner
from tests.browser.conftest import LiveConsole

pytestmark = pytest.mark.browser

WAIT_MS = 120_000


def test_the_sessions_table_shows_a_failure_and_its_cause(
    console: LiveConsole, browser: Any, artifacts: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self: StudyLearner, *args: Any, **kwargs: Any) -> None:
        raise KeyError("no model for this scene")

    monkeypatch.setattr(StudyLearner, "predict", broken)
    admin = {"Authorization": f"Bearer {console.admin_token}"}
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "Failures", "config": {"scene_types": ["park"]}},
        headers=admin,
    ).json()
    created = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study["id"], "participant_label": "failing"},
        headers=admin,
    ).json()
    participant = {"Authorization": f"Bearer {created['token']}"}
    started = httpx.post(
        f"{console.base_url}/api/sessions/{created['session_id']}/start", headers=participant
    )
    assert started.status_code == 200, started.text
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    try:
        page.goto(f"{console.base_url}/admin")
        page.get_by_label("Admin token").fill(console.admin_token)
        page.get_by_role("button", name="Log in").click()
        row = page.locator("#sessions tr", has_text="failing")
        row.get_by_text("1 failure").wait_for(timeout=WAIT_MS)
        assert "aborted" in row.inner_text()
        row.get_by_text("1 failure").click()
        cause = row.get_by_text("mission failed: KeyError")
        cause.wait_for(timeout=WAIT_MS)
        assert "no model for this scene" in cause.inner_text()
        # the list stays open across the dashboard's refreshes
        for _ in range(2):
            with page.expect_response(lambda r: r.url.endswith("/overview"), timeout=WAIT_MS):
                pass
        assert cause.is_visible()
        page.screenshot(path=str(artifacts / "dashboard-failures.png"))
    finally:
        context.close()
