"""PreferenceGP: the public interface, cached predictor, persistence and threads."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from models import NotFittedError, PreferenceGP
from tests.models.conftest import Problem, make_problem

pytestmark = pytest.mark.fast


def test_predict_before_fit_raises_not_fitted() -> None:
    model = PreferenceGP()
    with pytest.raises(NotFittedError):
        model.predict(np.zeros((1, 3)))
    with pytest.raises(NotFittedError):
        model.update(np.zeros((1, 3)), np.zeros((1, 5)))
    with pytest.raises(NotFittedError):
        _ = model.prior_var
    assert issubclass(NotFittedError, RuntimeError)


def test_prediction_shapes_dtypes_and_accuracy(fitted_gp: PreferenceGP, problem: Problem) -> None:
    X, _, _, _ = problem
    pred = fitted_gp.predict(X[:7])
    for arr in (pred.mean, pred.var_f, pred.var_y):
        assert arr.shape == (7, 5)
        assert arr.dtype == np.float64
    assert np.all(pred.var_f > 0)
    assert np.all(pred.var_y > pred.var_f)
    # Raw units: each output's error is small against that output's spread.
    X_test, _, F_test, _ = make_problem(200, seed=5)
    err = np.sqrt(((fitted_gp.predict(X_test).mean - F_test) ** 2).mean(0)) / F_test.std(0)
    assert np.all(err < 0.35), err
    assert fitted_gp.num_data == X.shape[0]
    assert fitted_gp.prior_var.shape == (5,)
    assert np.all(fitted_gp.prior_var > 0)
    assert PreferenceGP.min_rows >= 1


def test_cached_predictor_matches_gpytorch(fitted_gp: PreferenceGP) -> None:
    X_test, _, _, _ = make_problem(50, seed=9)
    X_far = X_test * 4.0  # away from the data, where the variance matters most
    for Xq in (X_test, X_far):
        fast = fitted_gp.predict(Xq)
        ref = fitted_gp.predict_gpytorch(Xq)
        np.testing.assert_allclose(fast.mean, ref.mean, rtol=1e-4, atol=1e-8)
        np.testing.assert_allclose(fast.var_f, ref.var_f, rtol=1e-4)
        np.testing.assert_allclose(fast.var_y, ref.var_y, rtol=1e-4)


@pytest.mark.slow
def test_update_is_warm_and_moves_towards_new_data() -> None:
    X, Y, _, _ = make_problem(80, seed=2)
    model = PreferenceGP(num_inducing=24, iterations=60, update_steps=5)
    model.fit(X, Y)
    x_new = np.array([[-3.0, 3.0, 0.0]])  # outside the training box, where noise is low
    target = model.predict(x_new).mean + 5.0 * np.sqrt(model.prior_var)
    before = model.predict(x_new)
    for _ in range(3):
        model.update(x_new, target)
    after = model.predict(x_new)
    assert model.num_data == 83
    assert np.all(np.abs(after.mean - target) < np.abs(before.mean - target))
    assert np.all(after.var_f < before.var_f)
    cached = model.predict(x_new)
    np.testing.assert_allclose(cached.mean, model.predict_gpytorch(x_new).mean, rtol=1e-4)


def test_save_load_round_trip(fitted_gp: PreferenceGP, tmp_path: Path) -> None:
    path = tmp_path / "gp.pt"
    fitted_gp.save(path)
    loaded = PreferenceGP.load(path)
    X_test, _, _, _ = make_problem(20, seed=3)
    a, b = fitted_gp.predict(X_test), loaded.predict(X_test)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.var_f, b.var_f)
    np.testing.assert_array_equal(a.var_y, b.var_y)
    assert loaded.num_data == fitted_gp.num_data
    loaded.update(X_test[:1], a.mean[:1])  # a loaded model keeps learning
    assert loaded.num_data == fitted_gp.num_data + 1


def test_concurrent_predict_during_update() -> None:
    X, Y, _, _ = make_problem(60, seed=4)
    model = PreferenceGP(num_inducing=16, iterations=20, update_steps=3)
    model.fit(X, Y)
    errors: list[BaseException] = []
    stop = threading.Event()

    def reader() -> None:
        try:
            while not stop.is_set():
                pred = model.predict(X[:3])
                assert np.all(np.isfinite(pred.mean)) and np.all(pred.var_f > 0)
                time.sleep(0.0005)  # let the updating thread have the GIL too
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    for i in range(4):
        model.update(X[i : i + 1], Y[i : i + 1])
    stop.set()
    for t in threads:
        t.join()
    assert not errors
    assert model.num_data == 64


@pytest.mark.slow
def test_update_grows_inducing_points_where_they_do_not_reach(tmp_path: Path) -> None:
    X, Y, _, _ = make_problem(60, seed=6)
    model = PreferenceGP(num_inducing=12, iterations=30, grow_inducing=2)
    model.fit(X, Y)
    assert model.num_inducing == 12
    far = np.array([[6.0, -6.0, 6.0]])  # far outside the training box
    model.update(far, model.predict(far).mean)
    assert model.num_inducing == 13
    model.update(far, model.predict(far).mean)  # already covered: no second copy
    assert model.num_inducing == 13
    other = np.array([[-6.0, 6.0, -6.0]])
    model.update(other, model.predict(other).mean + 1.0)
    model.update(-far, model.predict(-far).mean)  # the cap of two is reached
    assert model.num_inducing == 14
    for Xq in (far, other, X[:5]):
        np.testing.assert_allclose(
            model.predict(Xq).mean, model.predict_gpytorch(Xq).mean, rtol=1e-4, atol=1e-8
        )
        np.testing.assert_allclose(
            model.predict(Xq).var_f, model.predict_gpytorch(Xq).var_f, rtol=1e-4
        )
    path = tmp_path / "grown.pt"
    model.save(path)
    loaded = PreferenceGP.load(path)
    np.testing.assert_array_equal(loaded.predict(other).mean, model.predict(other).mean)
    loaded.update(np.array([[0.0, 0.0, 9.0]]), Y[:1])  # the cap survives the round trip
    assert loaded.num_inducing == 14


@pytest.mark.slow
def test_grown_inducing_point_lets_one_answer_correct_a_new_region() -> None:
    X, Y, _, _ = make_problem(80, seed=7)
    far = np.array([[5.0, 5.0, -5.0]])
    results = {}
    for grow in (0, 4):
        model = PreferenceGP(num_inducing=16, iterations=40, grow_inducing=grow, seed=3)
        model.fit(X, Y)
        target = model.predict(far).mean + 3.0 * np.sqrt(model.prior_var)
        model.update(far, target)
        results[grow] = np.abs(model.predict(far).mean - target).sum()
    assert results[4] < results[0]


def test_grow_inducing_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="grow_inducing"):
        PreferenceGP(grow_inducing=-1)


@pytest.mark.slow
def test_output_scale_floors_the_output_standardisation() -> None:
    X, Y, _, _ = make_problem(40, seed=8)
    narrow = Y[:, :2] * 0.01 + 3.0  # one environment's answers: hardly any spread
    floor = np.array([2.0, 5.0])
    model = PreferenceGP(num_inducing=8, iterations=10, output_scale=floor)
    model.fit(X, narrow)
    assert model._std is not None
    np.testing.assert_array_equal(model._std.y_sd, floor)
    assert np.all(model.prior_var > 0.05 * floor**2)  # the prior is on the floor's scale
    plain = PreferenceGP(num_inducing=8, iterations=10)
    plain.fit(X, narrow)
    assert np.all(plain.prior_var < 0.01 * floor**2)


@pytest.mark.parametrize("bad", [[1.0, -1.0], [np.nan, 1.0], [[1.0, 1.0]], []])
def test_output_scale_must_be_positive_finite_1d(bad: object) -> None:
    with pytest.raises(ValueError, match="output_scale"):
        PreferenceGP(output_scale=bad)  # type: ignore[arg-type]


def test_output_scale_length_must_match_the_outputs() -> None:
    X, Y, _, _ = make_problem(20, seed=8)
    model = PreferenceGP(num_inducing=8, iterations=5, output_scale=[1.0, 1.0])
    with pytest.raises(ValueError, match="output_scale"):
        model.fit(X, Y)
    assert not model.is_fitted
