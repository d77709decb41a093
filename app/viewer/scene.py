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

from app.services.types import PendingQuery, ViewFrame
from app.viewer.meshes import unit_box
from app.viewer.overlays import SwarmOverlays
from app.viewer.site_drawing import draw_site
from app.viewer.swarm import SwarmMarkers, differs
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


GHOST_RGB = (120, 200, 255)
GHOST_OPACITY = 0.4
"""The ghost formation: light blue, see-through, beside the real (red) drones."""


def project(points_m: NDArray[np.float64], camera: Any) -> list[tuple[float, float]]:
    """``(n, 3)`` world points on the screen of a viser client's ``camera`` (its
    position, look-at, up direction, vertical fov and aspect): ``(u, v)`` per point,
    0 at the left/top edge and 1 at the right/bottom; NaN behind the camera."""
    eye = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.look_at, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up_direction, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.asarray(points_m, dtype=np.float64) - eye
    depth = d @ forward
    half = np.tan(float(camera.fov) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d @ right) / (depth * half * float(camera.aspect))
        y = (d @ up) / (depth * half)
    u = np.where(depth > 0, (x + 1.0) / 2.0, np.nan)
    v = np.where(depth > 0, (1.0 - y) / 2.0, np.nan)
    return [(float(a), float(b)) for a, b in zip(u, v, strict=True)]


DRONE_SIZE_M = np.array([3.0, 3.0, 0.8])
"""Drawn size of a drone (larger than the airframe, so that it reads at site scale)."""
CAMERA_OFFSET_M = np.array([-70.0, -70.0, 60.0])
"""Where a new viewer's camera sits relative to the swarm's centre (world frame, metres)."""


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
        self.ghost: GhostShown | None = None
        """The ghost drawn now (None when there is none)."""
        self._num_drones = num_drones
        self._server.scene.set_up_direction("+z")
        self._draw_site(site)
        self._swarm = SwarmMarkers(self._server, num_drones, site.water_level_m)
        self._path: Any = None
        self._centre_m = np.array([site.size_m / 2.0, site.size_m / 2.0, 20.0])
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
        """Point a new viewer's camera at the swarm, from behind and above."""
        client.camera.up_direction = (0.0, 0.0, 1.0)
        centre = self._centre_m
        client.camera.position = tuple(centre + CAMERA_OFFSET_M)
        client.camera.look_at = tuple(centre)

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
            self._swarm.update(snapshot.positions_m, snapshot.velocities_mps)
            self._centre_m = np.asarray(snapshot.positions_m, dtype=np.float64).mean(axis=0)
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

    def show_prompt(self, query: PendingQuery) -> None:
        """A question is open: the participant answers it in the page's panel beside
        this view (``frontend/session.html``, over REST), never in a form over the
        scene. The view keeps each camera's offset and aims it at the swarm, so the
        swarm stays framed while the page makes room for the panel; ghosts of the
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
            with client.atomic():
                camera.position = tuple(centre + offset)
                camera.look_at = tuple(centre)

    def show_ghost(self, query_id: str, preferred: Behaviour) -> bool:
        """Draw, semi-transparent, the formation ``preferred`` asks for (its prototype,
        spacing and height) around the swarm's centre while ``query_id`` is open;
        False (nothing drawn) when it is not the open question."""
        name = nearest_prototype(preferred.formation)
        offsets = prototype_offsets(name, self._num_drones) * preferred.inner_m
        centre = self._centre_m
        positions = np.column_stack(
            [centre[0] + offsets[:, 0], centre[1] + offsets[:, 1], np.full(len(offsets), 0.0)]
        )
        positions[:, 2] = preferred.height_m
        with self._lock:
            if self._open_query != query_id:
                return False
            if self._ghost is None:
                box_v, box_f = unit_box()
                self._ghost = self._server.scene.add_batched_meshes_simple(
                    "/swarm/ghost",
                    vertices=box_v,
                    faces=box_f,
                    batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(positions), 1)),
                    batched_positions=positions.astype(np.float32),
                    batched_scales=np.tile(DRONE_SIZE_M, (len(positions), 1)),
                    batched_colors=GHOST_RGB,
                    opacity=GHOST_OPACITY,
                    cast_shadow=False,
                    receive_shadow=False,
                )
            else:
                self._ghost.batched_positions = positions.astype(np.float32)
            self.ghost = GhostShown(name, preferred.inner_m, preferred.height_m, positions)
        return True

    def _clear_ghost_locked(self) -> None:
        if self._ghost is not None:
            self._ghost.remove()
            self._ghost = None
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
