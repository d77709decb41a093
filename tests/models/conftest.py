"""Small synthetic problems shared by the model tests."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from models import PreferenceGP

Array = NDArray[np.float64]
Problem = tuple[Array, Array, Array, Array]


def make_problem(
    n: int, *, num_features: int = 3, seed: int = 0, hetero: bool = True
) -> tuple[Array, Array, Array, Array]:
    """``X (n, D)``, noisy ``Y (n, 5)``, noiseless ``F (n, 5)`` and true log noise ``(n,)``."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2.0, 2.0, size=(n, num_features))
    F = np.stack(
        [
            np.sin(X[:, 0]) * 3.0 + 10.0,
            X[:, 1] * 5.0 + 40.0,
            np.cos(X[:, 0] + X[:, 1]) + 6.0,
            0.5 * X[:, 0] ** 2 + 4.0,
            0.5 + 0.2 * np.tanh(X[:, 1]),
        ],
        axis=1,
    )
    log_noise = (-3.0 + 1.2 * X[:, 0]) if hetero else np.full(n, -3.0)
    Y = F + rng.standard_normal(F.shape) * np.exp(0.5 * log_noise)[:, None] * F.std(0)
    return X, Y, F, log_noise


@pytest.fixture(scope="session")
def problem() -> Problem:
    return make_problem(160)


@pytest.fixture(scope="session")
def fitted_gp(problem: Problem) -> PreferenceGP:
    X, Y, _, _ = problem
    model = PreferenceGP(num_inducing=32, iterations=80, seed=1)
    model.fit(X, Y)
    return model
