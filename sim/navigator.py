"""Route following: the coverage route as goals, A* legs between them, and the carrot.

The *carrot* is the point on the current leg that the formation centre follows;
it advances at the speed cap unless the swarm lags behind it. Grids are built
per height band and safety distance and cached.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from sim.occupancy import ObstacleSet, OccupancyGrid
from sim.planning import NoPathError, coverage_route, plan
from sim.world import DRONE_RADIUS_M

log = logging.getLogger(__name__)

GRID_CELL_M = 2.0
BAND_STEP_M = 5.0
TRAIL_STEP_M = 1.0
TRAIL_POINTS = 2000

BandKey = tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class NavigatorState:
    """Route progress, for :meth:`Navigator.export_state` / :meth:`Navigator.restore_state`.

    Attributes:
        route_m: ``(R, 2)`` the coverage route's goals.
        goal_index: the goal of the current leg.
        path_m: ``(P, 2)`` the current leg.
        arc_m: the carrot's distance along the leg.
        done: the route is flown.
        band: the height band key the leg was planned in (``None``: none yet).
        leg_key: the band key and goal index of the planned leg (``None``: none yet).
        trail_m: ``(K, 2)`` the newest points of the route flown, oldest first.
    """

    route_m: NDArray[np.float64]
    goal_index: int
    path_m: NDArray[np.float64]
    arc_m: float
    done: bool
    band: BandKey | None
    leg_key: tuple[BandKey, int] | None
    trail_m: NDArray[np.float64]


class Navigator:
    """Follows a coverage route over ``bounds_m`` with A* legs on inflated grids."""

    def __init__(
        self,
        obstacles: ObstacleSet,
        bounds_m: tuple[float, float, float, float],
        *,
        lane_spacing_m: float,
        water_level_m: float,
        start_m: NDArray[np.float64],
    ) -> None:
        self.obstacles = obstacles
        self.bounds_m = bounds_m
        self.water_level_m = water_level_m
        self.route = coverage_route(bounds_m, lane_spacing_m=lane_spacing_m, inset_m=15.0)
        self.route[0] = start_m[:2]
        self.goal_index = 1
        self._grids: dict[tuple[float, float, float], OccupancyGrid] = {}
        self.path = np.array([start_m[:2], start_m[:2]])
        self.arc_m = 0.0
        self.done = False
        self._cum = np.zeros(2)
        self._band: BandKey | None = None
        self._leg_key: tuple[BandKey, int] | None = None
        self._labels: dict[tuple[float, float, float], NDArray[np.int32]] = {}
        self._trail: list[NDArray[np.float64]] = []
        # the carrot at (arc, path) as last computed: the control loop asks several times
        self._carrot: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None

    @staticmethod
    def band_key(z_lo_m: float, z_hi_m: float, inflate_m: float) -> tuple[float, float, float]:
        """Grid cache key: the band rounded outward to :data:`BAND_STEP_M`, whole metres."""
        lo = math.floor(z_lo_m / BAND_STEP_M) * BAND_STEP_M
        hi = math.ceil(z_hi_m / BAND_STEP_M) * BAND_STEP_M
        return (lo, hi, float(math.ceil(inflate_m)))

    def grid(self, z_lo_m: float, z_hi_m: float, inflate_m: float) -> OccupancyGrid:
        """The inflated grid of a height band (rounded outward to :data:`BAND_STEP_M`)."""
        key = self.band_key(z_lo_m, z_hi_m, inflate_m)
        g = self._grids.get(key)
        if g is None:
            raw = self.obstacles.grid(key[0], key[1], bounds_m=self.bounds_m, cell_m=GRID_CELL_M)
            # the site edge counts as an obstacle, so paths keep the safety distance to it
            occ = raw.occupied.copy()
            occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
            edged = OccupancyGrid(occupied=occ, origin_m=raw.origin_m, cell_m=raw.cell_m)
            g = edged.inflated(key[2] + DRONE_RADIUS_M)
            if len(self._grids) > 32:
                self._grids.clear()
                self._labels.clear()
            self._grids[key] = g
        return g

    def connected(
        self, key: tuple[float, float, float], a_m: NDArray[np.float64], b_m: NDArray[np.float64]
    ) -> bool:
        """Whether two points lie in one free component of the grid ``key`` (cheap test
        before A*, which would otherwise search the whole component to fail)."""
        grid = self.grid(*key)
        labels = self._labels.get(key)
        if labels is None:
            labels, _ = ndimage.label(~grid.occupied, structure=np.ones((3, 3)))
            self._labels[key] = labels
        try:
            ca = grid.nearest_free(grid.cell_of(a_m))
            cb = grid.nearest_free(grid.cell_of(b_m))
        except ValueError:
            return False
        return bool(labels[ca] == labels[cb])

    @property
    def carrot_m(self) -> NDArray[np.float64]:
        """``(2,)`` the carrot (read-only)."""
        cached = self._carrot
        if cached is not None and cached[0] == self.arc_m and cached[1] is self.path:
            return cached[2]
        point = self._point_at(self.arc_m)
        point.flags.writeable = False
        self._carrot = (self.arc_m, self.path, point)
        return point

    def tangent(self) -> NDArray[np.float64]:
        """Unit path direction ``(2,)`` at the carrot (the last leg direction at its end)."""
        i = int(np.searchsorted(self._cum, self.arc_m, side="right")) - 1
        i = min(max(i, 0), len(self.path) - 2)
        seg = self.path[i + 1] - self.path[i]
        norm = math.hypot(seg[0], seg[1])
        if norm < 1e-9:
            goal = self.route[min(self.goal_index, len(self.route) - 1)] - self.carrot_m
            gn = math.hypot(goal[0], goal[1])
            return goal / gn if gn > 1e-9 else np.array([1.0, 0.0])
        return np.asarray(seg / norm, dtype=np.float64)

    def path_ahead(self) -> NDArray[np.float64]:
        """``(P, 2)`` the carrot followed by the remaining points of the leg."""
        i = int(np.searchsorted(self._cum, self.arc_m, side="right"))
        return np.vstack([self.carrot_m[None], self.path[i:]])

    def _point_at(self, arc: float) -> NDArray[np.float64]:
        i = int(np.searchsorted(self._cum, arc, side="right")) - 1
        i = min(max(i, 0), len(self.path) - 2)
        seg = self.path[i + 1] - self.path[i]
        length = self._cum[i + 1] - self._cum[i]
        t = 0.0 if length < 1e-12 else min(max((arc - self._cum[i]) / length, 0.0), 1.0)
        return np.asarray(self.path[i] + t * seg, dtype=np.float64)

    def _set_path(self, path: NDArray[np.float64]) -> None:
        if len(path) == 1:
            path = np.vstack([path, path])
        self.path = path
        self._cum = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
        )
        self.arc_m = 0.0

    def replan(self, z_lo_m: float, z_hi_m: float, safety_m: float) -> bool:
        """Plan the leg from the carrot to the current goal in the given band; False if blocked."""
        if self.done:
            return True
        key = self.band_key(z_lo_m, z_hi_m, safety_m)
        if self._leg_key == (key, self.goal_index):
            return True  # this leg is already planned on the same grid
        goal = self.route[self.goal_index]
        if not self.connected(key, self.carrot_m, goal):
            return False
        try:
            path = plan(self.grid(*key), self.carrot_m, goal)
        except NoPathError:
            return False
        self._band = key
        self._leg_key = (key, self.goal_index)
        self._set_path(path)
        return True

    def trail(self, spacing_m: float, n: int) -> NDArray[np.float64]:
        """``(n, 2)`` points ``spacing_m`` apart along the route flown, the first at the
        carrot; where the trail is too short the rest continue along the leg ahead (both
        were planned free at the safety distance)."""
        keep = int(n * spacing_m / TRAIL_STEP_M) + 3
        pts = np.array(self._trail[-keep:][::-1]) if self._trail else np.zeros((0, 2))
        pts = np.vstack([self.carrot_m[None], pts])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        out: list[NDArray[np.float64]] = []
        for k in range(n):
            a = k * spacing_m
            if a > cum[-1] or len(pts) < 2:
                break
            i = min(int(np.searchsorted(cum, a, side="right")) - 1, len(pts) - 2)
            seg = cum[i + 1] - cum[i]
            t = 0.0 if seg < 1e-12 else (a - cum[i]) / seg
            out.append(pts[i] + t * (pts[i + 1] - pts[i]))
        if not out:
            out.append(self.carrot_m)
        for k in range(1, n - len(out) + 1):
            out.append(self._point_at(self.arc_m + k * spacing_m))
        return np.array(out)

    def ensure_leg(self, height_m: float, safety_m: float, *, max_height_m: float) -> float:
        """Plan the current leg in the band ``height ± safety`` above the water, raising the
        height by 10 m while the goal is unreachable; returns the height used."""
        while True:
            z = self.water_level_m + height_m
            if self.replan(z - safety_m, z + safety_m, safety_m):
                return height_m
            if height_m >= max_height_m:
                log.warning("no path to goal %d even at %.0f m", self.goal_index, height_m)
                return height_m
            height_m = min(height_m + 10.0, max_height_m)

    def advance(self, distance_m: float) -> None:
        """Move the carrot ``distance_m`` along the route, starting new legs at goals."""
        before = self.carrot_m
        last = self._trail[-1] if self._trail else None
        if last is None or math.hypot(before[0] - last[0], before[1] - last[1]) >= TRAIL_STEP_M:
            self._trail.append(before)
            if len(self._trail) > TRAIL_POINTS:
                del self._trail[: len(self._trail) - TRAIL_POINTS]
        self.arc_m += distance_m
        while not self.done and self.arc_m >= self._cum[-1] - 1e-9:
            self.goal_index += 1
            if self.goal_index >= len(self.route):
                self.done = True
                self.arc_m = float(self._cum[-1])
                return
            band = self._band or (0.0, 0.0, 0.0)
            if not self.replan(*band):
                # unreachable goal in this band: skip it (the next decision may climb)
                log.info("goal %d unreachable at band %s; skipped", self.goal_index, band)
                self._set_path(np.array([self.carrot_m, self.carrot_m]))
                self.arc_m = 0.0

    def export_state(self, *, trail_points: int = TRAIL_POINTS) -> NavigatorState:
        """The route progress, with the newest ``trail_points`` points of the trail (as
        many as :meth:`trail` can use for the formations flown keep it exact)."""
        trail = self._trail[-trail_points:] if trail_points > 0 else []
        return NavigatorState(
            route_m=self.route.copy(),
            goal_index=self.goal_index,
            path_m=self.path.copy(),
            arc_m=float(self.arc_m),
            done=self.done,
            band=self._band,
            leg_key=self._leg_key,
            trail_m=np.array(trail, dtype=np.float64).reshape(-1, 2),
        )

    def restore_state(self, state: NavigatorState) -> None:
        """Continue from an exported state (grids are rebuilt when next needed).

        Raises:
            ValueError: the state's arrays are not ``(k, 2)`` points or its goal is not
                on its route.
        """
        for name in ("route_m", "path_m", "trail_m"):
            arr = getattr(state, name)
            if arr.ndim != 2 or arr.shape[1] != 2:
                raise ValueError(f"navigator state {name} must have shape (k, 2)")
        if not 0 <= state.goal_index <= len(state.route_m):
            raise ValueError(f"navigator state goal_index {state.goal_index} is off its route")
        self.route = state.route_m.copy()
        self.goal_index = int(state.goal_index)
        self._set_path(state.path_m.copy())
        self.arc_m = float(state.arc_m)
        self.done = bool(state.done)
        self._band = state.band
        self._leg_key = state.leg_key
        self._trail = list(state.trail_m.copy())
        self._carrot = None
