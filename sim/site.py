"""The flood site (docs/method.md §6): a seeded 400 m × 400 m layout of eight scene types.

World frame: x east, y north, z up, metres; the flood is a water plane at
``water_level_m`` and the origin is the south-west corner of the site. Every
obstacle is a :class:`SiteBody` (a box, cylinder or sphere tagged with its class);
:mod:`sim.world` turns them into pybullet bodies and :mod:`sim.occupancy` into
grids and 2D cross-sections.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from sim._scenes import SceneBuilder

SCENE_TYPES: Final[tuple[str, ...]] = (
    "narrow_street",
    "city_block",
    "bridge",
    "river",
    "lake",
    "park",
    "forest",
    "county",
)
"""The eight scene types; cluttered (narrow street, forest), structured (city
block, bridge, county) and open space (river, lake, park)."""

BodyKind = Literal["building", "trunk", "canopy", "bridge", "debris"]
BodyShape = Literal["box", "cylinder", "sphere"]

_TILE_COLUMNS: Final = 4
_TILE_ROWS: Final = 2


@dataclass(frozen=True, eq=False)
class SiteBody:
    """One static obstacle.

    Attributes:
        kind: semantic class of the body.
        shape: collision shape.
        center_m: ``(3,)`` centre in the world frame, metres (for a cylinder the
            middle of its axis, which is vertical).
        half_extents_m: ``(3,)`` box half sizes along x, y, z (zeros for other shapes).
        radius_m: cylinder or sphere radius (0 for boxes).
        height_m: cylinder height; sphere diameter; box full height.
    """

    kind: BodyKind
    shape: BodyShape
    center_m: NDArray[np.float64]
    half_extents_m: NDArray[np.float64]
    radius_m: float
    height_m: float


@dataclass(frozen=True, eq=False)
class SceneTile:
    """A rectangle of the site holding one scene type.

    Attributes:
        scene: scene type, one of :data:`SCENE_TYPES`.
        rect_m: ``(xmin, ymin, xmax, ymax)`` in the world frame, metres.
    """

    scene: str
    rect_m: tuple[float, float, float, float]

    def contains(self, xy: NDArray[np.float64]) -> bool:
        x0, y0, x1, y1 = self.rect_m
        return bool(x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1)


@dataclass(frozen=True, eq=False)
class Site:
    """A generated flood site.

    Attributes:
        seed: the seed it was generated from.
        size_m: side of the square site, metres.
        water_level_m: height of the flood plane, metres.
        scenes: the scene tiles covering the site.
        bodies: every static obstacle.
        victims_m: ``(k, 3)`` victim positions (roofs, water, open ground), metres.
    """

    seed: int
    size_m: float
    water_level_m: float
    scenes: tuple[SceneTile, ...]
    bodies: tuple[SiteBody, ...]
    victims_m: NDArray[np.float64]

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the site, metres."""
        return (0.0, 0.0, self.size_m, self.size_m)

    def scene_at(self, xy: NDArray[np.float64] | tuple[float, float]) -> str:
        """Scene type at world point ``xy`` ``(2,)`` (metres); the nearest tile if outside."""
        p = np.asarray(xy, dtype=np.float64)[:2]
        if not np.all(np.isfinite(p)):
            raise ValueError(f"xy must be finite, got {p}")
        best, best_d = self.scenes[0].scene, np.inf
        for tile in self.scenes:
            x0, y0, x1, y1 = tile.rect_m
            dx = max(x0 - p[0], 0.0, p[0] - x1)
            dy = max(y0 - p[1], 0.0, p[1] - y1)
            d = float(np.hypot(dx, dy))
            if d == 0.0:
                return tile.scene
            if d < best_d:
                best, best_d = tile.scene, d
        return best

    def tiles_of(self, scene: str) -> tuple[SceneTile, ...]:
        """The tiles of one scene type."""
        return tuple(t for t in self.scenes if t.scene == scene)

    def contains_xy(self, xy: NDArray[np.float64]) -> bool:
        """Whether ``xy`` ``(2,)`` lies on the site."""
        return bool(0.0 <= xy[0] <= self.size_m and 0.0 <= xy[1] <= self.size_m)


def generate_site(
    seed: int, *, scene_types: tuple[str, ...] | None = None, size_m: float = 400.0
) -> Site:
    """Generate the flood site for ``seed``; the same seed gives the same site.

    The site is split into a 4 × 2 grid of tiles. With ``scene_types=None`` the
    eight scene types are shuffled onto the tiles; otherwise the given types are
    shuffled and repeated until the tiles are filled (one type fills the site).

    Args:
        seed: random seed.
        scene_types: subset of :data:`SCENE_TYPES`, or ``None`` for all eight.
        size_m: side of the square site, metres (at least 100).

    Raises:
        ValueError: on an unknown or empty scene list, or a site smaller than 100 m.
    """
    if not np.isfinite(size_m) or size_m < 100.0:
        raise ValueError(f"size_m must be at least 100 m, got {size_m}")
    types = SCENE_TYPES if scene_types is None else tuple(scene_types)
    if not types:
        raise ValueError("scene_types must not be empty")
    unknown = [s for s in types if s not in SCENE_TYPES]
    if unknown:
        raise ValueError(f"unknown scene types {unknown}; known: {SCENE_TYPES}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2026]))
    order = [types[i] for i in rng.permutation(len(types))]
    n_tiles = _TILE_COLUMNS * _TILE_ROWS
    assigned = [order[i % len(order)] for i in range(n_tiles)]
    tile_w, tile_h = size_m / _TILE_COLUMNS, size_m / _TILE_ROWS
    water_level_m = 0.5
    builder = SceneBuilder(rng=rng, water_level_m=water_level_m)
    tiles: list[SceneTile] = []
    for k, scene in enumerate(assigned):
        col, row = k % _TILE_COLUMNS, k // _TILE_COLUMNS
        rect = (col * tile_w, row * tile_h, (col + 1) * tile_w, (row + 1) * tile_h)
        tiles.append(SceneTile(scene=scene, rect_m=rect))
        builder.build(scene, rect)
    bodies = tuple(
        SiteBody(
            kind=b.kind,
            shape=b.shape,
            center_m=np.asarray(b.center_m, dtype=np.float64),
            half_extents_m=np.asarray(b.half_extents_m, dtype=np.float64),
            radius_m=b.radius_m,
            height_m=b.height_m,
        )
        for b in builder.bodies
    )
    victims = np.asarray(builder.victims_m, dtype=np.float64).reshape(-1, 3)
    return Site(
        seed=int(seed),
        size_m=float(size_m),
        water_level_m=water_level_m,
        scenes=tuple(tiles),
        bodies=bodies,
        victims_m=victims,
    )
