"""``kill -9`` of a real console process while scripted participants answer over REST,
then a restart on the same database file: every acknowledged answer is there, the
file is intact, and the running sessions continue from their saved state (the same
simulated time, not t = 0; the question budget not spent again; no trajectory sample
stored twice)."""

from __future__ import annotations

import contextlib
import sqlite3
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from models.participants import Population
from sim.behaviour import BEHAVIOUR_NAMES, RANGE_HIGH, RANGE_LOW
from tests.conftest import ConsoleProcess, wait_for

pytestmark = pytest.mark.slow

ADMIN = "admin-token-for-the-fault-test-0123456789"
ADMIN_HEADERS = {"Authorization": f"Bearer {ADMIN}"}
BUDGET = 2
STUDY = {
    "scene_types": ["city_block", "park"],
    "query_threshold": 0.05,
    "query_interval_s": 0.0,
    "query_budget": BUDGET,
    "query_timeout_s": 120.0,
    "mission_duration_s": 600.0,
    "speed": 10.0,
}
BOTS = 2


@dataclass
class Bot:
    """A scripted participant that keeps answering across the console's death: every
    answer the console acknowledged (201) is in ``acknowledged``."""

    base_url: str
    index: int
    session_id: str = ""
    token: str = ""
    acknowledged: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)

    def create(self, study_id: str) -> None:
        response = httpx.post(
            f"{self.base_url}/api/sessions",
            json={"study_id": study_id, "participant_label": f"bot-{self.index}", "speed": 10.0},
            headers=ADMIN_HEADERS,
            timeout=30,
        )
        assert response.status_code == 201, response.text
        self.session_id = response.json()["session_id"]
        self.token = response.json()["token"]

    def run(self) -> None:
        rng = np.random.default_rng(self.index)
        participant = Population.sample(size=BOTS, seed=0)[self.index]
        auth = {"Authorization": f"Bearer {self.token}"}
        with httpx.Client(base_url=self.base_url, headers=auth, timeout=10) as client:
            while not self.stop.is_set():
                with contextlib.suppress(httpx.HTTPError):  # the console is down: again
                    self._poll(client, participant, rng)
                self.stop.wait(0.1)

    def _poll(self, client: httpx.Client, participant: Any, rng: np.random.Generator) -> None:
        # As the participant's page does: poll, and start the mission when it is not
        # running (before the first start, and after the console restarted).
        status = client.get(f"/api/sessions/{self.session_id}")
        if (
            status.status_code == 200
            and not status.json()["mission_running"]
            and status.json()["state"] in ("created", "running")
        ):
            client.post(f"/api/sessions/{self.session_id}/start")
        if status.status_code == 200 and status.json().get("awaiting_view"):
            # as the page does once its 3D view shows the scene
            client.post(f"/api/sessions/{self.session_id}/events", json={"kind": "view_shown"})
        pending = client.get(f"/api/sessions/{self.session_id}/queries/pending")
        if pending.status_code != 200:
            return
        query = pending.json()
        preferred = np.clip(participant.answer(str(query["scene"]), rng), RANGE_LOW, RANGE_HIGH)
        flown = np.array([(RANGE_LOW[i] + RANGE_HIGH[i]) / 2 for i in range(5)])
        ratings = participant.rate(str(query["scene"]), flown, rng)
        response = client.post(
            f"/api/sessions/{self.session_id}/queries/{query['query_id']}/answer",
            json={
                "ratings": {k: int(v) for k, v in ratings.items()},
                "preferred": {n: float(v) for n, v in zip(BEHAVIOUR_NAMES, preferred, strict=True)},
            },
        )
        if response.status_code == 201:
            self.acknowledged.append(str(query["query_id"]))
        elif response.status_code != 409:
            self.errors.append(f"answer: {response.status_code} {response.text}")


def _read(db_path: Path, sql: str, params: tuple[Any, ...] = ()) -> list[sqlite3.Row]:
    conn = sqlite3.connect(db_path, timeout=30)
    conn.row_factory = sqlite3.Row
    try:
        return list(conn.execute(sql, params))
    finally:
        conn.close()


def _session_figures(db_path: Path, session_id: str) -> dict[str, Any]:
    saved = _read(
        db_path,
        "SELECT decisions, sim_time_s FROM mission_states WHERE session_id = ?",
        (session_id,),
    )
    questions = _read(
        db_path,
        "SELECT COUNT(DISTINCT decision_idx) AS n FROM queries WHERE session_id = ?",
        (session_id,),
    )
    decisions = _read(
        db_path, "SELECT COUNT(*) AS n FROM decisions WHERE session_id = ?", (session_id,)
    )
    return {
        "decisions": int(saved[0]["decisions"]) if saved else 0,
        "sim_time_s": float(saved[0]["sim_time_s"]) if saved else 0.0,
        "stored_decisions": int(decisions[0]["n"]),
        "questions": int(questions[0]["n"]),
    }


def _duplicate_samples(db_path: Path) -> list[sqlite3.Row]:
    return _read(
        db_path,
        "SELECT session_id, sim_time_s, drone, COUNT(*) AS n FROM trajectories "
        "GROUP BY session_id, sim_time_s, drone HAVING n > 1",
    )


def _answered_in_db(db_path: Path) -> set[str]:
    return {str(r["query_id"]) for r in _read(db_path, "SELECT query_id FROM feedback")}


def test_kill_9_keeps_every_acknowledged_answer_and_sessions_continue(tmp_path: Path) -> None:
    db_path = tmp_path / "plba.sqlite"
    console = ConsoleProcess(db_path, tmp_path / "console.log", admin_token=ADMIN)
    console.start()
    bots = [Bot(console.base_url, i) for i in range(BOTS)]
    threads: list[threading.Thread] = []
    try:
        study = httpx.post(
            f"{console.base_url}/api/studies",
            json={"name": "fault test", "config": STUDY},
            headers=ADMIN_HEADERS,
            timeout=30,
        )
        assert study.status_code == 201, study.text
        for bot in bots:
            bot.create(study.json()["id"])
            threads.append(threading.Thread(target=bot.run, name=f"bot-{bot.index}"))
            threads[-1].start()
        # Every bot has spent the question budget: kill the console at once (the
        # decision that asked the last question may not be stored yet).
        wait_for(
            lambda: all(len(b.acknowledged) >= BUDGET for b in bots),
            timeout_s=300.0,
            what="every bot to answer its questions",
        )
        console.kill()

        check = _read(db_path, "PRAGMA integrity_check")
        assert [r[0] for r in check] == ["ok"]
        acknowledged = {q for b in bots for q in b.acknowledged}
        assert acknowledged <= _answered_in_db(db_path)
        before = {b.session_id: _session_figures(db_path, b.session_id) for b in bots}
        for figures in before.values():
            assert figures["decisions"] == figures["stored_decisions"] > 0
            assert figures["questions"] == BUDGET
        assert _duplicate_samples(db_path) == []

        console.start()  # the bots' next polls find their missions stopped and start them
        for bot in bots:
            saved = before[bot.session_id]
            status = wait_for(
                lambda b=bot: _status(console.base_url, b),
                what="the session's status after the restart",
            )
            assert status["state"] == "running"
            assert status["sim_time_s"] >= saved["sim_time_s"]
            wait_for(
                lambda b=bot, s=saved: (
                    _session_figures(db_path, b.session_id)["decisions"] >= s["decisions"] + 10
                ),
                timeout_s=300.0,
                what="the mission to fly on after the restart",
            )
        for bot in bots:
            saved = before[bot.session_id]
            later = _read(
                db_path,
                "SELECT idx, sim_time_s FROM decisions WHERE session_id = ? AND idx >= ? "
                "ORDER BY idx",
                (bot.session_id, saved["decisions"]),
            )
            # continued from the saved state, not from t = 0
            assert later[0]["sim_time_s"] == pytest.approx(saved["sim_time_s"] + 1.0)
            assert all(r["sim_time_s"] > saved["sim_time_s"] for r in later)
            after = _session_figures(db_path, bot.session_id)
            assert after["questions"] == BUDGET, "the budget was spent again"
            restored = _read(
                db_path,
                "SELECT COUNT(*) AS n FROM events WHERE session_id = ? AND kind = ?",
                (bot.session_id, "mission_restored"),
            )
            assert restored[0]["n"] == 1
        assert _duplicate_samples(db_path) == []
        acknowledged = {q for b in bots for q in b.acknowledged}
        assert acknowledged <= _answered_in_db(db_path)
        assert [e for b in bots for e in b.errors] == []
        for bot in bots:
            bot.stop.set()
        for thread in threads:
            thread.join(60)
        for bot in bots:
            finished = httpx.post(
                f"{console.base_url}/api/sessions/{bot.session_id}/finish",
                headers={"Authorization": f"Bearer {bot.token}"},
                timeout=120,
            )
            assert finished.status_code == 200, finished.text
    finally:
        for bot in bots:
            bot.stop.set()
        for thread in threads:
            thread.join(60)
        console.stop()


def _status(base_url: str, bot: Bot) -> dict[str, Any] | None:
    try:
        response = httpx.get(
            f"{base_url}/api/sessions/{bot.session_id}",
            headers={"Authorization": f"Bearer {bot.token}"},
            timeout=10,
        )
    except httpx.HTTPError:
        return None
    return response.json() if response.status_code == 200 else None
