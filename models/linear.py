"""Ridge-regression baseline (the paper's "linear regression", §IV).

Bayesian reading of ridge: weights ``w_i ~ N(0, σ_i²/α I)`` on standardised
features plus an unpenalised intercept, so ``var_f = σ_i² xᵀ (AᵀA + αI)⁻¹ x``
and ``var_y = var_f + σ_i²``. Updates refit in closed form on all rows.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models import _link
from models._arrays import Standardiser, appended, as_matrix, check_training
from models.base import NotFittedError, Prediction

Array = NDArray[np.float64]


class LinearPreference:
    """Per-output ridge regression with the :class:`~models.base.PreferenceModel` interface.

    Args:
        alpha: ridge penalty on standardised features.
        seed: unused (kept for a uniform constructor).
        num_latents, num_inducing: accepted and ignored, for a uniform constructor.
        output_bounds: ``(d, 2)`` low and high of each output: regress through the
            logit link of :mod:`models._link` (as :class:`~models.PreferenceGP` can).
    """

    min_rows: ClassVar[int] = 2

    def __init__(
        self,
        *,
        alpha: float = 1.0,
        seed: int = 0,
        num_latents: int | None = None,
        num_inducing: int | None = None,
        output_bounds: ArrayLike | None = None,
    ) -> None:
        if not alpha > 0:
            raise ValueError(f"alpha must be positive, got {alpha!r}")
        self._bounds = None if output_bounds is None else _link.check_bounds(output_bounds)
        self.alpha = float(alpha)
        self.seed = seed
        self._std: Standardiser | None = None
        self._X: Array = np.zeros((0, 0))
        self._Y: Array = np.zeros((0, 0))
        self._mask: NDArray[np.bool_] = np.zeros((0, 0), dtype=bool)
        self._coef: Array = np.zeros((0, 0))
        self._cov: Array = np.zeros((0, 0, 0))
        self._noise: Array = np.zeros(0)

    @property
    def num_data(self) -> int:
        return int(self._X.shape[0])

    @property
    def prior_var(self) -> Array:
        """``(d,)`` prior variance of f: ``σ²/α · D`` on unit-variance features, raw units."""
        std = self._require()
        num_features = self._X.shape[1]
        out: Array = self._noise / self.alpha * num_features * std.y_sd**2
        return out if self._bounds is None else _link.prior_from_link(out, self._bounds)

    def _model_units(self, Y: Array, mask: NDArray[np.bool_], name: str) -> Array:
        return Y if self._bounds is None else _link.to_link(Y, mask, self._bounds, name)

    def _require(self) -> Standardiser:
        if self._std is None:
            raise NotFittedError("LinearPreference is not fitted; call fit(X, Y) first")
        return self._std

    def fit(self, X: ArrayLike, Y: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Fit on ``X (n, D)``, ``Y (n, d)``, ``mask (n, d)`` (True where observed)."""
        Xa, Ya, Ma = check_training(X, Y, mask, min_rows=self.min_rows)
        self._std = Standardiser.from_data(Xa, self._model_units(Ya, Ma, "Y"), Ma)
        self._X, self._Y, self._mask = Xa, Ya, Ma
        self._solve()

    def update(self, X_new: ArrayLike, Y_new: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Append ``X_new (k, D)``, ``Y_new (k, d)`` and refit (closed form)."""
        self._require()
        n_old = self.num_data
        X, Y, M = appended((self._X, self._Y, self._mask), X_new, Y_new, mask)
        self._model_units(Y[n_old:], M[n_old:], "Y_new")  # bounds checked before appending
        self._X, self._Y, self._mask = X, Y, M
        self._solve()

    def _solve(self) -> None:
        std = self._require()
        xs = std.x(self._X)
        ys = np.where(self._mask, std.y(self._model_units(self._Y, self._mask, "Y")), 0.0)
        n, num_features = xs.shape
        design = np.c_[xs, np.ones(n)]
        reg = self.alpha * np.eye(num_features + 1)
        reg[-1, -1] = 1e-6
        d = ys.shape[1]
        coef = np.zeros((num_features + 1, d))
        cov = np.zeros((d, num_features + 1, num_features + 1))
        noise = np.ones(d)
        for i in range(d):
            rows = self._mask[:, i]
            a = design[rows]
            inv = np.linalg.inv(a.T @ a + reg)
            coef[:, i] = inv @ a.T @ ys[rows, i]
            resid = ys[rows, i] - a @ coef[:, i]
            dof = max(int(rows.sum()) - 1, 1)
            noise[i] = max(float(resid @ resid) / dof, 1e-6)
            cov[i] = inv
        self._coef, self._cov, self._noise = coef, cov, noise

    def predict(self, X: ArrayLike) -> Prediction:
        """Mean, var_f, var_y ``(n, d)`` in raw units at ``X (n, D)``."""
        mean, var_f, var_y = self.predict_link(X)
        if self._bounds is not None:
            mean, var_f, var_y = _link.from_link(mean, var_f, var_y, self._bounds)
        return Prediction(mean=mean, var_f=var_f, var_y=var_y)

    def predict_link(self, X: ArrayLike) -> tuple[Array, Array, Array]:
        """Mean, var_f, var_y ``(n, d)`` in the model's own units (the link space when
        ``output_bounds`` is set) at ``X (n, D)``."""
        std = self._require()
        Xa = as_matrix(X, "X", cols=self._X.shape[1])
        design = np.c_[std.x(Xa), np.ones(Xa.shape[0])]
        mean = design @ self._coef * std.y_sd + std.y_mean
        quad = np.einsum("nj,ijk,nk->ni", design, self._cov, design)
        var_f = quad * self._noise * std.y_sd**2
        var_y = var_f + self._noise * std.y_sd**2
        return mean, var_f, var_y

    def save(self, path: Path | str) -> None:
        """Write the data and penalty as ``.npz`` (the fit is closed form)."""
        self._require()
        with Path(path).open("wb") as fh:
            np.savez(fh, X=self._X, Y=self._Y, mask=self._mask, meta=json.dumps(self._meta()))

    def _meta(self) -> dict[str, object]:
        std = self._require()
        bounds = None if self._bounds is None else self._bounds.tolist()
        return {"alpha": self.alpha, "seed": self.seed, "std": std.to_dict(), "bounds": bounds}

    @classmethod
    def load(cls, path: Path | str) -> LinearPreference:
        with np.load(Path(path)) as data:
            meta = json.loads(str(data["meta"]))
            model = cls(alpha=meta["alpha"], seed=meta["seed"], output_bounds=meta.get("bounds"))
            X, Y, mask = data["X"], data["Y"], data["mask"]
        model._std = Standardiser.from_dict(meta["std"])
        model._X, model._Y, model._mask = X, Y, mask
        model._solve()
        return model
