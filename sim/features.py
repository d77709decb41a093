"""Environment features x (docs/method.md §2, paper §IV-B).

Three groups, concatenated in :data:`FEATURE_NAMES` order:

* visual: a pybullet ray-cast scan from the swarm centroid — a horizontal ring
  at the flying height (distance statistics, classes hit) and a downward cone
  (class of the first surface below, clearance above it);
* MRS status: speed, spread, height, formation code, mission progress;
* MRS–environment relation: nearest obstacle, local obstacle density and
  height, area of the free convex region.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from sim.flocking import pairwise_dist
from sim.occupancy import ObstacleSet
from sim.world import World

_FEATURES: Final[tuple[tuple[str, str, str], ...]] = (
    ("ray_h_min_m", "m", "shortest horizontal ray at the flying height (range-capped)"),
    ("ray_h_mean_m", "m", "mean horizontal ray distance"),
    ("ray_h_std_m", "m", "standard deviation of the horizontal ray distances"),
    ("ray_h_hit_frac", "1", "fraction of horizontal rays that hit within range"),
    ("ray_h_building_frac", "1", "fraction of horizontal rays hitting buildings or bridges"),
    ("ray_h_tree_frac", "1", "fraction of horizontal rays hitting trunks or canopies"),
    ("down_building_frac", "1", "fraction of downward rays whose first hit is a building"),
    ("down_tree_frac", "1", "fraction of downward rays whose first hit is a tree"),
    ("down_water_frac", "1", "fraction of downward rays whose first hit is the water"),
    ("down_bridge_frac", "1", "fraction of downward rays whose first hit is a bridge"),
    ("down_debris_frac", "1", "fraction of downward rays whose first hit is debris"),
    ("down_clearance_mean_m", "m", "mean vertical distance to the first surface below"),
    ("down_clearance_min_m", "m", "smallest vertical distance to the first surface below"),
    ("speed_mps", "m/s", "mean drone speed"),
    ("spread_m", "m", "mean distance of the drones to their centroid"),
    ("height_m", "m", "mean height above the water"),
    ("formation_code", "code", "formation code of the behaviour flown"),
    ("progress", "1", "share of the search area covered"),
    ("min_inter_drone_m", "m", "smallest distance between two drones"),
    ("nearest_obstacle_m", "m", "smallest 3D distance from a drone to an obstacle (capped)"),
    ("obstacle_count_50m", "1", "obstacles whose footprint is within 50 m of the centroid"),
    ("obstacle_cover_frac", "1", "share of the 50 m disc covered by obstacle footprints"),
    ("obstacle_height_mean_m", "m", "mean top height of the obstacles within 50 m"),
    ("free_region_area_m2", "m^2", "area of the free convex region at the flying height"),
)

FEATURE_NAMES: Final[tuple[str, ...]] = tuple(f[0] for f in _FEATURES)
"""Order of the entries of a feature vector (D = 24)."""
FEATURE_UNITS: Final[dict[str, str]] = {f[0]: f[1] for f in _FEATURES}
FEATURE_MEANINGS: Final[dict[str, str]] = {f[0]: f[2] for f in _FEATURES}

RAY_RANGE_M: Final = 60.0
DOWN_RANGE_M: Final = 150.0
CLEARANCE_CAP_M: Final = 60.0
LOCAL_RADIUS_M: Final = 50.0


def _directions() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ang = np.arange(24) * 2.0 * np.pi / 24
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(24)], axis=1)
    down = [np.array([0.0, 0.0, -1.0])]
    for elev_deg, count in ((70.0, 8), (50.0, 15)):
        e = np.deg2rad(elev_deg)
        a = np.arange(count) * 2.0 * np.pi / count
        down.extend(
            np.stack(
                [np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e) * np.ones(count)], axis=1
            )
        )
    return ring, np.array(down)


_RING, _DOWN = _directions()


def compute_features(
    world: World,
    positions_m: NDArray[np.float64],
    velocities_mps: NDArray[np.float64],
    *,
    formation_code: float,
    progress: float,
    obstacles: ObstacleSet,
    region_area_m2: float,
) -> NDArray[np.float64]:
    """The feature vector ``(D,)`` for a swarm state, in :data:`FEATURE_NAMES` order.

    Args:
        world: the pybullet world to cast rays in.
        positions_m, velocities_mps: ``(n, 3)`` drone states, world frame.
        formation_code: formation code of the behaviour flown.
        progress: share of the search area covered, 0–1.
        obstacles: obstacles near the swarm (at least ``LOCAL_RADIUS_M`` around it).
        region_area_m2: area of the current free convex region.
    """
    center = positions_m.mean(axis=0)
    water = world.site.water_level_m
    origins = np.repeat(center[None], len(_RING) + len(_DOWN), axis=0)
    ends = np.concatenate([center + _RING * RAY_RANGE_M, center + _DOWN * DOWN_RANGE_M])
    kinds, frac = world.cast_rays(origins, ends)
    ring_k, down_k = kinds[: len(_RING)], kinds[len(_RING) :]
    ring_d = frac[: len(_RING)] * RAY_RANGE_M
    down_hit_z = center[2] + _DOWN[:, 2] * frac[len(_RING) :] * DOWN_RANGE_M
    down_clear = center[2] - down_hit_z

    def share(ks: list[str], classes: tuple[str, ...]) -> float:
        return float(np.mean([k in classes for k in ks])) if ks else 0.0

    n = len(positions_m)
    if n > 1:
        dist = pairwise_dist(positions_m)
        np.fill_diagonal(dist, np.inf)
        min_inter = float(dist.min())
    else:
        min_inter = 0.0
    local = obstacles.local(center[:2], LOCAL_RADIUS_M)
    nearest = float(min(CLEARANCE_CAP_M, obstacles.clearance(positions_m).min()))
    footprint = np.concatenate(
        [
            4.0 * local.box_half_m[:, 0] * local.box_half_m[:, 1],
            np.pi * local.cyl_radius_m**2,
            np.pi * local.sph_radius_m**2,
        ]
    )
    tops = np.concatenate(
        [
            local.box_center_m[:, 2] + local.box_half_m[:, 2],
            local.cyl_center_m[:, 2] + local.cyl_half_height_m,
            local.sph_center_m[:, 2] + local.sph_radius_m,
        ]
    )
    values = [
        float(ring_d.min()),
        float(ring_d.mean()),
        float(ring_d.std()),
        share(ring_k, ("building", "bridge", "trunk", "canopy", "debris", "water")),
        share(ring_k, ("building", "bridge")),
        share(ring_k, ("trunk", "canopy")),
        share(down_k, ("building",)),
        share(down_k, ("trunk", "canopy")),
        share(down_k, ("water",)),
        share(down_k, ("bridge",)),
        share(down_k, ("debris",)),
        float(down_clear.mean()),
        float(down_clear.min()),
        float(np.linalg.norm(velocities_mps, axis=1).mean()),
        float(np.linalg.norm(positions_m - center, axis=1).mean()),
        float(positions_m[:, 2].mean() - water),
        float(formation_code),
        float(progress),
        min_inter,
        nearest,
        float(local.count),
        float(min(1.0, footprint.sum() / (np.pi * LOCAL_RADIUS_M**2))),
        float(tops.mean()) if len(tops) else 0.0,
        float(region_area_m2),
    ]
    return np.array(values, dtype=np.float64)
