"""Flocking terms, the braking curve, the speed cap and the drone dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.behaviour import RANGE_HIGH, RANGE_LOW, Behaviour
from sim.flocking import FlockingParams, braking_curve, cap_speed, flocking_velocity
from sim.world import DroneDynamics

pytestmark = pytest.mark.fast

finite = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(0.1, 10.0), st.floats(-20.0, 200.0), st.floats(0.0, 50.0))
def test_braking_curve_is_monotone(a: float, p: float, r: float, dr: float) -> None:
    assert braking_curve(r + dr, a, p) >= braking_curve(r, a, p) - 1e-12
    assert braking_curve(r, a, p) >= 0.0


@settings(max_examples=40, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(0.1, 10.0))
def test_braking_curve_is_continuous_at_the_switch(a: float, p: float) -> None:
    r_switch = a / p**2  # where r p = a / p
    eps = 1e-9 * max(1.0, r_switch)
    left, right = braking_curve(np.array([r_switch - eps, r_switch + eps]), a, p)
    assert left == pytest.approx(right, rel=1e-6, abs=1e-6)
    assert float(braking_curve(0.0, a, p)) == 0.0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12))
def test_flocking_velocity_never_exceeds_the_speed_cap(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    behaviour = Behaviour.from_array(rng.uniform(RANGE_LOW, RANGE_HIGH))
    pos = rng.uniform(-30.0, 30.0, (n, 3))
    vel = rng.normal(0.0, 5.0, (n, 3))
    m = int(rng.integers(0, 6))
    v = flocking_velocity(
        pos,
        vel,
        slots_m=rng.uniform(-30.0, 30.0, (n, 3)),
        direction=np.array([1.0, 0.0, 0.0]),
        behaviour=behaviour,
        obstacle_dist_m=rng.uniform(0.0, 20.0, (n, m)),
        obstacle_point_m=rng.uniform(-30.0, 30.0, (n, m, 3)),
        params=FlockingParams(),
    )
    assert v.shape == (n, 3)
    assert np.all(np.linalg.norm(v, axis=1) <= behaviour.speed_mps + 1e-9)


def test_repulsion_pushes_close_drones_apart() -> None:
    behaviour = Behaviour(inner_m=10.0, height_m=20.0, speed_mps=12.0, safety_m=2.0, formation=0)
    pos = np.array([[0.0, 0.0, 20.5], [2.0, 0.0, 20.5]])
    v = flocking_velocity(
        pos,
        np.zeros((2, 3)),
        slots_m=pos.copy(),
        direction=np.zeros(3),
        behaviour=behaviour,
        obstacle_dist_m=np.zeros((2, 0)),
        obstacle_point_m=np.zeros((2, 0, 3)),
        params=FlockingParams(),
        ground_z_m=0.5,
    )
    assert v[0, 0] < 0.0 < v[1, 0]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 12.0))
def test_dynamics_respect_acceleration_limit_and_speed(seed: int, cap: float) -> None:
    rng = np.random.default_rng(seed)
    dyn = DroneDynamics()
    v = rng.normal(0.0, 3.0, (4, 3))
    cmd = cap_speed(rng.normal(0.0, 10.0, (4, 3)), cap)
    acc = dyn.acceleration(v, cmd)
    assert np.all(np.linalg.norm(acc, axis=1) <= dyn.a_max_mps2 + 1e-9)
    v_next = v + acc / dyn.physics_hz
    bound = np.maximum(np.linalg.norm(v, axis=1), np.linalg.norm(cmd, axis=1))
    assert np.all(np.linalg.norm(v_next, axis=1) <= bound + 1e-9)


def test_bad_braking_parameters() -> None:
    with pytest.raises(ValueError):
        braking_curve(1.0, 0.0, 1.0)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 12.0), st.floats(0.0, 12.0))
def test_speed_stays_under_the_braking_envelope_when_the_cap_drops(
    seed: int, cap: float, start_speed: float
) -> None:
    rng = np.random.default_rng(seed)
    dyn = DroneDynamics()
    direction = rng.normal(size=3)
    v = (direction / np.linalg.norm(direction) * start_speed)[None, :]
    bound = max(start_speed, cap)
    for _ in range(120):  # 2 s of physics, commands turning at random under the new cap
        cmd = cap_speed(rng.normal(0.0, 10.0, (1, 3)), cap)
        v = v + dyn.acceleration(v, cmd) / dyn.physics_hz
        bound = dyn.braking_envelope(bound, cap, 1.0 / dyn.physics_hz)
        assert float(np.linalg.norm(v)) <= bound + 1e-9


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(1.0, 15.0))
def test_approach_to_a_single_obstacle_respects_the_braking_curve(seed: int, safety: float) -> None:
    rng = np.random.default_rng(seed)
    params = FlockingParams()
    pos = rng.uniform(-5.0, 5.0, (1, 3))
    point = pos + rng.normal(size=(1, 1, 3)) * rng.uniform(0.5, 30.0)
    dist = np.linalg.norm(point - pos[:, None], axis=2)
    from sim.flocking import brake_toward_obstacles

    v = brake_toward_obstacles(rng.normal(0.0, 10.0, (1, 3)), pos, dist, point, safety, params)
    n = (point[0, 0] - pos[0]) / dist[0, 0]
    gap = float(dist[0, 0]) - safety
    limit = (
        braking_curve(gap, params.a_shill_mps2, params.p_shill_per_s)
        if gap > 0
        else (params.p_shill_per_s * gap)
    )
    assert float(v[0] @ n) <= float(limit) + 1e-9


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_acceleration_rows_equal_the_array_version(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dyn = DroneDynamics()
    v = rng.normal(0.0, 3.0, (6, 3)) * rng.uniform(0.0, 3.0, (6, 1))
    cmd = rng.normal(0.0, 6.0, (6, 3))
    v[0] = 0.0  # at rest
    cmd[1] = v[1]  # on its command
    rows = np.array(dyn.acceleration_rows(v.tolist(), cmd.tolist()))
    np.testing.assert_allclose(rows, dyn.acceleration(v, cmd), rtol=0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 8.0), st.floats(0.0, 12.0))
def test_braking_projection_leaves_allowed_velocities_alone(
    seed: int, safety: float, speed: float
) -> None:
    from sim.flocking import brake_toward_obstacles

    rng = np.random.default_rng(seed)
    params = FlockingParams()
    pos = rng.uniform(-5.0, 5.0, (4, 3))
    point = pos[:, None] + rng.normal(size=(4, 5, 3)) * rng.uniform(0.5, 25.0, (4, 5, 1))
    dist = np.linalg.norm(point - pos[:, None], axis=2)
    dist[1, 3:] = np.inf  # padding
    point[1, 3:] = pos[1]
    v = cap_speed(rng.normal(0.0, 10.0, (4, 3)), speed)
    out = brake_toward_obstacles(v, pos, dist, point, safety, params)
    unit = (point - pos[:, None]) / np.maximum(dist, 1e-9)[..., None]
    gap = dist - safety
    limit = np.where(
        gap > 0.0,
        braking_curve(gap, params.a_shill_mps2, params.p_shill_per_s),
        params.p_shill_per_s * gap,
    )
    limit = np.where(np.isfinite(dist), limit, np.inf)
    if np.all(np.einsum("ik,ijk->ij", v, unit) <= limit):
        np.testing.assert_array_equal(out, v)  # nothing to project, however it is tested


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 1.2))
def test_no_alignment_term_while_velocities_differ_by_less_than_v_frict(
    seed: int, spread: float
) -> None:
    # spread up to twice v_frict: the term is then computed in full, and it is still
    # zero while no two velocities differ by more than v_frict
    rng = np.random.default_rng(seed)
    params = FlockingParams()
    pos = rng.uniform(-10.0, 10.0, (5, 3))
    vel = rng.normal(0.0, 3.0, 3) + rng.uniform(-1.0, 1.0, (5, 3)) * spread / np.sqrt(3.0)
    behaviour = Behaviour(4.0, 20.0, 6.0, 3.0, 0.5)
    kwargs = dict(
        slots_m=pos + rng.normal(0.0, 2.0, (5, 3)),
        direction=np.array([0.85, 0.0, 0.0]),
        behaviour=behaviour,
        obstacle_dist_m=np.zeros((5, 0)),
        obstacle_point_m=np.zeros((5, 0, 3)),
    )
    v = flocking_velocity(pos, vel, params=params, **kwargs)  # type: ignore[arg-type]
    without = FlockingParams(c_frict=0.0)
    v0 = flocking_velocity(pos, vel, params=without, **kwargs)  # type: ignore[arg-type]
    dv = np.linalg.norm(vel[:, None] - vel[None], axis=2)
    if dv.max() < params.v_frict_mps - 1e-6:
        np.testing.assert_allclose(v, v0, rtol=0, atol=1e-12)
    else:
        assert np.all(np.isfinite(v))
