"""Scene segments: stretches of flight over one scene type, with hysteresis at the edges.

A segment is what an answer is held for and where questions are raised, so it must
change only once the swarm has really entered another scene, not whenever its
centroid wanders across a tile edge (docs/decisions/segments-and-holds.md). A
segment of scene type A ends, and one of type B begins, at the first decision at which
the centroid is over B and either

* at least :data:`SEGMENT_ENTER_M` inside B: every tile of another type than B is at
  least that far from the centroid, or
* has been over B at every decision for :data:`SEGMENT_DWELL_S` (a route that runs
  along an edge, never deep inside either side, still changes segment).

So a centroid that crosses an edge back and forth, never deeper than the distance
and never longer than the time, stays in its segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Final

import numpy as np
from numpy.typing import NDArray

from sim.site import Site

SEGMENT_ENTER_M: Final = 15.0
"""How far inside a new scene type the centroid must be to start its segment at once,
metres: about half the span of a five-drone formation at the default 8 m spacing, so
most of the swarm is over the new scene."""
SEGMENT_DWELL_S: Final = 8.0
"""How long the centroid must stay over a new scene type (at every decision) to start
its segment when it is never :data:`SEGMENT_ENTER_M` inside, simulated seconds: longer
than the 4–6 s excursions over a river/city-block edge seen in a session."""


@dataclass(frozen=True, slots=True)
class SegmentState:
    """Where the swarm is in its scene segments.

    Attributes:
        scene: scene type of the current segment (``None`` before the first decision).
        index: running number of the current segment (-1 before one).
        start_s: simulated time the current segment began.
        candidate: another scene type under the centroid since ``candidate_since_s``
            (``None`` when the centroid is over the segment's own type).
        candidate_since_s: the first decision of the candidate's unbroken run, seconds.
    """

    scene: str | None = None
    index: int = -1
    start_s: float = 0.0
    candidate: str | None = None
    candidate_since_s: float = 0.0


def depth_in_scene_m(site: Site, xy_m: NDArray[np.float64], scene: str) -> float:
    """How far the point ``xy_m (2,)`` (world metres) is inside the area of scene type
    ``scene``: the distance to the nearest tile of another type (0 when the point is on
    such a tile; ``inf`` on a site with no other type)."""
    x, y = float(xy_m[0]), float(xy_m[1])
    depth = math.inf
    for tile in site.scenes:
        if tile.scene == scene:
            continue
        x0, y0, x1, y1 = tile.rect_m
        dx = max(x0 - x, 0.0, x - x1)
        dy = max(y0 - y, 0.0, y - y1)
        depth = min(depth, math.hypot(dx, dy))
    return depth


def next_segment(
    state: SegmentState,
    site: Site,
    centroid_xy_m: NDArray[np.float64],
    time_s: float,
    *,
    enter_m: float = SEGMENT_ENTER_M,
    dwell_s: float = SEGMENT_DWELL_S,
) -> SegmentState:
    """The segment state after a decision at ``time_s`` with the swarm's centroid at
    ``centroid_xy_m (2,)`` (see the module docstring for the rule)."""
    under = site.scene_at(centroid_xy_m)
    if state.scene is None:
        return SegmentState(scene=under, index=state.index + 1, start_s=time_s)
    if under == state.scene:
        return replace(state, candidate=None)
    since = state.candidate_since_s if state.candidate == under else time_s
    deep = depth_in_scene_m(site, centroid_xy_m, under) >= enter_m
    if deep or time_s - since >= dwell_s - 1e-9:
        return SegmentState(scene=under, index=state.index + 1, start_s=time_s)
    return replace(state, candidate=under, candidate_since_s=since)
