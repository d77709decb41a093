"""Sessions on Ray (``PLBA_EXECUTOR=ray``), with a real local Ray: a session runs from
start to finish through the REST API in a Ray actor, its viser view reached through the
front's relay; answers reach the mission and its rows land in the database written by
the front alone; the worker imports no torch; a worker killed mid-mission is started
again from the saved state, its decisions keep their numbering and nothing acknowledged
is lost, and the view reconnects to the new worker's viser server."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import ray
import viser
from fastapi.testclient import TestClient

from app.api.routes.admin import watch_key
from app.services.ray_sessions import RayMission
from db import Database
from tests.app.conftest import (
    ADMIN,
    ADMIN_HEADERS,
    answer_pending,
    create_study,
    finish,
    make_client,
    start_session,
    wait_for,
    wait_pending,
)

pytestmark = pytest.mark.slow

PROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """A local Ray on two CPUs for the module (the console uses it, and leaves it up)."""
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        yield
    finally:
        ray.shutdown()


@pytest.fixture
def client(tmp_path: Path, local_ray: None) -> Iterator[TestClient]:
    with make_client(tmp_path, with_viewer=True, executor="ray") as c:
        yield c


def _manager(client: TestClient) -> Any:
    return client.app.state.plba.manager  # type: ignore[attr-defined]


def _database(client: TestClient) -> Database:
    database: Database = client.app.state.plba.database  # type: ignore[attr-defined]
    return database


def _session(client: TestClient, **config: Any) -> tuple[str, str, dict[str, str]]:
    study_id = create_study(client, **config)
    created = client.post("/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS)
    assert created.status_code == 201, created.text
    body = created.json()
    return body["session_id"], body["token"], {"Authorization": f"Bearer {body['token']}"}


def _decisions(database: Database, session_id: str) -> list[dict[str, Any]]:
    return database.query(
        "SELECT idx, sim_time_s, target_held, adj_height FROM decisions WHERE session_id = ? "
        "ORDER BY idx",
        (session_id,),
    )


def _events(database: Database, session_id: str, kind: str) -> list[dict[str, Any]]:
    rows = database.query(
        "SELECT payload FROM events WHERE session_id = ? AND kind = ? ORDER BY id",
        (session_id, kind),
    )
    return [json.loads(r["payload"]) for r in rows]


def _mission(client: TestClient, session_id: str) -> RayMission:
    runner = _manager(client).live.runner(session_id)
    assert isinstance(runner, RayMission), runner
    return runner


def _view_handshake(client: TestClient, token: str) -> int:
    """Connect to the session's 3D view through the relay; the size of viser's first
    message."""
    with client.websocket_connect(f"/s/{token}/view", subprotocols=[PROTOCOL]) as ws:
        assert ws.accepted_subprotocol == PROTOCOL
        return len(ws.receive_bytes())


def test_a_session_runs_on_a_ray_worker_from_start_to_finish(client: TestClient) -> None:
    session_id, token, headers = _session(client)
    start_session(client, session_id, headers)
    mission = _mission(client, session_id)
    manager, database = _manager(client), _database(client)
    host, port = wait_for(lambda: manager.viewer_address(session_id), what="the worker's view")
    assert host == "127.0.0.1" and port > 0  # the node's address, never 0.0.0.0
    assert _view_handshake(client, token) > 0, "viser sends the scene on connect"
    # an experimenter's watch link reaches the same worker's view through the relay
    with client.websocket_connect(
        f"/w/{watch_key(ADMIN, session_id)}/view", subprotocols=[PROTOCOL]
    ) as ws:
        assert ws.accepted_subprotocol == PROTOCOL and ws.receive_bytes()
    # the worker runs the mission, its viser server and the runner, but no torch
    assert ray.get(mission.actor.loaded.remote("sim.mission"))
    assert ray.get(mission.actor.loaded.remote("viser"))
    assert not ray.get(mission.actor.loaded.remote("torch"))
    # the study's site came from the console through Ray's object store
    assert ray.get(mission.actor.site_builds.remote()) == 0
    query = answer_pending(client, session_id, headers)
    flown = wait_for(
        lambda: [
            d for d in _decisions(database, session_id) if d["idx"] > query["decision_idx"] + 1
        ],
        what="decisions flying the answer",
    )
    assert flown[0]["target_held"] == 1 and flown[0]["adj_height"] == 25.0
    status = client.get(f"/api/sessions/{session_id}", headers=headers).json()
    assert status["mission_running"] is True and status["sim_time_s"] > query["sim_time_s"]
    # finishing while the next question is open withdraws it (a request the worker's
    # stopping mission waits for) and still stores the mission's last rows
    open_query = wait_pending(client, session_id, headers)
    assert finish(client, session_id, headers)["completion_code"]
    assert not mission.alive and manager.viewer_address(session_id) is None
    decisions = _decisions(database, session_id)
    assert [d["idx"] for d in decisions] == list(range(len(decisions)))
    samples = database.query(
        "SELECT COUNT(*) AS n, MAX(sim_time_s) AS t FROM trajectories WHERE session_id = ?",
        (session_id,),
    )[0]
    assert samples["n"] > 0 and samples["t"] >= decisions[-1]["sim_time_s"]
    states = database.query(
        "SELECT id, state FROM queries WHERE id IN (?, ?)",
        (query["query_id"], open_query["query_id"]),
    )
    assert {r["id"]: r["state"] for r in states} == {
        query["query_id"]: "answered",
        open_query["query_id"]: "withdrawn",
    }


def test_a_killed_worker_is_restarted_from_the_saved_state(client: TestClient) -> None:
    session_id, token, headers = _session(client, query_budget=2)
    start_session(client, session_id, headers)
    manager, database = _manager(client), _database(client)
    wait_for(lambda: manager.viewer_address(session_id), what="the worker's view")
    first = answer_pending(client, session_id, headers)
    wait_for(
        lambda: len(_decisions(database, session_id)) > first["decision_idx"] + 3,
        what="decisions after the answer",
    )
    mission = _mission(client, session_id)
    old_address = manager.viewer_address(session_id)
    old_pid = ray.get(mission.actor.pid.remote())
    ray.kill(mission.actor)
    lost = wait_for(lambda: _events(database, session_id, "worker_lost"), what="the loss")[0]
    assert lost["error"] in {"ActorDiedError", "RayActorError"}
    resumed = wait_for(
        lambda: _events(database, session_id, "mission_restored"), what="the restore"
    )[-1]
    assert {"after": "worker_lost"} in _events(database, session_id, "session_resumed")
    # the same mission object runs on, on a new worker
    assert manager.live.runner(session_id) is mission and mission.alive
    assert ray.get(mission.actor.pid.remote()) != old_pid
    new_address = wait_for(lambda: manager.viewer_address(session_id), what="the new view")
    assert new_address != old_address
    assert _view_handshake(client, token) > 0, "the view reconnects through the relay"
    wait_for(
        lambda: len(_decisions(database, session_id)) > resumed["decisions"] + 3,
        what="decisions after the restart",
    )
    decisions = _decisions(database, session_id)
    assert [d["idx"] for d in decisions] == list(range(len(decisions)))  # numbering kept
    later = [d for d in decisions if d["idx"] >= resumed["decisions"]]
    assert later[0]["sim_time_s"] == pytest.approx(resumed["sim_time_s"] + 1.0)
    # the acknowledged answer is still stored and still counted
    assert database.query("SELECT state FROM queries WHERE id = ?", (first["query_id"],)) == [
        {"state": "answered"}
    ]
    dupes = database.query(
        "SELECT COUNT(*) AS n FROM trajectories WHERE session_id = ? "
        "GROUP BY sim_time_s, drone HAVING n > 1",
        (session_id,),
    )
    assert dupes == []
    # an answer after the restart reaches the new worker's mission
    second = answer_pending(client, session_id, headers)
    wait_for(
        lambda: any(
            d["idx"] == second["decision_idx"] + 1 and d["target_held"]
            for d in _decisions(database, session_id)
        ),
        what="the second answer flown",
    )


def test_a_mission_that_ends_on_its_worker_ends_its_session(client: TestClient) -> None:
    session_id, _, headers = _session(client, mission_duration_s=20.0, query_budget=0)
    start_session(client, session_id, headers)
    manager, database = _manager(client), _database(client)
    mission = _mission(client, session_id)
    state = wait_for(
        lambda: (
            (s := client.get(f"/api/sessions/{session_id}", headers=headers).json())["state"]
            != "running"
            and s["state"]
        ),
        what="the mission's end",
    )
    assert state == "mission_complete"
    assert _events(database, session_id, "mission_metrics"), "its metrics came back"
    wait_for(lambda: not mission.alive, what="the worker released")
    assert manager.live.runner(session_id) is None and manager.viewer_address(session_id) is None
    decisions = _decisions(database, session_id)
    assert decisions[-1]["sim_time_s"] >= 19.0


def test_a_paused_session_continues_on_a_new_worker(client: TestClient) -> None:
    session_id, _, headers = _session(client, query_budget=0)
    start_session(client, session_id, headers)
    manager, database = _manager(client), _database(client)
    first = _mission(client, session_id)
    wait_for(lambda: len(_decisions(database, session_id)) > 3, what="decisions")
    # its page says it closed, no view is connected and no poll comes back: paused
    manager.page_left(session_id)
    paused = wait_for(lambda: _events(database, session_id, "session_paused"), what="pause")
    assert paused[0]["why"] == "page_left" and not first.alive
    stored = len(_decisions(database, session_id))
    start_session(client, session_id, headers)
    second = _mission(client, session_id)
    assert second is not first
    restored = wait_for(
        lambda: _events(database, session_id, "mission_restored"), what="the restore"
    )[0]
    assert restored["decisions"] == stored
    wait_for(lambda: len(_decisions(database, session_id)) > stored + 2, what="decisions")
    decisions = _decisions(database, session_id)
    assert [d["idx"] for d in decisions] == list(range(len(decisions)))


def test_an_answer_a_lost_worker_had_not_passed_on_is_learned_once(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The worker took an acknowledged answer and died before the console drained what
    followed (handing it to the learner, the decision that asked): the new worker flies
    it, and the console's learner learns it, once."""
    apply = RayMission._apply
    lost = {"worker": False}

    def dies_after_taking_the_answer(self: RayMission, item: Any, replies: Any) -> bool:
        if lost["worker"]:
            return True  # drained from a worker that is gone: never stored
        if item[1] == "learn":
            lost["worker"] = True
            ray.kill(self.actor)
            return True
        return bool(apply(self, item, replies))

    monkeypatch.setattr(RayMission, "_apply", dies_after_taking_the_answer)
    session_id, _, headers = _session(client, query_budget=1)
    start_session(client, session_id, headers)
    database = _database(client)
    query = answer_pending(client, session_id, headers)
    wait_for(lambda: _events(database, session_id, "worker_lost"), what="the loss")
    monkeypatch.setattr(RayMission, "_apply", apply)
    flown = wait_for(
        lambda: [d for d in _decisions(database, session_id) if d["idx"] == query["decision_idx"]],
        what="the decision that asked, flown by the new worker",
    )[0]
    assert flown["target_held"] == 1 and flown["adj_height"] == 25.0
    updates = database.query("SELECT metrics FROM model_versions WHERE kind = 'update'")
    assert len(updates) == 1, "learned once, by the console"


def test_sessions_share_a_worker_and_both_survive_its_loss(tmp_path: Path, local_ray: None) -> None:
    with make_client(
        tmp_path, with_viewer=True, executor="ray", ray_sessions_per_worker=2
    ) as client:
        database = _database(client)
        study_id = create_study(client, query_budget=0)
        sessions = []
        for _ in range(2):
            created = client.post(
                "/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS
            ).json()
            headers = {"Authorization": f"Bearer {created['token']}"}
            start_session(client, created["session_id"], headers)
            sessions.append((created["session_id"], created["token"], headers))
        missions = [_mission(client, sid) for sid, _, _ in sessions]
        assert missions[0].actor is missions[1].actor  # one worker process, two sessions
        for sid, token, _ in sessions:
            wait_for(lambda sid=sid: len(_decisions(database, sid)) > 3, what="decisions")
            assert _view_handshake(client, token) > 0
        old_pid = ray.get(missions[0].actor.pid.remote())
        ray.kill(missions[0].actor)
        for sid, token, _ in sessions:
            resumed = wait_for(
                lambda sid=sid: _events(database, sid, "mission_restored"), what="restore"
            )[-1]
            wait_for(
                lambda sid=sid, n=resumed["decisions"]: len(_decisions(database, sid)) > n + 2,
                what="decisions after the loss",
            )
            decisions = _decisions(database, sid)
            assert [d["idx"] for d in decisions] == list(range(len(decisions)))
            wait_for(lambda sid=sid: _manager(client).viewer_address(sid), what="the view")
            assert _view_handshake(client, token) > 0
        new_pids = {ray.get(m.actor.pid.remote()) for m in missions}
        assert old_pid not in new_pids and len(new_pids) == 1
        for sid, _, headers in sessions:
            finished = client.post(f"/api/sessions/{sid}/finish", headers=headers)
            assert finished.status_code == 200, finished.text
