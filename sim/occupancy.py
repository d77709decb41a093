"""Obstacle geometry of a site as arrays: 3D distances, 2D cross-sections and grids.

All coordinates are in the world frame (metres). A *height band* ``(z_lo, z_hi)``
selects the obstacles that matter when flying between those heights: a drone
whose horizontal distance to every obstacle of the band ``[h - safety, h + safety]``
is at least ``safety`` is at least ``safety`` from every obstacle in 3D.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from sim.site import Site

_OCTAGON = np.stack(
    [np.cos(np.arange(8) * np.pi / 4 + np.pi / 8), np.sin(np.arange(8) * np.pi / 4 + np.pi / 8)],
    axis=1,
) / np.cos(np.pi / 8)
"""Unit octagon circumscribing the unit circle, ``(8, 2)``."""


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2D occupancy grid in the world xy plane.

    Attributes:
        occupied: ``(ny, nx)`` boolean, row index = y cell, column index = x cell.
        origin_m: world ``(x, y)`` of the lower-left corner of cell (0, 0), metres.
        cell_m: cell side, metres.
    """

    occupied: NDArray[np.bool_]
    origin_m: tuple[float, float]
    cell_m: float

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    def cell_of(self, xy: NDArray[np.float64]) -> tuple[int, int]:
        """``(row, col)`` of world point ``xy`` ``(2,)``; ValueError off the grid."""
        col = int(np.floor((xy[0] - self.origin_m[0]) / self.cell_m))
        row = int(np.floor((xy[1] - self.origin_m[1]) / self.cell_m))
        ny, nx = self.shape
        if not (0 <= row < ny and 0 <= col < nx):
            raise ValueError(f"point {tuple(np.round(xy, 2))} is off the grid")
        return row, col

    def center_of(self, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        """World centres ``(k, 2)`` of cells ``(k, 2)`` given as ``(row, col)``."""
        cells = np.asarray(cells).reshape(-1, 2)
        x = self.origin_m[0] + (cells[:, 1] + 0.5) * self.cell_m
        y = self.origin_m[1] + (cells[:, 0] + 0.5) * self.cell_m
        return np.stack([x, y], axis=1)

    def inflated(self, radius_m: float) -> OccupancyGrid:
        """Cells within ``radius_m`` of an occupied cell become occupied."""
        if radius_m <= 0.0 or not self.occupied.any():
            return self
        dist_cells = ndimage.distance_transform_edt(~self.occupied)
        occ = dist_cells * self.cell_m <= radius_m
        return OccupancyGrid(occupied=occ, origin_m=self.origin_m, cell_m=self.cell_m)

    def nearest_free(self, cell: tuple[int, int]) -> tuple[int, int]:
        """The free cell nearest to ``cell``; ValueError when the grid is full.

        Searches growing windows: a free cell at distance ``d`` inside a window of
        half side ``r ≥ d`` is nearer than anything outside it.
        """
        if not self.occupied[cell]:
            return cell
        ny, nx = self.shape
        r0, c0 = cell
        radius = 4
        while True:
            rlo, rhi = max(r0 - radius, 0), min(r0 + radius + 1, ny)
            clo, chi = max(c0 - radius, 0), min(c0 + radius + 1, nx)
            rows, cols = np.nonzero(~self.occupied[rlo:rhi, clo:chi])
            if len(rows):
                d2 = (rows + rlo - r0) ** 2 + (cols + clo - c0) ** 2
                k = int(np.argmin(d2))
                if d2[k] <= radius * radius or (rlo == 0 and clo == 0 and rhi == ny and chi == nx):
                    return int(rows[k] + rlo), int(cols[k] + clo)
            elif rlo == 0 and clo == 0 and rhi == ny and chi == nx:
                raise ValueError("the grid has no free cell")
            radius *= 2


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """A site's obstacles as arrays, for vectorised geometry.

    Attributes:
        box_center_m, box_half_m: ``(nb, 3)`` box centres and half extents.
        cyl_center_m: ``(nc, 3)`` vertical cylinder centres; ``cyl_radius_m``,
            ``cyl_half_height_m`` ``(nc,)``.
        sph_center_m: ``(ns, 3)`` sphere centres; ``sph_radius_m`` ``(ns,)``.
    """

    box_center_m: NDArray[np.float64]
    box_half_m: NDArray[np.float64]
    cyl_center_m: NDArray[np.float64]
    cyl_radius_m: NDArray[np.float64]
    cyl_half_height_m: NDArray[np.float64]
    sph_center_m: NDArray[np.float64]
    sph_radius_m: NDArray[np.float64]

    @classmethod
    def from_site(cls, site: Site) -> ObstacleSet:
        boxes = [b for b in site.bodies if b.shape == "box"]
        cyls = [b for b in site.bodies if b.shape == "cylinder"]
        sphs = [b for b in site.bodies if b.shape == "sphere"]
        return cls(
            box_center_m=np.array([b.center_m for b in boxes]).reshape(-1, 3),
            box_half_m=np.array([b.half_extents_m for b in boxes]).reshape(-1, 3),
            cyl_center_m=np.array([b.center_m for b in cyls]).reshape(-1, 3),
            cyl_radius_m=np.array([b.radius_m for b in cyls]),
            cyl_half_height_m=np.array([b.height_m / 2 for b in cyls]),
            sph_center_m=np.array([b.center_m for b in sphs]).reshape(-1, 3),
            sph_radius_m=np.array([b.radius_m for b in sphs]),
        )

    @property
    def count(self) -> int:
        return len(self.box_half_m) + len(self.cyl_radius_m) + len(self.sph_radius_m)

    def local(self, center_xy: NDArray[np.float64], radius_m: float) -> ObstacleSet:
        """The obstacles whose footprint comes within ``radius_m`` of ``center_xy`` ``(2,)``."""
        c = np.asarray(center_xy, dtype=np.float64)[:2]
        bd = np.max(np.abs(self.box_center_m[:, :2] - c) - self.box_half_m[:, :2], axis=1)
        cd = np.linalg.norm(self.cyl_center_m[:, :2] - c, axis=1) - self.cyl_radius_m
        sd = np.linalg.norm(self.sph_center_m[:, :2] - c, axis=1) - self.sph_radius_m
        kb, kc, ks = bd <= radius_m, cd <= radius_m, sd <= radius_m
        return ObstacleSet(
            box_center_m=self.box_center_m[kb],
            box_half_m=self.box_half_m[kb],
            cyl_center_m=self.cyl_center_m[kc],
            cyl_radius_m=self.cyl_radius_m[kc],
            cyl_half_height_m=self.cyl_half_height_m[kc],
            sph_center_m=self.sph_center_m[ks],
            sph_radius_m=self.sph_radius_m[ks],
        )

    def closest_points(
        self, points_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Signed 3D distance and closest surface point of every obstacle to every point.

        Args:
            points_m: ``(n, 3)`` query points.

        Returns:
            ``dist_m (n, m)`` (negative inside) and ``closest_m (n, m, 3)`` over the
            ``m = count`` obstacles, ordered boxes, cylinders, spheres.
        """
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 1, 3)
        # boxes
        rel = p - self.box_center_m[None]
        q = np.abs(rel) - self.box_half_m[None]
        bdist = _norm3(np.maximum(q, 0.0)) + np.minimum(q.max(axis=2), 0.0)
        bclose = self.box_center_m[None] + np.clip(rel, -self.box_half_m, self.box_half_m)
        # vertical cylinders
        relc = p - self.cyl_center_m[None]
        rho = np.hypot(relc[..., 0], relc[..., 1])
        dr = rho - self.cyl_radius_m[None]
        dz = np.abs(relc[..., 2]) - self.cyl_half_height_m[None]
        cdist = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)) + np.minimum(
            np.maximum(dr, dz), 0.0
        )
        scale = np.minimum(1.0, self.cyl_radius_m[None] / np.maximum(rho, 1e-9))
        cclose = np.empty_like(relc)
        cclose[..., :2] = self.cyl_center_m[None, :, :2] + relc[..., :2] * scale[..., None]
        cclose[..., 2] = self.cyl_center_m[None, :, 2] + np.clip(
            relc[..., 2], -self.cyl_half_height_m, self.cyl_half_height_m
        )
        # spheres
        rels = p - self.sph_center_m[None]
        norm = _norm3(rels)
        sdist = norm - self.sph_radius_m[None]
        sclose = (
            self.sph_center_m[None]
            + rels * (self.sph_radius_m[None] / np.maximum(norm, 1e-9))[..., None]
        )
        dist = np.concatenate([bdist, cdist, sdist], axis=1)
        close = np.concatenate([bclose, cclose, sclose], axis=1)
        return dist, close

    def clearance(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n,)`` distance from each point ``(n, 3)`` to the nearest obstacle (inf if none)."""
        if self.count == 0:
            return np.full(len(np.asarray(points_m).reshape(-1, 3)), np.inf)
        dist, _ = self.closest_points(points_m)
        return np.asarray(dist.min(axis=1), dtype=np.float64)

    def polygons(self, z_lo_m: float, z_hi_m: float) -> list[NDArray[np.float64]]:
        """Convex ``(k, 2)`` footprints of the obstacles that reach into ``[z_lo, z_hi]``.

        Boxes give their rectangle, cylinders a circumscribing octagon, spheres the
        octagon around their widest cross-section inside the band.
        """
        out: list[NDArray[np.float64]] = []
        bz0 = self.box_center_m[:, 2] - self.box_half_m[:, 2]
        bz1 = self.box_center_m[:, 2] + self.box_half_m[:, 2]
        corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        for i in np.flatnonzero((bz1 >= z_lo_m) & (bz0 <= z_hi_m)):
            out.append(self.box_center_m[i, :2] + corners * self.box_half_m[i, :2])
        cz0 = self.cyl_center_m[:, 2] - self.cyl_half_height_m
        cz1 = self.cyl_center_m[:, 2] + self.cyl_half_height_m
        for i in np.flatnonzero((cz1 >= z_lo_m) & (cz0 <= z_hi_m)):
            out.append(self.cyl_center_m[i, :2] + _OCTAGON * self.cyl_radius_m[i])
        for c, r in zip(self.sph_center_m, self.sph_radius_m, strict=True):
            dz = 0.0 if z_lo_m <= c[2] <= z_hi_m else min(abs(c[2] - z_lo_m), abs(c[2] - z_hi_m))
            if dz < r:
                out.append(c[:2] + _OCTAGON * float(np.sqrt(r * r - dz * dz)))
        return out

    def grid(
        self,
        z_lo_m: float,
        z_hi_m: float,
        *,
        bounds_m: tuple[float, float, float, float],
        cell_m: float,
    ) -> OccupancyGrid:
        """Rasterise the footprints of the band onto a grid; a cell that touches one is occupied."""
        x0, y0, x1, y1 = bounds_m
        nx, ny = int(np.ceil((x1 - x0) / cell_m)), int(np.ceil((y1 - y0) / cell_m))
        occ = np.zeros((ny, nx), dtype=bool)
        for poly in self.polygons(z_lo_m, z_hi_m):
            lo = np.floor((poly.min(axis=0) - (x0, y0)) / cell_m).astype(int)
            hi = np.floor((poly.max(axis=0) - (x0, y0)) / cell_m).astype(int)
            c0, r0 = max(lo[0], 0), max(lo[1], 0)
            c1, r1 = min(hi[0], nx - 1), min(hi[1], ny - 1)
            if c0 <= c1 and r0 <= r1:
                occ[r0 : r1 + 1, c0 : c1 + 1] = True
        return OccupancyGrid(occupied=occ, origin_m=(x0, y0), cell_m=cell_m)


def _norm3(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean norm over the last axis of a 3D array (cheaper than ``np.linalg.norm``)."""
    return np.asarray(np.sqrt(np.einsum("ijk,ijk->ij", v, v)), dtype=np.float64)
