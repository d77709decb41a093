"""Initial parameters of :class:`~models.PreferenceGP` (standardised units)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from models._latents import LatentGPs
from models.likelihood import HeteroscedasticMixingLikelihood

Array = NDArray[np.float64]

INIT_LENGTHSCALE_PER_SQRT_D = 1.0
"""Initial SE lengthscale on standardised inputs, times sqrt(D) (the typical
distance between two standardised points), before ARD learns per-feature ones
(twice that was tried: docs/decisions/preference-gp-defaults.md)."""


def linear_columns(config: dict[str, Any]) -> tuple[int, ...] | None:
    """The configuration's linear columns (``None``: all inputs)."""
    columns = config.get("linear_columns")
    return None if columns is None else tuple(int(c) for c in columns)


def init_modules(
    xs: Array,
    ys: Array,
    mask: NDArray[np.bool_],
    *,
    config: dict[str, Any],
    rng: np.random.Generator,
    gen: torch.Generator,
) -> tuple[LatentGPs, HeteroscedasticMixingLikelihood]:
    """Latents and likelihood for standardised ``xs (n, D)``, ``ys (n, d)``, ``mask (n, d)``.

    Inducing inputs: a random subset of the rows per latent. ``W ≈ I`` (plus
    noise); the linear prior mean starts at the ridge solution mapped through
    ``W⁺``; the noise ``α`` at half the ridge residual variance, ``β = 0``.
    """
    n, num_features = xs.shape
    d = ys.shape[1]
    num_latents = config["num_latents"] or d
    m = min(config["num_inducing"], n)
    z = np.stack([xs[rng.choice(n, size=m, replace=False)] for _ in range(num_latents)])
    latents = LatentGPs(
        torch.from_numpy(z),
        linear_mean=config["linear_mean"],
        linear_kernel=config["linear_kernel"],
        offset_columns=tuple(config.get("offset_columns") or ()),
        linear_columns=linear_columns(config),
    ).double()
    lik = HeteroscedasticMixingLikelihood(
        num_outputs=d,
        num_latents=num_latents,
        num_features=num_features,
        heteroscedastic=config["heteroscedastic"],
    )
    with torch.no_grad():
        eye = torch.eye(d, num_latents, dtype=torch.float64)
        lik.mixing.copy_(eye + 0.1 * torch.randn(d, num_latents, generator=gen).double())
        kern = latents.covar_module
        kern.lengthscale = torch.full(
            (num_latents, 1, num_features),
            INIT_LENGTHSCALE_PER_SQRT_D * float(np.sqrt(num_features)),
            dtype=torch.float64,
        )
        kern.outputscale = torch.full((num_latents,), 0.5, dtype=torch.float64)
        kern.variance = torch.full(
            (num_latents,), 0.1 / len(kern.linear_columns), dtype=torch.float64
        )
        if kern.offset:
            kern.offset_var = torch.full(
                (num_latents,), 0.5 / len(kern.offset_columns), dtype=torch.float64
            )
        coef = ridge(xs, ys, mask)  # (D + 1, d)
        resid = np.where(mask, ys - np.c_[xs, np.ones(n)] @ coef, 0.0)
        resid_var = (resid**2).sum(0) / np.maximum(mask.sum(0), 1)
        lik.noise_alpha.copy_(torch.from_numpy(np.log(np.clip(resid_var, 1e-3, 1.0) / 2)))
        if config["linear_mean"]:
            pinv = torch.linalg.pinv(lik.mixing)  # (L, d)
            latent_coef = pinv @ torch.from_numpy(coef).T  # (L, D + 1)
            latents.mean_module.weights.copy_(latent_coef[:, :num_features].unsqueeze(-1))
            latents.mean_module.bias.copy_(latent_coef[:, num_features:])
    return latents, lik


def ridge(xs: Array, ys: Array, mask: NDArray[np.bool_], alpha: float = 1.0) -> Array:
    """``(D + 1, d)`` ridge coefficients (last row: intercept), one output at a time."""
    n, num_features = xs.shape
    design = np.c_[xs, np.ones(n)]
    reg = alpha * np.eye(num_features + 1)
    reg[-1, -1] = 1e-8
    coef = np.zeros((num_features + 1, ys.shape[1]))
    for i in range(ys.shape[1]):
        rows = mask[:, i]
        a = design[rows]
        coef[:, i] = np.linalg.solve(a.T @ a + reg, a.T @ ys[rows, i])
    return coef
