"""The question beside the scene (issue #14, parts 2-6) in Chromium: the panel never
covers the swarm (its box against the drones' positions on the participant's screen,
projected from the camera the view reported), no viser settings or share control, a
ghost while a behaviour moves that goes on submit, a formation picked by picture stored
as its code, and a closed tab that pauses the session and resumes it on reopening
without an expired question. Screenshots, wide (1280x800) and narrow (390x844)."""

from __future__ import annotations

import math
import re
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.conftest import (
    ASKING_STUDY,
    LiveConsole,
    csp_violations,
    record_csp_violations,
    wait_until,
)

pytestmark = pytest.mark.browser

WAIT_MS = 180_000
WIDE = {"width": 1280, "height": 800}
NARROW = {"width": 390, "height": 844}
STUDY = ASKING_STUDY


def _session(console: LiveConsole) -> dict[str, Any]:
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "panel", "config": STUDY},
        headers=console.admin_headers,
    ).json()
    created: dict[str, Any] = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study["id"]},
        headers=console.admin_headers,
    ).json()
    created["study_id"] = study["id"]
    return created


def _viewer(console: LiveConsole, session_id: str) -> Any:
    return console.app.state.plba.manager.live.viewer(session_id)


def _status(console: LiveConsole, session_id: str) -> dict[str, Any]:
    # The admin token: reading the status must not keep the session present.
    body: dict[str, Any] = httpx.get(
        f"{console.base_url}/api/sessions/{session_id}", headers=console.admin_headers
    ).json()
    return body


def _queries(console: LiveConsole, session_id: str) -> list[dict[str, Any]]:
    database = console.app.state.plba.database
    return list(
        database.query(
            "SELECT id, state, cur_formation FROM queries WHERE session_id = ? ORDER BY asked_at",
            (session_id,),
        )
    )


def _drones_on_screen(
    page: Any, console: LiveConsole, session_id: str
) -> list[tuple[float, float]]:
    """The drones where the participant sees them, in page pixels, once the view's
    camera (as its client reported it) frames them inside the view."""
    box = page.locator("#view").bounding_box()

    def inside() -> list[tuple[float, float]] | None:
        view = _viewer(console, session_id)
        clients = [] if view is None else view.projected_drones()
        if len(clients) != 1:
            return None
        uv = clients[0]
        if not all(0.0 <= u <= 1.0 and 0.0 <= v <= 1.0 for u, v in uv if not math.isnan(u)):
            return None
        if any(math.isnan(u) for u, _ in uv):
            return None
        return [(box["x"] + u * box["width"], box["y"] + v * box["height"]) for u, v in uv]

    found: list[tuple[float, float]] = wait_until(
        page, inside, WAIT_MS, "the swarm framed in the view"
    )
    return found


def _assert_panel_clear(page: Any, drones: list[tuple[float, float]]) -> None:
    panel = page.locator("#panel").bounding_box()
    assert panel is not None and panel["width"] > 0
    for x, y in drones:
        within = (
            panel["x"] <= x <= panel["x"] + panel["width"]
            and panel["y"] <= y <= panel["y"] + panel["height"]
        )
        assert not within, f"a drone at ({x:.0f}, {y:.0f}) is under the panel {panel}"


def _no_viser_extras(page: Any) -> None:
    view = page.frame_locator("#view")
    for icon in ("adjustments", "share", "list-search"):
        buttons = view.locator(f".tabler-icon-{icon}")
        for i in range(buttons.count()):
            assert not buttons.nth(i).is_visible(), f"viser's {icon} control is visible"
    assert not view.get_by_text("Software WebGL rendering detected").is_visible()


def test_question_beside_the_scene_ghost_pictures_and_closed_tab(
    console: LiveConsole, browser: Any, artifacts: Path
) -> None:
    created = _session(console)
    sid = created["session_id"]
    page = browser.new_page(viewport=NARROW)
    record_csp_violations(page)
    try:
        page.goto(created["participant_url"])
        page.frame_locator("#view").locator("canvas").first.wait_for(
            state="visible", timeout=WAIT_MS
        )
        page.locator("#panel").wait_for(state="visible", timeout=WAIT_MS)
        _assert_panel_clear(page, _drones_on_screen(page, console, sid))
        page.screenshot(path=str(artifacts / "panel-01-question-narrow.png"))
        page.set_viewport_size(WIDE)
        page.wait_for_timeout(1500)  # the view's new size reaches viser as a camera
        _assert_panel_clear(page, _drones_on_screen(page, console, sid))
        _no_viser_extras(page)
        page.screenshot(path=str(artifacts / "panel-02-question-wide.png"))
        first = _queries(console, sid)
        assert [q["state"] for q in first] == ["pending"]

        # The tab closes with the question open: the session pauses within seconds and
        # the question is withdrawn, not expired.
        page.close()
        closed = time.monotonic()
        wait_until(
            browser.new_page(),
            lambda: not _status(console, sid)["mission_running"],
            60_000,
            "the session to pause",
        )
        paused_after = time.monotonic() - closed
        assert paused_after < console.settings.idle_pause_s
        assert [q["state"] for q in _queries(console, sid)] == ["withdrawn"]
        assert _status(console, sid)["queries_expired"] == 0

        # Reopening the link resumes where it stopped and asks the question again.
        page = browser.new_page(viewport=WIDE)
        record_csp_violations(page)
        page.goto(created["participant_url"])
        page.locator("#panel").wait_for(state="visible", timeout=WAIT_MS)
        assert _status(console, sid)["mission_running"]
        view = _viewer(console, sid)
        assert view.ghost is None
        page.locator("label:has(#q-formation-ring)").click()
        spacing = page.get_by_label("Spacing between drones (m)")
        spacing.focus()
        page.keyboard.press("End")
        ghost = wait_until(
            page,
            lambda: (
                view.ghost if view.ghost is not None and view.ghost.prototype == "ring" else None
            ),
            WAIT_MS,
            "the ghost of the ring",
        )
        assert ghost.inner_m == 25.0
        page.wait_for_timeout(500)
        page.screenshot(path=str(artifacts / "panel-03-ghost-wide.png"))
        page.set_viewport_size(NARROW)
        page.wait_for_timeout(1500)
        page.screenshot(path=str(artifacts / "panel-04-ghost-narrow.png"))
        _assert_panel_clear(page, _drones_on_screen(page, console, sid))
        page.set_viewport_size(WIDE)
        page.get_by_role("button", name="Submit").click()
        page.locator("#panel").wait_for(state="hidden", timeout=WAIT_MS)
        wait_until(page, lambda: view.ghost is None, WAIT_MS, "the ghost to go")
        # the choice, or the formation flown instead of it and why (safety, issue #21)
        page.locator("#notice").get_by_text(
            re.compile(r"^Flying (your choice while over the|\w+ instead of your ring)")
        ).wait_for(timeout=WAIT_MS)
        page.screenshot(path=str(artifacts / "panel-05-adapted-wide.png"))
        page.set_viewport_size(NARROW)
        page.wait_for_timeout(500)
        page.screenshot(path=str(artifacts / "panel-06-adapted-narrow.png"))
        _no_viser_extras(page)

        states = [q["state"] for q in _queries(console, sid)]
        # (the swarm may have entered its next scene and been asked again meanwhile)
        assert states[:2] == ["withdrawn", "answered"] and "expired" not in states
        database = console.app.state.plba.database
        feedback = database.query("SELECT * FROM feedback WHERE session_id = ?", (sid,))
        assert len(feedback) == 1
        assert feedback[0]["pref_formation"] == 0.7  # the ring's code
        assert feedback[0]["pref_inner"] == 25.0
        events = database.query(
            "SELECT kind, payload FROM events WHERE session_id = ? ORDER BY id", (sid,)
        )
        kinds = [e["kind"] for e in events]
        assert "session_paused" in kinds and "session_resumed" in kinds
        assert "query_expired" not in kinds
        assert csp_violations(page) == []
    finally:
        page.close()
