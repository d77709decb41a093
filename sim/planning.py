"""Path planning on occupancy grids: 8-connected A*, smoothing and a coverage route.

Paths are ``(k, 2)`` arrays of world xy points (metres). The grid given to
:func:`astar` is expected to be inflated by the safety distance already, so a
path through free cells keeps that distance from every obstacle of its band.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import NDArray

from sim.occupancy import OccupancyGrid

_SQRT2 = math.sqrt(2.0)


class NoPathError(ValueError):
    """No free path joins start and goal on the grid."""


def astar(
    grid: OccupancyGrid, start_m: NDArray[np.float64], goal_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Shortest 8-connected path of cell centres from ``start_m`` to ``goal_m`` ``(2,)``.

    Diagonal moves may not cut the corner of an occupied cell. Start and goal
    cells that are occupied are moved to the nearest free cell first.

    Returns:
        ``(k, 2)`` world points, from the start cell to the goal cell.

    Raises:
        ValueError: start or goal off the grid or not finite.
        NoPathError: the two cells are not connected.
    """
    for name, pt in (("start", start_m), ("goal", goal_m)):
        if not np.all(np.isfinite(np.asarray(pt, dtype=np.float64))):
            raise ValueError(f"{name} must be finite, got {pt!r}")
    s = grid.nearest_free(grid.cell_of(np.asarray(start_m, dtype=np.float64)))
    g = grid.nearest_free(grid.cell_of(np.asarray(goal_m, dtype=np.float64)))
    ny, nx = grid.shape
    free = (~grid.occupied).ravel().tolist()
    start, goal = s[0] * nx + s[1], g[0] * nx + g[1]
    gr, gc = g
    moves = [
        (-1, 0, 1.0),
        (1, 0, 1.0),
        (0, -1, 1.0),
        (0, 1, 1.0),
        (-1, -1, _SQRT2),
        (-1, 1, _SQRT2),
        (1, -1, _SQRT2),
        (1, 1, _SQRT2),
    ]
    cost = {start: 0.0}
    parent = {start: start}
    closed = bytearray(ny * nx)

    # octile heuristic, scaled a hair above 1 to break ties toward the goal
    def h(r: int, c: int) -> float:
        dr, dc = abs(r - gr), abs(c - gc)
        return 1.0000001 * ((dr + dc) + (_SQRT2 - 2.0) * min(dr, dc))

    heap = [(h(*s), 0.0, start)]
    while heap:
        _, gcost, node = heapq.heappop(heap)
        if closed[node]:
            continue
        if node == goal:
            break
        closed[node] = 1
        r, c = divmod(node, nx)
        for dr, dc, step in moves:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < ny and 0 <= cc < nx):
                continue
            nb = rr * nx + cc
            if not free[nb] or closed[nb]:
                continue
            if dr and dc and not (free[r * nx + cc] and free[rr * nx + c]):
                continue
            new = gcost + step
            if new < cost.get(nb, math.inf):
                cost[nb] = new
                parent[nb] = node
                heapq.heappush(heap, (new + h(rr, cc), new, nb))
    else:
        raise NoPathError(f"no path from cell {s} to cell {g}")
    cells: list[tuple[int, int]] = []
    node = goal
    while True:
        cells.append(divmod(node, nx))
        if node == start:
            break
        node = parent[node]
    cells.reverse()
    return grid.center_of(np.array(cells, dtype=np.int64))


def line_is_free(grid: OccupancyGrid, a_m: NDArray[np.float64], b_m: NDArray[np.float64]) -> bool:
    """Whether the segment ``a → b`` crosses only free cells (sampled at a quarter cell)."""
    length = float(np.linalg.norm(b_m - a_m))
    n = max(2, math.ceil(length / (0.25 * grid.cell_m)) + 1)
    pts = a_m[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b_m - a_m)[None, :]
    cols = np.floor((pts[:, 0] - grid.origin_m[0]) / grid.cell_m).astype(int)
    rows = np.floor((pts[:, 1] - grid.origin_m[1]) / grid.cell_m).astype(int)
    ny, nx = grid.shape
    if np.any((rows < 0) | (rows >= ny) | (cols < 0) | (cols >= nx)):
        return False
    return not bool(grid.occupied[rows, cols].any())


def smooth_path(grid: OccupancyGrid, path_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shortcut a grid path by greedy line of sight (extend each straight segment while it
    stays in free cells), so the result stays in free cells."""
    if len(path_m) <= 2:
        return path_m.copy()
    out = [path_m[0]]
    i = 0
    while i < len(path_m) - 1:
        j = i + 1
        while j + 1 < len(path_m) and line_is_free(grid, path_m[i], path_m[j + 1]):
            j += 1
        out.append(path_m[j])
        i = j
    return np.array(out)


def plan(
    grid: OccupancyGrid, start_m: NDArray[np.float64], goal_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """A* then smoothing; the first point is ``start_m`` itself when its cell is free."""
    raw = astar(grid, start_m, goal_m)
    path = smooth_path(grid, raw)
    start = np.asarray(start_m, dtype=np.float64)[:2]
    if not grid.occupied[grid.cell_of(start)] and line_is_free(
        grid, start, path[min(1, len(path) - 1)]
    ):
        path[0] = start
    return path


def coverage_route(
    bounds_m: tuple[float, float, float, float], *, lane_spacing_m: float, inset_m: float
) -> NDArray[np.float64]:
    """Boustrophedon goals ``(k, 2)`` covering ``bounds_m`` in lanes along x."""
    if lane_spacing_m <= 0.0 or not math.isfinite(lane_spacing_m):
        raise ValueError(f"lane_spacing_m must be positive, got {lane_spacing_m}")
    x0, y0, x1, y1 = bounds_m
    x0, y0, x1, y1 = x0 + inset_m, y0 + inset_m, x1 - inset_m, y1 - inset_m
    if x1 <= x0 or y1 <= y0:
        raise ValueError("the inset leaves no area to cover")
    n_lanes = max(1, math.floor((y1 - y0) / lane_spacing_m) + 1)
    ys = np.linspace(y0, y1, n_lanes)
    goals: list[tuple[float, float]] = []
    for k, y in enumerate(ys):
        xs = (x0, x1) if k % 2 == 0 else (x1, x0)
        goals.extend([(xs[0], float(y)), (xs[1], float(y))])
    return np.array(goals)
