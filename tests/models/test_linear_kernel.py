"""PreferenceGP with the optional Bayesian linear kernel: cache = GPyTorch, save/load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models import PreferenceGP
from tests.models.conftest import make_problem

pytestmark = pytest.mark.slow


def test_linear_kernel_cache_matches_gpytorch_and_round_trips(tmp_path: Path) -> None:
    X, Y, _, _ = make_problem(100, seed=8)
    model = PreferenceGP(num_inducing=20, iterations=40, linear_kernel=True)
    model.fit(X, Y)
    model.update(X[:1] * 3.0, Y[:1])
    X_test, _, _, _ = make_problem(30, seed=9)
    for Xq in (X_test, 4.0 * X_test):
        fast, ref = model.predict(Xq), model.predict_gpytorch(Xq)
        np.testing.assert_allclose(fast.mean, ref.mean, rtol=1e-4, atol=1e-8)
        np.testing.assert_allclose(fast.var_f, ref.var_f, rtol=1e-4)
    # The linear part's variance grows away from the data; the SE part alone cannot.
    near, far = model.predict(X_test).var_f.mean(), model.predict(6.0 * X_test).var_f.mean()
    assert far > 2.0 * near
    model.save(tmp_path / "gp.pt")
    loaded = PreferenceGP.load(tmp_path / "gp.pt")
    np.testing.assert_array_equal(loaded.predict(X_test).var_f, model.predict(X_test).var_f)
