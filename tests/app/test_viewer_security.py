"""The 3D view's relays pass only what a participant (or a watcher) needs; viser's share
tunnel cannot be opened through them; the formation ghost the page asks for is
validated like an answer and drawn only for the open question."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
from fastapi.testclient import TestClient

from app.api.routes.admin import watch_key
from app.viewer.proxy import participant_may_send, watcher_may_send
from tests.app.conftest import (
    ADMIN,
    ADMIN_HEADERS,
    create_study,
    make_client,
    wait_for,
    wait_pending,
)

pytestmark = pytest.mark.slow
encode = msgspec.msgpack.encode
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [1.0, 2.0, 123.0],
    "fov": 1.0,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 600,
    "image_width": 800,
    "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0],
}


def test_allow_lists() -> None:
    value = {"type": "GuiUpdateMessage", "uuid": "u", "updates": {"value": 3.0}}
    assert participant_may_send(encode(value)) and participant_may_send(encode(CAMERA))
    for kind in (
        "ShareUrlRequest",
        "ShareUrlDisconnect",
        "FileTransferStartUpload",
        "SceneNodeClickMessage",
        "CommandTriggerMessage",
        "ScenePointerMessage",
    ):
        assert not participant_may_send(encode({"type": kind})), kind
        assert not watcher_may_send(encode({"type": kind})), kind
    # A GUI update may change a control's value only, not its range.
    assert not participant_may_send(encode({**value, "updates": {"max": 1e9}}))
    assert not participant_may_send(encode({**value, "updates": {"value": 1, "min": 0}}))
    assert watcher_may_send(encode(CAMERA)) and not watcher_may_send(encode(value))
    for junk in (b"\xff not msgpack", encode([1, 2]), encode({"type": 3})):
        assert not participant_may_send(junk) and not watcher_may_send(junk)


@pytest.fixture
def live(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, Any]]:
    shares: list[str] = []
    monkeypatch.setattr(viser.ViserServer, "request_share_url", lambda self, *a: shares.append("x"))
    themes: list[dict[str, Any]] = []
    original = viser.GuiApi.configure_theme

    def configure_theme(self: Any, **kwargs: Any) -> None:
        themes.append(kwargs)
        original(self, **kwargs)

    monkeypatch.setattr(viser.GuiApi, "configure_theme", configure_theme)
    with make_client(tmp_path, with_viewer=True) as client:
        study_id = create_study(client, query_timeout_s=120.0)
        created = client.post(
            "/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS
        ).json()
        manager = client.app.state.plba.manager  # type: ignore[attr-defined]
        participant = {"Authorization": f"Bearer {created['token']}"}
        started = client.post(f"/api/sessions/{created['session_id']}/start", headers=participant)
        assert started.status_code == 200, started.text
        wait_for(lambda: manager.viewer_port(created["session_id"]), what="the viewer")
        yield {
            "client": client,
            "created": created,
            "manager": manager,
            "shares": shares,
            "themes": themes,
        }


def _viser(live: dict[str, Any]) -> Any:
    return live["manager"].live.viewer(live["created"]["session_id"])._server


def _camera_z(server: Any) -> list[float]:
    return [float(c.camera.position[2]) for c in server.get_clients().values()]


def test_share_button_hidden_and_share_request_never_reaches_viser(live: dict[str, Any]) -> None:
    assert live["themes"] and all(t.get("show_share_button") is False for t in live["themes"])
    client: TestClient = live["client"]
    server = _viser(live)
    protocol = f"viser-v{viser.__version__}"
    token = live["created"]["token"]
    key = watch_key(ADMIN, live["created"]["session_id"])
    # The camera that follows the swarm would move a test camera away again within
    # 0.2 s, before a poll on a loaded machine sees it: this test does not test following.
    live["manager"].live.viewer(live["created"]["session_id"])._overlays.follow.value = False
    for path in (f"/s/{token}/view", f"/w/{key}/view"):
        with client.websocket_connect(path, subprotocols=[protocol]) as ws:
            ws.receive_bytes()
            # viser counts a client once its first camera arrives (and then points
            # that camera at the swarm); the second camera follows the share request.
            ws.send_bytes(encode(CAMERA))
            wait_for(lambda: len(server.get_clients()) == 1, timeout_s=30, what="a client")
            # The viewer frames a new client from a handler thread of its own; a camera
            # sent before that would be overwritten by it (seen under load in a fresh clone).
            wait_for(
                lambda: bool(_camera_z(server)) and 123.0 not in _camera_z(server),
                timeout_s=30,
                what="the viewer framing the swarm",
            )
            ws.send_bytes(encode({"type": "ShareUrlRequest"}))
            ws.send_text("not a viser message")
            ws.send_bytes(encode(CAMERA))
            # viser runs each message's handlers in a task of its own, started in the order
            # the messages came: once the camera arrived, a share would have been handled.
            wait_for(lambda: 123.0 in _camera_z(server), timeout_s=30, what="the camera")
    assert live["shares"] == [], "viser was asked to open a share tunnel"


def test_the_ghost_is_drawn_for_the_open_question_only(live: dict[str, Any]) -> None:
    """The page's preview (``POST …/preview``) draws the chosen formation in the view,
    validated like an answer; it stores nothing, and the ghost goes with the question."""
    client: TestClient = live["client"]
    created = live["created"]
    sid = created["session_id"]
    headers = {"Authorization": f"Bearer {created['token']}"}
    query = wait_pending(client, sid, headers)
    view = live["manager"].live.viewer(sid)
    url = f"/api/sessions/{sid}/queries/{query['query_id']}/preview"
    ring = {"inner": 12.0, "height": 30.0, "speed": 3.0, "safety": 5.0, "formation": 0.7}
    refused = client.post(url, json={**ring, "height": 1e6}, headers=headers)
    assert refused.status_code == 422 and refused.json()["errors"][0]["field"] == "height"
    assert view.ghost is None
    wrong = client.post(f"/api/sessions/{sid}/queries/q_other/preview", json=ring, headers=headers)
    assert wrong.status_code == 409
    assert client.post(url, json=ring, headers=headers).status_code == 204
    ghost = view.ghost
    assert ghost is not None and ghost.prototype == "ring" and ghost.height_m == 30.0
    positions = ghost.positions_m
    assert positions[:, 2].tolist() == [30.0] * len(positions)
    # Five drones on a ring with neighbours 12 m apart.
    gaps = np.linalg.norm(positions - np.roll(positions, 1, axis=0), axis=1)
    assert gaps == pytest.approx(np.full(len(positions), 12.0))
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    assert database.query("SELECT * FROM feedback") == []
    answer = {"ratings": {"quality": 5, "progress": 4, "safety": 6}, "preferred": ring}
    done = client.post(
        f"/api/sessions/{sid}/queries/{query['query_id']}/answer", json=answer, headers=headers
    )
    assert done.status_code == 201
    wait_for(lambda: view.ghost is None, timeout_s=30, what="the ghost to go")
    assert client.post(url, json=ring, headers=headers).status_code == 409
