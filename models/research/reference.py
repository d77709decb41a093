"""A reference model from stock GPyTorch parts, for the benchmark only.

``LMCVariationalStrategy`` over a batch ``VariationalStrategy`` (zero mean,
SE-ARD kernels) with a plain heteroscedastic likelihood on the multitask
output: ``y_i ~ N(f_i, exp(α_i + β_iᵀ x))``. It is trained with one Adam
optimiser and predicts through GPyTorch's own predictive machinery, which is
what :class:`models.PreferenceGP` is measured against.
"""

from __future__ import annotations

import math

import gpytorch
import torch
from torch import Tensor

_LOG_2PI = math.log(2.0 * math.pi)


class PlainHeteroscedasticLikelihood(gpytorch.likelihoods.Likelihood):  # type: ignore[misc]
    """Diagonal noise ``exp(α + x βᵀ)`` on a multitask ``f (n, d)``; no mixing inside."""

    def __init__(self, num_tasks: int, num_features: int) -> None:
        super().__init__()
        self.noise_alpha = torch.nn.Parameter(torch.full((num_tasks,), -2.0))
        self.noise_beta = torch.nn.Parameter(torch.zeros(num_tasks, num_features))

    def log_noise(self, x: Tensor) -> Tensor:
        return self.noise_alpha + x @ self.noise_beta.T

    def expected_log_prob(  # type: ignore[override]
        self, observations: Tensor, function_dist: gpytorch.distributions.Distribution, *, x: Tensor
    ) -> Tensor:
        log_noise = self.log_noise(x)
        sq = (observations - function_dist.mean) ** 2 + function_dist.variance
        out: Tensor = (-0.5 * (_LOG_2PI + log_noise + sq * torch.exp(-log_noise))).sum()
        return out

    def forward(  # type: ignore[override]
        self, function_samples: Tensor, *, x: Tensor
    ) -> torch.distributions.Distribution:
        scale = torch.exp(0.5 * self.log_noise(x))
        return torch.distributions.Independent(
            torch.distributions.Normal(function_samples, scale), 1
        )


class ReferenceLMC(gpytorch.models.ApproximateGP):  # type: ignore[misc]
    """Stock LMC SVGP: ``num_latents`` latents, ``num_tasks`` outputs, inducing ``(L, M, D)``."""

    def __init__(self, inducing: Tensor, num_tasks: int) -> None:
        num_latents, num_inducing, num_features = inducing.shape
        batch = torch.Size([num_latents])
        dist = gpytorch.variational.CholeskyVariationalDistribution(num_inducing, batch_shape=batch)
        strategy = gpytorch.variational.LMCVariationalStrategy(
            gpytorch.variational.VariationalStrategy(
                self, inducing, dist, learn_inducing_locations=True
            ),
            num_tasks=num_tasks,
            num_latents=num_latents,
            latent_dim=-1,
        )
        super().__init__(strategy)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=num_features, batch_shape=batch),
            batch_shape=batch,
        )

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def train_reference(
    model: ReferenceLMC,
    lik: PlainHeteroscedasticLikelihood,
    x: Tensor,
    y: Tensor,
    *,
    iterations: int,
    lr: float = 0.03,
) -> None:
    """Full-batch Adam on ``-ELBO / n`` with GPyTorch's ``VariationalELBO``-style bound."""
    model.train()
    lik.train()
    params = list(model.parameters()) + list(lik.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    n = x.shape[0]
    for _ in range(iterations):
        opt.zero_grad(set_to_none=True)
        dist = model(x)
        ell = lik.expected_log_prob(y, dist, x=x)
        kl = model.variational_strategy.kl_divergence().sum()
        loss = -(ell - kl) / n
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
    model.eval()
    lik.eval()


@torch.no_grad()  # type: ignore[misc]
def predict_reference(
    model: ReferenceLMC, lik: PlainHeteroscedasticLikelihood, x: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Mean, var_f, var_y ``(n, d)`` through GPyTorch (standardised units)."""
    dist = model(x)
    var_f = dist.variance
    return dist.mean, var_f, var_f + torch.exp(lik.log_noise(x))
