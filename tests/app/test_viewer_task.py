"""What the 3D view draws of the task and of the swarm's readability, and when it sends
it: victims, the searched area, the route ahead, the drones' size at a distance, the
formation's links, the clearance and the ghost; read by a websocket client of a real
viser server (as :mod:`tests.app.test_viewer_frames`), the task from a real mission."""

from __future__ import annotations

import concurrent.futures
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import viser
from websockets.sync.client import connect

from app.loadtest import camera_message
from app.services.runner import task_view
from app.services.types import TaskView
from app.viewer import task as task_module
from app.viewer.clearance import SHOW_BELOW_M, Obstacles
from app.viewer.meshes import QUAD_SPAN_M
from app.viewer.scene import GHOST_RGB, GHOST_SIZE, NO_OVERLAP, SessionViewer
from app.viewer.swarm import (
    MAX_DRONE_SCALE,
    MIN_DRONE_PX,
    SCALE_STEP,
    drone_scale,
    neighbour_links,
)
from app.viewer.task import (
    COVERAGE_PERIOD_WALL_S,
    SEARCHED_RGBA,
    VICTIM_FOUND_RGB,
    VICTIM_UNFOUND_RGB,
    searched_image,
)
from sim.behaviour import DEFAULT
from sim.mission import Mission
from sim.protocols import FixedPreference, NoGuidance
from sim.records import MissionConfig, SwarmSnapshot
from sim.site import Site, generate_site
from tests.app.conftest import wait_for
from tests.app.test_scene_drawing import NUM_DRONES, swarm_snapshot
from tests.app.test_viewer_frames import Page, _updated

pytestmark = pytest.mark.fast

SITE = generate_site(0, scene_types=("city_block", "lake", "park"))


class TaskPage(Page):
    """A :class:`Page` that can also run anything on the view's event loop."""

    def run(self, action: Callable[[], Any]) -> list[dict[str, Any]]:
        server: viser.ViserServer = self.view._server
        done: concurrent.futures.Future[None] = concurrent.futures.Future()

        def call() -> None:
            try:
                with server.atomic():
                    action()
                done.set_result(None)
            except BaseException as exc:
                done.set_exception(exc)

        server.get_event_loop().call_soon_threadsafe(call)
        done.result(timeout=30)
        return self.received_until_marker()


@pytest.fixture
def page() -> Iterator[TaskPage]:
    view = SessionViewer(SITE, NUM_DRONES)
    view._overlays.follow.value = False
    protocol = f"viser-v{viser.__version__}"
    try:
        with connect(
            f"ws://127.0.0.1:{view.port}",
            subprotocols=[protocol],  # type: ignore[list-item]
            open_timeout=30,
        ) as ws:
            ws.send(camera_message())
            wait_for(lambda: len(view._server.get_clients()) == 1, timeout_s=30, what="client")
            client = TaskPage(view, ws)
            client.received_until_marker()
            yield client
    finally:
        view.close()


def _task(site: Site, *, seen_cells: int = 0, found: int = 0) -> TaskView:
    n = 100
    seen = np.zeros((n, n), dtype=bool)
    seen.ravel()[:seen_cells] = True
    victims = np.zeros(len(site.victims_m), dtype=bool)
    victims[:found] = True
    route = np.array([[50.0, 50.0], [350.0, 50.0], [350.0, 90.0]])
    return TaskView(seen=seen, cell_m=4.0, victims_found=victims, route_ahead_m=route)


def _show(page: TaskPage, task: TaskView, now_s: float) -> list[dict[str, Any]]:
    return page.run(lambda: page.view._task.show(task, now_s))


def test_victims_are_red_pins_until_found_then_green_sent_once(page: TaskPage) -> None:
    victims = page.view._task.victims
    assert len(SITE.victims_m) > 0
    np.testing.assert_allclose(victims.batched_positions, SITE.victims_m, atol=1e-3)
    assert {tuple(int(c) for c in rgb) for rgb in victims.batched_colors} == {VICTIM_UNFOUND_RGB}
    first = _show(page, _task(SITE, found=2), now_s=100.0)
    assert ("/task/victims", "batched_colors") in _updated(first)
    colours = [tuple(int(c) for c in rgb) for rgb in victims.batched_colors]
    assert colours[:2] == [VICTIM_FOUND_RGB] * 2
    assert set(colours[2:]) == {VICTIM_UNFOUND_RGB}
    again = _show(page, _task(SITE, found=2), now_s=200.0)
    assert ("/task/victims", "batched_colors") not in _updated(again), "unchanged: not sent"


def test_the_searched_area_is_one_image_sent_at_most_every_period(page: TaskPage) -> None:
    start = time.monotonic()  # frames flush on the real clock
    first = _show(page, _task(SITE, seen_cells=300), now_s=start)
    images = [m for m in first if m.get("type") == "ImageMessage"]
    assert [m["name"] for m in images] == ["/task/searched"]
    assert len(images[0]["props"]["_data"]) < 4096, "a small PNG, a pixel per cell"
    soon = _show(page, _task(SITE, seen_cells=400), now_s=start + COVERAGE_PERIOD_WALL_S / 4)
    assert ("/task/searched", "_data") not in _updated(soon), "within the period: it waits"
    frame = page.draw(swarm_snapshot((2.0, 0.0, 0.0)))
    assert ("/task/searched", "_data") not in _updated(frame)
    later = page.run(lambda: page.view._task.flush(start + COVERAGE_PERIOD_WALL_S))
    assert ("/task/searched", "_data") in _updated(later), "the waiting coverage goes out"
    same = _show(page, _task(SITE, seen_cells=400), now_s=start + 10 * COVERAGE_PERIOD_WALL_S)
    assert ("/task/searched", "_data") not in _updated(same), "unchanged: nothing sent"
    searched = page.view._task.searched
    assert searched.render_width == searched.render_height == SITE.size_m
    assert searched.position[2] == pytest.approx(SITE.water_level_m + task_module.COVERAGE_LIFT_M)


def test_the_searched_image_has_a_pixel_per_cell_south_row_first() -> None:
    seen = np.zeros((4, 4), dtype=bool)
    seen[0, 3] = True  # the south-east cell (row from y, column from x)
    image = searched_image(seen)
    assert image.shape == (4, 4, 4) and image.dtype == np.uint8
    assert tuple(image[0, 3]) == SEARCHED_RGBA
    assert image[..., 3].sum() == SEARCHED_RGBA[3], "clear where nothing was seen"


def test_the_route_ahead_is_sent_when_a_goal_is_reached(page: TaskPage) -> None:
    task = _task(SITE)
    first = _show(page, task, now_s=100.0)
    assert any(m.get("name") == "/task/route" for m in first)
    points = page.view._task.route.points
    assert points.shape == (2, 2, 3)
    assert np.all(points[..., 2] == pytest.approx(SITE.water_level_m + task_module.ROUTE_LIFT_M))
    assert not any(m.get("name") == "/task/route" for m in _show(page, task, now_s=101.0))
    reached = replace(task, route_ahead_m=task.route_ahead_m[1:])
    assert any(m.get("name") == "/task/route" for m in _show(page, reached, now_s=102.0))


def test_a_drone_keeps_its_minimum_size_on_screen() -> None:
    fov, height = 1.3, 720.0
    assert drone_scale(10.0, fov, height) == 1.0, "near: its own size"
    far = drone_scale(200.0, fov, height)
    metres_per_px = 2 * 200.0 * np.tan(fov / 2) / height
    assert far * QUAD_SPAN_M / metres_per_px == pytest.approx(MIN_DRONE_PX)
    assert drone_scale(200.0, fov, 300.0) > far, "a smaller view: larger drones"
    assert drone_scale(1e6, fov, height) == MAX_DRONE_SCALE


def test_the_drones_grow_with_the_cameras_distance_in_steps(page: TaskPage) -> None:
    close = swarm_snapshot((2.0, 0.0, 0.0))  # 6 m apart
    wide = close.positions_m * np.array([5.0, 1.0, 1.0]) - np.array([400.0, 0.0, 0.0])
    snapshot = replace(close, positions_m=wide, slots_m=wide)  # 30 m apart
    camera = next(iter(page.view._server.get_clients().values())).camera
    page.run(lambda: setattr(camera, "position", (-60.0, -60.0, 160.0)))  # far back
    first = page.draw(snapshot)
    scale = page.view._swarm.scale
    distance = float(np.linalg.norm(np.asarray(camera.position) - snapshot.positions_m.mean(0)))
    assert scale == pytest.approx(drone_scale(distance, camera.fov, camera.image_height))
    assert scale > 1.0, "the test camera sits far from the swarm"
    assert ("/swarm/drones", "batched_scales") in _updated(first)
    assert ("/task/victims", "batched_scales") in _updated(first), "the pins grow alike"
    nudged = replace(snapshot, positions_m=snapshot.positions_m + np.array([0.5, 0.0, 0.0]))
    assert ("/swarm/drones", "batched_scales") not in _updated(page.draw(nudged))
    page.draw(close)
    drawn_m = page.view._swarm.scale * QUAD_SPAN_M
    assert drawn_m <= NO_OVERLAP * 6.0 * SCALE_STEP, "never so large that neighbours merge"


def test_neighbour_links_follow_the_formation() -> None:
    column = np.array([[0.0, 10.0 * i, 0.0] for i in range(5)])
    assert sorted(map(tuple, neighbour_links(column).tolist())) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    wedge = np.array([[0, 0, 0], [-5, -5, 0], [5, -5, 0], [-10, -10, 0], [10, -10, 0]], float)
    links = {frozenset(p) for p in neighbour_links(wedge).tolist()}
    assert links == {frozenset(p) for p in [(0, 1), (0, 2), (1, 3), (2, 4)]}, "a V"
    assert neighbour_links(column[:1]).shape == (0, 2)


def _near_a_building(snapshot: SwarmSnapshot, gap_m: float) -> SwarmSnapshot:
    building = next(b for b in SITE.bodies if b.kind == "building" and b.shape == "box")
    x = building.center_m[0] + building.half_extents_m[0] + gap_m
    y, z = building.center_m[1], building.center_m[2]
    positions = np.array([[x + 10.0 * i, y, z] for i in range(NUM_DRONES)])
    return replace(snapshot, positions_m=positions, slots_m=positions)


def test_the_clearance_is_drawn_only_while_small(page: TaskPage) -> None:
    base = swarm_snapshot((2.0, 0.0, 0.0))
    found = Obstacles(SITE).nearest(_near_a_building(base, 3.0).positions_m)
    assert found is not None and found[2] <= 3.0 + 1e-6
    near = page.draw(_near_a_building(base, 3.0))
    assert any(m.get("name") == "/swarm/clearance" for m in near)
    marker = page.view._clearance
    assert marker.shown_m is not None and marker.shown_m <= 3.0
    assert marker.label.text.endswith(" m")
    high = _near_a_building(base, 3.0)
    far = replace(high, positions_m=high.positions_m + np.array([0.0, 0.0, 150.0]))
    assert (Obstacles(SITE).nearest(far.positions_m) or (0, None, 0.0))[2] >= SHOW_BELOW_M
    hidden = {
        m["name"]
        for m in page.draw(far)
        if m.get("type") == "SetSceneNodeVisibilityMessage" and not m["visible"]
    }
    assert hidden == {"/swarm/clearance", "/swarm/clearance_label"}, "hidden once"
    assert marker.shown_m is None
    again = replace(far, positions_m=far.positions_m + np.array([1.0, 0.0, 0.0]))
    sent = {str(m.get("name")) for m in page.draw(again)}
    assert not any(name.startswith("/swarm/clearance") for name in sent), "far: nothing"


def test_the_ghost_is_bright_large_and_linked_at_the_height_asked(page: TaskPage) -> None:
    from app.services.types import PendingQuery
    from sim.protocols import GuidanceQuery

    page.draw(swarm_snapshot((2.0, 0.0, 0.0)))
    query = PendingQuery("q1", GuidanceQuery.__new__(GuidanceQuery))
    page.run(lambda: page.view.show_prompt(query))
    wanted = replace(DEFAULT, formation=0.7, inner_m=12.0, height_m=30.0)
    drawn = page.run(lambda: page.view.show_ghost("q1", wanted))
    names = {m.get("name") for m in drawn}
    assert {"/swarm/ghost", "/swarm/ghost_links"} <= names
    ghost = page.view._ghost
    assert ghost.opacity is None, "opaque: not hidden behind the region's see-through walls"
    assert tuple(int(c) for c in np.asarray(ghost.batched_colors).reshape(-1, 3)[0]) == GHOST_RGB
    assert np.all(ghost.batched_scales >= GHOST_SIZE * page.view._swarm.scale - 1e-6)
    assert np.all(ghost.batched_positions[:, 2] == pytest.approx(SITE.water_level_m + 30.0))
    assert page.view._ghost_links.points.shape == (NUM_DRONES - 1, 2, 3)
    page.run(page.view.clear_prompt)
    assert page.view._ghost is None and page.view._ghost_links is None


def test_the_runner_hands_the_view_a_real_missions_task() -> None:
    config = MissionConfig(num_drones=3, scene_types=("park", "lake"), seed=3)
    states = []
    mission = Mission(config, FixedPreference(DEFAULT), NoGuidance())
    try:
        mission.run(duration_s=6.0)
        states.append(mission.export_state())
    finally:
        mission.close()
    task = task_view(states[0])
    assert task.seen.any(), "the drones have seen some of the site"
    assert task.cell_m == pytest.approx(4.0)
    assert task.victims_found.shape == (len(mission.site.victims_m),)
    assert task.route_ahead_m.ndim == 2 and task.route_ahead_m.shape[1] == 2
    assert len(task.route_ahead_m) >= 1


def test_the_nearest_obstacle_agrees_with_all_bodies_searched() -> None:
    near = Obstacles(SITE)
    rng = np.random.default_rng(7)
    for _ in range(200):
        centre = rng.uniform(20.0, 380.0, 2)
        points = np.column_stack(
            [centre + rng.normal(0.0, 10.0, (NUM_DRONES, 2)), rng.uniform(2.0, 40.0, NUM_DRONES)]
        )
        found = near.nearest(points)
        everything = Obstacles(SITE)
        everything._near_at = (points[:, :2].mean(axis=0), np.inf)  # every body kept
        truth = everything.nearest(points)
        if truth is not None and truth[2] < SHOW_BELOW_M:  # near: the same body found
            assert found is not None and found[2] == pytest.approx(truth[2])
        else:  # every body at least SHOW_BELOW_M away: nothing to draw
            assert found is None or found[2] >= SHOW_BELOW_M


def test_a_waiting_searched_area_goes_out_without_frames(page: TaskPage) -> None:
    view = page.view
    view.show_task(time.monotonic(), _task(SITE, seen_cells=100))
    wait_for(lambda: view._task.searched is not None, timeout_s=10, what="the first image")
    page.received_until_marker()
    view.show_task(time.monotonic(), _task(SITE, seen_cells=200))  # the swarm then hovers
    time.sleep(0.3)
    assert ("/task/searched", "_data") not in _updated(page.received_until_marker())
    time.sleep(COVERAGE_PERIOD_WALL_S)
    assert ("/task/searched", "_data") in _updated(page.received_until_marker())
