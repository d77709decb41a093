"""Place descriptors: what the site looks like around a point, whatever the swarm does.

These are the preference model's inputs x (the paper's §IV-B visual features,
without the MRS status and MRS–environment relations, which feed back on
themselves in a closed loop: prediction → behaviour → features → prediction).
Every descriptor is a function of the site and a ground position only, computed
once per site on a raster of :data:`CELL_M` cells:

* class fractions (buildings, trees, bridge, debris, open water) within discs
  of :data:`NEAR_M` and :data:`FAR_M`;
* obstacle density and the mean and largest obstacle top height around the point;
* clearance at fixed reference heights (distance to the nearest footprint whose
  top reaches above that height, capped at :data:`CLEARANCE_CAP_M`), the
  isotropic counterpart of ray casts at those heights;
* each of those in its scene type's typical value (``typical_<name>``: its mean
  over every cell of the site whose scene type is the place's), so that a model
  can tell what varies between kinds of place from what varies inside one;
* the scene type as an indicator per type (scene identity).

Values are standardised with site-wide statistics (mean and spread over every
cell of the site) fixed when the site is generated, never with anyone's answers;
a typical value with its descriptor's statistics, so the two read on one scale.
:meth:`PlaceDescriptors.at` reads them at a point by bilinear interpolation, so
they change smoothly along a flight.

Usage::

    places = place_descriptors(site)        # cached per site layout
    x = places.at(swarm_centroid_xy)        # (D,) standardised, DESCRIPTOR_NAMES order
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, signal

from sim.site import SCENE_TYPES, Site

CELL_M: Final = 2.0
"""Raster cell size, metres."""
NEAR_M: Final = 20.0
FAR_M: Final = 60.0
"""Radii of the near and far discs, metres."""
CLEARANCE_CAP_M: Final = 60.0
REFERENCE_HEIGHTS_M: Final = (5.0, 20.0, 40.0)
"""Heights above the water at which clearance is measured."""

_BASE: Final[tuple[tuple[str, str, str], ...]] = (
    ("building_frac_20m", "1", "share of the 20 m disc covered by building footprints"),
    ("building_frac_60m", "1", "share of the 60 m disc covered by building footprints"),
    ("tree_frac_20m", "1", "share of the 20 m disc covered by trunks and canopies"),
    ("tree_frac_60m", "1", "share of the 60 m disc covered by trunks and canopies"),
    ("bridge_frac_60m", "1", "share of the 60 m disc covered by bridge decks"),
    ("debris_frac_60m", "1", "share of the 60 m disc covered by floating debris"),
    ("open_water_frac_20m", "1", "share of the 20 m disc that is open water (no footprint)"),
    ("open_water_frac_60m", "1", "share of the 60 m disc that is open water (no footprint)"),
    ("obstacle_density_60m", "1/ha", "obstacles per hectare within 60 m"),
    ("top_height_mean_60m", "m", "mean top height above the water of covered ground in 60 m"),
    ("top_height_max_60m", "m", "largest top height above the water within a 120 m square"),
    ("clearance_5m_m", "m", "distance to the nearest footprint reaching above 5 m (capped)"),
    ("clearance_20m_m", "m", "distance to the nearest footprint reaching above 20 m (capped)"),
    ("clearance_40m_m", "m", "distance to the nearest footprint reaching above 40 m (capped)"),
    ("clearance_5m_mean_60m", "m", "mean of clearance_5m_m over the 60 m disc"),
)
_SCENE: Final[tuple[tuple[str, str, str], ...]] = tuple(
    (f"scene_{s}", "1", f"1 where the scene type is {s.replace('_', ' ')}, else 0")
    for s in SCENE_TYPES
)
_TYPICAL: Final[tuple[tuple[str, str, str], ...]] = tuple(
    (f"typical_{name}", unit, f"{name} averaged over the site's cells of the place's scene type")
    for name, unit, _ in _BASE
)
DESCRIPTORS: Final = _BASE + _TYPICAL + _SCENE

DESCRIPTOR_NAMES: Final[tuple[str, ...]] = tuple(d[0] for d in DESCRIPTORS)
"""Order of the entries of a descriptor vector (D = 38: 15 place descriptors, their 15
scene-typical values, 8 scene indicators)."""
TYPICAL_OF: Final[tuple[tuple[int, int], ...]] = tuple(
    (j, len(_BASE) + j) for j in range(len(_BASE))
)
"""``(descriptor, its typical value)`` index pairs in :data:`DESCRIPTOR_NAMES`."""
DESCRIPTOR_UNITS: Final[dict[str, str]] = {d[0]: d[1] for d in DESCRIPTORS}
DESCRIPTOR_MEANINGS: Final[dict[str, str]] = {d[0]: d[2] for d in DESCRIPTORS}
_SD_FLOOR: Final = 1e-9
_TYPICAL_SLICE: Final = slice(len(_BASE), 2 * len(_BASE))
_SCENE_SLICE: Final = slice(2 * len(_BASE), 2 * len(_BASE) + len(SCENE_TYPES))
SCENE_COLUMNS: Final = _SCENE_SLICE
"""Where the scene indicators are in a descriptor vector."""


@dataclass(frozen=True, eq=False)
class PlaceDescriptors:
    """Descriptors of every raster cell of one site.

    Attributes:
        raw: ``(H, W, D)`` descriptors in their units; cell ``(i, j)`` is centred at
            ``((j + 0.5) · cell_m, (i + 0.5) · cell_m)`` in the world frame.
        mean, sd: ``(D,)`` site-wide statistics used to standardise (a typical value's
            are its descriptor's).
        cell_m: raster cell size, metres.
        typical: ``(S, 15)`` each scene type's typical place descriptors, their units
            (:data:`sim.site.SCENE_TYPES` order; a type the site lacks has the
            site-wide mean).
    """

    raw: NDArray[np.float64]
    mean: NDArray[np.float64]
    sd: NDArray[np.float64]
    cell_m: float
    typical: NDArray[np.float64]

    @property
    def standardised(self) -> NDArray[np.float64]:
        """``(H, W, D)`` descriptors standardised with the site-wide statistics."""
        out: NDArray[np.float64] = (self.raw - self.mean) / self.sd
        return out

    def at(
        self, xy_m: NDArray[np.float64] | tuple[float, float], *, scene: str | None = None
    ) -> NDArray[np.float64]:
        """``(D,)`` standardised descriptors at world point ``xy_m`` (bilinear; clamped
        to the site). With ``scene``, the scene indicators say that scene (the mission
        passes its segment's scene, so a reading a few metres past a tile edge, before
        the segment changes, does not already predict for the next scene), and the
        typical values are that scene's."""
        raw = self.raw_at(xy_m)
        if scene is not None:
            if scene not in SCENE_TYPES:
                raise ValueError(f"scene must be one of {', '.join(SCENE_TYPES)}, got {scene!r}")
            index = SCENE_TYPES.index(scene)
            raw[_SCENE_SLICE] = 0.0
            raw[_SCENE_SLICE.start + index] = 1.0
            raw[_TYPICAL_SLICE] = self.typical[index]
        out: NDArray[np.float64] = (raw - self.mean) / self.sd
        return out

    def raw_at(self, xy_m: NDArray[np.float64] | tuple[float, float]) -> NDArray[np.float64]:
        """``(D,)`` descriptors in their units at world point ``xy_m``."""
        x, y = float(xy_m[0]), float(xy_m[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"xy_m must be finite, got {(x, y)}")
        h, w = self.raw.shape[:2]
        fx = min(max(x / self.cell_m - 0.5, 0.0), w - 1.0)
        fy = min(max(y / self.cell_m - 0.5, 0.0), h - 1.0)
        j0, i0 = min(int(fx), w - 2), min(int(fy), h - 2)
        tx, ty = fx - j0, fy - i0
        g = self.raw
        out: NDArray[np.float64] = (1 - ty) * ((1 - tx) * g[i0, j0] + tx * g[i0, j0 + 1]) + ty * (
            (1 - tx) * g[i0 + 1, j0] + tx * g[i0 + 1, j0 + 1]
        )
        return out


_CACHE: dict[tuple[int, float, tuple[str, ...]], PlaceDescriptors] = {}
_CACHE_LOCK = threading.Lock()


def place_descriptors(site: Site) -> PlaceDescriptors:
    """The descriptors of ``site`` (computed once per layout: seed, size and scenes)."""
    key = (site.seed, site.size_m, tuple(t.scene for t in site.scenes))
    with _CACHE_LOCK:
        cached = _CACHE.get(key)
    if cached is not None:
        return cached
    places = compute_place_descriptors(site)
    with _CACHE_LOCK:
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = places
    return places


def _disc(radius_m: float, cell_m: float) -> NDArray[np.float64]:
    r = math.ceil(radius_m / cell_m)
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    out: NDArray[np.float64] = ((xx**2 + yy**2) * cell_m**2 <= radius_m**2).astype(np.float64)
    return out


def _rasters(site: Site, cell_m: float) -> dict[str, NDArray[np.float64]]:
    """Per-cell class masks, top heights above the water and obstacle centres."""
    n = round(site.size_m / cell_m)
    centres = (np.arange(n) + 0.5) * cell_m
    gx, gy = np.meshgrid(centres, centres)  # (n, n): row = y, column = x
    out = {k: np.zeros((n, n)) for k in ("building", "tree", "bridge", "debris", "top", "count")}
    water = site.water_level_m
    for body in site.bodies:
        cx, cy, cz = (float(v) for v in body.center_m)
        if body.shape == "box":
            hx, hy, hz = (float(v) for v in body.half_extents_m)
            reach = max(hx, hy)
            top = cz + hz
        else:
            hx = hy = reach = float(body.radius_m)
            top = cz + (body.height_m / 2.0 if body.shape == "cylinder" else body.radius_m)
        j0 = max(int((cx - reach) / cell_m), 0)
        j1 = min(int((cx + reach) / cell_m) + 1, n)
        i0 = max(int((cy - reach) / cell_m), 0)
        i1 = min(int((cy + reach) / cell_m) + 1, n)
        if j0 >= j1 or i0 >= i1:
            continue
        px, py = gx[i0:i1, j0:j1], gy[i0:i1, j0:j1]
        if body.shape == "box":
            inside = (np.abs(px - cx) <= hx) & (np.abs(py - cy) <= hy)
        else:
            inside = (px - cx) ** 2 + (py - cy) ** 2 <= reach**2
        kind = "tree" if body.kind in ("trunk", "canopy") else body.kind
        out[kind][i0:i1, j0:j1] = np.maximum(out[kind][i0:i1, j0:j1], inside)
        patch = out["top"][i0:i1, j0:j1]
        out["top"][i0:i1, j0:j1] = np.where(inside, np.maximum(patch, top - water), patch)
        ci, cj = min(max(int(cy / cell_m), 0), n - 1), min(max(int(cx / cell_m), 0), n - 1)
        out["count"][ci, cj] += 1.0
    return out


def compute_place_descriptors(site: Site, *, cell_m: float = CELL_M) -> PlaceDescriptors:
    """Compute the descriptors of every cell of ``site`` (about a second at 2 m cells)."""
    if not (math.isfinite(cell_m) and 0.5 <= cell_m <= 10.0):
        raise ValueError(f"cell_m must be in [0.5, 10] m, got {cell_m!r}")
    r = _rasters(site, cell_m)
    ones = np.ones_like(r["top"])
    covered = np.clip(r["building"] + r["tree"] + r["bridge"] + r["debris"], 0.0, 1.0)

    def disc_mean(field: NDArray[np.float64], radius_m: float) -> NDArray[np.float64]:
        k = _disc(radius_m, cell_m)
        total = signal.fftconvolve(field, k, mode="same")
        weight = signal.fftconvolve(ones, k, mode="same")  # off-site cells do not count
        out: NDArray[np.float64] = np.clip(total / np.maximum(weight, 1e-9), 0.0, None)
        return out

    def clearance(height_m: float) -> NDArray[np.float64]:
        blocked = r["top"] > height_m
        if not blocked.any():
            return np.full_like(r["top"], CLEARANCE_CAP_M)
        dist = ndimage.distance_transform_edt(~blocked) * cell_m
        return np.minimum(np.asarray(dist, dtype=np.float64), CLEARANCE_CAP_M)

    far_cover = disc_mean(covered, FAR_M)
    height_sum = disc_mean(r["top"] * covered, FAR_M)
    square = int(2 * FAR_M / cell_m) + 1
    clear5 = clearance(REFERENCE_HEIGHTS_M[0])
    hectare_cells = 1e4 / cell_m**2
    base = [
        disc_mean(r["building"], NEAR_M),
        disc_mean(r["building"], FAR_M),
        disc_mean(r["tree"], NEAR_M),
        disc_mean(r["tree"], FAR_M),
        disc_mean(r["bridge"], FAR_M),
        disc_mean(r["debris"], FAR_M),
        disc_mean(1.0 - covered, NEAR_M),
        1.0 - far_cover,
        disc_mean(r["count"], FAR_M) * hectare_cells,
        np.where(far_cover > 1e-6, height_sum / np.maximum(far_cover, 1e-6), 0.0),
        ndimage.maximum_filter(r["top"], size=square, mode="nearest"),
        clear5,
        clearance(REFERENCE_HEIGHTS_M[1]),
        clearance(REFERENCE_HEIGHTS_M[2]),
        disc_mean(clear5, FAR_M),
    ]
    n = r["top"].shape[0]
    scene = np.zeros((n, n, len(SCENE_TYPES)))
    for tile in site.scenes:
        x0, y0, x1, y1 = tile.rect_m
        j0, j1 = round(x0 / cell_m), round(x1 / cell_m)
        i0, i1 = round(y0 / cell_m), round(y1 / cell_m)
        scene[i0:i1, j0:j1, SCENE_TYPES.index(tile.scene)] = 1.0
    places = np.stack(base, axis=-1)
    flat_places = places.reshape(-1, places.shape[-1])
    flat_scene = scene.reshape(-1, scene.shape[-1])
    counts = flat_scene.sum(axis=0)
    place_mean = flat_places.mean(axis=0)
    typical = np.where(
        counts[:, None] > 0,
        (flat_scene.T @ flat_places) / np.maximum(counts, 1.0)[:, None],
        place_mean[None, :],
    )
    raw = np.concatenate([places, scene @ typical, scene], axis=-1)
    flat = raw.reshape(-1, raw.shape[-1])
    mean, sd = flat.mean(axis=0), flat.std(axis=0)
    mean[_TYPICAL_SLICE], sd[_TYPICAL_SLICE] = place_mean, flat_places.std(axis=0)
    return PlaceDescriptors(
        raw=raw,
        mean=mean,
        sd=np.where(sd > _SD_FLOOR, sd, 1.0),
        cell_m=float(cell_m),
        typical=typical,
    )
