"""The drones in the 3D view: a coloured quadcopter each, a light nose pointing where it
flies, a shadow on the water under it and a drop line down to the shadow, so that its
height and place over the site read at a glance.

Each update is sent to the viewers only where it differs from what was sent last by more
than a tolerance far below what a viewer can see (:func:`differs`): every message costs
the session's viser thread CPU time (casting, buffering, serialising), whatever it
carries."""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.viewer.meshes import Mesh, nose, quadcopter, unit_cylinder, yaw_wxyz

DRONE_RGB: tuple[tuple[int, int, int], ...] = (
    (235, 90, 30),
    (215, 40, 120),
    (250, 190, 20),
    (200, 30, 45),
    (150, 60, 200),
    (245, 140, 110),
)
"""The drones' colours, in turn: saturated warm hues and a violet, none of them the
water's blue or the trees' green."""
NOSE_RGB = (250, 250, 245)
SHADOW_RGB = (20, 28, 36)
SHADOW_RADIUS_M = 1.6
DROP_LINE_RGB = (55, 60, 70)
HEADING_MIN_SPEED_MPS = 0.3
"""Below this horizontal speed a drone keeps the heading it had (hovering)."""
POSITION_TOLERANCE_M = 0.01
"""The drones are moved when one of them is this far (any axis) from where they were
last drawn: a hovering swarm sends nothing."""
HEADING_TOLERANCE_RAD = 0.05
"""The drones are turned when one heading is this far (about 3 degrees) from the one last
drawn."""


def differs(sent: NDArray[Any] | None, new: NDArray[Any], tolerance: float) -> bool:
    """Whether ``new`` is to be sent: nothing was sent yet, its shape is another, or
    one of its values lies more than ``tolerance`` from the one ``sent`` last.

    Compared with what was sent (not with the previous update), so what the viewers
    show never drifts further than ``tolerance`` from the truth."""
    if tolerance < 0:
        raise ValueError(f"tolerance must be non-negative, got {tolerance}")
    if sent is None or sent.shape != new.shape:
        return True
    return bool(np.abs(np.asarray(new, np.float64) - sent).max(initial=0.0) > tolerance)


class SwarmMarkers:
    """The drones of one session's view and what places them.

    Args:
        server: the session's viser server.
        num_drones: how many drones to draw.
        surface_z_m: height of what the shadows lie on (the flood's water plane).
    """

    def __init__(self, server: viser.ViserServer, num_drones: int, surface_z_m: float) -> None:
        scene = server.scene
        self._surface_z = float(surface_z_m)
        self._yaw = np.zeros(num_drones)
        self._sent_yaw = self._yaw.copy()
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (num_drones, 1))
        origin = np.zeros((num_drones, 3))
        colours = np.array([DRONE_RGB[i % len(DRONE_RGB)] for i in range(num_drones)], np.uint8)

        def markers(name: str, mesh: Mesh, colours: Any, **options: Any) -> Any:
            return scene.add_batched_meshes_simple(
                name,
                vertices=mesh[0],
                faces=mesh[1],
                batched_wxyzs=identity,
                batched_positions=origin,
                batched_colors=colours,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
                **options,
            )

        self.drones = markers("/swarm/drones", quadcopter(), colours)
        self.noses = markers("/swarm/noses", nose(), NOSE_RGB, side="double")
        self.shadows = markers(
            "/swarm/shadows",
            unit_cylinder(20),
            SHADOW_RGB,
            batched_scales=np.tile([SHADOW_RADIUS_M, SHADOW_RADIUS_M, 0.04], (num_drones, 1)),
            opacity=0.45,
        )
        self.drop_lines: Any = scene.add_line_segments(
            "/swarm/drop_lines",
            points=np.zeros((num_drones, 2, 3), dtype=np.float32),
            colors=DROP_LINE_RGB,
            thickness=0.15,
        )

    def headings(self, velocities_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each drone's yaw (rad) from its horizontal velocity; a drone slower than
        :data:`HEADING_MIN_SPEED_MPS` keeps its last yaw."""
        v = np.asarray(velocities_mps, dtype=np.float64)
        moving = np.hypot(v[:, 0], v[:, 1]) >= HEADING_MIN_SPEED_MPS
        self._yaw = np.where(moving, np.arctan2(v[:, 1], v[:, 0]), self._yaw)
        return self._yaw

    def update(self, positions_m: NDArray[np.float64], velocities_mps: NDArray[np.float64]) -> None:
        """Move the drones, their noses, shadows and drop lines (when they moved more
        than :data:`POSITION_TOLERANCE_M`), and turn the drones and noses (when a heading
        turned more than :data:`HEADING_TOLERANCE_RAD`)."""
        positions = np.asarray(positions_m, dtype=np.float32)
        yaw = self.headings(velocities_mps)
        turned = np.remainder(yaw - self._sent_yaw + np.pi, 2.0 * np.pi) - np.pi
        if np.abs(turned).max(initial=0.0) > HEADING_TOLERANCE_RAD:
            wxyz = yaw_wxyz(yaw)
            self.drones.batched_wxyzs = wxyz
            self.noses.batched_wxyzs = wxyz
            self._sent_yaw = yaw.copy()
        if not differs(self.drones.batched_positions, positions, POSITION_TOLERANCE_M):
            return
        ground = positions.copy()
        ground[:, 2] = self._surface_z + 0.03
        self.drones.batched_positions = positions
        self.noses.batched_positions = positions
        self.shadows.batched_positions = ground
        self.drop_lines.points = np.stack([positions, ground], axis=1)
