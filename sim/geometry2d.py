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


def pack_obstacles(obstacles: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Stack convex vertex arrays into ``(n, k, 2)``, each sorted counter-clockwise.

    Shorter polygons repeat their last vertex. Raises ValueError on an empty
    list or a malformed or non-finite polygon.
    """
    if len(obstacles) == 0:
        raise ValueError("obstacles is empty; use bounds_region(bounds) for an empty window")
    if isinstance(obstacles, np.ndarray) and obstacles.ndim == 3 and obstacles.shape[2] == 2:
        packed = np.asarray(obstacles, dtype=np.float64)
    else:
        arrays = [np.asarray(o, dtype=np.float64) for o in obstacles]
        shapes = [o.shape for o in arrays]
        for i, sh in enumerate(shapes):
            if len(sh) != 2 or sh[1] != 2 or sh[0] == 0:
                raise ValueError(f"obstacle {i} must be a (k, 2) vertex array, got {sh}")
        lengths = np.array([sh[0] for sh in shapes])
        k = int(lengths.max())
        # one gather from all vertices: shorter polygons repeat their last vertex
        flat = np.concatenate(arrays)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        src = starts[:, None] + np.minimum(np.arange(k)[None, :], lengths[:, None] - 1)
        packed = flat[src]
    if packed.ndim != 3 or packed.shape[2] != 2 or packed.shape[1] == 0:
        raise ValueError(f"obstacles must be (k, 2) vertex arrays, got {packed.shape[1:]}")
    if not np.all(np.isfinite(packed)):
        raise ValueError("obstacle vertices must be finite")
    # already counter-clockwise convex (the usual case) needs no sorting
    e = np.roll(packed, -1, axis=1) - packed
    turn = e[..., 0] * np.roll(e[..., 1], -1, axis=1) - e[..., 1] * np.roll(e[..., 0], -1, axis=1)
    if np.all(turn >= 0.0):
        return np.asarray(packed, dtype=np.float64)
    centroid = packed.mean(axis=1, keepdims=True)
    angle = np.arctan2(packed[..., 1] - centroid[..., 1], packed[..., 0] - centroid[..., 0])
    order = np.argsort(angle, axis=1)
    return np.take_along_axis(packed, order[..., None], axis=1)


def inside_convex(
    packed: NDArray[np.float64],
    point: NDArray[np.float64],
    edges: NDArray[np.float64] | None = None,
) -> NDArray[np.bool_]:
    """Whether ``point`` lies strictly inside each counter-clockwise polygon of ``packed``
    (``edges``: next vertex minus vertex, computed when not given)."""
    if edges is None:
        edges = np.roll(packed, -1, axis=1) - packed
    px, py = packed[..., 0] - point[0], packed[..., 1] - point[1]
    ex, ey = edges[..., 0], edges[..., 1]
    # cross(p, q) with q = p + e equals cross(p, e)
    cross = px * ey - py * ex
    degenerate = ex * ex + ey * ey < 1e-24
    return np.asarray(np.all((cross > 1e-12) | degenerate, axis=1) & ~np.all(degenerate, axis=1))
