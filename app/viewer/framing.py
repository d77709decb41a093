"""Where the 3D view puts a viewer's camera: its offset from the swarm, how near a
question brings it, and where world points fall on its screen."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

CAMERA_OFFSET_M = np.array([-50.0, -50.0, 42.0])
"""Where a new viewer's camera sits relative to the swarm's centre (world frame, metres):
82 m behind and above, near enough that a formation reads on a phone (115 m was not)."""
PROMPT_DISTANCE_MIN_M = 40.0
PROMPT_DISTANCE_MAX_M = 120.0
FRAMED_SHARE = 0.5
FRAMED_MIN_M = 30.0
"""When a question opens, a camera farther from the swarm than the distance at which the
swarm's extent (at least 30 m) fills half the view's height is brought that near (40 to
120 m): the person rates what the swarm does, it has to be readable."""


def framing_distance(
    extent_m: float, fov_rad: float, *, nearest_m: float = PROMPT_DISTANCE_MIN_M
) -> float:
    """How far from the swarm a camera of vertical field of view ``fov_rad`` shows an
    extent of ``extent_m`` (at least :data:`FRAMED_MIN_M`) over :data:`FRAMED_SHARE` of
    its view's height, within ``nearest_m`` … :data:`PROMPT_DISTANCE_MAX_M`."""
    extent = max(extent_m, FRAMED_MIN_M)
    distance = extent / (FRAMED_SHARE * 2.0 * np.tan(fov_rad / 2.0))
    return float(np.clip(distance, nearest_m, PROMPT_DISTANCE_MAX_M))


def project(points_m: NDArray[np.float64], camera: Any) -> list[tuple[float, float]]:
    """``(n, 3)`` world points on the screen of a viser client's ``camera`` (its
    position, look-at, up direction, vertical fov and aspect): ``(u, v)`` per point,
    0 at the left/top edge and 1 at the right/bottom; NaN behind the camera."""
    eye = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.look_at, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up_direction, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.asarray(points_m, dtype=np.float64) - eye
    depth = d @ forward
    half = np.tan(float(camera.fov) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d @ right) / (depth * half * float(camera.aspect))
        y = (d @ up) / (depth * half)
    u = np.where(depth > 0, (x + 1.0) / 2.0, np.nan)
    v = np.where(depth > 0, (1.0 - y) / 2.0, np.nan)
    return [(float(a), float(b)) for a, b in zip(u, v, strict=True)]
