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


def test_share_button_hidden_and_share_request_never_reaches_viser(
    live: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    assert live["themes"] and all(t.get("show_share_button") is False for t in live["themes"])
    client: TestClient = live["client"]
    server = _viser(live)
    protocol = f"viser-v{viser.__version__}"
    token = live["created"]["token"]
    key = watch_key(ADMIN, live["created"]["session_id"])
    # The camera messages viser received, counted per client inline on its event loop
    # (async callbacks are awaited in the message's own handler, in arrival order). The
    # cameras' state is no witness: the viewer moves them too (a new client is framed, an
    # opening question re-aims every camera), at any moment of a running session.
    received: dict[int, int] = {}

    async def record(camera: Any) -> None:
        client_id = camera.client.client_id
        received[client_id] = received.get(client_id, 0) + 1

    async def on_connect(new: Any) -> None:
        new.camera.on_update(record)

    server.on_client_connect(on_connect)

    def request_a_share(path: str) -> None:
        before = set(received)
        with client.websocket_connect(path, subprotocols=[protocol]) as ws:
            ws.receive_bytes()
            # viser counts a client once its first camera arrives.
            ws.send_bytes(encode(CAMERA))
            (client_id,) = wait_for(lambda: set(received) - before, timeout_s=30, what="a client")
            ws.send_bytes(encode({"type": "ShareUrlRequest"}))
            ws.send_text("not a viser message")
            ws.send_bytes(encode(CAMERA))
            # viser runs each message's handlers in the order the messages came: once the
            # second camera arrived, a share request would have been handled.
            wait_for(lambda: received[client_id] >= 2, timeout_s=30, what="the camera")

    request_a_share(f"/s/{token}/view")
    request_a_share(f"/w/{key}/view")
    assert live["shares"] == [], "viser was asked to open a share tunnel"
    dropped = {r.getMessage() for r in caplog.records if r.name == "app.viewer.proxy"}
    for who in ("participant", "watcher"):
        assert f"dropped a {who}'s 'ShareUrlRequest' message to the viewer" in dropped
        assert f"dropped a {who}'s 'text' message to the viewer" in dropped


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
