"""Simulated participants: the bots' API, ranges, noise variants and ratings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.environments import SCENES, archetype, sample_descriptors
from models.participants import (
    DISSENT_SHARE,
    HIGH,
    LOW,
    RATING_KEYS,
    MisspecifiedParticipant,
    Participant,
    Population,
    archetype_table,
    nearest_archetype,
    noise_sd,
    raw_noise_sd,
)

pytestmark = pytest.mark.fast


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


def test_default_world_is_unchanged_by_the_world_argument() -> None:
    default = Population.sample(size=6, seed=3, variant="complex")
    logit = Population.sample(size=6, seed=3, variant="complex", world="logit")
    z = sample_descriptors("park", 5, np.random.default_rng(0))
    for a, b in zip(default, logit, strict=True):
        assert type(a) is type(b) is Participant
        np.testing.assert_array_equal(a.preference_at(z), b.preference_at(z))
        np.testing.assert_array_equal(
            a.answer_at(z, np.random.default_rng(1)), b.answer_at(z, np.random.default_rng(1))
        )
    with pytest.raises(ValueError, match="world"):
        Population.sample(world="flat")  # type: ignore[arg-type]


def test_misspecified_participants_keep_the_participant_interface() -> None:
    pop = Population.sample(size=10, seed=0, variant="complex", world="misspecified")
    rng = np.random.default_rng(0)
    z = np.concatenate([sample_descriptors(s, 20, rng) for s in SCENES])
    for p in pop:
        assert isinstance(p, MisspecifiedParticipant) and isinstance(p, Participant)
        assert p.variant == "complex" and p.pid in range(10)
        pref, ans = p.preference_at(z), p.answer_at(z, rng)
        assert pref.shape == ans.shape == (160, 5)
        assert np.all((ans >= LOW) & (ans <= HIGH)) and np.all((pref >= LOW) & (pref <= HIGH))
        assert p.true_preference("lake").shape == p.answer("lake", rng).shape == (5,)
        assert set(p.rate("lake", p.true_preference("lake"), rng)) == set(RATING_KEYS)
    simple = Population.sample(size=2, seed=0, variant="simple", world="misspecified")[0]
    np.testing.assert_array_equal(simple.answer_at(z, rng), simple.preference_at(z))


def test_misspecified_preferences_are_steps_between_scenes() -> None:
    p = Population.sample(size=1, seed=0, world="misspecified")[0]
    rng = np.random.default_rng(0)
    for scene in SCENES:
        z = sample_descriptors(scene, 30, rng)
        assert np.all(nearest_archetype(z) == SCENES.index(scene))
        # Constant within a scene: the nearest archetype's preference only.
        np.testing.assert_allclose(p.preference_at(z), np.tile(p.true_preference(scene), (30, 1)))
    # A jump, not a ramp, on the segment from the forest to the lake archetype.
    t = np.linspace(0.0, 1.0, 201)[:, None]
    path = (1 - t) * archetype("forest") + t * archetype("lake")
    steps = np.abs(np.diff(p.preference_at(path), axis=0)) / (HIGH - LOW)
    assert steps.max() > 0.1 and np.sum(steps.max(axis=1) > 1e-12) <= len(SCENES)


def test_misspecified_noise_is_raw_and_clipped_at_the_bounds() -> None:
    pop = Population.sample(size=10, seed=0, world="misspecified")
    rng = np.random.default_rng(0)
    z = sample_descriptors("forest", 400, rng)
    answers = np.concatenate([p.answer_at(z, rng) for p in pop])
    assert np.mean((answers == LOW) | (answers == HIGH)) > 0.01  # clipped, not squashed
    p = pop[0]
    resid = (p.answer_at(z, rng) - p.preference_at(z)) / (HIGH - LOW)
    inside = (p.preference_at(z) - LOW > 0.3 * (HIGH - LOW)) & (
        HIGH - p.preference_at(z) > 0.3 * (HIGH - LOW)
    )
    # Away from the bounds the noise is additive with the same raw sd in every behaviour.
    sd = resid[:, inside.all(axis=0)].std(axis=0)
    np.testing.assert_allclose(sd, raw_noise_sd(z).mean(), rtol=0.2)


def test_a_share_of_misspecified_participants_dissent_from_the_pool() -> None:
    logit = Population.sample(size=20, seed=0, world="logit")
    miss = Population.sample(size=20, seed=0, world="misspecified")
    dissent = [p for p in miss if isinstance(p, MisspecifiedParticipant) and p.dissenter]
    assert len(dissent) == round(DISSENT_SHARE * 20) == 6
    rng = np.random.default_rng(0)
    z = np.concatenate([sample_descriptors(s, 10, rng) for s in SCENES])
    trend = np.mean([p.preference_at(z) for p in logit], axis=0)
    for p in miss:
        assert isinstance(p, MisspecifiedParticipant)
        agree = [np.corrcoef(p.preference_at(z)[:, j], trend[:, j])[0, 1] for j in range(5)]
        if p.dissenter:
            changed = (p.gain < 0) | (p.gain > 1.4 * 1.5)
            assert changed.sum() == 2
            # A negated gain turns that behaviour's trend against the pool's.
            assert all(agree[j] < 0 for j in np.flatnonzero(p.gain < 0))
        else:
            np.testing.assert_array_equal(p.gain, logit[p.pid].gain)
            assert min(agree) > 0.8
