"""A flood from one client: 200 consents and page opens leave the running sessions at
the cap, and a real participant's mission keeps flying meanwhile (issue #11)."""

from __future__ import annotations

import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.conftest import ADMIN_HEADERS, live_console

pytestmark = pytest.mark.slow

CAP = 4
FLOOD = 200
SPEED = 2.0


def _sim_time(base: str, session_id: str, auth: dict[str, str]) -> float:
    response = httpx.get(f"{base}/api/sessions/{session_id}", headers=auth, timeout=30)
    assert response.status_code == 200, response.text
    return float(response.json()["sim_time_s"])


def test_a_flood_of_consents_and_page_opens_stays_at_the_cap(tmp_path: Path) -> None:
    with live_console(tmp_path, with_viewer=True, max_running_sessions=CAP) as live:
        base, manager = live.base_url, live.app.state.plba.manager
        study = httpx.post(
            f"{base}/api/studies",
            json={
                "name": "flood",
                "config": {"mission_duration_s": 3600.0, "speed": SPEED, "query_budget": 0},
            },
            headers=ADMIN_HEADERS,
        )
        assert study.status_code == 201, study.text
        study_id = study.json()["id"]
        # The real participant arrives first and watches.
        joined = httpx.post(f"{base}/api/join/{study_id}/consent", json={"agree": True}).json()
        real, auth = joined["session_id"], {"Authorization": f"Bearer {joined['token']}"}
        assert httpx.get(f"{base}{joined['session_url']}").status_code == 200
        # Its page starts its mission (opening the page only reads).
        assert httpx.post(f"{base}/api/sessions/{real}/start", headers=auth).status_code == 200

        highest = 0
        flooding = threading.Event()
        flooding.set()

        def watch_count() -> None:
            nonlocal highest
            while flooding.is_set():
                highest = max(highest, manager.running_count)
                time.sleep(0.005)

        def visit(i: int) -> tuple[int, int | None, int | None]:
            # httpx's module functions keep no cookies: every visit is a new browser,
            # all from the same address. Each does what the pages do: consent, open the
            # session page, and (when the page is not "the study is full") start.
            consent = httpx.post(
                f"{base}/api/join/{study_id}/consent",
                json={"agree": True, "PROLIFIC_PID": f"flood{i}"},
                timeout=60,
            )
            if consent.status_code != 200:
                return consent.status_code, None, None
            joined = consent.json()
            page = httpx.get(f"{base}{joined['session_url']}", timeout=60)
            if page.status_code != 200:
                return consent.status_code, page.status_code, None
            start = httpx.post(
                f"{base}/api/sessions/{joined['session_id']}/start",
                headers={"Authorization": f"Bearer {joined['token']}"},
                timeout=60,
            )
            return consent.status_code, page.status_code, start.status_code

        watcher = threading.Thread(target=watch_count, daemon=True)
        watcher.start()
        wall_start, sim_start = time.monotonic(), _sim_time(base, real, auth)
        with ThreadPoolExecutor(max_workers=8) as pool:
            outcomes = list(pool.map(visit, range(FLOOD)))
        sim_end, wall_end = _sim_time(base, real, auth), time.monotonic()
        flooding.clear()
        watcher.join()

        consents = Counter(c for c, _, _ in outcomes)
        pages = Counter(p for _, p, _ in outcomes if p is not None)
        starts = Counter(s for _, _, s in outcomes if s is not None)
        # Consents while full are refused (503, nothing written); the others count
        # against the client's PLBA_CONSENT_PER_HOUR. A page shows "full" when its
        # session could not start; a start that loses the race to the cap is a 503.
        assert set(consents) <= {200, 429, 503} and consents[503] > 0, consents
        assert set(pages) <= {200, 503} and set(starts) <= {200, 503}, (pages, starts)
        assert starts[200] == CAP - 1 and pages[503] + starts[503] > 0, (pages, starts)
        assert highest <= CAP and manager.running_count == CAP
        health = httpx.get(f"{base}/api/health").json()
        assert health["sessions_running"] == CAP
        # The real participant's mission kept flying at about its speed (loosely: a
        # loaded machine may run it slower, but it must not stall).
        assert sim_end - sim_start > 0.2 * SPEED * (wall_end - wall_start), (
            sim_start,
            sim_end,
            wall_end - wall_start,
        )
