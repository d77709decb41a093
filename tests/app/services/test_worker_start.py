"""A session worker's start, without Ray: a drain that runs while the mission starts (on
another of the actor's threads) never reports the mission over, and a stop asked for
meanwhile stops it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from app.services import worker as worker_module
from app.services.launch import mission_config, policy_settings, runner_config, study_config
from app.services.runner import SessionPlan, SessionRunner, read_history
from app.services.sessions import Sessions
from app.services.worker import SessionWorker
from db import Database, records
from tests.app.conftest import wait_for

pytestmark = pytest.mark.fast

STUDY = {"scene_types": ["city_block", "park"], "mission_duration_s": 600.0, "speed": 1.0}


def _worker(tmp_path: Path) -> tuple[SessionWorker, Database, str]:
    database = Database(tmp_path / "plba.sqlite")
    database.migrate()
    records.create_study(database, "st1", "study", STUDY)
    session_id, _ = Sessions(database).create("st1", "P-1")
    row = records.get_session(database, session_id)
    config = study_config(records.get_study(database, "st1"))
    plan = SessionPlan(
        session_id=session_id,
        study_id="st1",
        title="study",
        mission=mission_config(row, config),
        runner=runner_config(row, config, None, with_view=False),
        policy=policy_settings(database, row, config),
    )
    return SessionWorker(plan, with_view=False), database, session_id


@pytest.mark.parametrize("stop_while_starting", [False, True])
def test_a_drain_while_the_mission_starts_sees_it_running(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, stop_while_starting: bool
) -> None:
    worker, database, session_id = _worker(tmp_path)
    seen: list[bool] = []
    original = SessionRunner.start

    def start(runner: Any) -> None:
        # Another actor thread's calls, in the moment between the runner being built
        # and its thread running.
        seen.append(worker.drain(0, 0.0).running)
        if stop_while_starting:
            worker.request_stop()
        original(runner)

    monkeypatch.setattr(worker_module.SessionRunner, "start", start)
    try:
        worker.start(None, read_history(database, session_id))
        assert seen == [True], "a drain saw the mission over before it had started"
        assert worker.drain(0, 0.0).running or stop_while_starting
        if stop_while_starting:
            wait_for(lambda: not worker.drain(0, 0.0).running, what="the mission to stop")
    finally:
        worker.request_stop()
        wait_for(lambda: not worker.drain(0, 0.0).running, what="the mission to stop")
        database.close()
