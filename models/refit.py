"""Validated background refits of :class:`~models.PreferenceGP` (DESIGN §2.3)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models.base import Prediction
from models.gp import PreferenceGP


def refit(
    model: PreferenceGP, *, holdout_fraction: float = 0.2, seed: int | None = None
) -> PreferenceGP | None:
    """A full refit of ``model``: a new model, or None if it is invalid or worse.

    A fresh model with the same configuration is trained on all rows but a
    random ``holdout_fraction``; it is kept only if its predictions are finite
    and its NLPD on the held-out rows is no worse than ``model``'s (which has
    seen them, so the test is conservative). The held-out rows are then added
    by :meth:`PreferenceGP.update`, so the result has all the data. ``model``
    is not changed; swapping it for the result is the caller's decision.
    """
    if not 0.0 < holdout_fraction < 1.0:
        raise ValueError(f"holdout_fraction must be in (0, 1), got {holdout_fraction!r}")
    X, Y, M = model.snapshot()
    rng = np.random.default_rng(model.config["seed"] if seed is None else seed)
    order = rng.permutation(X.shape[0])
    n_hold = round(holdout_fraction * X.shape[0])
    hold, train = order[:n_hold], order[n_hold:]
    if n_hold == 0 or train.size < model.min_rows or not M[train].any(axis=0).all():
        return None
    candidate = PreferenceGP(**{**model.config, "seed": int(rng.integers(2**31))})
    candidate.fit(X[train], Y[train], M[train])
    new, old = candidate.predict(X[hold]), model.predict(X[hold])
    if not all(np.all(np.isfinite(a)) for a in (new.mean, new.var_f, new.var_y)):
        return None
    if _masked_nlpd(new, Y[hold], M[hold]) > _masked_nlpd(old, Y[hold], M[hold]):
        return None
    candidate.update(X[hold], Y[hold], M[hold])
    return candidate


def _masked_nlpd(pred: Prediction, Y: NDArray[np.float64], mask: NDArray[np.bool_]) -> float:
    """Mean Gaussian negative log predictive density over observed entries."""
    nlpd = 0.5 * np.log(2 * np.pi * pred.var_y) + (Y - pred.mean) ** 2 / (2 * pred.var_y)
    return float(nlpd[mask].mean())
