"""LinearPreference and NeuralPreference share the PreferenceModel interface."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models import LinearPreference, NotFittedError
from models.research.neural import NeuralPreference
from tests.models.conftest import make_problem

pytestmark = pytest.mark.fast

Factory = type[LinearPreference] | type[NeuralPreference]


def _make(cls: Factory) -> LinearPreference | NeuralPreference:
    if cls is NeuralPreference:
        return NeuralPreference(iterations=150, update_steps=10, members=3, hidden=32)
    return LinearPreference()


@pytest.mark.parametrize(
    "cls", [LinearPreference, pytest.param(NeuralPreference, marks=pytest.mark.slow)]
)
def test_fit_update_predict_save_load(cls: Factory, tmp_path: Path) -> None:
    X, Y, F, _ = make_problem(120, seed=1)
    model = _make(cls)
    with pytest.raises(NotFittedError):
        model.predict(X)
    model.fit(X, Y)
    pred = model.predict(X[:4])
    assert pred.mean.shape == pred.var_f.shape == pred.var_y.shape == (4, 5)
    assert np.all(pred.var_y > pred.var_f) and np.all(pred.var_f >= 0)
    rel = np.sqrt(((model.predict(X).mean - F) ** 2).mean(0)) / F.std(0)
    assert np.all(rel[[0, 1, 4]] < 0.5), rel  # the near-linear outputs
    model.update(X[:2], Y[:2])
    assert model.num_data == 122
    assert model.prior_var.shape == (5,)
    path = tmp_path / "m.bin"
    model.save(path)
    loaded = cls.load(path)
    np.testing.assert_allclose(loaded.predict(X[:5]).mean, model.predict(X[:5]).mean)


def test_linear_masking_ignores_masked_values() -> None:
    X, Y, _, _ = make_problem(60, seed=2)
    mask = np.ones_like(Y, dtype=bool)
    mask[::2, 1] = False
    corrupted = Y.copy()
    corrupted[~mask] = 1e6
    a, b = LinearPreference(), LinearPreference()
    a.fit(X, Y, mask)
    b.fit(X, corrupted, mask)
    np.testing.assert_allclose(a.predict(X).mean, b.predict(X).mean)
