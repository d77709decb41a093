"""Scene generators for :func:`sim.site.generate_site` (private).

Each generator fills one tile rectangle with obstacles and victims. Sizes are
plausible for a flooded town: narrow streets 7–10 m wide between 8–35 m
buildings, city blocks 25–40 m with 60 m towers, trees with 4–12 m trunks and
2–4.5 m canopies, debris floating at the water level.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Rect = tuple[float, float, float, float]


@dataclass
class _Body:
    kind: Literal["building", "trunk", "canopy", "bridge", "debris"]
    shape: Literal["box", "cylinder", "sphere"]
    center_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float]
    radius_m: float
    height_m: float


@dataclass
class SceneBuilder:
    """Accumulates bodies and victims tile by tile from one random generator."""

    rng: np.random.Generator
    water_level_m: float
    bodies: list[_Body] = field(default_factory=list)
    victims_m: list[tuple[float, float, float]] = field(default_factory=list)
    _footprints: list[Rect] = field(default_factory=list)

    def build(self, scene: str, rect: Rect) -> None:
        generators: dict[str, Callable[[Rect], None]] = {
            "narrow_street": lambda r: self._streets(r, (12.0, 20.0), (7.0, 10.0), (8.0, 35.0)),
            "city_block": lambda r: self._streets(r, (25.0, 40.0), (14.0, 20.0), (15.0, 60.0)),
            "bridge": self._bridge,
            "river": self._river,
            "lake": self._lake,
            "park": self._park,
            "forest": self._forest,
            "county": self._county,
        }
        self._footprints = []
        generators[scene](rect)
        self._debris(rect, count=int(self.rng.integers(6, 12)))

    # -- primitives --------------------------------------------------------------------------

    def _box(
        self,
        kind: Literal["building", "bridge", "debris"],
        cx: float,
        cy: float,
        z0: float,
        hx: float,
        hy: float,
        height: float,
    ) -> None:
        self.bodies.append(
            _Body(kind, "box", (cx, cy, z0 + height / 2.0), (hx, hy, height / 2.0), 0.0, height)
        )
        self._footprints.append((cx - hx, cy - hy, cx + hx, cy + hy))

    def _tree(self, x: float, y: float, scale: float = 1.0) -> None:
        trunk_r = float(self.rng.uniform(0.2, 0.5))
        trunk_h = float(self.rng.uniform(4.0, 12.0)) * scale
        canopy_r = float(self.rng.uniform(2.0, 4.5)) * scale
        self.bodies.append(
            _Body("trunk", "cylinder", (x, y, trunk_h / 2.0), (0.0, 0.0, 0.0), trunk_r, trunk_h)
        )
        cz = trunk_h + 0.6 * canopy_r
        self.bodies.append(
            _Body("canopy", "sphere", (x, y, cz), (0.0, 0.0, 0.0), canopy_r, 2.0 * canopy_r)
        )

    def _free(self, x: float, y: float, margin: float) -> bool:
        return all(
            not (x0 - margin <= x <= x1 + margin and y0 - margin <= y <= y1 + margin)
            for x0, y0, x1, y1 in self._footprints
        )

    def _uniform_point(self, rect: Rect, inset: float) -> tuple[float, float]:
        x0, y0, x1, y1 = rect
        return (
            float(self.rng.uniform(x0 + inset, x1 - inset)),
            float(self.rng.uniform(y0 + inset, y1 - inset)),
        )

    def _victim_in_water(self, rect: Rect, count: int) -> None:
        for _ in range(count):
            for _attempt in range(50):
                x, y = self._uniform_point(rect, 5.0)
                if self._free(x, y, 2.0):
                    self.victims_m.append((x, y, self.water_level_m))
                    break

    def _victims_on_roofs(self, first_body: int, count: int) -> None:
        roofs = [b for b in self.bodies[first_body:] if b.kind == "building"]
        if not roofs:
            return
        for idx in self.rng.choice(len(roofs), size=min(count, len(roofs)), replace=False):
            b = roofs[int(idx)]
            self.victims_m.append((b.center_m[0], b.center_m[1], b.center_m[2] + b.height_m / 2))

    # -- scenes ------------------------------------------------------------------------------

    def _streets(
        self,
        rect: Rect,
        block: tuple[float, float],
        street: tuple[float, float],
        height: tuple[float, float],
    ) -> None:
        first = len(self.bodies)
        x0, y0, x1, y1 = rect
        x = x0 + float(self.rng.uniform(*street)) / 2.0
        while True:
            w = float(self.rng.uniform(*block))
            if x + w > x1 - street[0] / 2.0:
                break
            y = y0 + float(self.rng.uniform(*street)) / 2.0
            while True:
                d = float(self.rng.uniform(*block))
                if y + d > y1 - street[0] / 2.0:
                    break
                if self.rng.random() < 0.9:
                    h = float(self.rng.uniform(*height))
                    self._box("building", x + w / 2.0, y + d / 2.0, 0.0, w / 2.0, d / 2.0, h)
                y += d + float(self.rng.uniform(*street))
            x += w + float(self.rng.uniform(*street))
        self._victims_on_roofs(first, 2)
        self._victim_in_water(rect, 1)

    def _channel(self, rect: Rect, width_m: float) -> Rect:
        """A water channel along x through the middle of the tile, with trees on its banks."""
        x0, y0, x1, y1 = rect
        yc = (y0 + y1) / 2.0 + float(self.rng.uniform(-15.0, 15.0))
        channel = (x0, yc - width_m / 2.0, x1, yc + width_m / 2.0)
        for bank_y in (channel[1] - 4.0, channel[3] + 4.0):
            x = x0 + float(self.rng.uniform(3.0, 10.0))
            while x < x1 - 3.0:
                if self.rng.random() < 0.6:
                    self._tree(x, bank_y + float(self.rng.uniform(-1.5, 1.5)))
                x += float(self.rng.uniform(8.0, 16.0))
        return channel

    def _bridge(self, rect: Rect) -> None:
        first = len(self.bodies)
        channel = self._channel(rect, 40.0)
        x0, y0, x1, y1 = rect
        cx = float(self.rng.uniform(x0 + 25.0, x1 - 25.0))
        yc = (channel[1] + channel[3]) / 2.0
        deck_z = float(self.rng.uniform(7.0, 10.0))
        self._box("bridge", cx, yc, deck_z, 5.0, 35.0, 1.5)
        for py in (yc - 12.0, yc + 12.0):
            self._box("bridge", cx, py, 0.0, 1.5, 1.5, deck_z)
        for bank in ((y0, channel[1] - 8.0), (channel[3] + 8.0, y1)):
            for _ in range(int(self.rng.integers(2, 5))):
                for _attempt in range(20):
                    x = float(self.rng.uniform(x0 + 8.0, x1 - 8.0))
                    y = float(self.rng.uniform(bank[0] + 6.0, max(bank[0] + 6.5, bank[1] - 6.0)))
                    if self._free(x, y, 10.0):
                        h = float(self.rng.uniform(6.0, 18.0))
                        self._box("building", x, y, 0.0, 6.0, 5.0, h)
                        break
        self._victims_on_roofs(first, 1)
        self._victim_in_water(channel, 2)

    def _river(self, rect: Rect) -> None:
        channel = self._channel(rect, 70.0)
        self._victim_in_water(channel, 3)

    def _lake(self, rect: Rect) -> None:
        self._victim_in_water(rect, 3)

    def _park(self, rect: Rect) -> None:
        first = len(self.bodies)
        x, y = self._uniform_point(rect, 20.0)
        self._box("building", x, y, 0.0, 5.0, 4.0, float(self.rng.uniform(4.0, 6.0)))
        self._scatter_trees(rect, count=int(self.rng.integers(25, 40)), spacing_m=9.0)
        self._victims_on_roofs(first, 1)
        self._victim_in_water(rect, 2)

    def _forest(self, rect: Rect) -> None:
        self._scatter_trees(rect, count=300, spacing_m=7.0)
        self._victim_in_water(rect, 3)

    def _county(self, rect: Rect) -> None:
        first = len(self.bodies)
        for _ in range(int(self.rng.integers(10, 16))):
            for _attempt in range(20):
                x, y = self._uniform_point(rect, 8.0)
                if self._free(x, y, 12.0):
                    hx, hy = float(self.rng.uniform(4.0, 6.0)), float(self.rng.uniform(4.0, 6.0))
                    self._box("building", x, y, 0.0, hx, hy, float(self.rng.uniform(5.0, 9.0)))
                    break
        self._scatter_trees(rect, count=int(self.rng.integers(20, 35)), spacing_m=10.0)
        self._victims_on_roofs(first, 1)
        self._victim_in_water(rect, 2)

    def _scatter_trees(self, rect: Rect, *, count: int, spacing_m: float) -> None:
        """Dart throwing with a minimum spacing, away from buildings; leaves clearings."""
        placed: list[tuple[float, float]] = []
        clearing = self._uniform_point(rect, 25.0)
        for _ in range(count * 4):
            if len(placed) >= count:
                break
            x, y = self._uniform_point(rect, 3.0)
            if np.hypot(x - clearing[0], y - clearing[1]) < 20.0:
                continue
            if not self._free(x, y, 5.0):
                continue
            if any((x - px) ** 2 + (y - py) ** 2 < spacing_m**2 for px, py in placed):
                continue
            placed.append((x, y))
            self._tree(x, y)

    def _debris(self, rect: Rect, *, count: int) -> None:
        for _ in range(count):
            for _attempt in range(20):
                x, y = self._uniform_point(rect, 3.0)
                if self._free(x, y, 2.0):
                    hx, hy = float(self.rng.uniform(0.5, 1.5)), float(self.rng.uniform(0.5, 1.5))
                    h = float(self.rng.uniform(0.5, 1.5))
                    self._box("debris", x, y, self.water_level_m - 0.3, hx, hy, h)
                    break
