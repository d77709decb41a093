"""The shared site cache: one build per key, read-only arrays, missions unchanged."""

from __future__ import annotations

import pickle
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from sim import site_cache
from sim.behaviour import DEFAULT
from sim.mission import Mission
from sim.protocols import FixedPreference, NoGuidance
from sim.records import DecisionRecord, MissionConfig
from sim.site import SCENE_TYPES
from sim.site_cache import build_shared_site, shared_site

pytestmark = pytest.mark.fast

SCENES = ("park", "city_block")


@pytest.fixture(autouse=True)
def _cold_cache() -> Iterator[None]:
    site_cache.clear()
    yield
    site_cache.clear()


def test_same_key_gives_the_same_objects_and_another_seed_others() -> None:
    a = shared_site(4, scene_types=SCENES)
    b = shared_site(4, scene_types=SCENES, size_m=400)
    assert a is b
    assert a.site is b.site and a.obstacles is b.obstacles and a.places is b.places
    other = shared_site(5, scene_types=SCENES)
    assert other is not a and other.site.seed == 5
    assert shared_site(4, scene_types=SCENES[::-1]) is not a
    # None means all eight scene types, as generate_site reads it
    assert shared_site(4) is shared_site(4, scene_types=SCENE_TYPES)


def test_the_cache_is_bounded_and_least_recently_used_goes_first() -> None:
    first = shared_site(0, scene_types=("lake",), size_m=100.0)
    for seed in range(1, site_cache.MAX_ENTRIES):
        shared_site(seed, scene_types=("lake",), size_m=100.0)
    assert shared_site(0, scene_types=("lake",), size_m=100.0) is first  # now most recent
    shared_site(site_cache.MAX_ENTRIES, scene_types=("lake",), size_m=100.0)  # evicts seed 1
    before = site_cache.builds()
    assert shared_site(0, scene_types=("lake",), size_m=100.0) is first
    shared_site(1, scene_types=("lake",), size_m=100.0)
    assert site_cache.builds() == before + 1


def test_two_threads_asking_at_once_build_once() -> None:
    before = site_cache.builds()
    barrier = threading.Barrier(4)
    got: list[object] = []

    def ask() -> None:
        barrier.wait()
        got.append(shared_site(7, scene_types=SCENES))

    threads = [threading.Thread(target=ask) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 4 and all(g is got[0] for g in got)
    assert site_cache.builds() == before + 1


def test_bad_arguments_raise_and_are_not_cached() -> None:
    before = site_cache.builds()
    with pytest.raises(ValueError, match="scene types"):
        shared_site(1, scene_types=("desert",))
    with pytest.raises(ValueError, match="size_m"):
        shared_site(1, size_m=10.0)
    assert site_cache.builds() == before
    assert shared_site(1, scene_types=("forest",)).site.seed == 1


def test_cached_arrays_are_read_only() -> None:
    shared = shared_site(2, scene_types=SCENES)
    arrays = [
        shared.site.victims_m,
        shared.site.bodies[0].center_m,
        shared.site.bodies[0].half_extents_m,
        shared.obstacles.box_center_m,
        shared.obstacles.cyl_radius_m,
        shared.obstacles.sph_center_m,
        shared.places.raw,
        shared.places.mean,
        shared.places.sd,
    ]
    for arr in arrays:
        with pytest.raises(ValueError, match="read-only"):
            arr[...] = 0.0
    # what callers derive from them is theirs to change
    local = shared.obstacles.local(np.array([200.0, 200.0]), 50.0)
    local.box_center_m[...] = 0.0
    x = shared.places.at((100.0, 100.0), scene="park")
    x[0] = 1.0


def test_cached_site_equals_a_fresh_build() -> None:
    cached = shared_site(3, scene_types=SCENES)
    fresh = build_shared_site(3, scene_types=SCENES)
    assert fresh is not cached
    np.testing.assert_array_equal(fresh.site.victims_m, cached.site.victims_m)
    np.testing.assert_array_equal(fresh.obstacles.box_center_m, cached.obstacles.box_center_m)
    np.testing.assert_array_equal(fresh.places.raw, cached.places.raw)


def _fly(config: MissionConfig) -> tuple[Mission, list[bytes], bytes]:
    records: list[DecisionRecord] = []
    with Mission(config, FixedPreference(DEFAULT), NoGuidance(), on_decision=records.append) as m:
        m.run()
        final = m.export_state().to_bytes()
    return m, [pickle.dumps(r) for r in records], final


def test_a_mission_from_the_cache_flies_bit_for_bit_like_a_cold_one() -> None:
    config = MissionConfig(seed=3, scene_types=SCENES, max_duration_s=20.0)
    before = site_cache.builds()
    cold, cold_records, cold_state = _fly(config)  # builds the site
    warm, warm_records, warm_state = _fly(config)  # shares it
    assert site_cache.builds() == before + 1
    assert warm.site is cold.site
    assert len(cold_records) >= 15
    assert warm_records == cold_records
    assert warm_state == cold_state
    # flying did not change the shared site: it still equals a fresh build
    fresh = build_shared_site(3, scene_types=SCENES)
    np.testing.assert_array_equal(fresh.site.victims_m, cold.site.victims_m)


def test_a_site_built_in_another_process_is_installed_not_built_again() -> None:
    """A session worker gets its study's site from Ray's object store (a copy) and
    installs it: its missions then find it instead of building their own."""
    handed = pickle.loads(pickle.dumps(build_shared_site(3, scene_types=SCENES)))
    key = site_cache.site_key(3, scene_types=SCENES)
    before = site_cache.builds()
    assert site_cache.install(handed, key) is handed
    assert shared_site(3, scene_types=SCENES) is handed
    assert site_cache.builds() == before
    assert not handed.places.raw.flags.writeable
    other = pickle.loads(pickle.dumps(handed))
    assert site_cache.install(other, key) is handed  # the one cached is kept
