"""The pages in Chromium (issue #12, §5): the dashboard polls after each refresh has
finished (never two refreshes at once), renders its rows from data (a focused button
survives a refresh, a row goes with its session), names each row's buttons after the
participant, and links field errors to their inputs; the participant's pages read out
what changes and not the clock (no live region holds the mission time or the study-full
countdown, none is rewritten with what it already says, the join page is no live region).
"""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.browser.conftest import LiveConsole

pytestmark = pytest.mark.browser

WAIT_MS = 120_000
LIVE = "[aria-live], [role=status], [role=alert], [role=log], [role=timer]"
"""What makes an element a live region (a screen reader reads out its changes)."""
_OUTSIDE_LIVE = (
    f"(selector) => document.querySelector(selector).closest({json.dumps(LIVE)}) === null"
)

# The network answers the dashboard's overview 2.5 s late, longer than its 2 s period:
# the page counts how many overview requests are in flight at once.
_SLOW_OVERVIEW = """
const realFetch = window.fetch;
window.__overview = { inFlight: 0, most: 0, done: 0 };
window.fetch = async (...args) => {
  const url = String(args[0] instanceof Request ? args[0].url : args[0]);
  if (!url.endsWith("/overview")) return realFetch(...args);
  const o = window.__overview;
  o.inFlight += 1;
  o.most = Math.max(o.most, o.inFlight);
  try {
    await new Promise((resolve) => setTimeout(resolve, 2500));
    return await realFetch(...args);
  } finally {
    o.inFlight -= 1;
    o.done += 1;
  }
};
"""

# Every write into a live region that leaves its text as it was (a screen reader may
# read it out again), and every region's text as it changes.
_LIVE_WRITES = (
    f"const LIVE = {json.dumps(LIVE)};"
    + """
window.__live = { same: [], changes: [] };
const seen = new WeakMap();
new MutationObserver((records) => {
  const regions = new Set();
  for (const r of records) {
    const node = r.target.nodeType === 1 ? r.target : r.target.parentElement;
    const region = node && node.closest(LIVE);
    if (region) regions.add(region);
  }
  for (const region of regions) {
    const text = region.textContent;
    if (seen.get(region) === text) window.__live.same.push(text.trim());
    else window.__live.changes.push(text.trim());
    seen.set(region, text);
  }
}).observe(document, { subtree: true, childList: true, characterData: true });
document.addEventListener("DOMContentLoaded", () => {
  for (const region of document.querySelectorAll(LIVE)) seen.set(region, region.textContent);
});
"""
)


def _admin(console: LiveConsole) -> dict[str, str]:
    return {"Authorization": f"Bearer {console.admin_token}"}


def _study(console: LiveConsole, **config: Any) -> str:
    response = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "coherent", "config": {"scene_types": ["park"], **config}},
        headers=_admin(console),
    )
    assert response.status_code == 201, response.text
    return str(response.json()["id"])


def _session(console: LiveConsole, study_id: str, label: str) -> dict[str, Any]:
    created: dict[str, Any] = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study_id, "participant_label": label},
        headers=_admin(console),
    ).json()
    return created


def test_the_dashboard_polls_without_overlap_and_renders_rows_from_data(
    console: LiveConsole, browser: Any
) -> None:
    study_id = _study(console)
    p12 = _session(console, study_id, "P-12")
    _session(console, study_id, "P-13")
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    page.add_init_script(_SLOW_OVERVIEW)
    try:
        page.goto(f"{console.base_url}/admin")
        page.get_by_label("Admin token").fill(console.admin_token)
        page.get_by_role("button", name="Log in").click()
        row = page.locator("#sessions tbody tr", has_text="P-12")
        row.wait_for(timeout=WAIT_MS)
        # Each row's buttons say whose they are.
        withdraw = page.get_by_role("button", name="Withdraw P-12", exact=True)
        expect(withdraw).to_have_count(1)
        expect(page.get_by_role("button", name="Watch P-13", exact=True)).to_have_count(1)
        expect(page.get_by_role("progressbar", name="Progress of P-12")).to_have_count(1)
        withdraw.focus()
        # Three refreshes later: never two at once, and the focus is where it was.
        page.wait_for_function("() => window.__overview.done >= 3", timeout=WAIT_MS)
        assert page.evaluate("window.__overview.most") == 1
        assert withdraw.evaluate("el => document.activeElement === el")
        # P-12's session ends: its row says so and can no longer be watched, and the
        # focused button is the same element still.
        response = httpx.post(
            f"{console.base_url}/api/sessions/{p12['session_id']}/finish", headers=_admin(console)
        )
        assert response.status_code == 200
        expect(row).to_contain_text("finished", timeout=WAIT_MS)
        expect(page.get_by_role("button", name="Watch P-12", exact=True)).to_be_disabled()
        assert withdraw.evaluate("el => document.activeElement === el")
        # A session that is gone takes its row with it; the others stay in place.
        sessions = httpx.get(
            f"{console.base_url}/api/admin/studies/{study_id}/overview", headers=_admin(console)
        ).json()["sessions"]
        (p13,) = [s for s in sessions if s["participant_label"] == "P-13"]
        response = httpx.post(
            f"{console.base_url}/api/admin/participants/{p13['participant_id']}/withdraw",
            headers=_admin(console),
        )
        assert response.status_code == 200
        expect(page.locator("#sessions tbody tr", has_text="P-13")).to_have_count(
            0, timeout=WAIT_MS
        )
        assert page.locator("#sessions tbody tr").all_inner_texts()[0].startswith("P-12")
        assert withdraw.evaluate("el => document.activeElement === el")
        heads = page.locator("#sessions th").all_inner_texts()
        assert heads[0] == "Participant" and heads[-1] == "Actions"
    finally:
        context.close()


def test_field_errors_are_linked_to_their_inputs(console: LiveConsole, browser: Any) -> None:
    study_id = _study(console, consent_text="Linked errors consent.")
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    try:
        # The join page: one section at a time, none of them a live region.
        page.goto(f"{console.base_url}/join/{study_id}")
        heading = page.get_by_role("heading", name="coherent")
        heading.wait_for(timeout=WAIT_MS)
        assert heading.evaluate("el => document.activeElement === el"), "focus on the section"
        assert page.evaluate(_OUTSIDE_LIVE, "main")
        assert page.evaluate(_OUTSIDE_LIVE, "#full-seconds"), "the countdown is not read out"
        box = page.get_by_label("I have read the information above")
        expect(box).not_to_have_attribute("aria-invalid", "true")
        page.get_by_role("button", name="I agree, continue").click()
        expect(box).to_have_attribute("aria-invalid", "true")
        expect(box).to_have_accessible_description(
            "Please tick the box to agree, or choose not to take part."
        )
        box.check()
        page.get_by_role("button", name="I agree, continue").click()
        page.get_by_role("heading", name="Practice question").wait_for(timeout=WAIT_MS)
        expect(box).not_to_have_attribute("aria-invalid", "true")

        # The dashboard: the login and the study form.
        page.goto(f"{console.base_url}/admin")
        token = page.get_by_label("Admin token")
        page.get_by_role("button", name="Log in").click()
        expect(token).to_have_attribute("aria-invalid", "true")
        expect(token).to_have_accessible_description("Please enter the admin token.")
        token.fill(console.admin_token)
        page.get_by_role("button", name="Log in").click()
        page.get_by_role("button", name="New study").click()
        drones = page.get_by_label("Drones")
        drones.fill("0")
        page.get_by_label("Name").fill("errors")
        page.get_by_role("button", name="Save study").click()
        expect(drones).to_have_attribute("aria-invalid", "true")
        description = page.locator('[data-field="config.num_drones"]').inner_text()
        assert description
        expect(drones).to_have_accessible_description(description)
        expect(page.get_by_label("Name")).not_to_have_attribute("aria-invalid", "true")
        drones.fill("5")
        page.get_by_role("button", name="Save study").click()
        page.get_by_role("heading", name="errors").wait_for(timeout=WAIT_MS)
        expect(drones).not_to_have_attribute("aria-invalid", "true")
        # The pilot form names its field too.
        participants = page.get_by_label("Participants")
        participants.fill("0")
        page.get_by_role("button", name="Start pilot").click()
        expect(participants).to_have_attribute("aria-invalid", "true")
        expect(participants).to_have_accessible_description(
            page.locator("#pilot-error").inner_text()
        )
    finally:
        page.close()


def test_the_session_page_reads_out_changes_not_the_clock(
    console: LiveConsole, browser: Any
) -> None:
    study_id = _study(console, query_threshold=5.0, speed=5.0)
    created = _session(console, study_id, "listener")
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.add_init_script(_LIVE_WRITES)
    try:
        page.goto(created["participant_url"])
        assert page.evaluate(_OUTSIDE_LIVE, "#elapsed"), "the clock is not read out"
        assert page.evaluate(_OUTSIDE_LIVE, "#progress")
        # Several polls while the mission flies: the clock moves on ...
        page.wait_for_function(
            "() => parseInt(document.getElementById('elapsed').textContent) >= 3", timeout=WAIT_MS
        )
        first = page.locator("#elapsed").inner_text()
        page.wait_for_function(
            "(first) => document.getElementById('elapsed').textContent !== first",
            arg=first,
            timeout=WAIT_MS,
        )
        # ... the state was read out when it changed, and no region was written again
        # with what it already said.
        live = page.evaluate("window.__live")
        assert live["same"] == []
        assert "running" in live["changes"]
        assert page.get_by_role("status").filter(has_text="Scene").count() == 1
    finally:
        page.close()
