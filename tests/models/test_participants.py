"""Simulated participants: the bots' API, ranges, noise variants and ratings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.environments import SCENES, sample_descriptors
from models.participants import HIGH, LOW, Population, archetype_table, noise_sd


def test_population_is_indexable_and_seeded() -> None:
    pop = Population.sample(size=20, seed=0, variant="complex")
    assert len(pop) == 20
    again = Population.sample(size=20, seed=0, variant="complex")
    np.testing.assert_array_equal(pop[3].offset, again[3].offset)
    other = Population.sample(size=20, seed=1)
    assert not np.allclose(pop[3].offset, other[3].offset)
    assert len(list(pop)) == 20


@pytest.mark.parametrize("scene", SCENES)
def test_answers_within_ranges(scene: str) -> None:
    rng = np.random.default_rng(0)
    for p in Population.sample(size=5, seed=2):
        a = p.answer(scene, rng)
        assert a.shape == (5,)
        assert np.all(a >= LOW) and np.all(a <= HIGH)
        assert p.true_preference(scene).shape == (5,)


def test_simple_variant_has_no_noise_and_complex_is_noisier_in_clutter() -> None:
    rng = np.random.default_rng(0)
    simple = Population.sample(size=3, seed=0, variant="simple")[0]
    np.testing.assert_array_equal(simple.answer("forest", rng), simple.true_preference("forest"))
    complex_ = Population.sample(size=3, seed=0, variant="complex")[0]
    spread = {
        s: np.std([complex_.answer(s, rng) for _ in range(400)], axis=0) / (HIGH - LOW)
        for s in ("forest", "lake")
    }
    assert spread["forest"].mean() > 2.0 * spread["lake"].mean()
    z = sample_descriptors("forest", 10, rng)
    assert np.all(noise_sd(z) > noise_sd(sample_descriptors("lake", 10, rng)).max())


def test_open_space_prefers_faster_wider_flight_than_clutter() -> None:
    pop = Population.sample(size=20, seed=0)
    lake = np.mean([p.true_preference("lake") for p in pop], axis=0)
    forest = np.mean([p.true_preference("forest") for p in pop], axis=0)
    assert lake[2] > forest[2]  # speed
    assert lake[0] > forest[0]  # inner distance
    assert lake[4] > forest[4]  # formation: line abreast over column
    assert forest[3] > lake[3]  # safety margin


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(SCENES), st.integers(0, 2**31 - 1))
def test_ratings_are_1_to_7_and_best_at_preference(scene: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = Population.sample(size=2, seed=seed % 100, variant="simple")[1]
    best = p.rate(scene, p.true_preference(scene), rng)
    assert set(best) == {"quality", "progress", "safety"}
    assert all(v == 7 for v in best.values())
    worst = p.rate(scene, np.where(p.true_preference(scene) > (LOW + HIGH) / 2, LOW, HIGH), rng)
    assert all(1 <= v <= 7 for v in worst.values())
    assert all(worst[k] < best[k] for k in best)


def test_bad_scene_and_flown() -> None:
    p = Population.sample(size=1)[0]
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="scene"):
        p.answer("moon", rng)
    with pytest.raises(ValueError, match="flown"):
        p.rate("park", np.zeros(4), rng)
    with pytest.raises(ValueError, match="variant"):
        Population.sample(variant="odd")  # type: ignore[arg-type]


def test_archetype_table_has_mean_and_variance_per_scene_and_behaviour() -> None:
    pop = Population.sample(size=5, seed=0, variant="complex")
    table = archetype_table(pop, np.random.default_rng(0), draws=20)
    assert set(table) == set(SCENES)
    for scene, row in table.items():
        assert set(row) == {"inner", "height", "speed", "safety", "formation"}
        for name, (mean, var) in row.items():
            j = ("inner", "height", "speed", "safety", "formation").index(name)
            assert LOW[j] <= mean <= HIGH[j], (scene, name)
            assert var > 0
    assert table["forest"]["speed"][0] < table["lake"]["speed"][0]
