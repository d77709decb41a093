"""The interface shared by the preference model and its baselines."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Prediction:
    """Predictions at ``n`` inputs for ``d`` outputs, in the outputs' own units.

    Attributes:
        mean: ``(n, d)`` predictive mean.
        var_f: ``(n, d)`` epistemic variance (of the latent function f).
        var_y: ``(n, d)`` predictive variance (var_f plus output noise).
    """

    mean: NDArray[np.float64]
    var_f: NDArray[np.float64]
    var_y: NDArray[np.float64]


class PreferenceModel(Protocol):
    """What the console needs of any preference learner.

    ``X`` is ``(n, D)`` raw features, ``Y`` is ``(n, d)`` raw outputs and
    ``mask`` an optional ``(n, d)`` boolean array, True where ``Y`` is observed.
    """

    def fit(
        self, X: NDArray[np.float64], Y: NDArray[np.float64], mask: NDArray[np.bool_] | None = None
    ) -> None: ...

    def update(
        self,
        X_new: NDArray[np.float64],
        Y_new: NDArray[np.float64],
        mask: NDArray[np.bool_] | None = None,
    ) -> None: ...

    def predict(self, X: NDArray[np.float64]) -> Prediction: ...

    @property
    def prior_var(self) -> NDArray[np.float64]:
        """``(d,)`` prior variance of f per output, in output units squared."""
        ...

    def save(self, path: Path) -> None: ...


BEHAVIOUR_NAMES: tuple[str, ...] = ("inner", "height", "speed", "safety", "formation")
"""Column order of the ``d = 5`` outputs (the same order as ``sim.behaviour``)."""

BEHAVIOUR_RANGES: dict[str, tuple[float, float]] = {
    "inner": (2.0, 25.0),
    "height": (5.0, 80.0),
    "speed": (0.5, 12.0),
    "safety": (1.0, 15.0),
    "formation": (0.0, 1.0),
}
"""Default (low, high) range of each output in its unit (m, m, m/s, m, code), for the
research harness (simulated participants, evaluation, search), which runs without
``sim``. The console owns the ranges in ``sim.behaviour`` and passes them in (the
``bounds`` arguments); ``tests/app/test_vocabulary.py`` checks that the two agree."""


def behaviour_bounds() -> NDArray[np.float64]:
    """``(5, 2)`` the (low, high) of each behaviour in :data:`BEHAVIOUR_RANGES`, for a
    model's ``output_bounds``."""
    out: NDArray[np.float64] = np.array([BEHAVIOUR_RANGES[n] for n in BEHAVIOUR_NAMES])
    return out


def behaviour_prior_sd(bounds: ArrayLike | None = None) -> NDArray[np.float64]:
    """``(d,)`` spread of a preference spread uniformly over its range: ``(high − low) / √12``.

    Args:
        bounds: ``(d, 2)`` low and high of each output, in its unit (the console passes
            its own ranges); :func:`behaviour_bounds` when None.
    """
    arr = behaviour_bounds() if bounds is None else np.asarray(bounds, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
        raise ValueError(f"bounds must be a finite (d, 2) array, got shape {arr.shape}")
    if not np.all(arr[:, 0] < arr[:, 1]):
        raise ValueError("bounds must have low < high in every row")
    out: NDArray[np.float64] = (arr[:, 1] - arr[:, 0]) / np.sqrt(12.0)
    return out


class ModelError(RuntimeError):
    """Base class of the errors a caller of :mod:`models` can act on."""


class NotFittedError(ModelError):
    """Raised when ``predict``, ``update`` or ``save`` is called before ``fit``."""
