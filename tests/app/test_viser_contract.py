"""What the console relies on in viser beyond its public API, each checked against the
installed, pinned viser (pyproject.toml pins the version; a new viser must pass these
before the pin moves).

- ``app.viewer.proxy`` serves the client page shipped inside the package, forwards the
  ``viser-v<version>`` websocket subprotocol, and reads the client's messages on the wire
  (msgpack maps whose ``type`` is the message class name; a GUI update carries
  ``uuid`` and ``updates``) to allow-list them by class name.
- ``app.viewer.scene`` hides the Share button with ``configure_theme`` and relies on
  viser reaching the share tunnel only through ``request_share_url``.
- the tests find a prompt's controls in ``GuiApi._gui_input_handle_from_uuid`` and a
  control's id in ``handle._impl.uuid`` (tests/app/test_viewer_security.py), and the
  scene's nodes by name in ``SceneApi._handle_from_node_name``
  (tests/app/test_scene_drawing.py).
- ``frontend/static/view-a11y.js`` reads the client's DOM (a ``label[for]`` pointing at
  the slider's wrapper, its ``[role=slider]`` thumb, the number box beside it): the
  browser test of the participant's journey checks it through the names it gives
  (tests/browser/test_participant.py).
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Iterator
from importlib.metadata import version
from pathlib import Path

import msgspec
import pytest
import viser
import viser._messages as messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.viewer.proxy import (
    PARTICIPANT_MESSAGES,
    WATCHER_MESSAGES,
    client_html,
    participant_may_send,
    watcher_may_send,
)
from tests.conftest import ROOT, free_port

pytestmark = pytest.mark.fast

DROPPED = (
    "ShareUrlRequest",
    "ShareUrlDisconnect",
    "FileTransferStartUpload",
    "SceneNodeClickMessage",
    "ScenePointerMessage",
)
"""Client messages the relay drops (tests/app/test_viewer_security.py) that must still
be viser's names for them, or the allow-list would guard nothing against them."""


def test_the_installed_viser_is_the_pinned_one() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    (pin,) = [d for d in project["dependencies"] if re.match(r"viser\b", d)]
    assert pin == f"viser=={version('viser')}" == f"viser=={viser.__version__}"


def test_the_client_page_is_shipped_in_the_package() -> None:
    assert (Path(viser.__file__).parent / "client" / "build" / "index.html").is_file()
    page = client_html()
    assert page.lstrip().lower().startswith("<!doctype html") and "<script" in page


def test_the_allow_listed_and_dropped_names_are_viser_client_messages() -> None:
    for name in PARTICIPANT_MESSAGES | WATCHER_MESSAGES | set(DROPPED):
        cls = getattr(messages, name, None)
        assert isinstance(cls, type) and issubclass(cls, messages.Message), name
    fields = {f.name for f in dataclasses.fields(messages.GuiUpdateMessage)}
    assert fields == {"uuid", "updates"}
    camera = {f.name for f in dataclasses.fields(messages.ViewerCameraMessage)}
    assert {"wxyz", "position"} <= camera


def test_a_message_on_the_wire_is_a_msgpack_map_named_by_its_class() -> None:
    update = messages.GuiUpdateMessage(uuid="u1", updates={"value": 3.0})
    raw = msgspec.msgpack.encode(update.as_serializable_dict())
    assert msgspec.msgpack.decode(raw) == {
        "type": "GuiUpdateMessage",
        "uuid": "u1",
        "updates": {"value": 3.0},
    }
    assert messages.Message.deserialize(raw) == update
    assert participant_may_send(raw) and not watcher_may_send(raw)
    share = msgspec.msgpack.encode(messages.ShareUrlRequest().as_serializable_dict())
    assert not participant_may_send(share) and not watcher_may_send(share)


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    instance = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield instance
    finally:
        instance.stop()


def test_the_websocket_subprotocol_names_the_version(server: viser.ViserServer) -> None:
    url = f"ws://127.0.0.1:{server.get_port()}"
    protocol = f"viser-v{viser.__version__}"
    with connect(url, subprotocols=[protocol], open_timeout=30) as ws:  # type: ignore[list-item]
        assert ws.subprotocol == protocol
        assert isinstance(ws.recv(timeout=30), bytes)
    with (
        connect(url, subprotocols=["viser-v0.0.0"], open_timeout=30) as ws,  # type: ignore[list-item]
        pytest.raises(ConnectionClosed) as closed,
    ):
        while True:
            ws.recv(timeout=30)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1002


def test_the_gui_internals_the_tests_read(server: viser.ViserServer) -> None:
    slider = server.gui.add_slider(
        "Flying height (m)", min=5.0, max=80.0, step=1.0, initial_value=20.0
    )
    uuid = slider._impl.uuid
    assert isinstance(uuid, str)
    assert server.gui._gui_input_handle_from_uuid[uuid] is slider
    assert slider.label == "Flying height (m)"


def test_the_scene_internals_the_tests_read(server: viser.ViserServer) -> None:
    grid = server.scene.add_grid("/contract/grid", cell_size=10.0)
    assert server.scene._handle_from_node_name["/contract/grid"] is grid
    assert grid.cell_size == 10.0


def test_the_share_tunnel_is_reached_through_request_share_url() -> None:
    assert callable(viser.ViserServer.request_share_url)
    source = Path(viser.__file__).with_name("_viser.py").read_text(encoding="utf-8")
    assert "self.request_share_url(" in source
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        server.gui.configure_theme(show_share_button=False)
    finally:
        server.stop()
