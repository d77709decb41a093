"""The 3D view as a participant sees it (wide and narrow screenshots) and the
experimenter's timeline of a session that answered, in Chromium."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.conftest import LiveConsole, csp_violations, record_csp_violations
from tests.conftest import wait_for

pytestmark = pytest.mark.browser

WAIT_MS = 120_000
ANSWER = {
    "ratings": {"quality": 5, "progress": 4, "safety": 6},
    "preferred": {"inner": 12.0, "height": 30.0, "speed": 3.0, "safety": 8.0, "formation": 1.0},
}


def _study(console: LiveConsole, **config: Any) -> str:
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "scene", "config": {"scene_types": ["city_block", "park"], **config}},
        headers=console.admin_headers,
    )
    assert study.status_code == 201, study.text
    return str(study.json()["id"])


def _session(console: LiveConsole, study_id: str) -> dict[str, Any]:
    created: dict[str, Any] = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study_id, "participant_label": "timeline"},
        headers=console.admin_headers,
    ).json()
    return created


@pytest.mark.parametrize(("name", "width", "height"), [("wide", 1280, 800), ("narrow", 390, 844)])
def test_the_scene_wide_and_narrow(
    console: LiveConsole, browser: Any, artifacts: Path, name: str, width: int, height: int
) -> None:
    created = _session(console, _study(console, query_threshold=5.0, speed=5.0))
    page = browser.new_page(viewport={"width": width, "height": height})
    record_csp_violations(page)
    try:
        page.goto(created["participant_url"])
        page.frame_locator("#view").locator("canvas").first.wait_for(
            state="visible", timeout=WAIT_MS
        )
        url = f"{console.base_url}/api/sessions/{created['session_id']}"
        auth = {"Authorization": f"Bearer {created['token']}"}
        wait_for(
            lambda: float(httpx.get(url, headers=auth).json()["sim_time_s"]) > 10.0,
            timeout_s=WAIT_MS / 1000,
            what="the swarm to fly a while",
        )
        page.wait_for_timeout(3000)  # the camera follows the swarm
        page.screenshot(path=str(artifacts / f"scene-{name}.png"))
        assert csp_violations(page) == []
    finally:
        page.close()


def _answered_session(console: LiveConsole, study_id: str, answers: int) -> dict[str, Any]:
    created = _session(console, study_id)
    base = f"{console.base_url}/api/sessions/{created['session_id']}"
    auth = {"Authorization": f"Bearer {created['token']}"}
    assert httpx.post(f"{base}/start", headers=auth, timeout=60).status_code == 200
    # a client without the page says its view shows the scene, as the page does
    shown = httpx.post(f"{base}/events", json={"kind": "view_shown"}, headers=auth)
    assert shown.status_code == 204, shown.text
    for _ in range(answers):
        pending = wait_for(
            lambda: (
                (r := httpx.get(f"{base}/queries/pending", headers=auth)).status_code == 200
                and r.json()
            ),
            timeout_s=WAIT_MS / 1000,
            what="a question",
        )
        answered = httpx.post(
            f"{base}/queries/{pending['query_id']}/answer", json=ANSWER, headers=auth
        )
        assert answered.status_code == 201, answered.text
    assert httpx.post(f"{base}/finish", headers=auth, timeout=60).status_code == 200
    return created


def test_the_timeline_of_a_session_with_answers(
    console: LiveConsole, browser: Any, artifacts: Path
) -> None:
    study_id = _study(
        console,
        query_threshold=0.05,
        query_interval_s=0.0,
        query_budget=10,
        speed=20.0,
        mission_duration_s=300.0,  # three segments to ask in (edges no longer flap)
        conditions=["plba"],
        answer_hold_min_s=0.0,
        query_gap_after_answer_s=0.0,
    )
    created = _answered_session(console, study_id, answers=3)
    timeline = httpx.get(
        f"{console.base_url}/api/admin/sessions/{created['session_id']}/timeline",
        headers=console.admin_headers,
    ).json()
    answered = sum(q["state"] == "answered" for q in timeline["queries"])
    assert answered == 3
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    record_csp_violations(page)
    try:
        page.goto(f"{console.base_url}/admin")
        page.get_by_label("Admin token").fill(console.admin_token)
        page.get_by_role("button", name="Log in").click()
        page.get_by_role("button", name="Timeline timeline").click()
        plots = page.locator("#timeline-plots svg.timeline-plot")
        plots.first.wait_for(timeout=WAIT_MS)
        assert plots.count() == 5
        names = [plots.nth(i).get_attribute("data-behaviour") for i in range(5)]
        assert names == ["inner", "height", "speed", "safety", "formation"]
        for i in range(5):
            plot = plots.nth(i)
            assert plot.locator("circle.answer-mark").count() == answered
            assert plot.locator("rect.segment").count() == len(timeline["segments"])
            assert plot.locator("polyline.flown").count() == 1
        spread = page.locator("#spread svg.spread-plot")
        spread.wait_for(timeout=WAIT_MS)
        assert spread.locator("polyline.median[data-condition=plba]").count() == 1
        page.locator("#timeline").screenshot(path=str(artifacts / "timeline.png"))
        page.locator("#spread").screenshot(path=str(artifacts / "learning-spread.png"))
        assert csp_violations(page) == []
    finally:
        page.close()
