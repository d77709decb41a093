"""The mission runner across restarts and failures, with the real mission, learner and
database: a console started again continues each running mission from its saved
state (time, swarm, questions), and every failure is recorded with its cause."""

from __future__ import annotations

import itertools
import json
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest

from app.core.config import Settings
from app.services import runner as runner_module
from app.services.learner import StudyLearner
from app.services.manager import SessionManager
from db import Database, dashboard, records
from db import live_loop as store
from db import mission_state as saved_missions
from sim.behaviour import Behaviour
from tests.app.conftest import wait_for

pytestmark = pytest.mark.fast

STUDY = {
    "scene_types": ["city_block", "park"],
    "query_threshold": 0.05,
    "query_interval_s": 0.0,
    "query_budget": 1,
    "query_timeout_s": 60.0,
    "mission_duration_s": 120.0,
    "speed": 20.0,
}
RATINGS = {"quality": 5, "progress": 4, "safety": 6}
ANSWER = Behaviour(10.0, 25.0, 5.0, 6.0, 0.7)


class Console:
    """A session manager on a database file, as one process of the console holds them."""

    def __init__(self, path: Path) -> None:
        self.database = Database(path)
        self.database.migrate()
        settings = Settings(db_path=path, admin_token="t" * 32, seed_demo=False)
        self.manager = SessionManager(self.database, settings, with_viewer=False)

    def close(self) -> None:
        assert self.manager.shutdown()
        self.database.close()


@pytest.fixture
def path(tmp_path: Path) -> Path:
    return tmp_path / "plba.sqlite"


@pytest.fixture
def console(path: Path) -> Iterator[Console]:
    first = Console(path)
    records.create_study(first.database, "st1", "study", STUDY)
    yield first
    first.manager.shutdown()
    first.database.close()


def _start(console: Console) -> str:
    session_id, _ = console.manager.create_session("st1", "P-1", None)
    console.manager.start(session_id)
    return session_id


def _pending(console: Console, session_id: str) -> dict[str, Any]:
    found: dict[str, Any] = wait_for(
        lambda: store.pending_query(console.database, session_id), what="a pending query"
    )
    return found


def _events(database: Database, session_id: str, kind: str) -> list[dict[str, Any]]:
    rows = database.query(
        "SELECT payload FROM events WHERE session_id = ? AND kind = ? ORDER BY id",
        (session_id, kind),
    )
    return [json.loads(r["payload"]) for r in rows]


def _decisions(database: Database, session_id: str) -> list[dict[str, Any]]:
    return database.query(
        "SELECT idx, sim_time_s, asked, target_held, adj_height, adj_speed FROM decisions "
        "WHERE session_id = ? ORDER BY idx",
        (session_id,),
    )


def _state(database: Database, session_id: str) -> str:
    return str(records.get_session(database, session_id)["state"])


def _crash_copy(database: Database, copy: Path) -> None:
    """What a ``kill -9`` now would leave on disk: every committed transaction."""
    source = sqlite3.connect(database.path)
    target = sqlite3.connect(copy)
    with target:
        source.backup(target)
    source.close()
    target.close()


def test_a_restarted_console_continues_the_mission(console: Console, path: Path) -> None:
    session_id = _start(console)
    query = _pending(console, session_id)
    console.manager.answer(session_id, query["id"], RATINGS, ANSWER, "rest")
    wait_for(
        lambda: len(_decisions(console.database, session_id)) > query["decision_idx"] + 5,
        what="decisions after the answer",
    )
    console.close()
    stored = Database(path)
    saved = saved_missions.load(stored, session_id)
    stored.close()
    assert saved is not None and saved.sim_time_s > query["sim_time_s"]
    second = Console(path)
    try:
        second.manager.start(session_id)
        # the status reports the saved time at once, not 0
        assert second.manager.status(session_id).sim_time_s == saved.sim_time_s
        wait_for(
            lambda: len(_decisions(second.database, session_id)) >= saved.decisions + 5,
            what="decisions after the restart",
        )
        decisions = _decisions(second.database, session_id)
        later = [d for d in decisions if d["idx"] >= saved.decisions]
        assert later[0]["sim_time_s"] == pytest.approx(saved.sim_time_s + 1.0)
        assert [d["idx"] for d in decisions] == list(range(len(decisions)))
        assert _events(second.database, session_id, "mission_restored")[-1]["sim_time_s"] == (
            saved.sim_time_s
        )
        # the one question of the budget was spent before the restart
        assert (
            second.database.query(
                "SELECT COUNT(*) AS n FROM queries WHERE session_id = ?", (session_id,)
            )[0]["n"]
            == 1
        )
        dupes = second.database.query(
            "SELECT COUNT(*) AS n FROM trajectories WHERE session_id = ? "
            "GROUP BY sim_time_s, drone HAVING n > 1",
            (session_id,),
        )
        assert dupes == []
        times = second.database.query(
            "SELECT DISTINCT sim_time_s FROM trajectories WHERE session_id = ? ORDER BY 1",
            (session_id,),
        )
        gaps = [b["sim_time_s"] - a["sim_time_s"] for a, b in itertools.pairwise(times)]
        assert max(gaps) < 1.1  # one sample a second, none lost across the restart
    finally:
        second.close()


def test_an_answer_stored_just_before_a_crash_is_flown_after_it(
    console: Console, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The answer was acknowledged, the decision that asked was not yet stored."""
    learning, release = threading.Event(), threading.Event()
    learn = StudyLearner.learn

    def slow_learn(self: StudyLearner, *args: Any, **kwargs: Any) -> float | None:
        learning.set()
        release.wait(60.0)
        return learn(self, *args, **kwargs)

    monkeypatch.setattr(StudyLearner, "learn", slow_learn)
    session_id = _start(console)
    query = _pending(console, session_id)
    console.manager.answer(session_id, query["id"], RATINGS, ANSWER, "rest")
    wait_for(learning.is_set, what="the mission to take the answer")
    crashed = tmp_path / "crashed.sqlite"
    _crash_copy(console.database, crashed)
    release.set()
    monkeypatch.setattr(StudyLearner, "learn", learn)
    second = Console(crashed)
    try:
        assert (
            max(d["idx"] for d in _decisions(second.database, session_id)) < (query["decision_idx"])
        )
        second.manager.start(session_id)
        asked = wait_for(
            lambda: [
                d
                for d in _decisions(second.database, session_id)
                if d["idx"] == query["decision_idx"]
            ],
            what="the decision that asked, flown again",
        )[0]
        assert asked["asked"] == 1 and asked["target_held"] == 1
        assert (asked["adj_height"], asked["adj_speed"]) == (ANSWER.height_m, ANSWER.speed_mps)
        assert asked["sim_time_s"] == query["sim_time_s"]
        queries = second.database.query(
            "SELECT id, state FROM queries WHERE session_id = ?", (session_id,)
        )
        assert queries == [{"id": query["id"], "state": "answered"}]
    finally:
        second.close()


def test_a_question_open_at_a_crash_is_asked_again_and_counted_once(
    console: Console, tmp_path: Path
) -> None:
    session_id = _start(console)
    query = _pending(console, session_id)
    crashed = tmp_path / "crashed.sqlite"
    _crash_copy(console.database, crashed)
    second = Console(crashed)
    try:
        second.manager.start(session_id)
        again = wait_for(
            lambda: (
                (p := store.pending_query(second.database, session_id)) is not None
                and p["id"] != query["id"]
                and p
            ),
            what="the question asked again",
        )
        assert (again["decision_idx"], again["sim_time_s"]) == (
            query["decision_idx"],
            query["sim_time_s"],
        )
        assert store.get_query(second.database, query["id"])["state"] == "expired"
        # the budget is one question: it is still one, though asked twice
        assert saved_missions.questions_asked(second.database, session_id)[0] == 1
        second.manager.answer(session_id, again["id"], RATINGS, ANSWER, "rest")
        wait_for(
            lambda: any(
                d["idx"] == query["decision_idx"] and d["target_held"]
                for d in _decisions(second.database, session_id)
            ),
            what="the answer flown",
        )
    finally:
        second.close()


def test_a_learner_error_is_recorded_and_the_answer_flown(
    console: Console, monkeypatch: pytest.MonkeyPatch
) -> None:
    def locked(self: StudyLearner, *args: Any, **kwargs: Any) -> float | None:
        raise sqlite3.OperationalError("database is locked")

    monkeypatch.setattr(StudyLearner, "learn", locked)
    session_id = _start(console)
    query = _pending(console, session_id)
    console.manager.answer(session_id, query["id"], RATINGS, ANSWER, "rest")
    failure = wait_for(
        lambda: _events(console.database, session_id, "learner_failed"), what="the failure"
    )[0]
    assert (failure["error"], failure["message"]) == ("OperationalError", "database is locked")
    assert failure["query_id"] == query["id"] and failure["traceback"]
    flown = wait_for(
        lambda: [
            d
            for d in _decisions(console.database, session_id)
            if d["idx"] > query["decision_idx"] + 2
        ],
        what="the swarm flying on",
    )
    assert flown[0]["target_held"] == 1 and flown[0]["adj_height"] == ANSWER.height_m
    assert _state(console.database, session_id) == "running"


def test_a_failing_draw_in_the_view_does_not_end_the_mission(
    path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """viser 1.1.1 sets an asyncio event from the mission's thread, which now and then
    races its event loop ("deque mutated during iteration"): the mission flies on."""
    from app.viewer.scene import SessionViewer

    draws = itertools.count()
    update = SessionViewer.update

    def racy(self: SessionViewer, snapshot: Any) -> None:
        if next(draws) % 3 == 0:
            raise RuntimeError("deque mutated during iteration")
        update(self, snapshot)

    monkeypatch.setattr(SessionViewer, "update", racy)
    database = Database(path)
    database.migrate()
    records.create_study(database, "st1", "study", STUDY)
    settings = Settings(db_path=path, admin_token="t" * 32, seed_demo=False)
    manager = SessionManager(database, settings)
    try:
        session_id, _ = manager.create_session("st1", "P-1", None)
        manager.start(session_id)
        wait_for(lambda: next(draws) > 10, what="draws, some failing")
        wait_for(lambda: len(_decisions(database, session_id)) > 5, what="decisions")
        assert _state(database, session_id) == "running"
        assert _events(database, session_id, "mission_failed") == []
        assert manager.live.running_here(session_id)
    finally:
        assert manager.shutdown()
        database.close()


def test_a_mission_error_is_recorded_with_its_cause(
    console: Console, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self: StudyLearner, *args: Any, **kwargs: Any) -> None:
        raise KeyError("no model for this scene")

    monkeypatch.setattr(StudyLearner, "predict", broken)
    session_id = _start(console)
    wait_for(lambda: _state(console.database, session_id) == "aborted", what="the abort")
    failure = _events(console.database, session_id, "mission_failed")[0]
    assert failure["error"] == "KeyError"
    assert "no model for this scene" in failure["message"]
    assert any("in predict" in frame for frame in failure["traceback"])


def test_a_failing_last_write_ends_the_session_aborted(
    console: Console, monkeypatch: pytest.MonkeyPatch
) -> None:
    session_id = _start(console)
    wait_for(lambda: len(_decisions(console.database, session_id)) > 2, what="decisions")
    runner = console.manager.live.runner(session_id)
    update = records.update_sim_time

    def disk_full(database: Database, sid: str, sim_time_s: float) -> None:
        if runner._stop.is_set():
            raise sqlite3.OperationalError("database or disk is full")
        update(database, sid, sim_time_s)

    monkeypatch.setattr(runner_module.records, "update_sim_time", disk_full)
    assert console.manager.shutdown()
    assert _state(console.database, session_id) == "aborted"
    failure = _events(console.database, session_id, "flush_failed")[-1]
    assert (failure["error"], failure["message"]) == (
        "OperationalError",
        "database or disk is full",
    )


def _stopped_after_decisions(console: Console, decisions: int) -> str:
    session_id = _start(console)
    wait_for(lambda: len(_decisions(console.database, session_id)) >= decisions, what="decisions")
    console.close()
    return session_id


def test_an_unusable_saved_state_is_recorded_and_the_mission_starts_over(
    console: Console, path: Path
) -> None:
    session_id = _stopped_after_decisions(console, 3)
    with closing(Database(path)) as stored, stored.transaction() as tx:
        tx.execute("UPDATE mission_states SET state = ? WHERE session_id = ?", (b"{}", session_id))
        stored_decisions = len(_decisions(stored, session_id))
    second = Console(path)
    try:
        second.manager.start(session_id)
        failure = wait_for(
            lambda: _events(second.database, session_id, "mission_state_unusable"),
            what="the failure",
        )[0]
        assert failure["error"] == "ValueError" and "mission state" in failure["message"]
        later = wait_for(
            lambda: _decisions(second.database, session_id)[stored_decisions:],
            what="the new mission's decisions",
        )
        assert later[0]["idx"] == stored_decisions and later[0]["sim_time_s"] == 0.0
        assert _state(second.database, session_id) == "running"
    finally:
        second.close()


def test_a_continued_mission_keeps_the_configuration_it_started_with(
    console: Console, path: Path
) -> None:
    session_id = _stopped_after_decisions(console, 3)
    with closing(Database(path)) as stored:
        dashboard.update_study(stored, "st1", "study", {**STUDY, "mission_duration_s": 300.0})
    second = Console(path)
    try:
        second.manager.start(session_id)
        wait_for(
            lambda: _events(second.database, session_id, "mission_restored"), what="the restore"
        )
        assert _events(second.database, session_id, "mission_state_unusable") == []
    finally:
        second.close()


def test_decisions_and_queries_name_the_model_version_that_served_them(
    console: Console, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Which checkpoint serves is the learner's (tests/app/services/test_learner_checkpoints.py);
    # here: the runner stores whatever version serves at the moment it writes.
    version = store.add_model_version(
        console.database,
        study_id="st1",
        kind="fit",
        num_data=0,
        metrics={},
        params=None,
        condition="plba",
    )
    monkeypatch.setattr(StudyLearner, "version", property(lambda self: version))
    session_id = _start(console)
    query = _pending(console, session_id)
    console.manager.answer(session_id, query["id"], RATINGS, ANSWER, "rest")
    wait_for(lambda: len(_decisions(console.database, session_id)) > 2, what="decisions")
    rows = console.database.query(
        "SELECT model_version FROM decisions WHERE session_id = ? ORDER BY idx", (session_id,)
    )
    assert {r["model_version"] for r in rows} == {version}
    asked = console.database.query("SELECT model_version FROM queries WHERE id = ?", (query["id"],))
    assert asked[0]["model_version"] == version
