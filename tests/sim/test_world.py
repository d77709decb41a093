"""The pybullet world: velocity response, contacts, ray casts, independent clients."""

from __future__ import annotations

import numpy as np
import pytest

from sim.site import generate_site
from sim.world import World

pytestmark = pytest.mark.fast

SITE = generate_site(0, scene_types=("city_block",))


def test_velocity_response_is_acceleration_limited_then_first_order() -> None:
    with_world = World(SITE, np.array([[200.0, 200.0, 100.0]]))
    try:
        cmd = np.array([[12.0, 0.0, 0.0]])
        speeds = []
        for _ in range(60):  # 3 s at 20 Hz
            with_world.step(cmd, 0.05)
            speeds.append(float(with_world.state()[1][0, 0]))
    finally:
        with_world.close()
    speeds_arr = np.array(speeds)
    assert speeds_arr[9] == pytest.approx(6.0 * 0.5, abs=0.05)  # a_max = 6 m/s² at first
    assert np.all(np.diff(speeds_arr) >= -1e-9) and speeds_arr.max() <= 12.0 + 1e-6
    assert speeds_arr[-1] > 11.0  # then the first-order tail (τ = 0.5 s)


def test_contact_with_a_building_is_reported_and_rays_see_it() -> None:
    building = max((b for b in SITE.bodies if b.kind == "building"), key=lambda b: b.height_m)
    top = building.center_m[2] + building.height_m / 2
    start = building.center_m + np.array([0.0, 0.0, building.height_m / 2 + 3.0])
    world = World(SITE, start[None, :])
    try:
        kinds, frac = world.cast_rays(start[None, :] + [0.0, 0.0, 0.5], start[None, :] - [0, 0, 20])
        assert kinds == ["building"]
        assert start[2] + 0.5 - frac[0] * 20.5 == pytest.approx(top, abs=1e-3)
        for _ in range(40):
            world.step(np.array([[0.0, 0.0, -4.0]]), 0.05)
            if world.contacts():
                break
        assert world.contacts(), "a drone driven into a roof must touch it"
    finally:
        world.close()


def test_independent_clients() -> None:
    a = World(SITE, np.array([[10.0, 10.0, 90.0]]))
    b = World(SITE, np.array([[10.0, 10.0, 90.0]]))
    try:
        a.step(np.array([[5.0, 0.0, 0.0]]), 1.0)
        assert a.state()[0][0, 0] > 12.0 and b.state()[0][0, 0] == pytest.approx(10.0)
        assert a.client != b.client
    finally:
        a.close()
        b.close()


def test_scalar_and_array_physics_substeps_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.world

    rng = np.random.default_rng(5)
    start = np.column_stack([rng.uniform(50.0, 350.0, (14, 2)), np.full(14, 150.0)])
    cmds = [rng.normal(0.0, 4.0, (14, 3)) for _ in range(20)]
    cmds[0][3] = 0.0  # hovering drones: zero speed and command
    states = []
    for limit in (0, 100):  # every drone on arrays, then every drone in Python floats
        monkeypatch.setattr(sim.world, "SCALAR_MAX_DRONES", limit)
        world = World(SITE, start)
        try:
            for cmd in cmds:
                world.step(cmd, 0.05)
            states.append(world.state())
        finally:
            world.close()
    np.testing.assert_allclose(states[0][0], states[1][0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(states[0][1], states[1][1], rtol=0, atol=1e-9)
