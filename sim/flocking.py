"""Flocking velocity of paper eq. 10–11 after Vásárhelyi et al. 2018.

Vásárhelyi, G., Virágh, C., Somorjai, G., Nepusz, T., Eiben, A. E., Vicsek, T.,
"Optimized flocking of autonomous drones in confined environments", Science
Robotics 3(20), eaat3536 (2018). From it come the linear short-range repulsion,
the velocity alignment ("friction") limited by the braking curve ``D(r, a, p)``
and the obstacle avoidance through shill agents at obstacle edges; PLBA adds
path self-propulsion, formation-slot attraction, long-range attraction and a
height term, then caps the sum at ``h_speed`` (eq. 11).

Velocities are world-frame ``(n, 3)`` arrays in m/s, positions in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import Behaviour


@dataclass(frozen=True, slots=True)
class FlockingParams:
    """Gains of the seven terms.

    The friction and shill parameters are of the size Vásárhelyi et al. (2018)
    report for their optimised flock at a flocking speed of about 6 m/s (friction
    gain ≈ 0.05, friction slope ≈ 3 1/s, braking acceleration ≈ 4 m/s², shill speed
    ≈ v_flock, shill slope ≈ 3.5 1/s, shill acceleration ≈ 3 m/s²); the distance
    scales they optimised (r0_rep, r0_shill) are replaced by the preferences
    ``inner`` and ``safety`` of H. Their repulsion slope (≈ 0.13 1/s) is raised
    because five drones here must hold ``inner`` while their slots move.

    Attributes:
        p_rep_per_s: repulsion slope below ``r0_rep_factor × inner`` (starting a little
            outside the slot spacing, so neighbours resist closing in before ``inner``).
        p_fmt_per_s: slot attraction slope; ``v_fmt_max_mps`` and ``h_speed`` cap it.
        p_att_per_s: long-range attraction slope beyond ``att_factor × inner``
            plus the formation's radius.
        c_frict: velocity alignment gain.
        v_frict_mps: velocity difference always tolerated.
        p_frict_per_s, a_frict_mps2: braking curve of the alignment term.
        r0_frict_factor: alignment starts at this multiple of ``inner``.
        v_shill_mps: speed of the shill agents, pointing out of the obstacle.
        p_shill_per_s, a_shill_mps2: braking curve toward shill agents.
        shill_range_m: obstacles beyond ``safety + shill_range_m`` are ignored.
        p_hei_per_s: height slope; ``v_hei_max_mps`` caps the vertical term.
    """

    p_rep_per_s: float = 3.0
    r0_rep_factor: float = 1.05
    p_fmt_per_s: float = 0.8
    v_fmt_max_mps: float = 8.0
    p_att_per_s: float = 0.08
    att_factor: float = 1.5
    c_frict: float = 0.05
    v_frict_mps: float = 0.63
    p_frict_per_s: float = 3.2
    a_frict_mps2: float = 4.16
    r0_frict_factor: float = 1.0
    v_shill_mps: float = 6.0
    p_shill_per_s: float = 3.55
    a_shill_mps2: float = 3.02
    shill_range_m: float = 25.0
    p_hei_per_s: float = 0.8
    v_hei_max_mps: float = 3.0


def braking_curve(r: NDArray[np.float64] | float, a: float, p: float) -> NDArray[np.float64]:
    """Vásárhelyi's optimal braking curve ``D(r, a, p)`` (m/s).

    ``0`` for ``r ≤ 0``; ``r p`` while ``r p < a / p`` (linear, slope ``p``); then
    ``sqrt(2 a r − a² / p²)`` (constant deceleration ``a``). Continuous and
    non-decreasing in ``r``.
    """
    if a <= 0.0 or p <= 0.0:
        raise ValueError(f"braking curve needs a > 0 and p > 0, got a={a}, p={p}")
    rr = np.asarray(r, dtype=np.float64)
    linear = rr * p
    root = np.sqrt(np.maximum(2.0 * a * rr - (a / p) ** 2, 0.0))
    # r ≤ 0 is on the linear branch (r p ≤ 0 < a / p), which the maximum clamps to 0
    return np.asarray(np.maximum(np.where(linear < a / p, linear, root), 0.0), dtype=np.float64)


def shill_range_m(params: FlockingParams, speed_mps: float) -> float:
    """Beyond ``safety`` plus this distance obstacles are ignored: the braking distance at
    ``speed_mps`` with the shill deceleration plus 5 m, capped at ``params.shill_range_m``."""
    return min(params.shill_range_m, speed_mps**2 / (2.0 * params.a_shill_mps2) + 5.0)


def cap_speed(v: NDArray[np.float64], speed_mps: float) -> NDArray[np.float64]:
    """Paper eq. 11: rows of ``v`` ``(n, 3)`` longer than ``speed_mps`` scaled down to it."""
    norm = np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]
    scale = np.minimum(speed_mps / np.maximum(norm, 1e-12), 1.0)  # 1 up to the cap
    return np.asarray(v * scale, dtype=np.float64)


def flocking_velocity(
    positions_m: NDArray[np.float64],
    velocities_mps: NDArray[np.float64],
    *,
    slots_m: NDArray[np.float64],
    direction: NDArray[np.float64],
    behaviour: Behaviour,
    obstacle_dist_m: NDArray[np.float64],
    obstacle_point_m: NDArray[np.float64],
    params: FlockingParams,
    ground_z_m: float = 0.0,
    pair_dist_m: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Desired velocity ``(n, 3)`` of every drone (paper eq. 10, then eq. 11).

    Args:
        positions_m, velocities_mps: ``(n, 3)`` drone states.
        slots_m: ``(n, 3)`` formation slot of each drone (already assigned).
        direction: ``(3,)`` path tangent scaled to the share of the cap to travel at
            (unit: full speed; zero: hover).
        behaviour: H'' (inner, height, speed cap, safety, formation).
        obstacle_dist_m: ``(n, m)`` distance from each drone to each nearby obstacle.
        obstacle_point_m: ``(n, m, 3)`` the closest obstacle points (shill positions).
        params: gains.
        ground_z_m: height reference of ``behaviour.height_m`` (the water level).
        pair_dist_m: ``pairwise_dist(positions_m)`` when the caller has it (not modified;
            the diagonal is ignored).
    """
    n = len(positions_m)
    speed = behaviour.speed_mps
    # formation slot attraction, capped
    err = slots_m - positions_m
    err[:, 2] = 0.0
    v_fmt = cap_speed(params.p_fmt_per_s * err, min(params.v_fmt_max_mps, speed))
    # pairwise terms as n × n coefficient matrices c_ij applied to (x_i − x_j):
    # Σ_j c_ij (x_i − x_j) = (Σ_j c_ij) x_i − (c x)_i, no n × n × 3 arrays; the
    # diagonal (i = j) is zeroed, whatever the distance matrix holds there
    dist = pairwise_dist(positions_m) if pair_dist_m is None else pair_dist_m
    inv_dist = 1.0 / np.maximum(dist, 1e-9)
    # short-range linear repulsion
    r0_rep = params.r0_rep_factor * behaviour.inner_m
    coef = np.maximum(r0_rep - dist, 0.0) * params.p_rep_per_s
    # long-range attraction toward teammates beyond the formation's natural extent
    centred = slots_m - slots_m.sum(axis=0) / max(n, 1)  # what .mean(axis=0) computes
    spread = math.sqrt(float(np.einsum("ij,ij->i", centred, centred).max())) if n else 0.0
    r0_att = params.att_factor * behaviour.inner_m + 2.0 * spread
    if float(dist.max()) > r0_att:  # else no pull (the usual case in formation)
        pull = np.maximum(dist - r0_att, 0.0) * params.p_att_per_s
        coef = coef - pull / max(n - 1, 1)
    coef = coef * inv_dist
    np.fill_diagonal(coef, 0.0)
    # total = self-propulsion along the path + slot attraction + repulsion/attraction
    total = direction * speed + v_fmt
    total += _apply_pairwise(coef, positions_m)
    # obstacle safety through shill agents on the obstacle surfaces
    if obstacle_dist_m.size:
        away = positions_m[:, None, :] - obstacle_point_m
        away_norm = np.maximum(_norm3(away), 1e-9)
        shill_v = params.v_shill_mps * away / away_norm[..., None]
        rel_v = velocities_mps[:, None, :] - shill_v
        rel_norm = _norm3(rel_v)
        allowed_s = braking_curve(
            obstacle_dist_m - behaviour.safety_m, params.a_shill_mps2, params.p_shill_per_s
        )
        near = obstacle_dist_m < behaviour.safety_m + shill_range_m(params, speed)
        excess_s = np.where(near, np.maximum(rel_norm - allowed_s, 0.0), 0.0)
        if excess_s.any():  # else the term is zero (the usual case)
            total -= np.sum((excess_s / np.maximum(rel_norm, 1e-9))[..., None] * rel_v, axis=1)
    # height
    dz = ground_z_m + behaviour.height_m - positions_m[:, 2]
    v_max = params.v_hei_max_mps
    total[:, 2] += np.minimum(np.maximum(params.p_hei_per_s * dz, -v_max), v_max)
    # velocity alignment with the braking curve: zero unless two velocities differ by
    # more than v_frict, which they cannot when all lie within v_frict / 2 of their mean
    # (the margin covers the rounding of pairwise_dist)
    v_dev = velocities_mps - velocities_mps.sum(axis=0) / max(n, 1)
    max_dev = math.sqrt(float(np.einsum("ij,ij->i", v_dev, v_dev).max())) if n else 0.0
    if 2.0 * max_dev >= params.v_frict_mps - 1e-6:
        dv_norm = pairwise_dist(velocities_mps)
        r0_frict = params.r0_frict_factor * behaviour.inner_m
        allowed = np.maximum(
            params.v_frict_mps,
            braking_curve(dist - r0_frict, params.a_frict_mps2, params.p_frict_per_s),
        )
        ratio = np.maximum(dv_norm - allowed, 0.0) / np.maximum(dv_norm, 1e-9)
        np.fill_diagonal(ratio, 0.0)
        total -= params.c_frict * _apply_pairwise(ratio, velocities_mps)
    if obstacle_dist_m.size:
        total = brake_toward_obstacles(
            total, positions_m, obstacle_dist_m, obstacle_point_m, behaviour.safety_m, params
        )
    return cap_speed(total, speed)


def brake_toward_obstacles(
    v: NDArray[np.float64],
    positions_m: NDArray[np.float64],
    obstacle_dist_m: NDArray[np.float64],
    obstacle_point_m: NDArray[np.float64],
    safety_m: float,
    params: FlockingParams,
    *,
    nearest: int = 3,
) -> NDArray[np.float64]:
    """Limit the approach speed toward the ``nearest`` obstacles to the braking curve.

    For each obstacle at distance ``r`` in direction ``n`` the velocity component
    ``v·n`` may be at most ``D(r − safety, a_shill, p_shill)`` (Vásárhelyi's optimal
    braking, so a drone can always stop at ``safety``), and inside ``safety`` at most
    ``−p_shill (safety − r)`` (move out). The shill term shapes the flow around
    obstacles; this projection makes the safety distance a hard limit that the slot
    and path terms cannot override. Shapes as in :func:`flocking_velocity`; returns a
    new array.
    """
    # the usual case first: no approach to any obstacle faster than the braking curve
    # allows, nothing to project. Cheapest test: every drone outside safety and slower
    # than the curve at its nearest obstacle (the curve grows with the distance, and an
    # approach speed is at most the speed; the factor covers rounding)
    if obstacle_dist_m.shape[1]:
        gap_min = obstacle_dist_m.min(axis=1) - safety_m
        if bool(np.all(gap_min > 0.0)):
            reach = braking_curve(gap_min, params.a_shill_mps2, params.p_shill_per_s)
            if bool(np.all(np.sqrt(np.einsum("ij,ij->i", v, v)) * (1.0 + 1e-9) <= reach)):
                return v.copy()
    # then on every obstacle (so also on the nearest)
    limit, unit = _approach_limits(positions_m, obstacle_dist_m, obstacle_point_m, safety_m, params)
    if np.all(np.einsum("ik,ijk->ij", v, unit) <= limit):
        return v.copy()
    out = v.copy()
    k = min(nearest, obstacle_dist_m.shape[1])
    order = np.argsort(obstacle_dist_m, axis=1)[:, :k]
    rows = np.arange(len(v))[:, None]
    limit, unit = limit[rows, order], unit[rows, order]
    for _ in range(2):  # a second sweep repairs what one projection undid for another
        for j in range(k):
            approach = np.einsum("ij,ij->i", out, unit[:, j])
            excess = np.maximum(approach - limit[:, j], 0.0)
            out -= excess[:, None] * unit[:, j]
    return out


def _approach_limits(
    positions_m: NDArray[np.float64],
    obstacle_dist_m: NDArray[np.float64],
    obstacle_point_m: NDArray[np.float64],
    safety_m: float,
    params: FlockingParams,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per drone and obstacle ``(n, m)`` the highest allowed speed toward it (``inf`` for
    padding) and ``(n, m, 3)`` the unit direction toward its closest point."""
    dist = obstacle_dist_m
    toward = obstacle_point_m - positions_m[:, None, :]
    norm = _norm3(toward)
    unit = toward / np.maximum(norm, 1e-9)[..., None]
    gap = dist - safety_m
    limit = np.where(
        gap > 0.0,
        braking_curve(gap, params.a_shill_mps2, params.p_shill_per_s),
        params.p_shill_per_s * gap,
    )
    limit = np.where(np.isfinite(dist) & (norm > 1e-9), limit, np.inf)
    return limit, unit


def _norm3(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean norm over the last axis of a 3D array (cheaper than ``np.linalg.norm``)."""
    return np.asarray(np.sqrt(np.einsum("ijk,ijk->ij", v, v)), dtype=np.float64)


def pairwise_dist(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(n, n)`` Euclidean distances between the rows of ``x`` ``(n, 3)`` (via the Gram
    matrix; exact to ~1e-6 m at site coordinates)."""
    sq = np.einsum("ij,ij->i", x, x)
    d2 = sq[:, None] + sq[None, :] - 2.0 * (x @ x.T)
    return np.asarray(np.sqrt(np.maximum(d2, 0.0)), dtype=np.float64)


def _apply_pairwise(coef: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Σ_j coef_ij (x_i − x_j)`` for every ``i``: ``(n, 3)``."""
    return np.asarray(coef.sum(axis=1)[:, None] * x - coef @ x, dtype=np.float64)
