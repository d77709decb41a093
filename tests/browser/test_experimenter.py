"""The experimenter's journey in Chromium: log in with the admin token, create a
study from the form, watch a live session read-only, pilot it with a scripted
participant, export, and withdraw a participant."""

from __future__ import annotations

import csv
import io
import logging
import zipfile
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.bot import BotConfig, run_bot
from tests.browser.conftest import (
    LiveConsole,
    csp_violations,
    record_csp_violations,
    record_viser_messages,
    sent_gui_values,
    wait_until,
)

pytestmark = pytest.mark.browser

WAIT_MS = 120_000


def _zip_rows(payload: bytes, table: str) -> list[dict[str, str]]:
    with zipfile.ZipFile(io.BytesIO(payload)) as archive:
        assert "codebook.json" in archive.namelist()
        return list(csv.DictReader(io.StringIO(archive.read(f"{table}.csv").decode())))


def _export(console: LiveConsole, study_id: str) -> bytes:
    response = httpx.get(
        f"{console.base_url}/api/studies/{study_id}/export?format=csv",
        headers={"Authorization": f"Bearer {console.admin_token}"},
        timeout=60,
    )
    assert response.status_code == 200
    return response.content


def _create_study_from_form(page: Any) -> None:
    page.get_by_role("heading", name="New study").wait_for()
    page.get_by_label("Name").fill("Admin journey")
    # Bad input is caught on the page and named at its field.
    page.get_by_label("Drones").fill("0")
    page.get_by_role("button", name="Save study").click()
    assert page.locator('[data-field="config.num_drones"]').inner_text() != ""
    page.get_by_label("Drones").fill("5")
    page.get_by_label("Query threshold").fill("0.05")
    page.get_by_label("Minimum interval between queries").fill("0")
    page.get_by_label("Time to answer").fill("300")
    page.get_by_label("Simulation speed").fill("5")
    page.get_by_label("Baseline model (linear)").check()
    page.get_by_label("city block").check()
    page.get_by_label("park").check()
    page.get_by_label("Consent text").fill("Admin-test consent.")
    page.get_by_role("button", name="Save study").click()
    page.get_by_role("heading", name="Admin journey").wait_for(timeout=WAIT_MS)


def test_experimenter_journey(
    console: LiveConsole, browser: Any, artifacts: Path, caplog: pytest.LogCaptureFixture
) -> None:
    admin = {"Authorization": f"Bearer {console.admin_token}"}
    context = browser.new_context(viewport={"width": 1280, "height": 900}, accept_downloads=True)
    page = context.new_page()
    record_csp_violations(page)
    sent = record_viser_messages(page)
    page.on("dialog", lambda dialog: dialog.accept())
    try:
        page.goto(f"{console.base_url}/admin")
        page.get_by_label("Admin token").fill("not-the-token")
        page.get_by_role("button", name="Log in").click()
        page.get_by_text("That token is not right.").wait_for()
        page.get_by_label("Admin token").fill(console.admin_token)
        page.get_by_role("button", name="Log in").click()
        page.screenshot(path=str(artifacts / "experimenter-01-login.png"))

        _create_study_from_form(page)
        page.screenshot(path=str(artifacts / "experimenter-02-study.png"))
        studies = httpx.get(f"{console.base_url}/api/studies", headers=admin).json()
        assert [s["name"] for s in studies] == ["Admin journey"]
        study = studies[0]
        assert study["config"]["conditions"] == ["plba", "linear"]
        assert study["config"]["scene_types"] == ["city_block", "park"]
        study_id = study["id"]

        # A participant's session runs; the experimenter watches it read-only.
        created = httpx.post(
            f"{console.base_url}/api/sessions",
            json={"study_id": study_id, "participant_label": "watched"},
            headers=admin,
        ).json()
        participant = {"Authorization": f"Bearer {created['token']}"}
        session_url = f"{console.base_url}/api/sessions/{created['session_id']}"
        assert httpx.post(f"{session_url}/start", headers=participant).status_code == 200
        # the participant here is a headless client: it says its view shows the scene, as
        # the page does (no question opens before; a watcher's view does not count)
        shown = httpx.post(
            f"{session_url}/events", json={"kind": "view_shown"}, headers=participant
        )
        assert shown.status_code < 300, shown.text
        row = page.locator("#sessions tr", has_text="watched")
        row.get_by_role("button", name="Watch watched").click()
        watch = page.frame_locator("#watch-view")
        # The question is answered in the participant's page, never in the view; a
        # watcher's view still sends GUI messages (its camera checkbox), which the
        # relay drops before viser sees them, so the question stays open.
        wait_until(
            page,
            lambda: (
                httpx.get(f"{session_url}/queries/pending", headers=participant).status_code == 200
            ),
            WAIT_MS,
            "a question to open",
        )
        pending = httpx.get(f"{session_url}/queries/pending", headers=participant).json()
        follow = watch.get_by_label("Camera follows the swarm")
        follow.wait_for(timeout=WAIT_MS)
        caplog.set_level(logging.WARNING, logger="app.viewer.proxy")
        follow.click()
        wait_until(
            page,
            lambda: len(sent_gui_values(sent)) > 0,
            WAIT_MS,
            "the watcher's GUI update to be sent",
        )
        wait_until(
            page,
            lambda: any("watcher's 'GuiUpdateMessage'" in r.getMessage() for r in caplog.records),
            WAIT_MS,
            "the relay to drop the watcher's GUI update",
        )
        again = httpx.get(f"{session_url}/queries/pending", headers=participant)
        assert again.status_code == 200 and again.json()["query_id"] == pending["query_id"], (
            "a watcher cannot answer"
        )
        page.screenshot(path=str(artifacts / "experimenter-03-watching.png"))
        assert csp_violations(page) == [], "the Content-Security-Policy fits the pages"

        # Pilot: one scripted participant answers four prompts as a pilot session,
        # which trains nothing; then a real scripted participant's answers do.
        page.get_by_label("Participants").fill("1")
        page.get_by_label("Answers each").fill("4")
        page.get_by_role("button", name="Start pilot").click()
        page.locator("#sessions tr", has_text="bot-0").wait_for(timeout=WAIT_MS)
        page.get_by_text("1 bots, 0 running").wait_for(timeout=4 * WAIT_MS)
        assert "errors" not in page.locator("#pilots").inner_text()
        assert "(pilot)" in page.locator("#sessions tr", has_text="bot-0").inner_text()
        pilot_rows = _zip_rows(_export(console, study_id), "feedback")
        assert pilot_rows and all(f["pilot"] == "1" for f in pilot_rows)
        real = run_bot(
            BotConfig(
                base_url=console.base_url,
                admin_token=console.admin_token,
                study_id=study_id,
                speed=5.0,
                max_queries=4,
                poll_s=0.2,
                max_wall_s=WAIT_MS / 1000,
                seed=1,
            ),
            index=1,
        )
        assert real.answered >= 1 and not real.errors, real
        page.locator("#preferences tbody tr").first.wait_for(timeout=WAIT_MS)
        page.locator("#versions tbody tr").first.wait_for(timeout=WAIT_MS)
        page.locator("#curve .uplot").wait_for(timeout=WAIT_MS)
        page.locator("#curve").scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts / "experimenter-04-learning.png"), full_page=True)

        with page.expect_download(timeout=WAIT_MS) as download_info:
            page.get_by_role("button", name="Export CSV").click()
        download = download_info.value
        saved = artifacts / "experimenter-export.zip"
        download.save_as(str(saved))
        feedback = _zip_rows(saved.read_bytes(), "feedback")
        assert sum(1 for f in feedback if f["participant_label"] == "bot-0") >= 3

        # Withdraw the watched participant: their rows go, an audit event stays.
        participant_id = _zip_rows(saved.read_bytes(), "sessions")
        watched = [s for s in participant_id if s["participant_label"] == "watched"]
        assert len(watched) == 1
        row.get_by_role("button", name="Withdraw").click()
        page.get_by_text("watched withdrawn").wait_for(timeout=WAIT_MS)
        assert page.locator("#sessions tr", has_text="watched").count() == 0
        page.screenshot(path=str(artifacts / "experimenter-05-withdrawn.png"))
        after = _export(console, study_id)
        assert all(s["participant_label"] != "watched" for s in _zip_rows(after, "sessions"))
        gone = watched[0]["id"]
        for table in ("queries", "decisions", "trajectories", "feedback"):
            assert all(r["session_id"] != gone for r in _zip_rows(after, table)), table
        events = _zip_rows(after, "events")
        assert all(e["session_id"] != gone for e in events)
        assert any(
            e["kind"] == "participant_withdrawn" and watched[0]["participant_id"] in e["payload"]
            for e in events
        )
        assert httpx.get(session_url, headers=participant).status_code == 401
    finally:
        context.close()
