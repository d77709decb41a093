"""Place descriptors at points across the eight scene types, for ``models.research.evaluate``.

``python -m sim.dataset --out FILE --samples-per-env 220 --seed S`` writes an
``.npz`` with

* ``X`` ``(n, D)`` float64 — standardised place descriptors, the model's inputs
  (:data:`sim.descriptors.DESCRIPTOR_NAMES` order; site-wide statistics);
* ``scene`` ``(n,)`` str — scene type of each sample;
* ``feature_names`` ``(D,)`` str — the descriptor names;
* ``swarm_features`` ``(n, F)`` float64 — the swarm-state features there
  (:data:`sim.features.FEATURE_NAMES`), for analysis only;
* ``behaviour`` ``(n, 5)`` float64 — the behaviour the swarm flew when sampled
  (:data:`sim.behaviour.BEHAVIOUR_NAMES` order), ``position_m`` ``(n, 3)`` its centre.

Each sample places a swarm in a random prototype formation, at a random
behaviour drawn from the default ranges, at a random free point of a tile of the
scene; the descriptors depend on the place only, the swarm features on both.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from sim.behaviour import RANGE_HIGH, RANGE_LOW, Behaviour
from sim.decision import local_region, window_half_m
from sim.descriptors import DESCRIPTOR_NAMES, place_descriptors
from sim.features import FEATURE_NAMES, compute_features
from sim.formations import nearest_prototype, prototype_offsets
from sim.occupancy import ObstacleSet
from sim.site import SCENE_TYPES, SceneTile, Site, generate_site
from sim.world import World

log = logging.getLogger(__name__)

MAX_TRIES = 200


def sample_features(
    *, samples_per_env: int, seed: int, num_drones: int = 5, progress: bool = False
) -> dict[str, NDArray[np.generic]]:
    """Sample features; returns the arrays written by :func:`main` (see module docstring)."""
    if samples_per_env < 1:
        raise ValueError(f"samples_per_env must be at least 1, got {samples_per_env}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 11]))
    site = generate_site(seed)
    places = place_descriptors(site)
    obstacles = ObstacleSet.from_site(site)
    world = World(site, np.tile([1.0, 1.0, 100.0], (num_drones, 1)))
    rows: list[NDArray[np.float64]] = []
    swarm: list[NDArray[np.float64]] = []
    scenes: list[str] = []
    behaviours: list[NDArray[np.float64]] = []
    centres: list[NDArray[np.float64]] = []
    bar = tqdm(
        total=samples_per_env * len(SCENE_TYPES),
        disable=not progress,
        file=sys.stderr,
        desc="features",
    )
    try:
        for scene in SCENE_TYPES:
            tiles = site.tiles_of(scene)
            for _ in range(samples_per_env):
                x, behaviour, centre = _one_sample(rng, site, tiles, obstacles, world, num_drones)
                rows.append(places.at(centre[:2]))
                swarm.append(x)
                scenes.append(scene)
                behaviours.append(behaviour.to_array())
                centres.append(centre)
                bar.update(1)
    finally:
        bar.close()
        world.close()
    return {
        "X": np.array(rows, dtype=np.float64),
        "scene": np.array(scenes, dtype=str),
        "feature_names": np.array(DESCRIPTOR_NAMES, dtype=str),
        "swarm_features": np.array(swarm, dtype=np.float64),
        "swarm_feature_names": np.array(FEATURE_NAMES, dtype=str),
        "behaviour": np.array(behaviours, dtype=np.float64),
        "position_m": np.array(centres, dtype=np.float64),
    }


def _one_sample(
    rng: np.random.Generator,
    site: Site,
    tiles: tuple[SceneTile, ...],
    obstacles: ObstacleSet,
    world: World,
    n: int,
) -> tuple[NDArray[np.float64], Behaviour, NDArray[np.float64]]:
    for _ in range(MAX_TRIES):
        behaviour = Behaviour.from_array(rng.uniform(RANGE_LOW, RANGE_HIGH))
        tile = tiles[int(rng.integers(len(tiles)))]
        x0, y0, x1, y1 = tile.rect_m
        centre_xy = rng.uniform([x0 + 5.0, y0 + 5.0], [x1 - 5.0, y1 - 5.0])
        heading = float(rng.uniform(-math.pi, math.pi))
        rot = np.array(
            [[math.cos(heading), -math.sin(heading)], [math.sin(heading), math.cos(heading)]]
        )
        name = nearest_prototype(behaviour.formation)
        xy = centre_xy + prototype_offsets(name, n) * behaviour.inner_m @ rot.T
        z = site.water_level_m + behaviour.height_m
        positions = np.column_stack([xy, np.full(n, z)])
        if not all(site.contains_xy(p) for p in xy):
            continue
        local = obstacles.local(centre_xy, 120.0)
        if local.count and float(local.clearance(positions).min()) < 1.0:
            continue  # inside or touching an obstacle: not a place a swarm can be
        direction = np.array([math.cos(heading), math.sin(heading), 0.0])
        velocities = np.tile(direction * behaviour.speed_mps * rng.uniform(0.5, 1.0), (n, 1))
        world.place(positions, velocities)
        region = local_region(
            local,
            centre_xy,
            band_m=(z - behaviour.safety_m, z + behaviour.safety_m),
            half_m=window_half_m(n, behaviour),
            site_bounds_m=site.bounds_m,
        )
        area = region.area_m2() if region is not None else 0.0
        x = compute_features(
            world,
            positions,
            velocities,
            formation_code=behaviour.formation,
            progress=float(rng.uniform(0.0, 1.0)),
            obstacles=local,
            region_area_m2=area,
        )
        return x, behaviour, positions.mean(axis=0)
    raise RuntimeError(f"no free sample point found in {MAX_TRIES} tries")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sim.dataset", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="output .npz file")
    parser.add_argument("--samples-per-env", type=int, default=220)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-drones", type=int, default=5)
    args = parser.parse_args(argv)
    if args.samples_per_env < 1:
        parser.error("--samples-per-env must be at least 1")
    if args.num_drones < 1:
        parser.error("--num-drones must be at least 1")
    data = sample_features(
        samples_per_env=args.samples_per_env,
        seed=args.seed,
        num_drones=args.num_drones,
        progress=True,
    )
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as fh:
        np.savez_compressed(fh, **data)  # type: ignore[arg-type]
    print(f"wrote {len(data['X'])} samples x {data['X'].shape[1]} features to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
