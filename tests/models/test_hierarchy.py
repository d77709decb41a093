"""HierarchicalPreference: a sane prior, fixed hyperparameters until the data can
support learning them, and a participant effect that moves one person only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import HierarchicalPreference, LinearPreference
from models.base import behaviour_bounds
from models.hierarchy import PERSON_PRIOR, POPULATION_PRIOR, FixedGP, uncertainty

pytestmark = pytest.mark.fast

BOUNDS = behaviour_bounds()
PRIOR = np.array([8.0, 20.0, 4.0, 5.0, 0.5])
D = 6


def _model(**kwargs: object) -> HierarchicalPreference:
    return HierarchicalPreference(bounds=BOUNDS, prior_mean=PRIOR, **kwargs)  # type: ignore[arg-type]


def test_zero_data_predicts_the_prior_with_the_prior_spread() -> None:
    pred = _model().predict(np.zeros((3, D)))
    np.testing.assert_allclose(pred.mean, np.tile(PRIOR, (3, 1)), rtol=1e-9)
    # the prior spread: about the spread of a uniform preference (1 on this scale)
    assert np.all((pred.uncertainty > 0.8) & (pred.uncertainty < 1.2))


def test_uncertainty_scale() -> None:
    assert uncertainty(np.zeros(1))[0] == 0.0
    assert uncertainty(np.array([1e6]))[0] == pytest.approx(math.sqrt(3.0))
    assert uncertainty(np.array([math.pi**2 / 3.0]))[0] == pytest.approx(1.0)


def test_person_effect_moves_one_person_and_not_another() -> None:
    model = _model()
    rng = np.random.default_rng(0)
    x = rng.standard_normal((4, D))
    likes_high = np.tile([20.0, 60.0, 10.0, 12.0, 0.9], (4, 1))
    for row, y in zip(x, likes_high, strict=True):
        model.add_answer("alice", row, y)
    alice = model.predict(x[:1], "alice")
    bob = model.predict(x[:1], "bob")
    newcomer = model.predict(x[:1])
    np.testing.assert_allclose(bob.mean, newcomer.mean)
    np.testing.assert_allclose(bob.mean[0], PRIOR, rtol=1e-9)
    assert np.all(np.abs(alice.mean[0] - likes_high[0]) < np.abs(bob.mean[0] - likes_high[0]))
    assert np.all(alice.uncertainty < bob.uncertainty)
    # the population learns Alice's answers only when her session ends
    assert model.num_population == 0
    assert model.end_person("alice") == 4
    assert model.num_population == 4 and model.person_answers("alice") == 0
    after = model.predict(x[:1], "bob")
    assert np.all(np.abs(after.mean[0] - likes_high[0]) < np.abs(bob.mean[0] - likes_high[0]))


def test_fixed_hyperparameters_until_enough_rows_then_learned() -> None:
    built: list[LinearPreference] = []

    def make() -> LinearPreference:
        built.append(LinearPreference(output_bounds=BOUNDS))
        return built[-1]

    model = _model(make_learned=make, learn_after_rows=10)
    rng = np.random.default_rng(1)
    X = rng.standard_normal((9, D))
    Y = np.clip(PRIOR + rng.normal(0, 1, (9, 5)), BOUNDS[:, 0] + 0.1, BOUNDS[:, 1] - 0.1)
    model.add_population(X, Y)
    assert not model.learns_hyperparameters and not built
    model.add_population(X[:1], Y[:1])
    assert model.learns_hyperparameters and len(built) == 1
    assert built[0].num_data == 10


def test_bad_input_names_the_argument_and_keeps_nothing() -> None:
    model = _model()
    with pytest.raises(ValueError, match="Y"):
        model.add_population(np.zeros((1, D)), np.array([[8.0, 20.0, 4.0, 5.0, 2.0]]))
    assert model.num_population == 0
    with pytest.raises(ValueError, match="prior_mean"):
        HierarchicalPreference(bounds=BOUNDS, prior_mean=np.zeros(3))
    with pytest.raises(ValueError, match="noise_var"):
        type(PERSON_PRIOR)(constant_var=1.0, se_var=1.0, lengthscale=1.0, noise_var=0.0)


def test_fixed_gp_matches_the_textbook_posterior() -> None:
    gp = FixedGP(POPULATION_PRIOR, np.zeros(1))
    rng = np.random.default_rng(2)
    X, U = rng.standard_normal((5, 3)), rng.standard_normal((5, 1))
    gp.fit(X, U)
    x = rng.standard_normal((2, 3))
    K = POPULATION_PRIOR(X, X) + POPULATION_PRIOR.noise_var * np.eye(5)
    k = POPULATION_PRIOR(x, X)
    mean, var_f, _ = gp.predict_link(x)
    np.testing.assert_allclose(mean[:, 0], k @ np.linalg.solve(K, U[:, 0]), rtol=1e-6)
    expected = POPULATION_PRIOR.diag(x) - np.einsum("nm,nm->n", k, np.linalg.solve(K, k.T).T)
    np.testing.assert_allclose(var_f[:, 0], expected, rtol=1e-6)
