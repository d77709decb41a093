"""The console's model as a preset, and that model inside the evaluation protocol."""

from __future__ import annotations

import numpy as np
import pytest

from models.base import behaviour_bounds, behaviour_prior_sd
from models.environments import SCENES
from models.participants import Population
from models.presets import (
    PLACE_WEIGHT,
    HierarchicalPLBA,
    console_hierarchy,
    input_weights,
    learned_gp,
    linear_columns,
)
from models.research.experiments import Protocol, adaptation_curve, population_sd, synthetic_pool
from models.research.search import Spec

pytestmark = pytest.mark.fast

BOUNDS = behaviour_bounds()


def _plba(seed: int = 0, iterations: int = 20) -> HierarchicalPLBA:
    return HierarchicalPLBA(
        seed=seed,
        bounds=BOUNDS,
        output_scale=behaviour_prior_sd(),
        num_scenes=len(SCENES),
        typical=True,
        iterations=iterations,
    )


def test_scene_inputs_add_typical_values_and_standardised_scene_indicators() -> None:
    pool = synthetic_pool(10, seed=0)
    Z = pool.scene_inputs()
    D = pool.X.shape[1]
    assert Z.shape == (pool.X.shape[0], 2 * D + len(SCENES))
    features, typical, scenes = Z[:, :D], Z[:, D : 2 * D], Z[:, 2 * D :]
    for block in (features, scenes):
        np.testing.assert_allclose(block.mean(0), 0.0, atol=1e-9)
        np.testing.assert_allclose(block.std(0), 1.0, atol=1e-9)
    for j, scene in enumerate(SCENES):
        rows = pool.scene == scene
        assert np.all(scenes[rows, j] > 0) and np.all(scenes[~rows, j] < 0)
        # the typical value is the scene's mean of the standardised feature, at every place
        np.testing.assert_allclose(
            typical[rows], features[rows].mean(0)[None, :].repeat(rows.sum(), 0)
        )


def test_the_protocol_gives_scene_inputs_only_to_models_that_ask() -> None:
    seen: dict[str, int] = {}

    class Spy:
        def __init__(self, name: str, scene_inputs: bool) -> None:
            self.name, self.scene_inputs = name, scene_inputs

        def __call__(self, seed: int) -> object:
            model = Spec("scene_mean")(seed)
            fit = model.fit

            def record(X: np.ndarray, Y: np.ndarray, mask: object = None) -> None:
                seen[self.name] = X.shape[1]
                fit(X, Y)

            model.fit = record  # type: ignore[method-assign]
            return model

    pool = synthetic_pool(14, seed=0)
    pop = Population.sample(size=2, seed=0)
    sd = population_sd(pop, pool)
    proto = Protocol(train_per_scene=3, test=4, updates=2)
    sources = tuple(s for s in SCENES if s != "park")
    for name, flag in (("with", True), ("without", False)):
        adaptation_curve(Spy(name, flag), pop[0], pool, sources, "park", proto, sd, 0)  # type: ignore[arg-type]
    assert seen == {"with": 2 * pool.X.shape[1] + len(SCENES), "without": pool.X.shape[1]}
    assert Spec("plba").scene_inputs and not Spec("plba_gp").scene_inputs


@pytest.mark.slow  # a hierarchical fit: 19 s on a loaded 2-core machine
def test_answers_in_the_new_scene_move_the_participants_prediction_there() -> None:
    pool = synthetic_pool(30, seed=1)
    Z = pool.scene_inputs()
    person = Population.sample(size=1, seed=3)[0]
    rng = np.random.default_rng(0)
    source = np.flatnonzero(pool.scene != "lake")
    target = np.flatnonzero(pool.scene == "lake")
    model = _plba()
    model.fit(Z[source], person.answer_at(pool.z[source], rng))
    before = model.predict(Z[target]).mean
    other = np.flatnonzero(pool.scene == "narrow_street")
    before_other = model.predict(Z[other]).mean
    wanted = np.array([24.0, 75.0, 11.0, 14.0, 0.95])  # near the top of every range
    for row in target[:5]:
        model.update(Z[row : row + 1], wanted[None, :])
    after = model.predict(Z[target])
    assert after.mean.shape == before.shape == (target.size, 5)
    after_error = np.abs(after.mean - wanted).mean(0)
    before_error = np.abs(before - wanted).mean(0)
    close = 0.01 * (BOUNDS[:, 1] - BOUNDS[:, 0])  # already there before (formation here)
    assert np.all((after_error < before_error) | (after_error < close))
    assert np.all(after_error < close * 10.0)
    assert np.all((after.mean >= BOUNDS[:, 0]) & (after.mean <= BOUNDS[:, 1]))
    moved_there = np.abs(after.mean - before).mean()
    moved_elsewhere = np.abs(model.predict(Z[other]).mean - before_other).mean()
    assert moved_elsewhere < moved_there  # the scene indicator keeps the answers local


def test_hierarchical_plba_checks_its_input() -> None:
    model = _plba()
    with pytest.raises(ValueError, match="num_scenes"):
        HierarchicalPLBA(bounds=BOUNDS, output_scale=behaviour_prior_sd(), num_scenes=0)
    with pytest.raises(ValueError, match="num_scenes"):
        model.fit(np.zeros((4, len(SCENES))), np.tile(BOUNDS.mean(1), (4, 1)))
    with pytest.raises(Exception, match="fit"):
        model.predict(np.zeros((1, 12)))


@pytest.mark.slow
def test_the_console_preset_matches_the_consoles_model() -> None:
    """``console_hierarchy`` with the console's numbers flies what the console flies."""
    learner = pytest.importorskip("app.services.learner")
    descriptors = pytest.importorskip("sim.descriptors")
    behaviour = pytest.importorskip("sim.behaviour")
    names = descriptors.DESCRIPTOR_NAMES
    scenes = [i for i, n in enumerate(names) if n.startswith("scene_")]
    weights = input_weights(len(names), slice(scenes[0], scenes[-1] + 1))
    np.testing.assert_array_equal(weights, learner.input_weights())
    assert PLACE_WEIGHT == learner.PLACE_WEIGHT
    rng = np.random.default_rng(0)
    n = 12
    X = rng.standard_normal((n, len(names)))
    Y = BOUNDS[:, 0] + (BOUNDS[:, 1] - BOUNDS[:, 0]) * rng.uniform(0.1, 0.9, (n, 5))
    ours = console_hierarchy(
        bounds=learner._BOUNDS,
        prior_mean=behaviour.DEFAULT.to_array(),
        weights=weights,
        output_scale=behaviour_prior_sd(),
        seed=0,
        learn_after_rows=learner.LEARN_AFTER_ROWS,
        scene_columns=scenes,
        typical_of=descriptors.TYPICAL_OF,
    )
    theirs = learner.hierarchical_model("plba", 0)
    for model in (ours, theirs):
        model.add_population(X[:-4], Y[:-4])
        for i in range(n - 4, n):
            model.add_answer("p", X[i], Y[i])
    assert ours.learn_after_rows == theirs.learn_after_rows
    # the learned stage: the same population GP, configured alike (not fitted here)
    gp = learned_gp(
        bounds=learner._BOUNDS,
        output_scale=behaviour_prior_sd(),
        seed=0,
        offset_columns=scenes,
        linear_columns=linear_columns(len(names), descriptors.TYPICAL_OF),
    )
    assert gp.config == learner.learned_population("plba", 0).config
    assert gp.config["offset_columns"] == scenes
    a, b = ours.predict(X, "p"), theirs.predict(X, "p")
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12)
    np.testing.assert_allclose(a.var_f, b.var_f, rtol=1e-12)
