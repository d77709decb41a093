"""Nearest obstacle surfaces for many drones at once, through a k-d tree of footprints.

The control loop needs, every step, the closest point of every obstacle within a
few tens of metres of each drone (shill agents, clearance). Testing every drone
against every obstacle of a wide window costs ``n × m``; here a k-d tree over the
obstacle centres (world xy) gives each drone its candidates, and the exact 3D
closest points are computed only for those.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from sim.occupancy import ObstacleSet

_BOX, _CYL, _SPH = 0, 1, 2
SMALL_REACH_M = 8.0
"""Obstacles whose footprint reaches at most this far from its centre form one search
class (trunks, canopies, debris), the rest another (buildings, bridges)."""


class ProximityIndex:
    """All obstacles of a site, indexed for radius queries (immutable after construction)."""

    def __init__(self, obstacles: ObstacleSet) -> None:
        o = obstacles
        self.center_m = np.vstack([o.box_center_m, o.cyl_center_m, o.sph_center_m])
        self.kind = np.concatenate(
            [
                np.full(len(o.box_half_m), _BOX),
                np.full(len(o.cyl_radius_m), _CYL),
                np.full(len(o.sph_radius_m), _SPH),
            ]
        )
        # box half extents; cylinders (r, r, half height); spheres (r, r, r)
        self.half_m = np.vstack(
            [
                o.box_half_m,
                np.column_stack([o.cyl_radius_m, o.cyl_radius_m, o.cyl_half_height_m]),
                np.repeat(o.sph_radius_m[:, None], 3, axis=1),
            ]
        ).reshape(-1, 3)
        # one k-d tree of centres per reach class (half diagonal of the footprint), each
        # searched with its own largest reach: a few big buildings do not widen the
        # search among hundreds of trunks
        reach = np.hypot(self.half_m[:, 0], self.half_m[:, 1])
        small = reach <= SMALL_REACH_M
        self._trees = [
            (cKDTree(self.center_m[ids, :2]), ids, float(reach[ids].max()))
            for ids in (np.flatnonzero(small), np.flatnonzero(~small))
            if len(ids)
        ]

    @property
    def count(self) -> int:
        return len(self.kind)

    def candidates(self, points_m: NDArray[np.float64], radius_m: float) -> Candidates:
        """Obstacles whose footprint comes within ``radius_m`` (horizontally) of each point.

        A superset of the obstacles within ``radius_m`` in 3D, to be reused for a few
        control steps with a radius that covers the motion in between (see
        :class:`Candidates`).
        """
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        if not self._trees or n == 0:
            return self._gathered(np.zeros((n, 0), dtype=np.int64), np.zeros((n, 0), dtype=bool))
        found_ix, found_row = [], []
        for tree, ids, reach in self._trees:
            lists = tree.query_ball_point(p[:, :2], radius_m + reach)
            lengths = np.fromiter(map(len, lists), dtype=np.int64, count=n)
            found = np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(lengths.sum()))
            found_ix.append(ids[found])
            found_row.append(np.repeat(np.arange(n), lengths))
        ix, row = np.concatenate(found_ix), np.concatenate(found_row)
        # exact footprint test: box rectangle / circle distance in xy
        rel = np.abs(p[row, :2] - self.center_m[ix, :2])
        h = self.half_m[ix, :2]
        box = np.hypot(*np.maximum(rel - h, 0.0).T)
        disc = np.hypot(rel[:, 0], rel[:, 1]) - h[:, 0]
        keep = np.where(self.kind[ix] == _BOX, box, disc) <= radius_m
        ix, row = ix[keep], row[keep]
        order = np.lexsort((ix, row))  # by point, then by obstacle index
        ix, row = ix[order], row[order]
        counts = np.bincount(row, minlength=n)
        col = np.arange(len(row)) - (np.cumsum(counts) - counts)[row]  # rank within its row
        width = int(counts.max()) if n else 0
        idx = np.zeros((n, width), dtype=np.int64)
        valid = np.zeros((n, width), dtype=bool)
        idx[row, col] = ix
        valid[row, col] = True
        return self._gathered(idx, valid)

    def _gathered(self, idx: NDArray[np.int64], valid: NDArray[np.bool_]) -> Candidates:
        flat = np.flatnonzero(valid)
        ob = idx.ravel()[flat]
        kinds = self.kind[ob]
        groups = []
        for kind in (_BOX, _CYL, _SPH):
            sel = flat[kinds == kind]
            if len(sel):
                o = idx.ravel()[sel]
                groups.append(
                    _KindGroup(kind, sel, sel // idx.shape[1], self.center_m[o], self.half_m[o])
                )
        return Candidates(idx=idx, valid=valid, groups=tuple(groups))

    def closest_points(
        self,
        points_m: NDArray[np.float64],
        radius_m: float,
        candidates: Candidates | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Obstacles within ``radius_m`` (3D surface distance) of each point.

        Args:
            points_m: ``(n, 3)`` query points, world frame.
            radius_m: search radius, metres.
            candidates: from :meth:`candidates` (computed here when ``None``).

        Returns:
            ``dist_m (n, K)`` signed surface distances (``inf`` in padding and beyond
            the radius) and ``closest_m (n, K, 3)`` closest surface points (the query
            point itself in padding), in the columns of ``candidates.idx``.
        """
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        cand = candidates if candidates is not None else self.candidates(p, radius_m)
        width = cand.idx.shape[1]
        if width == 0:
            return np.full((n, 0), np.inf), np.zeros((n, 0, 3))
        dist = np.full(n * width, np.inf)
        close = np.repeat(p, width, axis=0)  # row i * width + k: point i
        for g in cand.groups:
            d, c = _closest(g.kind, p[g.rows], g.center_m, g.half_m)
            dist[g.flat] = d
            close[g.flat] = c
        far = np.flatnonzero(~(dist <= radius_m))
        if len(far):
            dist[far] = np.inf
            close[far] = p[far // width]
        return dist.reshape(n, width), close.reshape(n, width, 3)


@dataclass(frozen=True, eq=False)
class _KindGroup:
    """The valid candidates of one obstacle kind, flattened: positions ``flat (P,)`` in the
    ``(n, K)`` candidate table, the querying point's row ``rows (P,)``, and the obstacles'
    centres and half extents ``(P, 3)``."""

    kind: int
    flat: NDArray[np.int64]
    rows: NDArray[np.int64]
    center_m: NDArray[np.float64]
    half_m: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Candidates:
    """Candidate obstacles of each query point (from :meth:`ProximityIndex.candidates`).

    Attributes:
        idx: ``(n, K)`` obstacle indices (padded with 0).
        valid: ``(n, K)`` False in padding.
        groups: the valid entries by obstacle kind, with the obstacles' data gathered
            once for the steps that reuse them.
    """

    idx: NDArray[np.int64]
    valid: NDArray[np.bool_]
    groups: tuple[_KindGroup, ...]


def _closest(
    kind: int, p: NDArray[np.float64], c: NDArray[np.float64], h: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed surface distance ``(P,)`` and closest surface point ``(P, 3)`` of points
    ``p (P, 3)`` to obstacles of one kind with centres ``c`` and half extents ``h``."""
    rel = p - c
    if kind == _BOX:
        q = np.abs(rel) - h
        qp = np.maximum(q, 0.0)
        d = np.sqrt(np.einsum("ij,ij->i", qp, qp)) + np.minimum(q.max(axis=1), 0.0)
        return d, c + np.minimum(np.maximum(rel, -h), h)  # np.clip, with less overhead
    if kind == _CYL:  # vertical
        rho = np.hypot(rel[:, 0], rel[:, 1])
        dr, dz = rho - h[:, 0], np.abs(rel[:, 2]) - h[:, 2]
        d = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)) + np.minimum(np.maximum(dr, dz), 0.0)
        scale = np.minimum(1.0, h[:, 0] / np.maximum(rho, 1e-9))
        close = np.empty_like(rel)
        close[:, :2] = c[:, :2] + rel[:, :2] * scale[:, None]
        close[:, 2] = c[:, 2] + np.minimum(np.maximum(rel[:, 2], -h[:, 2]), h[:, 2])
        return d, close
    norm = np.sqrt(np.einsum("ij,ij->i", rel, rel))  # spheres
    return norm - h[:, 0], c + rel * (h[:, 0] / np.maximum(norm, 1e-9))[:, None]
