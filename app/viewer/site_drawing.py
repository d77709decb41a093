"""The flood site as the 3D view draws it, once per session: lights, the ground of each
scene tile, the flood's water plane, the site's bodies in calm, distinct colours, the
flood line on the buildings and a 10 m grid on the water as the scale cue.

Lighting: viser's default lights (a shadow-casting cascaded sun) and its default
environment map are replaced by a hemisphere light (sky above, earth below) and one
directional sun from the south-west without shadows, which gives the boxes lit and
shaded faces at a fraction of the cost in a browser without a GPU.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh
import viser

from app.viewer.meshes import Mesh, unit_box, unit_cylinder
from sim.site import Site, SiteBody

Rgb = tuple[int, int, int]

BODY_RGB: dict[str, Rgb] = {
    "building": (214, 196, 168),
    "bridge": (112, 118, 130),
    "debris": (122, 84, 52),
    "trunk": (96, 70, 46),
    "canopy": (62, 128, 70),
}
"""Per body kind: warm stone buildings, slate bridge, brown debris and trunks, green
canopies."""
GROUND_RGB: dict[str, Rgb] = {
    "narrow_street": (132, 130, 124),
    "city_block": (138, 135, 128),
    "bridge": (34, 62, 96),
    "river": (26, 52, 88),
    "lake": (20, 44, 80),
    "park": (112, 140, 88),
    "forest": (92, 118, 76),
    "county": (140, 144, 100),
}
"""The ground under the flood per scene tile: paved, grass, fields; the river, bridge
and lake tiles deep water."""
FALLBACK_GROUND_RGB: Rgb = (120, 130, 105)
WATER_RGB: Rgb = (48, 110, 170)
WATER_OPACITY = 0.42
"""The flood plane lets the ground show through it, darker where the water is deep."""
FLOOD_LINE_RGB: Rgb = (70, 62, 54)
FLOOD_LINE_HEIGHT_M = 0.6
"""The wet band drawn on every building from the water up."""
GRID_CELL_M = 10.0
"""The scale cue: the grid on the water has 10 m cells (every fifth line stronger)."""
SKY_RGB: Rgb = (218, 232, 250)
EARTH_RGB: Rgb = (96, 88, 72)
SUN_FROM_M = (-160.0, -240.0, 380.0)
"""Where the sun shines from, relative to the site's origin (the light shines towards
the origin, so only the direction matters)."""


def _lights(scene: viser.SceneApi) -> None:
    scene.configure_environment_map(None)
    scene.configure_default_lights(enabled=False, cast_shadow=False)
    scene.add_light_hemisphere(
        "/lights/sky", sky_color=SKY_RGB, ground_color=EARTH_RGB, intensity=1.6
    )
    scene.add_light_directional(
        "/lights/sun", color=(255, 246, 228), intensity=1.9, position=SUN_FROM_M
    )


def _ground(scene: viser.SceneApi, site: Site) -> None:
    half = site.size_m / 2.0
    scene.add_box(
        "/site/ground",
        color=FALLBACK_GROUND_RGB,
        dimensions=(site.size_m, site.size_m, 0.2),
        position=(half, half, -0.12),
    )
    tiles = [t for t in site.scenes]
    if tiles:
        rects = np.array([t.rect_m for t in tiles], dtype=np.float64)
        centres = np.column_stack(
            [(rects[:, 0] + rects[:, 2]) / 2, (rects[:, 1] + rects[:, 3]) / 2, np.zeros(len(rects))]
        )
        sizes = np.column_stack(
            [rects[:, 2] - rects[:, 0], rects[:, 3] - rects[:, 1], np.full(len(rects), 0.05)]
        )
        box_v, box_f = unit_box()
        scene.add_batched_meshes_simple(
            "/site/tiles",
            vertices=box_v,
            faces=box_f,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(tiles), 1)),
            batched_positions=centres,
            batched_scales=sizes,
            batched_colors=np.array(
                [GROUND_RGB.get(t.scene, FALLBACK_GROUND_RGB) for t in tiles], dtype=np.uint8
            ),
            lod="off",
            cast_shadow=False,
        )
    scene.add_box(
        "/site/water",
        color=WATER_RGB,
        opacity=WATER_OPACITY,
        dimensions=(site.size_m, site.size_m, 0.05),
        position=(half, half, site.water_level_m),
        cast_shadow=False,
    )


def _bodies(scene: viser.SceneApi, site: Site) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    # Per shape: the unit mesh and each body's scale (per-axis, or uniform).
    meshes: dict[str, tuple[Mesh, Callable[[SiteBody], Any]]] = {
        "box": (unit_box(), lambda b: 2.0 * np.asarray(b.half_extents_m)),
        "cylinder": (unit_cylinder(), lambda b: [b.radius_m, b.radius_m, b.height_m]),
        "sphere": (
            (
                np.asarray(sphere.vertices, dtype=np.float32),
                np.asarray(sphere.faces, dtype=np.uint32),
            ),
            lambda b: [b.radius_m] * 3,
        ),
    }
    for kind, colour in BODY_RGB.items():
        for shape, ((vertices, faces), scale) in meshes.items():
            bodies = [b for b in site.bodies if b.kind == kind and b.shape == shape]
            if not bodies:
                continue
            scene.add_batched_meshes_simple(
                f"/site/{kind}/{shape}",
                vertices=vertices,
                faces=faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(bodies), 1)),
                batched_positions=np.array([b.center_m for b in bodies]),
                batched_scales=np.array([scale(b) for b in bodies], dtype=np.float64),
                batched_colors=colour,
                flat_shading=shape == "box",
                cast_shadow=False,
                receive_shadow=False,
            )


def _flood_line(scene: viser.SceneApi, site: Site) -> None:
    """A dark band around each building from the water up: where the flood stands."""
    buildings = [b for b in site.bodies if b.kind == "building" and b.shape == "box"]
    if not buildings:
        return
    level = site.water_level_m
    positions = []
    scales = []
    for b in buildings:
        top = float(b.center_m[2] + b.half_extents_m[2])
        height = min(FLOOD_LINE_HEIGHT_M, max(top - level, 0.0))
        positions.append([b.center_m[0], b.center_m[1], level + height / 2.0])
        scales.append([2.0 * b.half_extents_m[0] + 0.1, 2.0 * b.half_extents_m[1] + 0.1, height])
    box_v, box_f = unit_box()
    scene.add_batched_meshes_simple(
        "/site/flood_line",
        vertices=box_v,
        faces=box_f,
        batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(buildings), 1)),
        batched_positions=np.array(positions),
        batched_scales=np.array(scales),
        batched_colors=FLOOD_LINE_RGB,
        flat_shading=True,
        cast_shadow=False,
        receive_shadow=False,
    )


def _grid(scene: viser.SceneApi, site: Site) -> viser.GridHandle:
    half = site.size_m / 2.0
    return scene.add_grid(
        "/site/grid",
        width=site.size_m,
        height=site.size_m,
        plane="xy",
        cell_size=GRID_CELL_M,
        cell_color=(96, 136, 170),
        cell_thickness=0.8,
        section_size=5 * GRID_CELL_M,
        section_color=(150, 182, 206),
        section_thickness=1.2,
        fade_distance=2.0 * site.size_m,
        shadow_opacity=0.0,
        position=(half, half, site.water_level_m + 0.04),
    )


def draw_site(scene: viser.SceneApi, site: Site) -> None:
    """Draw ``site`` into ``scene`` (once: nothing here moves)."""
    _lights(scene)
    _ground(scene, site)
    _bodies(scene, site)
    _flood_line(scene, site)
    _grid(scene, site)
