"""What one frame of the 3D view sends: only what changed beyond its tolerance, read by a
websocket client of the session's viser server the way a page receives it."""

from __future__ import annotations

import concurrent.futures
import itertools
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

from app.loadtest import camera_message
from app.viewer import overlays
from app.viewer.cpu_bench import frame_messages
from app.viewer.overlays import SLOT_TOLERANCE_M
from app.viewer.scene import PATH_TOLERANCE_M, SessionViewer
from app.viewer.swarm import HEADING_TOLERANCE_RAD, POSITION_TOLERANCE_M, differs
from sim.records import SwarmSnapshot
from sim.site import generate_site
from tests.app.conftest import wait_for
from tests.app.test_scene_drawing import NUM_DRONES, swarm_snapshot

pytestmark = pytest.mark.fast

_markers = itertools.count()


class Page:
    """One websocket client of a view: what it received, message by message."""

    def __init__(self, view: SessionViewer, ws: ClientConnection) -> None:
        self.view = view
        self.ws = ws
        self.decompressor = zstandard.ZstdDecompressor()

    def draw(self, snapshot: SwarmSnapshot) -> list[dict[str, Any]]:
        """Draw ``snapshot`` on viser's loop (as :meth:`SessionViewer.update` does) and
        return every message the page received for it."""
        server: viser.ViserServer = self.view._server
        done: concurrent.futures.Future[None] = concurrent.futures.Future()

        def run() -> None:
            try:
                self.view.draw(snapshot)
                done.set_result(None)
            except BaseException as exc:
                done.set_exception(exc)

        server.get_event_loop().call_soon_threadsafe(run)
        done.result(timeout=30)
        return self.received_until_marker()

    def received_until_marker(self) -> list[dict[str, Any]]:
        """Messages up to a marker node added now (messages arrive in order)."""
        marker = f"/test/marker{next(_markers)}"
        self.view._server.scene.add_frame(marker, show_axes=False)
        received: list[dict[str, Any]] = []
        while True:
            frame = self.ws.recv(timeout=30)
            assert isinstance(frame, bytes)
            for message in frame_messages(frame, self.decompressor):
                if message.get("name") == marker:
                    return received
                if not str(message.get("name", "")).startswith("/test/"):
                    received.append(message)


def _updated(messages: list[dict[str, Any]]) -> set[tuple[str, str]]:
    """``(node, property)`` of every scene-node update among ``messages``."""
    return {
        (m["name"], key)
        for m in messages
        if m.get("type") == "SceneNodeUpdateMessage"
        for key in m["updates"]
    }


@pytest.fixture
def page() -> Iterator[Page]:
    site = generate_site(0, scene_types=("city_block", "lake", "park"))
    view = SessionViewer(site, NUM_DRONES)
    view._overlays.follow.value = False  # this file does not test the camera
    url = f"ws://127.0.0.1:{view.port}"
    protocol = f"viser-v{viser.__version__}"
    try:
        with connect(url, subprotocols=[protocol], open_timeout=30) as ws:  # type: ignore[list-item]
            ws.send(camera_message())
            wait_for(lambda: len(view._server.get_clients()) == 1, timeout_s=30, what="client")
            client = Page(view, ws)
            client.received_until_marker()  # the site and the scene so far
            yield client
    finally:
        view.close()


def _east(metres: float) -> np.ndarray:
    return np.array([metres, 0.0, 0.0])


def _snapshot() -> SwarmSnapshot:
    return swarm_snapshot((2.0, 0.0, 0.0))


def test_an_unchanged_frame_sends_nothing(page: Page) -> None:
    first = _updated(page.draw(_snapshot()))
    assert ("/swarm/drones", "batched_positions") in first
    assert page.draw(_snapshot()) == [], "the same swarm again: nothing to send"
    still = replace(_snapshot(), sim_time_s=3.05)
    assert page.draw(still) == [], "a hovering swarm sends nothing"


def test_the_drones_move_together_beyond_their_tolerance(page: Page) -> None:
    page.draw(_snapshot())
    base = _snapshot()
    nudged = replace(base, positions_m=base.positions_m + 0.5 * POSITION_TOLERANCE_M)
    assert page.draw(nudged) == []
    moved = replace(base, positions_m=base.positions_m + _east(2 * POSITION_TOLERANCE_M))
    assert _updated(page.draw(moved)) == {
        ("/swarm/drones", "batched_positions"),
        ("/swarm/noses", "batched_positions"),
        ("/swarm/shadows", "batched_positions"),
        ("/swarm/drop_lines", "points"),
    }


def test_a_turn_is_sent_beyond_its_tolerance_and_never_drifts(page: Page) -> None:
    page.draw(_snapshot())
    base = _snapshot()
    speed = 2.0
    sent: set[tuple[str, str]] = set()
    # turning by less than the tolerance each frame: the turns add up and are sent
    for k in range(1, 6):
        yaw = 0.6 * HEADING_TOLERANCE_RAD * k
        velocity = (speed * np.cos(yaw), speed * np.sin(yaw), 0.0)
        turned = replace(base, velocities_mps=np.tile(velocity, (NUM_DRONES, 1)))
        updates = _updated(page.draw(turned))
        if k == 1:
            assert updates == set(), "less than the tolerance from the heading drawn"
        sent |= updates
    assert {("/swarm/drones", "batched_wxyzs"), ("/swarm/noses", "batched_wxyzs")} <= sent
    drawn = page.view._swarm.noses.batched_wxyzs
    drawn_yaw = 2.0 * np.arctan2(drawn[:, 3], drawn[:, 0])
    assert np.all(np.abs(drawn_yaw - 0.6 * HEADING_TOLERANCE_RAD * 5) <= HEADING_TOLERANCE_RAD)


def test_the_path_is_sent_when_it_changed_only(page: Page) -> None:
    page.draw(_snapshot())
    base = _snapshot()
    path = base.path_m.copy()
    path[0, 0] += 0.5 * PATH_TOLERANCE_M  # the carrot crept on
    assert ("/swarm/path", "points") not in _updated(page.draw(replace(base, path_m=path)))
    path[0, 0] += PATH_TOLERANCE_M
    assert ("/swarm/path", "points") in _updated(page.draw(replace(base, path_m=path)))
    np.testing.assert_allclose(page.view._path.points[0, 0], path[0], atol=1e-4)
    shorter = path[1:]  # a waypoint passed: another number of points
    assert ("/swarm/path", "points") in _updated(page.draw(replace(base, path_m=shorter)))
    assert page.view._path.points.shape == (1, 2, 3)


def test_the_slots_and_region_are_sent_when_they_changed_only(page: Page) -> None:
    page.draw(_snapshot())
    base = _snapshot()
    crept = replace(base, slots_m=base.slots_m + _east(0.5 * SLOT_TOLERANCE_M))
    assert page.draw(crept) == []
    slid = replace(base, slots_m=base.slots_m + _east(2 * SLOT_TOLERANCE_M))
    assert _updated(page.draw(slid)) == {("/swarm/slots", "points")}
    region = base.region_xy_m + _east(3.0)[:2]  # a new decision's region, same corners
    updates = _updated(page.draw(replace(slid, region_xy_m=region)))
    assert updates == {("/swarm/region", "vertices"), ("/swarm/region_outline", "points")}
    np.testing.assert_allclose(page.view._overlays._region_handle.vertices[0, :2], region[0])
    triangle = region[:3]  # another number of corners: a new mesh
    messages = page.draw(replace(slid, region_xy_m=triangle))
    assert any(m.get("type") == "MeshMessage" and m["name"] == "/swarm/region" for m in messages)


def test_differs_compares_with_what_was_sent() -> None:
    sent = np.zeros((2, 3))
    assert differs(None, sent, 0.1)
    assert differs(sent, np.zeros((3, 3)), 0.1)
    assert not differs(sent, sent + 0.05, 0.1)
    assert differs(sent, sent + np.array([[0.0, 0.0, 0.0], [0.0, 0.2, 0.0]]), 0.1)
    with pytest.raises(ValueError, match="tolerance"):
        differs(sent, sent, -1.0)


def test_the_cpu_bench_measures_a_real_view() -> None:
    from app.viewer.cpu_bench import measure

    result = measure(seconds=0.5, warmup_s=0.25)
    assert result["frames"] == 10
    assert result["view_cpu_ms_per_frame"] > 0 and result["mission_cpu_ms_per_frame"] > 0
    assert result["messages_per_frame"] >= 4, "the drones, noses, shadows and lines move"
    assert result["view_kib_per_frame"] > 0 and result["websocket_frames_per_frame"] >= 1


def test_the_trail_redraws_only_its_newest_piece_and_drops_its_oldest(
    page: Page, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(overlays, "RIBBON_CHUNK", 3)
    monkeypatch.setattr(overlays, "RIBBON_POINTS", 9)
    base = _snapshot()
    touched: list[set[str]] = []
    removed: list[str] = []
    for k in range(16):
        moved = replace(
            base,
            positions_m=base.positions_m + _east(5.0 * k),
            sim_time_s=base.sim_time_s + k * overlays.RIBBON_PERIOD_S,
        )
        messages = page.draw(moved)
        trail = {
            str(m["name"]) for m in messages if str(m.get("name", "")).startswith("/swarm/trail/")
        }
        touched.append(trail)
        removed += [str(m["name"]) for m in messages if m.get("type") == "RemoveSceneNodeMessage"]
    assert touched[0] == set(), "one point is no trail yet"
    assert all(len(names) <= 2 for names in touched[1:]), touched  # the newest, or the oldest goes
    drawn = page.view._overlays._pieces
    assert 1 <= len(drawn) <= 3
    for older, newer in itertools.pairwise(drawn):
        assert len(older.points) == 4, "a full piece holds RIBBON_CHUNK segments"
        assert np.array_equal(older.points[-1][0], newer.points[0][0]), "the pieces join"
    assert removed and all(name.startswith("/swarm/trail/") for name in removed)
    assert len(removed) + len(drawn) == len(set().union(*touched)), "each piece drawn once"
