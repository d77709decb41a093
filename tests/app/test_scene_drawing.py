"""The 3D view's scene, inspected on the server: what the site and the swarm are drawn as."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser

from app.viewer.meshes import QUAD_SPAN_M, nose, quadcopter, yaw_wxyz
from app.viewer.scene import SessionViewer
from app.viewer.site_drawing import GRID_CELL_M, WATER_OPACITY
from app.viewer.swarm import DRONE_RGB
from sim.records import SwarmSnapshot
from sim.site import generate_site

pytestmark = pytest.mark.fast

NUM_DRONES = 5


@pytest.fixture(scope="module")
def viewer() -> Iterator[SessionViewer]:
    site = generate_site(0, scene_types=("city_block", "lake", "park"))
    view = SessionViewer(site, NUM_DRONES)
    try:
        yield view
    finally:
        view.close()


def _nodes(view: SessionViewer) -> dict[str, Any]:
    server: viser.ViserServer = view._server
    return dict(server.scene._handle_from_node_name)


def swarm_snapshot(velocity: tuple[float, float, float]) -> SwarmSnapshot:
    positions = np.array([[100.0 + 6 * i, 120.0, 20.0 + i] for i in range(NUM_DRONES)])
    return SwarmSnapshot(
        positions_m=positions,
        velocities_mps=np.tile(velocity, (NUM_DRONES, 1)),
        path_m=np.array([[100.0, 120.0, 20.0], [150.0, 120.0, 20.0], [150.0, 170.0, 20.0]]),
        region_xy_m=np.array([[90.0, 110.0], [160.0, 110.0], [160.0, 140.0], [90.0, 140.0]]),
        slots_m=positions + 0.5,
        scene="park",
        formation="line",
        sim_time_s=3.0,
    )


def test_the_drones_are_coloured_quadcopters_with_shadows_and_drop_lines(
    viewer: SessionViewer,
) -> None:
    viewer.draw(swarm_snapshot((2.0, 0.0, 0.0)))
    nodes = _nodes(viewer)
    drones = nodes["/swarm/drones"]
    body_vertices, _ = quadcopter()
    assert drones.vertices.shape == body_vertices.shape  # a quadcopter, not a box
    assert len(drones.vertices) > 8
    span = np.ptp(drones.vertices[:, :2], axis=0)
    assert np.all(span > 0.8 * QUAD_SPAN_M / np.sqrt(2)), "rotors reach out along x and y"
    colours = {tuple(int(c) for c in rgb) for rgb in drones.batched_colors}
    assert colours == set(DRONE_RGB[:NUM_DRONES]), "each drone has its own colour"
    snapshot = swarm_snapshot((2.0, 0.0, 0.0))
    np.testing.assert_allclose(drones.batched_positions, snapshot.positions_m, atol=1e-4)
    shadows = nodes["/swarm/shadows"].batched_positions
    np.testing.assert_allclose(shadows[:, :2], snapshot.positions_m[:, :2], atol=1e-4)
    assert np.all(shadows[:, 2] < 1.0), "the shadows lie on the water"
    drops = nodes["/swarm/drop_lines"].points
    assert drops.shape == (NUM_DRONES, 2, 3)
    np.testing.assert_allclose(drops[:, 0], snapshot.positions_m, atol=1e-4)
    np.testing.assert_allclose(drops[:, 1], shadows, atol=1e-4)
    assert len(nodes["/swarm/noses"].vertices) == len(nose()[0])


def test_the_nose_turns_to_where_the_swarm_flies(viewer: SessionViewer) -> None:
    viewer.draw(swarm_snapshot((0.0, 3.0, 0.0)))  # north
    north = yaw_wxyz(np.full(NUM_DRONES, np.pi / 2))
    nodes = _nodes(viewer)
    np.testing.assert_allclose(nodes["/swarm/noses"].batched_wxyzs, north, atol=1e-5)
    np.testing.assert_allclose(nodes["/swarm/drones"].batched_wxyzs, north, atol=1e-5)
    viewer.draw(swarm_snapshot((0.0, 0.0, 0.0)))  # hovering keeps the heading
    np.testing.assert_allclose(nodes["/swarm/noses"].batched_wxyzs, north, atol=1e-5)


def test_the_site_has_water_a_flood_line_lights_and_a_10_m_grid(viewer: SessionViewer) -> None:
    nodes = _nodes(viewer)
    grid = nodes["/site/grid"]
    assert grid.cell_size == GRID_CELL_M == 10.0
    assert grid.width == grid.height == 400.0
    water = nodes["/site/water"]
    assert 0.0 < WATER_OPACITY < 1.0 and water.opacity == WATER_OPACITY
    assert len(nodes["/site/flood_line"].batched_positions) == len(
        nodes["/site/building/box"].batched_positions
    )
    tiles = nodes["/site/tiles"].batched_colors
    assert len({tuple(int(c) for c in rgb) for rgb in tiles}) == 3, "a colour per scene type"
    assert {"/lights/sky", "/lights/sun"} <= set(nodes)
    colours = {
        tuple(int(c) for c in np.atleast_2d(nodes[f"/site/{kind}"].batched_colors)[0])
        for kind in ("building/box", "trunk/cylinder", "canopy/sphere", "debris/box")
        if f"/site/{kind}" in nodes
    }
    assert len(colours) >= 3, "bodies of different kinds have different colours"


def test_the_region_is_faint_and_outlined(viewer: SessionViewer) -> None:
    viewer.draw(swarm_snapshot((2.0, 0.0, 0.0)))
    nodes = _nodes(viewer)
    assert nodes["/swarm/region"].opacity is not None and nodes["/swarm/region"].opacity <= 0.2
    assert nodes["/swarm/region_outline"].points.shape == (4, 2, 3)
    assert nodes["/swarm/path"].points.shape == (2, 2, 3)
