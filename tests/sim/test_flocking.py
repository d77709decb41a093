"""Flocking terms, the braking curve, the speed cap and the drone dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.behaviour import RANGE_HIGH, RANGE_LOW, Behaviour
from sim.flocking import FlockingParams, braking_curve, cap_speed, flocking_velocity
from sim.world import DroneDynamics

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
