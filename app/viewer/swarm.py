"""The drones in the 3D view: a coloured quadcopter each with a nose pointing where it
flies, a shadow on the water under it and a drop line down to the shadow, so that its
height and place over the site read at a glance; the links between neighbours in the
formation, so that its shape reads; and a size that grows with the camera's distance
(:func:`drone_scale`), so that a drone never shrinks below a few tens of pixels.

Each update is sent to the viewers only where it differs from what was sent last by more
than a tolerance far below what a viewer can see (:func:`differs`): every message costs
the session's viser thread CPU time (casting, buffering, serialising), whatever it
carries."""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.viewer.meshes import QUAD_SPAN_M, Mesh, drone, unit_cylinder, yaw_wxyz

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
SHADOW_RGB = (20, 28, 36)
SHADOW_RADIUS_M = 1.6
SHADOW_LIFT_M = 0.06
"""The shadows lie this far over the water, above the searched-area layer
(:mod:`app.viewer.task`)."""
DROP_LINE_RGB = (55, 60, 70)
HEADING_MIN_SPEED_MPS = 0.3
"""Below this horizontal speed a drone keeps the heading it had (hovering)."""
POSITION_TOLERANCE_M = 0.01
"""The drones are moved when one of them is this far (any axis) from where they were
last drawn: a hovering swarm sends nothing."""
HEADING_TOLERANCE_RAD = 0.05
"""The drones are turned when one heading is this far (about 3 degrees) from the one last
drawn."""
MARKS_TOLERANCE_M = 0.25
"""The shadows, drop lines and links are moved when a drone is this far from where they
were drawn: a pixel or two beside a drone drawn 28 px or more across, every second or
third frame of a flying swarm instead of every one."""
RELINK_M = 1.0
"""The links are worked out again when a slot of the formation's shape moved this far."""
LINK_RGB = (255, 255, 255)
LINK_THICKNESS_PX = 3.0
"""The links between neighbours: white lines a few pixels wide at any distance (screen
units), over the water's blue and the ground's greys."""
MIN_DRONE_PX = 28.0
"""A drone's smallest rotor-to-rotor size on a viewer's screen (pixels of its view's
height): farther away it is drawn larger (:func:`drone_scale`)."""
MAX_DRONE_SCALE = 6.0
SCALE_STEP = 1.15
"""The drones are resized when the wanted scale is this factor away from the one drawn:
a camera that follows at a steady distance sends no size."""


def drone_scale(distance_m: float, fov_rad: float, image_height_px: float) -> float:
    """How much larger than :data:`app.viewer.meshes.QUAD_SPAN_M` a drone is drawn so that,
    ``distance_m`` from a camera of vertical field of view ``fov_rad`` on a view
    ``image_height_px`` high, it spans :data:`MIN_DRONE_PX` (1 when it does anyway;
    at most :data:`MAX_DRONE_SCALE`)."""
    metres_per_px = 2.0 * distance_m * np.tan(fov_rad / 2.0) / max(image_height_px, 1.0)
    return float(np.clip(MIN_DRONE_PX * metres_per_px / QUAD_SPAN_M, 1.0, MAX_DRONE_SCALE))


def neighbour_links(slots_m: NDArray[np.floating[Any]]) -> NDArray[np.int64]:
    """``(N - 1, 2)`` drone index pairs: the minimum spanning tree of the formation slots
    ``(N, 3)`` (Prim's algorithm on horizontal distances), so a column links in a chain,
    a wedge in a V, a line abreast side by side."""
    xy = np.asarray(slots_m, dtype=np.float64)[:, :2]
    n = len(xy)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    inside = np.zeros(n, dtype=bool)
    inside[0] = True
    best = d[0].copy()
    parent = np.zeros(n, dtype=np.int64)
    links = []
    for _ in range(n - 1):
        candidate = np.where(inside, np.inf, best)
        j = int(np.argmin(candidate))
        links.append((int(parent[j]), j))
        inside[j] = True
        closer = d[j] < best
        best = np.where(closer, d[j], best)
        parent = np.where(closer, j, parent)
    return np.array(links, dtype=np.int64)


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

        self.drones = markers("/swarm/drones", drone(), colours, side="double")
        self.scale = 1.0
        """The drones' drawn size over their real one (:func:`drone_scale`)."""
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
        self._server = server
        self._topology: NDArray[np.int64] | None = None
        self._linked_shape: NDArray[np.float64] | None = None
        self._marks_at: NDArray[np.float32] | None = None
        self.links: Any = None

    def set_scale(self, scale: float) -> bool:
        """Draw the drones and their shadows ``scale`` times their size, when that is
        :data:`SCALE_STEP` or more from the scale drawn; whether it was sent."""
        if max(scale, self.scale) / min(scale, self.scale) < SCALE_STEP:
            return False
        n = len(self._yaw)
        self.drones.batched_scales = np.full((n, 3), scale, dtype=np.float32)
        r = SHADOW_RADIUS_M * scale
        self.shadows.batched_scales = np.tile(np.array([r, r, 0.04], dtype=np.float32), (n, 1))
        self.scale = scale
        return True

    def headings(self, velocities_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each drone's yaw (rad) from its horizontal velocity; a drone slower than
        :data:`HEADING_MIN_SPEED_MPS` keeps its last yaw."""
        v = np.asarray(velocities_mps, dtype=np.float64)
        moving = np.hypot(v[:, 0], v[:, 1]) >= HEADING_MIN_SPEED_MPS
        self._yaw = np.where(moving, np.arctan2(v[:, 1], v[:, 0]), self._yaw)
        return self._yaw

    def update(
        self,
        positions_m: NDArray[np.float64],
        velocities_mps: NDArray[np.float64],
        slots_m: NDArray[np.float64] | None = None,
    ) -> None:
        """Move the drones (when one moved more than :data:`POSITION_TOLERANCE_M`), their
        shadows, drop lines and links (more than :data:`MARKS_TOLERANCE_M`, or the links
        joined other neighbours), and turn the drones (when a heading turned more than
        :data:`HEADING_TOLERANCE_RAD`). The links join the neighbours of the formation
        ``slots_m`` ``(N, 3)`` (:func:`neighbour_links`; the drones' own positions
        without slots), worked out again when a slot moved :data:`RELINK_M`."""
        positions = np.asarray(positions_m, dtype=np.float32)
        yaw = self.headings(velocities_mps)
        turned = np.remainder(yaw - self._sent_yaw + np.pi, 2.0 * np.pi) - np.pi
        if np.abs(turned).max(initial=0.0) > HEADING_TOLERANCE_RAD:
            wxyz = yaw_wxyz(yaw)
            self.drones.batched_wxyzs = wxyz
            self._sent_yaw = yaw.copy()
        if differs(self.drones.batched_positions, positions, POSITION_TOLERANCE_M):
            self.drones.batched_positions = positions
        shape = np.asarray(positions if slots_m is None else slots_m, dtype=np.float64)
        shape = shape - shape.mean(axis=0)  # the formation's shape, wherever it flies
        relinked = False
        if self._topology is None or differs(self._linked_shape, shape, RELINK_M):
            topology = neighbour_links(shape)
            relinked = self._topology is None or not np.array_equal(topology, self._topology)
            self._topology, self._linked_shape = topology, shape
        if not relinked and not differs(self._marks_at, positions, MARKS_TOLERANCE_M):
            return
        self._marks_at = positions.copy()
        ground = positions.copy()
        ground[:, 2] = self._surface_z + SHADOW_LIFT_M
        self.shadows.batched_positions = ground
        self.drop_lines.points = np.stack([positions, ground], axis=1)
        if len(self._topology):
            self._draw_links(positions[self._topology])

    def _draw_links(self, segments: NDArray[np.float32]) -> None:
        if self.links is None or len(self.links.points) != len(segments):
            self.links = self._server.scene.add_line_segments(  # replaces one of this name
                "/swarm/links",
                points=segments,
                colors=LINK_RGB,
                thickness=LINK_THICKNESS_PX,
                thickness_units="screen",
            )
        else:
            self.links.points = segments
