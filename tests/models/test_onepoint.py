"""The one-point prediction of HierarchicalPreference (the console's call) gives the
same numbers as the general (n, D) computation, in every stage of the model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from models import HierarchicalPreference, LinearPreference, PreferenceGP
from models._onepoint import KernelTerms, PersonPoint, PersonState, SharedRowPersonPoint
from models.base import behaviour_bounds, behaviour_prior_sd
from models.hierarchy import (
    PERSON_PRIOR,
    POPULATION_PRIOR,
    POPULATION_PRIOR_LINEAR,
    KernelSpec,
    LinkModel,
    PersonalPrediction,
)
from models.presets import console_hierarchy, input_weights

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


PERSON_OWN_LENGTHSCALE = KernelSpec(constant_var=0.25, se_var=0.15, lengthscale=2.0, noise_var=0.1)
PERSON_LINEAR = KernelSpec(
    constant_var=0.25, se_var=0.15, lengthscale=3.0, noise_var=0.1, linear_var=0.2
)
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
    "learned GP, a person kernel of its own lengthscale": dict(
        make_learned=_gp(True), rows=45, person_prior=PERSON_OWN_LENGTHSCALE
    ),
    "fixed hyperparameters, a person kernel with a linear part": dict(
        make_learned=None, rows=20, person_prior=PERSON_LINEAR
    ),
}
SHARED_ROW = {  # the person point each case flies (the console's kernels share one row)
    "fixed linear kernel": PersonPoint,
    "learned GP, a person kernel of its own lengthscale": PersonPoint,
    "fixed hyperparameters, a person kernel with a linear part": PersonPoint,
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
    assert type(model._persons["alice"]._point) is SHARED_ROW.get(case, SharedRowPersonPoint)
    _assert_same(model, "bob")
    model.add_answer("bob", X[0], Y[0])
    assert model.end_person("alice") == 7  # alice's answers teach the population
    _assert_same(model, "alice")  # now a newcomer
    _assert_same(model, "bob", seed=7)  # bob reconditioned against the new population
    _assert_same(model, None)


def test_one_point_equals_the_general_computation_for_the_console_preset() -> None:
    """The console's model (models.presets) in both stages, with scene indicators."""
    num_scenes = 3
    num_inputs = D + num_scenes
    model = console_hierarchy(
        bounds=BOUNDS,
        prior_mean=PRIOR,
        weights=input_weights(num_inputs, slice(D, num_inputs)),
        output_scale=behaviour_prior_sd(),
        iterations=15,
    )
    rng = np.random.default_rng(3)

    def places(n: int) -> np.ndarray:
        return np.c_[rng.standard_normal((n, D)), np.eye(num_scenes)[rng.integers(0, 3, n)]]

    def check(person: str | None) -> None:
        for x in places(4):
            fast = model.predict(x[None, :], person)
            slow = _straightforward(model, x[None, :], person)
            for field in FIELDS:
                np.testing.assert_allclose(
                    getattr(fast, field), getattr(slow, field), rtol=0.0, atol=1e-9
                )

    _, Y = _answers(60, seed=4)
    X = places(60)
    for stage in (slice(0, 30), slice(30, 60)):  # fixed hyperparameters, then the learned GP
        model.add_population(X[stage], Y[stage])
        for i in range(5):
            model.add_answer(f"p{stage.start}", X[i], Y[i])
        check(f"p{stage.start}")
        check(None)
    assert model.learns_hyperparameters
    check("p0")  # reconditioned against the learned population
    assert isinstance(model._persons["p30"]._point, SharedRowPersonPoint)


def test_shared_row_point_needs_shared_kernels() -> None:
    """The shared-row person point is chosen only for kernels it is exact for."""
    state = PersonState(
        X=np.zeros((1, D)),
        kernel=PERSON_OWN_LENGTHSCALE.terms,
        correlation=POPULATION_PRIOR.terms,
        corr_diag=np.ones(1),
        sd=np.ones((1, 5)),
        inv=np.ones((5, 1, 1)),
        alpha=np.ones((5, 1)),
    )
    assert SharedRowPersonPoint.fits(PERSON_PRIOR.terms, POPULATION_PRIOR.terms)
    assert not SharedRowPersonPoint.fits(state.kernel, state.correlation)
    assert not SharedRowPersonPoint.fits(PERSON_LINEAR.terms, POPULATION_PRIOR.terms)
    assert not SharedRowPersonPoint.fits(
        PERSON_PRIOR.terms, KernelTerms(1.0, 1.5, 1 / 9, linear_var=0.5)
    )
    with pytest.raises(ValueError, match="lengthscale"):
        SharedRowPersonPoint.of(state)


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
