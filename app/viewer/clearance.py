"""The swarm's clearance to the nearest obstacle, drawn when it is small: a red line from
the closest drone to the closest point of the obstacle and its length in metres.

Distances are computed in the view from the site's bodies (axis-aligned boxes, vertical
cylinders, spheres) near the swarm: those that could come within :data:`SHOW_BELOW_M`
before the swarm has moved :data:`REFRESH_M`, picked again when it has (all of a site's
bodies take over a millisecond a frame; the few near it some tens of microseconds).
Nothing is sent while every drone is farther than :data:`SHOW_BELOW_M`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.viewer.swarm import differs
from sim.site import Site

SHOW_BELOW_M = 8.0
"""The clearance is drawn while the closest drone is nearer an obstacle than this."""
CLEARANCE_RGB = (255, 40, 40)
LINE_TOLERANCE_M = 0.2
"""The line is moved when one of its ends is this far from where it was drawn."""
REFRESH_M = 20.0
"""The bodies near the swarm are picked again when its centre moved this far."""
LABEL_STEP_M = 0.5
"""The label's distance is rounded to this and sent when the rounded value changes."""


class Obstacles:
    """The site's bodies as arrays for nearest-point queries (world frame, metres)."""

    def __init__(self, site: Site) -> None:
        self._bodies = list(site.bodies)
        reach = [
            float(np.hypot(*b.half_extents_m[:2])) if b.shape == "box" else float(b.radius_m)
            for b in self._bodies
        ]
        self._xy = np.array([b.center_m[:2] for b in self._bodies], dtype=np.float64)
        self._reach = np.array(reach, dtype=np.float64)
        self._near_at: tuple[NDArray[np.float64], float] | None = None
        self._pick(np.array([True] * len(self._bodies), dtype=bool))

    def _pick(self, mask: NDArray[np.bool_]) -> None:
        self._near_xy = self._xy[mask] if len(self._xy) else self._xy.reshape(0, 2)
        self._near_reach = self._reach[mask] if len(self._reach) else self._reach
        bodies = [b for b, keep in zip(self._bodies, mask, strict=True) if keep]
        boxes = [b for b in bodies if b.shape == "box"]
        cylinders = [b for b in bodies if b.shape == "cylinder"]
        spheres = [b for b in bodies if b.shape == "sphere"]
        self._box_c = np.array([b.center_m for b in boxes], dtype=np.float64).reshape(-1, 3)
        self._box_h = np.array([b.half_extents_m for b in boxes], dtype=np.float64).reshape(-1, 3)
        self._cyl_c = np.array([b.center_m for b in cylinders], dtype=np.float64).reshape(-1, 3)
        self._cyl_r = np.array([b.radius_m for b in cylinders], dtype=np.float64)
        self._cyl_h = np.array([b.height_m / 2.0 for b in cylinders], dtype=np.float64)
        self._sph_c = np.array([b.center_m for b in spheres], dtype=np.float64).reshape(-1, 3)
        self._sph_r = np.array([b.radius_m for b in spheres], dtype=np.float64)

    def _near(self, p: NDArray[np.float64]) -> None:
        """Keep the bodies that may come within :data:`SHOW_BELOW_M` of the drones at
        ``p`` ``(N, 3)`` until their centre has moved :data:`REFRESH_M`."""
        centre = p[:, :2].mean(axis=0)
        spread = float(np.linalg.norm(p[:, :2] - centre, axis=1).max(initial=0.0))
        if self._near_at is not None:
            at, radius = self._near_at
            if (
                np.linalg.norm(centre - at) <= REFRESH_M
                and spread + SHOW_BELOW_M + REFRESH_M <= radius
            ):
                return
        radius = spread + SHOW_BELOW_M + 2.0 * REFRESH_M
        gap = np.linalg.norm(self._xy - centre, axis=1) - self._reach if len(self._xy) else self._xy
        self._pick(np.asarray(gap <= radius, dtype=bool).reshape(-1))
        self._near_at = (centre, radius)

    def _all_far(self, p: NDArray[np.float64]) -> bool:
        """Whether every near body is :data:`SHOW_BELOW_M` or more from every point of
        ``p``, by a lower bound on the horizontal gap (one array operation a frame)."""
        if not len(self._near_xy):
            return True
        centre = p[:, :2].mean(axis=0)
        spread = float(np.linalg.norm(p[:, :2] - centre, axis=1).max(initial=0.0))
        gap = np.linalg.norm(self._near_xy - centre, axis=1) - self._near_reach - spread
        return bool(gap.min() >= SHOW_BELOW_M)

    def nearest(
        self, points_m: NDArray[np.float64]
    ) -> tuple[int, NDArray[np.float64], float] | None:
        """Of ``(N, 3)`` points, the one closest to any body within :data:`SHOW_BELOW_M`
        or so: its index, the closest point ``(3,)`` on that body and the distance (0
        inside a body); None when no body is near."""
        p = np.asarray(points_m, dtype=np.float64)
        self._near(p)
        if self._all_far(p):
            return None
        candidates: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        if len(self._box_c):
            lo, hi = self._box_c - self._box_h, self._box_c + self._box_h
            candidates.append(self._closest(p, np.clip(p[:, None, :], lo, hi)))
        if len(self._cyl_c):
            rel = p[:, None, :2] - self._cyl_c[None, :, :2]
            radial = np.linalg.norm(rel, axis=2, keepdims=True)
            scale = np.minimum(1.0, self._cyl_r[None, :, None] / np.maximum(radial, 1e-9))
            xy = self._cyl_c[None, :, :2] + rel * scale
            z = np.clip(
                p[:, None, 2], self._cyl_c[:, 2] - self._cyl_h, self._cyl_c[:, 2] + self._cyl_h
            )
            candidates.append(self._closest(p, np.concatenate([xy, z[..., None]], axis=2)))
        if len(self._sph_c):
            rel = p[:, None, :] - self._sph_c[None]
            dist = np.linalg.norm(rel, axis=2, keepdims=True)
            scale = np.minimum(1.0, self._sph_r[None, :, None] / np.maximum(dist, 1e-9))
            candidates.append(self._closest(p, self._sph_c[None] + rel * scale))
        if not candidates:
            return None
        distances = np.stack([d for d, _ in candidates], axis=1)  # (N, kinds)
        drone, kind = np.unravel_index(int(np.argmin(distances)), distances.shape)
        return int(drone), candidates[kind][1][drone], float(distances[drone, kind])

    @staticmethod
    def _closest(
        p: NDArray[np.float64], points: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per point of ``p`` ``(N, 3)``: the distance to the nearest of its ``(N, B, 3)``
        candidate points and that point."""
        d = np.linalg.norm(points - p[:, None, :], axis=2)
        best = np.argmin(d, axis=1)
        rows = np.arange(len(p))
        return d[rows, best], points[rows, best]


class ClearanceMarker:
    """The line and label of the nearest obstacle, shown while it is near.

    Args:
        server: the session's viser server.
        site: the site whose bodies are the obstacles.
    """

    def __init__(self, server: viser.ViserServer, site: Site) -> None:
        self._scene = server.scene
        self._obstacles = Obstacles(site)
        self.line: Any = None
        self.label: Any = None
        self.shown_m: float | None = None
        """The clearance the label shows (None while hidden)."""

    def update(self, positions_m: NDArray[np.float64]) -> None:
        """Show the clearance of the drones at ``positions_m`` ``(N, 3)`` while it is
        below :data:`SHOW_BELOW_M`, hide it (once) when it is not."""
        found = self._obstacles.nearest(positions_m)
        if found is None or found[2] >= SHOW_BELOW_M:
            if self.shown_m is not None:
                self.line.visible = False
                self.label.visible = False
                self.shown_m = None
            return
        drone, point, distance = found
        segment = np.array(
            [[np.asarray(positions_m, dtype=np.float64)[drone], point]], dtype=np.float32
        )
        rounded = round(distance / LABEL_STEP_M) * LABEL_STEP_M
        middle = segment[0].mean(axis=0)
        if self.line is None:
            self.line = self._scene.add_line_segments(
                "/swarm/clearance",
                points=segment,
                colors=CLEARANCE_RGB,
                thickness=3.0,
                thickness_units="screen",
            )
            self.label = self._scene.add_label(
                "/swarm/clearance_label", f"{rounded:.1f} m", position=tuple(middle)
            )
        else:
            if self.shown_m is None:
                self.line.visible = True
                self.label.visible = True
            if differs(self.line.points, segment, LINE_TOLERANCE_M):
                self.line.points = segment
                self.label.position = tuple(middle)
            if rounded != self.shown_m:
                self.label.text = f"{rounded:.1f} m"
        self.shown_m = rounded
