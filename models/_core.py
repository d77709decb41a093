"""The torch/GPyTorch core of :class:`models.PreferenceGP`.

``L`` independent latent SVGPs (a batch ``VariationalStrategy``, whitened,
SE-ARD kernels, optional linear prior mean), the mixing likelihood, the ELBO
(Hensman et al. 2013) and a closed-form refresh of the whitened ``q(u)``.
All tensors are float64 and live in standardised units.
"""

from __future__ import annotations

import gpytorch
import torch
from torch import Tensor

from models.likelihood import HeteroscedasticMixingLikelihood

JITTER = 1e-6
"""Diagonal jitter of ``K_mm`` and ``k_xx``, the same value GPyTorch is given."""


class LatentGPs(gpytorch.models.ApproximateGP):  # type: ignore[misc]
    """``L`` independent GPs ``g_l`` with ``M`` inducing points each.

    Args:
        inducing: ``(L, M, D)`` initial inducing inputs (standardised).
        linear_mean: use a linear prior mean ``a_lᵀ x + b_l`` instead of zero.
    """

    def __init__(self, inducing: Tensor, *, linear_mean: bool) -> None:
        num_latents, num_inducing, num_features = inducing.shape
        batch = torch.Size([num_latents])
        dist = gpytorch.variational.CholeskyVariationalDistribution(num_inducing, batch_shape=batch)
        strategy = gpytorch.variational.VariationalStrategy(
            self, inducing, dist, learn_inducing_locations=True, jitter_val=JITTER
        )
        super().__init__(strategy)
        self.mean_module: gpytorch.means.Mean
        if linear_mean:
            self.mean_module = gpytorch.means.LinearMean(num_features, batch_shape=batch)
        else:
            self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=num_features, batch_shape=batch),
            batch_shape=batch,
        )

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def prior_mean(latents: LatentGPs, x: Tensor) -> Tensor:
    """``(L, n)`` prior mean of each latent at ``x (n, D)``."""
    out: Tensor = latents.mean_module(x)
    return out.expand(latents.covar_module.outputscale.shape[0], x.shape[0])


def elbo(
    latents: LatentGPs,
    lik: HeteroscedasticMixingLikelihood,
    x: Tensor,
    y: Tensor,
    mask: Tensor,
    weights: Tensor | None = None,
) -> Tensor:
    """ELBO = Σ_n w_n E_q[log p(y_n | f_n)] − Σ_l KL(q(u_l) ‖ p(u_l)), a scalar."""
    dist = latents(x)
    ell = lik.expected_log_prob(y, dist, x=x, mask=mask, weights=weights)
    kl = latents.variational_strategy.kl_divergence().sum()
    out: Tensor = ell - kl
    return out


@torch.no_grad()  # type: ignore[misc]
def refresh_posterior(
    latents: LatentGPs,
    lik: HeteroscedasticMixingLikelihood,
    x: Tensor,
    y: Tensor,
    mask: Tensor,
    *,
    sweeps: int = 3,
) -> None:
    """Set the whitened ``q(u_l) = N(m_l, S_l)`` to its ELBO optimum, latent by latent.

    With the hyperparameters fixed the ELBO is quadratic in each ``u_l`` (the
    likelihood is Gaussian after mixing), so each coordinate step is exact:
    ``S_l = (I + A_l diag(c_l) A_lᵀ)⁻¹``, ``m_l = S_l A_l r_l`` with
    ``A_l = L_mm⁻¹ K_mn``, ``c_ln = Σ_i W_il² mask_ni / σ²_ni`` and ``r_l`` the
    precision-weighted residual left by the other latents. With one latent it
    is the exact optimum; ``sweeps`` passes handle the coupling through ``W``.
    """
    strategy = latents.variational_strategy
    z = strategy.inducing_points
    kern = latents.covar_module
    k_mm = kern(z).to_dense()
    eye = torch.eye(k_mm.shape[-1], dtype=k_mm.dtype)
    chol = torch.linalg.cholesky(k_mm + JITTER * eye)
    k_mn = kern(z, x).to_dense()
    a = torch.linalg.solve_triangular(chol, k_mn, upper=False)  # (L, M, n)
    prior = prior_mean(latents, x)  # (L, n)
    prec = mask.to(x.dtype) * torch.exp(-lik.log_noise(x))  # (n, d)
    w = lik.mixing  # (d, L)
    dist = strategy._variational_distribution
    m = dist.variational_mean.detach().clone()  # (L, M)
    mu = prior + torch.einsum("lmn,lm->ln", a, m)  # (L, n)
    chols = dist.chol_variational_covar.detach().clone()
    for _ in range(sweeps):
        for l_idx in range(w.shape[1]):
            w_l = w[:, l_idx]
            others = mu.T @ w.T - torch.outer(mu[l_idx], w_l)  # (n, d) without latent l
            resid = y - others - torch.outer(prior[l_idx], w_l)
            c = prec @ (w_l**2)  # (n,)
            b = a[l_idx] @ ((prec * resid) @ w_l)  # (M,)
            lam = eye + (a[l_idx] * c) @ a[l_idx].T
            lam_chol = torch.linalg.cholesky(lam)
            m_l = torch.cholesky_solve(b.unsqueeze(-1), lam_chol).squeeze(-1)
            s_l = torch.cholesky_inverse(lam_chol)
            m[l_idx] = m_l
            chols[l_idx] = torch.linalg.cholesky(0.5 * (s_l + s_l.T))
            mu[l_idx] = prior[l_idx] + m_l @ a[l_idx]
    dist.variational_mean.copy_(m)
    dist.chol_variational_covar.copy_(chols)
