"""A session's 3D view: its own viser server on a private address (127.0.0.1, or the Ray
node's own address when the session runs on a worker), drawn from the sim's site.

The server is never public: FastAPI serves the viser client page under the
session's URL and proxies the websocket here (:mod:`app.viewer.proxy`).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.services.types import PendingQuery, TaskView, ViewFrame
from app.viewer.clearance import ClearanceMarker
from app.viewer.framing import CAMERA_OFFSET_M, framing_distance, project
from app.viewer.meshes import QUAD_SPAN_M, drone
from app.viewer.overlays import SwarmOverlays
from app.viewer.site_drawing import draw_site
from app.viewer.swarm import SwarmMarkers, differs, drone_scale, neighbour_links
from app.viewer.task import TaskLayer
from sim.behaviour import Behaviour
from sim.formations import nearest_prototype, prototype_offsets
from sim.records import SwarmSnapshot
from sim.site import Site

logger = logging.getLogger(__name__)

PATH_RGB = (255, 205, 60)
"""The planned path's colour (a thin amber line: visible, not dominant)."""
PATH_TOLERANCE_M = 0.5
"""The path is redrawn when a point of it is this far from where it was drawn (its first
point, the carrot the swarm follows, moves with the swarm) or it has another number of
points: a line a fraction of a metre behind the carrot, never more."""


@dataclass(frozen=True)
class GhostShown:
    """The formation ghost a view draws: prototype, spacing, height and its drones."""

    prototype: str
    inner_m: float
    height_m: float
    positions_m: NDArray[np.float64]


GHOST_RGB = (0, 235, 255)
GHOST_SIZE = 1.3
"""The ghost formation: bright cyan quadcopters, opaque (a see-through ghost was hidden
behind the region's faint walls, drawn before it), a third larger than the real
(warm-coloured) drones at the same camera distance, their neighbours linked by thick cyan
lines, so that the shape asked for reads at the camera's distance."""
GHOST_LINK_PX = 5.0


NO_OVERLAP = 0.8
"""A drone is drawn at most this share of the spacing between neighbours across."""


def free_port(host: str) -> int:
    """A TCP port on ``host`` that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class SessionViewer:
    """The viser server of one session and the scene in it.

    Args:
        site: the flood site to draw.
        num_drones: how many drones to draw.
        host: interface to bind (loopback).
        title: label at the top of the panel.
    """

    def __init__(
        self,
        site: Site,
        num_drones: int,
        *,
        host: str = "127.0.0.1",
        title: str = "PLBA swarm",
    ) -> None:
        self._server = viser.ViserServer(
            host=host, port=free_port(host), label=title, verbose=False
        )
        self.host = host
        self.port = int(self._server.get_port())
        # viser's Share button would open a public tunnel to this unauthenticated
        # server; hide it (the relay drops the request in any case).
        self._server.gui.configure_theme(show_share_button=False)
        self._lock = threading.Lock()
        self._open_query: str | None = None
        self._ghost: Any = None
        self._ghost_links: Any = None
        self.ghost: GhostShown | None = None
        """The ghost drawn now (None when there is none)."""
        self._num_drones = num_drones
        self._server.scene.set_up_direction("+z")
        self._draw_site(site)
        self._water_m = float(site.water_level_m)
        self._swarm = SwarmMarkers(self._server, num_drones, site.water_level_m)
        self._task = TaskLayer(self._server, site)
        self._flush_scheduled = False
        self._clearance = ClearanceMarker(self._server, site)
        self._path: Any = None
        self._centre_m = np.array([site.size_m / 2.0, site.size_m / 2.0, 20.0])
        self._extent_m = 0.0
        self._spacing_m = np.inf
        self._overlays = SwarmOverlays(self._server)
        self._server.on_client_connect(self._on_connect)

    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` where its viser server listens."""
        return self.host, self.port

    def _draw_site(self, site: Site) -> None:
        """The site once: lights, ground, water, bodies, flood line and the 10 m grid
        (:func:`app.viewer.site_drawing.draw_site`)."""
        draw_site(self._server.scene, site)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """Point a new viewer's camera at the swarm, from behind and above (as near as
        :meth:`show_prompt` brings it while a question is open)."""
        client.camera.up_direction = (0.0, 0.0, 1.0)
        centre = self._centre_m
        offset = CAMERA_OFFSET_M
        if self._open_query is not None:  # a question opened before this viewer came
            framing = self._framing_distance(float(client.camera.fov))
            offset = offset * min(1.0, framing / float(np.linalg.norm(offset)))
        client.camera.position = tuple(centre + offset)
        client.camera.look_at = tuple(centre)
        client.camera.on_update(self._camera_moved)

    def _camera_moved(self, camera: viser.CameraHandle) -> None:
        """A viewer zoomed, orbited or resized its view: resize the drones for it, also
        while no frame comes (the swarm hovers while a question is open)."""
        with contextlib.suppress(RuntimeError):  # the server has stopped
            self._server.get_event_loop().call_soon_threadsafe(self._rescale_logged)

    def _rescale_logged(self) -> None:
        try:
            with self._server.atomic():
                self._rescale()
        except Exception:
            logger.exception("resizing the drones failed")

    # --- SessionView ---------------------------------------------------------------------

    def update(self, frames: Sequence[ViewFrame]) -> None:
        """Draw each ``(wall time, snapshot)`` frame at its time (at once when it has
        passed), on viser's own event loop thread; returns at once.

        Not on the caller's (the mission's) thread: viser 1.1.1 sets an asyncio event
        from whichever thread queues a message, which races its event loop when that is
        another thread ("deque mutated during iteration"); on its own loop it cannot.
        The times are ``time.monotonic()``."""
        with contextlib.suppress(RuntimeError):  # the server has stopped: nothing to draw
            self._server.get_event_loop().call_soon_threadsafe(self._schedule, list(frames))

    def _schedule(self, frames: list[ViewFrame]) -> None:
        loop = self._server.get_event_loop()
        now = time.monotonic()
        for at_s, snapshot in frames:
            if at_s <= now:
                self._draw_logged(snapshot)
            else:  # in the loop's own clock, whichever loop it is
                loop.call_later(at_s - now, self._draw_logged, snapshot)

    def show_task(self, at_wall_s: float, task: TaskView) -> None:
        """Draw ``task`` (victims, searched area, route ahead; :mod:`app.viewer.task`) at
        ``at_wall_s`` (``time.monotonic()``), on viser's event loop; returns at once."""
        with contextlib.suppress(RuntimeError):  # the server has stopped
            loop = self._server.get_event_loop()
            delay = max(0.0, at_wall_s - time.monotonic())
            loop.call_soon_threadsafe(loop.call_later, delay, self._show_task_logged, task)

    def _show_task_logged(self, task: TaskView) -> None:
        try:
            with self._server.atomic():
                self._task.show(task, time.monotonic())
            self._flush_task_later()
        except Exception:
            logger.exception("drawing the task failed")

    def _flush_task_later(self) -> None:
        """The searched area that waits for its period goes out then, also when no frame
        comes to send it (the swarm hovers while a question is open)."""
        due = self._task.due_in_s(time.monotonic())
        if due is not None and not self._flush_scheduled:
            self._flush_scheduled = True
            self._server.get_event_loop().call_later(due + 0.01, self._flush_task)

    def _flush_task(self) -> None:
        self._flush_scheduled = False
        try:
            with self._server.atomic():
                self._task.flush(time.monotonic())
            self._flush_task_later()
        except Exception:
            logger.exception("drawing the searched area failed")

    def _draw_logged(self, snapshot: SwarmSnapshot) -> None:
        try:
            self.draw(snapshot)
        except Exception:
            logger.exception("drawing the swarm failed")

    def draw(self, snapshot: SwarmSnapshot) -> None:
        """Move the drones and redraw the planned path (where it moved more than
        :data:`PATH_TOLERANCE_M`), now, on the calling thread.

        In one atomic block of the server: viser wakes its event loop once for the
        frame's messages (outside one, once for each), and a viewer applies them
        together (the drones, their shadows and lines move in the same frame)."""
        with self._server.atomic():
            positions = np.asarray(snapshot.positions_m, dtype=np.float64)
            self._centre_m = positions.mean(axis=0)
            self._extent_m = float(np.ptp(positions[:, :2], axis=0).max(initial=0.0))
            slots = np.asarray(snapshot.slots_m, dtype=np.float64)
            if len(slots) >= 2:
                pairs = neighbour_links(slots)
                gaps = np.linalg.norm(slots[pairs[:, 0], :2] - slots[pairs[:, 1], :2], axis=1)
                self._spacing_m = float(gaps.min())
            self._rescale()
            self._swarm.update(snapshot.positions_m, snapshot.velocities_mps, snapshot.slots_m)
            self._clearance.update(snapshot.positions_m)
            self._task.flush(time.monotonic())
            path = np.asarray(snapshot.path_m, dtype=np.float32)
            if len(path) >= 2:
                segments = np.stack([path[:-1], path[1:]], axis=1)
                if self._path is None:
                    self._path = self._server.scene.add_line_segments(
                        "/swarm/path", points=segments, colors=PATH_RGB, thickness=0.35
                    )
                elif differs(self._path.points, segments, PATH_TOLERANCE_M):
                    self._path.points = segments
            self._overlays.update(snapshot, time.monotonic())

    def _rescale(self) -> None:
        """Size the drones, victims and ghost for the farthest viewer's camera
        (:func:`app.viewer.swarm.drone_scale`), but no larger than :data:`NO_OVERLAP` of
        the spacing between neighbours: sent only when the scale moves by a step."""
        # drawn no larger than most of the gap to their neighbours: they never merge
        fits = max(1.0, NO_OVERLAP * self._spacing_m / QUAD_SPAN_M)
        scales = [
            drone_scale(
                float(np.linalg.norm(np.asarray(c.camera.position) - self._centre_m)),
                float(c.camera.fov),
                float(c.camera.image_height),
            )
            for c in self._server.get_clients().values()
            if np.all(np.isfinite(c.camera.position))
        ]
        if scales and self._swarm.set_scale(min(max(scales), fits)):
            self._task.set_scale(self._swarm.scale)
            with self._lock:
                if self._ghost is not None:
                    self._ghost.batched_scales = self._ghost_scales(self._num_drones)

    def _framing_distance(self, fov_rad: float) -> float:
        return framing_distance(self._extent_m, fov_rad)

    def _ghost_scales(self, n: int) -> NDArray[np.float32]:
        return np.full((n, 3), GHOST_SIZE * self._swarm.scale, dtype=np.float32)

    def show_prompt(self, query: PendingQuery) -> None:
        """A question is open: the participant answers it in the page's panel beside
        this view (``frontend/session.html``, over REST), never in a form over the
        scene. The view keeps each camera's direction and aims it at the swarm, no
        farther than :func:`app.viewer.framing.framing_distance`, so the swarm stays framed and
        readable while the page makes room for the panel; ghosts of the
        formation being chosen may be drawn for this query (:meth:`show_ghost`)."""
        with self._lock:
            self._clear_ghost_locked()
            self._open_query = query.query_id
        centre = self._centre_m
        for client in self._server.get_clients().values():
            camera = client.camera
            offset = np.asarray(camera.position, dtype=np.float64) - np.asarray(
                camera.look_at, dtype=np.float64
            )
            if not np.all(np.isfinite(offset)) or np.linalg.norm(offset) < 1.0:
                offset = CAMERA_OFFSET_M
            distance = float(np.linalg.norm(offset))
            framing = self._framing_distance(float(camera.fov))
            if distance > framing:  # near enough to judge the swarm by
                offset = offset * (framing / distance)
            with client.atomic():
                camera.position = tuple(centre + offset)
                camera.look_at = tuple(centre)

    def show_ghost(self, query_id: str, preferred: Behaviour) -> bool:
        """Draw the formation ``preferred`` asks for (its prototype, spacing and height
        over the water) around the swarm's centre while ``query_id`` is open, as bright
        cyan drones with links (:data:`GHOST_RGB`); False (nothing drawn) when it is not
        the open question."""
        name = nearest_prototype(preferred.formation)
        offsets = prototype_offsets(name, self._num_drones) * preferred.inner_m
        centre = self._centre_m
        positions = np.column_stack(
            [
                centre[0] + offsets[:, 0],
                centre[1] + offsets[:, 1],
                np.full(len(offsets), self._water_m + preferred.height_m),
            ]
        )
        links = positions[neighbour_links(positions)].astype(np.float32)
        with self._lock:
            if self._open_query != query_id:
                return False
            if self._ghost is None:
                vertices, faces = drone()
                self._ghost = self._server.scene.add_batched_meshes_simple(
                    "/swarm/ghost",
                    vertices=vertices,
                    faces=faces,
                    batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(positions), 1)),
                    batched_positions=positions.astype(np.float32),
                    batched_scales=self._ghost_scales(len(positions)),
                    batched_colors=GHOST_RGB,
                    lod="off",
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                )
                self._ghost_links = self._server.scene.add_line_segments(
                    "/swarm/ghost_links",
                    points=links,
                    colors=GHOST_RGB,
                    thickness=GHOST_LINK_PX,
                    thickness_units="screen",
                )
            else:
                self._ghost.batched_positions = positions.astype(np.float32)
                self._ghost_links.points = links
            self.ghost = GhostShown(name, preferred.inner_m, preferred.height_m, positions)
        self._frame_ghost(float(np.ptp(positions[:, :2], axis=0).max()))
        return True

    def _frame_ghost(self, extent_m: float) -> None:
        """Move a camera too near to see the whole ghost back until the ghost (an extent
        of ``extent_m``) fills about half its view
        (:func:`app.viewer.framing.framing_distance`)."""
        for client in self._server.get_clients().values():
            camera = client.camera
            offset = np.asarray(camera.position, dtype=np.float64) - self._centre_m
            distance = float(np.linalg.norm(offset))
            if not np.isfinite(distance) or distance < 1.0:
                continue
            wanted = framing_distance(extent_m, float(camera.fov), nearest_m=0.0)
            if distance < 0.9 * wanted:
                with client.atomic():
                    camera.position = tuple(self._centre_m + offset * (wanted / distance))
                    camera.look_at = tuple(self._centre_m)

    def _clear_ghost_locked(self) -> None:
        if self._ghost is not None:
            self._ghost.remove()
            self._ghost = None
        if self._ghost_links is not None:
            self._ghost_links.remove()
            self._ghost_links = None
        self.ghost = None

    def show_ratings(self, ratings: dict[str, int]) -> None:
        """Colour the swarm's trail by the ratings just given."""
        self._overlays.show_ratings(ratings)

    def clear_prompt(self) -> None:
        """The question was answered, expired or withdrawn: its ghost goes."""
        with self._lock:
            self._open_query = None
            self._clear_ghost_locked()

    def notify(self, title: str, body: str) -> None:
        for client in self._server.get_clients().values():
            client.add_notification(title, body, auto_close_seconds=5.0)

    def projected_drones(self) -> list[list[tuple[float, float]]]:
        """Each connected client's drones on its screen: ``(u, v)`` per drone, from 0 at
        the view's left/top edge to 1 at its right/bottom (outside 0–1 or behind the
        camera: off screen, reported as NaN), from the camera the client reported."""
        points = np.asarray(self._swarm.drones.batched_positions, dtype=np.float64)
        return [project(points, client.camera) for client in self._server.get_clients().values()]

    def close(self) -> None:
        self._server.stop()
