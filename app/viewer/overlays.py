"""What the 3D view draws over the site besides the drones: the current free convex
region, the formation slots, the swarm's trail coloured by the last ratings, and
the camera that follows the swarm.

The region and the slots are sent when they differ from what was sent last by more than
a tolerance (:func:`app.viewer.swarm.differs`), not at every update."""

from __future__ import annotations

import itertools
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.viewer.swarm import differs
from sim.records import SwarmSnapshot

RIBBON_PERIOD_S = 1.0
"""Simulated seconds between points of the trail."""
RIBBON_POINTS = 400
"""Longest trail kept (points, about)."""
RIBBON_CHUNK = 25
"""Segments in one piece of the trail. A new point redraws only the newest piece (and
the oldest piece goes whole once the trail is longer than :data:`RIBBON_POINTS`), so
the view does not resend the whole trail every second."""
FOLLOW_PERIOD_WALL_S = 0.2
"""Wall seconds between camera moves while it follows the swarm."""
REGION_HEADROOM_M = 5.0
"""How far the drawn region reaches above the highest drone."""
REGION_RGB = (176, 150, 255)
"""The free convex region: a faint lavender prism with a stronger outline at its top
(not the water's blue, not the path's amber)."""
SLOT_RGB = (190, 196, 210)
"""The formation slots: small grey dots, so that the drones stand out from them."""
SLOT_TOLERANCE_M = 0.5
"""The slots are redrawn when one is this far from where it was drawn (they move with
the swarm's carrot): less than a dot's width behind."""
REGION_TOLERANCE_M = 0.05
"""The region is redrawn when a corner moved this far (a new decision's region)."""
UNRATED_RGB = (120, 140, 210)
"""Trail colour before the first answer."""
CAMERA_OFFSET_M = np.array([-70.0, -70.0, 60.0])
"""Camera position relative to the swarm's centre until the person moves it (metres)."""


TrailPoint = tuple[NDArray[np.float64], tuple[int, int, int]]
"""A point of the trail and its colour."""


@dataclass
class _Piece:
    """Up to :data:`RIBBON_CHUNK` segments of the trail, drawn as one node."""

    points: list[TrailPoint]
    handle: Any = None


def rating_rgb(ratings: dict[str, int]) -> tuple[int, int, int]:
    """Red (all 1) … amber (4) … green (all 7) from the mean of the 1–7 ratings."""
    t = (float(np.mean(list(ratings.values()))) - 1.0) / 6.0
    low, mid, high = np.array([210, 50, 45]), np.array([235, 175, 40]), np.array([50, 170, 80])
    rgb = low + (mid - low) * (2 * t) if t < 0.5 else mid + (high - mid) * (2 * t - 1)
    r, g, b = (round(float(c)) for c in np.clip(rgb, 0, 255))
    return r, g, b


def prism(polygon_xy_m: NDArray[np.float64], height_m: float) -> tuple[NDArray[Any], NDArray[Any]]:
    """A convex ``(k, 2)`` polygon extruded from the ground to ``height_m``.

    Returns:
        ``(2k, 3)`` float32 vertices and ``(4k - 4, 3)`` uint32 faces (walls and caps).
    """
    k = len(polygon_xy_m)
    bottom = np.column_stack([polygon_xy_m, np.zeros(k)])
    top = np.column_stack([polygon_xy_m, np.full(k, height_m)])
    faces: list[list[int]] = []
    for i in range(k):
        j = (i + 1) % k
        faces += [[i, j, k + j], [i, k + j, k + i]]
    for i in range(1, k - 1):  # fans: the region is convex
        faces += [[0, i + 1, i], [k, k + i, k + i + 1]]
    return np.vstack([bottom, top]).astype(np.float32), np.array(faces, dtype=np.uint32)


class SwarmOverlays:
    """Region, slots, trail and camera following of one session's view.

    Args:
        server: the session's viser server.
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self._server = server
        self._lock = threading.Lock()
        self._region: NDArray[np.float64] | None = None
        self._region_handle: Any = None
        self._outline: Any = None
        self._slots: Any = None
        self._first: TrailPoint | None = None  # the trail's first point, until a second
        self._pieces: deque[_Piece] = deque()  # oldest first
        self._piece_names = itertools.count()
        self._next_trail_s = 0.0
        self._colour = UNRATED_RGB
        self._centre: NDArray[np.float64] | None = None
        self._last_follow = 0.0
        self._offsets: dict[int, NDArray[np.float64]] = {}
        self._look_ats: dict[int, NDArray[np.float64]] = {}
        self.follow = server.gui.add_checkbox(
            "Camera follows the swarm",
            initial_value=True,
            hint="Untick to move the camera freely (drag to orbit, scroll to zoom).",
        )

    def show_ratings(self, ratings: dict[str, int]) -> None:
        """Colour the trail from now on by these ratings."""
        with self._lock:
            self._colour = rating_rgb(ratings)

    def update(self, snapshot: SwarmSnapshot, now_wall_s: float) -> None:
        positions = np.asarray(snapshot.positions_m, dtype=np.float64)
        centre = positions.mean(axis=0)
        self._draw_region(np.asarray(snapshot.region_xy_m, dtype=np.float64), positions)
        slots = np.asarray(snapshot.slots_m, dtype=np.float32)
        if len(slots):
            if self._slots is None:
                self._slots = self._server.scene.add_point_cloud(
                    "/swarm/slots",
                    points=slots,
                    colors=SLOT_RGB,
                    point_size=0.6,
                    point_shape="circle",
                )
            elif differs(self._slots.points, slots, SLOT_TOLERANCE_M):
                self._slots.points = slots
        if snapshot.sim_time_s >= self._next_trail_s:
            self._extend_trail(centre)
            self._next_trail_s = snapshot.sim_time_s + RIBBON_PERIOD_S
        previous, self._centre = self._centre, centre
        if (
            self.follow.value
            and previous is not None
            and now_wall_s - self._last_follow >= FOLLOW_PERIOD_WALL_S
        ):
            self._last_follow = now_wall_s
            self._move_cameras(centre)

    def _draw_region(self, region: NDArray[np.float64], positions: NDArray[np.float64]) -> None:
        if len(region) < 3 or not differs(self._region, region, REGION_TOLERANCE_M):
            return
        same_corners = self._region is not None and len(self._region) == len(region)
        self._region = region
        vertices, faces = prism(region, float(positions[:, 2].max()) + REGION_HEADROOM_M)
        if same_corners and self._region_handle is not None:
            # the same faces: moving the corners is one message (a new mesh is three)
            self._region_handle.vertices = vertices
        else:
            self._region_handle = self._server.scene.add_mesh_simple(
                "/swarm/region",
                vertices=vertices,
                faces=faces,
                color=REGION_RGB,
                opacity=0.12,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        top = vertices[len(region) :]
        outline = np.stack([top, np.roll(top, -1, axis=0)], axis=1)
        if self._outline is None:
            self._outline = self._server.scene.add_line_segments(
                "/swarm/region_outline", points=outline, colors=REGION_RGB, thickness=0.25
            )
        else:
            self._outline.points = outline

    def _extend_trail(self, centre: NDArray[np.float64]) -> None:
        """Add ``centre`` to the trail's newest piece, or to a new piece that starts at
        the last point of the newest one once that one is full."""
        with self._lock:
            point = (centre.copy(), self._colour)
        if not self._pieces:
            if self._first is None:
                self._first = point
                return
            self._pieces.append(_Piece([self._first]))
        elif len(self._pieces[-1].points) > RIBBON_CHUNK:
            self._pieces.append(_Piece([self._pieces[-1].points[-1]]))
        piece = self._pieces[-1]
        piece.points.append(point)
        xyz = np.array([p for p, _ in piece.points], dtype=np.float32)
        segments = np.stack([xyz[:-1], xyz[1:]], axis=1)
        colours = np.array([[c, c] for _, c in piece.points[1:]], dtype=np.uint8)
        if piece.handle is None:
            piece.handle = self._server.scene.add_line_segments(
                f"/swarm/trail/{next(self._piece_names)}",
                points=segments,
                colors=colours,
                thickness=0.45,
            )
        else:
            piece.handle.points = segments
            piece.handle.colors = colours
        while len(self._pieces) * RIBBON_CHUNK > RIBBON_POINTS:
            self._pieces.popleft().handle.remove()

    def _move_cameras(self, centre: NDArray[np.float64]) -> None:
        """Keep each viewer's camera at its offset from the swarm while the swarm moves.

        A client reports its camera late, so its offset is taken from its report only
        when that report shows the look-at point we last set (the person has orbited
        or zoomed around it); otherwise the stored offset stays.
        """
        for client_id, client in self._server.get_clients().items():
            camera = client.camera
            offset = self._offsets.get(client_id, CAMERA_OFFSET_M)
            last = self._look_ats.get(client_id)
            if last is not None and np.linalg.norm(centre - last) < 0.05:
                continue  # the swarm hovers: leave the camera (and the person) alone
            look_at = np.asarray(camera.look_at, dtype=np.float64)
            if last is not None and np.linalg.norm(look_at - last) < 0.5:
                offset = np.asarray(camera.position, dtype=np.float64) - look_at
            self._offsets[client_id] = offset
            self._look_ats[client_id] = centre.copy()
            position = centre + offset
            # viser moves look_at along with a new position (and recomputes the
            # camera's orientation): when the camera already sits at this offset from
            # its look-at point, the position alone aims it at the centre; otherwise
            # (a late report) the look-at point is set after it.
            aimed = np.asarray(camera.position, dtype=np.float64) - look_at
            with client.atomic():
                camera.position = tuple(position)
                if np.linalg.norm(aimed - offset) > 1e-3:
                    camera.look_at = tuple(centre)
