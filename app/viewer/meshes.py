"""Unit meshes the 3D view draws with: boxes, cylinders, the quadcopter and its nose.

Each returns ``(V, 3)`` float32 vertices and ``(F, 3)`` uint32 faces (counter-clockwise
seen from outside), in metres before the batched mesh's per-instance scale.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Mesh = tuple[NDArray[np.float32], NDArray[np.uint32]]

QUAD_SPAN_M = 4.5
"""Drawn rotor-to-rotor span of a drone (larger than the airframe, so that it reads at
site scale: the camera sits about 100 m away)."""


def unit_box() -> Mesh:
    """A cube of side 1 centred at the origin: ``(8, 3)`` vertices, ``(12, 3)`` faces."""
    v = np.array(
        [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)],
        dtype=np.float32,
    )
    f = np.array(
        [
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ],
        dtype=np.uint32,
    )
    return v, f


def unit_cylinder(segments: int = 12) -> Mesh:
    """A cylinder of radius 1 and height 1 along z, centred at the origin."""
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    bottom = np.column_stack([ring, np.full(segments, -0.5)])
    top = np.column_stack([ring, np.full(segments, 0.5)])
    verts = np.vstack([bottom, top, [[0, 0, -0.5], [0, 0, 0.5]]]).astype(np.float32)
    faces: list[list[int]] = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + i], [j, segments + j, segments + i]]
        faces += [[2 * segments, j, i], [2 * segments + 1, segments + i, segments + j]]
    return verts, np.array(faces, dtype=np.uint32)


def _placed(mesh: Mesh, size: tuple[float, float, float], at: tuple[float, float, float]) -> Mesh:
    """``mesh`` scaled per axis by ``size`` and moved to ``at``."""
    vertices, faces = mesh
    return (vertices * np.asarray(size, np.float32) + np.asarray(at, np.float32)), faces


def _rotated_z(mesh: Mesh, angle_rad: float) -> Mesh:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
    return mesh[0] @ rotation.T, mesh[1]


def merged(*meshes: Mesh) -> Mesh:
    """One mesh of several (their faces re-indexed)."""
    vertices, faces, offset = [], [], 0
    for v, f in meshes:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(vertices).astype(np.float32), np.vstack(faces).astype(np.uint32)


def quadcopter(span_m: float = QUAD_SPAN_M) -> Mesh:
    """A quadcopter's airframe, x forward, z up, centred at its body: a flat body, two
    crossed arms and four rotor discs at the arms' ends, ``span_m`` rotor to rotor
    (diagonally, rotor edges included)."""
    reach = span_m / 2.0 / np.sqrt(2.0) * 0.72  # rotor hub offset along x and y
    rotor_r = span_m * 0.17
    arm_len = 2.0 * np.sqrt(2.0) * reach
    parts = [_placed(unit_box(), (span_m * 0.3, span_m * 0.22, span_m * 0.1), (0.0, 0.0, 0.0))]
    for angle in (np.pi / 4.0, -np.pi / 4.0):
        arm = _placed(unit_box(), (arm_len, span_m * 0.05, span_m * 0.04), (0.0, 0.0, 0.0))
        parts.append(_rotated_z(arm, angle))
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            hub = (sx * reach, sy * reach, span_m * 0.05)
            parts.append(_placed(unit_cylinder(16), (rotor_r, rotor_r, span_m * 0.025), hub))
    return merged(*parts)


def nose(span_m: float = QUAD_SPAN_M) -> Mesh:
    """A flat arrowhead ahead of the airframe, pointing along +x: the drone's heading."""
    tip, back, half_w, half_h = span_m * 0.62, span_m * 0.12, span_m * 0.16, span_m * 0.06
    vertices = np.array(
        [
            [tip, 0.0, 0.0],
            [back, half_w, half_h],
            [back, -half_w, half_h],
            [back, -half_w, -half_h],
            [back, half_w, -half_h],
        ],
        dtype=np.float32,
    )
    faces = np.array(
        [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 4, 3], [1, 3, 2]], dtype=np.uint32
    )
    return vertices, faces


def yaw_wxyz(yaw_rad: NDArray[np.float64]) -> NDArray[np.float32]:
    """``(N, 4)`` quaternions (w, x, y, z) of rotations by ``yaw_rad (N,)`` about +z."""
    half = np.asarray(yaw_rad, dtype=np.float64) / 2.0
    zeros = np.zeros_like(half)
    return np.column_stack([np.cos(half), zeros, zeros, np.sin(half)]).astype(np.float32)
