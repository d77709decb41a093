"""Scene segments change only once the swarm has really entered another scene."""

from __future__ import annotations

import numpy as np
import pytest

from sim.segments import (
    SEGMENT_DWELL_S,
    SEGMENT_ENTER_M,
    SegmentState,
    depth_in_scene_m,
    next_segment,
)
from sim.site import Site
from sim.site_cache import shared_site

pytestmark = pytest.mark.fast

EDGE_X_M = 100.0
"""On this site a park tile (x 0–100 m) meets a lake tile (x 100–200 m) at x = 100 m."""


@pytest.fixture(scope="module")
def site() -> Site:
    site = shared_site(0, scene_types=("lake", "park"), size_m=400.0).site
    assert site.scene_at((EDGE_X_M - 1.0, 100.0)) == "park"
    assert site.scene_at((EDGE_X_M + 1.0, 100.0)) == "lake"
    return site


def _fly(site: Site, xs_m: list[float], *, period_s: float = 1.0) -> list[SegmentState]:
    state, states = SegmentState(), []
    for k, x in enumerate(xs_m):
        state = next_segment(state, site, np.array([x, 100.0]), k * period_s)
        states.append(state)
    return states


def test_depth_is_the_distance_to_the_nearest_other_scene(site: Site) -> None:
    assert depth_in_scene_m(site, np.array([EDGE_X_M + 12.0, 100.0]), "lake") == 12.0
    assert depth_in_scene_m(site, np.array([EDGE_X_M - 3.0, 100.0]), "lake") == 0.0


def test_crossing_an_edge_back_and_forth_within_the_thresholds_keeps_the_segment(
    site: Site,
) -> None:
    """The session's flapping at a river/city-block edge (segments of 4–6 s): the centroid
    goes up to 10 m over the edge for 5 s at a time and back; one segment throughout."""
    stint = int(SEGMENT_DWELL_S) - 3
    over = [EDGE_X_M + 2.0 + 8.0 * k / stint for k in range(stint)]  # up to 10 m in
    back = [EDGE_X_M - 6.0] * 3
    states = _fly(site, [EDGE_X_M - 20.0] * 2 + (over + back) * 6)
    assert {s.index for s in states} == {0}
    assert {s.scene for s in states} == {"park"}
    assert max(over) - EDGE_X_M < SEGMENT_ENTER_M


def test_the_segment_changes_once_deep_enough_or_long_enough(site: Site) -> None:
    deep = _fly(site, [EDGE_X_M - 20.0, EDGE_X_M + 5.0, EDGE_X_M + SEGMENT_ENTER_M + 1.0])
    assert [s.index for s in deep] == [0, 0, 1] and deep[-1].scene == "lake"
    assert deep[-1].start_s == 2.0
    # along the edge, 2 m over it: the new segment starts after the dwell time
    along = _fly(site, [EDGE_X_M - 20.0] + [EDGE_X_M + 2.0] * 12)
    changed = next(k for k, s in enumerate(along) if s.index == 1)
    assert changed == 1 + int(SEGMENT_DWELL_S)
    assert along[changed].scene == "lake" and along[changed].start_s == float(changed)
