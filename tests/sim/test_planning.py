"""A* on inflated grids, smoothing and the coverage route."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.occupancy import OccupancyGrid
from sim.planning import NoPathError, astar, coverage_route, line_is_free, plan

pytestmark = pytest.mark.fast


def _grid(seed: int, n_rects: int) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    occ = np.zeros((60, 60), dtype=bool)
    for _ in range(n_rects):
        r, c = rng.integers(0, 60, 2)
        h, w = rng.integers(1, 12, 2)
        occ[r : r + h, c : c + w] = True
    return OccupancyGrid(occupied=occ, origin_m=(0.0, 0.0), cell_m=2.0).inflated(2.0)


def _cells_free(grid: OccupancyGrid, path: np.ndarray) -> bool:
    return all(not grid.occupied[grid.cell_of(p)] for p in path)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(0, 25))
def test_astar_path_never_crosses_the_inflated_grid(seed: int, n_rects: int) -> None:
    grid = _grid(seed, n_rects)
    rng = np.random.default_rng(seed + 1)
    start, goal = rng.uniform(1.0, 119.0, 2), rng.uniform(1.0, 119.0, 2)
    try:
        raw = astar(grid, start, goal)
    except NoPathError:
        return
    assert _cells_free(grid, raw)
    steps = np.abs(np.diff(raw, axis=0)) / grid.cell_m
    assert np.all(steps.max(axis=1) <= 1.0 + 1e-9)  # 8-connected moves
    smooth = plan(grid, start, goal)
    assert _cells_free(grid, smooth)
    for a, b in itertools.pairwise(smooth):
        assert line_is_free(grid, a, b)
    assert np.allclose(smooth[-1], raw[-1])


def test_astar_finds_the_straight_line_in_free_space() -> None:
    grid = OccupancyGrid(occupied=np.zeros((20, 20), dtype=bool), origin_m=(0.0, 0.0), cell_m=1.0)
    path = plan(grid, np.array([0.5, 0.5]), np.array([19.5, 0.5]))
    assert len(path) == 2
    raw = astar(grid, np.array([0.5, 0.5]), np.array([19.5, 19.5]))
    assert len(raw) == 20  # the diagonal


def test_bad_input_and_no_path() -> None:
    occ = np.zeros((10, 10), dtype=bool)
    occ[:, 5] = True
    grid = OccupancyGrid(occupied=occ, origin_m=(0.0, 0.0), cell_m=1.0)
    with pytest.raises(NoPathError):
        astar(grid, np.array([1.0, 1.0]), np.array([8.0, 8.0]))
    with pytest.raises(ValueError, match="off the grid"):
        astar(grid, np.array([1.0, 1.0]), np.array([80.0, 8.0]))
    with pytest.raises(ValueError, match="finite"):
        astar(grid, np.array([np.nan, 1.0]), np.array([1.0, 8.0]))
    with pytest.raises(ValueError):
        coverage_route((0.0, 0.0, 10.0, 10.0), lane_spacing_m=0.0, inset_m=1.0)


def test_coverage_route_is_a_boustrophedon() -> None:
    goals = coverage_route((0.0, 0.0, 100.0, 100.0), lane_spacing_m=20.0, inset_m=10.0)
    assert goals.shape == (10, 2)
    assert np.all(goals >= 10.0) and np.all(goals <= 90.0)
    assert goals[0, 0] == 10.0 and goals[1, 0] == 90.0 and goals[2, 0] == 90.0


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 40))
def test_nearest_free_is_the_nearest(seed: int, n_rects: int) -> None:
    grid = _grid(seed, n_rects)
    if grid.occupied.all():
        with pytest.raises(ValueError):
            grid.nearest_free((0, 0))
        return
    rng = np.random.default_rng(seed)
    cell = (int(rng.integers(0, 60)), int(rng.integers(0, 60)))
    found = grid.nearest_free(cell)
    assert not grid.occupied[found]
    rows, cols = np.nonzero(~grid.occupied)
    best = np.min((rows - cell[0]) ** 2 + (cols - cell[1]) ** 2)
    assert (found[0] - cell[0]) ** 2 + (found[1] - cell[1]) ** 2 == best
