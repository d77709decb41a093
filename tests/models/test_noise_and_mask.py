"""Heteroscedastic noise recovery and masked (missing) outputs in PreferenceGP."""

from __future__ import annotations

import numpy as np
import pytest

from models import PreferenceGP
from tests.models.conftest import make_problem

pytestmark = pytest.mark.slow


def _nlpd(model: PreferenceGP, X: np.ndarray, Y: np.ndarray) -> float:
    pred = model.predict(X)
    per_entry = 0.5 * np.log(2 * np.pi * pred.var_y) + (Y - pred.mean) ** 2 / (2 * pred.var_y)
    return float(np.mean(per_entry))


def test_learned_noise_follows_true_noise_and_beats_homoscedastic() -> None:
    X, Y, _, log_noise = make_problem(300, seed=11)
    X_test, Y_test, _, _ = make_problem(300, seed=12)
    kwargs = {"num_inducing": 24, "iterations": 150, "seed": 0}
    hetero = PreferenceGP(**kwargs)  # type: ignore[arg-type]
    hetero.fit(X, Y)
    homo = PreferenceGP(heteroscedastic=False, **kwargs)  # type: ignore[arg-type]
    homo.fit(X, Y)
    learned = np.log(hetero.predict_noise(X))
    corr = [np.corrcoef(learned[:, i], log_noise)[0, 1] for i in range(5)]
    assert np.mean(corr) > 0.8, corr
    homo_noise = np.log(homo.predict_noise(X))
    assert np.allclose(homo_noise, homo_noise[:1])  # constant per output
    assert _nlpd(hetero, X_test, Y_test) < _nlpd(homo, X_test, Y_test)


def test_masked_values_are_ignored_and_outputs_still_learned() -> None:
    X, Y, F, _ = make_problem(120, seed=6)
    mask = np.ones(Y.shape, dtype=bool)
    mask[::2, 2] = False  # half the rows lack output 2
    mask[1::2, 0] = False  # the other half lack output 0
    corrupted = Y.copy()
    corrupted[~mask] = 1e6
    a = PreferenceGP(num_inducing=16, iterations=60)
    b = PreferenceGP(num_inducing=16, iterations=60)
    a.fit(X, Y, mask)
    b.fit(X, corrupted, mask)
    pa, pb = a.predict(X), b.predict(X)
    np.testing.assert_allclose(pa.mean, pb.mean, rtol=1e-6, atol=1e-8)
    rel = np.sqrt(((pa.mean - F) ** 2).mean(0)) / F.std(0)
    assert np.all(rel < 0.35), rel
    # A row with every output but one masked only informs that output.
    x_far = np.array([[-3.0, 3.0, 0.0]])
    row_mask = np.zeros((1, 5), dtype=bool)
    row_mask[0, 1] = True
    before = a.predict(x_far)
    a.update(x_far, before.mean + 3.0 * np.sqrt(a.prior_var), row_mask)
    after = a.predict(x_far)
    assert after.var_f[0, 1] < before.var_f[0, 1]
