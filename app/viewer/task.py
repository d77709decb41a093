"""What the participant rates, drawn: the victims (unfound red pins, found green ones),
the area searched so far (a pale layer on the water over every coverage cell a drone's
camera has seen) and the coverage route still ahead (an amber line on the water).

These change at decisions, not at frames: each is sent only when it changed, and the
searched area at most every :data:`COVERAGE_PERIOD_WALL_S` as one small PNG (one pixel
a coverage cell, a few KiB), never per frame.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.services.types import TaskView
from app.viewer.meshes import pin
from sim.site import Site

VICTIM_UNFOUND_RGB = (230, 20, 30)
VICTIM_FOUND_RGB = (120, 235, 40)
"""Unfound victims: red pins; found: light green (not the canopies' dark green)."""
PIN_HEIGHT_M = 9.0
"""A victim's pin before the drones' distance scale (about the drones' own)."""
SEARCHED_RGBA = (255, 246, 196, 120)
"""The searched area: a pale cream over the water's blue, half see-through."""
COVERAGE_LIFT_M = 0.03
"""The searched layer lies this far above the water plane, below the grid and the
shadows: it is see-through, and what is drawn after it and below it would be hidden."""
COVERAGE_PERIOD_WALL_S = 2.0
"""Wall seconds between two sends of the searched area (at most)."""
ROUTE_RGB = (255, 214, 110)
ROUTE_THICKNESS_PX = 2.0
ROUTE_LIFT_M = 0.3


def searched_image(seen: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """``(C, C, 4)`` RGBA image of the ``(C, C)`` cells seen (row ``j`` the ``j``-th cell
    from the site's south edge): :data:`SEARCHED_RGBA` where seen, clear elsewhere. Its
    rows stay in that order: viser lays an image's top row along its frame's -y (an
    image is drawn in a camera's frame, y down), which is the site's south edge here."""
    image = np.zeros((*seen.shape, 4), dtype=np.uint8)
    image[seen] = SEARCHED_RGBA
    return image


class TaskLayer:
    """Victims, searched area and route ahead of one session's view.

    Args:
        server: the session's viser server.
        site: the site drawn (its victims, size and water level).
    """

    def __init__(self, server: viser.ViserServer, site: Site) -> None:
        self._scene = server.scene
        self._size_m = float(site.size_m)
        self._water_m = float(site.water_level_m)
        self._victims_m = np.asarray(site.victims_m, dtype=np.float64).reshape(-1, 3)
        self._found = np.zeros(len(self._victims_m), dtype=bool)
        self._scale = 1.0
        self.victims: Any = None
        if len(self._victims_m):
            vertices, faces = pin(PIN_HEIGHT_M)
            n = len(self._victims_m)
            self.victims = self._scene.add_batched_meshes_simple(
                "/task/victims",
                vertices=vertices,
                faces=faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                batched_positions=self._victims_m.astype(np.float32),
                batched_colors=self._colours(),
                lod="off",
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        self.searched: Any = None
        self._seen: NDArray[np.bool_] | None = None
        self._pending: NDArray[np.bool_] | None = None
        self._last_sent_s = -np.inf
        self.route: Any = None
        self._route: NDArray[np.float64] | None = None

    def _colours(self) -> NDArray[np.uint8]:
        found = np.array(VICTIM_FOUND_RGB, dtype=np.uint8)
        unfound = np.array(VICTIM_UNFOUND_RGB, dtype=np.uint8)
        return np.where(self._found[:, None], found, unfound).astype(np.uint8)

    def set_scale(self, scale: float) -> None:
        """Draw the pins ``scale`` times their size (the drones' scale: they read at the
        same distances)."""
        if self.victims is None or scale == self._scale:
            return
        self._scale = scale
        self.victims.batched_scales = np.full((len(self._victims_m), 3), scale, np.float32)

    def show(self, task: TaskView, now_wall_s: float | None = None) -> None:
        """Send what changed of ``task``: the found victims' colours, the route ahead, and
        the searched area (when its period has passed since the last send; else it
        waits for the next call or :meth:`flush`)."""
        now = time.monotonic() if now_wall_s is None else now_wall_s
        found = np.asarray(task.victims_found, dtype=bool)
        changed = found.shape == self._found.shape and not np.array_equal(found, self._found)
        if self.victims is not None and changed:
            self._found = found.copy()
            self.victims.batched_colors = self._colours()
        self._show_route(np.asarray(task.route_ahead_m, dtype=np.float64))
        seen = np.asarray(task.seen, dtype=bool)
        if self._seen is None or not np.array_equal(seen, self._seen):
            self._pending = seen.copy()
        self.flush(now)

    def due_in_s(self, now_wall_s: float) -> float | None:
        """Wall seconds until the searched area waiting may be sent (None: none waits)."""
        if self._pending is None:
            return None
        return max(0.0, self._last_sent_s + COVERAGE_PERIOD_WALL_S - now_wall_s)

    def flush(self, now_wall_s: float) -> bool:
        """Send the searched area waiting, if its period has passed; whether it did."""
        if self._pending is None or now_wall_s - self._last_sent_s < COVERAGE_PERIOD_WALL_S:
            return False
        seen, self._pending = self._pending, None
        image = searched_image(seen)
        if self.searched is None:
            half = self._size_m / 2.0
            self.searched = self._scene.add_image(
                "/task/searched",
                image,
                render_width=self._size_m,
                render_height=self._size_m,
                format="png",
                cast_shadow=False,
                receive_shadow=False,
                position=(half, half, self._water_m + COVERAGE_LIFT_M),
            )
        else:
            self.searched.image = image
        self._seen = seen
        self._last_sent_s = now_wall_s
        return True

    def _show_route(self, route: NDArray[np.float64]) -> None:
        if self._route is not None and np.array_equal(route, self._route):
            return
        self._route = route.copy()
        if len(route) < 2:
            if self.route is not None:
                self.route.visible = False
            return
        z = np.full((len(route), 1), self._water_m + ROUTE_LIFT_M)
        xyz = np.hstack([route, z]).astype(np.float32)
        segments = np.stack([xyz[:-1], xyz[1:]], axis=1)
        if self.route is not None and len(self.route.points) == len(segments):
            self.route.points = segments
            if not self.route.visible:
                self.route.visible = True
            return
        self.route = self._scene.add_line_segments(  # a new node of the same name
            "/task/route",
            points=segments,
            colors=ROUTE_RGB,
            thickness=ROUTE_THICKNESS_PX,
            thickness_units="screen",
        )
