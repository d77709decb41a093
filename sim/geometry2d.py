"""Convex polygons in the plane: packing vertex arrays, half-plane clipping, areas."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def polytope_vertices(A: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Vertices ``(k, 2)`` of the bounded polygon ``{x : A x ≤ b}`` by half-plane clipping."""
    big = 1e7
    poly = np.array([[-big, -big], [big, -big], [big, big], [-big, big]])
    for a, bi in zip(A, b, strict=True):
        if len(poly) == 0:
            break
        s = poly @ a - bi
        keep = s <= 0.0
        if keep.all():
            continue
        out: list[NDArray[np.float64]] = []
        n = len(poly)
        for i in range(n):
            p, q, sp, sq = poly[i], poly[(i + 1) % n], s[i], s[(i + 1) % n]
            if sp <= 0.0:
                out.append(p)
            if (sp <= 0.0) != (sq <= 0.0):
                out.append(p + (q - p) * (sp / (sp - sq)))
        poly = np.array(out).reshape(-1, 2)
    return poly


def polygon_area(vertices: NDArray[np.float64]) -> float:
    """Area of a simple polygon ``(k, 2)`` (shoelace), square metres."""
    if len(vertices) < 3:
        return 0.0
    x, y = vertices[:, 0], vertices[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _stack_vertices(obstacles: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """All vertices ``(V, 2)``, checking each polygon is a non-empty ``(k, 2)`` array."""
    try:
        flat = np.concatenate(obstacles, axis=0, dtype=np.float64)
    except (ValueError, TypeError):
        flat = None  # mixed shapes: the loop below names the bad polygon
    if flat is None or flat.ndim != 2 or flat.shape[1] != 2 or len(flat) == 0:
        for i, o in enumerate(obstacles):
            sh = np.shape(o)
            if len(sh) != 2 or sh[1] != 2 or sh[0] == 0:
                raise ValueError(f"obstacle {i} must be a (k, 2) vertex array, got {sh}")
        raise ValueError("obstacles must be (k, 2) vertex arrays")
    return flat


def pack_rings(obstacles: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Convex vertex arrays as one ``(2, k + 1, n)`` array ``[axis, vertex, polygon]``,
    each polygon counter-clockwise with its first vertex repeated last (so
    ``r[:, 1:] − r[:, :-1]`` are the edges and every per-vertex row is contiguous).

    Shorter polygons repeat their last vertex. Raises ValueError on an empty
    list or a malformed or non-finite polygon.
    """
    if len(obstacles) == 0:
        raise ValueError("obstacles is empty; use bounds_region(bounds) for an empty window")
    if isinstance(obstacles, np.ndarray) and obstacles.ndim == 3 and obstacles.shape[2] == 2:
        packed = np.asarray(obstacles, dtype=np.float64)
        if packed.shape[1] == 0:
            raise ValueError(f"obstacles must be (k, 2) vertex arrays, got {packed.shape[1:]}")
        ring = np.empty((2, packed.shape[1] + 1, packed.shape[0]))
        ring[:, :-1] = packed.transpose(2, 1, 0)
        ring[:, -1] = ring[:, 0]
    else:
        flat = _stack_vertices(obstacles)
        lengths = np.fromiter(map(len, obstacles), dtype=np.intp, count=len(obstacles))
        if lengths.min() == 0:
            i = int(np.argmin(lengths))
            raise ValueError(f"obstacle {i} must be a (k, 2) vertex array, got (0, 2)")
        # one gather from all vertices: shorter polygons repeat their last vertex
        ends = np.cumsum(lengths)
        starts = ends - lengths
        src = np.minimum(starts + np.arange(int(lengths.max()) + 1)[:, None], ends - 1)
        src[-1] = starts
        ring = np.asarray(np.take(np.ascontiguousarray(flat.T), src, axis=1), dtype=np.float64)
    if not np.isfinite(ring).all():
        raise ValueError("obstacle vertices must be finite")
    # already counter-clockwise convex (the usual case) needs no sorting
    e = ring[:, 1:] - ring[:, :-1]
    e_next = np.concatenate((e[:, 1:], e[:, :1]), axis=1)
    if (e[0] * e_next[1] - e[1] * e_next[0]).min() >= 0.0:
        return ring
    verts = ring[:, :-1]
    centroid = verts.mean(axis=1)
    angle = np.arctan2(verts[1] - centroid[1, None], verts[0] - centroid[0, None])
    order = np.argsort(angle, axis=0)
    ring[:, :-1] = np.take_along_axis(verts, order[None], axis=1)
    ring[:, -1] = ring[:, 0]
    return ring


def pack_obstacles(obstacles: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Stack convex vertex arrays into ``(n, k, 2)``, each sorted counter-clockwise
    (:func:`pack_rings` in the usual layout).

    Shorter polygons repeat their last vertex. Raises ValueError on an empty
    list or a malformed or non-finite polygon.
    """
    return np.ascontiguousarray(pack_rings(obstacles)[:, :-1].transpose(2, 1, 0))


def inside_convex(ring: NDArray[np.float64], point: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether ``point`` lies strictly inside each counter-clockwise polygon of
    ``ring`` (``(2, k + 1, n)``, see :func:`pack_rings`), as ``(n,)``."""
    ex, ey = ring[0, 1:] - ring[0, :-1], ring[1, 1:] - ring[1, :-1]
    # cross(p, q) with q = p + e equals cross(p, e)
    cross = (ring[0, :-1] - point[0]) * ey - (ring[1, :-1] - point[1]) * ex
    degenerate = ex * ex + ey * ey < 1e-24
    return np.asarray(((cross > 1e-12) | degenerate).all(axis=0) & ~degenerate.all(axis=0))
