"""The naive baselines: the scene mean of the first k answers and the population prior."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models.base import NotFittedError
from models.research.naive import PopulationPrior, SceneMean

pytestmark = pytest.mark.fast


def _data() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(12, 3)), rng.normal(loc=5.0, size=(12, 2))
    X_new, Y_new = rng.normal(size=(3, 3)), rng.normal(loc=-4.0, size=(3, 2))
    return X, Y, X_new, Y_new


def test_population_prior_is_the_source_mean_and_ignores_new_answers() -> None:
    X, Y, X_new, Y_new = _data()
    model = PopulationPrior()
    with pytest.raises(NotFittedError):
        model.predict(X)
    model.fit(X, Y)
    before = model.predict(X_new)
    np.testing.assert_allclose(before.mean, np.tile(Y.mean(axis=0), (3, 1)))
    np.testing.assert_allclose(model.prior_var, Y.var(axis=0, ddof=1))
    model.update(X_new, Y_new)
    assert model.num_data == 15
    np.testing.assert_array_equal(model.predict(X_new).mean, before.mean)
    assert np.all(before.var_y > before.var_f) and np.all(before.var_f > 0)


def test_scene_mean_is_the_mean_of_the_first_k_answers() -> None:
    X, Y, X_new, Y_new = _data()
    model = SceneMean()
    model.fit(X, Y)
    np.testing.assert_allclose(model.predict(X_new).mean[0], Y.mean(axis=0))  # k = 0: the prior
    for k in range(1, 4):
        model.update(X_new[k - 1 : k], Y_new[k - 1 : k])
        np.testing.assert_allclose(model.predict(X[:2]).mean, np.tile(Y_new[:k].mean(0), (2, 1)))
    # A masked output keeps the prior until it is answered.
    masked = SceneMean()
    masked.fit(X, Y)
    masked.update(X_new[:1], Y_new[:1], mask=np.array([[True, False]]))
    np.testing.assert_allclose(masked.predict(X[:1]).mean[0], [Y_new[0, 0], Y[:, 1].mean()])


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    X, Y, X_new, Y_new = _data()
    for cls in (SceneMean, PopulationPrior):
        model = cls(seed=3)
        model.fit(X, Y)
        model.update(X_new, Y_new)
        model.save(tmp_path / "m.npz")
        again = cls.load(tmp_path / "m.npz")
        np.testing.assert_allclose(again.predict(X).mean, model.predict(X).mean)
        assert again.num_data == model.num_data and again.seed == 3
