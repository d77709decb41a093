"""Naive baselines for :mod:`models.research.evaluate`: what a model has to beat to be worth having.

Both follow the :class:`~models.base.PreferenceModel` interface as the
evaluation protocol (:func:`models.research.experiments.adaptation_curve`) uses it:
``fit`` gets the participant's answers in the *source* scenes, every row given to
``update`` is an answer in the new (target) scene, and ``predict`` answers for
places in that new scene. Neither reads the features.

* :class:`PopulationPrior` predicts the mean of the ``fit`` answers, i.e. of the
  other scenes' answers (every source scene has as many answers in the
  protocol, so they weigh the same): what one would say knowing nothing of the
  new scene. It never looks at the target scene, not even through ``update``.
* :class:`SceneMean` predicts the mean of the answers given to ``update`` so far
  (the first ``k`` answers of the new scene), and the population prior before
  the first one.

The means are taken in raw units (the loss is measured there; the mean is its
least-squares constant). ``var_f`` is the variance of that mean (the sample
variance of the source answers over the number of answers averaged), ``var_y``
adds the sample variance.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._arrays import appended, as_matrix, check_training
from models.base import NotFittedError, Prediction

Array = NDArray[np.float64]


def _masked_mean(Y: Array, mask: NDArray[np.bool_], fallback: Array) -> tuple[Array, Array]:
    """``(d,)`` column means of the observed entries (``fallback`` where none) and counts."""
    count = mask.sum(axis=0).astype(np.float64)
    total = np.where(mask, Y, 0.0).sum(axis=0)
    mean: Array = np.where(count > 0, total / np.maximum(count, 1.0), fallback)
    return mean, count


class PopulationPrior:
    """The mean of the source scenes' answers, whatever the new scene's answers say.

    Args:
        seed: unused (kept for a uniform constructor).
    """

    min_rows: ClassVar[int] = 1

    def __init__(self, *, seed: int = 0) -> None:
        self.seed = seed
        self._X: Array = np.zeros((0, 0))
        self._Y: Array = np.zeros((0, 0))
        self._mask: NDArray[np.bool_] = np.zeros((0, 0), dtype=bool)
        self._n_fit = 0
        self._prior: Array | None = None
        self._var: Array = np.zeros(0)
        self._count: Array = np.zeros(0)

    @property
    def num_data(self) -> int:
        return int(self._X.shape[0])

    @property
    def prior_var(self) -> Array:
        """``(d,)`` sample variance of the source answers, raw units squared."""
        self._require()
        return self._var

    def _require(self) -> Array:
        if self._prior is None:
            raise NotFittedError(f"{type(self).__name__} is not fitted; call fit(X, Y) first")
        return self._prior

    def fit(self, X: ArrayLike, Y: ArrayLike, mask: ArrayLike | None = None) -> None:
        """The other scenes' answers ``Y (n, d)`` at ``X (n, D)``; ``mask (n, d)``."""
        Xa, Ya, Ma = check_training(X, Y, mask, min_rows=self.min_rows)
        self._X, self._Y, self._mask, self._n_fit = Xa, Ya, Ma, Xa.shape[0]
        self._prior, self._count = _masked_mean(Ya, Ma, np.zeros(Ya.shape[1]))
        dev = np.where(Ma, Ya - self._prior, 0.0)
        self._var = (dev**2).sum(axis=0) / np.maximum(self._count - 1.0, 1.0)

    def update(self, X_new: ArrayLike, Y_new: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Answers in the new scene: kept (and saved) but, for this baseline, not used."""
        self._require()
        self._X, self._Y, self._mask = appended((self._X, self._Y, self._mask), X_new, Y_new, mask)

    def _mean_and_count(self) -> tuple[Array, Array]:
        return self._require(), self._count

    def predict(self, X: ArrayLike) -> Prediction:
        """Mean, var_f, var_y ``(n, d)`` in raw units at ``X (n, D)`` (the same for every row)."""
        self._require()
        n = as_matrix(X, "X", cols=self._X.shape[1]).shape[0]
        mean, count = self._mean_and_count()
        var_f = self._var / np.maximum(count, 1.0)
        return Prediction(
            mean=np.tile(mean, (n, 1)),
            var_f=np.tile(var_f, (n, 1)),
            var_y=np.tile(var_f + self._var, (n, 1)),
        )

    def save(self, path: Path | str) -> None:
        """Write the rows and how many of them came from ``fit`` as ``.npz``."""
        self._require()
        meta = json.dumps({"seed": self.seed, "n_fit": self._n_fit})
        with Path(path).open("wb") as fh:
            np.savez(fh, X=self._X, Y=self._Y, mask=self._mask, meta=meta)

    @classmethod
    def load(cls, path: Path | str) -> PopulationPrior:
        with np.load(Path(path)) as data:
            meta = json.loads(str(data["meta"]))
            X, Y, mask = data["X"], data["Y"], data["mask"]
        model = cls(seed=meta["seed"])
        n_fit = int(meta["n_fit"])
        model.fit(X[:n_fit], Y[:n_fit], mask[:n_fit])
        if X.shape[0] > n_fit:
            model.update(X[n_fit:], Y[n_fit:], mask[n_fit:])
        return model


class SceneMean(PopulationPrior):
    """The mean of the new scene's answers so far; the population prior before any."""

    def _mean_and_count(self) -> tuple[Array, Array]:
        prior = self._require()
        new = slice(self._n_fit, None)
        mean, count = _masked_mean(self._Y[new], self._mask[new], prior)
        return mean, np.where(count > 0, count, self._count)
