"""Place descriptors: the model's inputs depend on the place, never on the swarm."""

from __future__ import annotations

import numpy as np
import pytest

from sim.behaviour import CONSERVATIVE, DEFAULT
from sim.descriptors import (
    DESCRIPTOR_MEANINGS,
    DESCRIPTOR_NAMES,
    DESCRIPTOR_UNITS,
    SCENE_COLUMNS,
    TYPICAL_OF,
    PlaceDescriptors,
    compute_place_descriptors,
    place_descriptors,
)
from sim.mission import Mission
from sim.protocols import FixedPreference, NoGuidance
from sim.records import DecisionRecord, MissionConfig
from sim.site import SCENE_TYPES, SceneTile, generate_site

pytestmark = pytest.mark.fast


def test_every_descriptor_has_a_unit_and_a_meaning() -> None:
    assert 16 <= len(DESCRIPTOR_NAMES) <= 48 and len(set(DESCRIPTOR_NAMES)) == len(DESCRIPTOR_NAMES)
    assert set(DESCRIPTOR_UNITS) == set(DESCRIPTOR_NAMES) == set(DESCRIPTOR_MEANINGS)


def test_standardised_with_site_wide_statistics() -> None:
    places = compute_place_descriptors(generate_site(3))
    flat = places.standardised.reshape(-1, len(DESCRIPTOR_NAMES))
    own = np.ones(len(DESCRIPTOR_NAMES), bool)
    own[[t for _, t in TYPICAL_OF]] = False  # typical values: their descriptor's statistics
    np.testing.assert_allclose(flat.mean(axis=0)[own], 0.0, atol=1e-9)
    varying = places.raw.reshape(-1, len(DESCRIPTOR_NAMES)).std(axis=0) > 0
    np.testing.assert_allclose(flat.std(axis=0)[varying & own], 1.0, atol=1e-9)
    for place, typical in TYPICAL_OF:
        assert places.mean[typical] == places.mean[place]
        assert places.sd[typical] == places.sd[place]


def test_a_typical_value_is_its_descriptors_mean_over_the_scene_type() -> None:
    places = compute_place_descriptors(generate_site(3))
    raw = places.raw.reshape(-1, len(DESCRIPTOR_NAMES))
    first = SCENE_COLUMNS.start
    for index in range(len(SCENE_TYPES)):
        cells = raw[:, first + index] == 1.0
        if not cells.any():
            continue
        for place, typical in TYPICAL_OF:
            expected = raw[cells, place].mean()
            assert places.typical[index, place] == pytest.approx(expected)
            np.testing.assert_allclose(raw[cells, typical], expected)


def test_same_layout_same_descriptors_and_cached() -> None:
    a, b = generate_site(5), generate_site(5)
    assert place_descriptors(a) is place_descriptors(b)
    np.testing.assert_array_equal(compute_place_descriptors(a).raw, place_descriptors(b).raw)


def _first_tile() -> tuple[PlaceDescriptors, SceneTile, np.ndarray]:
    """Site 1's descriptors, its first tile and that tile's centre."""
    site = generate_site(1)
    tile = site.scenes[0]
    x0, y0, x1, y1 = tile.rect_m
    return place_descriptors(site), tile, np.array([(x0 + x1) / 2, (y0 + y1) / 2])


def test_scene_indicator_and_smooth_reading() -> None:
    places, tile, centre = _first_tile()
    raw = places.raw_at(centre)
    assert raw[DESCRIPTOR_NAMES.index(f"scene_{tile.scene}")] == pytest.approx(1.0)
    # a step of 10 cm moves every descriptor by a small amount only (bilinear reading)
    step = places.at(centre + 0.1) - places.at(centre)
    assert np.abs(step).max() < 0.2
    with pytest.raises(ValueError, match="xy_m"):
        places.at((float("nan"), 0.0))


def test_descriptors_do_not_change_with_the_flown_behaviour() -> None:
    """Same place, two behaviours: equal descriptors (the swarm features differ)."""
    records: dict[str, list[DecisionRecord]] = {"default": [], "conservative": []}
    config = MissionConfig(seed=2, max_duration_s=3.0, scene_types=tuple(SCENE_TYPES[:2]))
    for name, behaviour in (("default", DEFAULT), ("conservative", CONSERVATIVE)):
        with Mission(
            config, FixedPreference(behaviour), NoGuidance(), on_decision=records[name].append
        ) as mission:
            mission.run()
    first_a, first_b = records["default"][0], records["conservative"][0]
    np.testing.assert_array_equal(first_a.descriptors, first_b.descriptors)
    last_a, last_b = records["default"][-1], records["conservative"][-1]
    assert not np.allclose(last_a.features, last_b.features)
    places = place_descriptors(generate_site(2, scene_types=tuple(SCENE_TYPES[:2])))
    assert first_a.descriptors.shape == (len(DESCRIPTOR_NAMES),)
    assert np.all(np.isfinite(places.standardised))


def test_the_segment_scene_sets_the_scene_indicators() -> None:
    places, tile, centre = _first_tile()
    other = next(s for s in SCENE_TYPES if s != tile.scene)
    forced = places.at(centre, scene=other)
    plain = places.at(centre)
    first = DESCRIPTOR_NAMES.index(f"scene_{SCENE_TYPES[0]}")
    places_only = [p for p, _ in TYPICAL_OF]
    np.testing.assert_array_equal(forced[places_only], plain[places_only])
    assert np.argmax(forced[first:]) == SCENE_TYPES.index(other)
    # and the typical values are the forced scene's
    for place, typical in TYPICAL_OF:
        scene_typical = places.typical[SCENE_TYPES.index(other), place]
        assert forced[typical] == pytest.approx(
            (scene_typical - places.mean[place]) / places.sd[place]
        )
    with pytest.raises(ValueError, match="scene"):
        places.at(centre, scene="moon")
