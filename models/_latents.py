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

from models.kernels import MaskedLinearMean, SEPlusLinearKernel
from models.likelihood import HeteroscedasticMixingLikelihood

JITTER = 1e-6
"""Diagonal jitter of ``K_mm`` and ``k_xx``, the same value GPyTorch is given."""


class LatentGPs(gpytorch.models.ApproximateGP):  # type: ignore[misc]
    """``L`` independent GPs ``g_l`` with ``M`` inducing points each.

    The kernel of ``g_l`` is ``s_l exp(-½‖(x − x')/ℓ_l‖²)`` plus, with
    ``linear_kernel``, ``v_l xᵀx'``: a Bayesian linear part whose weights are
    updated by data like ridge regression, so that in an unseen environment
    new answers move the linear trend and not only a local bump.

    Args:
        inducing: ``(L, M, D)`` initial inducing inputs (standardised).
        linear_mean: use a linear prior mean ``a_lᵀ x + b_l`` instead of zero.
        linear_kernel: add the linear kernel ``v_l xᵀx'``.
        offset_columns: columns of the offset term ``o_l x_Sᵀx'_S``
            (:class:`~models.kernels.SEPlusLinearKernel`; empty: none).
        linear_columns: the columns the linear mean and the linear kernel see
            (``None``: all); the others enter through the SE kernel only.
    """

    def __init__(
        self,
        inducing: Tensor,
        *,
        linear_mean: bool,
        linear_kernel: bool = False,
        offset_columns: tuple[int, ...] = (),
        linear_columns: tuple[int, ...] | None = None,
    ) -> None:
        num_latents, num_inducing, num_features = inducing.shape
        batch = torch.Size([num_latents])
        dist = gpytorch.variational.CholeskyVariationalDistribution(num_inducing, batch_shape=batch)
        strategy = gpytorch.variational.VariationalStrategy(
            self, inducing, dist, learn_inducing_locations=True, jitter_val=JITTER
        )
        super().__init__(strategy)
        # q(u) starts at the whitened prior N(0, I) (the distribution's own
        # default); marking it initialised stops GPyTorch from re-initialising
        # it on the first call, which would discard a closed-form refresh.
        strategy.variational_params_initialized.fill_(1)
        self.mean_module: gpytorch.means.Mean
        if linear_mean and linear_columns is not None:
            self.mean_module = MaskedLinearMean(num_features, linear_columns, batch)
        elif linear_mean:
            self.mean_module = gpytorch.means.LinearMean(num_features, batch_shape=batch)
        else:
            self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.covar_module = SEPlusLinearKernel(
            num_features=num_features,
            batch_shape=batch,
            linear=linear_kernel,
            offset_columns=offset_columns,
            linear_columns=linear_columns,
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


def kernel_log_prior(latents: LatentGPs, *, log_sd: float = 0.25) -> Tensor:
    """Log-normal hyperpriors on the kernel variances (standardised outputs).

    ``log s_l ~ N(log ½, log_sd²)`` and, with the linear kernel,
    ``log(v_l D) ~ N(log ½, log_sd²)`` (``D`` its columns; the offset term's
    ``log(o_l |S|)`` alike): a priori each latent's deviations from its mean are of
    the outputs' own size. Negligible with many rows; with a
    few rows from one environment it keeps the model from concluding that the
    preference cannot vary at all, which would make it ignore answers from a
    new environment. Fitted on the other environments, the variances otherwise
    shrink to what the source answers need and the model under-trusts a new
    environment's answers: held-out loss after 5 updates 0.022 / 0.020 / 0.020
    with ``log_sd`` = 1 / 0.5 / 0.25 (10 updates 0.017 / 0.016 / 0.016; the
    :mod:`models.gp` protocol), with ``models.research.bench`` unchanged (RMSE 0.059).
    """
    kern = latents.covar_module
    centre = torch.log(torch.tensor(0.5, dtype=kern.outputscale.dtype))
    out: Tensor = -0.5 * (((torch.log(kern.outputscale) - centre) / log_sd) ** 2).sum()
    if kern.linear:
        scaled = torch.log(kern.variance * len(kern.linear_columns)) - centre
        out = out - 0.5 * ((scaled / log_sd) ** 2).sum()
    if kern.offset:
        scaled = torch.log(kern.offset_var * len(kern.offset_columns)) - centre
        out = out - 0.5 * ((scaled / log_sd) ** 2).sum()
    return out


@torch.no_grad()  # type: ignore[misc]
def refresh_posterior(
    latents: LatentGPs,
    lik: HeteroscedasticMixingLikelihood,
    x: Tensor,
    y: Tensor,
    mask: Tensor,
) -> None:
    """Set the whitened ``q(u) = Π_l N(m_l, S_l)`` to its exact ELBO optimum.

    With the hyperparameters fixed the ELBO is quadratic in the whitened
    inducing values (the likelihood is Gaussian after mixing). Writing
    ``A_l = L_mm,l⁻¹ K_mn,l`` (M × n) and ``P_ni = mask_ni / σ²_ni``:

    * the covariances decouple: ``S_l = (I + A_l diag(c_l) A_lᵀ)⁻¹`` with
      ``c_ln = Σ_i W_il² P_ni``;
    * the means solve one ``LM × LM`` system ``(I + H) m = b`` with blocks
      ``H_lk = A_l diag(G_lk) A_kᵀ``, ``G_lk,n = Σ_i P_ni W_il W_ik`` and
      ``b_l = A_l Σ_i P_ni W_il (y_ni − Σ_k W_ik μ_k(x_n))`` (μ the prior mean).
    """
    strategy = latents.variational_strategy
    z = strategy.inducing_points
    kern = latents.covar_module
    k_mm = kern(z).to_dense()
    num_latents, num_inducing = k_mm.shape[0], k_mm.shape[-1]
    eye = torch.eye(num_inducing, dtype=k_mm.dtype)
    chol = torch.linalg.cholesky(k_mm + JITTER * eye)
    a = torch.linalg.solve_triangular(chol, kern(z, x).to_dense(), upper=False)  # (L, M, n)
    prior = prior_mean(latents, x)  # (L, n)
    prec = mask.to(x.dtype) * torch.exp(-lik.log_noise(x))  # (n, d)
    w = lik.mixing  # (d, L)
    gram = torch.einsum("ni,il,ik->nlk", prec, w, w)  # (n, L, L)
    big = torch.eye(num_latents * num_inducing, dtype=k_mm.dtype)
    blocks = big.view(num_latents, num_inducing, num_latents, num_inducing)
    chols = torch.empty_like(k_mm)
    for l_idx in range(num_latents):
        for k_idx in range(l_idx, num_latents):
            block = (a[l_idx] * gram[:, l_idx, k_idx]) @ a[k_idx].T
            blocks[l_idx, :, k_idx, :] += block
            if k_idx != l_idx:
                blocks[k_idx, :, l_idx, :] += block.T
        lam_chol = torch.linalg.cholesky(blocks[l_idx, :, l_idx, :])
        s_l = torch.cholesky_inverse(lam_chol)
        chols[l_idx] = torch.linalg.cholesky(0.5 * (s_l + s_l.T))
    resid = prec * (y - prior.T @ w.T)  # (n, d)
    rhs = torch.einsum("lmn,nl->lm", a, resid @ w).reshape(-1, 1)
    mean = torch.cholesky_solve(rhs, torch.linalg.cholesky(big)).view(num_latents, num_inducing)
    dist = strategy._variational_distribution
    dist.variational_mean.copy_(mean)
    dist.chol_variational_covar.copy_(chols)
