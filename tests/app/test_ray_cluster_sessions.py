"""Sessions on a Ray cluster of two nodes on this machine (:mod:`tests.ray_cluster`): the
console joins the cluster (``PLBA_RAY_ADDRESS``) and pins its session workers to the
second node (``PLBA_RAY_SESSION_RESOURCES``); a participant's session runs there from
start to finish through the REST API, its page and 3D view reached through the front's
relay, its answer flown by the mission on the second node and stored by the front; the
console leaves the cluster running when it stops. Ray is imported inside the test, so
collecting the module (as the fast lane does) loads none."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import viser

from db import Database
from tests.app.conftest import (
    ADMIN_HEADERS,
    VALID_ANSWER,
    answer_pending,
    create_study,
    finish,
    make_client,
    start_session,
    wait_for,
)
from tests.ray_cluster import RayCluster, connected, ray_cluster  # noqa: F401

pytestmark = pytest.mark.slow

PROTOCOL = f"viser-v{viser.__version__}"
VISER_MESSAGES = 3
"""Messages of viser's scene the view must receive through the relay."""


def _second_node(cluster: RayCluster) -> dict[str, Any]:
    import ray

    wanted = cluster.node_id("second")
    node: dict[str, Any] = next(n for n in ray.nodes() if n["NodeID"] == wanted)
    return node


def _decisions(database: Database, session_id: str) -> list[dict[str, Any]]:
    return database.query(
        "SELECT idx, target_held, adj_height FROM decisions WHERE session_id = ? ORDER BY idx",
        (session_id,),
    )


def test_a_session_pinned_to_the_second_node_runs_through_the_front(
    ray_cluster: RayCluster,  # noqa: F811
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import ray

    from app.services.ray_sessions import RayMission

    monkeypatch.setenv("PLBA_EXECUTOR", "ray")
    monkeypatch.setenv("PLBA_RAY_ADDRESS", ray_cluster.address)
    monkeypatch.setenv("PLBA_RAY_SESSION_RESOURCES", json.dumps({"second": 0.01}))
    assert not ray.is_initialized(), "the console must join the cluster itself"
    with make_client(tmp_path, with_viewer=True) as client:
        settings = client.app.state.plba.settings  # type: ignore[attr-defined]
        assert settings.ray_session_resources == {"second": 0.01}
        assert ray.is_initialized(), "the console joined the cluster"
        manager = client.app.state.plba.manager  # type: ignore[attr-defined]
        database: Database = client.app.state.plba.database  # type: ignore[attr-defined]
        second = _second_node(ray_cluster)

        study_id = create_study(client, query_budget=2)
        created = client.post("/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS)
        assert created.status_code == 201, created.text
        session_id, token = created.json()["session_id"], created.json()["token"]
        headers = {"Authorization": f"Bearer {token}"}
        start_session(client, session_id, headers)
        mission = manager.live.runner(session_id)
        assert isinstance(mission, RayMission), mission

        # the worker runs on the second node, its viser server on that node's address
        assert ray.get(mission.actor.node_id.remote(), timeout=60) == second["NodeID"]
        assert ray.get(mission.actor.node_id.remote()) != ray_cluster.node_id("head")
        host, port = wait_for(lambda: manager.viewer_address(session_id), what="the view")
        assert host == second["NodeManagerAddress"] and port > 0  # never 0.0.0.0

        # the participant's page, and its 3D view through the front's relay
        page = client.get(f"/s/{token}")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        with client.websocket_connect(f"/s/{token}/view", subprotocols=[PROTOCOL]) as ws:
            assert ws.accepted_subprotocol == PROTOCOL
            received = [ws.receive_bytes() for _ in range(VISER_MESSAGES)]
        assert all(received), "viser's scene messages came through the relay"

        # an answer over REST reaches the mission on the second node, stored by the front
        query = answer_pending(client, session_id, headers)
        feedback = database.query(
            "SELECT quality, pref_height FROM feedback WHERE query_id = ?", (query["query_id"],)
        )
        assert feedback == [{"quality": 5, "pref_height": 25.0}]
        flown = wait_for(
            lambda: [
                d
                for d in _decisions(database, session_id)
                if d["idx"] > query["decision_idx"] and d["target_held"]
            ],
            what="decisions flying the answer",
        )
        assert flown[0]["adj_height"] == VALID_ANSWER["preferred"]["height"]

        assert finish(client, session_id, headers)["completion_code"]
        assert not mission.alive and manager.viewer_address(session_id) is None
        decisions = _decisions(database, session_id)
        assert [d["idx"] for d in decisions] == list(range(len(decisions)))

    # the console disconnected from the cluster it joined and left it running
    assert not ray.is_initialized()
    assert all(n.process.poll() is None for n in ray_cluster.nodes.values())
    with connected(ray_cluster):
        assert ray_cluster.node_id("second") == second["NodeID"]
