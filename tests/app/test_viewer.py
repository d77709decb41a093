"""The session's 3D view: the viser page under the session URL and its relayed websocket."""

from __future__ import annotations

from pathlib import Path

import pytest
import viser
from starlette.websockets import WebSocketDisconnect

from tests.app.conftest import ADMIN_HEADERS, create_study, make_client, wait_for

pytestmark = pytest.mark.fast


def test_view_page_and_websocket_relay(tmp_path: Path) -> None:
    with make_client(tmp_path, with_viewer=True) as client:
        study_id = create_study(client)
        created = client.post(
            "/api/sessions", json={"study_id": study_id}, headers=ADMIN_HEADERS
        ).json()
        token = created["token"]
        page = client.get(f"/s/{token}")
        assert page.status_code == 200 and 'id="view"' in page.text
        view = client.get(f"/s/{token}/view/")
        assert view.status_code == 200 and '<div id="root">' in view.text
        manager = client.app.state.plba.manager  # type: ignore[attr-defined]
        protocol = f"viser-v{viser.__version__}"
        # Opening the page and the view starts nothing: the socket has no server yet.
        assert manager.viewer_port(created["session_id"]) is None
        with (
            pytest.raises(WebSocketDisconnect) as closed,
            client.websocket_connect(f"/s/{token}/view", subprotocols=[protocol]) as ws,
        ):
            ws.receive_bytes()
        assert closed.value.code == 4404
        participant = {"Authorization": f"Bearer {token}"}
        start = client.post(f"/api/sessions/{created['session_id']}/start", headers=participant)
        assert start.status_code == 200, start.text
        wait_for(lambda: manager.viewer_port(created["session_id"]), what="the viewer")
        with client.websocket_connect(f"/s/{token}/view", subprotocols=[protocol]) as ws:
            assert ws.accepted_subprotocol == protocol
            first = ws.receive_bytes()
            assert len(first) > 0, "viser sends the scene state on connect"
        with (
            pytest.raises(WebSocketDisconnect),
            client.websocket_connect("/s/wrong-token/view", subprotocols=[protocol]) as ws,
        ):
            ws.receive_bytes()
