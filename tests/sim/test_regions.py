"""IRIS regions: containment properties, agreement with the plain cvxpy version, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.geometry2d import pack_rings
from sim.regions import (
    inscribed_ellipsoid,
    largest_free_region,
    polytope_vertices,
    separating_planes,
)
from sim.regions_reference import cvxpy_inscribed_ellipsoid, reference_free_region

pytestmark = pytest.mark.fast

BOUNDS = (-30.0, -30.0, 30.0, 30.0)
SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _obstacles(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        c = rng.uniform(-30.0, 30.0, 2)
        half = rng.uniform(0.3, 4.0, 2)
        if np.all(np.abs(c) > half + 0.5) or np.linalg.norm(c) > np.linalg.norm(half) + 0.5:
            poly = c + SQUARE * half
            if not (np.all(np.abs(poly).max(axis=0) > 0) and _contains(poly, np.zeros(2))):
                out.append(rng.permutation(poly))  # vertex order must not matter
    return out


def _contains(poly: np.ndarray, p: np.ndarray) -> bool:
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    return bool(np.all(lo <= p) and np.all(p <= hi))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 120))
def test_region_contains_seed_no_obstacle_and_stays_in_bounds(seed: int, count: int) -> None:
    obstacles = _obstacles(seed, count)
    region = largest_free_region(obstacles, np.zeros(2), BOUNDS)
    assert region.contains(np.zeros((1, 2)))[0]
    rng = np.random.default_rng(seed)
    for poly in obstacles:
        # random points of the obstacle (convex combinations) lie outside the open region
        w = rng.dirichlet(np.ones(len(poly)), size=20)
        pts = np.vstack([w @ poly, poly])
        inside = np.all(pts @ region.A.T < region.b - 1e-7, axis=1)
        assert not inside.any()
    verts = polytope_vertices(region.A, region.b)
    assert np.all(verts >= np.array(BOUNDS[:2]) - 1e-6)
    assert np.all(verts <= np.array(BOUNDS[2:]) + 1e-6)
    # the ellipsoid is inscribed: ‖C a_i‖ + a_iᵀ d ≤ b_i
    reach = np.linalg.norm(region.A @ region.C, axis=1) + region.A @ region.d
    assert np.all(reach <= region.b + 1e-6)
    assert region.area_m2() > 0.0


def test_matches_the_plain_cvxpy_reference() -> None:
    for seed in (1, 2):
        obstacles = _obstacles(seed, 60)
        ours = largest_free_region(obstacles, np.zeros(2), BOUNDS)
        ref = reference_free_region(obstacles, np.zeros(2), BOUNDS)
        assert ours.area_m2() / ref.area_m2() == pytest.approx(1.0, abs=0.02)


def test_ellipse_step_is_inscribed_and_near_the_cvxpy_optimum() -> None:
    # polytopes as IRIS builds them: planes around a ball at the seed, then around
    # the ellipse of the previous polytope (a warm start)
    for seed in range(6):
        ring = pack_rings(_obstacles(seed, 40))
        C, d = np.eye(2) * 0.05, np.zeros(2)
        for _ in range(2):
            A, b = separating_planes(ring, C, d, BOUNDS)
            C, d = inscribed_ellipsoid(A, b, C, d)
            assert np.all(np.linalg.norm(A @ C, axis=1) + A @ d <= b + 1e-9)
            C_opt, _ = cvxpy_inscribed_ellipsoid(A, b, C, d)
            ratio = np.linalg.det(C) / np.linalg.det(C_opt)
            assert 0.97 <= ratio <= 1.0 + 1e-6


def test_bad_input_is_a_clear_error() -> None:
    obstacles = [SQUARE * 2.0 + [5.0, 5.0]]
    with pytest.raises(ValueError, match="inside an obstacle"):
        largest_free_region(obstacles, np.array([5.5, 4.5]), BOUNDS)
    with pytest.raises(ValueError, match="empty"):
        largest_free_region([], np.zeros(2), BOUNDS)
    with pytest.raises(ValueError, match="finite"):
        largest_free_region(obstacles, np.array([np.nan, 0.0]), BOUNDS)
    with pytest.raises(ValueError, match="outside bounds"):
        largest_free_region(obstacles, np.array([100.0, 0.0]), BOUNDS)
    with pytest.raises(ValueError, match="finite"):
        largest_free_region([np.array([[np.inf, 0.0], [1.0, 1.0]])], np.zeros(2), BOUNDS)
    with pytest.raises(ValueError, match="bounds"):
        largest_free_region(obstacles, np.zeros(2), (1.0, 1.0, -1.0, -1.0))
    for bad in ([SQUARE, np.zeros(2)], [SQUARE, np.zeros((3, 3))], [SQUARE, np.zeros((0, 2))]):
        with pytest.raises(ValueError, match="obstacle 1 must be a"):
            largest_free_region(bad, np.array([5.0, 5.0]), BOUNDS)
