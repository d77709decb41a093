"""Steps 2–3 of a decision point (docs/method.md §5): local free region and behaviour adjustment."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import FORMATION_PROTOTYPES, Behaviour
from sim.formations import (
    PROTOTYPE_CODES,
    FormationAdjuster,
    nearest_prototype,
    prototype_offsets,
)
from sim.occupancy import ObstacleSet
from sim.protocols import PreferenceEstimate
from sim.regions import ConvexRegion, bounds_region, largest_free_region

SWITCH_MARGIN_M2 = 25.0
"""When the wanted prototype does not fit, a fallback other than the one flown must lower
the loss by this much to replace it (two near-equal fallbacks do not alternate)."""
FORMATION_CODE_BAND = 0.03
"""Hysteresis of the wanted prototype on the formation-code axis: the prototype flown
stays wanted while the target code is at most this much nearer another prototype's code.
Prototype codes are at least 0.2 apart, so a target on a prototype's code always wants
that prototype (docs/decisions/segments-and-holds.md)."""

_LABELS = {p.name: p.label for p in FORMATION_PROTOTYPES}


def formation_label(name: str) -> str:
    """What a person reads for prototype ``name`` ("line abreast")."""
    return _LABELS.get(name, name)


def wanted_prototype(code: float, current: str | None, *, band: float = FORMATION_CODE_BAND) -> str:
    """The prototype a target's formation ``code`` asks for: the nearest by code, but
    the one flown now (``current``) while ``code`` is within ``band`` of being as near
    to it (a predicted code halfway between two prototypes does not flip with every
    small move of the prediction; an answer, ``band`` 0, wants its nearest)."""
    nearest = nearest_prototype(code)
    if current in PROTOTYPE_CODES and current != nearest:
        to_current = abs(PROTOTYPE_CODES[current] - code)
        if to_current <= abs(PROTOTYPE_CODES[nearest] - code) + band:
            return current
    return nearest


def window_half_m(n: int, behaviour: Behaviour) -> float:
    """Half side of the local IRIS window: room for the formation plus the safety margin."""
    return min(max(0.6 * n * behaviour.inner_m + behaviour.safety_m + 20.0, 40.0), 160.0)


def local_region(
    obstacles: ObstacleSet,
    seed_xy_m: NDArray[np.float64],
    *,
    band_m: tuple[float, float],
    half_m: float,
    site_bounds_m: tuple[float, float, float, float],
) -> ConvexRegion | None:
    """IRIS region around ``seed_xy_m`` for flight in the height band ``band_m``
    ``(z_lo, z_hi)`` (world z, metres; the flying heights widened by the safety
    distance); ``None`` if the seed is inside an obstacle footprint.

    Obstacles reaching into the band whose footprints meet the window enter as
    polygons; the window is clipped to the site.
    """
    x, y = float(seed_xy_m[0]), float(seed_xy_m[1])
    sx0, sy0, sx1, sy1 = site_bounds_m
    bounds = (
        max(x - half_m, sx0),
        max(y - half_m, sy0),
        min(x + half_m, sx1),
        min(y + half_m, sy1),
    )
    if not (bounds[0] < x < bounds[2] and bounds[1] < y < bounds[3]):
        return None
    near = obstacles.local(np.array([x, y]), half_m * math.sqrt(2.0))
    polys = [
        p
        for p in near.polygons(*band_m)
        if p[:, 0].max() >= bounds[0]
        and p[:, 0].min() <= bounds[2]
        and p[:, 1].max() >= bounds[1]
        and p[:, 1].min() <= bounds[3]
    ]
    seed = np.array([x, y])
    if not polys:
        return bounds_region(seed, bounds)
    try:
        return largest_free_region(polys, seed, bounds)
    except ValueError:
        return None


@dataclass(frozen=True, eq=False)
class Adjustment:
    """Result of step 3: H'', the prototype and its slots.

    Attributes:
        behaviour: H''.
        formation: prototype name.
        slot_offsets_m: ``(n, 2)`` slot offsets from the formation centre, world frame.
        center_offset_m: ``(2,)`` formation centre minus the path point.
        heading_rad: heading the offsets were laid out for.
        loss: adjustment loss, ``None`` for the fallback.
        wanted: the prototype the target asked for (:func:`wanted_prototype`).
        override: why ``formation`` is not ``wanted`` (a sentence for the participant
            and the export), ``None`` when it is.
    """

    behaviour: Behaviour
    formation: str
    slot_offsets_m: NDArray[np.float64]
    center_offset_m: NDArray[np.float64]
    heading_rad: float
    loss: float | None
    wanted: str = "column"
    override: str | None = None

    def slots_xy(
        self,
        carrot_m: NDArray[np.float64],
        heading_rad: float,
        trail: Callable[[float, int], NDArray[np.float64]],
    ) -> NDArray[np.float64]:
        """World slots ``(n, 2)`` with the formation centred on the carrot and turned to
        ``heading_rad``; for the fallback, single file along ``trail(spacing, n)`` (the
        route just flown, which A* kept free at the safety distance)."""
        if self.loss is None:
            return trail(self.behaviour.inner_m, len(self.slot_offsets_m))
        turn = heading_rad - self.heading_rad
        c, s = math.cos(turn), math.sin(turn)
        ox, oy = float(self.center_offset_m[0]), float(self.center_offset_m[1])
        center = np.array([carrot_m[0] + (ox * c - oy * s), carrot_m[1] + (ox * s + oy * c)])
        rot_t = np.array([[c, s], [-s, c]])  # the rotation, transposed
        return np.asarray(center + self.slot_offsets_m @ rot_t, dtype=np.float64)


def adjust(
    adjuster: FormationAdjuster,
    region: ConvexRegion | None,
    preferred: Behaviour,
    *,
    path_point_m: NDArray[np.float64],
    heading_rad: float,
    current: str | None = None,
    code_band: float = FORMATION_CODE_BAND,
) -> Adjustment:
    """Algorithm 1's adjustment, H' → H'': the target's own prototype
    (:func:`wanted_prototype` with ``code_band``; 0 for an answer) placed in ``region``
    shrunk by the safety distance, and only when it does not fit there the feasible
    prototype with the lowest loss (the paper's rule), with the reason in
    :attr:`Adjustment.override`.

    When no prototype fits (or there is no region) the swarm flies a column along the
    path at the preferred spacing and the loss is ``None``.
    """
    n = adjuster.n
    wanted = wanted_prototype(preferred.formation, current, band=code_band)
    placed = None
    if region is not None:
        placed = adjuster.place(
            wanted,
            region,
            path_point_m=path_point_m,
            heading_rad=heading_rad,
            inner_m=preferred.inner_m,
            safety_m=preferred.safety_m,
            preferred_code=preferred.formation,
        )
        if placed is None:  # the programs solved for ``wanted`` are cached: no second solve
            placed = adjuster.best(
                region,
                path_point_m=path_point_m,
                heading_rad=heading_rad,
                inner_m=preferred.inner_m,
                safety_m=preferred.safety_m,
                preferred_code=preferred.formation,
                current=current if current != wanted else None,
                switch_margin_m2=SWITCH_MARGIN_M2,
            )
    rot = np.array(
        [
            [math.cos(heading_rad), -math.sin(heading_rad)],
            [math.sin(heading_rad), math.cos(heading_rad)],
        ]
    )
    margin = f"{preferred.safety_m:.0f} m from obstacles"
    if placed is None:
        offsets = prototype_offsets("column", n) * preferred.inner_m @ rot.T
        # trail the column behind the path point, so it stays on the path flown
        center = -rot[:, 0] * preferred.inner_m * (n - 1) / 2.0
        behaviour = Behaviour(
            preferred.inner_m,
            preferred.height_m,
            preferred.speed_mps,
            preferred.safety_m,
            PROTOTYPE_CODES["column"],
        )
        override = (
            None
            if wanted == "column"
            else f"no formation fits the free space here {margin}, so the drones fly "
            "single file along the route"
        )
        return Adjustment(behaviour, "column", offsets, center, heading_rad, None, wanted, override)
    # the solver returns the spacing to ~1e-6; report the preferred value when it is met
    scale = preferred.inner_m if abs(placed.scale_m - preferred.inner_m) < 1e-3 else placed.scale_m
    behaviour = Behaviour(
        scale,
        preferred.height_m,
        preferred.speed_mps,
        preferred.safety_m,
        PROTOTYPE_CODES[placed.prototype],
    )
    return Adjustment(
        behaviour=behaviour,
        formation=placed.prototype,
        slot_offsets_m=placed.slots_m - placed.center_m,
        center_offset_m=placed.center_m - np.asarray(path_point_m)[:2],
        heading_rad=heading_rad,
        loss=placed.loss,
        wanted=wanted,
        override=None
        if placed.prototype == wanted
        else f"the {formation_label(wanted)} does not fit the free space here {margin}",
    )


def window_radius_m(target: Behaviour, *, half_m: float) -> float:
    """Radius of the obstacles kept around the carrot for the IRIS window (half side
    ``half_m``) and the feature scan of a decision flying ``target``."""
    return half_m * 1.5 + target.speed_mps * 2.0 + 40.0


def check_estimate(estimate: PreferenceEstimate) -> None:
    """ValueError unless the variances of ``estimate`` are finite ``(5,)`` arrays (the mean
    is a :class:`Behaviour`, finite by construction)."""
    for name in ("var_f", "uncertainty"):
        arr = np.asarray(getattr(estimate, name), dtype=np.float64)
        if arr.shape != (5,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"preference estimate {name} must be a finite (5,) array, got {arr}")
