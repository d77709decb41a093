"""The logit link for bounded outputs (models._link) in PreferenceGP and LinearPreference."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from models import LinearPreference, PreferenceGP
from models._link import MARGIN, from_link, to_link
from tests.models.conftest import make_problem

pytestmark = pytest.mark.fast

BOUNDS = np.array([[0.0, 20.0], [0.0, 80.0], [0.0, 12.0], [0.0, 15.0], [0.0, 1.0]])
Bounded = PreferenceGP | LinearPreference
FACTORIES: list[Callable[..., Bounded]] = [
    lambda bounds=BOUNDS: PreferenceGP(num_inducing=24, iterations=40, output_bounds=bounds),
    lambda bounds=BOUNDS: LinearPreference(output_bounds=bounds),
]
IDS = ["gp", "linear"]


def _bounded_problem(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    X, Y, _, _ = make_problem(n, seed=seed)
    return X, np.clip(Y, BOUNDS[:, 0], BOUNDS[:, 1])


def test_link_maps_back_to_the_same_values_inside_the_margin() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform(0.0, 1.0, size=(50, 5))
    p[0] = 0.0  # at the bounds: moved MARGIN inside them
    p[1] = 1.0
    Y = BOUNDS[:, 0] + p * (BOUNDS[:, 1] - BOUNDS[:, 0])
    u = to_link(Y, np.ones(Y.shape, dtype=bool), BOUNDS)
    assert np.all(np.isfinite(u))
    back, var_f, var_y = from_link(u, np.ones_like(u), np.full_like(u, 2.0), BOUNDS)
    expected = BOUNDS[:, 0] + np.clip(p, MARGIN, 1 - MARGIN) * (BOUNDS[:, 1] - BOUNDS[:, 0])
    np.testing.assert_allclose(back, expected, rtol=1e-12)
    # delta method: the variance is largest mid-range and shrinks towards the bounds
    assert np.all(var_y == 2.0 * var_f)
    centre = from_link(np.zeros((1, 5)), np.ones((1, 5)), np.ones((1, 5)), BOUNDS)[1]
    assert np.all(var_f <= centre + 1e-12)


@pytest.mark.parametrize("factory", FACTORIES, ids=IDS)
def test_predictions_stay_inside_the_bounds_far_from_the_data(
    factory: Callable[..., Bounded],
) -> None:
    X, Y = _bounded_problem(60, seed=1)
    model = factory()
    model.fit(X, Y)
    for Xq in (X, X * 6.0, -X * 6.0):
        pred = model.predict(Xq)
        assert np.all(pred.mean > BOUNDS[:, 0]) and np.all(pred.mean < BOUNDS[:, 1])
        assert np.all(np.isfinite(pred.var_f)) and np.all(pred.var_y >= pred.var_f)
    assert np.all(model.prior_var > 0)
    # near the data the link costs little accuracy against the same model without it
    X_test, _, F_test, _ = make_problem(200, seed=5)
    plain = factory(bounds=None)
    plain.fit(X, Y)

    def err(m: Bounded) -> np.ndarray:
        return np.sqrt(((m.predict(X_test).mean - F_test) ** 2).mean(0)) / F_test.std(0)

    assert np.all(err(model) < 1.25 * err(plain) + 0.05), (err(model), err(plain))


@pytest.mark.parametrize("factory", FACTORIES, ids=IDS)
def test_values_outside_the_bounds_are_refused_and_nothing_is_appended(
    factory: Callable[..., Bounded],
) -> None:
    X, Y = _bounded_problem(30, seed=2)
    model = factory()
    bad = Y.copy()
    bad[3, 4] = 1.5
    with pytest.raises(ValueError, match=r"\bY\b.*output_bounds.*column 4"):
        model.fit(X, bad)
    model.fit(X, Y)
    with pytest.raises(ValueError, match=r"\bY_new\b.*output_bounds"):
        model.update(X[:1], np.array([[5.0, 40.0, 6.0, -1.0, 0.5]]))
    assert model.num_data == 30
    # a masked entry outside the bounds is not an answer and is accepted
    mask = np.ones((1, 5), dtype=bool)
    mask[0, 3] = False
    model.update(X[:1], np.array([[5.0, 40.0, 6.0, -1.0, 0.5]]), mask)
    assert model.num_data == 31


@pytest.mark.parametrize(
    "bad", [np.zeros((5, 3)), np.array([[1.0, 0.0]] * 5), np.array([[0.0, np.inf]] * 5)]
)
def test_bad_bounds_name_the_argument(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="output_bounds"):
        PreferenceGP(output_bounds=bad)
    with pytest.raises(ValueError, match="output_bounds"):
        LinearPreference(output_bounds=bad)
    X, Y = _bounded_problem(10, seed=3)
    with pytest.raises(ValueError, match="output_bounds"):
        PreferenceGP(iterations=2, output_bounds=BOUNDS[:4]).fit(X, Y)


def test_gp_with_link_cached_predictor_and_save_load(tmp_path: Path) -> None:
    X, Y = _bounded_problem(60, seed=4)
    model = PreferenceGP(num_inducing=24, iterations=40, output_bounds=BOUNDS)
    model.fit(X, Y)
    model.update(X[:2] + 3.0, Y[:2])
    Xq = make_problem(30, seed=8)[0] * 3.0
    fast, ref = model.predict(Xq), model.predict_gpytorch(Xq)
    np.testing.assert_allclose(fast.mean, ref.mean, rtol=1e-4)
    np.testing.assert_allclose(fast.var_f, ref.var_f, rtol=1e-4)
    np.testing.assert_allclose(fast.var_y, ref.var_y, rtol=1e-4)
    model.save(tmp_path / "gp.pt")
    loaded = PreferenceGP.load(tmp_path / "gp.pt")
    np.testing.assert_array_equal(loaded.predict(Xq).mean, fast.mean)
    np.testing.assert_array_equal(loaded.prior_var, model.prior_var)
    linear = LinearPreference(output_bounds=BOUNDS)
    linear.fit(X, Y)
    linear.save(tmp_path / "linear.npz")
    np.testing.assert_allclose(
        LinearPreference.load(tmp_path / "linear.npz").predict(Xq).mean,
        linear.predict(Xq).mean,
        rtol=1e-12,
    )


@pytest.mark.slow
def test_link_model_follows_answers_that_crowd_at_a_bound() -> None:
    """A behaviour everyone sets near its top: the link model predicts inside, near the top."""
    X, Y = _bounded_problem(60, seed=5)
    Y[:, 4] = np.clip(0.97 + 0.02 * np.random.default_rng(5).standard_normal(60), 0.0, 1.0)
    model = PreferenceGP(num_inducing=24, iterations=60, output_bounds=BOUNDS)
    model.fit(X, Y)
    top = model.predict(X).mean[:, 4]
    assert np.all(top < 1.0) and np.all(top > 0.9)
