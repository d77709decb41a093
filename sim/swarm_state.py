"""Spawning the swarm and watching its safety (the measures of docs/method.md §6)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from sim.behaviour import Behaviour
from sim.coverage import CoverageTracker
from sim.flocking import pairwise_dist
from sim.occupancy import ObstacleSet
from sim.records import MissionMetrics
from sim.site import Site
from sim.world import DroneDynamics

SPAWN_SPACING_M = 4.0
SPEED_TOLERANCE_MPS = 0.05


def spawn_positions(
    site: Site, obstacles: ObstacleSet, n: int, behaviour: Behaviour
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A start point ``(2,)`` and ``(n, 3)`` drone positions in a square grid around it.

    The start is the most open point (largest horizontal distance to any obstacle,
    at any height) within 80 m of the south-west corner of the route; the swarm
    hovers at the behaviour's height, or above the obstacles around it when the
    grid does not fit between them.
    """
    side = math.ceil(math.sqrt(n))
    extent = SPAWN_SPACING_M * side
    grid = obstacles.grid(-1.0, 1e3, bounds_m=site.bounds_m, cell_m=2.0)
    dist = ndimage.distance_transform_edt(~grid.occupied) * grid.cell_m
    centers_x = grid.origin_m[0] + (np.arange(grid.shape[1]) + 0.5) * grid.cell_m
    centers_y = grid.origin_m[1] + (np.arange(grid.shape[0]) + 0.5) * grid.cell_m
    gx, gy = np.meshgrid(centers_x, centers_y)
    want = np.array([15.0, 15.0])
    far = np.hypot(gx - want[0], gy - want[1]) > 80.0
    edge = np.minimum.reduce([gx, gy, site.size_m - gx, site.size_m - gy]) < extent + 5.0
    score = np.where(far | edge, -np.inf, dist)
    row, col = np.unravel_index(int(np.argmax(score)), score.shape)
    start = np.array([gx[row, col], gy[row, col]])
    ij = np.array([(i % side, i // side) for i in range(n)], dtype=np.float64)
    xy = start + (ij - ij.mean(axis=0)) * SPAWN_SPACING_M
    height = behaviour.height_m
    if dist[row, col] < extent + 3.0:
        near = obstacles.local(start, extent + 10.0)
        tops = np.concatenate(
            [
                near.box_center_m[:, 2] + near.box_half_m[:, 2],
                near.cyl_center_m[:, 2] + near.cyl_half_height_m,
                near.sph_center_m[:, 2] + near.sph_radius_m,
            ]
        )
        if len(tops):
            height = max(height, float(tops.max()) - site.water_level_m + 5.0)
    z = np.full(n, site.water_level_m + height)
    return start, np.column_stack([xy, z])


Pair = tuple[int, int]
"""A contact: (drone body id, other body id) in the mission's pybullet world."""


@dataclass(frozen=True, eq=False)
class MonitorState:
    """A :class:`SafetyMonitor`'s running minima and counters (its ``export_state``)."""

    min_inter_m: float
    min_clearance_m: float
    collisions: int
    speed_violations: int
    min_inner_ratio: float
    min_clearance_ratio: float
    cap_mps: float | None
    contacts: tuple[Pair, ...]


class SafetyMonitor:
    """Running minima and counters over a mission's control steps."""

    def __init__(self, n: int, *, dynamics: DroneDynamics) -> None:
        self.n = n
        self.dynamics = dynamics
        self.min_inter_m = math.inf
        self.min_clearance_m = math.inf
        self.collisions = 0
        self.speed_violations = 0
        self.min_inner_ratio = math.inf
        self.min_clearance_ratio = math.inf
        self._cap_mps: float | None = None
        self._contacts: set[tuple[int, int]] = set()
        self._off_diagonal: NDArray[np.float64] | None = None  # inf on the diagonal, else 0

    def update(
        self,
        positions_m: NDArray[np.float64],
        velocities_mps: NDArray[np.float64],
        clearance_m: NDArray[np.float64],
        behaviour: Behaviour,
        contacts: set[tuple[int, int]],
        *,
        dt: float,
        settled: bool,
        pair_dist_m: NDArray[np.float64] | None = None,
    ) -> None:
        """Account one control step: positions and velocities ``(n, 3)``, each drone's
        obstacle clearance ``(n,)``, the behaviour flown and the current contact pairs
        (``pair_dist_m``: ``pairwise_dist(positions_m)`` when the caller has it)."""
        if self.n > 1:
            d = pairwise_dist(positions_m) if pair_dist_m is None else pair_dist_m
            if self._off_diagonal is None or len(self._off_diagonal) != len(d):
                self._off_diagonal = np.where(np.eye(len(d), dtype=bool), np.inf, 0.0)
            inter = float((d + self._off_diagonal).min())
        else:
            inter = math.inf
        clear = float(clearance_m.min()) if len(clearance_m) else math.inf
        self.min_inter_m = min(self.min_inter_m, inter)
        self.min_clearance_m = min(self.min_clearance_m, clear)
        self.collisions += len(contacts - self._contacts)
        self._contacts = contacts
        # the state was reached under the bound so far; from now on the (maybe lower) cap
        # of ``behaviour`` applies, approached along the braking envelope
        if self._cap_mps is None:
            self._cap_mps = behaviour.speed_mps
        speed = np.sqrt(np.einsum("ij,ij->i", velocities_mps, velocities_mps))
        self.speed_violations += int(np.count_nonzero(speed > self._cap_mps + SPEED_TOLERANCE_MPS))
        self._cap_mps = self.dynamics.braking_envelope(self._cap_mps, behaviour.speed_mps, dt)
        if settled:
            self.min_inner_ratio = min(self.min_inner_ratio, inter / behaviour.inner_m)
            self.min_clearance_ratio = min(self.min_clearance_ratio, clear / behaviour.safety_m)

    def export_state(self) -> MonitorState:
        return MonitorState(
            min_inter_m=float(self.min_inter_m),
            min_clearance_m=float(self.min_clearance_m),
            collisions=int(self.collisions),
            speed_violations=int(self.speed_violations),
            min_inner_ratio=float(self.min_inner_ratio),
            min_clearance_ratio=float(self.min_clearance_ratio),
            cap_mps=None if self._cap_mps is None else float(self._cap_mps),
            contacts=tuple(sorted(self._contacts)),
        )

    def restore_state(self, state: MonitorState) -> None:
        self.min_inter_m = state.min_inter_m
        self.min_clearance_m = state.min_clearance_m
        self.collisions = state.collisions
        self.speed_violations = state.speed_violations
        self.min_inner_ratio = state.min_inner_ratio
        self.min_clearance_ratio = state.min_clearance_ratio
        self._cap_mps = state.cap_mps
        self._contacts = {(int(a), int(b)) for a, b in state.contacts}

    def metrics(
        self, coverage: CoverageTracker, sim_time_s: float, decisions: int
    ) -> MissionMetrics:
        """The mission's metrics from this monitor and the coverage tracker."""
        return MissionMetrics(
            coverage_pct=100.0 * coverage.progress,
            victims_detected=int(coverage.detected.sum()),
            victims_total=len(coverage.detected),
            min_inter_drone_m=self.min_inter_m,
            min_clearance_m=self.min_clearance_m,
            collisions=self.collisions,
            speed_violations=self.speed_violations,
            min_inner_ratio=self.min_inner_ratio,
            min_clearance_ratio=self.min_clearance_ratio,
            sim_time_s=sim_time_s,
            decisions=decisions,
        )
