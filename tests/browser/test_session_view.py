"""A participant link opens the session's 3D view in a real browser, drones moving."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.conftest import LiveConsole, csp_violations, record_csp_violations
from tests.conftest import wait_for

pytestmark = pytest.mark.browser


def _session(console: LiveConsole) -> dict[str, Any]:
    admin = {"Authorization": f"Bearer {console.admin_token}"}
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={
            "name": "browser",
            "config": {"scene_types": ["city_block", "park"], "query_threshold": 5.0, "speed": 5.0},
        },
        headers=admin,
    ).json()
    created: dict[str, Any] = httpx.post(
        f"{console.base_url}/api/sessions", json={"study_id": study["id"]}, headers=admin
    ).json()
    return created


def test_participant_link_shows_the_moving_swarm(
    console: LiveConsole, browser: Any, artifacts: Path
) -> None:
    created = _session(console)
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    record_csp_violations(page)
    try:
        page.goto(created["participant_url"])
        frame = page.frame_locator("#view")
        frame.locator("canvas").first.wait_for(state="visible", timeout=60_000)
        auth = {"Authorization": f"Bearer {created['token']}"}
        url = f"{console.base_url}/api/sessions/{created['session_id']}"

        def sim_time() -> float:
            return float(httpx.get(url, headers=auth).json()["sim_time_s"])

        start = sim_time()
        wait_for(lambda: sim_time() > start, timeout_s=60, what="the mission to advance")
        page.screenshot(path=str(artifacts / "session-view.png"))
        status = page.locator("#state").inner_text()
        assert status in ("running", "mission complete")
        assert csp_violations(page) == [], "the Content-Security-Policy fits the pages"
    finally:
        page.close()
