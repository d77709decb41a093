"""The one-point prediction of HierarchicalPreference (the console's call) gives the
same numbers as the general (n, D) computation, in every stage of the model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from models import HierarchicalPreference, LinearPreference, PreferenceGP
from models.base import behaviour_bounds, behaviour_prior_sd
from models.hierarchy import (
    POPULATION_PRIOR_LINEAR,
    LinkModel,
    PersonalPrediction,
)

pytestmark = pytest.mark.fast

BOUNDS = behaviour_bounds()
PRIOR = BOUNDS.mean(axis=1)
D = 6
FIELDS = ("mean", "var_f", "uncertainty", "var_y")


def _answers(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, D))
    p = 1.0 / (1.0 + np.exp(-(X[:, :5] + 0.3 * rng.standard_normal((n, 5)))))
    return X, BOUNDS[:, 0] + (BOUNDS[:, 1] - BOUNDS[:, 0]) * p


def _gp(linear_kernel: bool) -> Callable[[], LinkModel]:
    return lambda: PreferenceGP(
        seed=0,
        iterations=15,
        output_scale=behaviour_prior_sd(),
        output_bounds=BOUNDS,
        linear_kernel=linear_kernel,
    )


def _straightforward(
    model: HierarchicalPreference, x: np.ndarray, person: str | None
) -> PersonalPrediction:
    """The general computation at ``x (1, D)``."""
    return model._predict_general(model._inputs(x), person)


def _assert_same(model: HierarchicalPreference, person: str | None, seed: int = 5) -> None:
    rng = np.random.default_rng(seed)
    for x in rng.standard_normal((4, D)) * [1.0, 2.0, 0.5, 3.0, 1.0, 1.0]:
        fast = model.predict(x[None, :], person)
        slow = _straightforward(model, x[None, :], person)
        for field in FIELDS:
            a, b = getattr(fast, field), getattr(slow, field)
            assert a.shape == (1, 5), field
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9, err_msg=field)


CASES = {
    "learned GP (SE + linear kernel)": dict(make_learned=_gp(True), rows=45),
    "learned GP (SE kernel)": dict(make_learned=_gp(False), rows=45),
    "learned ridge (no cached predictor)": dict(
        make_learned=lambda: LinearPreference(output_bounds=BOUNDS), rows=45
    ),
    "fixed hyperparameters": dict(make_learned=None, rows=20),
    "fixed linear kernel": dict(
        make_learned=None, rows=20, population_prior=POPULATION_PRIOR_LINEAR
    ),
    "no population answers": dict(make_learned=None, rows=0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_one_point_equals_the_general_computation(case: str) -> None:
    kw = dict(CASES[case])
    rows = int(kw.pop("rows"))  # type: ignore[call-overload]
    weights = np.array([1.0, 0.5, 0.5, 2.0, 1.0, 0.5])
    model = HierarchicalPreference(
        bounds=BOUNDS, prior_mean=PRIOR, learn_after_rows=40, input_weights=weights, **kw
    )  # type: ignore[arg-type]
    if rows:
        model.add_population(*_answers(rows, seed=1))
    assert model.learns_hyperparameters == (rows >= 40 and kw["make_learned"] is not None)
    _assert_same(model, None)  # a newcomer
    X, Y = _answers(7, seed=2)
    for i in range(7):
        model.add_answer("alice", X[i], Y[i])
        _assert_same(model, "alice", seed=i)  # the cached person state follows each answer
    _assert_same(model, "bob")


def test_one_point_follows_population_changes() -> None:
    model = HierarchicalPreference(
        bounds=BOUNDS, prior_mean=PRIOR, make_learned=_gp(True), learn_after_rows=40
    )
    model.add_population(*_answers(30, seed=1))
    X, Y = _answers(3, seed=2)
    for i in range(3):
        model.add_answer("alice", X[i], Y[i])
    before = model.predict(X[:1], "alice").mean
    _assert_same(model, "alice")
    model.add_population(*_answers(15, seed=3))  # the learned GP takes over
    assert model.learns_hyperparameters
    _assert_same(model, "alice")
    model.add_population(*_answers(2, seed=4))  # an online update swaps its predictor
    _assert_same(model, "alice")
    refit = _gp(False)()
    refit.fit(*_answers(47, seed=5))
    model.replace_learned(refit)
    _assert_same(model, "alice")
    assert not np.allclose(model.predict(X[:1], "alice").mean, before)


def test_one_point_rejects_bad_input() -> None:
    model = HierarchicalPreference(
        bounds=BOUNDS, prior_mean=PRIOR, make_learned=_gp(True), learn_after_rows=40
    )
    model.add_population(*_answers(45, seed=1))
    with pytest.raises(ValueError, match="X"):
        model.predict(np.zeros((1, D + 1)))
    with pytest.raises(ValueError, match="X"):
        model.predict(np.full((1, D), np.nan))
