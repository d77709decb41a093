"""The eight environment archetypes and a feature generator that mirrors them.

Each scene type of the flood site (docs/method.md §6) is described by six
interpretable descriptors in [0, 1]. **The numbers below are synthetic**: chosen
by hand to order the scenes from cluttered to open as the paper describes
(§IV-A), not measured and not the paper's data.

| scene | clutter | openness | water | building_height | vegetation | structure |
|---|---|---|---|---|---|---|
| narrow_street | 0.85 | 0.10 | 0.10 | 0.55 | 0.05 | 0.80 |
| city_block | 0.60 | 0.30 | 0.10 | 0.85 | 0.05 | 0.95 |
| bridge | 0.40 | 0.55 | 0.60 | 0.30 | 0.05 | 0.70 |
| river | 0.15 | 0.75 | 0.80 | 0.10 | 0.20 | 0.30 |
| lake | 0.05 | 0.95 | 0.95 | 0.00 | 0.05 | 0.05 |
| park | 0.25 | 0.75 | 0.15 | 0.05 | 0.45 | 0.40 |
| forest | 0.90 | 0.15 | 0.05 | 0.00 | 0.95 | 0.10 |
| county | 0.20 | 0.80 | 0.10 | 0.15 | 0.30 | 0.25 |

``building_height`` 1.0 stands for 60 m buildings. Within a scene every
descriptor varies with standard deviation :data:`WITHIN_SCENE_SD`.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

SCENES: Final[tuple[str, ...]] = (
    "narrow_street",
    "city_block",
    "bridge",
    "river",
    "lake",
    "park",
    "forest",
    "county",
)
DESCRIPTORS: Final[tuple[str, ...]] = (
    "clutter",
    "openness",
    "water",
    "building_height",
    "vegetation",
    "structure",
)
ARCHETYPES: Final[dict[str, tuple[float, ...]]] = {
    "narrow_street": (0.85, 0.10, 0.10, 0.55, 0.05, 0.80),
    "city_block": (0.60, 0.30, 0.10, 0.85, 0.05, 0.95),
    "bridge": (0.40, 0.55, 0.60, 0.30, 0.05, 0.70),
    "river": (0.15, 0.75, 0.80, 0.10, 0.20, 0.30),
    "lake": (0.05, 0.95, 0.95, 0.00, 0.05, 0.05),
    "park": (0.25, 0.75, 0.15, 0.05, 0.45, 0.40),
    "forest": (0.90, 0.15, 0.05, 0.00, 0.95, 0.10),
    "county": (0.20, 0.80, 0.10, 0.15, 0.30, 0.25),
}
WITHIN_SCENE_SD: Final[float] = 0.06

FEATURE_NAMES: Final[tuple[str, ...]] = (
    "ray_dist_mean_m",
    "ray_dist_min_m",
    "ray_dist_std_m",
    "frac_building",
    "frac_tree",
    "frac_water",
    "frac_ground",
    "building_height_m",
    "obstacle_density",
    "nearest_obstacle_m",
    "free_region_area_m2",
    "mrs_speed_mps",
    "mrs_spread_m",
    "mrs_height_m",
    "mrs_formation",
    "mission_progress",
)
"""Names of the 16 generated features (visual, MRS status, MRS–environment)."""


def check_scene(scene: str) -> str:
    if scene not in ARCHETYPES:
        raise ValueError(f"scene must be one of {', '.join(SCENES)}; got {scene!r}")
    return scene


def archetype(scene: str) -> Array:
    """``(6,)`` descriptors of ``scene``'s archetype (see the module table)."""
    return np.asarray(ARCHETYPES[check_scene(scene)], dtype=np.float64)


def sample_descriptors(scene: str, n: int, rng: np.random.Generator) -> Array:
    """``(n, 6)`` descriptors of ``n`` places in ``scene``, clipped to [0, 1]."""
    centre = archetype(scene)
    z = centre + WITHIN_SCENE_SD * rng.standard_normal((n, centre.size))
    return np.clip(z, 0.0, 1.0)


def features_from_descriptors(z: Array, rng: np.random.Generator) -> Array:
    """``(n, 16)`` raw features (:data:`FEATURE_NAMES`, their units) from ``(n, 6)`` descriptors.

    A fixed nonlinear sensor model plus measurement noise; the MRS-status
    features are independent of the environment (nuisance inputs).
    """
    clutter, openness, water, height, veg, structure = z.T
    n = z.shape[0]

    def noisy(values: Array, sd: float) -> Array:
        return values + sd * rng.standard_normal(n)

    built = clutter * structure
    cols: list[Array] = [
        noisy(5.0 + 40.0 * openness**1.5, 1.5),
        noisy(1.0 + 25.0 * (1.0 - clutter) ** 2, 0.8),
        noisy(2.0 + 10.0 * structure * (1.0 - water), 0.8),
        noisy(0.7 * built, 0.03),
        noisy(0.8 * veg * (1.0 - water), 0.03),
        noisy(water, 0.03),
        noisy(np.clip(1.0 - 0.7 * built - 0.8 * veg - water, 0.0, 1.0), 0.03),
        noisy(60.0 * height, 2.0),
        noisy(clutter, 0.04),
        noisy(1.0 + 25.0 * (1.0 - clutter) * (0.5 + 0.5 * openness), 0.8),
        noisy(50.0 + 2000.0 * openness**2, 60.0),
        rng.uniform(0.5, 12.0, size=(n,)),
        rng.uniform(4.0, 40.0, size=(n,)),
        rng.uniform(5.0, 80.0, size=(n,)),
        rng.uniform(0.0, 1.0, size=(n,)),
        rng.uniform(0.0, 1.0, size=(n,)),
    ]
    return np.stack(cols, axis=1)


def descriptors_from_features(X: Array, scenes: NDArray[np.str_], *, seed: int = 0) -> Array:
    """``(n, 6)`` descriptors for rows of a foreign dataset (e.g. ``sim.dataset``).

    A dataset's features need not match :data:`FEATURE_NAMES`, so each row gets
    its scene's archetype plus a small smooth perturbation from a fixed random
    projection of its standardised features (so places within a scene differ
    the way their features differ).
    """
    sd = X.std(axis=0)
    xs = (X - X.mean(axis=0)) / np.where(sd > 1e-12, sd, 1.0)
    proj = np.random.default_rng(seed).standard_normal((X.shape[1], len(DESCRIPTORS)))
    shift = np.tanh(xs @ proj / np.sqrt(X.shape[1]))
    centres = np.stack([archetype(str(s)) for s in scenes])
    out: Array = np.clip(centres + 1.5 * WITHIN_SCENE_SD * shift, 0.0, 1.0)
    return out
