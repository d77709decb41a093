"""Every bad input raises ValueError naming the argument, for every model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from models import LinearPreference, PreferenceGP
from models.research.neural import NeuralPreference
from tests.models.conftest import make_problem

pytestmark = pytest.mark.fast

Model = PreferenceGP | LinearPreference | NeuralPreference
FACTORIES: list[Callable[[], Model]] = [
    lambda: PreferenceGP(num_inducing=8, iterations=3, update_steps=1),
    LinearPreference,
    lambda: NeuralPreference(iterations=3, update_steps=1, members=2, hidden=4),
]
IDS = ["gp", "linear", "nn"]


def _data() -> tuple[np.ndarray, np.ndarray]:
    X, Y, _, _ = make_problem(12, seed=0)
    return X, Y


def _bad_fits() -> list[tuple[str, Callable[[np.ndarray, np.ndarray], tuple[object, ...]]]]:
    def with_nan(a: np.ndarray) -> np.ndarray:
        b = a.copy()
        b[1, 1] = np.nan
        return b

    def with_inf(a: np.ndarray) -> np.ndarray:
        b = a.copy()
        b[0, 0] = np.inf
        return b

    return [
        ("X", lambda X, Y: (with_nan(X), Y, None)),
        ("X", lambda X, Y: (with_inf(X), Y, None)),
        ("Y", lambda X, Y: (X, with_nan(Y), None)),
        ("Y", lambda X, Y: (X, with_inf(Y), None)),
        ("X", lambda X, Y: (X[:, 0], Y, None)),  # 1-D
        ("Y", lambda X, Y: (X, Y[:-1], None)),  # rows disagree
        ("Y", lambda X, Y: (X, Y[:, 0], None)),
        ("X", lambda X, Y: (X[:1], Y[:1], None)),  # too few rows
        ("mask", lambda X, Y: (X, Y, np.zeros(Y.shape, dtype=bool))),  # all masked
        ("mask", lambda X, Y: (X, Y, np.ones((3, 3), dtype=bool))),
        ("X", lambda X, Y: (np.full(X.shape, "a"), Y, None)),
    ]


@pytest.mark.parametrize("factory", FACTORIES, ids=IDS)
@pytest.mark.parametrize(("name", "corrupt"), _bad_fits())
def test_bad_fit_input_names_argument(
    factory: Callable[[], Model],
    name: str,
    corrupt: Callable[[np.ndarray, np.ndarray], tuple[object, ...]],
) -> None:
    X, Y = _data()
    model = factory()
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        model.fit(*corrupt(X, Y))  # type: ignore[arg-type]


@pytest.mark.parametrize("factory", FACTORIES, ids=IDS)
def test_bad_update_and_predict_input_names_argument(factory: Callable[[], Model]) -> None:
    X, Y = _data()
    model = factory()
    model.fit(X, Y)
    with pytest.raises(ValueError, match=r"\bX_new\b"):
        model.update(X[:1, :2], Y[:1])  # wrong number of features
    with pytest.raises(ValueError, match=r"\bY_new\b"):
        model.update(X[:1], Y[:1, :4])
    with pytest.raises(ValueError, match=r"\bY_new\b"):
        model.update(X[:1], np.full((1, 5), np.nan))
    with pytest.raises(ValueError, match=r"\bmask\b"):
        model.update(X[:1], Y[:1], np.zeros((1, 5), dtype=bool))
    with pytest.raises(ValueError, match=r"\bX\b"):
        model.predict(np.full((1, X.shape[1]), np.nan))
    with pytest.raises(ValueError, match=r"\bX\b"):
        model.predict(X[:, :2])
    with pytest.raises(ValueError, match=r"\bX\b"):
        model.predict(np.zeros((0, X.shape[1])))
    assert model.num_data == X.shape[0]  # nothing was appended by the failed updates


def test_masked_entries_may_be_nan() -> None:
    X, Y = _data()
    mask = np.ones(Y.shape, dtype=bool)
    mask[2, 3] = False
    Y = Y.copy()
    Y[2, 3] = np.nan
    model = PreferenceGP(num_inducing=8, iterations=3)
    model.fit(X, Y, mask)
    assert np.all(np.isfinite(model.predict(X).mean))


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="num_inducing"):
        PreferenceGP(num_inducing=0)
    with pytest.raises(ValueError, match="num_latents"):
        PreferenceGP(num_latents=0)
    with pytest.raises(ValueError, match="alpha"):
        LinearPreference(alpha=-1.0)
