"""PLBA's preference model: heteroscedastic multi-output SVGP (paper §III-B, docs/method.md §3).

Use it when the console needs a preference prediction with calibrated
epistemic variance: ``f(x) = W g(x)`` with ``L`` latent SE-ARD GPs (linear
prior mean by default, so it extrapolates like ridge away from its data),
``M`` inducing points and input-dependent diagonal noise
``exp(α_i + β_iᵀ x)``. Training maximises the closed-form ELBO with two Adam
optimisers (noise α, β vs everything else); after every fit or update the
whitened ``q(u)`` is set to its closed-form optimum and predictions come from
a cached :class:`~models._predictor_cache.CachedPredictor`.

Shapes: ``fit(X (n, D), Y (n, d), mask (n, d) | None)``; ``update(X_new (k, D),
Y_new (k, d))``; ``predict(X (m, D))`` gives mean, var_f and var_y ``(m, d)`` in
output units; ``predict_link(X)`` the same in the link space when built with
``output_bounds`` (:mod:`models._link`).

    gp = PreferenceGP(output_scale=sd, output_bounds=bounds)   # (d,), (d, 2)
    gp.fit(X, Y)
    gp.update(x_new, y_new)          # closed-form refresh of q(u), no Adam steps
    mean = gp.predict(X_test).mean

The defaults (``L = d`` latents, linear prior mean, linear + SE kernel, 128 inducing
points grown with new answers, 300 iterations, noise-slope prior sd 0.1, updates
without Adam steps) and the variants measured against them are in
``docs/decisions/preference-gp-defaults.md``.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from models import _link
from models._arrays import Standardiser, appended, as_matrix, check_training
from models._initial import init_modules, linear_columns
from models._latents import JITTER, LatentGPs, elbo, kernel_log_prior, refresh_posterior
from models._predictor_cache import CachedPredictor, build_cache
from models.base import NotFittedError, Prediction
from models.likelihood import HeteroscedasticMixingLikelihood

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

GROW_TOL = 0.05
"""An answer whose prior variance the inducing inputs explain to within this
fraction (for every latent) adds no inducing point in :meth:`PreferenceGP.update`."""


class PreferenceGP:
    """Multi-output SVGP preference model; satisfies :class:`models.base.PreferenceModel`.

    Args:
        num_latents: ``L``; ``None`` means one latent per output (``L = d``).
        num_inducing: ``M`` inducing points (capped at the number of rows).
        seed: seeds inducing-point selection and initialisation.
        iterations: Adam steps in :meth:`fit`.
        lr: learning rate of the kernel / variational / mixing optimiser.
        noise_lr: learning rate of the noise (α, β) optimiser.
        update_steps: warm-started Adam steps per :meth:`update` before the closed-form
            refresh (default 0: the refresh alone, see the module docstring).
        update_batch: old rows sampled per update step (all new rows are always used).
        linear_mean: linear (True) or zero (False) prior mean of the latents.
        heteroscedastic: learn ``β`` (True) or keep the noise constant (False).
        refresh_every: closed-form ``q(u)`` refresh every this many iterations.
        linear_kernel: add a Bayesian linear kernel to each latent's SE kernel.
        noise_prior_sd: prior standard deviation τ of each noise slope ``β_ij``
            (standardised inputs, log-variance units).
        output_scale: ``(d,)`` a priori spread of each output, raw units (for the
            behaviours, :func:`models.base.behaviour_prior_sd`); the outputs are
            standardised by the larger of it and their sample spread, so that a
            first fit on one environment's answers does not conclude that
            preferences hardly vary and then ignore a new environment's answers.
            ``None``: the sample spread alone.
        grow_inducing: the most inducing points :meth:`update` may add beyond those of
            :meth:`fit` (0: never). An answer becomes an inducing input when the
            current ones explain less than ``1 -`` :data:`GROW_TOL` of its prior
            variance, so a new environment gets inducing points of its own.
        output_bounds: ``(d, 2)`` low and high of each output, when the outputs are
            bounded (the behaviours are): the model then learns them through a logit
            link (:mod:`models._link`), predictions stay inside the bounds and
            ``output_scale`` is read as a spread inside them. ``None``: no link.
        offset_columns: the input columns of an offset term in every latent's kernel
            (the scene indicators: a learned per-scene offset,
            :class:`~models.kernels.SEPlusLinearKernel`); empty: none.
        linear_columns: the input columns the linear prior mean and the linear kernel
            see (``None``: all); the others enter through the SE kernel only (the
            places' deviations from their scene's typical values: a within-scene shape
            is then learned from within-scene differences, never from between-scene
            trends).
    """

    min_rows: ClassVar[int] = 2

    def __init__(
        self,
        *,
        num_latents: int | None = None,
        num_inducing: int = 128,
        seed: int = 0,
        iterations: int = 300,
        lr: float = 0.03,
        noise_lr: float = 0.03,
        update_steps: int = 0,
        update_batch: int = 256,
        linear_mean: bool = True,
        heteroscedastic: bool = True,
        refresh_every: int = 50,
        linear_kernel: bool = True,
        noise_prior_sd: float = 0.1,
        grow_inducing: int = 64,
        output_scale: ArrayLike | None = None,
        output_bounds: ArrayLike | None = None,
        offset_columns: Sequence[int] = (),
        linear_columns: Sequence[int] | None = None,
    ) -> None:
        for name, value in (
            ("num_inducing", num_inducing),
            ("iterations", iterations + 1),
            ("update_steps", update_steps + 1),
            ("update_batch", update_batch),
            ("refresh_every", refresh_every),
        ):
            if int(value) < 1:
                raise ValueError(f"{name} must be positive, got {value}")
        scale: list[float] | None = None
        if output_scale is not None:
            arr = np.asarray(output_scale, dtype=np.float64)
            if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr) & (arr > 0)):
                raise ValueError("output_scale must be a 1-D array of positive finite numbers")
            scale = arr.tolist()
        bounds = None if output_bounds is None else _link.check_bounds(output_bounds).tolist()
        if grow_inducing < 0:
            raise ValueError(f"grow_inducing must be non-negative, got {grow_inducing}")
        if num_latents is not None and num_latents < 1:
            raise ValueError(f"num_latents must be positive, got {num_latents}")
        if lr <= 0 or noise_lr <= 0 or noise_prior_sd <= 0:
            raise ValueError("lr, noise_lr and noise_prior_sd must be positive")
        self.config: dict[str, Any] = {
            "num_latents": num_latents,
            "num_inducing": int(num_inducing),
            "seed": int(seed),
            "iterations": int(iterations),
            "lr": float(lr),
            "noise_lr": float(noise_lr),
            "update_steps": int(update_steps),
            "update_batch": int(update_batch),
            "linear_mean": bool(linear_mean),
            "heteroscedastic": bool(heteroscedastic),
            "refresh_every": int(refresh_every),
            "linear_kernel": bool(linear_kernel),
            "noise_prior_sd": float(noise_prior_sd),
            "grow_inducing": int(grow_inducing),
            "output_scale": scale,
            "output_bounds": bounds,
            "offset_columns": [int(c) for c in offset_columns],
            "linear_columns": None if linear_columns is None else [int(c) for c in linear_columns],
        }
        self._bounds: Array | None = None if bounds is None else np.asarray(bounds)
        self._lock = threading.RLock()
        self._cache: CachedPredictor | None = None
        self._std: Standardiser | None = None
        self._latents: LatentGPs | None = None
        self._lik: HeteroscedasticMixingLikelihood | None = None
        self._opts: tuple[torch.optim.Optimizer, torch.optim.Optimizer] | None = None
        self._X: Array = np.zeros((0, 0))
        self._Y: Array = np.zeros((0, 0))
        self._mask: NDArray[np.bool_] = np.zeros((0, 0), dtype=bool)
        self._rng = np.random.default_rng(seed)
        self._n_fit = 0
        self._m_fit = 0

    # ----------------------------------------------------------------- state
    @property
    def num_data(self) -> int:
        """Rows the model has been trained on (fit plus updates)."""
        return int(self._X.shape[0])

    @property
    def num_inducing(self) -> int:
        """Inducing points per latent now (``fit``'s plus any :meth:`update` added)."""
        latents = self._latents
        return 0 if latents is None else int(latents.variational_strategy.inducing_points.shape[1])

    @property
    def is_fitted(self) -> bool:
        return self._cache is not None

    @property
    def num_features(self) -> int:
        return int(self._X.shape[1]) if self.is_fitted else 0

    @property
    def num_outputs(self) -> int:
        return int(self._Y.shape[1]) if self.is_fitted else 0

    @property
    def prior_var(self) -> Array:
        """``(d,)`` prior variance of f per output (raw units squared)."""
        prior = self._require().prior_var
        bounds = self._bounds
        return prior if bounds is None else _link.prior_from_link(prior, bounds)

    def _require(self) -> CachedPredictor:
        cache = self._cache
        if cache is None:
            raise NotFittedError("PreferenceGP is not fitted; call fit(X, Y) first")
        return cache

    # --------------------------------------------------------------- training
    def fit(self, X: ArrayLike, Y: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Train from scratch on ``X (n, D)`` raw features, ``Y (n, d)`` raw outputs.

        ``mask (n, d)``, True where ``Y`` is observed. Raises ``ValueError`` on
        bad input (NaN/inf, shapes, fewer than :attr:`min_rows` rows, all masked).
        """
        Xa, Ya, Ma = check_training(X, Y, mask, min_rows=self.min_rows)
        floor = self.config["output_scale"]
        if floor is not None and len(floor) != Ya.shape[1]:
            raise ValueError(
                f"output_scale has {len(floor)} entries but Y has {Ya.shape[1]} columns"
            )
        Yl = self._to_model_units(Ya, Ma, "Y")
        bounds = self._bounds
        if floor is not None and bounds is not None:
            floor = _link.link_scale(np.asarray(floor), bounds).tolist()
        with self._lock:
            seed = self.config["seed"]
            torch_gen = torch.Generator().manual_seed(seed)
            self._rng = np.random.default_rng(seed)
            std = Standardiser.from_data(
                Xa, Yl, Ma, y_sd_floor=None if floor is None else np.asarray(floor)
            )
            xs, ys = std.x(Xa), np.where(Ma, std.y(Yl), 0.0)
            latents, lik = init_modules(
                xs, ys, Ma, config=self.config, rng=self._rng, gen=torch_gen
            )
            self._std, self._latents, self._lik = std, latents, lik
            self._X, self._Y, self._mask = Xa, Ya, Ma
            self._n_fit = Xa.shape[0]
            self._m_fit = int(latents.variational_strategy.inducing_points.shape[1])
            self._opts = self._make_optimisers()
            self._train(self.config["iterations"], full=True)
            self._finish()

    def update(self, X_new: ArrayLike, Y_new: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Add rows and adapt online: warm-started Adam steps, then a closed-form q(u) refresh.

        ``X_new (k, D)``, ``Y_new (k, d)``, ``mask (k, d)``; the standardisation of
        :meth:`fit` is kept. Raises :class:`NotFittedError` before :meth:`fit`.
        """
        self._require()
        with self._lock:
            n_old = self.num_data
            X, Y, M = appended((self._X, self._Y, self._mask), X_new, Y_new, mask)
            self._to_model_units(Y[n_old:], M[n_old:], "Y_new")  # bounds checked first
            self._X, self._Y, self._mask = X, Y, M
            if self._grow_inducing(n_old) and self.config["update_steps"] > 0:
                # the new inducing values start at the prior: set q(u) before Adam
                assert self._latents is not None and self._lik is not None
                refresh_posterior(self._latents, self._lik, *self._tensors())
            self._train(self.config["update_steps"], full=False, n_old=n_old)
            self._finish()

    @torch.no_grad()  # type: ignore[misc]
    def _grow_inducing(self, n_old: int) -> bool:
        """Add rows ``n_old:`` as inducing inputs where the current ones do not cover them.

        Rebuilds the latents with the larger inducing set (hyperparameters kept;
        ``q(u)`` is set in closed form afterwards) and returns whether it grew.
        Adam's moment estimates start afresh when it does.
        """
        assert self._latents is not None and self._std is not None
        old = self._latents
        kern = old.covar_module
        z = old.variational_strategy.inducing_points.detach().to(torch.float64)
        limit = self._m_fit + self.config["grow_inducing"]
        new_x = torch.from_numpy(self._std.x(self._X[n_old:]))
        grown = False
        for x in new_x:
            if z.shape[1] >= limit:
                break
            point = x.expand(z.shape[0], 1, -1)
            k_mm = kern(z).to_dense()
            eye = torch.eye(k_mm.shape[-1], dtype=k_mm.dtype)
            chol = torch.linalg.cholesky(k_mm + JITTER * eye)
            v = torch.linalg.solve_triangular(chol, kern(z, point).to_dense(), upper=False)
            prior = kern(point, point, diag=True)  # (L, 1)
            explained = (v**2).sum(-2)  # (L, 1)
            if bool(torch.all(prior - explained <= GROW_TOL * prior)):
                continue
            z = torch.cat([z, point], dim=1)
            grown = True
        if grown:
            latents = self._latents_at(z)
            latents.mean_module.load_state_dict(old.mean_module.state_dict())
            latents.covar_module.load_state_dict(old.covar_module.state_dict())
            self._latents = latents
            self._opts = self._make_optimisers()
        return grown

    def _latents_at(self, z: torch.Tensor) -> LatentGPs:
        """Fresh float64 latents of this configuration on inducing inputs ``z (L, M, D)``."""
        latents = LatentGPs(
            z.clone(),
            linear_mean=self.config["linear_mean"],
            linear_kernel=self.config["linear_kernel"],
            offset_columns=tuple(self.config.get("offset_columns") or ()),
            linear_columns=linear_columns(self.config),
        )
        latents.double()
        return latents

    def _to_model_units(self, Y: Array, mask: NDArray[np.bool_], name: str) -> Array:
        """``Y`` through the logit link when the outputs are bounded (else unchanged)."""
        bounds = self._bounds
        return Y if bounds is None else _link.to_link(Y, mask, bounds, name)

    def snapshot(self) -> tuple[Array, Array, NDArray[np.bool_]]:
        """Copies of the training rows ``X (n, D)``, ``Y (n, d)``, ``mask (n, d)``."""
        self._require()
        with self._lock:
            return self._X.copy(), self._Y.copy(), self._mask.copy()

    def _tensors(
        self, idx: NDArray[np.int64] | None = None, dtype: torch.dtype = torch.float64
    ) -> tuple[torch.Tensor, ...]:
        assert self._std is not None
        X, Y, M = self._X, self._Y, self._mask
        if idx is not None:
            X, Y, M = X[idx], Y[idx], M[idx]
        xs = torch.from_numpy(self._std.x(X)).to(dtype)
        ys = torch.from_numpy(np.where(M, self._std.y(self._to_model_units(Y, M, "Y")), 0.0))
        ys = ys.to(dtype)
        return xs, ys, torch.from_numpy(M)

    def _make_optimisers(self) -> tuple[torch.optim.Optimizer, torch.optim.Optimizer]:
        assert self._latents is not None and self._lik is not None
        noise = self._lik.noise_parameters()
        noise_ids = {id(p) for p in noise}
        rest = [p for p in self._lik.parameters() if id(p) not in noise_ids and p.requires_grad]
        rest += list(self._latents.parameters())
        return (
            torch.optim.Adam(rest, lr=self.config["lr"]),
            torch.optim.Adam(noise, lr=self.config["noise_lr"]),
        )

    def _train(self, steps: int, *, full: bool, n_old: int = 0) -> None:
        assert self._latents is not None and self._lik is not None and self._opts is not None
        latents, lik = self._latents, self._lik
        # Adam runs in float32 (twice as fast here); the closed-form q(u), the
        # cache and every check run in float64 after training.
        lik.set_noise_bounds(None)
        latents.float().train()
        lik.float().train()
        n = self.num_data
        xs, ys, ms = self._tensors(dtype=torch.float32)
        weights: torch.Tensor | None = None
        every = self.config["refresh_every"]
        if full:
            refresh_posterior(latents, lik, xs, ys, ms)
        for it in range(steps):
            if not full:
                xs, ys, ms, weights = self._update_batch(n_old)
            for opt in self._opts:
                opt.zero_grad(set_to_none=True)
            # A Gaussian prior N(0, τ²) on β (MAP): with few rows and many
            # features an unpenalised β overfits the noise and then calls a new
            # environment so noisy that its answers are ignored.
            log_prior = -0.5 * (lik.noise_beta**2).sum() / self.config["noise_prior_sd"] ** 2
            log_prior = log_prior + kernel_log_prior(latents)
            loss = -(elbo(latents, lik, xs, ys, ms, weights) + log_prior) / n
            loss.backward()  # type: ignore[no-untyped-call]
            for opt in self._opts:
                opt.step()
            if full and (it + 1) % every == 0:
                refresh_posterior(latents, lik, xs, ys, ms)
            if full and it % 100 == 0:
                log.debug("fit iteration %d: loss %.4f", it, float(loss.detach()))
        latents.double()
        lik.double()

    def _update_batch(self, n_old: int) -> tuple[torch.Tensor, ...]:
        """New rows at weight 1 plus a random subset of old rows, reweighted to stand for all."""
        n = self.num_data
        k = min(self.config["update_batch"], n_old)
        old = self._rng.choice(n_old, size=k, replace=False) if k else np.zeros(0, dtype=np.int64)
        idx = np.concatenate([old, np.arange(n_old, n)]).astype(np.int64)
        w = np.concatenate([np.full(k, n_old / max(k, 1)), np.ones(n - n_old)])
        xs, ys, ms = self._tensors(idx, dtype=torch.float32)
        return xs, ys, ms, torch.from_numpy(w).float()

    def _finish(self) -> None:
        """Closed-form q(u) on all data, then swap in a new cached predictor."""
        assert self._latents is not None and self._lik is not None and self._std is not None
        xs, ys, ms = self._tensors()
        self._lik.set_noise_bounds(xs[: self._n_fit])
        refresh_posterior(self._latents, self._lik, xs, ys, ms)
        cache = build_cache(self._latents, self._lik, self._std, self._train_sq())
        probe_mean, probe_var, _ = cache.predict(self._X[:1])
        if not (np.all(np.isfinite(probe_mean)) and np.all(np.isfinite(probe_var))):
            raise FloatingPointError("PreferenceGP training diverged (non-finite prediction)")
        self._cache = cache  # atomic swap: readers see the old or the new predictor

    def _train_sq(self) -> float:
        assert self._std is not None
        xs = self._std.x(self._X[: max(self._n_fit, 1)])
        return float(np.mean(np.einsum("nd,nd->n", xs, xs)))

    # -------------------------------------------------------------- prediction
    def predict_link(self, X: ArrayLike) -> tuple[Array, Array, Array]:
        """Mean, var_f, var_y ``(n, d)`` in the model's own units (the link space when
        ``output_bounds`` is set, else raw units) at raw features ``X (n, D)``."""
        cache = self._require()
        return cache.predict(as_matrix(X, "X", cols=cache.x_mean.shape[0]))

    def predict(self, X: ArrayLike) -> Prediction:
        """Mean, var_f, var_y ``(n, d)`` in raw output units at raw features ``X (n, D)``."""
        mean, var_f, var_y = self.predict_link(X)
        bounds = self._bounds
        if bounds is not None:
            mean, var_f, var_y = _link.from_link(mean, var_f, var_y, bounds)
        return Prediction(mean=mean, var_f=var_f, var_y=var_y)

    def predict_noise(self, X: ArrayLike) -> Array:
        """``(n, d)`` learned noise variance at ``X (n, D)``, raw units squared."""
        pred = self.predict(X)
        return pred.var_y - pred.var_f

    @torch.no_grad()  # type: ignore[misc]
    def predict_gpytorch(self, X: ArrayLike) -> Prediction:
        """The same prediction through GPyTorch's predictive machinery (slow; for checks)."""
        self._require()
        assert self._latents is not None and self._lik is not None and self._std is not None
        Xa = as_matrix(X, "X", cols=self.num_features)
        xs = torch.from_numpy(self._std.x(Xa))
        with self._lock:
            self._latents.eval()
            dist = self._latents(xs)
            f_mean, f_var = self._lik.mix(dist.mean, dist.variance)
            noise = torch.exp(self._lik.log_noise(xs))
            self._latents.train()
        sd = self._std.y_sd
        mean = f_mean.numpy() * sd + self._std.y_mean
        var_f = f_var.numpy() * sd**2
        var_y = var_f + noise.numpy() * sd**2
        bounds = self._bounds
        if bounds is not None:
            mean, var_f, var_y = _link.from_link(mean, var_f, var_y, bounds)
        return Prediction(mean=mean, var_f=var_f, var_y=var_y)

    @torch.no_grad()  # type: ignore[misc]
    def elbo(self) -> float:
        """The ELBO on all training data, in standardised output units (nats)."""
        self._require()
        assert self._latents is not None and self._lik is not None
        xs, ys, ms = self._tensors()
        self._latents.train()
        return float(elbo(self._latents, self._lik, xs, ys, ms))

    # ------------------------------------------------------------- persistence
    def save(self, path: Path | str) -> None:
        """Write parameters, data and configuration to ``path`` (a torch file)."""
        self._require()
        assert self._latents is not None and self._lik is not None and self._std is not None
        with self._lock:
            state = {
                "config": json.dumps(self.config),
                "std": json.dumps(self._std.to_dict()),
                "latents": self._latents.state_dict(),
                "lik": self._lik.state_dict(),
                "X": torch.from_numpy(self._X),
                "Y": torch.from_numpy(self._Y),
                "mask": torch.from_numpy(self._mask),
                "n_fit": self._n_fit,
                "m_fit": self._m_fit,
            }
            torch.save(state, Path(path))

    @classmethod
    def load(cls, path: Path | str) -> PreferenceGP:
        """Read a model written by :meth:`save`; predictions are identical."""
        state = torch.load(Path(path), weights_only=True)
        model = cls(**json.loads(state["config"]))
        model._std = Standardiser.from_dict(json.loads(state["std"]))
        model._X = state["X"].numpy().copy()
        model._Y = state["Y"].numpy().copy()
        model._mask = state["mask"].numpy().copy()
        model._n_fit = int(state["n_fit"])
        z = state["latents"]["variational_strategy.inducing_points"]
        model._m_fit = int(state.get("m_fit", z.shape[1]))
        model._latents = model._latents_at(z)
        latents = dict(state["latents"])
        # written before the kernel had an offset term (off in their configuration)
        latents.setdefault("covar_module.raw_offset_var", torch.zeros(z.shape[0]))
        model._latents.load_state_dict(latents)
        d, num_latents = state["lik"]["mixing"].shape
        model._lik = HeteroscedasticMixingLikelihood(
            num_outputs=d,
            num_latents=num_latents,
            num_features=model._X.shape[1],
            heteroscedastic=model.config["heteroscedastic"],
        )
        model._lik.load_state_dict(state["lik"])
        model._opts = model._make_optimisers()
        model._cache = build_cache(model._latents, model._lik, model._std, model._train_sq())
        return model
