"""The SVGP against an exact GP (Titsias 2009 / Hensman 2013 sanity checks).

With inducing points at the data and the hyperparameters fixed, the optimal
whitened q(u) makes the sparse posterior equal to the exact GP posterior and
the ELBO equal to the exact log marginal likelihood; anywhere else the ELBO is
a strict lower bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from models._arrays import Standardiser
from models._latents import LatentGPs, elbo, refresh_posterior
from models._predictor_cache import build_cache
from models.likelihood import HeteroscedasticMixingLikelihood

pytestmark = pytest.mark.fast

LENGTHSCALE, OUTPUTSCALE, NOISE = 0.7, 1.3, 0.05


def _setup(n: int = 25, num_inducing: int | None = None, seed: int = 0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    x = np.linspace(-2.0, 2.0, n)[:, None]  # evenly spaced: K is well conditioned
    y = np.sin(2 * x) + math.sqrt(NOISE) * rng.standard_normal((n, 1))
    z = x if num_inducing is None else x[rng.choice(n, num_inducing, replace=False)]
    latents = LatentGPs(torch.from_numpy(z).unsqueeze(0), linear_mean=False).double()
    latents.covar_module.lengthscale = torch.tensor([[[LENGTHSCALE]]]).double()
    latents.covar_module.outputscale = torch.tensor([OUTPUTSCALE]).double()
    lik = HeteroscedasticMixingLikelihood(
        num_outputs=1, num_latents=1, num_features=1, heteroscedastic=False
    )
    with torch.no_grad():
        lik.mixing.fill_(1.0)
        lik.noise_alpha.fill_(math.log(NOISE))
    tensors = (torch.from_numpy(x), torch.from_numpy(y), torch.ones(n, 1, dtype=torch.bool))
    return x, y, latents, lik, tensors


def _k(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return OUTPUTSCALE * np.exp(-0.5 * (a - b.T) ** 2 / LENGTHSCALE**2)


def _exact(x: np.ndarray, y: np.ndarray, xq: np.ndarray) -> tuple[np.ndarray, ...]:
    K = _k(x, x) + NOISE * np.eye(len(x))
    L = np.linalg.cholesky(K)
    alpha = np.linalg.solve(L.T, np.linalg.solve(L, y[:, 0]))
    ks = _k(x, xq)
    v = np.linalg.solve(L, ks)
    mean = ks.T @ alpha
    var = OUTPUTSCALE - (v**2).sum(0)
    lml = -0.5 * y[:, 0] @ alpha - np.log(np.diag(L)).sum() - 0.5 * len(x) * math.log(2 * math.pi)
    return mean, var, np.array(lml)


def _identity_std() -> Standardiser:
    return Standardiser(np.zeros(1), np.ones(1), np.zeros(1), np.ones(1))


def test_optimal_q_with_inducing_at_data_matches_exact_gp() -> None:
    x, y, latents, lik, (xs, ys, ms) = _setup(n=12)  # well conditioned: jitter is negligible
    refresh_posterior(latents, lik, xs, ys, ms)
    xq = np.linspace(-3, 3, 40)[:, None]
    mean, var, lml = _exact(x, y, xq)
    cache = build_cache(latents, lik, _identity_std())
    got_mean, got_var, _ = cache.predict(xq)
    np.testing.assert_allclose(got_mean[:, 0], mean, atol=1e-4)
    np.testing.assert_allclose(got_var[:, 0], var, atol=1e-4)
    with torch.no_grad():
        bound = float(elbo(latents, lik, xs, ys, ms))
    assert bound <= float(lml) + 1e-6
    assert bound >= float(lml) - 1e-3  # the bound is tight when Z = X


def test_elbo_is_below_exact_marginal_likelihood() -> None:
    x, y, latents, lik, (xs, ys, ms) = _setup(num_inducing=6)
    _, _, lml = _exact(x, y, x[:1])
    refresh_posterior(latents, lik, xs, ys, ms)
    with torch.no_grad():
        tight = float(elbo(latents, lik, xs, ys, ms))
        dist = latents.variational_strategy._variational_distribution
        dist.variational_mean.add_(0.3)
        loose = float(elbo(latents, lik, xs, ys, ms))
    assert loose < tight < float(lml)


@pytest.mark.slow
def test_closed_form_refresh_is_a_maximum_of_the_elbo() -> None:
    """Adam on q(u) alone cannot improve on the refreshed q (multi-latent, mixed, masked)."""
    rng = np.random.default_rng(1)
    n, num_latents = 60, 3
    x = rng.uniform(-2, 2, size=(n, 2))
    y = np.stack([np.sin(x[:, 0]), np.cos(x[:, 1]), x[:, 0] * x[:, 1]], 1)
    y = y + 0.1 * rng.standard_normal(y.shape)
    mask = rng.uniform(size=y.shape) > 0.2
    z = np.stack([x[rng.choice(n, 15, replace=False)] for _ in range(num_latents)])
    latents = LatentGPs(torch.from_numpy(z), linear_mean=True).double()
    lik = HeteroscedasticMixingLikelihood(num_outputs=3, num_latents=num_latents, num_features=2)
    with torch.no_grad():
        mixing = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
        lik.mixing.copy_(torch.from_numpy(mixing))
        lik.noise_alpha.fill_(math.log(0.02))
        lik.noise_beta.copy_(torch.tensor([[0.5, 0.0], [0.0, -0.3], [0.2, 0.2]]).double())
    xs, ys, ms = torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(mask)
    refresh_posterior(latents, lik, xs, ys, ms)
    with torch.no_grad():
        best = float(elbo(latents, lik, xs, ys, ms))
    q_params = list(latents.variational_strategy._variational_distribution.parameters())
    opt = torch.optim.Adam(q_params, lr=1e-3)
    for _ in range(60):
        opt.zero_grad()
        loss = -elbo(latents, lik, xs, ys, ms)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
    with torch.no_grad():
        after = float(elbo(latents, lik, xs, ys, ms))
    assert after <= best + 1e-6 * abs(best)
