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
    out = np.where(linear < a / p, linear, root)
    return np.asarray(np.where(rr <= 0.0, 0.0, out), dtype=np.float64)


def shill_range_m(params: FlockingParams, speed_mps: float) -> float:
    """Beyond ``safety`` plus this distance obstacles are ignored: the braking distance at
    ``speed_mps`` with the shill deceleration plus 5 m, capped at ``params.shill_range_m``."""
    return min(params.shill_range_m, speed_mps**2 / (2.0 * params.a_shill_mps2) + 5.0)


def cap_speed(v: NDArray[np.float64], speed_mps: float) -> NDArray[np.float64]:
    """Paper eq. 11: rows of ``v`` ``(n, 3)`` longer than ``speed_mps`` scaled down to it."""
    norm = np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]
    scale = np.where(norm > speed_mps, speed_mps / np.maximum(norm, 1e-12), 1.0)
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
    """
    n = len(positions_m)
    speed = behaviour.speed_mps
    # self-propulsion along the path
    v_flock = np.broadcast_to(direction * speed, (n, 3))
    # formation slot attraction, capped
    err = slots_m - positions_m
    err[:, 2] = 0.0
    v_fmt = params.p_fmt_per_s * err
    v_fmt = cap_speed(v_fmt, min(params.v_fmt_max_mps, speed))
    # pairwise terms as n × n coefficient matrices c_ij applied to (x_i − x_j):
    # Σ_j c_ij (x_i − x_j) = (Σ_j c_ij) x_i − (c x)_i, no n × n × 3 arrays
    dist = pairwise_dist(positions_m)
    np.fill_diagonal(dist, np.inf)
    inv_dist = 1.0 / np.maximum(dist, 1e-9)
    # short-range linear repulsion
    r0_rep = params.r0_rep_factor * behaviour.inner_m
    coef = np.where(dist < r0_rep, params.p_rep_per_s * (r0_rep - dist), 0.0)
    # long-range attraction toward teammates beyond the formation's natural extent
    spread = float(np.max(np.linalg.norm(slots_m - slots_m.mean(axis=0), axis=1))) if n else 0.0
    r0_att = params.att_factor * behaviour.inner_m + 2.0 * spread
    finite = np.isfinite(dist)
    pull = np.where(finite & (dist > r0_att), params.p_att_per_s * (dist - r0_att), 0.0)
    coef = (coef - pull / max(n - 1, 1)) * inv_dist
    v_rep_att = _apply_pairwise(coef, positions_m)
    # velocity alignment with the braking curve
    dv_norm = pairwise_dist(velocities_mps)
    r0_frict = params.r0_frict_factor * behaviour.inner_m
    allowed = np.maximum(
        params.v_frict_mps,
        braking_curve(
            np.where(finite, dist, 0.0) - r0_frict, params.a_frict_mps2, params.p_frict_per_s
        ),
    )
    excess = np.where(finite & (dv_norm > allowed), dv_norm - allowed, 0.0)
    v_ali = -params.c_frict * _apply_pairwise(excess / np.maximum(dv_norm, 1e-9), velocities_mps)
    # obstacle safety through shill agents on the obstacle surfaces
    v_saf = np.zeros((n, 3))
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
        excess_s = np.where(near & (rel_norm > allowed_s), rel_norm - allowed_s, 0.0)
        v_saf = -np.sum((excess_s / np.maximum(rel_norm, 1e-9))[..., None] * rel_v, axis=1)
    # height
    v_hei = np.zeros((n, 3))
    dz = ground_z_m + behaviour.height_m - positions_m[:, 2]
    v_hei[:, 2] = np.clip(params.p_hei_per_s * dz, -params.v_hei_max_mps, params.v_hei_max_mps)
    total = v_flock + v_fmt + v_rep_att + v_saf + v_hei + v_ali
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
    and path terms cannot override. Shapes as in :func:`flocking_velocity`.
    """
    out = v.copy()
    k = min(nearest, obstacle_dist_m.shape[1])
    order = np.argsort(obstacle_dist_m, axis=1)[:, :k]
    rows = np.arange(len(v))[:, None]
    dist = obstacle_dist_m[rows, order]
    toward = obstacle_point_m[rows, order] - positions_m[:, None, :]
    norm = np.sqrt(np.einsum("ijk,ijk->ij", toward, toward))
    unit = toward / np.maximum(norm, 1e-9)[..., None]
    gap = dist - safety_m
    limit = np.where(
        gap > 0.0,
        braking_curve(gap, params.a_shill_mps2, params.p_shill_per_s),
        params.p_shill_per_s * gap,
    )
    limit = np.where(np.isfinite(dist) & (norm > 1e-9), limit, np.inf)
    if np.all(np.einsum("ik,ijk->ij", out, unit) <= limit):
        return out  # no approach faster than the braking curve allows (the usual case)
    for _ in range(2):  # a second sweep repairs what one projection undid for another
        for j in range(k):
            approach = np.einsum("ij,ij->i", out, unit[:, j])
            excess = np.maximum(approach - limit[:, j], 0.0)
            out -= excess[:, None] * unit[:, j]
    return out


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
