"""Spawning the swarm and watching its safety (the metrics of DESIGN §2.6)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import Behaviour
from sim.occupancy import ObstacleSet
from sim.site import Site

SPAWN_SPACING_M = 4.0
SPEED_TOLERANCE_MPS = 0.05


def spawn_positions(
    site: Site, obstacles: ObstacleSet, n: int, behaviour: Behaviour
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A start point ``(2,)`` near the south-west corner, clear of obstacles at every height,
    and ``(n, 3)`` drone positions in a square grid around it at the behaviour's height."""
    side = math.ceil(math.sqrt(n))
    extent = SPAWN_SPACING_M * side
    grid = obstacles.grid(-1.0, 1e3, bounds_m=site.bounds_m, cell_m=2.0).inflated(extent + 6.0)
    want = np.array([15.0, 15.0])
    cell = grid.nearest_free(grid.cell_of(want))
    start = grid.center_of(np.array([cell]))[0]
    ij = np.array([(i % side, i // side) for i in range(n)], dtype=np.float64)
    xy = start + (ij - ij.mean(axis=0)) * SPAWN_SPACING_M
    z = np.full(n, site.water_level_m + behaviour.height_m)
    return start, np.column_stack([xy, z])


class SafetyMonitor:
    """Running minima and counters over a mission's control steps."""

    def __init__(self, n: int, *, a_max_mps2: float) -> None:
        self.n = n
        self.a_max_mps2 = a_max_mps2
        self.min_inter_m = math.inf
        self.min_clearance_m = math.inf
        self.collisions = 0
        self.speed_violations = 0
        self.min_inner_ratio = math.inf
        self.min_clearance_ratio = math.inf
        self._cap_mps: float | None = None
        self._contacts: set[tuple[int, int]] = set()

    def update(
        self,
        positions_m: NDArray[np.float64],
        velocities_mps: NDArray[np.float64],
        obstacles: ObstacleSet,
        behaviour: Behaviour,
        contacts: set[tuple[int, int]],
        *,
        dt: float,
        settled: bool,
    ) -> None:
        """Account one control step (positions and velocities ``(n, 3)``)."""
        if self.n > 1:
            d = np.linalg.norm(positions_m[:, None] - positions_m[None], axis=2)
            inter = float(d[np.triu_indices(self.n, 1)].min())
        else:
            inter = math.inf
        clear = float(obstacles.clearance(positions_m).min())
        self.min_inter_m = min(self.min_inter_m, inter)
        self.min_clearance_m = min(self.min_clearance_m, clear)
        self.collisions += len(contacts - self._contacts)
        self._contacts = contacts
        # the cap may drop faster than a drone can brake: allow braking at a_max
        if self._cap_mps is None:
            self._cap_mps = behaviour.speed_mps
        self._cap_mps = max(behaviour.speed_mps, self._cap_mps - self.a_max_mps2 * dt)
        speed = np.linalg.norm(velocities_mps, axis=1)
        self.speed_violations += int(np.sum(speed > self._cap_mps + SPEED_TOLERANCE_MPS))
        if settled:
            self.min_inner_ratio = min(self.min_inner_ratio, inter / behaviour.inner_m)
            self.min_clearance_ratio = min(self.min_clearance_ratio, clear / behaviour.safety_m)
