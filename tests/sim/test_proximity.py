"""The k-d tree obstacle query against the brute-force one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.occupancy import ObstacleSet
from sim.proximity import ProximityIndex
from sim.site import generate_site

pytestmark = pytest.mark.fast

SITE = generate_site(3)
OBSTACLES = ObstacleSet.from_site(SITE)
INDEX = ProximityIndex(OBSTACLES)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 100_000), st.floats(1.0, 40.0))
def test_radius_query_matches_brute_force(seed: int, radius: float) -> None:
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(0, 400, (8, 2)), rng.uniform(0.0, 50.0, 8)])
    dist, close = INDEX.closest_points(pts, radius)
    brute, _ = OBSTACLES.closest_points(pts)
    for i in range(len(pts)):
        want = np.sort(brute[i][brute[i] <= radius])
        got = np.sort(dist[i][np.isfinite(dist[i])])
        np.testing.assert_allclose(got, want, atol=1e-9)
        # the reported closest points are at the reported distances (outside bodies)
        ok = np.isfinite(dist[i]) & (dist[i] > 0)
        np.testing.assert_allclose(
            np.linalg.norm(close[i][ok] - pts[i], axis=1), dist[i][ok], atol=1e-9
        )
